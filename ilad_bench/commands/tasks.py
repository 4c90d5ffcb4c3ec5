"""`ilad-bench tasks ...`: the relocate tasks (issue 3).

  ilad-bench tasks list                                   ids, categories, object counts
  ilad-bench tasks render --task ILADRelocateMug-v1 --out mug.mp4 [--steps N] [--policy scripted]
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Literal

import tyro

from ilad_bench.cli import dispatch
from ilad_bench.errors import IladBenchError


@dataclasses.dataclass
class ListConfig:
    """List the registered relocate tasks with their categories and object counts per split."""

    json: bool = False
    """Print as JSON."""


@dataclasses.dataclass
class RenderConfig:
    """Render a rollout of a relocate task to a video (.mp4) or a frame strip (.png)."""

    task: str = "ILADRelocateMug-v1"
    """Task id (`ilad-bench tasks list`)."""
    out: Path = Path("rollout.mp4")
    """Output file: .mp4 (video) or .png (a strip of frames)."""
    steps: int = 80
    """Control steps to roll out."""
    policy: Literal["scripted", "random"] = "scripted"
    """Scripted grasp-and-carry, or uniform random actions."""
    split: Literal["train", "test"] = "train"
    """Object split to draw from."""
    object_id: str | None = None
    """One object id of the category (default: drawn by the reset)."""
    seed: int = 0
    """Reset seed (object, placement, goal) and seed of the random policy."""
    frames: int = 8
    """Frames in a .png strip."""
    size: int = 512
    """Image width = height (pixels)."""


def _list(argv: list[str]) -> int:
    cfg = tyro.cli(ListConfig, args=argv, prog="ilad-bench tasks list")
    from ilad_bench.assets import object_ids
    from ilad_bench.tasks.relocate import CATEGORY_ENV_IDS, GENERIC_ENV_ID, MAX_EPISODE_STEPS

    rows = []
    for category, env_id in CATEGORY_ENV_IDS.items():
        rows.append(dict(env_id=env_id, category=category, train=len(object_ids(category, "train")),
                         test=len(object_ids(category, "test")), max_episode_steps=MAX_EPISODE_STEPS))
    if cfg.json:
        import json

        print(json.dumps(dict(generic=GENERIC_ENV_ID, tasks=rows), indent=2))
        return 0
    print(f"{'task':<26}{'category':<10}{'train':>6}{'test':>6}{'horizon':>9}")
    for r in rows:
        print(f"{r['env_id']:<26}{r['category']:<10}{r['train']:>6}{r['test']:>6}{r['max_episode_steps']:>9}")
    print(f"\n{GENERIC_ENV_ID} takes category=..., split=..., object_ids=[...]; control 20 Hz, obs modes: state, pointcloud")
    return 0


def render_rollout(cfg: RenderConfig) -> Path:
    """Roll out `cfg.policy` in `cfg.task` and write the frames to `cfg.out`; returns the path."""
    import gymnasium as gym
    import imageio.v2 as imageio
    import numpy as np
    import torch

    from ilad_bench import io
    from ilad_bench.devices import vulkan_status
    from ilad_bench.tasks import register_tasks
    from ilad_bench.tasks.relocate import CATEGORY_ENV_IDS, GENERIC_ENV_ID
    from ilad_bench.tasks.scripted import ScriptedGrasp

    if cfg.task not in (*CATEGORY_ENV_IDS.values(), GENERIC_ENV_ID):
        raise IladBenchError(f"unknown task {cfg.task!r}; known tasks: {', '.join(CATEGORY_ENV_IDS.values())}")
    if cfg.out.suffix.lower() not in (".mp4", ".png"):
        raise IladBenchError(f"--out {cfg.out}: use a .mp4 (video) or .png (frame strip) file name")
    ok, detail = vulkan_status()
    if not ok:
        raise IladBenchError(f"rendering needs a Vulkan device ({detail}); run `ilad-bench doctor` for the fix")
    kwargs: dict = dict(obs_mode="state", render_mode="rgb_array", split=cfg.split,
                        human_render_camera_configs=dict(width=cfg.size, height=cfg.size))
    if cfg.object_id:
        kwargs["object_ids"] = [cfg.object_id]
    register_tasks()
    env = gym.make(cfg.task, **kwargs)
    try:
        env.reset(seed=cfg.seed)
        scripted = ScriptedGrasp(env, carry=True)
        gen = torch.Generator().manual_seed(cfg.seed)
        frames = [env.render()[0].cpu().numpy()]
        for _ in range(cfg.steps):
            if cfg.policy == "scripted":
                action = scripted.act()
            else:
                action = torch.rand(1, 22, generator=gen) * 2 - 1
            _, _, terminated, _, info = env.step(action)
            frames.append(env.render()[0].cpu().numpy())
            if bool(terminated.any()):
                break
    finally:
        env.close()
    if cfg.out.suffix.lower() == ".png":
        idx = np.linspace(0, len(frames) - 1, max(1, cfg.frames)).round().astype(int)
        strip = np.concatenate([frames[i] for i in idx], axis=1)
        with io.atomic_path(cfg.out) as tmp:
            imageio.imwrite(tmp, strip, format="png")
    else:
        io.atomic_write_video(cfg.out, frames, fps=20)
    return cfg.out


def _render(argv: list[str]) -> int:
    cfg = tyro.cli(RenderConfig, args=argv, prog="ilad-bench tasks render")
    out = render_rollout(cfg)
    print(f"wrote {out}")
    return 0


SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "list": ("ilad_bench.commands.tasks:_list", "Task ids, categories, object counts."),
    "render": ("ilad_bench.commands.tasks:_render", "Render a rollout to .mp4 or a .png frame strip."),
}


def main(argv: list[str]) -> int:
    """Run a `tasks` subcommand."""
    return dispatch("ilad-bench tasks", SUBCOMMANDS, argv, doc=__doc__ or "")
