"""A small real task and method for the harness tests, plus tests of the evaluator with them.

`ToyTaskFactory` makes a batched 2-D point-reaching environment (torch, no auto-reset): the
"object" starts at a position and must be brought within 0.1 of a goal. Start and goal are drawn
from the reset seed of each environment; the test split draws goals from a wider region than
the train split (unseen conditions). `METHOD` is a real learner: a linear gain policy
a = clip(k * (goal - pos) + b) trained by seeded random search on training rollouts, resuming
from its newest checkpoint. Both follow `ilad_bench.api` exactly, as a third-party plugin would.
Other tests use them with `--method test_harness_toy:METHOD --set task.factory=test_harness_toy:ToyTaskFactory`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import signal
import time
from typing import Any

import numpy as np
import pytest
import torch

from ilad_bench.api import MethodContext, MethodSpec

TOY_SETTINGS = ["task.factory=test_harness_toy:ToyTaskFactory", "task.build_assets=false"]


class ToyVecEnv:
    """Batched point reaching: state = (pos, goal - pos), action (B, 2) in [-1, 1]."""

    max_episode_steps = 15
    single_action_dim = 2

    def __init__(self, num_envs: int, split: str, seed: int):
        self.num_envs = num_envs
        self.split = split
        self.pos = torch.zeros(num_envs, 2)
        self.goal = torch.zeros(num_envs, 2)
        self.t = 0
        self._rng = np.random.default_rng(seed)

    def _obs(self) -> dict[str, torch.Tensor]:
        state = torch.cat([self.pos, self.goal - self.pos], dim=1)
        cloud = self.pos[:, None, :].expand(-1, 4, -1).clone()
        return {"state": state, "object_pointcloud": torch.cat([cloud, torch.zeros(self.num_envs, 4, 1)], dim=2)}

    def reset(self, seed: int | list[int] | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Draw start and goal per environment from its seed."""
        if seed is None:
            seeds = [int(s) for s in self._rng.integers(0, 2**31, self.num_envs)]
        elif isinstance(seed, int):
            seeds = [seed + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
        span = 0.4 if self.split == "train" else 0.6
        for i, s in enumerate(seeds):
            r = np.random.default_rng(s)
            self.pos[i] = torch.as_tensor(r.uniform(-0.2, 0.2, 2), dtype=torch.float32)
            self.goal[i] = torch.as_tensor(r.uniform(-span, span, 2), dtype=torch.float32)
        self.t = 0
        return self._obs(), {}

    def step(self, action: Any) -> tuple[dict, torch.Tensor, torch.Tensor, torch.Tensor, dict]:
        a = torch.as_tensor(action, dtype=torch.float32).clamp(-1, 1)
        self.pos = self.pos + 0.05 * a
        self.t += 1
        dist = (self.goal - self.pos).norm(dim=1)
        success = dist < 0.1
        truncated = torch.full((self.num_envs,), self.t >= self.max_episode_steps)
        return self._obs(), -dist, torch.zeros(self.num_envs, dtype=torch.bool), truncated, {
            "success": success, "fail": torch.zeros(self.num_envs, dtype=torch.bool)}

    def close(self) -> None:
        pass


class ToyTaskFactory:
    """TaskFactory of the toy task (same signature as the relocate task's)."""

    env_id = "ToyReach-v0"

    def __init__(self, category: str, obs_mode: str = "state", backend: str = "physx_cpu",
                 object_ids: list[str] | None = None, env_kwargs: dict | None = None):
        self.category = category

    def make(self, num_envs: int, *, split: str = "train", seed: int = 0) -> ToyVecEnv:
        return ToyVecEnv(num_envs, split, seed)


@dataclasses.dataclass
class ToyConfig:
    """Random-search gain policy."""

    iterations: int = 6
    """Training iterations."""
    episodes: int = 4
    """Training episodes per iteration and candidate."""
    gain0: float = 0.0
    """Initial gain (0 = the policy does not move)."""
    step_delay_s: float = 0.0
    """Extra wall time per iteration (lets tests kill a job mid-training)."""
    fail_while: str = ""
    """Raise a plain RuntimeError at iteration 2 while this file exists ("": never; tests of
    failure reporting: deleting the file is the fix, the config stays the same)."""
    die_while: str = ""
    """At iteration 2, kill this job's own process with SIGKILL (as kill -9 or the OOM killer
    would) if this file can be removed: in a sweep, only the first job to get there dies ("":
    never; tests of a worker that dies: the config stays the same for the resume)."""
    checkpoint_every: int = 1
    """Checkpoint interval in iterations."""


class ToyAgent:
    """a = clip(k * (goal - pos) + b)."""

    def __init__(self, k: float, b: np.ndarray):
        self.k, self.b = float(k), torch.as_tensor(b, dtype=torch.float32)

    def act(self, obs: dict, deterministic: bool = True) -> torch.Tensor:
        return (self.k * obs["state"][:, 2:4] + self.b).clamp(-1, 1)


def _score(agent: ToyAgent, env: ToyVecEnv, seeds: list[int]) -> float:
    obs, _ = env.reset(seed=seeds)
    total = torch.zeros(env.num_envs)
    for _ in range(env.max_episode_steps):
        obs, r, _, _, _ = env.step(agent.act(obs))
        total += r
    return float(total.mean())


def toy_train(cfg: ToyConfig, ctx: MethodContext) -> None:
    """Seeded random search over (k, b). As the built-in methods do: report iteration k (from 0),
    then checkpoint k + 1 = the number of finished iterations; resume from latest()."""
    start, k, b = 0, cfg.gain0, np.zeros(2)
    latest = ctx.checkpoints.latest()
    if latest is not None:
        start, state = latest
        k, b = state["k"], np.asarray(state["b"])
    env = ctx.task.make(cfg.episodes, split="train", seed=ctx.seed)
    for it in range(start, cfg.iterations):
        seeds = [int(s) for s in ctx.rng.integers(0, 10**6, cfg.episodes)]
        best = _score(ToyAgent(k, b), env, seeds)
        cand_k = k + float(ctx.rng.normal(0, 4.0))
        cand_b = b + torch.randn(2).numpy() * 0.1  # torch's RNG: restored on resume too
        cand = _score(ToyAgent(cand_k, cand_b), env, seeds)
        if cand > best:
            k, b, best = cand_k, cand_b, cand
        if cfg.step_delay_s:
            time.sleep(cfg.step_delay_s)
        if it == 2 and cfg.fail_while and os.path.exists(cfg.fail_while):
            raise RuntimeError(f"toy failure at iteration {it}\nsecond line of the message")
        if it == 2 and cfg.die_while:
            with contextlib.suppress(FileNotFoundError):
                os.remove(cfg.die_while)  # only one job removes it
                os.kill(os.getpid(), signal.SIGKILL)
        ctx.report(it, {"return": best, "gain": k}, ToyAgent(k, b))
        if (it + 1) % cfg.checkpoint_every == 0 or it + 1 == cfg.iterations:
            ctx.checkpoints.save(it + 1, {"k": k, "b": b.tolist()})


METHOD = MethodSpec(
    name="toy",
    summary="Random-search gain policy on the toy task (harness tests).",
    config_cls=ToyConfig,
    train=toy_train,
    load_agent=lambda cfg, state, ctx: ToyAgent(state["k"], np.asarray(state["b"])),
    variant=lambda cfg: "" if cfg.gain0 == 0.0 else f"k0={cfg.gain0:g}",
)


# --- tests of the evaluator on the toy task --------------------------------------------------

def test_evaluate_counts_success_at_end_and_once() -> None:
    from ilad_bench.harness.evaluate import evaluate

    env = ToyVecEnv(3, "train", 0)
    still = evaluate(ToyAgent(0.0, np.zeros(2)), env, 5, seed_base=100)
    good = evaluate(ToyAgent(20.0, np.zeros(2)), env, 5, seed_base=100)
    assert still["trials"] == 5 and len(good["per_trial"]) == 5
    assert [t["seed"] for t in good["per_trial"]] == [100, 101, 102, 103, 104]
    assert good["success_at_end"] == 1.0 and good["success_once"] == 1.0
    assert good["return"] > still["return"]
    drift = evaluate(ToyAgent(2.0, np.array([0.6, 0.0])), ToyVecEnv(3, "train", 0), 9, seed_base=7)
    assert all(t["success_once"] or not t["success_at_end"] for t in drift["per_trial"])


class LiftingToyVecEnv(ToyVecEnv):
    """The toy task with the relocate task's graded info: `lifted` (x > 0), the goal distance, and
    the object's pose (x, y, z = 0.5, identity quaternion) and the goal (x, y, z = 0.5)."""

    def step(self, action: Any) -> tuple[dict, torch.Tensor, torch.Tensor, torch.Tensor, dict]:
        obs, reward, term, trunc, info = super().step(action)
        n = self.pos.shape[0]
        pose = torch.cat([self.pos, torch.full((n, 1), 0.5), torch.tensor([[1.0, 0.0, 0.0, 0.0]]).expand(n, 4)], dim=1)
        info.update(lifted=self.pos[:, 0] > 0, obj_to_goal_dist=(self.goal - self.pos).norm(dim=1),
                    object_pose=pose, goal_pos=torch.cat([self.goal, torch.full((n, 1), 0.5)], dim=1))
        return obs, reward, term, trunc, info


def test_evaluate_reports_lifted_and_goal_distance_at_the_end() -> None:
    from ilad_bench.harness.evaluate import evaluate

    assert evaluate(ToyAgent(0.0, np.zeros(2)), ToyVecEnv(2, "train", 0), 2, seed_base=3)["lifted_at_end"] is None
    env = LiftingToyVecEnv(2, "train", 0)
    # a constant push +x (0.05 per step, 15 steps) ends every trial at x = x0 + 0.75 > 0: lifted
    right = evaluate(ToyAgent(0.0, np.array([1.0, 0.0])), env, 4, seed_base=3)
    left = evaluate(ToyAgent(0.0, np.array([-1.0, 0.0])), env, 4, seed_base=3)
    assert right["lifted_at_end"] == 1.0 and left["lifted_at_end"] == 0.0
    assert all(t["lifted_at_end"] for t in right["per_trial"])
    env.reset(seed=3)
    goal, start = env.goal[0].clone(), env.pos[0].clone()
    end = start + torch.tensor([0.75, 0.0])
    assert right["per_trial"][0]["goal_dist_at_end"] == pytest.approx(float((goal - end).norm()), abs=1e-5)
    # per trial, where the object ended and the goal, [x, y, z] (the pose's quaternion left out)
    assert right["per_trial"][0]["object_pos_at_end"] == pytest.approx([*end.tolist(), 0.5], abs=1e-4)
    assert right["per_trial"][0]["goal_pos"] == pytest.approx([*goal.tolist(), 0.5], abs=1e-4)
    assert right["per_trial"][0]["goal_pos"] == left["per_trial"][0]["goal_pos"]
    assert "object_pos_at_end" not in evaluate(ToyAgent(0.0, np.zeros(2)), ToyVecEnv(2, "train", 0), 2, seed_base=3)["per_trial"][0]


def test_evaluate_is_fixed_by_seed_base() -> None:
    from ilad_bench.harness.evaluate import evaluate

    agent = ToyAgent(3.0, np.zeros(2))
    a = evaluate(agent, ToyVecEnv(2, "test", 0), 6, seed_base=50)
    b = evaluate(agent, ToyVecEnv(4, "test", 9), 6, seed_base=50)  # other batch size, same trials
    assert a["per_trial"] == b["per_trial"]


METHOD_B = dataclasses.replace(METHOD, name="toy_b", summary="The toy learner under a second name.")


def test_goal_gain_of_a_proportional_controller_is_its_gain() -> None:
    from ilad_bench.harness.evaluate import evaluate
    from ilad_bench.harness.goal_gain import goal_gain

    columns = {0: [2], 1: [3]}  # the toy's state (pos, goal - pos): the goal moves columns 2, 3
    agent = ToyAgent(0.5, np.zeros(2))  # a = 0.5 (goal - pos), never clipped on these trials
    res = goal_gain(agent, ToyVecEnv(3, "test", 0), 5, seed_base=20, shift=0.05, goal_columns=columns)
    # the probe changes nothing about the evaluation: same trials, same actions
    assert res["evaluation"]["per_trial"] == evaluate(agent, ToyVecEnv(3, "test", 0), 5, seed_base=20)["per_trial"]
    # 15-step episodes: only the first phase; 5 trials x 15 steps (not the last batch's spare env)
    assert [p["steps"] for p in res["phases"]] == ["0-29"] and res["phases"][0]["samples"] == 5 * 15
    assert res["phases"][0]["gain"] == pytest.approx({"x": 0.5, "y": 0.5}, abs=1e-3)
    assert res["phases"][0]["cross"] == pytest.approx(0.0, abs=1e-3)
    # a policy that ignores the goal (a constant push) has no gain
    blind = goal_gain(ToyAgent(0.0, np.array([0.3, -0.2])), ToyVecEnv(3, "test", 0), 5, seed_base=20, goal_columns=columns)
    assert blind["phases"][0]["gain"] == {"x": 0.0, "y": 0.0}
    with pytest.raises(ValueError, match="positive"):
        goal_gain(agent, ToyVecEnv(3, "test", 0), 5, seed_base=20, shift=0.0, goal_columns=columns)


def test_held_actions_zero_the_palm_only_near_the_goal_hand_computed() -> None:
    from ilad_bench.harness.goal_gain import held_actions

    actions = torch.tensor([[0.5, -0.5, 0.2, 0.9], [0.5, -0.5, 0.2, 0.9], [0.1, 0.1, 0.1, 0.1]])
    state = torch.tensor([[7.0, 0.03, 0.04, 0.0], [7.0, 0.06, 0.08, 0.0], [7.0, 0.0, 0.0, 0.0499]])
    held = held_actions(actions, state, 0.06, distance_columns=[1, 2, 3], palm_columns=(0, 1, 2))
    # row 0: |(0.03, 0.04, 0)| = 0.05 < 0.06 -> palm held, the finger column kept; row 1: 0.1, unchanged
    assert torch.equal(held, torch.tensor([[0.0, 0.0, 0.0, 0.9], [0.5, -0.5, 0.2, 0.9], [0.0, 0.0, 0.0, 0.1]]))
    assert torch.equal(actions[0], torch.tensor([0.5, -0.5, 0.2, 0.9]))  # a copy: the input is left alone


def test_hold_at_goal_keeps_every_arrival() -> None:
    from ilad_bench.harness.evaluate import evaluate
    from ilad_bench.harness.goal_gain import hold_at_goal

    push = ToyAgent(0.0, np.array([0.6, -0.4]))  # a constant push: passes through the goals it meets
    free = evaluate(push, ToyVecEnv(4, "test", 0), 40, seed_base=7)["per_trial"]
    held = hold_at_goal(push, ToyVecEnv(4, "test", 0), 40, seed_base=7, radius=0.1, distance_columns=[2, 3],
                        palm_columns=(0, 1))["per_trial"]
    passed = [f["success_once"] and not f["success_at_end"] for f in free]
    assert any(passed)  # the probe has something to show on these trials
    # held: the toy's success radius is the hold radius, so each trial that arrives stays (its
    # arrival is the free run's, the same actions up to it), and no other trial succeeds
    assert [h["success_at_end"] for h in held] == [f["success_once"] for f in free]
    assert [h["success_once"] for h in held] == [f["success_once"] for f in free]
    with pytest.raises(ValueError, match="positive distance"):
        hold_at_goal(push, ToyVecEnv(4, "test", 0), 4, seed_base=7, radius=0.0, distance_columns=[2, 3])


def test_summarize_gains_by_phase_hand_computed() -> None:
    from ilad_bench.harness.goal_gain import summarize_gains

    steps = np.array([0, 29, 30, 75])
    gains = np.zeros((4, 2, 2))
    gains[:, 0, 0] = [1.0, 3.0, 5.0, -2.0]  # d a_x / d goal_x
    gains[:, 1, 1] = [0.0, 1.0, 0.0, 4.0]  # d a_y / d goal_y
    gains[:, 0, 1] = [2.0, -2.0, 0.0, 1.0]  # d a_y / d goal_x: the cross term
    rows = summarize_gains(steps, gains, axes=("x", "y"), phases=((0, 30), (30, 60), (60, None), (200, 300)))
    assert [r["steps"] for r in rows] == ["0-29", "30-59", "60-end"]  # the empty phase left out
    assert rows[0] == {"steps": "0-29", "gain": {"x": 2.0, "y": 0.5}, "cross": 1.0, "samples": 2}  # |2|,|-2|,0,0
    assert rows[1]["gain"] == {"x": 5.0, "y": 0.0} and rows[1]["cross"] == 0.0
    assert rows[2]["gain"] == {"x": -2.0, "y": 4.0} and rows[2]["cross"] == 0.5  # (|1| + 0) / 2


class NamedToyVecEnv(ToyVecEnv):
    """The toy task whose episodes name an object, as the suite's envs do (`object_ids()`): "odd"
    or "even" by the parity of the reset seed."""

    def reset(self, seed: int | list[int] | None = None, options: dict | None = None) -> tuple[dict, dict]:
        seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else list(seed)
        self.names = ["odd" if s % 2 else "even" for s in seeds]
        return super().reset(seed=seeds, options=options)

    def object_ids(self) -> list[str]:
        return list(self.names)


def test_evaluate_names_each_trials_object_and_sums_success_per_object() -> None:
    from ilad_bench.harness.evaluate import evaluate, per_object_success

    assert "object_id" not in evaluate(ToyAgent(0.0, np.zeros(2)), ToyVecEnv(2, "train", 0), 3, seed_base=4)["per_trial"][0]
    # 5 trials in batches of 2 (the last batch's spare env is no trial): seeds 4..8
    res = evaluate(ToyAgent(20.0, np.zeros(2)), NamedToyVecEnv(2, "train", 0), 5, seed_base=4)
    assert [t["object_id"] for t in res["per_trial"]] == ["even", "odd", "even", "odd", "even"]
    assert res["per_object"] == {"even": {"trials": 3, "success_at_end": 1.0}, "odd": {"trials": 2, "success_at_end": 1.0}}
    # by hand: a wins 1 of 2, b 0 of 1, c 1 of 1, in the order of their first trials; unnamed trials left out
    trials = [{"object_id": "b", "success_at_end": False}, {"object_id": "a", "success_at_end": True},
              {"object_id": "a", "success_at_end": False}, {"success_at_end": True}, {"object_id": "c", "success_at_end": True}]
    assert list(per_object_success(trials).items()) == [("b", {"trials": 1, "success_at_end": 0.0}),
                                                        ("a", {"trials": 2, "success_at_end": 0.5}),
                                                        ("c", {"trials": 1, "success_at_end": 1.0})]
    assert per_object_success([{"success_at_end": True}]) == {}


def test_eval_prints_the_objects_worst_first() -> None:
    from ilad_bench.commands.eval import per_object_line

    line = per_object_line({"a": {"trials": 2, "success_at_end": 0.5}, "b": {"trials": 5, "success_at_end": 0.0},
                            "c": {"trials": 1, "success_at_end": 0.5}})
    assert line == "b 0.00 (5), a 0.50 (2), c 0.50 (1)"
