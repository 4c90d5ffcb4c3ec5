"""GPU check of demo generation (issue 4), for a machine with a CUDA GPU; run by
`scripts/gpu_check.sh` after the task checks, or alone:

    python -m ilad_bench.bench.gpu_demos --attempts 2            # physx_cuda candidates
    python -m ilad_bench.bench.gpu_demos --attempts 1 --dry-run  # the same code on one physx_cpu scene

First compares the batched GPU rollout of a few candidates from a reset state (hand in free
space) with the CPU rollout of the same candidates (keypoints should agree to a few mm: same
task physics, different PhysX backends), then makes `--attempts` demo attempts at the chosen
profile (default: paper, 200 candidates = 200 GPU scenes) and prints each attempt's status,
steps and seconds, and demos per hour. Exits non-zero when an attempt raises or the rollouts
disagree by more than `--tolerance`.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
import time
from pathlib import Path
from typing import Literal

import numpy as np
import tyro


@dataclasses.dataclass
class DemoGPUCheck:
    """Time demo attempts with CEM candidates batched on the GPU."""

    category: str = "bottle"
    """Object category."""
    attempts: int = 2
    """Demo attempts to make."""
    profile: Literal["smoke", "quick", "paper"] = "paper"
    """Demo profile (paper: 200 samples = 200 GPU scenes)."""
    seed: int = 1000
    """Base seed of the attempts (the demo benchmark's)."""
    compare: int = 16
    """Candidates to roll out on both backends before the attempts (0: skip)."""
    tolerance: float = 0.005
    """Largest keypoint difference (m) allowed between the GPU and CPU rollouts."""
    dry_run: bool = False
    """No GPU needed: the same code (`GPURolloutSim`) on a one-scene physx_cpu planning env."""


def compare_backends(worker, n: int, seed: int) -> float:
    """Max keypoint difference (m) between the worker's batched rollout and the lean CPU
    rollout of the same `n` random candidates from a reset state."""
    from ilad_bench.demos.sim import CPURolloutSim, make_task_env

    u = worker.env.unwrapped
    worker.env.reset(seed=seed)
    state = u.get_state_dict()
    rng = np.random.default_rng(seed)
    seqs = np.clip(0.5 * rng.standard_normal((n, worker.cem_cfg.horizon, 22)), -1.0, 1.0)
    kp_gpu, _ = worker.sim.rollout(state, seqs)
    plan = make_task_env(worker.spec.category, worker.ids, worker.spec.split, obs_mode="none", reward_mode="none")
    try:
        kp_cpu, _ = CPURolloutSim(plan).rollout(state, seqs)
    finally:
        plan.close()
    return float((kp_gpu - kp_cpu).norm(dim=-1).max())


def main(argv: list[str] | None = None) -> int:
    """Run the check; 0 when every attempt ran and the backends agree."""
    from ilad_bench.demos.generate import DemoSpec, DemoWorker
    from ilad_bench.errors import IladBenchError

    cfg = tyro.cli(DemoGPUCheck, args=argv, description=__doc__)
    os.environ.setdefault("MS_SKIP_ASSET_DOWNLOAD_PROMPT", "1")
    backend = "physx_cpu" if cfg.dry_run else "physx_cuda"
    spec = DemoSpec(cfg.category, cfg.attempts, profile=cfg.profile, seed=cfg.seed, backend=backend)
    t0 = time.perf_counter()
    try:
        worker = DemoWorker(spec)
    except IladBenchError as e:
        print(f"demos gpu_check: error: {e}", flush=True)
        return 2
    print(f"demos gpu_check: backend {backend}, profile {cfg.profile}, {worker.cem_cfg.samples} candidates per CEM iteration, "
          f"workers built in {time.perf_counter() - t0:.1f} s", flush=True)
    if cfg.dry_run:
        from ilad_bench.demos.sim import GPURolloutSim

        worker.sim = GPURolloutSim(worker.env, 1, backend="physx_cpu")
    rc = 0
    try:
        if cfg.compare:
            d = compare_backends(worker, cfg.compare, cfg.seed)
            ok = d <= cfg.tolerance
            rc |= 0 if ok else 1
            print(f"{backend} batched vs CPU lean rollout of {cfg.compare} candidates: max keypoint difference {d * 1000:.2f} mm "
                  f"({'ok' if ok else 'FAIL'}, tolerance {cfg.tolerance * 1000:.1f} mm)", flush=True)
        parts = Path(tempfile.mkdtemp(prefix="demos-gpu-check-"))
        n_ok, wall = 0, 0.0
        for i in range(cfg.attempts):
            rec = worker.attempt(i, parts)
            wall += rec["seconds"]
            n_ok += rec["status"] == "ok"
            builds = getattr(worker.sim, "builds", 0)
            print(f"attempt {i}: {rec['status']} {rec.get('reason', '')} steps {rec.get('steps')} cost {rec.get('cost', float('nan')):.4f} "
                  f"wall {rec['seconds']:.1f} s (rollouts {rec.get('plan_seconds', 0.0):.1f} s) cpu {rec['cpu_seconds']:.1f} s "
                  f"planning-env builds so far {builds}", flush=True)
            if "Error" in rec.get("reason", ""):
                rc |= 1
        print(f"demos/h (wall, this process): {n_ok / max(wall, 1e-9) * 3600:.1f} ({n_ok} of {cfg.attempts} attempts reached delta "
              f"in {wall:.1f} s)", flush=True)
    finally:
        worker.close()
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
