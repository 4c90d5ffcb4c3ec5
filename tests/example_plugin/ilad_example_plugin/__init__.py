"""An example ilad-bench method plugin: REINFORCE with Adam on the state (docs/plugins.md).

It shows the whole plugin contract in one file: a typed config whose field docstrings are the
--help, `train(cfg, ctx)` that reports every iteration and resumes from `ctx.checkpoints`, and
`load_agent(cfg, state, ctx)` that rebuilds an acting policy. It reuses the shared learning core
(seeded rollouts, the Gaussian policy, returns) rather than re-implementing them.
"""

from __future__ import annotations

import dataclasses

import torch

from ilad_bench.api import MethodContext, MethodSpec
from ilad_bench.learning.gae import discounted_returns
from ilad_bench.learning.networks import gaussian_log_prob
from ilad_bench.learning.rollout import collect_rollouts, derive_seeds
from ilad_bench.learning.trainer import CHECKPOINT_FORMAT, PolicyAgent, PolicyConfig, build_policy, part_config, policy_from_state


@dataclasses.dataclass
class ReinforceConfig(PolicyConfig):
    """REINFORCE (Williams 1992) with standardized returns; the policy fields come from PolicyConfig."""

    iterations: int = 100
    """Training iterations."""
    trajectories_per_iter: int = 20
    """Episodes per iteration."""
    num_envs: int = 4
    """Parallel environments."""
    lr: float = 3e-4
    """Adam learning rate."""
    gamma: float = 0.99
    """Discount factor."""


def train(cfg: ReinforceConfig, ctx: MethodContext) -> None:
    """Train; resume from the latest checkpoint; report each iteration."""
    env = ctx.task.make(cfg.num_envs, split="train", seed=ctx.seed)
    try:
        obs, _ = env.reset(seed=derive_seeds(ctx.seed, n=env.num_envs))
        state_dim, action_dim = int(obs["state"].shape[-1]), int(env.single_action_dim)
        policy = build_policy(state_dim, action_dim, cfg, None, init_seed=ctx.seed)
        opt = torch.optim.Adam(policy.parameters(), lr=cfg.lr)
        start = 0
        if (latest := ctx.checkpoints.latest()) is not None:
            policy.load_state_dict(latest[1]["policy"])
            opt.load_state_dict(latest[1]["optimizer"])
            start = latest[1]["iteration"]
        agent = PolicyAgent(policy, ctx.device, ctx.seed)
        for k in range(start, cfg.iterations):
            batch = collect_rollouts(env, policy, cfg.trajectories_per_iter, seed=ctx.seed, iteration=k)
            ret = batch.flat(discounted_returns(batch.rewards, batch.valid, cfg.gamma))
            adv = (ret - ret.mean()) / (ret.std() + 1e-8)
            logp = gaussian_log_prob(batch.flat(batch.actions), policy(batch.flat_obs()), policy.log_std)
            loss = -(logp * adv).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            ctx.report(k, {"return_mean": float((batch.rewards * batch.valid).sum(1).mean()), "loss": float(loss.detach())}, agent)
            ctx.checkpoints.save(
                k + 1,
                {
                    "format": CHECKPOINT_FORMAT,
                    "iteration": k + 1,
                    "state_dim": state_dim,
                    "action_dim": action_dim,
                    "policy_cfg": part_config(PolicyConfig, cfg),
                    "pointnet_cfg": None,
                    "policy": policy.state_dict(),
                    "optimizer": opt.state_dict(),
                },
            )
    finally:
        env.close()


def load_agent(cfg: ReinforceConfig, state: dict, ctx: MethodContext) -> PolicyAgent:
    """The checkpoint's policy as an Agent."""
    return PolicyAgent(policy_from_state(state, ctx.device), ctx.device, ctx.seed)


METHOD = MethodSpec(
    name="example_reinforce",
    summary="Example plugin: REINFORCE with Adam on the state (tests/example_plugin, docs/plugins.md).",
    config_cls=ReinforceConfig,
    train=train,
    load_agent=load_agent,
)
