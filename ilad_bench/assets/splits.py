"""Train/test splits of the procedural objects: deterministic from one root seed, disjoint,
recorded in committed manifests `assets/splits/{category}.json` (split sizes as the paper's,
ILAD Sec. 5.1: 40 train per category; 36/24/19/36/39 test)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ilad_bench import paths
from ilad_bench.assets.categories import CATEGORIES, build_spec, category_spec, check_category
from ilad_bench.errors import IladBenchError
from ilad_bench.io import atomic_write_json, read_json


def manifest_path(category: str) -> Path:
    """Path of the committed split manifest of `category`."""
    return paths.assets_dir() / "splits" / f"{check_category(category)}.json"


def make_manifest(category: str, root_seed: int | None = None) -> dict[str, Any]:
    """Compute the manifest of `category` from the root seed: ids `{category}-{index:03d}`, a
    per-object generator seed, and the split of each id (a seeded permutation)."""
    spec = category_spec(category)
    root = build_spec().root_seed if root_seed is None else int(root_seed)
    cat_idx = CATEGORIES.index(category)
    n = spec.n_train + spec.n_test
    seeds = [int(np.random.SeedSequence(root, spawn_key=(cat_idx, i)).generate_state(1, np.uint32)[0]) for i in range(n)]
    perm = np.random.default_rng([root, cat_idx]).permutation(n)
    train = set(int(i) for i in perm[: spec.n_train])
    objects = [
        {"object_id": f"{category}-{i:03d}", "seed": seeds[i], "split": "train" if i in train else "test"}
        for i in range(n)
    ]
    return {"category": category, "root_seed": root, "n_train": spec.n_train, "n_test": spec.n_test, "objects": objects}


def write_manifests() -> list[Path]:
    """(Re)write every category's manifest from the root seed (maintainers only)."""
    out = []
    for c in CATEGORIES:
        atomic_write_json(manifest_path(c), make_manifest(c))
        out.append(manifest_path(c))
    return out


def read_manifest(category: str) -> dict[str, Any]:
    """Read the committed manifest of `category`."""
    p = manifest_path(category)
    if not p.exists():
        raise IladBenchError(f"split manifest {p} is missing; restore it from git or regenerate it with "
                             "`python -c 'from ilad_bench.assets.splits import write_manifests; write_manifests()'`")
    return read_json(p)
