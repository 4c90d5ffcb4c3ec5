"""Where the suite reads and writes. Each location can be moved with an environment variable,
read at call time (no module-level state), so tests and sweeps can point them elsewhere."""

from __future__ import annotations

import os
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent


def _env_path(var: str, default: Path) -> Path:
    value = os.environ.get(var)
    return Path(value).expanduser().resolve() if value else default


def assets_dir() -> Path:
    """Committed category specs and split manifests (`ILAD_BENCH_ASSETS`, default `assets/`)."""
    return _env_path("ILAD_BENCH_ASSETS", REPO_ROOT / "assets")


def cache_dir() -> Path:
    """Generated meshes, hulls, samples, thumbnails (`ILAD_BENCH_CACHE`, default `assets/cache/`)."""
    return _env_path("ILAD_BENCH_CACHE", REPO_ROOT / "assets" / "cache")


def runs_dir() -> Path:
    """Run folders of `ilad-bench run` (`ILAD_BENCH_RUNS`, default `runs/`)."""
    return _env_path("ILAD_BENCH_RUNS", REPO_ROOT / "runs")


def demos_dir() -> Path:
    """Demonstration datasets (`ILAD_BENCH_DEMOS`, default `demos/`)."""
    return _env_path("ILAD_BENCH_DEMOS", REPO_ROOT / "demos")


def leaderboard_dir() -> Path:
    """Committed results and the generated leaderboard table."""
    return REPO_ROOT / "leaderboard"
