"""Shared test setup.

Assets are content-addressed, so tests share the real asset cache (assets/cache/, or
ILAD_BENCH_CACHE): a fresh clone builds the few objects the tests use once. Runs and demos
that tests make go to a per-session temporary folder unless a test picks its own.
"""

from __future__ import annotations

import os

import pytest

from ilad_bench.numerics import pin_cpu_numerics

os.environ.setdefault("MS_SKIP_ASSET_DOWNLOAD_PROMPT", "1")
pin_cpu_numerics()  # as the `ilad-bench` command does: tests see the numbers users get


@pytest.fixture(scope="session", autouse=True)
def _isolated_outputs(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Point run and demo folders at a temporary directory for the whole test session."""
    base = tmp_path_factory.mktemp("ilad-outputs")
    os.environ.setdefault("ILAD_BENCH_RUNS", str(base / "runs"))
    os.environ.setdefault("ILAD_BENCH_DEMOS", str(base / "demos"))


def vulkan_available() -> bool:
    """True when SAPIEN can create a render device (camera observations)."""
    from ilad_bench.devices import vulkan_status

    return vulkan_status()[0]
