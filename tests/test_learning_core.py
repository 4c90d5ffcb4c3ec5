"""Unit tests of the shared learning core with hand-computed values (issue 5, "Done means")."""

from __future__ import annotations

import math

import pytest
import torch

from ilad_bench.learning.bc import BCConfig, bc_loss, bc_pretrain, joint_learning_update
from ilad_bench.learning.demos import advantage_weight_schedule, demo_weight_schedule
from ilad_bench.learning.gae import discounted_returns, gae_advantages
from ilad_bench.learning.networks import GaussianPolicy, PointNetEncoder, RunningNormalizer, gaussian_kl, gaussian_log_prob
from ilad_bench.learning.npg import NPGConfig, conjugate_gradient, fisher_vector_product, npg_step
from ilad_bench.learning.trainer import DemoTermInputs

from ilad_bench.baselines.ilad import ILADConfig, ilad_weights, likelihood_weights


def test_gae_three_steps_by_hand() -> None:
    rewards = torch.tensor([[1.0, 2.0, 3.0], [1.0, 2.0, 3.0], [1.0, 2.0, 9.0]])
    values = torch.tensor([[0.5, 1.0, 1.5], [0.5, 1.0, 1.5], [0.5, 1.0, 7.0]])
    valid = torch.tensor([[1, 1, 1], [1, 1, 1], [1, 1, 0]], dtype=torch.bool)
    terminated = torch.tensor([False, True, True])
    adv = gae_advantages(rewards, values, valid, terminated, gamma=0.9, lam=0.8)
    # row 0, truncated: deltas 1.4, 2.35, 3 + 0.9*1.5 - 1.5 = 2.85 (bootstrap with the last V)
    # row 1, terminated: last delta 3 - 1.5 = 1.5; row 2 ends (terminated) after 2 steps, padding ignored
    expected = torch.tensor(
        [
            [1.4 + 0.72 * (2.35 + 0.72 * 2.85), 2.35 + 0.72 * 2.85, 2.85],
            [1.4 + 0.72 * (2.35 + 0.72 * 1.5), 2.35 + 0.72 * 1.5, 1.5],
            [1.4 + 0.72 * 1.0, 1.0, 0.0],
        ]
    )
    torch.testing.assert_close(adv, expected)
    ret = discounted_returns(rewards, valid, gamma=0.9)
    torch.testing.assert_close(ret[0], torch.tensor([1 + 0.9 * 2 + 0.81 * 3, 2 + 0.9 * 3, 3.0]))
    torch.testing.assert_close(ret[2], torch.tensor([1 + 0.9 * 2, 2.0, 0.0]))


def _linear_gaussian(seed: int = 0) -> tuple[GaussianPolicy, torch.Tensor]:
    torch.manual_seed(seed)
    policy = GaussianPolicy(state_dim=2, action_dim=2, hidden=(), init_log_std=-0.3)
    states = torch.randn(64, 2)
    return policy, states


def test_conjugate_gradient_matches_direct_solve_on_fisher() -> None:
    policy, states = _linear_gaussian()
    params = policy.policy_parameters()  # W (2x2), b (2), log_std (2): 8 parameters
    with torch.no_grad():
        mean_old = policy.mlp(states)
        ls_old = policy.log_std.detach().clone()

    def kl() -> torch.Tensor:
        return gaussian_kl(mean_old, ls_old, policy.mlp(states), policy.log_std).mean()

    damping = 1e-4
    fvp = fisher_vector_product(kl, params, damping)
    n = sum(p.numel() for p in params)
    F = torch.stack([fvp(torch.eye(n)[i]) for i in range(n)], 1)  # explicit (F + damping I)
    torch.testing.assert_close(F, F.T, atol=1e-6, rtol=1e-5)
    # Gaussian Fisher of log_std is 2 per dimension (KL Hessian w.r.t. log sigma)
    torch.testing.assert_close(torch.diagonal(F)[-2:], torch.full((2,), 2.0 + damping), atol=1e-5, rtol=1e-5)
    g = torch.linspace(-1.0, 1.0, n)
    x = conjugate_gradient(fvp, g, iters=10)
    torch.testing.assert_close(x, torch.linalg.solve(F, g), atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize("kl_target", [0.01, 1e-4])
def test_npg_step_respects_kl_target(kl_target: float) -> None:
    torch.manual_seed(1)
    policy = GaussianPolicy(state_dim=4, action_dim=3, hidden=(32, 32))
    states = torch.randn(256, 4)
    with torch.no_grad():
        mean_old = policy.mlp(states)
        ls_old = policy.log_std.detach().clone()
        actions = mean_old + torch.randn(256, 3)
        logp_old = gaussian_log_prob(actions, mean_old, ls_old)
    adv = torch.randn(256)
    adv = (adv - adv.mean()) / adv.std()

    def surrogate() -> torch.Tensor:
        return (torch.exp(gaussian_log_prob(actions, policy.mlp(states), policy.log_std) - logp_old) * adv).mean()

    def kl() -> torch.Tensor:
        return gaussian_kl(mean_old, ls_old, policy.mlp(states), policy.log_std).mean()

    before = float(surrogate().detach())
    stats = npg_step(policy.policy_parameters(), surrogate, kl, NPGConfig(kl_target=kl_target))
    after_kl = float(kl().detach())
    assert 0.0 < after_kl <= kl_target
    assert stats["kl"] == pytest.approx(after_kl)
    assert float(surrogate().detach()) - before >= 0.0
    # the quadratic model puts the full step on the KL boundary: the accepted one is a few shrinks away
    assert stats["step_fraction"] >= 0.8**5 and after_kl >= kl_target * 0.8**10


def test_npg_step_rejected_leaves_parameters() -> None:
    policy, states = _linear_gaussian()
    before = [p.detach().clone() for p in policy.policy_parameters()]
    params = policy.policy_parameters()

    def kl() -> torch.Tensor:  # a KL that never gets below the target: every try is rejected
        return 1.0 + 1e-3 * sum((p**2).sum() for p in params)

    stats = npg_step(params, lambda: policy.mlp(states).sum(), kl, NPGConfig(kl_target=0.01))
    assert stats["step_fraction"] == 0.0 and stats["grad_norm"] > 0
    for b, p in zip(before, policy.policy_parameters()):
        assert torch.equal(b, p.detach())


def test_gaussian_log_prob_and_kl_by_hand() -> None:
    a, m, ls = torch.tensor([[1.0]]), torch.tensor([[0.0]]), torch.tensor([0.0])
    assert float(gaussian_log_prob(a, m, ls)) == pytest.approx(-0.5 - 0.5 * math.log(2 * math.pi))
    # KL(N(0,1) || N(1, e^2)) = 1 + (1 + 1)/(2 e^2) - 0.5
    assert float(gaussian_kl(m, ls, torch.tensor([[1.0]]), torch.tensor([1.0]))) == pytest.approx(0.5 + 1 / math.e**2)


def test_likelihood_weights_min_max_normalized() -> None:
    # trajectory 0: pairs log-probs -1, -3 -> l = 2; trajectory 1: -4 -> l = 4; trajectory 2: -1, -1, -1 -> l = 1
    logp = torch.tensor([-1.0, -3.0, -4.0, -1.0, -1.0, -1.0])
    tidx = torch.tensor([0, 0, 1, 2, 2, 2])
    w = likelihood_weights(logp, tidx, 3)
    torch.testing.assert_close(w, torch.tensor([1 / 3, 1 / 3, 1.0, 0.0, 0.0, 0.0]))


def test_likelihood_weights_all_equal_are_one() -> None:
    logp = torch.tensor([-2.0, -2.0, -1.0, -3.0])  # both trajectories average -2
    w = likelihood_weights(logp, torch.tensor([0, 0, 1, 1]), 2)
    torch.testing.assert_close(w, torch.ones(4))
    torch.testing.assert_close(likelihood_weights(torch.tensor([-5.0, -1.0]), torch.tensor([0, 0]), 1), torch.ones(2))
    assert torch.isfinite(w).all()


def test_lambda_schedules() -> None:
    assert demo_weight_schedule(0, 0.1, 0.99) == pytest.approx(0.1)
    assert demo_weight_schedule(10, 0.1, 0.99) == pytest.approx(0.1 * 0.99**10)
    assert demo_weight_schedule(100, 0.1, 0.99) == pytest.approx(0.036603234127322950)
    assert advantage_weight_schedule(0, 0.01, 0.99) == 0.0
    assert advantage_weight_schedule(100, 0.01, 0.99) == pytest.approx(0.01 * (1 - 0.36603234127322950))
    # Eq. 1: the demo weight of a pair is lambda0 lambda1^k w_k + lambda0' (1 - lambda1^k) A_phi
    cfg = ILADConfig()
    inp = DemoTermInputs(
        iteration=100,
        log_prob=torch.tensor([-1.0, -3.0, -4.0]),
        traj_index=torch.tensor([0, 0, 1]),
        num_trajectories=2,
        advantage=torch.tensor([2.0, -1.0, 0.5]),
    )
    w = ilad_weights(cfg)(inp)
    d, a = 0.1 * 0.99**100, 0.01 * (1 - 0.99**100)
    torch.testing.assert_close(w, torch.tensor([d * 0 + a * 2.0, d * 0 - a * 1.0, d * 1 + a * 0.5]))
    # lambda0' = 0 (Tab. 2) drops the advantage term
    w0 = ilad_weights(ILADConfig(lambda0_prime=0.0))(inp)
    torch.testing.assert_close(w0, torch.tensor([0.0, 0.0, d]))


def _pc_policy() -> tuple[GaussianPolicy, dict[str, torch.Tensor], torch.Tensor]:
    torch.manual_seed(2)
    policy = GaussianPolicy(5, 3, (32, 32), 0.0, PointNetEncoder((16, 32, 32))).eval()
    obs = {"state": torch.randn(96, 5), "object_pointcloud": torch.randn(96, 64, 3)}
    actions = torch.rand(96, 3) * 2 - 1
    return policy, obs, actions


def test_joint_learning_trains_only_the_pointnet() -> None:
    policy, obs, actions = _pc_policy()
    mlp0 = [p.detach().clone() for p in policy.policy_parameters()]
    enc0 = [p.detach().clone() for p in policy.encoder_parameters()]
    with torch.no_grad():
        loss0 = float(bc_loss(policy, obs, actions))
    joint_learning_update(policy, obs, actions, BCConfig(joint_epochs=20, joint_batch_size=32, joint_lr=1e-3), torch.Generator().manual_seed(0))
    for a, b in zip(mlp0, policy.policy_parameters()):
        assert torch.equal(a, b.detach()), "joint learning changed theta_p"
    assert any(not torch.equal(a, b.detach()) for a, b in zip(enc0, policy.encoder_parameters()))
    with torch.no_grad():
        assert float(bc_loss(policy, obs, actions)) < loss0
    assert not policy.training
    assert all(p.requires_grad for p in policy.parameters())


def test_bc_pretrain_trains_whole_policy() -> None:
    policy, obs, actions = _pc_policy()
    mlp0 = [p.detach().clone() for p in policy.mlp.parameters()]
    enc0 = [p.detach().clone() for p in policy.encoder_parameters()]
    bc_pretrain(policy, obs, actions, BCConfig(pretrain_epochs=2), torch.Generator().manual_seed(0))
    assert any(not torch.equal(a, b.detach()) for a, b in zip(mlp0, policy.mlp.parameters()))
    assert any(not torch.equal(a, b.detach()) for a, b in zip(enc0, policy.encoder_parameters()))


def test_running_normalizer_matches_batch_statistics() -> None:
    x = torch.randn(500, 3) * torch.tensor([1.0, 5.0, 0.1]) + torch.tensor([2.0, -1.0, 0.0])
    norm = RunningNormalizer(3)
    for chunk in x.split(70):
        norm.update(chunk)
    torch.testing.assert_close(norm.mean.float(), x.mean(0), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(norm.var.float(), x.var(0, unbiased=False), atol=1e-4, rtol=1e-4)


def test_prepare_demos_flattens_and_checks_shapes() -> None:
    import numpy as np

    from ilad_bench.errors import IladBenchError
    from ilad_bench.learning.demos import prepare_demos
    from ilad_bench.learning.scripted import RecordedDemos

    def traj(T: int, adim: int = 3, sdim: int = 5) -> dict:
        return {"obs": {"state": np.zeros((T, sdim), np.float32), "object_pointcloud": np.zeros((T, 8, 3), np.float32)},
                "actions": np.zeros((T, adim), np.float32), "object_id": "x"}

    ds = RecordedDemos([traj(2), traj(3), traj(4)])
    batch = prepare_demos(ds, 2, 5, 3, ("state", "object_pointcloud"))
    assert len(batch) == 5 and batch.num_trajectories == 2
    assert batch.traj_index.tolist() == [0, 0, 1, 1, 1] and batch.t.tolist() == [0, 1, 0, 1, 2]
    assert len(prepare_demos(ds, 0, 5, 3, ("state",))) == 9  # 0 = all
    with pytest.raises(IladBenchError, match="num_demos=4"):
        prepare_demos(ds, 4, 5, 3, ("state",))
    with pytest.raises(IladBenchError, match="actions have shape"):
        prepare_demos(RecordedDemos([traj(2, adim=4)]), 0, 5, 3, ("state",))
    with pytest.raises(IladBenchError, match="state has 6 dims"):
        prepare_demos(RecordedDemos([traj(2, sdim=6)]), 0, 5, 3, ("state",))
