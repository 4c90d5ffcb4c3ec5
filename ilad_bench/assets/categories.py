"""The committed category spec (`assets/categories.toml`): densities, size ranges, split sizes,
ShapeNet synsets and the processing parameters (CoACD, surface samples, remeshing)."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path
from typing import Any

from ilad_bench import paths
from ilad_bench.errors import IladBenchError, unknown_choice

#: The five object categories of the paper (ILAD, Sec. 5.1), in the paper's table order.
CATEGORIES: tuple[str, ...] = ("bottle", "remote", "mug", "can", "camera")

SPLITS: tuple[str, ...] = ("train", "test")


@dataclasses.dataclass(frozen=True)
class CategorySpec:
    """One category's physical and split parameters."""

    name: str
    density: float
    """Effective density of the solid mesh, kg/m^3."""
    synset: str
    """ShapeNetCore v2 synset id."""
    n_train: int
    n_test: int
    typical_size: float
    """Typical largest extent (m), used to guess the units of imported meshes."""
    size: dict[str, tuple[float, float]]
    """Named size ranges (m) the generator draws from."""


@dataclasses.dataclass(frozen=True)
class BuildSpec:
    """Processing parameters shared by all categories."""

    root_seed: int
    n_points: int
    points_seed: int
    coacd: dict[str, Any]
    watertight: dict[str, Any]


def spec_file() -> Path:
    """Path of the category spec file."""
    return paths.assets_dir() / "categories.toml"


def _load() -> dict[str, Any]:
    f = spec_file()
    if not f.exists():
        raise IladBenchError(f"category spec {f} is missing; restore it from git (assets/categories.toml)")
    with open(f, "rb") as fh:
        return tomllib.load(fh)


def check_category(category: str) -> str:
    """Return `category` if known, else raise an error listing the known ones."""
    if category not in CATEGORIES:
        raise unknown_choice("category", category, CATEGORIES)
    return category


def category_spec(category: str) -> CategorySpec:
    """The spec of one category."""
    check_category(category)
    raw = _load()["categories"][category]
    size = {k: (float(v[0]), float(v[1])) for k, v in raw["size"].items()}
    return CategorySpec(
        name=category,
        density=float(raw["density"]),
        synset=str(raw["synset"]),
        n_train=int(raw["n_train"]),
        n_test=int(raw["n_test"]),
        typical_size=float(raw["typical_size"]),
        size=size,
    )


def build_spec() -> BuildSpec:
    """The processing parameters."""
    raw = _load()["build"]
    return BuildSpec(
        root_seed=int(raw["root_seed"]),
        n_points=int(raw["n_points"]),
        points_seed=int(raw["points_seed"]),
        coacd=dict(raw["coacd"]),
        watertight=dict(raw["watertight"]),
    )
