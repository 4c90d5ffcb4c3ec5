"""`ilad-bench bench env`: control steps/s and simulated seconds per wall second of the relocate
task on one CPU core, next to gymnasium-robotics' MuJoCo `AdroitHandRelocate-v1` (the paper's
simulator and hand), from one run on the same machine.

Rows: our task in "state" obs (with the object point cloud), our task in "pointcloud" obs
(camera), Adroit relocate (random actions, 100 Hz control); with `--sweep`, our task under each
physics variant of `SWEEP` too. Our rollouts use the scripted grasp-and-carry, so contacts,
a held object and a moving hand are all part of what is timed. The machine's load average is
printed with the figures (the machine is shared).

Measured gains (docs/tasks.md has the full table with its machine load): the defaults in
`ilad_bench.tasks.objects.PhysicsSettings` come from the sweep below, each row changing one
setting from ManiSkill's defaults (15 position iterations, contact offset 0.02 m) towards ours.
One run at load 10 on 2 cores (best episode, steps/s): ManiSkill defaults 210; contact offset
0.005: 295 (1.4x); and 8 iterations: 369-429 (1.3-1.45x more; grasps hold); 4 iterations 375
(grasps fail more); Adroit 1807 steps/s at 100 Hz = 18.1 sim s/s, ours 18.4-21.4 sim s/s
(1.0-1.2x). Overhead removed in the task code (per-step quantities shared by obs and reward,
cheap quaternion rotations, direct PhysX drive targets on CPU) roughly halved the step time.
`--grasp-rows` (06:49 UTC run, load 6): the squeezing closed targets and object friction 1.5/1.0
554 steps/s vs 547 with the previous targets (no cost); `history_independent=True` keeps the
stepping speed but a seeded reset takes ~290 ms (scene rebuild) instead of ~4 ms.
"""

from __future__ import annotations

import dataclasses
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
    "sim 60 Hz, 6 it": dict(sim_freq=60, solver_position_iterations=6),
}


@dataclasses.dataclass
class BenchEnvConfig:
    """Time the relocate task against MuJoCo Adroit relocate on one core."""

    category: str = "can"
    object_id: str | None = None
    """One object (the timing of one scene does not depend on which of the category); default:
    the category's first train object (can-001 for can)."""
    episodes: int = 6
    """Episodes per row (scripted grasp-and-carry, 100 steps each)."""
    pointcloud_steps: int = 60
    """Steps for the camera point-cloud row (slow on a CPU renderer)."""
    adroit_steps: int = 3000
    sweep: bool = False
    """Also time each physics variant of SWEEP (and report whether the grasp held)."""
    skip_adroit: bool = False
    grasp_rows: bool = False
    """Also time `history_independent=True` (its reset time shows the scene rebuild), the
    previous (non-squeezing) closed-hand targets, and a 0.5 kg object."""
    sweep_episodes: int = 20
    """Oracle episodes per physics variant of `--sweep` (its success_at_end on train objects)."""
    lean_envs: int = 4
    """Environments of the lean batched rows (`tasks.lean`, one process)."""
    json_out: str | None = None
    """Also write the figures to this JSON file."""


def _load() -> str:
    try:
        return "load average %.2f %.2f %.2f on %d cores" % (*os.getloadavg(), os.cpu_count() or 0)
    except OSError:
        return "load average unknown"


class TaskTimer:
    """One relocate env (one object) timed episode by episode with the scripted grasp-and-carry."""

    def __init__(self, category: str, object_id: str, obs_mode: str = "state", physics: dict | None = None,
                 max_steps: int | None = None, env_kwargs: dict | None = None, grasp_kwargs: dict | None = None):
        import gymnasium as gym

        from ilad_bench.tasks import register_tasks
        from ilad_bench.tasks.relocate import CATEGORY_ENV_IDS
        from ilad_bench.tasks.vec_env import ENV_OBS_MODES, SuiteObservation

        register_tasks()  # the ILADRelocate*-v1 ids gym.make needs below
        # the suite's obs mode: its env obs mode and observation, as the methods' envs run it
        kw: dict[str, Any] = dict(object_ids=[object_id], obs_mode=ENV_OBS_MODES[obs_mode], physics=physics or {},
                                  **(env_kwargs or {}))
        self.grasp_kwargs = dict(grasp_kwargs or {})
        if obs_mode != "pointcloud":
            kw["render_backend"] = "none"
        self.env = SuiteObservation(gym.make(CATEGORY_ENV_IDS[category], **kw))
        self.u = self.env.unwrapped
        self.n = int(self.env.get_wrapper_attr("_max_episode_steps")) if max_steps is None else max_steps
        self.times: list[float] = []
        self.lifted: list[int] = []
        self.reset_times: list[float] = []

    def episode(self, seed: int) -> None:
        """Time one episode; record whether the object ended lifted (> 5 cm)."""
        from ilad_bench.tasks.scripted import ScriptedGrasp

        t0 = time.perf_counter()
        self.env.reset(seed=seed)
        self.reset_times.append(time.perf_counter() - t0)
        z0 = float(self.u.object_position()[0, 2])
        grasp = ScriptedGrasp(self.env, carry=True, **self.grasp_kwargs)
        t0 = time.perf_counter()
        for _ in range(self.n):
            self.env.step(grasp.act())
        self.times.append(time.perf_counter() - t0)
        self.lifted.append(int(float(self.u.object_position()[0, 2]) - z0 > 0.05))

    def result(self) -> dict[str, float]:
        """Best-episode and median steps/s (the best is the least disturbed by other load)."""
        import statistics

        best = self.n / min(self.times)
        med = self.n / statistics.median(self.times)
        dt = 1.0 / self.u.control_freq
        return dict(steps_per_s=best, median_steps_per_s=med, sim_s_per_s=best * dt,
                    lifted=sum(self.lifted) / len(self.lifted), control_hz=1.0 / dt,
                    reset_ms=1e3 * statistics.median(self.reset_times))

    def close(self) -> None:
        self.env.close()


def step_rates(category: str, object_ids: list[str] | None = None, num_envs: int = 4, episodes: int = 1,
               seed: int = 0) -> dict[str, float]:
    """Control steps/s of the same oracle episodes (grasp, lift, carry) three ways, in this process:
    ManiSkill's `env.step` (one env), the lean batched step (`tasks.lean`, `num_envs` scenes), and
    the physics alone (the lean step's time inside the PhysX substeps)."""
    import torch

    from ilad_bench.tasks.lean import LeanRelocateVecEnv
    from ilad_bench.tasks.oracle import RelocateOracle
    from ilad_bench.tasks.vec_env import make_vec_env

    def run(env: Any, n_ep: int) -> float:
        oracle, wall = RelocateOracle(), 0.0
        for ep in range(n_ep):
            obs, _ = env.reset(seed=[seed + ep * env.num_envs + i for i in range(env.num_envs)])
            for _ in range(env.max_episode_steps):
                action = oracle.act(obs)
                t0 = time.perf_counter()  # the step alone (the oracle's own time is left out)
                obs = env.step(action)[0]
                wall += time.perf_counter() - t0
        return n_ep * env.num_envs * env.max_episode_steps / wall

    gym_env = make_vec_env(category, 1, object_ids=object_ids)
    lean = LeanRelocateVecEnv(category, num_envs, object_ids=object_ids)
    try:
        with torch.no_grad():
            env_step = run(gym_env, episodes * num_envs)
            before = lean.step_breakdown_s()
            lean_rate = run(lean, episodes)
            after = lean.step_breakdown_s()
    finally:
        gym_env.close()
        lean.close()
    env_steps = episodes * num_envs * lean.max_episode_steps
    us = step_breakdown_us({k: after[k] - before[k] for k in after}, env_steps)
    physics = 1e6 / us["physics"]
    return {"env_step_steps_per_s": env_step, "lean_steps_per_s": lean_rate, "physics_steps_per_s": physics,
            "lean_vs_physics": physics / lean_rate, "lean_vs_env_step": lean_rate / env_step, "num_envs": num_envs,
            "lean_us_per_env_step": us}


def step_breakdown_us(times_s: dict[str, float], env_steps: int) -> dict[str, float]:
    """Microseconds per env step of each part of the lean step (`tasks.lean.STEP_PARTS`) from a
    `LeanRelocateVecEnv.step_breakdown_s` record (or a sum or difference of them) over `env_steps`
    env steps, plus `other` (the rest of its `step_wall`) and `total` (the `step_wall`)."""
    parts = dict(times_s)
    total = 1e6 * parts.pop("step_wall") / env_steps
    us = {k: 1e6 * v / env_steps for k, v in parts.items()}
    return {**us, "other": total - sum(us.values()), "total": total}


def breakdown_text(us: dict[str, float]) -> str:
    """`physics 812 us (78%), ...` of a `step_breakdown_us` result."""
    return ", ".join(f"{k.replace('_', ' ')} {v:.0f} us ({100 * v / us['total']:.0f}%)" for k, v in us.items() if k != "total")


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


def best_of(rows: list[dict[str, float]]) -> dict[str, float]:
    """The fastest of several timings of the same thing."""
    return max(rows, key=lambda r: r["steps_per_s"])


def timed_object(category: str, object_id: str | None) -> str:
    """The object `bench env` times: `object_id`, or the category's first train object."""
    if object_id is not None:
        return object_id
    from ilad_bench.bench.control import object_subset

    return object_subset(category, "train", 1)[0]


def main(argv: list[str]) -> int:
    """Print the env benchmark."""
    cfg = tyro.cli(BenchEnvConfig, args=argv, prog="ilad-bench bench env", description=__doc__)
    cfg = dataclasses.replace(cfg, object_id=timed_object(cfg.category, cfg.object_id))
    import torch

    torch.set_num_threads(1)
    rows: dict[str, dict[str, float]] = {}
    print(f"machine: {_load()} (before); object {cfg.object_id}")
    timers = {"ours, state obs": TaskTimer(cfg.category, cfg.object_id)}
    if cfg.grasp_rows:
        from ilad_bench.tasks.scripted import PREVIOUS_CLOSED_FINGERS

        timers["ours, history_independent (rebuild per seeded reset)"] = TaskTimer(
            cfg.category, cfg.object_id, env_kwargs=dict(history_independent=True))
        timers["grasp: previous closed targets (no squeeze)"] = TaskTimer(
            cfg.category, cfg.object_id, grasp_kwargs=dict(closed_fingers=PREVIOUS_CLOSED_FINGERS))
        timers["ours, object mass 0.5 kg"] = TaskTimer(cfg.category, cfg.object_id, env_kwargs=dict(object_mass=0.5))
    if cfg.sweep:
        for name, phys in SWEEP.items():
            timers[f"physics: {name}"] = TaskTimer(cfg.category, cfg.object_id, physics=phys)
    adroit: list[dict[str, float]] = []
    # interleaved rounds: every row sees the same machine load; each row reports its best episode
    for ep in range(cfg.episodes):
        for timer in timers.values():
            timer.episode(seed=ep)
        if not cfg.skip_adroit:
            adroit.append(time_adroit(max(100, cfg.adroit_steps // cfg.episodes)))
    for name, timer in timers.items():
        rows[name] = timer.result()
        timer.close()
    if cfg.sweep:  # what each physics variant does to the task's ceiling (the scripted oracle)
        from ilad_bench.tasks.agents.floating_allegro import CONTROL_MODE
        from ilad_bench.bench.control import object_subset, oracle_episodes

        ids = object_subset(cfg.category, "train", 10)
        for name, phys in SWEEP.items():
            res = oracle_episodes(cfg.category, CONTROL_MODE, (0.0,), episodes=cfg.sweep_episodes, object_ids=ids, physics=phys)
            rows[f"physics: {name}"]["oracle"] = res[0.0]["success_at_end"]
    # the oracle's episodes through env.step, the lean batched step and the physics alone
    rates = step_rates(cfg.category, [cfg.object_id], cfg.lean_envs, episodes=max(1, cfg.episodes // 2))
    hz = rows["ours, state obs"]["control_hz"]
    for name, key in (("ours, oracle, env.step", "env_step_steps_per_s"),
                      (f"ours, oracle, lean step ({cfg.lean_envs} envs, 1 process)", "lean_steps_per_s"),
                      ("ours, oracle, physics only (PhysX substeps)", "physics_steps_per_s")):
        rows[name] = dict(steps_per_s=rates[key], sim_s_per_s=rates[key] / hz, control_hz=hz)
    from ilad_bench.devices import vulkan_status

    if vulkan_status()[0]:
        pc = TaskTimer(cfg.category, cfg.object_id, obs_mode="pointcloud", max_steps=cfg.pointcloud_steps)
        pc.episode(seed=0)
        rows["ours, pointcloud obs"] = pc.result()
        pc.close()
    else:
        print("pointcloud row skipped: no Vulkan render device")
    if adroit:
        rows["MuJoCo AdroitHandRelocate-v1"] = best_of(adroit)
    ref = rows.get("MuJoCo AdroitHandRelocate-v1")
    print(f"machine: {_load()} (after)")
    print("steps/s: best episode (median in brackets); sim s/s from the best; lifted: scripted grasp-and-carry episodes "
          "ending with the object up; oracle: the scripted oracle's success_at_end (--sweep)")
    print(f"{'row':<56}{'Hz':>5}{'steps/s':>16}{'sim s/s':>9}{'vs Adroit':>10}{'lifted':>8}{'oracle':>8}{'reset ms':>10}")
    for name, r in rows.items():
        ratio = f"{r['sim_s_per_s'] / ref['sim_s_per_s']:.2f}x" if ref else "-"
        lifted = f"{r['lifted']:.2f}" if "lifted" in r else "-"
        oracle = f"{r['oracle']:.2f}" if "oracle" in r else "-"
        med = f"({r['median_steps_per_s']:.0f})" if "median_steps_per_s" in r else ""
        reset = f"{r['reset_ms']:.1f}" if "reset_ms" in r else "-"
        print(f"{name:<56}{r['control_hz']:>5.0f}{r['steps_per_s']:>8.0f}{med:>8}{r['sim_s_per_s']:>9.1f}{ratio:>10}{lifted:>8}{oracle:>8}{reset:>10}")
    print(f"lean step of the oracle episodes ({cfg.lean_envs} envs), per env step: {breakdown_text(rates['lean_us_per_env_step'])}")
    if cfg.json_out:
        from ilad_bench import io

        io.atomic_write_json(cfg.json_out, dict(machine=_load(), object_id=cfg.object_id, rows=rows,
                                                lean_us_per_env_step=rates["lean_us_per_env_step"]))
    return 0


if __name__ == "__main__":  # pragma: no cover
    import sys

    from ilad_bench.numerics import pin_cpu_numerics

    pin_cpu_numerics()  # before torch's first CPU op, as the `ilad-bench` command does
    raise SystemExit(main(sys.argv[1:]))
