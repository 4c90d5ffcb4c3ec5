"""Executors: run a list of jobs locally (a process pool) or as Ray tasks, with the same job
function (`ilad_bench.harness.job.run_job`) writing to the same run folders."""

from __future__ import annotations

import contextlib
import dataclasses
import os
import sys
import time
from typing import Any

from ilad_bench.errors import IladBenchError
from ilad_bench.harness.common import fmt_s
from ilad_bench.harness.job import Job, lost_job, run_job
from ilad_bench.procs import WorkerDied, imap_unordered

EXECUTORS = ("local", "ray")


class SweepProgress:
    """Plain lines for the sweep: jobs finished, skipped, failed and the time left."""

    def __init__(self, total: int, stream: Any = None):
        self.total, self.stream = total, stream or sys.stderr
        self.t0 = time.monotonic()
        self.done = self.skipped = self.failed = 0
        self.results: list[dict[str, Any]] = []

    def add(self, res: dict[str, Any]) -> None:
        """Record one finished job and print the sweep line."""
        self.results.append(res)
        status = res.get("status")
        if status == "skipped":
            self.skipped += 1
        elif status == "failed":
            self.failed += 1
        else:
            self.done += 1
        finished = self.done + self.skipped + self.failed
        ran = self.done + self.failed
        elapsed = time.monotonic() - self.t0
        left = ""
        if ran and finished < self.total:
            left = f", ~{fmt_s(elapsed / ran * (self.total - finished))} left"
        extra = f" success_at_end {res['success_at_end']:.2f}" if "success_at_end" in res else ""
        if status == "failed":
            extra = f" FAILED: {res.get('error')}"
        print(f"[jobs {finished}/{self.total}: {self.done} done, {self.skipped} skipped, {self.failed} failed; "
              f"{fmt_s(elapsed)} elapsed{left}] {res.get('job')} {status}{extra}", file=self.stream, flush=True)


def default_workers() -> int:
    """Worker processes for the local executor: one per CPU core."""
    return max(1, os.cpu_count() or 1)


def run_local(jobs: list[Job], workers: int | None = None, progress: SweepProgress | None = None) -> list[dict[str, Any]]:
    """Run `jobs` in `workers` spawn processes (`procs.imap_unordered`; default: the CPU count,
    at most one per job; they die with this process, and an interrupt terminates them); with
    one worker, in this process. A job whose process dies (kill -9, out of memory, a crash in
    the simulator) is reported failed and the sweep goes on; it resumes from its newest
    checkpoint on the next run."""
    progress = progress or SweepProgress(len(jobs))
    workers = min(workers or default_workers(), max(1, len(jobs)))
    cores = max(1, default_workers() // workers)  # each job's share of the machine
    jobs = [dataclasses.replace(job, cores=cores) for job in jobs]
    with contextlib.closing(imap_unordered(run_job, jobs, workers)) as results:
        for job, res in results:
            progress.add(lost_job(job, res) if isinstance(res, WorkerDied) else res)
    return progress.results


def run_ray(jobs: list[Job], address: str | None = None, cpus_per_job: float = 1.0,
            progress: SweepProgress | None = None) -> list[dict[str, Any]]:
    """Run `jobs` as Ray tasks: on the cluster at `address` ("auto" for the one `ray start`
    made on this machine, or "ray://host:10001"), or on a new local instance when None. Run
    folders must be on storage every node sees (`--out`)."""
    try:
        import ray
    except ImportError as e:
        raise IladBenchError('the ray executor needs Ray: pip install "ilad-bench[ray]"') from e
    progress = progress or SweepProgress(len(jobs))
    env_vars = {k: os.environ[k] for k in ("PYTHONPATH", "ILAD_BENCH_CACHE", "ILAD_BENCH_DEMOS", "ILAD_BENCH_ASSETS",
                                          "MS_SKIP_ASSET_DOWNLOAD_PROMPT") if k in os.environ}
    started_here = not ray.is_initialized()
    if started_here:
        kwargs: dict[str, Any] = {"runtime_env": {"env_vars": env_vars}, "log_to_driver": True}
        if address:
            kwargs["address"] = address
        else:
            kwargs["include_dashboard"] = False
        ray.init(**kwargs)
    try:
        remote = ray.remote(num_cpus=cpus_per_job, max_retries=0)(run_job)
        pending = {remote.remote(job): job for job in jobs}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                job = pending.pop(ref)
                try:
                    progress.add(ray.get(ref))
                except Exception as e:  # noqa: BLE001 - a lost worker fails its job only
                    progress.add({"job": job.name, "status": "failed", "error": f"{type(e).__name__}: {e}"})
    finally:
        if started_here:
            ray.shutdown()
    return progress.results


def run_jobs(jobs: list[Job], executor: str = "local", workers: int | None = None,
             ray_address: str | None = None) -> list[dict[str, Any]]:
    """Run `jobs` with the named executor and return one summary per job."""
    if executor == "local":
        return run_local(jobs, workers)
    if executor == "ray":
        return run_ray(jobs, ray_address)
    from ilad_bench.errors import unknown_choice

    raise unknown_choice("executor", executor, EXECUTORS)
