"""A minimal local `MethodContext` for tests and `ilad-bench bench methods`: the harness's
checkpoint store and an in-memory logger. The harness (`ilad_bench.harness.job`) builds the
production context with run folders, metrics files and evaluation; this is only what running a
method outside the harness needs."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np
import torch

from ilad_bench.api import Agent, DemoDataset, MethodContext, TaskFactory
from ilad_bench.checkpoints import FileCheckpointStore


class ListLogger:
    """`ilad_bench.api.Logger` that keeps everything in memory (tests, benchmarks)."""

    def __init__(self, echo: bool = False) -> None:
        self.rows: list[tuple[int, dict[str, float]]] = []
        self.messages: list[str] = []
        self.echo = echo

    def scalars(self, step: int, values: dict[str, float]) -> None:
        """Record one row of scalars."""
        self.rows.append((step, dict(values)))

    def info(self, message: str) -> None:
        """Record (and optionally print) a message."""
        self.messages.append(message)
        if self.echo:
            print(message, flush=True)


def local_context(
    task: TaskFactory,
    run_dir: str | Path,
    seed: int = 0,
    *,
    load_demos: Callable[[], DemoDataset] | None = None,
    device: str = "cpu",
    logger: ListLogger | None = None,
    on_report: Callable[[int, dict[str, float], Agent], None] | None = None,
) -> MethodContext:
    """A `MethodContext` whose report() logs the metrics to `logger` (and calls `on_report`)."""
    run_dir = Path(run_dir)
    logger = logger or ListLogger()
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)

    def report(it: int, metrics: dict[str, float], agent: Agent) -> None:
        logger.scalars(it, metrics)
        if on_report is not None:
            on_report(it, metrics, agent)

    return MethodContext(
        task=task,
        seed=seed,
        rng=rng,
        logger=logger,
        checkpoints=FileCheckpointStore(run_dir, rng=rng),
        run_dir=run_dir,
        load_demos=load_demos,
        report=report,
        device=device,
    )
