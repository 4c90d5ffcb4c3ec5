"""Policy inputs and exploration (issue 11, part B): the policy's state normalizer, the per-dimension
log std from the demos with its floor, and the NPG step's line-search options. Hand-computed
values where possible; the trainer-level tests run the real `Trainer` on the toy task of
`test_harness_toy` (a 4-D state, 2-D actions, 4-point clouds), which takes well under a second."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from test_harness_toy import ToyTaskFactory

from ilad_bench.baselines.dapg_pc import DAPGPCConfig
from ilad_bench.baselines.rl import RLConfig
from ilad_bench.errors import IladBenchError
from ilad_bench.learning.context import local_context
from ilad_bench.learning.networks import GaussianPolicy, ObsNormalizer, PointNetEncoder, gaussian_kl, gaussian_log_prob
from ilad_bench.learning.npg import NPGConfig, npg_step
from ilad_bench.learning.rollout import collect_rollouts
from ilad_bench.learning.scripted import RecordedDemos
from ilad_bench.learning.trainer import PolicyAgent, Trainer, TrainerSpec, policy_from_state

# Demo states: dims 0 and 2 take 4 values (mean 3 / 4, population var 5), dims 1 and 3 are
# constant (0 and 5). Demo actions: dim 0 alternates -0.5 / 0.5 (std 0.5), dim 1 is constant 0.2.
DEMO_STATES = np.array([[0, 0, 1, 5], [2, 0, 3, 5], [4, 0, 5, 5], [6, 0, 7, 5]], np.float32)
DEMO_ACTIONS = np.array([[-0.5, 0.2], [0.5, 0.2], [-0.5, 0.2], [0.5, 0.2]], np.float32)


def toy_demos() -> RecordedDemos:
    def traj(rows: slice) -> dict[str, Any]:
        s = DEMO_STATES[rows]
        return {"obs": {"state": s, "object_pointcloud": np.zeros((len(s), 4, 3), np.float32)}, "actions": DEMO_ACTIONS[rows], "object_id": "toy"}

    return RecordedDemos([traj(slice(0, 2)), traj(slice(2, 4))])


SMALL = dict(iterations=2, trajectories_per_iter=2, num_envs=2, checkpoint_every=1, policy_hidden=(8,), baseline_hidden=(8,))


def dapg_cfg(**changes: Any) -> DAPGPCConfig:
    return DAPGPCConfig(**{**SMALL, "pointnet_widths": (8,), "pretrain_epochs": 1, "pretrain_batch_size": 2, "num_demos": 0, **changes})


def dapg_spec() -> TrainerSpec:
    return TrainerSpec(method="dapg_pc", use_pointcloud=True, pretrain=True, needs_demos=True, demo_weights=lambda inp: torch.full_like(inp.log_prob, 0.1))


def make_trainer(cfg: Any, spec: TrainerSpec, run_dir: Path, seed: int = 0, **ctx_kw: Any) -> Trainer:
    demos = toy_demos()
    ctx = local_context(ToyTaskFactory("toy"), run_dir, seed, load_demos=(lambda: demos) if spec.needs_demos else None, **ctx_kw)
    return Trainer(cfg, spec, ctx)


def toy_obs(n: int = 6) -> dict[str, torch.Tensor]:
    env = ToyTaskFactory("toy").make(n, split="test", seed=0)
    obs, _ = env.reset(seed=list(range(100, 100 + n)))
    return obs


def assert_same(a: Any, b: Any, path: str = "state") -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            assert_same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, torch.Tensor):
        assert torch.equal(a, b), path
    else:
        assert a == b, path


# --- the normalizer ---------------------------------------------------------------------------

def test_demo_normalizer_standardizes_what_it_was_fitted_on_and_clips() -> None:
    x = torch.randn(200, 3, generator=torch.Generator().manual_seed(0)) * torch.tensor([0.5, 20.0, 2.0]) + torch.tensor([1.0, -3.0, 0.0])
    norm = ObsNormalizer(3)
    norm.fit(x)
    y = norm(x)
    assert y.dtype == torch.float32
    torch.testing.assert_close(y.mean(0), torch.zeros(3), atol=1e-5, rtol=0)
    torch.testing.assert_close(y.std(0, unbiased=False), torch.ones(3), atol=1e-5, rtol=0)
    far = x.mean(0, keepdim=True) + 50 * x.std(0, unbiased=False, keepdim=True) * torch.tensor([[1.0, -1.0, 1.0]])
    torch.testing.assert_close(norm(far), torch.tensor([[10.0, -10.0, 10.0]]))
    # fit() forgets earlier statistics
    norm.fit(torch.tensor([[1.0, 1.0, 1.0], [3.0, 3.0, 3.0]]))
    assert float(norm.count) == 2 and norm.mean.tolist() == [2.0, 2.0, 2.0] and norm.var.tolist() == [1.0, 1.0, 1.0]


def test_constant_dimension_uses_the_std_floor_not_inf() -> None:
    norm = ObsNormalizer(2)
    norm.fit(torch.tensor([[1.0, 7.0], [3.0, 7.0]]))  # dim 1 constant: var 0
    y = norm(torch.tensor([[2.0, 7.0], [2.0, 7.05], [2.0, 9.0]]))
    assert torch.isfinite(y).all()
    # (7.05 - 7) / 0.01 = 5 (float32 input: 7.05 is 7.0500001907...); 9 is 200 floors away: clipped
    torch.testing.assert_close(y, torch.tensor([[0.0, 0.0], [0.0, 5.0], [0.0, 10.0]]), atol=1e-4, rtol=0)


def test_running_normalizer_update_by_hand() -> None:
    norm = ObsNormalizer(1)
    x = torch.tensor([[4.0]])
    assert torch.equal(norm(x), x)  # no statistics yet: the identity
    norm.fit(torch.tensor([[1.0], [3.0]]))
    norm.update(torch.tensor([[5.0]]))
    # {1, 3, 5}: mean 3, population var ((1-3)^2 + 0 + (5-3)^2) / 3 = 8/3
    assert float(norm.count) == 3 and float(norm.mean) == pytest.approx(3.0) and float(norm.var) == pytest.approx(8 / 3)
    assert float(norm(x)) == pytest.approx((4 - 3) / math.sqrt(8 / 3), rel=1e-6)


def test_features_forward_and_mean_from_features_agree() -> None:
    torch.manual_seed(0)
    policy = GaussianPolicy(5, 3, (16,), 0.0, PointNetEncoder((8, 8))).eval()
    obs = {"state": torch.randn(7, 5) * 30, "object_pointcloud": torch.randn(7, 16, 3)}
    with torch.no_grad():
        assert torch.equal(policy.features(obs)[:, :5], obs["state"])  # empty normalizer: raw state
        policy.obs_norm.fit(torch.randn(50, 5) * 30 + 4)
        feats = policy.features(obs)
        assert torch.equal(feats[:, :5], policy.obs_norm(obs["state"])) and not torch.equal(feats[:, :5], obs["state"])
        assert torch.equal(feats[:, 5:], policy.encoder(obs["object_pointcloud"]))  # the point cloud is not normalized
        assert torch.equal(policy.mean_from_features(feats), policy(obs))


# --- the trainer ------------------------------------------------------------------------------

def log_std_at_start(tr: Trainer) -> list[float]:
    """Run `tr` (iterations >= 1) and return the log std its first iteration starts from."""
    seen: list[list[float]] = []
    first = tr.iteration

    def iteration(env: Any, k: int) -> dict[str, float]:
        seen.append(tr.policy.log_std.tolist())
        return first(env, k)

    tr.iteration = iteration  # type: ignore[method-assign]
    tr.run()
    return seen[0]


def test_demo_statistics_and_per_dimension_log_std_after_pretraining(tmp_path: Path) -> None:
    tr = make_trainer(dapg_cfg(iterations=1, min_log_std=-2.5), dapg_spec(), tmp_path)
    tr.run()
    state = torch.load(tr.ctx.checkpoints.path(0), map_location="cpu", weights_only=False)  # saved after BC pre-training
    assert state["iteration"] == 0 and state["obs_norm"] == "demos"  # "auto" with demos
    policy = policy_from_state(state)
    norm = policy.obs_norm
    assert float(norm.count) == 4
    assert norm.mean.tolist() == [3.0, 0.0, 4.0, 5.0] and norm.var.tolist() == [5.0, 0.0, 5.0, 0.0]
    with torch.no_grad():
        y = norm(torch.from_numpy(DEMO_STATES))
        far = norm(torch.tensor([[3.0 + 100 * math.sqrt(5.0), 1.0, 4.0, 5.0]]))
    torch.testing.assert_close(y[:, [0, 2]].mean(0), torch.zeros(2))
    torch.testing.assert_close(y[:, [0, 2]].std(0, unbiased=False), torch.ones(2))
    assert torch.equal(y[:, [1, 3]], torch.zeros(4, 2))
    torch.testing.assert_close(far, torch.tensor([[10.0, 10.0, 0.0, 0.0]]))
    # log std: log 0.5 in dim 0; dim 1's demo actions are constant (log 0 = -inf): the floor
    torch.testing.assert_close(policy.log_std.detach(), torch.tensor([math.log(0.5), -2.5]))


def test_log_std_stays_scalar_without_demos_or_when_switched_off(tmp_path: Path) -> None:
    tr = make_trainer(dapg_cfg(iterations=1, init_log_std=-1.0, init_log_std_from_demos=False), dapg_spec(), tmp_path / "off")
    assert log_std_at_start(tr) == [-1.0, -1.0]
    rl = make_trainer(RLConfig(**{**SMALL, "iterations": 1}, init_log_std=-1.0), TrainerSpec(method="rl"), tmp_path / "rl")
    assert log_std_at_start(rl) == [-1.0, -1.0] and rl.obs_norm == "running"


@pytest.mark.parametrize("mode", ["running", "none", "demos"])
def test_normalizer_source_per_mode(mode: str, tmp_path: Path) -> None:
    """running: fed every iteration's rollout states (2 iterations x 2 episodes x 15 steps);
    none: never fed; demos: fitted on the 4 demo states once, frozen through the iterations."""
    if mode == "demos":
        tr = make_trainer(dapg_cfg(obs_norm="demos"), dapg_spec(), tmp_path)
    else:
        tr = make_trainer(RLConfig(**SMALL, obs_norm=mode), TrainerSpec(method="rl"), tmp_path)
    tr.run()
    norm = tr.policy.obs_norm
    assert float(norm.count) == {"running": 60, "none": 0, "demos": 4}[mode]
    if mode == "demos":
        assert norm.mean.tolist() == [3.0, 0.0, 4.0, 5.0]


def test_running_normalizer_takes_the_iterations_rollouts_before_the_step(tmp_path: Path) -> None:
    tr = make_trainer(RLConfig(**SMALL, obs_norm="running"), TrainerSpec(method="rl"), tmp_path)
    env = tr._fresh_env()
    try:
        tr._build(4, 2, env.max_episode_steps)
        tr.demos = None
        # iteration 0's rollouts again (same seeds, same policy: the toy env has no history)
        states = collect_rollouts(env, tr.policy, 2, seed=0, iteration=0).flat_obs()["state"].double()
        tr.iteration(env, 0)
    finally:
        env.close()
    norm = tr.policy.obs_norm
    assert float(norm.count) == states.shape[0] == 30
    torch.testing.assert_close(norm.mean, states.mean(0))
    torch.testing.assert_close(norm.var, states.var(0, unbiased=False))


@pytest.mark.parametrize("method", ["rl", "dapg_pc"])
def test_checkpoint_rebuilds_the_policy_with_its_normalizer(method: str, tmp_path: Path) -> None:
    tr = make_trainer(dapg_cfg(), dapg_spec(), tmp_path) if method == "dapg_pc" else make_trainer(RLConfig(**SMALL), TrainerSpec(method="rl"), tmp_path)
    tr.run()
    assert float(tr.policy.obs_norm.count) > 0
    rebuilt = policy_from_state(tr.state(2))
    obs = toy_obs()
    a_live = PolicyAgent(tr.policy).act(obs)
    a_rebuilt = PolicyAgent(rebuilt).act(obs)
    assert torch.equal(a_live, a_rebuilt)
    assert torch.equal(policy_from_state(tr.ctx.checkpoints.latest()[1]).log_std, tr.policy.log_std)
    rebuilt.obs_norm.count.zero_()  # without its statistics the same weights act differently
    assert not torch.equal(PolicyAgent(rebuilt).act(obs), a_live)


def test_old_checkpoint_format_is_a_clear_error(tmp_path: Path) -> None:
    tr = make_trainer(RLConfig(**SMALL), TrainerSpec(method="rl"), tmp_path)
    tr.run()
    old = {**tr.state(2), "format": 1}
    with pytest.raises(IladBenchError, match="checkpoint format 1 is not 2"):
        policy_from_state(old)


class Killed(Exception):
    pass


@pytest.mark.parametrize("method", ["rl", "dapg_pc"])
def test_killed_run_resumes_bit_exact_with_normalizer(method: str, tmp_path: Path) -> None:
    def build(run_dir: Path, **kw: Any) -> Trainer:
        if method == "rl":
            return make_trainer(RLConfig(**{**SMALL, "iterations": 4}), TrainerSpec(method="rl"), run_dir, seed=2, **kw)
        return make_trainer(dapg_cfg(iterations=4, obs_norm="running"), dapg_spec(), run_dir, seed=2, **kw)

    full = build(tmp_path / "full")
    full.run()

    def kill_at_2(it: int, metrics: dict, agent: Any) -> None:
        if it == 2:
            raise Killed

    with pytest.raises(Killed):
        build(tmp_path / "killed", on_report=kill_at_2).run()
    resumed = build(tmp_path / "killed")
    resumed.run()
    assert [it for it, _ in resumed.ctx.logger.rows] == [2, 3]
    strip = lambda rows: [{k: v for k, v in r.items() if not k.startswith("time_")} for _, r in rows]  # noqa: E731
    assert strip(resumed.ctx.logger.rows) == strip(full.ctx.logger.rows)[2:]
    assert_same(resumed.state(4), full.state(4))


def test_config_errors_are_clear(tmp_path: Path) -> None:
    with pytest.raises(IladBenchError, match=r"obs_norm='demo' is not one of auto, demos, running, none"):
        make_trainer(RLConfig(**SMALL, obs_norm="demo"), TrainerSpec(method="rl"), tmp_path)
    with pytest.raises(IladBenchError, match="obs_norm='demos' needs demonstrations, and method rl uses none"):
        make_trainer(RLConfig(**SMALL, obs_norm="demos"), TrainerSpec(method="rl"), tmp_path)
    with pytest.raises(IladBenchError, match="line_search='full' is not one of kl_surrogate, kl, none"):
        make_trainer(RLConfig(**SMALL, line_search="full"), TrainerSpec(method="rl"), tmp_path)
    with pytest.raises(IladBenchError, match="init_log_std=-4.0 is below min_log_std=-3.0"):
        make_trainer(RLConfig(**SMALL, init_log_std=-4.0), TrainerSpec(method="rl"), tmp_path)


# --- the log-std floor and the NPG line search --------------------------------------------------

@pytest.mark.parametrize("floored", [False, True])
def test_npg_step_keeps_the_log_std_floor(floored: bool) -> None:
    torch.manual_seed(0)
    policy = GaussianPolicy(3, 2, (), init_log_std=-0.45, min_log_std=-0.5)
    states = torch.randn(64, 3)
    with torch.no_grad():
        mean_old = policy.mlp(states)
        ls_old = policy.log_std.detach().clone()
        actions = mean_old.clone()  # at the mean: the surrogate only gains by shrinking the std
        logp_old = gaussian_log_prob(actions, mean_old, ls_old)

    def surrogate() -> torch.Tensor:
        return torch.exp(gaussian_log_prob(actions, policy.mlp(states), policy.log_std) - logp_old).mean()

    def kl() -> torch.Tensor:
        return gaussian_kl(mean_old, ls_old, policy.mlp(states), policy.log_std).mean()

    stats = npg_step(policy.policy_parameters(), surrogate, kl, NPGConfig(), project=policy.clamp_log_std_ if floored else None)
    assert stats["step_fraction"] > 0
    if floored:
        assert policy.log_std.tolist() == [-0.5, -0.5]
        assert stats["kl"] == pytest.approx(float(kl().detach()))  # the KL checked was the floored policy's
    else:  # the natural-gradient step on the log std alone: -0.0707 per dimension (times 0.8 here)
        assert max(policy.log_std.tolist()) < -0.5


def _toy_step(line_search: str, kl_quartic: float, surrogate_quadratic: float) -> dict[str, float]:
    """theta in R^2 from 0, surrogate g.theta - a |theta|^2 with g = (1, 0), mean KL
    |theta|^2 / 2 + c |theta|^4: the Fisher at 0 is I, so the full step is theta = (0.2, 0)
    (|theta|^2 = 2 delta = 0.02, delta = 0.01) with KL 0.01 + c 4e-4."""
    theta = torch.nn.Parameter(torch.zeros(2))
    g = torch.tensor([1.0, 0.0])
    cfg = NPGConfig(kl_target=0.01, cg_damping=0.0, line_search=line_search)
    stats = npg_step([theta], lambda: g @ theta - surrogate_quadratic * (theta @ theta), lambda: 0.5 * (theta @ theta) + kl_quartic * (theta @ theta) ** 2, cfg)
    assert torch.allclose(theta.detach(), torch.tensor([stats["step_fraction"] * math.sqrt(0.02), 0.0]))
    return stats


def test_full_step_option_takes_the_whole_step_where_backtracking_shrinks_it() -> None:
    # KL above the quadratic model (c = 10): the full step's KL is 0.014 > 0.01; at 0.8, 0.0064 + 10 * 0.0128^2
    for ls in ("kl_surrogate", "kl"):
        s = _toy_step(ls, kl_quartic=10.0, surrogate_quadratic=0.0)
        assert s["step_fraction"] == pytest.approx(0.8) and s["kl"] == pytest.approx(0.0064 + 10 * 0.0128**2, rel=1e-4)
    s = _toy_step("none", kl_quartic=10.0, surrogate_quadratic=0.0)
    assert s["step_fraction"] == 1.0 and s["kl"] == pytest.approx(0.014, rel=1e-4) and s["surrogate_gain"] == pytest.approx(math.sqrt(0.02), rel=1e-4)
    # KL below the model (c = -10: 0.006 at the full step) but a surrogate that falls past 0.707 of
    # it (a = 10): "kl_surrogate" shrinks twice (0.64), "kl" and "none" take the full step
    assert _toy_step("kl_surrogate", kl_quartic=-10.0, surrogate_quadratic=10.0)["step_fraction"] == pytest.approx(0.64)
    for ls in ("kl", "none"):
        s = _toy_step(ls, kl_quartic=-10.0, surrogate_quadratic=10.0)
        assert s["step_fraction"] == 1.0 and s["surrogate_gain"] == pytest.approx(math.sqrt(0.02) - 0.2, rel=1e-4)


def test_trainer_full_step_records_step_fraction_one(tmp_path: Path) -> None:
    tr = make_trainer(RLConfig(**SMALL, line_search="none"), TrainerSpec(method="rl"), tmp_path)
    tr.run()
    rows = [r for _, r in tr.ctx.logger.rows]
    assert [r["step_fraction"] for r in rows] == [1.0, 1.0]
    assert all(r["log_std_min"] >= tr.cfg.min_log_std for r in rows)
