"""`ilad-bench plot`: learning curves from runs (paper Fig. 5)."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import tyro

from ilad_bench import paths
from ilad_bench.errors import IladBenchError


@dataclasses.dataclass
class PlotConfig:
    """Plot learning curves: return on training objects (the harness's evaluation during
    training) against update iterations, mean ± std over seeds per method, normalized to the
    same [0, 1] range per category, one panel per category (as the paper's Fig. 5)."""

    out: Path
    """Image file to write (.png, .pdf or .svg)."""
    runs: Path | None = None
    """Folder searched for run folders (default: $ILAD_BENCH_RUNS, i.e. runs/)."""


def main(argv: list[str]) -> int:
    """Write the figure."""
    from ilad_bench.harness import curves

    cfg = tyro.cli(PlotConfig, args=argv, prog="ilad-bench plot")
    root = cfg.runs if cfg.runs is not None else paths.runs_dir()
    found, skipped = curves.load_curves(root)
    for line in skipped:
        print(f"warning: {line}", file=sys.stderr)
    if not found:
        raise IladBenchError(f"no learning curves below {root}: run `ilad-bench run` first (metrics.csv per run folder)")
    curves.plot(curves.summarize(found), cfg.out)
    print(f"wrote {cfg.out} ({len(found)} curves)", file=sys.stderr)
    return 0
