"""Import real meshes into the object sets: any OBJ/STL/PLY/GLB file, or ShapeNetCore v2 (the
paper's source, ILAD Sec. 5.1, which cannot be redistributed). Imported objects go through the
same processing as procedural ones and are recorded in the registry `cache_dir()/imported.json`
(a copy of the source file is kept under `cache_dir()/sources/`), so `object_ids` and
`load_objects(..., object_ids=[...])` find them."""

from __future__ import annotations

import math
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from ilad_bench import paths
from ilad_bench.assets.categories import CATEGORIES, build_spec, category_spec, check_category
from ilad_bench.assets.processing import up_rotation
from ilad_bench.assets.splits import read_manifest
from ilad_bench.assets.store import ObjectAsset, Recipe, build_many, build_object, register_import
from ilad_bench.errors import IladBenchError
from ilad_bench.io import atomic_path, sha256_file

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".glb", ".gltf", ".off")

#: candidate units of an imported file: name -> metres per file unit
UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}


@dataclass(frozen=True)
class ImportResult:
    """An imported object and what was decided about it."""

    asset: ObjectAsset
    scale: float
    scale_note: str
    watertight_method: str


def load_mesh_file(path: Path, scale: float = 1.0, up: str = "z") -> trimesh.Trimesh:
    """Load a mesh file as one mesh (scene parts merged, their transforms applied), rotate its up
    axis to +z and scale it to metres."""
    path = Path(path)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise IladBenchError(f"{path}: unsupported mesh format {path.suffix!r}; use one of {', '.join(MESH_SUFFIXES)}")
    try:
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # noqa: BLE001 - the loaders raise many kinds
        raise IladBenchError(f"{path}: could not read the mesh ({type(e).__name__}: {e})") from e
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise IladBenchError(f"{path}: the mesh is empty (no faces); check the file exports geometry")
    mesh = loaded.copy()
    mesh.apply_transform(up_rotation(up))
    if not (scale > 0 and math.isfinite(scale)):
        raise IladBenchError(f"--scale must be a positive number, got {scale}")
    mesh.apply_scale(scale)
    return mesh


def guess_scale(largest_extent: float, category: str) -> tuple[float, str]:
    """Guess the file's units from its size and the category's typical size; returns the scale
    to metres and a sentence saying what was guessed."""
    typical = category_spec(category).typical_size
    if largest_extent <= 0:
        raise IladBenchError("the mesh has zero size; cannot guess its units")
    name, s = min(UNITS.items(), key=lambda kv: abs(math.log(largest_extent * kv[1] / typical)))
    return s, (f"units guessed as {name} (scale {s:g}): largest extent {largest_extent:.4g} -> {largest_extent * s:.3f} m "
               f"(a typical {category} is {typical} m); pass --scale to override")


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


def _store_source(src: Path) -> tuple[str, str]:
    digest = sha256_file(src)
    rel = f"sources/{digest[:20]}{src.suffix.lower()}"
    dst = paths.cache_dir() / rel
    if not dst.exists():
        with atomic_path(dst) as tmp:
            shutil.copyfile(src, tmp)
    return rel, digest


def import_mesh(file: str | Path, category: str, name: str | None = None, scale: float | None = None,
                up: str = "z", split: str = "train", source: str = "import") -> ImportResult:
    """Import one mesh file as an object of `category` (processed, built and registered)."""
    check_category(category)
    src = Path(file).expanduser()
    if not src.is_file():
        raise IladBenchError(f"mesh file {src} does not exist")
    if split not in ("train", "test", "extra"):
        raise IladBenchError(f"unknown split {split!r}; known splits: train, test, extra")
    raw = load_mesh_file(src, 1.0, up)
    if scale is None:
        scale, note = guess_scale(float(raw.extents.max()), category)
    else:
        note = f"scale {scale:g} as given: largest extent {raw.extents.max() * scale:.3f} m"
    oid = f"{category}-{_slug(name or src.stem)}"
    procedural = {o["object_id"] for o in read_manifest(category)["objects"]}
    if oid in procedural:
        raise IladBenchError(f"object id {oid!r} is taken by a procedural object; pass another --name")
    rel, digest = _store_source(src)
    recipe = Recipe(oid, category, split, source, {"kind": "file", "file": rel, "sha256": digest, "scale": float(scale), "up": up})
    asset, _ = build_object(recipe)  # raises (and registers nothing) when the mesh is unusable
    import json

    meta = json.loads((asset.object_dir / "object.json").read_text())  # type: ignore[operator]
    register_import({"object_id": oid, "category": category, "split": split, "source": source,
                     "input": recipe.input, "original": str(src.resolve()), "scale_note": note})
    hint = orientation_hint(category, asset.extents)
    if hint:
        note = f"{note}\n{hint}"
    return ImportResult(asset, float(scale), note, meta["stages"]["mesh"]["method"])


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
                    progress: bool = False) -> tuple[dict[str, ObjectAsset], dict[str, str]]:
    """Import ShapeNetCore v2 models (y-up, unit-normalised): each is scaled to a size drawn
    around the category's typical size, split deterministically from the root seed (train /
    test as the paper's sizes, the rest "extra"), built and registered."""
    found = shapenet_models(root, categories)
    root_seed = build_spec().root_seed
    recipes_: list[tuple[Recipe, dict]] = []
    for c, models in found.items():
        spec = category_spec(c)
        perm = np.random.default_rng([root_seed, CATEGORIES.index(c), 7]).permutation(len(models))
        for rank, i in enumerate(perm):
            model = models[int(i)]
            mid = model.parent.parent.name if model.parent.name == "models" else model.parent.name
            split = "train" if rank < spec.n_train else "test" if rank < spec.n_train + spec.n_test else "extra"
            raw = load_mesh_file(model, 1.0, "y")
            seed = int.from_bytes(mid.encode()[:8].ljust(8, b"0"), "little") ^ root_seed
            target = spec.typical_size * float(np.random.default_rng(seed).uniform(0.8, 1.2))
            scale = target / float(raw.extents.max())
            rel, digest = _store_source(model)
            oid = f"{c}-sn-{_slug(mid)[:12]}"
            r = Recipe(oid, c, split, "shapenet", {"kind": "file", "file": rel, "sha256": digest, "scale": scale, "up": "y"})
            recipes_.append((r, {"object_id": oid, "category": c, "split": split, "source": "shapenet", "input": r.input,
                                 "original": str(model.resolve()), "scale_note": f"ShapeNet normalised; scaled to {target:.3f} m"}))
    assets, failures, _ = build_many([r for r, _ in recipes_], workers=workers, progress=progress)
    for r, entry in recipes_:
        if r.object_id in assets:
            register_import(entry)
    return assets, failures
