"""RL+PC: TRPO with the PointNet encoder and joint learning, no demonstrations (paper Sec. 4.1).

Policy pi_theta(a | state, PointNet(points)), theta = {theta_pc, theta_p}. Every iteration the
policy gradient (first term of Eq. 1) updates theta_p only; every T iterations the PointNet
theta_pc is updated by the behaviour-cloning loss Eq. 2 on the policy's own rollouts (Alg. 1,
lines 5-6). The PointNet starts from random weights (no demos to pre-train on).
"""

from __future__ import annotations

import dataclasses

from ilad_bench.api import MethodContext, MethodSpec
from ilad_bench.learning.trainer import PointCloudPGConfig, Trainer, TrainerSpec, load_policy_agent


@dataclasses.dataclass
class RLPCConfig(PointCloudPGConfig):
    """TRPO + PointNet + joint learning (no demos)."""

    joint_learning_interval: int = 50
    """T: update the PointNet by Eq. 2 on rollouts when iteration % T == 0 (paper: 50)."""


def train(cfg: RLPCConfig, ctx: MethodContext) -> None:
    """Train RL+PC; resumes from the latest checkpoint."""
    spec = TrainerSpec(
        method="rl_pc",
        use_pointcloud=True,
        joint_learning_interval=cfg.joint_learning_interval,
    )
    Trainer(cfg, spec, ctx).run()


def variant(cfg: RLPCConfig) -> str:
    """Table label of the method's own settings: the joint-learning interval, as ILAD's ("T=50")."""
    return f"T={cfg.joint_learning_interval}"


METHOD = MethodSpec(
    name="rl_pc",
    summary="RL+PC: TRPO on [state, PointNet(points)], PointNet trained by BC on rollouts every T; no demos.",
    config_cls=RLPCConfig,
    train=train,
    load_agent=load_policy_agent,
    variant=variant,
)
