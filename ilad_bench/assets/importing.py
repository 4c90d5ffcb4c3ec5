"""Import real meshes into the object sets: any OBJ/STL/PLY/GLB file, or ShapeNetCore v2 (the
paper's source, ILAD Sec. 5.1, which cannot be redistributed). Imported objects go through the
same processing as procedural ones and are recorded in the registry `cache_dir()/imported.json`
(a copy of the source file is kept under `cache_dir()/sources/`), so `object_ids` and
`load_objects(..., object_ids=[...])` find them.

Checks before anything is written (a refused import leaves no lock, no cache folder, no source
copy and no registry entry):

- the path is a mesh file (a folder "is a directory", a missing path "does not exist"), --scale
  is a positive number, and the object id is free (an id already imported needs `replace`);
- size and mass against the category's range in `assets/categories.toml` (`category_range`):
  more than `RANGE_FACTOR` (2x) outside refuses the import unless `force`, within that factor
  a warning;
- the up axis, when not given (`up="auto"`, `detect_up`): z, except that glTF/GLB files (y-up by
  the glTF spec) are read y-up unless the mesh's proportions clearly say z-up, and OBJ files
  (often y-up) are read y-up only when the proportions clearly say so; a rotation is warned.
"""

from __future__ import annotations

import json
import math
import numbers
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from ilad_bench import paths
from ilad_bench.assets.categories import CATEGORIES, build_spec, category_spec, check_category, spec_file
from ilad_bench.assets.processing import MESH_SUFFIXES, load_mesh_file, make_watertight, up_rotation
from ilad_bench.assets.splits import read_manifest
from ilad_bench.assets.store import (ObjectAsset, Recipe, build_many, build_object, object_dir, read_registry,
                                    register_import)
from ilad_bench.errors import IladBenchError
from ilad_bench.io import atomic_path, sha256_file

#: candidate units of an imported file: name -> metres per file unit
UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}

#: up axes accepted by `import_mesh` ("auto": `detect_up`)
UP_AXES = ("auto", "z", "y", "x", "-z", "-y", "-x")

#: how far (a factor) an import's size or mass may lie outside its category's range before it is
#: refused (unless `force`); inside this factor it is a warning
RANGE_FACTOR = 2.0

#: the lightest object of a category fills at least this fraction of the box of the category's
#: smallest sizes (a thin-walled mug fills about a tenth of its box; a solid cube all of it)
MIN_FILL = 0.1

#: formats whose files are y-up: glTF by its spec, OBJ by common convention (Blender, Maya)
Y_UP_BY_SPEC = (".glb", ".gltf")
Y_UP_OFTEN = (".obj",)

#: `detect_up` changes its reading only when the other reading is this many times closer to the
#: category's height/width proportion
UP_MARGIN = 1.5


def guess_scale(largest_extent: float, category: str) -> tuple[float, str]:
    """Guess the file's units from its size and the category's typical size; returns the scale
    to metres and a sentence saying what was guessed."""
    typical = category_spec(category).typical_size
    if largest_extent <= 0:
        raise IladBenchError("the mesh has zero size; cannot guess its units")
    name, s = min(UNITS.items(), key=lambda kv: abs(math.log(largest_extent * kv[1] / typical)))
    return s, (f"units guessed as {name} (scale {s:g}): largest extent {largest_extent:.4g} -> {largest_extent * s:.3f} m "
               f"(a typical {category} is {typical} m); pass --scale to override")


@dataclass(frozen=True)
class ImportResult:
    """An imported object and what was decided about it."""

    asset: ObjectAsset
    scale: float
    scale_note: str
    """What was decided about units (and up axis), then one line per warning."""
    watertight_method: str
    up: str = "z"
    """The up axis the file was read with ("auto" resolved)."""
    warnings: tuple[str, ...] = ()
    """The warnings (also the last lines of `scale_note`)."""
    replaced: bool = False
    """True when an earlier object of the same id was replaced."""


@dataclass(frozen=True)
class CategoryRange:
    """What an object of a category may measure, derived from `assets/categories.toml`."""

    category: str
    largest_extent: tuple[float, float]
    """m: from the largest low to the largest high of the size ranges (a radius range counts as
    its diameter)."""
    mass: tuple[float, float] | None
    """kg: density x the volume of the box of the three sizes' highs; the low end density x
    MIN_FILL x the box of their lows. None when the size ranges do not name three sizes (a radius
    range names two: a round section)."""


def category_range(category: str) -> CategoryRange:
    """The size and mass range of `category` (see `CategoryRange`)."""
    spec = category_spec(category)
    dims: list[tuple[float, float]] = []
    for name, (lo, hi) in spec.size.items():
        if name.endswith("radius"):
            dims += [(2 * lo, 2 * hi)] * 2
        else:
            dims.append((lo, hi))
    largest = (max(lo for lo, _ in dims), max(hi for _, hi in dims))
    mass = None
    if len(dims) == 3:
        mass = (spec.density * MIN_FILL * math.prod(lo for lo, _ in dims), spec.density * math.prod(hi for _, hi in dims))
    return CategoryRange(category, largest, mass)


def _spec_name() -> str:
    f = spec_file()
    try:
        return str(f.relative_to(paths.REPO_ROOT))
    except ValueError:
        return str(f)


def _num(v: float) -> str:
    return f"{v:,.0f}" if 1e3 <= abs(v) < 1e6 else f"{v:.3g}"


def check_range(object_id: str, category: str, largest_extent: float, mass_kg: float, scale: float,
                force: bool = False) -> list[str]:
    """Compare an object's largest extent and mass with its category's range: raise
    IladBenchError (one line: the object, its values, the range, the fix) when one is more than
    RANGE_FACTOR outside and not `force`; return the warnings otherwise."""
    rng = category_range(category)
    checks = [("largest extent", largest_extent, rng.largest_extent, "m")]
    if rng.mass is not None:
        checks.append(("mass", mass_kg, rng.mass, "kg"))
    far: list[str] = []
    near: list[str] = []
    size_far = False
    for what, v, (lo, hi), unit in checks:
        if lo <= v <= hi:
            continue
        factor = lo / v if v < lo else v / hi
        text = (f"{what} {_num(v)} {unit} is {_num(factor)}x {'below' if v < lo else 'above'} "
                f"the {category} range {_num(lo)}-{_num(hi)} {unit}")
        if factor > RANGE_FACTOR:
            far.append(text)
            size_far = size_far or what == "largest extent"
        else:
            near.append(text)
    spec_name = _spec_name()
    if far and not force:
        typical = category_spec(category).typical_size
        if size_far:
            fix = (f"check the units: --scale {scale * typical / largest_extent:.3g} makes its largest extent {typical:g} m "
                   f"(a typical {category}); or check --category")
        else:
            fix = f"check the mesh (extra parts? a solid block where a {category} is thinner?) and --category"
        raise IladBenchError(f"{object_id}: {'; '.join(far + near)} ({spec_name}), more than a factor of {RANGE_FACTOR:g} "
                             f"outside; {fix}; or pass --force to import it anyway")
    out = [f"warning: {object_id}: {t} ({spec_name}); imported anyway (--force)" for t in far]
    out += [f"warning: {object_id}: {t} ({spec_name}); check --scale and --category" for t in near]
    return out


def _proportion(category: str) -> float | None:
    """A category's typical height / largest width, from the middles of its size ranges (the
    range named "height" or "thickness" is the vertical one); None without one."""
    size = category_spec(category).size
    vertical = [k for k in size if k in ("height", "thickness")]
    if len(vertical) != 1:
        return None
    mid = {k: (lo + hi) / 2 * (2 if k.endswith("radius") else 1) for k, (lo, hi) in size.items()}
    widths = [v for k, v in mid.items() if k != vertical[0]]
    return mid[vertical[0]] / max(widths) if widths else None


def detect_up(mesh: trimesh.Trimesh, suffix: str, category: str) -> tuple[str, str]:
    """The up axis of a file read with up="auto" and a sentence when it is a guess (else "").

    STL/PLY/OFF: z. glTF/GLB (y-up by spec): y, unless the z-up reading's height/width is
    UP_MARGIN times closer to the category's (`_proportion`). OBJ (often y-up): z, unless the
    y-up reading is UP_MARGIN times closer."""
    suffix = suffix.lower()
    if suffix not in Y_UP_BY_SPEC + Y_UP_OFTEN:
        return "z", ""
    want = _proportion(category)
    ex, ey, ez = (float(v) for v in mesh.extents)
    if want is None or min(ex, ey, ez) <= 0:
        if suffix in Y_UP_BY_SPEC:
            return "y", f"warning: up axis y (rotated to z-up): {suffix} files are y-up by the glTF spec; pass --up z to keep it"
        return "z", ""
    as_z, as_y = ez / max(ex, ey), ey / max(ex, ez)
    off_z, off_y = abs(math.log(as_z / want)), abs(math.log(as_y / want))
    margin = math.log(UP_MARGIN)
    said = f"height/width {as_y:.2f} read y-up, {as_z:.2f} read z-up, a {category}'s about {want:.2f}"
    if suffix in Y_UP_BY_SPEC:
        if off_z + margin < off_y:
            return "z", f"warning: up axis kept z although {suffix} files are y-up by the glTF spec: {said}; pass --up y to rotate it"
        return "y", f"warning: up axis y (rotated to z-up): {suffix} files are y-up by the glTF spec ({said}); pass --up z to keep it"
    if off_y + margin < off_z:
        return "y", f"warning: up axis y (rotated to z-up): {suffix} files are often y-up and {said}; pass --up z to keep it"
    return "z", ""


def orientation_hint(category: str, extents: "np.ndarray") -> str:
    """A warning when the object does not stand the way its category usually does."""
    x, y, z = (float(v) for v in extents)
    if category in ("bottle", "can") and z < max(x, y):
        return f"warning: this {category} is not standing (height {z:.3f} m < width {max(x, y):.3f} m); check --up"
    if category == "remote" and z > min(x, y):
        return f"warning: this remote is not lying flat (height {z:.3f} m is not its smallest size); check --up"
    return ""


def _slug(name: str) -> str:
    s = re.sub(r"[^a-zA-Z0-9_-]+", "-", name).strip("-").lower()
    if not s:
        raise IladBenchError(f"--name {name!r} has no usable characters; use letters, digits, '-' or '_'")
    return s


def _source_rel(src: Path) -> tuple[str, str]:
    digest = sha256_file(src)
    return f"sources/{digest[:20]}{src.suffix.lower()}", digest


def _store_source(src: Path) -> tuple[str, str]:
    rel, digest = _source_rel(src)
    dst = paths.cache_dir() / rel
    if not dst.exists():
        with atomic_path(dst) as tmp:
            shutil.copyfile(src, tmp)
    return rel, digest


def _new_paths(*candidates: Path) -> list[Path]:
    """Those of `candidates` that do not exist yet (to remove if the import fails)."""
    return [p for p in candidates if not p.exists()]


def _remove_new(object_folder: Path | None, new: list[Path]) -> None:
    """Remove what a failed import created: its own object folder (when new) with everything in
    it, then, deepest first, those of `new` that are files no registry entry uses or folders
    left empty."""
    if object_folder is not None and object_folder in new:
        shutil.rmtree(object_folder, ignore_errors=True)
    try:
        used = {str(e.get("input", {}).get("file")) for e in read_registry().values()}
    except IladBenchError:
        used = set()
    cache = paths.cache_dir()
    for p in sorted(new, key=lambda q: len(q.parts), reverse=True):
        if p == object_folder:
            continue
        if p.is_dir():
            try:
                p.rmdir()
            except OSError:  # not empty: someone else wrote there meanwhile
                pass
        elif p.is_file() and (not p.is_relative_to(cache) or str(p.relative_to(cache)) not in used):
            p.unlink(missing_ok=True)


def _existing_error(oid: str, entry: dict) -> IladBenchError:
    return IladBenchError(f"object {oid} already exists ({entry.get('source', 'import')} of {entry.get('original', '?')}, "
                          f"split {entry.get('split', '?')}); pass --replace to replace it, or --name to import under another name")


def check_mesh_path(file: str | Path) -> Path:
    """The path of a mesh file to import, or IladBenchError: missing, a folder, not a file, or
    not a supported format."""
    src = Path(file).expanduser()
    if not src.exists():
        raise IladBenchError(f"mesh file {src} does not exist")
    if src.is_dir():
        raise IladBenchError(f"mesh file {src} is a directory; pass one of the mesh files in it ({', '.join(MESH_SUFFIXES)})")
    if not src.is_file():
        raise IladBenchError(f"mesh file {src} is not a regular file")
    if src.suffix.lower() not in MESH_SUFFIXES:
        raise IladBenchError(f"{src}: unsupported mesh format {src.suffix!r}; use one of {', '.join(MESH_SUFFIXES)}")
    return src


def import_mesh(file: str | Path, category: str, name: str | None = None, scale: float | None = None,
                up: str = "auto", split: str = "train", source: str = "import", force: bool = False,
                replace: bool = False) -> ImportResult:
    """Import one mesh file as an object of `category` (checked, processed, built and
    registered). Every check runs before anything is written; see the module docstring."""
    check_category(category)
    if split not in ("train", "test", "extra"):
        raise IladBenchError(f"unknown split {split!r}; known splits: train, test, extra")
    if up not in UP_AXES:
        raise IladBenchError(f"unknown up axis {up!r}; use one of {', '.join(UP_AXES)}")
    if scale is not None and (isinstance(scale, bool) or not isinstance(scale, numbers.Real)
                              or not (math.isfinite(scale) and scale > 0)):
        raise IladBenchError(f"--scale must be a positive number (metres per file unit), got {scale!r}")
    src = check_mesh_path(file)
    oid = f"{category}-{_slug(name or src.stem)}"
    procedural = {o["object_id"] for o in read_manifest(category)["objects"]}
    if oid in procedural:
        raise IladBenchError(f"object id {oid!r} is taken by a procedural object; pass another --name")
    earlier = read_registry().get(oid)
    if earlier is not None and not replace:
        raise _existing_error(oid, earlier)

    # read, orient, scale, make watertight: in memory, so a refused import writes nothing
    raw = load_mesh_file(src, 1.0, "z")
    warnings: list[str] = []
    if up == "auto":
        up, up_note = detect_up(raw, src.suffix, category)
        if up_note:
            warnings.append(up_note)
    raw.apply_transform(up_rotation(up))
    largest_raw = float(raw.extents.max())
    if scale is None:
        scale, note = guess_scale(largest_raw, category)
    else:
        scale = float(scale)
        note = f"scale {scale:g} as given: largest extent {largest_raw * scale:.3f} m"
    raw.apply_scale(scale)
    solid, _ = make_watertight(raw, int(build_spec().watertight["remesh_resolution"]), what=oid)
    warnings += check_range(oid, category, float(solid.extents.max()), float(solid.volume) * category_spec(category).density,
                            scale, force)

    # write: source copy, object folder, registry entry (removed again if the build fails)
    rel, digest = _source_rel(src)
    cache = paths.cache_dir()
    d = object_dir(category, oid)
    new = _new_paths(cache, cache / "sources", cache / rel, d.parent, d)
    recipe = Recipe(oid, category, split, source, {"kind": "file", "file": rel, "sha256": digest, "scale": float(scale), "up": up})
    try:
        _store_source(src)
        asset, _ = build_object(recipe)
        meta = json.loads((d / "object.json").read_text())
        entry = {"object_id": oid, "category": category, "split": split, "source": source,
                 "input": recipe.input, "original": str(src.resolve()), "scale_note": note}
        if warnings:
            entry["warnings"] = warnings
        register_import(entry)
    except BaseException:
        _remove_new(d, new)
        raise
    hint = orientation_hint(category, asset.extents)
    if hint:
        warnings.append(hint)
    return ImportResult(asset, float(scale), "\n".join([note, *warnings]), meta["stages"]["mesh"]["method"], up,
                        tuple(warnings), earlier is not None)


def shapenet_models(root: str | Path, categories: list[str] | tuple[str, ...] = CATEGORIES) -> dict[str, list[Path]]:
    """Model files of a ShapeNetCore v2 root per category; raises naming missing synset folders."""
    root = Path(root).expanduser()
    if not root.is_dir():
        raise IladBenchError(f"ShapeNet root {root} is not a folder")
    for c in categories:
        check_category(c)
    missing = [f"{c} ({category_spec(c).synset})" for c in categories if not (root / category_spec(c).synset).is_dir()]
    if missing:
        raise IladBenchError(f"ShapeNet root {root} lacks the synset folder(s) {', '.join(missing)}; "
                             "point --root at the ShapeNetCore.v2 folder holding them, or pass --category")
    out: dict[str, list[Path]] = {}
    for c in categories:
        models = sorted((root / category_spec(c).synset).glob("*/models/model_normalized.obj"))
        if not models:
            models = sorted((root / category_spec(c).synset).glob("*/model_normalized.obj"))
        out[c] = models
    return out


def import_shapenet(root: str | Path, categories: list[str] | tuple[str, ...] = CATEGORIES, workers: int = 1,
                    progress: bool = False, replace: bool = False) -> tuple[dict[str, ObjectAsset], dict[str, str]]:
    """Import ShapeNetCore v2 models (y-up, unit-normalised): each is scaled to a size drawn
    around the category's typical size, split deterministically from the root seed (train /
    test as the paper's sizes, the rest "extra"), built and registered. Running it again on the
    same models is a no-op; a model whose id is already registered with another input (another
    file, split or source) is a failure unless `replace`. A model that fails leaves no object
    folder or source copy behind. (No size/mass range check: every model is scaled into its
    category's size by construction.)"""
    found = shapenet_models(root, categories)
    root_seed = build_spec().root_seed
    registry = read_registry()
    cache = paths.cache_dir()
    recipes_: list[tuple[Recipe, dict, Path, list[Path]]] = []
    failures: dict[str, str] = {}
    for c, models in found.items():
        spec = category_spec(c)
        perm = np.random.default_rng([root_seed, CATEGORIES.index(c), 7]).permutation(len(models))
        for rank, i in enumerate(perm):
            model = models[int(i)]
            mid = model.parent.parent.name if model.parent.name == "models" else model.parent.name
            split = "train" if rank < spec.n_train else "test" if rank < spec.n_train + spec.n_test else "extra"
            oid = f"{c}-sn-{_slug(mid)[:12]}"
            try:
                raw = load_mesh_file(model, 1.0, "y")
            except IladBenchError as e:
                failures[oid] = str(e)
                continue
            seed = int.from_bytes(mid.encode()[:8].ljust(8, b"0"), "little") ^ root_seed
            target = spec.typical_size * float(np.random.default_rng(seed).uniform(0.8, 1.2))
            scale = target / float(raw.extents.max())
            rel, digest = _source_rel(model)
            r = Recipe(oid, c, split, "shapenet", {"kind": "file", "file": rel, "sha256": digest, "scale": scale, "up": "y"})
            entry = {"object_id": oid, "category": c, "split": split, "source": "shapenet", "input": r.input,
                     "original": str(model.resolve()), "scale_note": f"ShapeNet normalised; scaled to {target:.3f} m"}
            earlier = registry.get(oid)
            if earlier is not None and not replace and any(earlier.get(k) != entry[k] for k in ("category", "split", "source", "input")):
                failures[oid] = str(_existing_error(oid, earlier)).replace(", or --name to import under another name", "")
                continue
            d = object_dir(c, oid)
            new = _new_paths(cache, cache / "sources", cache / rel, d.parent, d)
            _store_source(model)
            recipes_.append((r, entry, d, new))
    assets, build_failures, _ = build_many([r for r, *_ in recipes_], workers=workers, progress=progress)
    failures.update(build_failures)
    for r, entry, _, _ in recipes_:
        if r.object_id in assets:
            register_import(entry)
    for r, _, d, new in recipes_:
        if r.object_id not in assets:
            _remove_new(d, new)
    return assets, failures
