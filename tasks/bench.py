"""`ilad-bench bench env`: control steps/s and simulated seconds per wall second of the relocate
task on one CPU core, next to gymnasium-robotics' MuJoCo `AdroitHandRelocate-v1` (the paper's
simulator and hand), from one run on the same machine.

Rows: our task in "state" obs (with the object point cloud), our task in "pointcloud" obs
(camera), Adroit relocate (random actions, 100 Hz control); with `--sweep`, our task under each
physics variant of `SWEEP` too. Our rollouts use the scripted grasp-and-carry, so contacts,
a held object and a moving hand are all part of what is timed. The machine's load average is
printed with the figures (the machine is shared).

Measured gains (see docs/tasks.md for the table with its machine load): the defaults in
`ilad_bench.tasks.objects.PhysicsSettings` come from the sweep below; each row changes one
setting from ManiSkill's defaults (15 position iterations, contact offset 0.02 m) towards ours.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from typing import Any

import tyro

#: Physics variants timed by `--sweep` (overrides of PhysicsSettings fields).
SWEEP: dict[str, dict[str, Any]] = {
    "maniskill-default (15 it, offset 0.02)": dict(solver_position_iterations=15, contact_offset=0.02),
    "15 it, offset 0.005": dict(solver_position_iterations=15, contact_offset=0.005),
    "8 it, offset 0.02": dict(solver_position_iterations=8, contact_offset=0.02),
    "ours": dict(),
    "4 it": dict(solver_position_iterations=4),
    "sim 60 Hz (3 substeps)": dict(sim_freq=60),
}


@dataclasses.dataclass
class BenchEnvConfig:
    """Time the relocate task against MuJoCo Adroit relocate on one core."""

    category: str = "can"
    object_id: str = "can-001"
    """One object (the timing of one scene does not depend on which of the category)."""
    episodes: int = 6
    """Episodes per row (scripted grasp-and-carry, 100 steps each)."""
    pointcloud_steps: int = 60
    """Steps for the camera point-cloud row (slow on a CPU renderer)."""
    adroit_steps: int = 3000
    sweep: bool = False
    """Also time each physics variant of SWEEP (and report whether the grasp held)."""
    skip_adroit: bool = False
    json_out: str | None = None
    """Also write the figures to this JSON file."""


def _load() -> str:
    try:
        return "load average %.2f %.2f %.2f on %d cores" % (*os.getloadavg(), os.cpu_count() or 0)
    except OSError:
        return "load average unknown"


def time_task(category: str, object_id: str, episodes: int, obs_mode: str = "state", physics: dict | None = None,
              max_steps: int | None = None) -> dict[str, float]:
    """Control steps/s, simulated s per wall s and the fraction of episodes whose object ended
    lifted (> 5 cm), for scripted grasp-and-carry rollouts of one environment."""
    import gymnasium as gym
    import torch

    import ilad_bench.tasks  # noqa: F401
    from ilad_bench.tasks.relocate import CATEGORY_ENV_IDS
    from ilad_bench.tasks.scripted import ScriptedGrasp

    kw: dict[str, Any] = dict(object_ids=[object_id], obs_mode=obs_mode, physics=physics or {})
    if obs_mode != "pointcloud":
        kw["render_backend"] = "none"
    env = gym.make(CATEGORY_ENV_IDS[category], **kw)
    u = env.unwrapped
    steps, wall, lifted = 0, 0.0, 0
    try:
        for ep in range(episodes):
            env.reset(seed=ep)
            z0 = float(u.object_position()[0, 2])
            grasp = ScriptedGrasp(env, carry=True)
            n = int(env.get_wrapper_attr("_max_episode_steps")) if max_steps is None else max_steps
            t0 = time.perf_counter()
            for _ in range(n):
                env.step(grasp.act())
            wall += time.perf_counter() - t0
            steps += n
            lifted += int(float(u.object_position()[0, 2]) - z0 > 0.05)
        control_dt = 1.0 / u.control_freq
    finally:
        env.close()
    sps = steps / wall
    return dict(steps_per_s=sps, sim_s_per_s=sps * control_dt, lifted=lifted / episodes, control_hz=1.0 / control_dt)


def time_adroit(steps: int) -> dict[str, float]:
    """Steps/s of gymnasium-robotics' AdroitHandRelocate-v1 under random actions."""
    try:
        import gymnasium as gym
        import gymnasium_robotics
    except ImportError as e:
        from ilad_bench.errors import IladBenchError

        raise IladBenchError(f"the Adroit comparison needs gymnasium-robotics and mujoco ({e}); "
                             "install them with `pip install -e .[bench]`, or pass --skip-adroit") from e
    gym.register_envs(gymnasium_robotics)
    env = gym.make("AdroitHandRelocate-v1")
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(steps)]
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    wall = time.perf_counter() - t0
    dt = float(env.unwrapped.dt)
    env.close()
    return dict(steps_per_s=steps / wall, sim_s_per_s=steps / wall * dt, control_hz=1.0 / dt)


def main(argv: list[str]) -> int:
    """Print the env benchmark."""
    cfg = tyro.cli(BenchEnvConfig, args=argv, prog="ilad-bench bench env", description=__doc__)
    import torch

    torch.set_num_threads(1)
    rows: dict[str, dict[str, float]] = {}
    print(f"machine: {_load()} (before)")
    rows["ours, state obs"] = time_task(cfg.category, cfg.object_id, cfg.episodes)
    if cfg.sweep:
        for name, phys in SWEEP.items():
            rows[f"physics: {name}"] = time_task(cfg.category, cfg.object_id, cfg.episodes, physics=phys)
    from ilad_bench.commands.doctor import vulkan_status

    if vulkan_status()[0]:
        rows["ours, pointcloud obs"] = time_task(cfg.category, cfg.object_id, 1, obs_mode="pointcloud",
                                                 max_steps=cfg.pointcloud_steps)
    else:
        print("pointcloud row skipped: no Vulkan render device")
    if not cfg.skip_adroit:
        rows["MuJoCo AdroitHandRelocate-v1"] = time_adroit(cfg.adroit_steps)
    ref = rows.get("MuJoCo AdroitHandRelocate-v1")
    print(f"machine: {_load()} (after)")
    print(f"{'row':<46}{'Hz':>5}{'steps/s':>10}{'sim s/s':>9}{'vs Adroit':>10}{'lifted':>8}")
    for name, r in rows.items():
        ratio = f"{r['sim_s_per_s'] / ref['sim_s_per_s']:.2f}x" if ref else "-"
        lifted = f"{r['lifted']:.2f}" if "lifted" in r else "-"
        print(f"{name:<46}{r['control_hz']:>5.0f}{r['steps_per_s']:>10.0f}{r['sim_s_per_s']:>9.1f}{ratio:>10}{lifted:>8}")
    if cfg.json_out:
        from ilad_bench import io

        io.atomic_write_json(cfg.json_out, dict(machine=_load(), rows=rows))
    return 0


if __name__ == "__main__":  # pragma: no cover
    import sys

    raise SystemExit(main(sys.argv[1:]))
