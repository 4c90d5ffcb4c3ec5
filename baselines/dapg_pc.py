"""DAPG+PC: DAPG (Rajeswaran et al. 2018) with the same BC-pretrained PointNet as ILAD (Sec. 4.1).

The augmented gradient (paper Sec. 3.2, DAPG):
    g_aug = sum_{D_pi} grad log pi(a|s) A(s, a) + sum_{D_E} grad log pi(a|s) lambda0 lambda1^k,
with DAPG's released code's choice of 1 for max_{D_pi} A (rollout advantages are standardized).
The whole policy is pre-trained by Eq. 2 on the demos; the PointNet is then frozen (policy-gradient
steps change theta_p only) and, unlike ILAD, never fine-tuned (no joint learning).
lambda0, lambda1 default to the paper's values (0.1, 0.99), which the paper uses for all methods.
"""

from __future__ import annotations

import dataclasses

import torch

from ilad_bench.api import MethodContext, MethodSpec
from ilad_bench.learning.demos import demo_weight_schedule
from ilad_bench.learning.trainer import DemoPGConfig, DemoTermInputs, Trainer, TrainerSpec, load_policy_agent


@dataclasses.dataclass
class DAPGPCConfig(DemoPGConfig):
    """DAPG augmented policy gradient over a BC-pretrained, frozen PointNet."""


def dapg_weights(cfg: DAPGPCConfig):
    """Per-demo-pair weight of DAPG's second term: lambda0 * lambda1^k for every pair."""

    def weights(inp: DemoTermInputs) -> torch.Tensor:
        return torch.full_like(inp.log_prob, demo_weight_schedule(inp.iteration, cfg.lambda0, cfg.lambda1))

    return weights


def train(cfg: DAPGPCConfig, ctx: MethodContext) -> None:
    """Train DAPG+PC; resumes from the latest checkpoint."""
    spec = TrainerSpec(
        method="dapg_pc",
        use_pointcloud=True,
        pretrain=True,
        needs_demos=True,
        num_demos=cfg.num_demos,
        demo_weights=dapg_weights(cfg),
    )
    Trainer(cfg, spec, ctx).run()


METHOD = MethodSpec(
    name="dapg_pc",
    summary="DAPG+PC: DAPG's demo-augmented natural gradient over a BC-pretrained, frozen PointNet.",
    config_cls=DAPGPCConfig,
    train=train,
    load_agent=load_policy_agent,
    needs_demos=lambda cfg: True,
)
