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
    delta: float = 0.06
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


@dataclasses.dataclass
class Info:
    """Counts, reach rate, displacement and cost statistics of a dataset."""

    path: Annotated[str, tyro.conf.Positional]
    """Dataset .h5 file (or its folder)."""
    json: bool = False
    """Print JSON instead of text."""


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
    from ilad_bench.demos import ensure_demos

    path = ensure_demos(cfg.category, cfg.num, planner=cfg.planner, grasp_pose=not cfg.no_grasp_pose, delta=cfg.delta,
                        profile=cfg.profile, workers=cfg.workers, out=cfg.out, split=cfg.split, seed=cfg.seed, progress=True,
                        object_ids=cfg.objects, backend=cfg.backend, execute=cfg.execute)
    print(path)
    return 0


def dataset_stats(ds) -> dict:
    """Summary of a loaded dataset (also used by the benchmark)."""
    eps = ds.episodes
    disp = np.array([e.get("object_displacement", np.nan) for e in eps])
    cost = np.array([e.get("final_cost", np.nan) for e in eps])
    steps = np.array([e.get("elapsed_steps", 0) for e in eps])
    meta = ds.meta
    attempts = meta.get("attempts", len(eps))
    objs = sorted({e.get("object_id", "") for e in eps})
    return {
        "path": str(ds.path),
        "env_id": ds.env_id,
        "name": meta.get("name"),
        "demos": len(eps),
        "objects": len(objs),
        "attempts": attempts,
        "reach_rate": round(meta.get("reached", len(eps)) / max(1, attempts), 3),
        "steps_mean": round(float(steps.mean()), 1) if len(eps) else 0.0,
        "displacement_median_m": round(float(np.nanmedian(disp)), 4) if len(eps) else None,
        "displacement_max_m": round(float(np.nanmax(disp)), 4) if len(eps) else None,
        "final_cost_median": round(float(np.nanmedian(cost)), 4) if len(eps) else None,
        "sha256": meta.get("sha256"),
    }


def run_info(cfg: Info) -> int:
    """`demos info`."""
    from ilad_bench.demos import load_dataset

    stats = dataset_stats(load_dataset(cfg.path))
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
    """Parse `ilad-bench demos SUBCOMMAND ...` and run it."""
    return run_subcommand("ilad-bench demos", SUBCOMMANDS, argv, doc=__doc__)
