"""`ilad-bench demos`: generate, inspect and render affordance-demonstration datasets (paper
Sec. 3.1). Datasets are ManiSkill trajectory files (HDF5 + JSON) under `ILAD_BENCH_DEMOS`
(default demos/); replay one with `python -m ilad_bench.demos.replay --traj-path FILE.h5`."""

from __future__ import annotations

import dataclasses
import json
from typing import Annotated, Literal

import numpy as np
import tyro

from ilad_bench.cli import run_subcommand
from ilad_bench.demos.defaults import CLOSE_STEPS, PAPER_DELTA, PAPER_LAMBDA
from ilad_bench.errors import IladBenchError


@dataclasses.dataclass
class Generate:
    """Make a dataset: per attempt reset the task, pick a reachable valid grasp of the object
    and plan toward it in the real task; keep the attempts that reach delta. Resumes an
    interrupted run (finished demos are kept)."""

    category: str
    """Object category (bottle, remote, mug, can, camera)."""
    num: int = 100
    """Demonstrations to make (the paper: 100, large: 1000)."""
    planner: Literal["cem", "rrt"] = "cem"
    """Motion planner: CEM-MPC (the paper) or RRT (Tab. 3 ablation)."""
    no_grasp_pose: bool = False
    """Ablation: plan on the palm-to-object distance instead of the target grasp."""
    delta: float = PAPER_DELTA
    """Stop when the objective is below this (paper: 0.06; ablation: 0.1)."""
    execute: Literal["best", "mean"] = "best"
    """What CEM-MPC executes each step: the lowest-cost sample, or the refit elite mean (smoother)."""
    profile: Literal["smoke", "quick", "paper"] = "quick"
    """Planner and grasp-synthesis settings (paper = 200 samples, 10 elites, horizon 5)."""
    split: Literal["train", "test"] = "train"
    """Objects to make demos on."""
    objects: tuple[str, ...] = ()
    """Object ids of the split to make demos on (default: the profile's first objects), e.g.
    objects imported with `ilad-bench assets import-mesh`."""
    workers: int = 1
    """Worker processes (one simulator each)."""
    seed: int = 0
    """Base seed of the attempts' resets."""
    out: str | None = None
    """Parent folder of the dataset (default: ILAD_BENCH_DEMOS or demos/)."""
    backend: Literal["physx_cpu", "physx_cuda"] = "physx_cpu"
    """Where CEM candidates are simulated: physx_cpu (one after another, per worker) or physx_cuda (batched, one GPU scene per candidate; needs a CUDA GPU)."""
    close_steps: int = CLOSE_STEPS
    """Steps closing the grasp after the reach: base to the target grasp's, fingers past its joints (0 with --hold-steps 0: end at delta, as before)."""
    hold_steps: int = 5
    """Steps holding the closed grasp after the closing steps."""
    squeeze: float = 0.3
    """Finger flexion (rad) past the target grasp's that the closing steps aim at."""
    lam: float = PAPER_LAMBDA
    """Weight lambda of the object-motion term of the CEM objective (the paper: 10)."""
    reach_open: float = 0.0
    """Plan the reach toward the target grasp with its flexion joints this much (rad) more open (a pre-grasp); the closing phase closes them (0: the paper's target)."""
    base_weight: float = 0.0
    """Weight of an extra CEM cost term on the palm's pose (the base keypoints; 0: the paper's objective)."""
    grasp_trials: int = 0
    """Test each attempt's target grasp in the task first: the oracle lifts and carries from the hand set at the grasp, this many times (offset by 5 mm / 0.07 rad after the first); the first grasp that succeeds every time is planned toward (0: no test, the paper)."""


@dataclasses.dataclass
class Info:
    """Counts, reach rate, displacement and cost statistics of a dataset; how its demos end (palm
    to object, finger error to the target grasp, touching) and their liftability (the scripted
    oracle's lift-and-carry from each end state, simulated)."""

    path: Annotated[str, tyro.conf.Positional]
    """Dataset .h5 file (or its folder)."""
    json: bool = False
    """Print JSON instead of text."""
    liftability: bool = True
    """Simulate the oracle's lift-and-carry from the demos' end states, holding the demo's grip
    and with its own closing, and from each demo's reset state with the hand set at its target
    grasp (the grasps' own liftability, the dataset's ceiling); about 1 s per demo each."""
    max_demos: int = 20
    """Liftability of the first N demos (0: all)."""
    lift_steps: int = 60
    """Oracle control steps from each end state."""


@dataclasses.dataclass
class Render:
    """Replay a dataset's demos in the task and write a video (needs a Vulkan render device)."""

    path: Annotated[str, tyro.conf.Positional]
    """Dataset .h5 file (or its folder)."""
    out: str = "demos.mp4"
    """Output video file (.mp4)."""
    max_demos: int = 4
    """Render at most this many demos, one after another."""
    fps: int = 20
    """Frames per second (the task's control rate is 20 Hz)."""


def run_generate(cfg: Generate) -> int:
    """`demos generate`."""
    from ilad_bench.demos.generate import DemoSpec, generate

    spec = DemoSpec(cfg.category, cfg.num, cfg.planner, not cfg.no_grasp_pose, cfg.delta, cfg.profile, cfg.split, cfg.seed,
                    tuple(cfg.objects), cfg.backend, cfg.execute, cfg.close_steps, cfg.hold_steps, cfg.squeeze, cfg.lam, cfg.reach_open, cfg.base_weight,
                    cfg.grasp_trials)
    print(generate(spec, out=cfg.out, workers=cfg.workers, progress=True))
    return 0


def _median(values: list, digits: int = 4) -> float | None:
    vals = [v for v in values if v is not None]
    return round(float(np.median(vals)), digits) if vals else None


def _mean(values: list, digits: int = 3) -> float | None:
    vals = [float(v) for v in values if v is not None]
    return round(float(np.mean(vals)), digits) if vals else None


def dataset_stats(ds) -> dict:
    """Summary of a loaded dataset (no simulation; also used by the benchmark)."""
    from ilad_bench.demos.liftability import demo_ends

    ends = demo_ends(ds)
    eps = ds.episodes
    disp = np.array([e.get("object_displacement", np.nan) for e in eps])
    cost = np.array([e.get("final_cost", np.nan) for e in eps])
    steps = np.array([e.get("elapsed_steps", 0) for e in eps])
    meta = ds.meta
    attempts = meta.get("attempts", len(eps))
    objs = sorted({e.get("object_id", "") for e in eps})
    # the objects the dataset was made on (its env's pool): attempts draw their object at random,
    # so the first successes need not cover every one
    pool = list((ds.info.get("env_info") or {}).get("env_kwargs", {}).get("object_ids") or [])
    return {
        "path": str(ds.path),
        "env_id": ds.env_id,
        "name": meta.get("name"),
        "demos": len(eps),
        "objects": len(objs),
        "objects_without_demos": sorted(set(pool) - set(objs)),
        "attempts": attempts,
        "reach_rate": round(meta.get("reached", len(eps)) / max(1, attempts), 3),
        "steps_mean": round(float(steps.mean()), 1) if len(eps) else 0.0,
        "displacement_median_m": round(float(np.nanmedian(disp)), 4) if len(eps) else None,
        "displacement_max_m": round(float(np.nanmax(disp)), 4) if len(eps) else None,
        "final_cost_median": round(float(np.nanmedian(cost)), 4) if len(eps) else None,
        "closing": meta.get("closing"),
        "end_palm_object_m_median": _median([e.palm_object_distance for e in ends]),
        "end_palm_object_m_max": round(max(e.palm_object_distance for e in ends), 4) if ends else None,
        "end_finger_error_rad_mean": _mean([e.finger_error for e in ends]),
        "end_touching_rate": _mean([e.touching for e in ends]),
        "sha256": meta.get("sha256"),
    }


def run_info(cfg: Info) -> int:
    """`demos info`."""
    from ilad_bench.demos import load_dataset

    ds = load_dataset(cfg.path)
    stats = dataset_stats(ds)
    if cfg.liftability:
        from ilad_bench.demos.liftability import GRIPS, liftability

        for grip in GRIPS:  # the demo's grip (the headline), the oracle's own closing, the target grasps themselves
            lift = liftability(ds, steps=cfg.lift_steps, max_demos=cfg.max_demos or None, grip=grip)
            tag = {"demo": "", "oracle": "_oracle_grip", "grasp": "_target_grasp"}[grip]
            stats.update({f"liftability{tag}": round(lift.rate, 3), f"lifted_rate{tag}": round(lift.lifted_rate, 3)})
            if grip == "demo":
                stats.update(liftability_demos=lift.demos, liftability_steps=lift.steps)
            elif grip == "grasp":
                stats.update(liftability_target_grasp_demos=lift.demos)
    if cfg.json:
        print(json.dumps(stats, indent=2))
    else:
        for k, v in stats.items():
            print(f"{k:24s} {v}")
    return 0


def run_render(cfg: Render) -> int:
    """`demos render`."""
    import h5py
    from ilad_bench.io import atomic_write_video
    import torch

    from ilad_bench.demos import load_dataset
    from ilad_bench.demos.sim import make_task_env

    ds = load_dataset(cfg.path)
    kw = ds.info["env_info"]["env_kwargs"]
    category = ds.meta.get("category")
    if category is None:
        raise IladBenchError(f"{ds.path} has no ilad metadata (category); was it made by `ilad-bench demos generate`?")
    try:
        env = make_task_env(category, kw["object_ids"], kw["split"], render_mode="rgb_array")
    except RuntimeError as e:
        raise IladBenchError(f"cannot create a render device ({e}); see `ilad-bench doctor` for Vulkan") from e
    frames = []
    with h5py.File(ds.path, "r") as f:
        for ep in ds.episodes[: cfg.max_demos]:
            env.reset(seed=ep["episode_seed"])
            frames.append(np.asarray(env.render()[0].cpu()))
            for a in f[f"traj_{ep['episode_id']}"]["actions"][:]:
                env.step(torch.as_tensor(a)[None])
                frames.append(np.asarray(env.render()[0].cpu()))
    env.close()
    atomic_write_video(cfg.out, frames, fps=cfg.fps)
    print(cfg.out)
    return 0


SUBCOMMANDS = {
    "generate": (Generate, run_generate),
    "info": (Info, run_info),
    "render": (Render, run_render),
}


def main(argv: list[str]) -> int:
    """Parse `ilad-bench demos SUBCOMMAND ...` and run it (SIGTERM stops it as Ctrl-C does)."""
    from ilad_bench.procs import sigterm_as_interrupt

    with sigterm_as_interrupt():
        return run_subcommand("ilad-bench demos", SUBCOMMANDS, argv, doc=__doc__)
