"""The production CheckpointStore and Logger a job hands its method (`ilad_bench.api`); low in the
stack (docs/architecture.md, "Layers") because the harness and the learning core's
`local_context` both write run folders with them.

Checkpoints are `checkpoints/ckpt_<iteration>.pt`, each written atomically, where `iteration`
is the number of finished iterations: a method reports iteration k (counting from 0) with
`ctx.report(k, ...)` and then may save checkpoint k + 1, from which a resumed run continues with
iteration k + 1. `latest()` returns
the newest one that loads, skipping (with a warning) a damaged newest file. Besides the method's
state, every checkpoint carries the harness's part (`HARNESS_KEY`): the RNG states of torch,
numpy and `ctx.rng`, and the training wall time so far, so a resumed job continues the same
random streams and reports the full wall time.

Metrics go to `metrics.csv` and `metrics.parquet` (wide: one row per iteration, one column per
scalar), rewritten atomically every few seconds and before every checkpoint, so the metrics on
disk always reach at least the newest checkpoint; and to TensorBoard under `tb/`.
"""

from __future__ import annotations

import math
import re
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from ilad_bench.errors import IladBenchError
from ilad_bench.io import atomic_path, atomic_torch_save, sha256_file

HARNESS_KEY = "__ilad_bench_harness__"
_CKPT_RE = re.compile(r"^ckpt_(\d+)\.pt$")


def append_log(run_dir: Path, message: str) -> None:
    """Append `message` to the run folder's log.txt, after a timestamp (what `MetricsLogger.info`
    keeps, and the harness's record of a failure)."""
    with open(Path(run_dir) / "log.txt", "a", encoding="utf-8") as f:
        f.write(time.strftime("%Y-%m-%dT%H:%M:%S ") + message + "\n")


class MetricsLogger:
    """Scalars to CSV/Parquet (atomic rewrites) and TensorBoard; messages to stderr and log.txt."""

    def __init__(self, run_dir: Path, *, prefix: str = "", resume_after: int | None = None, flush_every_s: float = 5.0,
                 rows: dict[int, dict[str, float]] | None = None):
        """Open the logs of `run_dir`. With `resume_after=k`, rows and TensorBoard events of
        iterations after k (logged by a killed attempt past its last checkpoint) are dropped.
        `rows`: the rows a checkpoint was saved with (`FileCheckpointStore.save` keeps them);
        given, they replace metrics.csv's rows up to k, so a damaged metrics file is rewritten from
        the checkpoint instead of being parsed."""
        self.run_dir = Path(run_dir)
        self.prefix = prefix
        self.flush_every_s = flush_every_s
        self._rows: dict[int, dict[str, float]] = {}
        self._last_flush = 0.0
        self._dirty = False
        csv = self.run_dir / "metrics.csv"
        dropped = False
        if rows is not None:
            self._rows = {int(k): dict(v) for k, v in rows.items() if resume_after is None or int(k) <= resume_after}
            dropped = True  # rewrite the files from the checkpoint's rows
        elif csv.exists():
            for step, row in read_metrics(csv).items():
                if resume_after is None or step <= resume_after:
                    self._rows[step] = row
                else:
                    dropped = True
        self._tb = None
        self._tb_purge = None if resume_after is None else resume_after + 1
        if dropped:
            self._dirty = True
            self.flush()

    def _writer(self) -> Any:
        if self._tb is None:
            from torch.utils.tensorboard import SummaryWriter

            self._tb = SummaryWriter(log_dir=str(self.run_dir / "tb"), purge_step=self._tb_purge)
        return self._tb

    def scalars(self, step: int, values: dict[str, float]) -> None:
        """Record `values` at iteration `step` (merged with earlier values of the same step)."""
        row = self._rows.setdefault(int(step), {})
        writer = self._writer()
        for k, v in values.items():
            try:
                fv = float(v)
            except (TypeError, ValueError):
                continue
            row[k] = fv
            writer.add_scalar(k, fv, int(step))
        self._dirty = True
        if time.monotonic() - self._last_flush > self.flush_every_s:
            self.flush()

    def info(self, message: str) -> None:
        """Print a human message (prefixed with the job) and keep it in log.txt."""
        print(f"{self.prefix}{message}", file=sys.stderr, flush=True)
        append_log(self.run_dir, message)

    def flush(self) -> None:
        """Rewrite metrics.csv and metrics.parquet atomically; flush TensorBoard."""
        self._last_flush = time.monotonic()
        if self._tb is not None:
            self._tb.flush()
        if not self._dirty:
            return
        import pandas as pd

        df = pd.DataFrame.from_dict(self._rows, orient="index").sort_index()
        df.index.name = "iteration"
        with atomic_path(self.run_dir / "metrics.csv") as tmp:
            df.to_csv(tmp)
        with atomic_path(self.run_dir / "metrics.parquet") as tmp:
            df.to_parquet(tmp)
        self._dirty = False

    def rows(self) -> dict[int, dict[str, float]]:
        """A copy of every row logged so far ({iteration: {name: value}})."""
        return {k: dict(v) for k, v in self._rows.items()}

    def close(self) -> None:
        """Flush everything and close TensorBoard."""
        self.flush()
        if self._tb is not None:
            self._tb.close()
            self._tb = None


def read_metrics(path: Path) -> dict[int, dict[str, float]]:
    """Read a metrics.csv into {iteration: {name: value}} (NaN cells left out)."""
    import pandas as pd

    df = pd.read_csv(path, index_col="iteration")
    out: dict[int, dict[str, float]] = {}
    for step, row in df.iterrows():
        out[int(step)] = {k: float(v) for k, v in row.items() if not (isinstance(v, float) and math.isnan(v))}
    return out


class FileCheckpointStore:
    """Atomic checkpoints in `run_dir/checkpoints`, newest `keep` kept."""

    def __init__(self, run_dir: Path, *, keep: int = 2, rng: np.random.Generator | None = None,
                 logger: MetricsLogger | None = None, elapsed_s: float = 0.0, curve_s: float = 0.0):
        """`rng` is the job's `ctx.rng` (saved and restored with the checkpoints); `logger` is
        flushed before each save; `elapsed_s` is the training time of earlier attempts and
        `curve_s` the part of it spent in learning-curve evaluations."""
        self.dir = Path(run_dir) / "checkpoints"
        self.keep = max(1, int(keep))
        self.rng = rng
        self.logger = logger
        self.elapsed_before = elapsed_s
        self.curve_s = float(curve_s)  # grows with add_curve_time; saved with each checkpoint
        self._t0 = time.monotonic()

    def elapsed_s(self) -> float:
        """Training wall time so far, over all attempts."""
        return self.elapsed_before + time.monotonic() - self._t0

    def add_curve_time(self, seconds: float) -> None:
        """Count `seconds` of a learning-curve evaluation (part of `elapsed_s`, reported apart)."""
        self.curve_s += float(seconds)

    def iterations(self) -> list[int]:
        """Iterations that have a checkpoint file, oldest first."""
        if not self.dir.exists():
            return []
        its = [int(m.group(1)) for p in self.dir.iterdir() if (m := _CKPT_RE.match(p.name))]
        return sorted(its)

    def path(self, iteration: int) -> Path:
        """File of the checkpoint of `iteration`."""
        return self.dir / f"ckpt_{iteration:08d}.pt"

    def save(self, iteration: int, state: dict[str, Any]) -> Path:
        """Save `state` for `iteration` atomically (with the harness's RNG states and wall time)."""
        import torch

        if self.logger is not None:
            self.logger.flush()
        payload = dict(state)
        payload[HARNESS_KEY] = {
            "iteration": int(iteration),
            "metrics": None if self.logger is None else self.logger.rows(),
            "elapsed_s": self.elapsed_s(),
            "curve_s": self.curve_s,
            "torch_rng": torch.get_rng_state(),
            "numpy_rng": np.random.get_state(),
            "ctx_rng": None if self.rng is None else self.rng.bit_generator.state,
        }
        path = self.path(int(iteration))
        atomic_torch_save(payload, path)
        for old in self.iterations()[: -self.keep]:
            self.path(old).unlink(missing_ok=True)
        return path

    @staticmethod
    def _read(path: Path) -> dict[str, Any]:
        """The payload dict of checkpoint file `path`; ValueError naming why it cannot be read
        (torch's error, or not a dict)."""
        import torch

        try:
            payload = torch.load(path, map_location="cpu", weights_only=False)
        except Exception as e:  # noqa: BLE001 - any unreadable file: the caller decides
            raise ValueError(f"{type(e).__name__}: {e}") from e
        if not isinstance(payload, dict):
            raise ValueError("not a dict")
        return payload

    def load_latest(self) -> tuple[int, dict[str, Any], dict[str, Any]] | None:
        """(iteration, method state, harness part) of the newest loadable checkpoint, or None."""
        for it in reversed(self.iterations()):
            path = self.path(it)
            try:
                payload = self._read(path)
            except ValueError as e:  # any unreadable file is skipped
                warnings.warn(f"skipping damaged checkpoint {path}: {e}", stacklevel=2)
                continue
            harness = payload.pop(HARNESS_KEY, {}) or {}
            return it, payload, harness
        return None

    def load(self, iteration: int) -> dict[str, Any]:
        """Method state of the checkpoint of `iteration`; a missing or unreadable one is an error
        (a missing one lists the iterations this run still has)."""
        path = self.path(int(iteration))
        if not path.is_file():
            have = ", ".join(map(str, self.iterations())) or "none"
            raise IladBenchError(
                f"{self.dir} has no checkpoint of iteration {iteration} (it has {have}); "
                "a run keeps its newest harness.keep_checkpoints: train with --set harness.keep_checkpoints=N to keep more")
        try:
            payload = self._read(path)
        except ValueError as e:
            raise IladBenchError(f"{path} is unreadable or damaged ({e}); it cannot be evaluated") from e
        payload.pop(HARNESS_KEY, None)
        return payload

    def fingerprint(self, iteration: int) -> dict[str, str]:
        """{"checkpoint": file name, "sha256": content hash} of the checkpoint of `iteration`
        (what train_done.json pins as the run's final policy)."""
        path = self.path(int(iteration))
        return {"checkpoint": path.name, "sha256": sha256_file(path)}

    def load_finished(self, done: dict[str, Any]) -> tuple[int, dict[str, Any]]:
        """(iteration, method state) of the checkpoint a finished run's train_done.json pins,
        verified by its hash; a damaged or missing one is an error, never silently replaced by
        an older checkpoint (folders from before the pin: the newest loadable checkpoint)."""
        if "sha256" not in done:
            found = self.load_latest()
            if found is None:
                raise IladBenchError(f"{self.dir} holds no loadable checkpoint")
            return found[0], found[1]
        path = self.dir / str(done["checkpoint"])
        if not path.is_file():
            raise IladBenchError(f"{path}, the checkpoint this run finished with, is missing; delete the run folder to retrain it")
        if sha256_file(path) != done["sha256"]:
            raise IladBenchError(f"{path}, the checkpoint this run finished with, is damaged (its SHA-256 differs from "
                                 "train_done.json's); delete the run folder to retrain it")
        try:
            payload = self._read(path)
        except ValueError as e:  # the hash matched, so torch (or the file's maker) is the cause
            raise IladBenchError(f"{path}, the checkpoint this run finished with, cannot be read ({e})") from e
        payload.pop(HARNESS_KEY, None)
        return int(done["iteration"]), payload

    def latest(self, restore_rng: bool = True) -> tuple[int, dict[str, Any]] | None:
        """Newest loadable checkpoint as (iteration, state), or None. This is how a method resumes:
        by default it also restores the torch, numpy and `ctx.rng` states saved with it."""
        import torch

        found = self.load_latest()
        if found is None:
            return None
        it, state, harness = found
        if restore_rng and harness:
            if harness.get("torch_rng") is not None:
                torch.set_rng_state(harness["torch_rng"])
            if harness.get("numpy_rng") is not None:
                np.random.set_state(harness["numpy_rng"])
            if self.rng is not None and harness.get("ctx_rng") is not None:
                self.rng.bit_generator.state = harness["ctx_rng"]
        return it, state
