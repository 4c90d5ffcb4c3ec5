"""Returns and generalized advantage estimation (Schulman et al. 2016, "GAE", Eq. 16).

Batches are laid out (B, T): B trajectories padded to the horizon T, with a boolean `valid`
mask whose True entries are a prefix of each row (an episode ends at its first terminated or
truncated step; the padding after it is ignored).
"""

from __future__ import annotations

import torch


def discounted_returns(rewards: torch.Tensor, valid: torch.Tensor, gamma: float) -> torch.Tensor:
    """Return-to-go G_t = sum_l gamma^l r_{t+l} within each valid prefix; 0 on padding. (B, T)."""
    r = rewards * valid
    out = torch.zeros_like(r)
    running = torch.zeros_like(r[:, 0])
    for t in range(r.shape[1] - 1, -1, -1):
        running = r[:, t] + gamma * running * valid[:, t]
        out[:, t] = running
    return out * valid


def gae_advantages(
    rewards: torch.Tensor,
    values: torch.Tensor,
    valid: torch.Tensor,
    terminated: torch.Tensor,
    gamma: float,
    lam: float,
) -> torch.Tensor:
    """GAE: A_t = sum_l (gamma lam)^l delta_{t+l}, delta_t = r_t + gamma V_{t+1} - V_t.

    After the last valid step the next value is 0 when the episode `terminated` (B,) and the last
    valid V otherwise (a time-limit truncation), as in the authors' code (mjrl). Returns (B, T),
    0 on padding.
    """
    valid = valid.bool()
    B, T = rewards.shape
    lengths = valid.sum(1)
    last_idx = (lengths - 1).clamp(min=0)
    last_v = values.gather(1, last_idx.unsqueeze(1)).squeeze(1)
    boot = torch.where(terminated.bool(), torch.zeros_like(last_v), last_v)
    next_values = torch.zeros_like(values)
    next_values[:, :-1] = values[:, 1:]
    is_last = torch.arange(T, device=rewards.device).unsqueeze(0) == last_idx.unsqueeze(1)
    next_values = torch.where(is_last, boot.unsqueeze(1), next_values)
    deltas = (rewards + gamma * next_values - values) * valid
    adv = torch.zeros_like(deltas)
    running = torch.zeros_like(deltas[:, 0])
    for t in range(T - 1, -1, -1):
        running = deltas[:, t] + gamma * lam * running * (~is_last[:, t]) * valid[:, t]
        adv[:, t] = running
    return adv * valid
