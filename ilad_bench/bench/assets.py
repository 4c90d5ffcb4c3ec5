"""`ilad-bench bench assets`: a cold build of all categories into a temporary cache with N
workers, then a warm rebuild (every object verified against its recorded hashes). Prints both
times with the machine (cores, CPU model, load)."""

from __future__ import annotations

import dataclasses
import os
import tempfile
import time
from pathlib import Path

import tyro

from ilad_bench.assets.categories import CATEGORIES, check_category
from ilad_bench.harness import provenance


@dataclasses.dataclass
class BenchAssets:
    """Cold build, then warm rebuild, of the object sets in a temporary cache."""

    category: tuple[str, ...] = ()
    """Categories (default: all five)."""
    split: str = "all"
    """Split to build: train, test or all."""
    limit: int | None = None
    """At most this many objects per category."""
    workers: int = 2
    """Parallel worker processes."""
    keep: str | None = None
    """Build into this folder (kept) instead of a temporary one."""


def main(argv: list[str]) -> int:
    """Run the benchmark and print its figures."""
    cfg = tyro.cli(BenchAssets, args=argv, prog="ilad-bench bench assets")
    from ilad_bench.assets.store import build_many, recipes

    cats = [check_category(c) for c in cfg.category] if cfg.category else list(CATEGORIES)
    with tempfile.TemporaryDirectory(prefix="ilad-bench-assets-") as tmp:
        cache = Path(cfg.keep) if cfg.keep else Path(tmp)
        old = os.environ.get("ILAD_BENCH_CACHE")
        os.environ["ILAD_BENCH_CACHE"] = str(cache)
        try:
            todo = []
            for c in cats:
                rs = recipes(c, cfg.split, "procedural")
                todo += rs[: cfg.limit] if cfg.limit is not None else rs
            load0 = os.getloadavg()
            t0 = time.perf_counter()
            ok, failures, _ = build_many(todo, workers=cfg.workers, progress=True)
            cold = time.perf_counter() - t0
            t0 = time.perf_counter()
            ok2, failures2, redone = build_many(todo, workers=1)
            warm = time.perf_counter() - t0
            load1 = os.getloadavg()
        finally:
            if old is None:
                os.environ.pop("ILAD_BENCH_CACHE", None)
            else:
                os.environ["ILAD_BENCH_CACHE"] = old
    rebuilt = sum(1 for r in redone.values() if r)
    print(f"machine     {os.cpu_count()} cores ({len(os.sched_getaffinity(0))} usable), {provenance.cpu_model() or 'unknown'}")
    print(f"load        1/5/15-min load average {load0[0]:.2f}/{load0[1]:.2f}/{load0[2]:.2f} before, {load1[0]:.2f}/{load1[1]:.2f}/{load1[2]:.2f} after")
    print(f"objects     {len(todo)} ({', '.join(cats)}; split {cfg.split}), {len(failures)} failed")
    print(f"cold build  {cold:.1f} s with {cfg.workers} workers ({cold / max(len(todo), 1):.2f} s/object)")
    print(f"warm build  {warm:.2f} s (1 process; {rebuilt} objects rebuilt, {len(failures2)} failed)")
    for oid, msg in sorted(failures.items()):
        print(f"FAILED {oid}: {msg}")
    return 1 if failures or failures2 else 0
