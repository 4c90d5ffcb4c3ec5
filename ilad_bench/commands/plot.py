"""`ilad-bench plot`: learning curves from runs (paper Fig. 5)."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Literal

import tyro

from ilad_bench import paths
from ilad_bench.errors import IladBenchError


@dataclasses.dataclass
class PlotConfig:
    """Plot learning curves on training objects (the harness's evaluation during training)
    against update iterations, mean ± std over seeds per method, one panel per category (as the
    paper's Fig. 5). `--metric return` normalizes returns to the same [0, 1] range per category;
    `--metric success` draws success_at_end as it is, names each method's final success on
    unseen test objects in its legend, and draws untrained reference runs found below --runs
    (the scripted oracle: the task's ceiling) as dashed lines."""

    out: Path
    """Image file to write (.png, .pdf or .svg)."""
    runs: Path | None = None
    """Folder searched for run folders, symlinked folders followed (default: $ILAD_BENCH_RUNS, i.e. runs/)."""
    metric: Literal["return", "success", "test-success", "demo-weight", "demo-advantage-negative"] = "return"
    """What the curves show: normalized return (the paper's Fig. 5), success_at_end on training
    objects, success_at_end on the unseen test objects (test-success: runs made with --set
    harness.test_every=N; the final test's trials, the oracle's ceiling beside it), or a
    diagnostic of the demo terms: the mean weight of the demo pairs (DAPG+PC, ILAD) or the share
    of demo pairs whose learned advantage A_phi is negative (ILAD; 0.5 means A_phi ranks the
    demos no better than chance)."""
    group: Literal["label", "folder"] = "label"
    """What one curve averages: the runs of one method label (split by their profile and
    overrides when those differ, so other settings are never averaged in), or the runs below one
    folder directly under --runs (name the folders of a selection of links, e.g. "paper reach",
    and the legend shows those names)."""
    raw: bool = False
    """Draw raw values, not normalized (returns are min-max normalized per category and figure by
    default, so two such figures do not compare; raw returns do)."""


def main(argv: list[str]) -> int:
    """Write the figure."""
    from ilad_bench.harness import curves

    cfg = tyro.cli(PlotConfig, args=argv, prog="ilad-bench plot")
    root = cfg.runs if cfg.runs is not None else paths.runs_dir()
    data = curves.load_curves(root, cfg.metric, cfg.group)
    for line in data.skipped:
        print(f"warning: {line}", file=sys.stderr)
    if not data.curves:
        raise IladBenchError(f"no learning curves below {root}: run `ilad-bench run` first (metrics.csv per run folder)")
    curves.plot(data, cfg.out, cfg.metric, normalize=False if cfg.raw else None)
    lines = f", {len(data.references)} reference lines" if curves.curve_metric(cfg.metric).with_test else ""
    print(f"wrote {cfg.out} ({len(data.curves)} curves{lines})", file=sys.stderr)
    return 0
