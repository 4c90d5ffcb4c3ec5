"""Batched on-policy rollouts through an `ilad_bench.api.VecEnv`.

Each iteration collects `num_trajectories` full episodes (the paper: 200 per iteration) in
rounds of `env.num_envs` parallel episodes. Every source of randomness of round r of iteration k
is derived from (seed, k, r): the per-env reset seeds and the Gaussian action noise. A resumed
run therefore collects exactly the episodes an uninterrupted run would.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import torch

from ilad_bench.api import VecEnv
from ilad_bench.learning.networks import GaussianPolicy


def derive_seeds(*key: int, n: int) -> list[int]:
    """`n` 31-bit seeds derived from an integer key (numpy SeedSequence)."""
    return [int(s) for s in np.random.SeedSequence([int(k) for k in key]).generate_state(n) % (2**31 - 1)]


def torch_generator(*key: int) -> torch.Generator:
    """A CPU torch generator seeded from an integer key."""
    g = torch.Generator()
    g.manual_seed(derive_seeds(*key, n=1)[0])
    return g


@dataclasses.dataclass
class RolloutBatch:
    """Trajectories laid out (B, T, ...); `valid` marks each episode's steps (a prefix)."""

    obs: dict[str, torch.Tensor]
    """Observation keys the policy uses, (B, T, ...)."""
    actions: torch.Tensor
    """Sampled (unclipped) actions (B, T, A); the env received them clipped to [-1, 1]."""
    rewards: torch.Tensor
    """(B, T)."""
    valid: torch.Tensor
    """(B, T) bool."""
    terminated: torch.Tensor
    """(B,) bool: the episode ended by termination (not the time limit)."""
    success: torch.Tensor
    """(B,) bool: `info["success"]` at the episode's last step."""
    horizon: int
    env_time_s: float = 0.0
    """Wall time spent inside env.reset/env.step (the rest of the rollout is the policy)."""

    @property
    def num_steps(self) -> int:
        """Valid (state, action) pairs in the batch."""
        return int(self.valid.sum())

    def timesteps(self) -> torch.Tensor:
        """Time index t of every entry (B, T)."""
        B, T = self.valid.shape
        return torch.arange(T, device=self.valid.device).expand(B, T)

    def flat(self, x: torch.Tensor) -> torch.Tensor:
        """Valid entries of a (B, T, ...) tensor as (M, ...)."""
        return x[self.valid]

    def flat_obs(self) -> dict[str, torch.Tensor]:
        """Valid observations as (M, ...) tensors."""
        return {k: v[self.valid] for k, v in self.obs.items()}


def _to(x, device: str, dtype=torch.float32) -> torch.Tensor:
    t = torch.as_tensor(x)
    return t.to(device=device, dtype=dtype) if dtype is not None else t.to(device)


@torch.no_grad()
def collect_rollouts(
    env: VecEnv,
    policy: GaussianPolicy,
    num_trajectories: int,
    *,
    seed: int,
    iteration: int,
    device: str = "cpu",
    obs_keys: tuple[str, ...] = ("state",),
) -> RolloutBatch:
    """Run `num_trajectories` episodes of the stochastic policy; see the module docstring."""
    policy.eval()
    E, T = int(env.num_envs), int(env.max_episode_steps)
    rounds = math.ceil(num_trajectories / E)
    log_std = policy.log_std.detach()
    parts: list[dict[str, torch.Tensor]] = []
    env_time = 0.0
    for r in range(rounds):
        t0 = time.perf_counter()
        obs, _ = env.reset(seed=derive_seeds(seed, iteration, r, n=E))
        env_time += time.perf_counter() - t0
        gen = torch_generator(seed, iteration, r, 7919)
        store = {k: [] for k in obs_keys}
        acts, rews, vals = [], [], []
        alive = torch.ones(E, dtype=torch.bool, device=device)
        term_any = torch.zeros(E, dtype=torch.bool, device=device)
        success = torch.zeros(E, dtype=torch.bool, device=device)
        for _t in range(T):
            o = {k: _to(obs[k], device) for k in obs_keys}
            mean = policy(o)
            noise = torch.randn(mean.shape, generator=gen).to(device)
            action = mean + torch.exp(log_std) * noise
            t0 = time.perf_counter()
            obs, reward, terminated, truncated, info = env.step(action.clamp(-1.0, 1.0))
            env_time += time.perf_counter() - t0
            for k in obs_keys:
                store[k].append(o[k])
            acts.append(action)
            rews.append(_to(reward, device).reshape(E))
            vals.append(alive.clone())
            term = _to(terminated, device, torch.bool).reshape(E)
            trunc = _to(truncated, device, torch.bool).reshape(E)
            succ = _to(info.get("success", torch.zeros(E)), device, torch.bool).reshape(E)
            success = torch.where(alive, succ, success)
            term_any |= alive & term
            alive = alive & ~(term | trunc)
            if not bool(alive.any()):
                break
        parts.append(
            {
                **{f"obs/{k}": torch.stack(v, 1) for k, v in store.items()},
                "actions": torch.stack(acts, 1),
                "rewards": torch.stack(rews, 1),
                "valid": torch.stack(vals, 1),
                "terminated": term_any,
                "success": success,
            }
        )
    # pad rounds that ended early to the same length, then keep exactly num_trajectories
    L = max(p["valid"].shape[1] for p in parts)

    def pad(x: torch.Tensor) -> torch.Tensor:
        if x.dim() < 2 or x.shape[1] == L:
            return x
        shape = list(x.shape)
        shape[1] = L - x.shape[1]
        return torch.cat([x, torch.zeros(shape, dtype=x.dtype, device=x.device)], 1)

    cat = {k: torch.cat([pad(p[k]) if k not in ("terminated", "success") else p[k] for p in parts], 0)[:num_trajectories] for k in parts[0]}
    return RolloutBatch(
        obs={k: cat[f"obs/{k}"] for k in obs_keys},
        actions=cat["actions"],
        rewards=cat["rewards"],
        valid=cat["valid"],
        terminated=cat["terminated"],
        success=cat["success"],
        horizon=T,
        env_time_s=env_time,
    )
