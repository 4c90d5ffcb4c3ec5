"""`ilad-bench table`: the paper's tables from finished runs."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Literal

import tyro

from ilad_bench import paths


@dataclasses.dataclass
class TableConfig:
    """Print Tab. 1 (main), Tab. 2 (ablation), Tab. 3 (demo quality) or the T sweep from the
    finished run folders below --runs: success on unseen objects, mean ± std over seeds with the
    number of seeds, IQM with 95% stratified-bootstrap intervals and the probability of
    improvement between rows. Unfinished or corrupt run folders are skipped with a warning."""

    runs: Path | None = None
    """Folder searched for run folders, symlinked folders followed (default: $ILAD_BENCH_RUNS, i.e. runs/)."""
    table: Literal["main", "ablation", "demo-quality", "t-sweep"] = "main"
    """Which table: main (Tab. 1), ablation (Tab. 2), demo-quality (Tab. 3), t-sweep (supplementary)."""
    format: Literal["markdown", "latex", "csv"] = "markdown"
    """Output format."""
    metric: Literal["success_at_end", "success_once", "lifted_at_end"] = "success_at_end"
    """success_at_end (the paper's: object within 0.1 of the goal at the end), success_once, or
    lifted_at_end (graded: object held 1.5 cm above its resting height at the end; not in the paper)."""
    with_paper: bool = False
    """Put the paper's numbers beside ours (ours / paper), listing the paper's rows we lack."""
    reps: int = 2000
    """Bootstrap replicates for the IQM intervals."""


def main(argv: list[str]) -> int:
    """Print the table."""
    from ilad_bench.harness import results, tables

    cfg = tyro.cli(TableConfig, args=argv, prog="ilad-bench table")
    root = cfg.runs if cfg.runs is not None else paths.runs_dir()
    found, skipped = results.collect(root)
    for line in skipped:
        print(f"warning: {line}", file=sys.stderr)
    t = tables.build(found, table=cfg.table, metric=cfg.metric, reps=cfg.reps, paper_rows=cfg.with_paper)
    sys.stdout.write(tables.render(t, cfg.format, cfg.with_paper))
    return 0
