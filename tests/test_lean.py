"""Lean batched rollouts (ilad_bench.tasks.lean, issue 12) against ManiSkill's own `env.step`:
the same seeds and actions give bitwise the same observations, rewards, flags and info over whole
episodes, for every category, for both obs modes, in one process and split over worker processes."""

from __future__ import annotations

import pytest
import torch

from ilad_bench.errors import IladBenchError
from ilad_bench.tasks import RelocateTaskFactory, make_vec_env
from ilad_bench.tasks.lean import LeanRelocateVecEnv
from ilad_bench.tasks.oracle import RelocateOracle

CATEGORIES = ("bottle", "remote", "mug", "can", "camera")
INFO_KEYS = ("success", "fail", "lifted", "touching", "obj_to_goal_dist", "elapsed_steps")


def _oracle_actions(obs: dict, oracle: RelocateOracle, gen: torch.Generator) -> torch.Tensor:
    """The oracle's actions (grasp, lift, carry: contacts and the lifted reward terms happen)
    plus exploration noise, clipped a little past [-1, 1] (both paths must clip alike)."""
    a = oracle.act(obs)
    return (a + 0.3 * torch.randn(a.shape, generator=gen)).clamp(-1.2, 1.2)


def _episodes(category: str, obs_mode: str, seeds: list[int], steps: int, workers: int = 1) -> tuple[list, list]:
    """Run the same episodes through `env.step` (one in-process env per seed) and through one
    lean batch of len(seeds) envs; return both traces."""
    gyms = [make_vec_env(category, 1, obs_mode=obs_mode, object_ids=None) for _ in seeds]
    lean = LeanRelocateVecEnv(category, len(seeds), obs_mode=obs_mode, workers=workers)
    oracle = RelocateOracle()
    gen = torch.Generator().manual_seed(0)
    try:
        ref_trace, lean_trace = [], []
        ref = [g.reset(seed=s) for g, s in zip(gyms, seeds)]
        lobs, _ = lean.reset(seed=seeds)
        # both name each episode's object (what the evaluation records per trial), the same ones
        assert lean.object_ids() == [oid for g in gyms for oid in g.object_ids()]
        ref_obs = {k: torch.cat([o[0][k] for o in ref]) for k in ref[0][0]}
        ref_trace.append(ref_obs)
        lean_trace.append(lobs)
        for _ in range(steps):
            action = _oracle_actions(ref_obs, oracle, gen)
            outs = [g.step(action[i:i + 1]) for i, g in enumerate(gyms)]
            ref_obs = {k: torch.cat([o[0][k] for o in outs]) for k in outs[0][0]}
            ref_step = (ref_obs, torch.cat([o[1] for o in outs]), torch.cat([o[2] for o in outs]),
                        torch.cat([o[3] for o in outs]), {k: torch.cat([o[4][k].reshape(1) for o in outs]) for k in INFO_KEYS})
            lobs, lrew, lterm, ltrunc, linfo = lean.step(action)
            ref_trace.append(ref_step)
            lean_trace.append((lobs, lrew, lterm, ltrunc, {k: linfo[k] for k in INFO_KEYS}))
        return ref_trace, lean_trace
    finally:
        for g in gyms:
            g.close()
        lean.close()


def _assert_same(ref_trace: list, lean_trace: list) -> None:
    for k in ref_trace[0]:
        assert torch.equal(ref_trace[0][k], lean_trace[0][k]), f"reset obs {k} differs"
    touched = lifted = False
    for t, (r, l) in enumerate(zip(ref_trace[1:], lean_trace[1:]), start=1):
        for k in r[0]:
            assert torch.equal(r[0][k], l[0][k]), f"step {t}: obs {k} differs (max {float((r[0][k] - l[0][k]).abs().max())})"
        assert torch.equal(r[1].float(), l[1]), f"step {t}: reward differs: {r[1]} vs {l[1]}"
        assert torch.equal(r[2].bool(), l[2].bool()), f"step {t}: terminated differs"
        assert torch.equal(r[3].bool(), l[3].bool()), f"step {t}: truncated differs"
        for k in INFO_KEYS:
            assert torch.equal(r[4][k].to(l[4][k].dtype), l[4][k]), f"step {t}: info {k} differs"
        touched |= bool(l[4]["touching"].any())
        lifted |= bool(l[4]["lifted"].any())
    assert touched and lifted, "the episodes never lifted the object: the contact and lift terms went unchecked"


@pytest.mark.slow
@pytest.mark.parametrize("category", CATEGORIES)
def test_lean_step_equals_env_step_whole_episodes(category: str) -> None:
    ref, lean = _episodes(category, "state", [11, 12], steps=100)
    _assert_same(ref, lean)
    assert bool(lean[-1][3].all()), "the episodes must end by the time limit, as with env.step"


def test_lean_step_equals_env_step_short() -> None:
    ref, lean = _episodes("bottle", "state", [3, 4, 5], steps=70)
    _assert_same(ref, lean)


@pytest.mark.slow
def test_lean_step_equals_env_step_pointcloud_and_workers() -> None:
    ref, lean = _episodes("can", "pointcloud", [5, 6, 7], steps=75, workers=2)
    _assert_same(ref, lean)


def test_factory_rollout_choice_and_errors() -> None:
    lean = RelocateTaskFactory("bottle").make(2)
    try:
        assert isinstance(lean, LeanRelocateVecEnv) and lean.num_envs == 2 and lean.max_episode_steps == 100
    finally:
        lean.close()
    with pytest.raises(IladBenchError, match="rollout"):
        RelocateTaskFactory("bottle", rollout="fast")
    with pytest.raises(IladBenchError, match="workers"):
        RelocateTaskFactory("bottle", workers=0)
    with pytest.raises(IladBenchError, match="reward"):
        LeanRelocateVecEnv("bottle", 1, reward_mode="sparse")


def test_harness_hands_rollout_and_cores_to_the_task_factory() -> None:
    from ilad_bench.harness.job import _make_factory
    from ilad_bench.profiles import load_profile

    prof = load_profile("smoke", ["task.rollout=gym"])
    factory = _make_factory(prof, object(), "bottle", ["bottle-004"], workers=2)
    assert (factory.rollout, factory.workers, factory.object_ids) == ("gym", 2, ["bottle-004"])
    assert _make_factory(load_profile("smoke"), object(), "bottle", None).rollout == "lean"


def test_step_breakdown_accounts_for_the_step_time() -> None:
    """`step_breakdown_s`: every part of the lean step timed, the physics the same figure as
    `physics_time_s`, the parts within the wall time of the `step` calls, and the counts kept
    after `close` (`bench methods` reads them from closed training envs)."""
    from ilad_bench.bench.env import step_breakdown_us
    from ilad_bench.tasks.lean import STEP_PARTS

    env = LeanRelocateVecEnv("bottle", 2)
    try:
        obs, _ = env.reset(seed=[3, 4])
        oracle = RelocateOracle()
        for _ in range(5):
            obs = env.step(oracle.act(obs))[0]
        before_close = env.step_breakdown_s()
    finally:
        env.close()
    parts = env.step_breakdown_s()
    assert parts == before_close and env.steps_taken == 5
    assert set(parts) == {*STEP_PARTS, "step_wall"} and all(parts[k] > 0 for k in STEP_PARTS)
    assert parts["physics"] == env.physics_time_s
    assert sum(parts[k] for k in STEP_PARTS) <= parts["step_wall"]
    us = step_breakdown_us(parts, env_steps=10)
    assert us["total"] == pytest.approx(1e5 * parts["step_wall"]) and us["other"] >= 0
    assert sum(v for k, v in us.items() if k != "total") == pytest.approx(us["total"])


def test_bench_methods_reports_the_lean_step_breakdown() -> None:
    """`bench methods` reads the breakdown of the method's own rollouts (its envs are closed by
    then): every part, per env step, adding up to the step's time."""
    from ilad_bench.bench.methods import BenchMethodsConfig, measure
    from ilad_bench.tasks.lean import STEP_PARTS

    res = measure(BenchMethodsConfig(profile="smoke", methods=("rl",), iterations=2, rates=False))
    us = res["methods"]["rl"]["lean_us_per_env_step"]
    assert set(us) == {*STEP_PARTS, "other", "total"} and all(us[k] > 0 for k in STEP_PARTS)
    assert sum(v for k, v in us.items() if k != "total") == pytest.approx(us["total"])
    gym = measure(BenchMethodsConfig(profile="smoke", methods=("rl",), iterations=1, rates=False, rollout="gym"))
    assert "lean_us_per_env_step" not in gym["methods"]["rl"]  # no lean steps in this process
