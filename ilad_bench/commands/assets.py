"""`ilad-bench assets`: build, list, preview and import the object sets (bottle, remote, mug,
can, camera). Built objects live in the asset cache (`ILAD_BENCH_CACHE`, default assets/cache/)."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import sys
import time
from typing import Annotated, Literal

import tyro

from ilad_bench.cli import run_subcommand
from ilad_bench.assets.categories import CATEGORIES, check_category
from ilad_bench.errors import IladBenchError


@dataclasses.dataclass
class Build:
    """Build (or verify) objects: watertight mesh, mass properties, CoACD hulls, surface samples
    and a thumbnail each. Cached objects are reused; a failing object is reported and the rest
    of the batch goes on."""

    category: tuple[str, ...] = ()
    """Categories to build (default: all five)."""
    split: Literal["train", "test", "all"] = "all"
    """Which split to build."""
    limit: int | None = None
    """Build at most this many objects per category (the first ids)."""
    workers: int = 2
    """Parallel worker processes."""


@dataclasses.dataclass
class List:
    """One row per object of a category (built on demand unless --no-build)."""

    category: str
    """Category to list."""
    split: Literal["train", "test", "all"] = "all"
    """Which split to list."""
    format: Literal["table", "csv", "json"] = "table"
    """Output format."""
    source: Literal["procedural", "import", "shapenet"] | None = None
    """Only objects from this source (default: all)."""
    build: bool = True
    """Build missing objects first (otherwise unbuilt objects are an error)."""
    workers: int = 2
    """Parallel worker processes when building."""


@dataclasses.dataclass
class Preview:
    """A contact sheet PNG of a category's instances: visual mesh and coloured convex parts."""

    category: str
    """Category to show."""
    out: str
    """Output PNG file."""
    split: Literal["train", "test", "all"] = "train"
    """Which split to show."""
    count: int = 16
    """Number of instances (the first ids)."""
    source: Literal["procedural", "import", "shapenet"] | None = None
    """Only objects from this source (default: all)."""
    columns: int = 4
    """Instances per row."""
    workers: int = 2
    """Parallel worker processes when building."""


@dataclasses.dataclass
class ImportMesh:
    """Import an OBJ/STL/PLY/GLB mesh as an object: parts merged, holes repaired (or the mesh
    remeshed), put upright with its base at z = 0, units guessed when --scale is absent. Refused
    (nothing written) when its size or mass is more than 2x outside the category's range in
    assets/categories.toml (a warning within 2x), or when the object already exists."""

    file: Annotated[str, tyro.conf.Positional]
    """Mesh file."""
    category: str
    """Category of the object."""
    name: str | None = None
    """Object name (id becomes CATEGORY-NAME; default: the file name)."""
    scale: float | None = None
    """Metres per file unit, > 0 (default: guessed from the size and the category, and reported)."""
    up: Literal["auto", "z", "y", "x", "-z", "-y", "-x"] = "auto"
    """The file's up axis. auto: z, but glTF/GLB (y-up by spec) is read y-up unless its proportions clearly say z-up, and OBJ is read y-up when its proportions clearly say so (compared with the category's height/width); a rotation is warned."""
    split: Literal["train", "test", "extra"] = "train"
    """Split to add the object to."""
    force: bool = False
    """Import even when the size or mass is more than 2x outside the category's range."""
    replace: bool = False
    """Replace an object of the same id imported before (otherwise an error)."""


@dataclasses.dataclass
class ImportShapenet:
    """Import ShapeNetCore v2 models of the five categories (synsets bottle 02876657, remote
    04074963, mug 03797390, can 02946921, camera 02942699)."""

    root: str
    """The ShapeNetCore.v2 folder (holding the synset folders)."""
    category: tuple[str, ...] = ()
    """Categories to import (default: all five)."""
    workers: int = 2
    """Parallel worker processes."""
    replace: bool = False
    """Replace models registered before with another input (file, split or source); without it they are failures. Re-importing the same models is a no-op."""


def _categories(cats: tuple[str, ...]) -> list[str]:
    return [check_category(c) for c in cats] if cats else list(CATEGORIES)


def run_build(cfg: Build) -> int:
    """Build the selected objects with a progress bar; exit 1 if any failed."""
    from ilad_bench.assets.store import build_many, recipes

    todo = []
    for c in _categories(cfg.category):
        rs = recipes(c, cfg.split)
        todo += rs[: cfg.limit] if cfg.limit is not None else rs
    t0 = time.perf_counter()
    assets, failures, redone = build_many(todo, workers=cfg.workers, progress=True)
    dt = time.perf_counter() - t0
    rebuilt = sum(1 for r in redone.values() if r)
    print(f"built {len(assets)}/{len(todo)} objects in {dt:.1f} s ({rebuilt} (re)built, {len(assets) - rebuilt} from cache)")
    for oid, msg in sorted(failures.items()):
        print(f"FAILED {oid}: {msg}", file=sys.stderr)
    return 1 if failures else 0


def run_list(cfg: List) -> int:
    """Print one row per object."""
    from ilad_bench.assets.preview import LIST_COLUMNS, asset_row
    from ilad_bench.assets.store import load_objects, object_ids

    check_category(cfg.category)
    ids = object_ids(cfg.category, cfg.split, cfg.source)
    rows = [asset_row(a) for a in load_objects(cfg.category, object_ids=ids, build=cfg.build, workers=cfg.workers)]
    if cfg.format == "json":
        print(json.dumps(rows, indent=2))
        return 0
    if cfg.format == "csv":
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(LIST_COLUMNS))
        w.writeheader()
        for r in rows:
            w.writerow({**r, "collision_meshes": ";".join(r["collision_meshes"])})
        print(buf.getvalue(), end="")
        return 0
    short = [c for c in LIST_COLUMNS if c not in ("visual_mesh", "collision_meshes")]
    table = [[str(r[c]) for c in short] for r in rows]
    widths = [max(len(c), *(len(t[i]) for t in table)) if table else len(c) for i, c in enumerate(short)]
    print("  ".join(c.ljust(w) for c, w in zip(short, widths)))
    for t in table:
        print("  ".join(v.ljust(w) for v, w in zip(t, widths)))
    if rows:
        print(f"({len(rows)} objects; meshes under {rows[0]['visual_mesh'].rsplit('/', 2)[0]}/; use --format csv|json for paths)")
    return 0


def run_preview(cfg: Preview) -> int:
    """Write the contact sheet."""
    from ilad_bench.assets.preview import contact_sheet
    from ilad_bench.assets.store import load_objects, object_ids

    ids = object_ids(check_category(cfg.category), cfg.split, cfg.source)[: cfg.count]
    if not ids:
        raise IladBenchError(f"no {cfg.category} objects in split {cfg.split!r} (source {cfg.source or 'any'})")
    out = contact_sheet(load_objects(cfg.category, object_ids=ids, workers=cfg.workers), cfg.out, cfg.columns)
    print(f"wrote {out} ({len(ids)} {cfg.category} objects; left: visual mesh, right: CoACD parts)")
    return 0


def run_import_mesh(cfg: ImportMesh) -> int:
    """Import one mesh and report what was done."""
    from ilad_bench.assets.importing import import_mesh

    res = import_mesh(cfg.file, cfg.category, name=cfg.name, scale=cfg.scale, up=cfg.up, split=cfg.split,
                      force=cfg.force, replace=cfg.replace)
    a = res.asset
    print(res.scale_note)
    print(f"{'replaced' if res.replaced else 'imported'} {a.object_id} ({a.split}, up {res.up}): {res.watertight_method}; "
          f"extents {[round(float(v), 4) for v in a.extents]} m, mass {a.mass_kg:.3f} kg, {a.n_hulls} hulls -> {a.object_dir}")
    return 0


def run_import_shapenet(cfg: ImportShapenet) -> int:
    """Import ShapeNet models; exit 1 if some failed."""
    from ilad_bench.assets.importing import import_shapenet

    assets, failures = import_shapenet(cfg.root, _categories(cfg.category), workers=cfg.workers, progress=True,
                                       replace=cfg.replace)
    print(f"imported {len(assets)} ShapeNet objects ({len(failures)} failed)")
    for oid, msg in sorted(failures.items()):
        print(f"FAILED {oid}: {msg}", file=sys.stderr)
    return 1 if failures else 0


SUBCOMMANDS = {
    "build": (Build, run_build),
    "list": (List, run_list),
    "preview": (Preview, run_preview),
    "import-mesh": (ImportMesh, run_import_mesh),
    "import-shapenet": (ImportShapenet, run_import_shapenet),
}


def main(argv: list[str]) -> int:
    """Parse `ilad-bench assets SUBCOMMAND ...` and run it (SIGTERM stops it as Ctrl-C does)."""
    from ilad_bench.procs import sigterm_as_interrupt

    with sigterm_as_interrupt():
        return run_subcommand("ilad-bench assets", SUBCOMMANDS, argv, doc=__doc__)
