"""The object cache and the loading API.

Each object lives in `cache_dir()/<category>/<object_id>/` with `object.json` (what was built,
from what, with which parameters, and the SHA-256 of every file), `visual.obj`,
`hulls/hull_NN.obj`, `points.npz` and `thumb.png`. Each processing stage has a key: the hash
of its inputs (the input mesh descriptor or the SHA-256 of the watertight mesh it derives from)
and of its parameters. A stage is redone only when its key changes or one of its files no longer
matches its recorded hash, so a second build is instant, a changed CoACD setting reuses the
watertight mesh, and a corrupted file is rebuilt.

Imported objects (`ilad-bench assets import-mesh` / `import-shapenet`) are recorded in the
registry `cache_dir()/imported.json` with a copy of their source file under
`cache_dir()/sources/`.
"""

from __future__ import annotations

import dataclasses
import io
import json
import shutil
from contextlib import closing
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from ilad_bench import paths
from ilad_bench.assets import processing
from ilad_bench.assets.categories import CATEGORIES, SPLITS, build_spec, category_spec, check_category
from ilad_bench.assets.generators import GENERATOR_VERSION, generate
from ilad_bench.assets.splits import read_manifest
from ilad_bench.errors import IladBenchError
from ilad_bench.io import atomic_write_bytes, atomic_write_json, file_lock, hash_json, read_json, sha256_file

#: Bump when the processing steps change their output (part of every stage key).
PIPELINE_VERSION = 1

SOURCES = ("procedural", "import", "shapenet")


@dataclasses.dataclass(frozen=True, eq=False)
class ObjectAsset:
    """A built object: files and physical properties, all in the object frame (metres, upright,
    base at z = 0, centred in x-y)."""

    object_id: str
    category: str
    split: str
    source: str
    """"procedural", "import" or "shapenet"."""
    visual_mesh: Path
    """Watertight visual mesh (OBJ)."""
    collision_meshes: tuple[Path, ...]
    """CoACD convex hulls (OBJ), same frame."""
    mass_kg: float
    center_of_mass: np.ndarray
    """(3,) m."""
    inertia: np.ndarray
    """(3, 3) kg m^2 about the centre of mass, object axes."""
    extents: np.ndarray
    """(3,) x, y, z sizes in m."""
    volume_m3: float
    points_file: Path
    """.npz with "points" and "normals", (M, 3) float32."""
    watertight: bool = True
    thumbnail: Path | None = None
    object_dir: Path | None = None

    @property
    def n_hulls(self) -> int:
        """Number of convex collision parts."""
        return len(self.collision_meshes)

    def surface_points(self, n: int, seed: int = 0) -> np.ndarray:
        """`n` surface points (n, 3) float32, a seeded subset of the stored samples (with
        replacement only when n exceeds what is stored)."""
        return self.surface_points_normals(n, seed)[0]

    def surface_points_normals(self, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """`n` surface points and their outward normals, each (n, 3) float32."""
        with np.load(self.points_file) as data:
            pts, nrm = data["points"], data["normals"]
        rng = np.random.default_rng(seed)
        idx = rng.choice(len(pts), size=n, replace=n > len(pts))
        return pts[idx], nrm[idx]


@dataclasses.dataclass(frozen=True)
class Recipe:
    """What to build: an object id and the description of its input mesh."""

    object_id: str
    category: str
    split: str
    source: str
    input: dict[str, Any]
    """{"kind": "procedural", "seed", "generator_version"} or
    {"kind": "file", "file", "sha256", "scale", "up"}."""


# --------------------------------------------------------------------------------------------
# registry of imported objects


def registry_path() -> Path:
    """The registry of imported objects."""
    return paths.cache_dir() / "imported.json"


def read_registry() -> dict[str, dict[str, Any]]:
    """object_id -> entry of every imported object."""
    p = registry_path()
    if not p.exists():
        return {}
    try:
        return read_json(p)
    except json.JSONDecodeError as e:
        raise IladBenchError(f"the import registry {p} is corrupt ({e}); delete it and import again") from e


def register_import(entry: dict[str, Any]) -> None:
    """Add or replace one imported object in the registry (under a lock, atomically)."""
    with file_lock(paths.cache_dir() / ".imported.lock"):
        reg = read_registry()
        reg[entry["object_id"]] = entry
        atomic_write_json(registry_path(), reg)


# --------------------------------------------------------------------------------------------
# ids and recipes


def recipes(category: str, split: str = "train", source: str | None = None) -> list[Recipe]:
    """Recipes of a category's objects in `split` ("train", "test" or "all"), procedural from
    the committed manifest plus imported ones; `source` filters by source."""
    check_category(category)
    if split not in (*SPLITS, "all"):
        raise IladBenchError(f"unknown split {split!r}; known splits: train, test, all")
    if source is not None and source not in SOURCES:
        raise IladBenchError(f"unknown source {source!r}; known sources: {', '.join(SOURCES)}")
    out: list[Recipe] = []
    if source in (None, "procedural"):
        for o in read_manifest(category)["objects"]:
            if split in ("all", o["split"]):
                out.append(Recipe(o["object_id"], category, o["split"], "procedural",
                                  {"kind": "procedural", "seed": int(o["seed"]), "generator_version": GENERATOR_VERSION}))
    for oid, e in sorted(read_registry().items()):
        if e["category"] == category and split in ("all", e["split"]) and source in (None, e["source"]):
            out.append(Recipe(oid, category, e["split"], e["source"], dict(e["input"])))
    return out


def object_ids(category: str, split: str = "train", source: str | None = None) -> list[str]:
    """Object ids of `category` in `split` (committed manifest plus imported objects)."""
    return [r.object_id for r in recipes(category, split, source)]


def object_dir(category: str, object_id: str) -> Path:
    """Cache folder of one object."""
    return paths.cache_dir() / category / object_id


# --------------------------------------------------------------------------------------------
# building


def _input_mesh(recipe: Recipe) -> trimesh.Trimesh:
    inp = recipe.input
    if inp["kind"] == "procedural":
        return generate(recipe.category, int(inp["seed"]))
    if inp["kind"] == "file":
        src = paths.cache_dir() / inp["file"]
        if not src.exists():
            raise IladBenchError(f"{recipe.object_id}: its source file {src} is gone; import it again")
        return processing.load_mesh_file(src, scale=float(inp["scale"]), up=str(inp["up"]))
    raise IladBenchError(f"{recipe.object_id}: unknown input kind {inp['kind']!r}")


def _files_ok(d: Path, files: dict[str, str]) -> bool:
    for rel, digest in files.items():
        f = d / rel
        if not f.is_file() or sha256_file(f) != digest:
            return False
    return True


def _stage_ok(meta: dict[str, Any], name: str, key: str, d: Path) -> bool:
    st = meta.get("stages", {}).get(name)
    return bool(st) and st.get("key") == key and _files_ok(d, st.get("files", {}))


def _export(mesh: trimesh.Trimesh, path: Path) -> str:
    data = trimesh.exchange.obj.export_obj(mesh, include_normals=False, include_color=False, include_texture=False,
                                            header=None, digits=7)
    atomic_write_bytes(path, data.encode())
    return sha256_file(path)


def _load_obj(path: Path) -> trimesh.Trimesh:
    return trimesh.load(path, force="mesh", process=False)


def effective_params(coacd: dict[str, Any] | None = None, n_points: int | None = None) -> dict[str, Any]:
    """The processing parameters from the spec file, with optional CoACD / sample overrides."""
    spec = build_spec()
    c = dict(spec.coacd)
    c.update(coacd or {})
    return {"coacd": c, "watertight": dict(spec.watertight), "n_points": int(n_points or spec.n_points),
            "points_seed": spec.points_seed}


def build_object(recipe: Recipe, params: dict[str, Any] | None = None, thumbnail: bool = True) -> tuple[ObjectAsset, list[str]]:
    """Build (or reuse from the cache) one object; returns the asset and the stages redone."""
    params = params or effective_params()
    d = object_dir(recipe.category, recipe.object_id)
    with file_lock(d / ".lock"):
        try:
            meta = read_json(d / "object.json")
        except (FileNotFoundError, json.JSONDecodeError, UnicodeDecodeError):
            meta = {}
        stages: dict[str, Any] = dict(meta.get("stages", {}))
        redone: list[str] = []
        # 1. watertight, upright, normalised visual mesh
        key = hash_json({"input": recipe.input, "watertight": params["watertight"], "pipeline": PIPELINE_VERSION})
        if not _stage_ok(meta, "mesh", key, d):
            raw = _input_mesh(recipe)
            mesh, how = processing.make_watertight(raw, int(params["watertight"]["remesh_resolution"]), what=recipe.object_id)
            mesh = processing.normalize_pose(mesh)
            stages["mesh"] = {"key": key, "files": {"visual.obj": _export(mesh, d / "visual.obj")}, "method": how}
            redone.append("mesh")
            visual = _load_obj(d / "visual.obj")
        else:
            visual = None
        mesh_sha = stages["mesh"]["files"]["visual.obj"]

        def vis() -> trimesh.Trimesh:
            nonlocal visual
            if visual is None:
                visual = _load_obj(d / "visual.obj")
            return visual

        # 2. mass properties (per-category density)
        density = category_spec(recipe.category).density
        key = hash_json({"mesh": mesh_sha, "density": density, "pipeline": PIPELINE_VERSION})
        if not _stage_ok(meta, "physics", key, d):
            mp = processing.mass_properties(vis(), density)
            stages["physics"] = {"key": key, "files": {}, "density": density, **dataclasses.asdict(mp),
                                 "watertight": bool(vis().is_watertight)}
            redone.append("physics")
        # 3. CoACD hulls
        key = hash_json({"mesh": mesh_sha, "coacd": params["coacd"], "pipeline": PIPELINE_VERSION})
        if not _stage_ok(meta, "hulls", key, d):
            hulls = processing.convex_decomposition(vis(), params["coacd"])
            hd = d / "hulls"
            if hd.exists():
                shutil.rmtree(hd)
            files = {f"hulls/hull_{i:02d}.obj": _export(h, hd / f"hull_{i:02d}.obj") for i, h in enumerate(hulls)}
            stages["hulls"] = {"key": key, "files": files, "params": params["coacd"]}
            redone.append("hulls")
        hull_files = sorted(stages["hulls"]["files"])
        # 4. surface samples with normals
        key = hash_json({"mesh": mesh_sha, "n": params["n_points"], "seed": params["points_seed"]})
        if not _stage_ok(meta, "points", key, d):
            pts, nrm = processing.surface_samples(vis(), params["n_points"], params["points_seed"])
            buf = io.BytesIO()
            np.savez_compressed(buf, points=pts, normals=nrm)
            atomic_write_bytes(d / "points.npz", buf.getvalue())
            stages["points"] = {"key": key, "files": {"points.npz": sha256_file(d / "points.npz")}}
            redone.append("points")
        # 5. thumbnail
        if thumbnail:
            key = hash_json({"mesh": mesh_sha, "hulls": [stages["hulls"]["files"][f] for f in hull_files],
                             "version": processing.THUMBNAIL_VERSION})
            if not _stage_ok(meta, "thumb", key, d):
                png = processing.thumbnail_png(vis(), [_load_obj(d / f) for f in hull_files], recipe.object_id)
                atomic_write_bytes(d / "thumb.png", png)
                stages["thumb"] = {"key": key, "files": {"thumb.png": sha256_file(d / "thumb.png")}}
                redone.append("thumb")
        new_meta = {
            "object_id": recipe.object_id, "category": recipe.category, "split": recipe.split,
            "source": recipe.source, "input": recipe.input, "stages": stages,
        }
        if redone or new_meta != meta:
            atomic_write_json(d / "object.json", new_meta)
    return _asset(recipe, d, new_meta), redone


def _asset(recipe: Recipe, d: Path, meta: dict[str, Any]) -> ObjectAsset:
    ph = meta["stages"]["physics"]
    thumb = d / "thumb.png" if "thumb" in meta["stages"] else None
    return ObjectAsset(
        object_id=recipe.object_id, category=recipe.category, split=recipe.split, source=recipe.source,
        visual_mesh=d / "visual.obj",
        collision_meshes=tuple(d / f for f in sorted(meta["stages"]["hulls"]["files"])),
        mass_kg=float(ph["mass_kg"]), center_of_mass=np.asarray(ph["center_of_mass"], dtype=np.float64),
        inertia=np.asarray(ph["inertia"], dtype=np.float64), extents=np.asarray(ph["extents"], dtype=np.float64),
        volume_m3=float(ph["volume_m3"]), points_file=d / "points.npz", watertight=bool(ph["watertight"]),
        thumbnail=thumb, object_dir=d,
    )


def _build_one(args: tuple[Recipe, dict[str, Any], bool]) -> tuple[str, ObjectAsset | None, list[str], str | None]:
    recipe, params, thumb = args
    try:
        asset, redone = build_object(recipe, params, thumbnail=thumb)
        return recipe.object_id, asset, redone, None
    except IladBenchError as e:
        return recipe.object_id, None, [], str(e)
    except Exception as e:  # noqa: BLE001 - one object's failure must not stop the batch
        return recipe.object_id, None, [], f"{type(e).__name__}: {e}"


def build_many(recipe_list: list[Recipe], params: dict[str, Any] | None = None, workers: int = 1,
               progress: bool = False, thumbnail: bool = True) -> tuple[dict[str, ObjectAsset], dict[str, str], dict[str, list[str]]]:
    """Build a batch; returns (assets by id, failure message by id, stages redone by id).
    A failing object is reported and the rest go on, also one whose worker process died
    (`workers` > 1: spawn processes of `procs.imap_unordered`)."""
    params = params or effective_params()
    jobs = [(r, params, thumbnail) for r in recipe_list]
    assets: dict[str, ObjectAsset] = {}
    failures: dict[str, str] = {}
    redone: dict[str, list[str]] = {}
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), unit="obj", desc="assets")

    def record(res: tuple[str, ObjectAsset | None, list[str], str | None]) -> None:
        oid, asset, red, err = res
        if asset is not None:
            assets[oid] = asset
            redone[oid] = red
        else:
            failures[oid] = err or "unknown error"
            if bar is not None:
                bar.write(f"FAILED {oid}: {err}")
        if bar is not None:
            bar.update(1)

    from ilad_bench.procs import WorkerDied, imap_unordered

    workers = workers if len(jobs) > 1 else 1
    if workers > 1:  # longest first (mugs: the most CoACD work) so the pool finishes evenly
        order = {"mug": 0, "camera": 1, "remote": 2, "bottle": 3, "can": 4}
        jobs.sort(key=lambda j: order.get(j[0].category, 5))
    with closing(imap_unordered(_build_one, jobs, workers)) as results:
        for job, res in results:
            if isinstance(res, WorkerDied):  # that object fails, the batch goes on
                res = (job[0].object_id, None, [], f"{res} while building it")
            record(res)
    if bar is not None:
        bar.close()
    return assets, failures, redone


def load_objects(category: str, split: str = "train", object_ids: list[str] | None = None, build: bool = True,
                 workers: int = 1) -> list[ObjectAsset]:
    """Load a category's objects (building missing or stale ones when `build`), in id order or
    in the order of `object_ids`. Unknown category or object id raises IladBenchError."""
    check_category(category)
    avail = {r.object_id: r for r in recipes(category, "all" if object_ids is not None else split)}
    if object_ids is None:
        wanted = list(avail.values())
    else:
        missing = [o for o in object_ids if o not in avail]
        if missing:
            raise IladBenchError(f"unknown object id(s) {', '.join(missing)} for category {category!r}; "
                                 f"known: {', '.join(sorted(avail)[:8])}{', ...' if len(avail) > 8 else ''} "
                                 f"({len(avail)} in all; `ilad-bench assets list --category {category}`)")
        wanted = [avail[o] for o in object_ids]
    if not build:
        out = []
        for r in wanted:
            d = object_dir(category, r.object_id)
            try:
                out.append(_asset(r, d, read_json(d / "object.json")))
            except (FileNotFoundError, KeyError, json.JSONDecodeError) as e:
                raise IladBenchError(f"{r.object_id} is not built ({type(e).__name__}); run `ilad-bench assets build --category {category}`") from e
        return out
    assets, failures, _ = build_many(wanted, workers=workers)
    if failures:
        msg = "; ".join(f"{k}: {v}" for k, v in failures.items())
        raise IladBenchError(f"could not build {len(failures)} object(s): {msg}")
    return [assets[r.object_id] for r in wanted]


def all_recipes(categories: list[str] | tuple[str, ...] = CATEGORIES, split: str = "all") -> list[Recipe]:
    """Recipes of several categories."""
    return [r for c in categories for r in recipes(c, split)]
