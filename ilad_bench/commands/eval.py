"""`ilad-bench eval`: re-evaluate a run's final (or a chosen) checkpoint, optionally with a video."""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import sys
from pathlib import Path
from typing import Any, Literal

import tyro

from ilad_bench.errors import IladBenchError


@dataclasses.dataclass
class EvalConfig:
    """Evaluate the checkpoint RUN_DIR finished with (its newest while it trains, or --iteration's)
    with the harness's protocol (deterministic actions, the same fixed evaluation seeds as
    `ilad-bench run`) and print the result as JSON.
    With --video, also record the first trials as an MP4 (the paper's Fig. 4; needs Vulkan)."""

    run_dir: tyro.conf.Positional[Path]
    """A run folder: <runs>/<method>[-<variant>]/<category>/seed<k>."""
    split: Literal["test", "train"] = "test"
    """Objects to evaluate on: test (unseen) or train."""
    trials: int | None = None
    """Trials (default: the run profile's harness.eval_trials)."""
    video: Path | None = None
    """Write an MP4 of the first trials here (one environment, rendered by the simulator)."""
    video_trials: int = 3
    """Trials recorded in the video."""
    out: Path | None = None
    """Also write the result JSON here (atomically)."""
    iteration: int | None = None
    """Evaluate the checkpoint of this iteration instead of the one the run finished with (or its
    newest, while it trains): test success along training. A run keeps its newest
    harness.keep_checkpoints (2 by default; not hashed: `--set harness.keep_checkpoints=13` keeps
    every checkpoint of 300 iterations saved every 25). Training up to an iteration does not depend
    on the total (the built-in methods), so iteration N of a longer run is what a run of N
    iterations would end with."""
    goal_gain: bool = False
    """Also measure goal following (the relocate task): at every step, the policy's palm action
    with the goal shifted by +-goal-shift along x, y and z; reports the palm action's change per
    metre of goal by axis and episode phase (near 0: a policy that ignores the goal). Same trials
    and actions as without it; 7 policy calls per step instead of 1."""
    goal_shift: float = 0.1
    """The goal shift of --goal-gain, metres."""
    hold_at_goal: float = 0.0
    """A probe (the relocate task), metres: evaluate with the palm's translation action set to 0
    while the object is within this distance of the goal (0: off). Success with it minus without
    is the part of a policy's gap that is stopping at the goal. Not with --goal-gain."""


class _RecordingEnv:
    """Wraps a single-env VecEnv and keeps a rendered frame after each reset and step."""

    def __init__(self, env: Any):
        self.env = env
        self.frames: list[Any] = []
        self.num_envs, self.max_episode_steps = env.num_envs, env.max_episode_steps
        self.single_action_dim = env.single_action_dim

    def _frame(self) -> None:
        import numpy as np

        render = getattr(self.env, "render", None)
        if render is None and getattr(self.env, "unwrapped", None) is not None:
            render = self.env.unwrapped.render
        if render is None:
            raise IladBenchError(f"{type(self.env).__name__} cannot render (no render() and no in-process env)")
        img = render()
        if hasattr(img, "detach"):
            img = img.detach().cpu().numpy()
        img = np.asarray(img)
        self.frames.append(img[0] if img.ndim == 4 else img)

    def reset(self, seed: Any = None, options: dict | None = None) -> Any:
        out = self.env.reset(seed=seed, options=options)
        self._frame()
        return out

    def step(self, action: Any) -> Any:
        out = self.env.step(action)
        self._frame()
        return out

    def close(self) -> None:
        self.env.close()


def main(argv: list[str]) -> int:
    """Evaluate and print the result."""
    import numpy as np

    from ilad_bench.checkpoints import FileCheckpointStore, MetricsLogger
    from ilad_bench.harness.evaluate import SPLIT_SEED_OFFSET, evaluate_split
    from ilad_bench.harness.job import job_context, job_from_run_dir, make_tasks, seed_job
    from ilad_bench.io import atomic_write_json, read_json

    cfg = tyro.cli(EvalConfig, args=argv, prog="ilad-bench eval")
    if cfg.goal_shift <= 0:
        raise IladBenchError(f"--goal-shift must be a positive distance in metres (default 0.1), got {cfg.goal_shift}")
    if cfg.hold_at_goal < 0 or not math.isfinite(cfg.hold_at_goal):
        raise IladBenchError(f"--hold-at-goal must be a distance in metres (e.g. 0.05; 0 turns it off), got {cfg.hold_at_goal}")
    if cfg.hold_at_goal > 0 and cfg.goal_gain:
        raise IladBenchError("--goal-gain measures the policy's own actions and --hold-at-goal changes them: give one of the two")
    job = job_from_run_dir(cfg.run_dir)
    spec, mcfg, _, _ = job.resolve()
    prof = job.profile
    h = prof["harness"]
    seed_job(job.seed, int(h["torch_threads"]))  # the run's threads: another count gives other trials
    store = FileCheckpointStore(cfg.run_dir)
    done_file = Path(cfg.run_dir) / "train_done.json"
    if cfg.iteration is not None:  # a chosen checkpoint
        if cfg.iteration < 0:
            raise IladBenchError(f"--iteration must be a checkpoint's iteration (0 or more), got {cfg.iteration}")
        it, state = cfg.iteration, store.load(cfg.iteration)
    elif done_file.exists():  # a finished run: the checkpoint it finished with, verified by hash
        try:
            done = read_json(done_file)
        except ValueError as e:
            raise IladBenchError(f"{done_file} is unreadable ({e}); delete it and rerun the job to redo the final evaluation") from e
        it, state = store.load_finished(done)
    else:  # still training: its newest loadable checkpoint
        found = store.load_latest()
        if found is None:
            raise IladBenchError(f"{cfg.run_dir} has no loadable checkpoint yet (checkpoints/ckpt_*.pt)")
        it, state, _ = found
    trials = cfg.trials or int(h["eval_trials"])
    seed_base = int(h["eval_seed"]) + SPLIT_SEED_OFFSET[cfg.split]
    tasks = make_tasks(prof, mcfg, job.category)
    # no demos: making them (if they are not there) is not evaluation's business
    ctx = job_context(prof, tasks["train"], job.seed, cfg.run_dir, rng=np.random.default_rng(job.seed),
                      logger=MetricsLogger(cfg.run_dir, prefix="[eval] "), checkpoints=store)
    agent = spec.load_agent(mcfg, state, ctx)
    split_args = (agent, tasks[cfg.split], cfg.split, trials, int(prof["task"]["num_envs"]), int(h["eval_seed"]))
    if cfg.goal_gain:
        from ilad_bench.harness.goal_gain import goal_gain

        probe = evaluate_split(*split_args, run=functools.partial(goal_gain, shift=cfg.goal_shift))
        res = {**probe.pop("evaluation"), "goal_gain": probe}
    elif cfg.hold_at_goal > 0:
        from ilad_bench.harness.goal_gain import hold_at_goal

        res = {**evaluate_split(*split_args, run=functools.partial(hold_at_goal, radius=cfg.hold_at_goal)),
               "hold_at_goal_m": cfg.hold_at_goal}
    else:
        res = evaluate_split(*split_args)
    res = {"run_dir": str(cfg.run_dir), "split": cfg.split, "iteration": it, **res}
    if cfg.video is not None:
        _video(cfg, prof, mcfg, job, agent, seed_base)
        res["video"] = str(cfg.video)
    if cfg.out is not None:
        atomic_write_json(cfg.out, res)
    summary = {k: v for k, v in res.items() if k not in ("per_trial", "per_object")}
    print(json.dumps(summary, indent=2))
    if res.get("per_object"):
        print("per object, worst first (success_at_end, trials): " + per_object_line(res["per_object"]))
    return 0


def per_object_line(per_object: dict[str, dict[str, Any]]) -> str:
    """`evaluate`'s `per_object` as one line, the objects with the lowest success first (ties in
    the order of their first trials): "remote-056 0.00 (5), remote-036 0.00 (2), ..."."""
    order = sorted(per_object.items(), key=lambda kv: kv[1]["success_at_end"])
    return ", ".join(f"{oid} {v['success_at_end']:.2f} ({v['trials']})" for oid, v in order)


def _video(cfg: EvalConfig, prof: dict, mcfg: Any, job: Any, agent: Any, seed_base: int) -> None:
    from ilad_bench.devices import vulkan_status
    from ilad_bench.harness.evaluate import evaluate
    from ilad_bench.harness.job import make_tasks

    ok, detail = vulkan_status()
    if not ok:
        raise IladBenchError(f"--video needs a Vulkan render device, and there is none ({detail}); "
                             "see `ilad-bench doctor` for the fix, or leave out --video")
    from ilad_bench.io import atomic_write_video

    tasks = make_tasks(prof, mcfg, job.category, env_kwargs={"render_mode": "rgb_array", "render_backend": "cpu"})
    env = _RecordingEnv(tasks[cfg.split].make(1, split=cfg.split, seed=int(prof["harness"]["eval_seed"])))
    try:
        evaluate(agent, env, cfg.video_trials, seed_base)
    finally:
        env.close()
    if not env.frames:
        raise IladBenchError("the environment rendered no frames")
    atomic_write_video(cfg.video, env.frames, fps=20)
    print(f"wrote {cfg.video} ({len(env.frames)} frames)", file=sys.stderr)
