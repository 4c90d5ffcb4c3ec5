"""`ilad-bench bench demos`: per category, the valid-grasp rate of the synthesized grasps the
demos used, the demo reach rate (share of attempts reaching delta), the median object
displacement during the reach, throughput in demos per hour, and where the time goes (grasp
synthesis + validation, candidate rollouts, the rest). Generates into a fresh folder each run
(grasps are cached in the asset cache: pass --cold-grasps to time their synthesis as well)."""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import shutil
import tempfile
import time
from pathlib import Path
from typing import Literal

import numpy as np
import tyro


@dataclasses.dataclass
class DemoBench:
    """Measure demo generation."""

    category: tuple[str, ...] = ("bottle",)
    """Categories to measure."""
    num: int = 10
    """Demos to make per category."""
    profile: Literal["smoke", "quick", "paper"] = "paper"
    """Demo profile (paper: 200 samples, 10 elites, horizon 5, 3 CEM iterations)."""
    planner: Literal["cem", "rrt"] = "cem"
    """Planner."""
    workers: int = 2
    """Worker processes."""
    seed: int = 1000
    """Base seed of the attempts (differs from the default datasets')."""
    cold_grasps: bool = False
    """Synthesize grasps into a temporary cache (times grasp synthesis too)."""
    json_out: str | None = None
    """Also write the figures to this JSON file."""
    backend: Literal["physx_cpu", "physx_cuda"] = "physx_cpu"
    """Where CEM candidates are simulated (physx_cuda: batched on the GPU)."""
    rollout: Literal["lean", "step-action"] = "lean"
    """physx_cpu candidate simulator: lean, or ManiSkill's full control step (the reference, to time the gain)."""


def _grasp_rate(files: list[Path]) -> tuple[int, int]:
    """(candidates, valid) over grasp-library files (per object and resting pose)."""
    cand = valid = 0
    for f in files:
        with np.load(f) as d:
            cand += len(d["valid"])
            valid += int(d["valid"].sum())
    return cand, valid


def bench_category(cfg: DemoBench, category: str) -> dict:
    """Generate `cfg.num` demos of one category and summarize."""
    from ilad_bench import paths
    from ilad_bench.demos.generate import DemoSpec, dataset_dir, generate, read_attempts

    out = Path(tempfile.mkdtemp(prefix=f"bench-demos-{category}-"))
    spec = DemoSpec(category, cfg.num, cfg.planner, True, 0.06, cfg.profile, "train", cfg.seed, backend=cfg.backend)
    t0 = time.perf_counter()
    err = None
    try:
        generate(spec, out=out, workers=cfg.workers, progress=True, rollout=cfg.rollout)
    except Exception as e:  # report what was measured, then the error
        err = f"{type(e).__name__}: {e}"
    wall = time.perf_counter() - t0
    log = read_attempts(dataset_dir(spec, out) / "attempts.jsonl")
    ok = [r for r in log if r["status"] == "ok"]
    used = sorted({r["object_id"] for r in log})
    files = [f for o in used for f in (paths.cache_dir() / "grasps" / category).glob(f"{o}-r*.npz")]
    cand, valid = _grasp_rate(files)
    secs = sum(r.get("seconds", 0.0) for r in log)
    cpu = sum(r.get("cpu_seconds", 0.0) for r in log)
    grasp_s = sum(r.get("grasp_seconds", 0.0) for r in log)
    plan_s = sum(r.get("plan_seconds", 0.0) for r in log)
    reasons: dict[str, int] = {}
    for r in log:
        if r["status"] != "ok":
            key = r.get("reason", "?").split(":")[0].split(" after")[0][:60]
            reasons[key] = reasons.get(key, 0) + 1
    res = {
        "category": category,
        "profile": cfg.profile,
        "planner": cfg.planner,
        "workers": cfg.workers,
        "backend": cfg.backend,
        "rollout": cfg.rollout,
        "demos": len(ok),
        "attempts": len(log),
        "reach_rate": round(len(ok) / max(1, len(log)), 3),
        "grasp_candidates": cand,
        "grasp_valid": valid,
        "valid_grasp_rate": round(valid / max(1, cand), 3),
        "displacement_median_m": round(float(np.median([r["object_displacement"] for r in ok])), 4) if ok else None,
        "max_displacement_median_m": round(float(np.median([r["max_object_displacement"] for r in ok])), 4) if ok else None,
        "steps_median": float(np.median([r["steps"] for r in ok])) if ok else None,
        "wall_s": round(wall, 1),
        "demos_per_hour": round(len(ok) / wall * 3600, 1) if wall > 0 else 0.0,
        "cpu_seconds_per_demo": round(cpu / max(1, len(ok)), 1),
        "demos_per_hour_2_dedicated_cores_est": round(2 * 3600 * len(ok) / cpu, 1) if cpu > 0 else None,
        # the same without the (cached once per object and resting pose) grasp synthesis
        "demos_per_hour_2_cores_est_warm_grasps": round(2 * 3600 * len(ok) / (cpu * (1 - grasp_s / secs)), 1) if cpu > 0 and secs > grasp_s else None,
        "grasp_synthesis_s": round(grasp_s, 1),
        "time_share": {
            "grasp_synthesis_validation": round(grasp_s / max(secs, 1e-9), 3),
            "candidate_rollouts": round(plan_s / max(secs, 1e-9), 3),
            "execution_recording_other": round(max(0.0, secs - grasp_s - plan_s) / max(secs, 1e-9), 3),
        },
        "failures": reasons,
        "error": err,
    }
    shutil.rmtree(out, ignore_errors=True)
    return res


def main(argv: list[str]) -> int:
    """Run the demo benchmark."""
    cfg = tyro.cli(DemoBench, args=argv, prog="ilad-bench bench demos", description=__doc__)
    cache_tmp = None
    if cfg.cold_grasps:
        cache_tmp = tempfile.mkdtemp(prefix="bench-grasp-cache-")
        from ilad_bench import paths

        src = paths.cache_dir()
        for sub in [d for d in src.iterdir() if d.name != "grasps"]:
            os.symlink(sub, Path(cache_tmp) / sub.name)
        os.environ["ILAD_BENCH_CACHE"] = cache_tmp
    print(f"machine: {platform.node()} {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.1f}; workers {cfg.workers}")
    from ilad_bench.io import atomic_write_json

    results = []
    for c in cfg.category:  # each category's figures are printed and saved as soon as it is done
        results.append(bench_category(cfg, c))
        print(json.dumps(results[-1], indent=2), flush=True)
        if cfg.json_out:
            atomic_write_json(cfg.json_out, {"results": results, "load_avg": os.getloadavg()[0], "cores": os.cpu_count()})
    if cache_tmp:
        shutil.rmtree(cache_tmp, ignore_errors=True)
    return 0
