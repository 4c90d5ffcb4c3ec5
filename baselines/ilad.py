"""ILAD (paper Sec. 3.2-3.3, Eq. 1, Alg. 1): demo-augmented natural gradient with likelihood
ranking and learned demo advantages, plus joint learning of the PointNet.

Eq. 1:
    g_ILAD = sum_{D_pi} grad log pi(a|s) A(s, a)                                    (rollouts)
           + sum_{D_E}  grad log pi(a|s) lambda0 lambda1^k w_k(s, a)               (ranked demos)
           + sum_{D_E}  grad log pi(a|s) lambda0' (1 - lambda1^k) A_phi(s, a)      (demo advantage)
    w_k(s, a) = (l_k(tau_{s,a}) - min_tau l_k) / (max_tau l_k - min_tau l_k),
    l_k(tau)  = -1/|tau| sum_{(s,a) in tau} log pi_theta(a | s),
    A_phi     = Q(s, a) - V(s)  (supplementary; Q an MLP fitted on rollout returns, V the baseline).
The gradient is w.r.t. theta_p only; theta_pc is pre-trained by Eq. 2 on the demos and updated by
Eq. 2 on the rollouts every T iterations (joint learning).

Choices where the paper is silent (documented in docs/plugins.md):
* All demo trajectories equally likely (max l_k = min l_k, e.g. a single demo): w_k = 1 for every
  pair, so the term falls back to DAPG's uniform weight instead of dividing by zero.
* A_phi is divided by the standard deviation of the rollout advantages, so it is on the same scale
  as the standardized rollout advantages of the first term.
"""

from __future__ import annotations

import dataclasses

import torch

from ilad_bench.api import MethodContext, MethodSpec
from ilad_bench.learning.demos import advantage_weight_schedule, demo_weight_schedule
from ilad_bench.learning.trainer import DemoPGConfig, DemoTermInputs, Trainer, TrainerSpec, load_policy_agent


@dataclasses.dataclass
class ILADConfig(DemoPGConfig):
    """ILAD: Eq. 1 with joint learning (defaults: the paper's supplementary table, else the authors' code)."""

    lambda0_prime: float = 0.01
    """lambda0' of the demo advantage term lambda0' (1 - lambda1^k) A_phi (paper: 0.1 lambda0 = 0.01); 0 drops the term (Tab. 2)."""
    joint_learning_interval: int = 50
    """T: update the PointNet by Eq. 2 on rollouts when iteration % T == 0 (paper: 50)."""
    no_joint_learning: bool = False
    """Keep the pre-trained PointNet frozen for the whole run (Tab. 2, "w/o JL")."""


def likelihood_weights(log_prob: torch.Tensor, traj_index: torch.Tensor, num_trajectories: int) -> torch.Tensor:
    """w_k(s, a) of Eq. 1 for every demo pair: min-max normalized mean negative log-likelihood of
    the pair's trajectory; 1 for all pairs when every trajectory has the same likelihood."""
    sums = torch.zeros(num_trajectories, dtype=log_prob.dtype, device=log_prob.device).index_add_(0, traj_index, log_prob)
    counts = torch.bincount(traj_index, minlength=num_trajectories).to(log_prob.dtype).clamp(min=1)
    nll = -sums / counts  # l_k(tau)
    used = torch.bincount(traj_index, minlength=num_trajectories) > 0
    lo, hi = nll[used].min(), nll[used].max()
    span = hi - lo
    if not bool(span > 1e-12 * max(1.0, float(hi.abs()))):
        return torch.ones_like(log_prob)
    return ((nll - lo) / span)[traj_index]


def ilad_weights(cfg: ILADConfig):
    """Per-demo-pair weight of Eq. 1's second and third terms."""

    def weights(inp: DemoTermInputs) -> torch.Tensor:
        w = demo_weight_schedule(inp.iteration, cfg.lambda0, cfg.lambda1) * likelihood_weights(inp.log_prob, inp.traj_index, inp.num_trajectories)
        if cfg.lambda0_prime != 0.0 and inp.advantage is not None:
            w = w + advantage_weight_schedule(inp.iteration, cfg.lambda0_prime, cfg.lambda1) * inp.advantage
        return w

    return weights


def train(cfg: ILADConfig, ctx: MethodContext) -> None:
    """Train ILAD; resumes from the latest checkpoint."""
    spec = TrainerSpec(
        method="ilad",
        use_pointcloud=True,
        joint_learning_interval=0 if cfg.no_joint_learning else cfg.joint_learning_interval,
        pretrain=True,
        needs_demos=True,
        num_demos=cfg.num_demos,
        demo_weights=ilad_weights(cfg),
        fit_critic=cfg.lambda0_prime != 0.0,
    )
    Trainer(cfg, spec, ctx).run()


def variant(cfg: ILADConfig) -> str:
    """Table label of the method's own settings, as in Tab. 1-2: "T=50", "w/o JL", "w/o JL,
    lambda0'=0" (the harness appends the demo settings, e.g. "large" for 1000 demos)."""
    parts = [f"T={cfg.joint_learning_interval}"] if not cfg.no_joint_learning else ["w/o JL"]
    if cfg.lambda0_prime == 0.0:
        parts.append("lambda0'=0")
    return ", ".join(parts)


METHOD = MethodSpec(
    name="ilad",
    summary="ILAD: Eq. 1 (likelihood-ranked demos + learned demo advantage) with PointNet joint learning every T.",
    config_cls=ILADConfig,
    train=train,
    load_agent=load_policy_agent,
    needs_demos=lambda cfg: True,
    variant=variant,
)
