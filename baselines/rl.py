"""RL: TRPO on the state alone (paper Sec. 4.1, "RL"), no point cloud, no demonstrations.

The update is the natural policy gradient with a KL target (`ilad_bench.learning.npg`) on the
plain policy-gradient surrogate, i.e. only the first term of Eq. 1:
    g = sum_{(s,a) in D_pi} grad log pi_theta(a|s) A^{pi_theta}(s, a).
"""

from __future__ import annotations

import dataclasses

from ilad_bench.api import MethodContext, MethodSpec
from ilad_bench.learning.trainer import PGConfig, Trainer, TrainerSpec, load_policy_agent


@dataclasses.dataclass
class RLConfig(PGConfig):
    """TRPO on the state observation (the shared NPG/TRPO options; paper and authors' defaults)."""


def train(cfg: RLConfig, ctx: MethodContext) -> None:
    """Train TRPO on obs["state"]; resumes from the latest checkpoint."""
    Trainer(cfg, TrainerSpec(method="rl"), ctx).run()


METHOD = MethodSpec(
    name="rl",
    summary="RL: TRPO (natural gradient, KL 0.01) on the state only; no point cloud, no demos.",
    config_cls=RLConfig,
    train=train,
    load_agent=load_policy_agent,
)
