"""Behaviour cloning (paper Eq. 2): L_bc = 1/|D| sum_{(s,a) in D} || pi_theta(s) - a ||^2.

Used twice (Sec. 3.3): pre-training the whole policy theta = {theta_pc, theta_p} on the
demonstrations D_piE, and the joint-learning update that computes the same loss through the
whole network on the policy's own rollouts D_pitheta but optimizes only the PointNet theta_pc.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import torch
from torch import nn

from ilad_bench.errors import check_number
from ilad_bench.learning.networks import GaussianPolicy


@dataclasses.dataclass
class BCConfig:
    """Behaviour cloning (Eq. 2) for pre-training and joint learning."""

    pretrain_epochs: int = 5
    """Epochs of pre-training the whole policy on the demos (DAPG's code: 5)."""
    pretrain_lr: float = 1e-3
    """Adam learning rate of pre-training (authors' code)."""
    pretrain_batch_size: int = 32
    """Mini-batch size of pre-training (authors' code)."""
    joint_epochs: int = 1
    """Epochs of each joint-learning PointNet update on fresh rollouts (authors' code)."""
    joint_lr: float = 3e-4
    """Adam learning rate of the joint-learning update (authors' code)."""
    joint_batch_size: int = 2048
    """Mini-batch size of the joint-learning update (authors' code)."""


def check_bc_config(cfg: BCConfig) -> None:
    """Raise IladBenchError for BCConfig values behaviour cloning cannot use (0 epochs: no update)."""
    for name in ("pretrain_epochs", "joint_epochs"):
        check_number(name, getattr(cfg, name), integer=True, ge=0)
    for name in ("pretrain_batch_size", "joint_batch_size"):
        check_number(name, getattr(cfg, name), integer=True, ge=1)
    for name in ("pretrain_lr", "joint_lr"):
        check_number(name, getattr(cfg, name), gt=0)


def bc_loss(policy: GaussianPolicy, obs: dict[str, torch.Tensor], actions: torch.Tensor) -> torch.Tensor:
    """Eq. 2: mean over samples of the squared error between the action mean and `actions`."""
    return ((policy(obs) - actions) ** 2).sum(-1).mean()


def index_obs(obs: dict[str, torch.Tensor], idx: torch.Tensor) -> dict[str, torch.Tensor]:
    """Select rows `idx` of every tensor in an observation dict."""
    return {k: v[idx] for k, v in obs.items()}


def bc_fit(
    policy: GaussianPolicy,
    params: Sequence[nn.Parameter],
    obs: dict[str, torch.Tensor],
    actions: torch.Tensor,
    *,
    epochs: int,
    lr: float,
    batch_size: int,
    generator: torch.Generator,
) -> float:
    """Minimize Eq. 2 over `obs`/`actions` (flat (M, ...)) by Adam on `params` only.

    Every other parameter of `policy` still takes part in the forward pass but is not changed
    (gradients are computed only for `params`). Batch norm runs in training mode during the fit and
    the policy is put back in eval mode. Returns the mean loss of the last epoch.
    """
    params = list(params)
    if not params or actions.shape[0] == 0:
        return float("nan")
    trainable = {id(p) for p in params}
    others = [p for p in policy.parameters() if id(p) not in trainable]
    saved = [p.requires_grad for p in others]
    for p in others:
        p.requires_grad_(False)
    opt = torch.optim.Adam(params, lr=lr)
    n = actions.shape[0]
    last = float("nan")
    policy.train()
    try:
        for _ in range(epochs):
            perm = torch.randperm(n, generator=generator).to(actions.device)
            total, count = 0.0, 0
            for start in range(0, n, batch_size):
                idx = perm[start : start + batch_size]
                if idx.numel() < 2 and policy.encoder is not None:
                    continue  # batch norm needs more than one sample
                loss = bc_loss(policy, index_obs(obs, idx), actions[idx])
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                total += float(loss.detach()) * idx.numel()
                count += idx.numel()
            last = total / max(count, 1)
    finally:
        policy.eval()
        for p, r in zip(others, saved):
            p.requires_grad_(r)
    return last


def joint_learning_update(
    policy: GaussianPolicy, obs: dict[str, torch.Tensor], actions: torch.Tensor, cfg: BCConfig, generator: torch.Generator
) -> float:
    """The joint-learning step (Sec. 3.3, Alg. 1 line 6): Eq. 2 on rollouts, optimizing theta_pc only."""
    return bc_fit(
        policy,
        policy.encoder_parameters(),
        obs,
        actions,
        epochs=cfg.joint_epochs,
        lr=cfg.joint_lr,
        batch_size=cfg.joint_batch_size,
        generator=generator,
    )


def bc_pretrain(
    policy: GaussianPolicy, obs: dict[str, torch.Tensor], actions: torch.Tensor, cfg: BCConfig, generator: torch.Generator
) -> float:
    """Pre-training (Sec. 3.3, Alg. 1 line 2): Eq. 2 on the demonstrations, all of theta."""
    params = [p for p in policy.parameters() if p is not policy.log_std]
    return bc_fit(
        policy,
        params,
        obs,
        actions,
        epochs=cfg.pretrain_epochs,
        lr=cfg.pretrain_lr,
        batch_size=cfg.pretrain_batch_size,
        generator=generator,
    )
