"""`ilad-bench bench methods`: iterations per minute of each method in a profile (default
`quick`) on the real relocate task, and where the time goes (simulation vs learning).

Each method trains `--iterations` iterations with the profile's config; the figures are the mean
over the iterations after the first (the first also pays for warm-up). Setup (env start, BC
pre-training) is reported separately. DAPG+PC and ILAD train on SCRIPTED stand-in demos
(`ilad_bench.learning.scripted`) of the profile's demo count unless `--demos harness`.
"""

from __future__ import annotations

import dataclasses
import os
import platform
import tempfile
import time
from pathlib import Path
from typing import Any, Literal

import tyro


@dataclasses.dataclass
class BenchMethodsConfig:
    """Measure iterations/minute per method and the simulation/learning split of an iteration."""

    profile: str = "quick"
    """Profile whose [task] and [method.<name>] settings are measured."""
    methods: tuple[str, ...] = ("rl", "rl_pc", "dapg_pc", "ilad")
    """Methods to measure (registry names)."""
    category: str = "bottle"
    """Object category of the task."""
    iterations: int = 3
    """Iterations trained per method (the first is excluded from the rates when there are more)."""
    demos: Literal["scripted", "harness"] = "scripted"
    """Demos of DAPG+PC/ILAD: recorded scripted reach rollouts, or the harness's real dataset."""
    demo_steps: int = 30
    """Length of each scripted demo."""
    seed: int = 0
    """Seed of the runs."""
    set: tuple[str, ...] = ()
    """Profile overrides, `section.key=value` (e.g. method.ilad.num_envs=2)."""
    rollout: Literal["lean", "gym"] = "lean"
    """CPU rollouts: lean batched steps in-process (`tasks.lean`), or ManiSkill's env.step with one
    worker process per env (the suite before issue 12)."""
    workers: int = 1
    """Processes the lean rollouts are split over (the cores the job is given)."""
    rates: bool = True
    """Also time env.step, the lean step and the physics alone on the same episodes (`bench env`'s
    `step_rates`), for the steps/s-per-core comparison."""
    json_out: Path | None = None
    """Also write the figures to this JSON file."""


def _task(prof: dict[str, Any], category: str, rollout: str = "lean", workers: int = 1) -> Any:
    from ilad_bench import assets
    from ilad_bench.tasks import RelocateTaskFactory

    n = int(prof["task"]["train_objects"])
    ids = list(assets.object_ids(category, "train"))
    ids = ids[:n] if n > 0 else ids
    return RelocateTaskFactory(category, obs_mode=prof["task"]["obs_mode"], backend=prof["task"]["backend"], object_ids=ids,
                               rollout=rollout, workers=workers)


class _Recorder:
    """A task factory that keeps the envs it makes (to read their step breakdowns after training)."""

    def __init__(self, task: Any) -> None:
        self.task, self.made = task, []

    def __getattr__(self, name: str) -> Any:
        return getattr(self.task, name)

    def make(self, num_envs: int, **kwargs: Any) -> Any:
        env = self.task.make(num_envs, **kwargs)
        self.made.append(env)
        return env


def measure(cfg: BenchMethodsConfig) -> dict[str, Any]:
    """Run the benchmark; return the figures per method."""
    import torch

    from ilad_bench.harness.job import build_config
    from ilad_bench.learning.context import local_context
    from ilad_bench.learning.scripted import record_scripted_demos
    from ilad_bench.methods import load_method
    from ilad_bench.profiles import load_profile

    prof = load_profile(cfg.profile, cfg.set)
    torch.set_num_threads(int(prof["harness"]["torch_threads"]))
    task = _task(prof, cfg.category, cfg.rollout, cfg.workers)
    demo_cache: list[Any] = []

    def demos() -> Any:
        if not demo_cache:
            if cfg.demos == "scripted":
                demo_cache.append(record_scripted_demos(task, int(prof["demos"]["num"]), num_envs=int(prof["task"]["num_envs"]) or 1, seed=cfg.seed, steps=cfg.demo_steps))
            else:
                from ilad_bench.demos import load_dataset
                from ilad_bench.harness.job import demo_path

                demo_cache.append(load_dataset(demo_path(prof, cfg.category, None)))  # the profile's own objects
        return demo_cache[0]

    out: dict[str, Any] = {
        "profile": cfg.profile,
        "category": cfg.category,
        "machine": f"{platform.node()} {platform.processor() or platform.machine()}, torch threads {torch.get_num_threads()}",
        "rollout": cfg.rollout,
        "workers": cfg.workers,
        "methods": {},
    }
    for name in cfg.methods:
        spec = load_method(name)
        mcfg = dataclasses.replace(build_config(spec, prof), iterations=cfg.iterations)
        ends: list[float] = []
        with tempfile.TemporaryDirectory() as tmp:
            loader = demos if spec.needs_demos(mcfg) else None
            if loader is not None:
                loader()  # record before timing
            recorder = _Recorder(task)
            ctx = local_context(recorder, tmp, cfg.seed, load_demos=loader, on_report=lambda it, m, a: ends.append(time.perf_counter()))
            t0 = time.perf_counter()
            spec.train(mcfg, ctx)
            total = time.perf_counter() - t0
        rows = [r for _, r in ctx.logger.rows]
        skip = 1 if len(rows) > 1 else 0
        sim = [r["time_sim_s"] for r in rows[skip:]]
        pol = [r["time_policy_s"] for r in rows[skip:]]
        learn = [r["time_learn_s"] for r in rows[skip:]]
        per_it = [(ends[i] - ends[i - 1]) if i > 0 else None for i in range(len(ends))][skip:]
        per_it_s = [p for p in per_it if p is not None] or [sim[0] + learn[0]]
        mean_it = sum(per_it_s) / len(per_it_s)
        steps = rows[-1]["env_steps"]
        # processes that step the simulation: the lean workers, or one per env for the gym rollouts
        cores = min(cfg.workers if cfg.rollout == "lean" else mcfg.num_envs, os.cpu_count() or 1)
        out["methods"][name] = {
            "control_steps_per_s_per_core": steps / mean_it / cores,
            "cores": cores,
            "iterations_per_minute": 60.0 / mean_it,
            "seconds_per_iteration": mean_it,
            "simulation_s": sum(sim) / len(sim),
            "rollout_policy_s": sum(pol) / len(pol),
            "learning_s": sum(learn) / len(learn),
            "simulation_share": sum(sim) / max(sum(sim) + sum(pol) + sum(learn), 1e-9),
            "env_steps_per_iteration": steps,
            "env_steps_per_s_in_rollouts": steps / max((sum(sim) + sum(pol)) / len(sim), 1e-9),
            "setup_s": (ends[0] - t0) - (rows[0]["time_sim_s"] + rows[0]["time_policy_s"] + rows[0]["time_learn_s"]) if ends else total,
            "trajectories_per_iter": mcfg.trajectories_per_iter,
            "num_envs": mcfg.num_envs,
        }
        lean_steps = _lean_breakdown(recorder.made)
        if lean_steps is not None:  # in-process lean rollouts: where their steps' time went
            out["methods"][name]["lean_us_per_env_step"] = lean_steps
    if cfg.rates:
        from ilad_bench.bench.env import step_rates

        out["step_rates"] = step_rates(cfg.category, task.object_ids, num_envs=4)
    return out


def _lean_breakdown(envs: list[Any]) -> dict[str, float] | None:
    """`bench.env.step_breakdown_us` over all steps of the in-process lean envs among `envs`
    (training and evaluation rollouts), or None where none stepped in this process."""
    from ilad_bench.bench.env import step_breakdown_us

    lean = [e for e in envs if getattr(e, "steps_taken", 0)]
    if not lean:
        return None
    records = [e.step_breakdown_s() for e in lean]
    times = {k: sum(r[k] for r in records) for k in records[0]}
    return step_breakdown_us(times, sum(e.steps_taken * e.num_envs for e in lean))


def main(argv: list[str]) -> int:
    """Print iterations/minute and the simulation/learning split per method."""
    cfg = tyro.cli(BenchMethodsConfig, args=argv, prog="ilad-bench bench methods")
    res = measure(cfg)
    print(f"profile {res['profile']}, category {res['category']}, rollouts {res['rollout']} ({res['workers']} worker(s)); {res['machine']}")
    print("sim = inside env.reset/step; policy = action sampling during rollouts; learn = everything after the rollouts")
    print("steps/s/core = control steps of whole iterations (rollouts + learning) per second per simulating process")
    print(f"{'method':<9} {'it/min':>7} {'s/it':>7} {'sim s':>7} {'policy s':>8} {'learn s':>8} {'sim %':>6} {'steps/s':>8} "
          f"{'steps/s/core':>12} {'setup s':>8}  (traj/it, envs, cores)")
    for name, m in res["methods"].items():
        print(
            f"{name:<9} {m['iterations_per_minute']:>7.2f} {m['seconds_per_iteration']:>7.2f} {m['simulation_s']:>7.2f} {m['rollout_policy_s']:>8.2f} "
            f"{m['learning_s']:>8.2f} {100 * m['simulation_share']:>5.0f}% {m['env_steps_per_s_in_rollouts']:>8.0f} "
            f"{m['control_steps_per_s_per_core']:>12.0f} {m['setup_s']:>8.1f}  ({m['trajectories_per_iter']}, {m['num_envs']}, {m['cores']})"
        )
    from ilad_bench.bench.env import breakdown_text

    for name, m in res["methods"].items():
        if "lean_us_per_env_step" in m:
            print(f"{name} rollouts' lean step, per env step: {breakdown_text(m['lean_us_per_env_step'])}")
    if "step_rates" in res:
        r = res["step_rates"]
        print(f"same machine, same run, oracle episodes in one process: env.step {r['env_step_steps_per_s']:.0f} steps/s, "
              f"lean step ({r['num_envs']} envs) {r['lean_steps_per_s']:.0f}, physics only {r['physics_steps_per_s']:.0f} "
              f"(lean = {r['lean_vs_env_step']:.2f}x env.step; physics ceiling {r['lean_vs_physics']:.2f}x lean)")
    if cfg.json_out is not None:
        from ilad_bench.io import atomic_write_json

        atomic_write_json(cfg.json_out, res)
    return 0
