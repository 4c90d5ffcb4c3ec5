"""Networks of the shared learning core: PointNet encoder, Gaussian policy, value baseline, Q critic.

Architecture as in the paper (Sec. 3.3 and supplementary Tab. "hyper-parameters") and, where the
paper is silent, the authors' released code (see `/work/shared/reference/ilad-facts.md`):

* PointNet: per-point shared MLP (1-D convolutions with kernel 1), batch norm + ReLU, max-pool over
  points. The paper lists widths (1024, 512, 32); the authors' code uses 3-16-32-32. Configurable.
* Policy: MLP (32, 32) with tanh on `[normalized state, embedding]`, a state-independent log std
  (init 0.0) kept above a floor. The state normalizer (`ObsNormalizer`) is part of the policy, so
  it is in every checkpoint and every way of acting uses it (mjrl's `in_shift` / `in_scale`).
* Value baseline V(s) and critic Q(s, a): 2-layer MLPs (128, 128) on normalized observations plus
  time features (authors' code / mjrl's `MLPBaseline`).
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import nn


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int, activation: type[nn.Module] = nn.Tanh) -> nn.Sequential:
    """A plain MLP `in_dim -> hidden... -> out_dim` with `activation` between layers."""
    layers: list[nn.Module] = []
    d = in_dim
    for h in hidden:
        layers += [nn.Linear(d, h), activation()]
        d = h
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


class PointNetEncoder(nn.Module):
    """PointNet (Qi et al. 2017) without the transform nets: shared per-point MLP, max-pool.

    Input (B, N, 3) points, output (B, widths[-1]) embedding. The per-point layers are linear maps
    on the last axis (the same maths as 1-D convolutions with kernel 1, faster on the CPU), each
    followed by batch norm over all points of the batch and ReLU (authors' code).
    """

    def __init__(self, widths: Sequence[int] = (1024, 512, 32), batch_norm: bool = True) -> None:
        super().__init__()
        if not widths:
            raise ValueError("PointNet needs at least one per-point layer width")
        dims = [3, *[int(w) for w in widths]]
        self.linears = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:]))
        self.norms = nn.ModuleList(nn.BatchNorm1d(b) for b in dims[1:]) if batch_norm else None
        self.out_dim = dims[-1]

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """Embed a batch of point clouds (B, N, 3) -> (B, out_dim)."""
        B, N, _ = points.shape
        x = points.reshape(B * N, 3)
        for i, lin in enumerate(self.linears):
            x = lin(x)
            if self.norms is not None:
                x = self.norms[i](x)
            x = torch.relu(x)
        return x.reshape(B, N, -1).max(dim=1).values


class RunningNormalizer(nn.Module):
    """Running mean / std of observations (Chan et al. parallel update), stored as buffers so it
    checkpoints with the module."""

    def __init__(self, dim: int, clip: float = 10.0) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.clip = clip

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Fold a batch (B, dim) into the running statistics."""
        x = x.double().reshape(-1, self.mean.shape[0])
        n = x.shape[0]
        if n == 0:
            return
        bm, bv = x.mean(0), x.var(0, unbiased=False)
        tot = self.count + n
        delta = bm - self.mean
        self.mean += delta * n / tot
        self.var.copy_((self.var * self.count + bv * n + delta**2 * self.count * n / tot) / tot)
        self.count.copy_(tot)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalize and clip x."""
        y = (x.double() - self.mean) / torch.sqrt(self.var + 1e-8)
        return y.clamp(-self.clip, self.clip).to(x.dtype if x.is_floating_point() else torch.float32)


#: Clip of the policy's normalized state (as the value baseline's normalizer).
OBS_CLIP = 10.0
#: Floor of the policy normalizer's std: a dimension (nearly) constant in the statistics, e.g. a
#: coordinate the demos never change, is divided by at least this instead of ~0, so a rollout
#: that moves it by 1 cm (or 0.01 rad) shows as one unit, and 10 cm reaches the clip.
OBS_MIN_STD = 1e-2


class ObsNormalizer(RunningNormalizer):
    """The policy's state normalization: (x - mean) / max(std, min_std), clipped to +-clip.

    The identity until it has seen data (`count == 0`), so obs_norm = "none" is a normalizer that
    is never fed. `fit` sets the statistics of one batch (the demos, mjrl's BC
    `set_transformations`); `update` folds in more (each iteration's rollouts, obs_norm = "running").
    """

    def __init__(self, dim: int, clip: float = OBS_CLIP, min_std: float = OBS_MIN_STD) -> None:
        super().__init__(dim, clip)
        self.min_std = float(min_std)

    @torch.no_grad()
    def fit(self, x: torch.Tensor) -> None:
        """Forget the statistics and take those of the batch x (B, dim): mean and population var."""
        self.mean.zero_()
        self.var.fill_(1.0)
        self.count.zero_()
        self.update(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalize and clip x (float), or return it unchanged while there are no statistics."""
        std = torch.sqrt(self.var).clamp(min=self.min_std)
        y = ((x.double() - self.mean) / std).clamp(-self.clip, self.clip).to(x.dtype)
        return torch.where(self.count > 0, y, x)


class GaussianPolicy(nn.Module):
    """pi_theta(a | s) = N(mu_theta(s, e), diag(exp(log_std))^2), theta = {theta_pc, theta_p}.

    `encoder` (theta_pc) is the PointNet or None for state-only policies; `mlp` and `log_std` are
    theta_p, the parameters the policy gradient updates (Sec. 3.3, "Joint learning"). The state
    goes through `obs_norm` (buffers, not parameters; the identity until it has statistics) before
    the MLP; the point cloud goes to the PointNet unchanged.
    """

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        hidden: Sequence[int] = (32, 32),
        init_log_std: float = 0.0,
        encoder: PointNetEncoder | None = None,
        min_log_std: float = float("-inf"),
    ) -> None:
        super().__init__()
        self.encoder = encoder
        self.state_dim = state_dim
        self.action_dim = action_dim
        self.min_log_std = float(min_log_std)
        self.obs_norm = ObsNormalizer(state_dim)
        feat = state_dim + (encoder.out_dim if encoder is not None else 0)
        self.mlp = mlp(feat, hidden, action_dim, nn.Tanh)
        self.log_std = nn.Parameter(torch.full((action_dim,), float(init_log_std)))
        self.clamp_log_std_()

    def policy_parameters(self) -> list[nn.Parameter]:
        """theta_p: the MLP and the log std (what the policy-gradient step changes)."""
        return list(self.mlp.parameters()) + [self.log_std]

    def encoder_parameters(self) -> list[nn.Parameter]:
        """theta_pc: the PointNet's parameters (empty for a state-only policy)."""
        return [] if self.encoder is None else list(self.encoder.parameters())

    @torch.no_grad()
    def clamp_log_std_(self) -> None:
        """Keep log_std >= min_log_std in every dimension (mjrl's `min_log_std`)."""
        self.log_std.clamp_(min=self.min_log_std)

    @torch.no_grad()
    def set_log_std_from_actions_(self, actions: torch.Tensor) -> None:
        """log_std[d] = max(log std(actions[:, d]), min_log_std), the population std of each
        action dimension (mjrl's BC `set_variance_with_data`, which uses the demo actions)."""
        std = actions.double().std(0, unbiased=False)
        self.log_std.copy_(torch.log(std).clamp(min=self.min_log_std).to(self.log_std))

    def features(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """[normalized state, PointNet(points)] (or just the normalized state), the MLP's input."""
        state = self.obs_norm(obs["state"].float())
        if self.encoder is None:
            return state
        emb = self.encoder(obs["object_pointcloud"].float())
        return torch.cat([state, emb], dim=-1)

    def mean_from_features(self, feats: torch.Tensor) -> torch.Tensor:
        """Action mean from precomputed features."""
        return self.mlp(feats)

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """Action mean mu_theta(s) (used by BC, Eq. 2, and deterministic acting)."""
        return self.mlp(self.features(obs))


def gaussian_log_prob(actions: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """log N(actions; mean, diag(exp(log_std))^2), summed over action dims -> (B,)."""
    z = (actions - mean) * torch.exp(-log_std)
    return -0.5 * (z**2).sum(-1) - log_std.sum(-1) - 0.5 * actions.shape[-1] * math.log(2 * math.pi)


def gaussian_kl(mean_old: torch.Tensor, log_std_old: torch.Tensor, mean_new: torch.Tensor, log_std_new: torch.Tensor) -> torch.Tensor:
    """KL(N_old || N_new) per sample (B,), diagonal Gaussians."""
    var_old = torch.exp(2 * log_std_old)
    var_new = torch.exp(2 * log_std_new)
    kl = log_std_new - log_std_old + (var_old + (mean_old - mean_new) ** 2) / (2 * var_new) - 0.5
    return kl.sum(-1)


def time_features(t: torch.Tensor, horizon: int) -> torch.Tensor:
    """Time features [t, t^2, t^3] with t scaled to [0, 1] by the horizon (mjrl's baseline)."""
    tt = (t.float() / max(horizon, 1)).unsqueeze(-1)
    return torch.cat([tt, tt**2, tt**3], dim=-1)


class ValueBaseline(nn.Module):
    """V(s, t): MLP (128, 128) on [normalized state, time features] (authors' code)."""

    def __init__(self, state_dim: int, horizon: int, hidden: Sequence[int] = (128, 128), action_dim: int = 0) -> None:
        super().__init__()
        self.norm = RunningNormalizer(state_dim)
        self.horizon = horizon
        self.action_dim = action_dim
        self.net = mlp(state_dim + 3 + action_dim, hidden, 1, nn.ReLU)

    def forward(self, state: torch.Tensor, t: torch.Tensor, action: torch.Tensor | None = None) -> torch.Tensor:
        """Predicted discounted return (B,)."""
        parts = [self.norm(state.float()), time_features(t, self.horizon)]
        if self.action_dim:
            if action is None:
                raise ValueError("this critic is Q(s, a): pass the action")
            parts.append(action.float())
        return self.net(torch.cat(parts, dim=-1)).squeeze(-1)
