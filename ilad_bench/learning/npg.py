"""Natural policy gradient / TRPO step as in the authors' code (ilad-facts.md, "Policy update").

g  = grad of the surrogate (Eq. 1 of the paper, or plain policy gradient),
x  = F^-1 g by conjugate gradient (10 iterations, damping 1e-4) with Fisher-vector products from
     the Hessian of the mean KL (Schulman et al. 2015, TRPO, Appendix C),
step = sqrt(2 delta / x^T F x) x, then (`line_search`) either a backtracking line search that shrinks
     the step (x0.8) until the mean KL is at most delta and the surrogate does not decrease (TRPO
     Sec. 6; "kl_surrogate", the default), one that checks the KL only (mjrl's TRPO; "kl"), or
     none: the full step is taken as it is (mjrl's NPG and DAPG; "none").
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Sequence

import torch
from torch import nn
from torch.nn.utils import parameters_to_vector, vector_to_parameters

from ilad_bench.errors import IladBenchError, check_number

#: Values of NPGConfig.line_search.
LINE_SEARCHES = ("kl_surrogate", "kl", "none")


@dataclasses.dataclass
class NPGConfig:
    """Natural policy gradient (TRPO-style) update."""

    kl_target: float = 0.01
    """KL target delta of each step (authors' code: 0.01)."""
    cg_iters: int = 10
    """Conjugate-gradient iterations for F^-1 g."""
    cg_damping: float = 1e-4
    """Damping added to the Fisher matrix: (F + damping I) x = g."""
    max_backtracks: int = 10
    """Line-search tries before the step is rejected."""
    backtrack_ratio: float = 0.8
    """Step shrink factor per line-search try (0.8 as Spinning Up's TRPO: the quadratic model's
    full step often lands just past the KL target, and halving would waste 3/4 of it)."""
    line_search: str = "kl_surrogate"
    """Acceptance of the step sqrt(2 kl_target / x'Fx) x: "kl_surrogate" shrinks it until the mean
    KL is at most kl_target and the surrogate does not decrease (TRPO); "kl" checks the KL only
    (mjrl's TRPO); "none" takes the full step unchecked (mjrl's NPG and DAPG)."""
    gamma: float = 0.995
    """Discount factor."""
    gae_lambda: float = 0.97
    """GAE lambda."""


def conjugate_gradient(
    Avp: Callable[[torch.Tensor], torch.Tensor], b: torch.Tensor, iters: int = 10, tol: float = 1e-10
) -> torch.Tensor:
    """Solve A x = b for symmetric positive-definite A given only v -> A v (Hestenes-Stiefel)."""
    x = torch.zeros_like(b)
    r = b.clone()
    p = b.clone()
    rr = r @ r
    for _ in range(iters):
        if rr <= tol:
            break
        Ap = Avp(p)
        alpha = rr / (p @ Ap)
        x += alpha * p
        r -= alpha * Ap
        rr_new = r @ r
        p = r + (rr_new / rr) * p
        rr = rr_new
    return x


def flat_grad(y: torch.Tensor, params: Sequence[nn.Parameter], **kw) -> torch.Tensor:
    """d y / d params as one flat vector (zeros for parameters y does not depend on)."""
    grads = torch.autograd.grad(y, list(params), allow_unused=True, **kw)
    return torch.cat([(g if g is not None else torch.zeros_like(p)).reshape(-1) for g, p in zip(grads, params)])


def fisher_vector_product(
    kl_fn: Callable[[], torch.Tensor], params: Sequence[nn.Parameter], damping: float
) -> Callable[[torch.Tensor], torch.Tensor]:
    """v -> (F + damping I) v with F the Hessian of the mean KL(old || current) at current = old."""
    kl = kl_fn()
    grad_kl = flat_grad(kl, params, create_graph=True)

    def fvp(v: torch.Tensor) -> torch.Tensor:
        hv = flat_grad(grad_kl @ v, params, retain_graph=True)
        return hv + damping * v

    return fvp


def check_npg_config(cfg: NPGConfig) -> None:
    """Raise IladBenchError for an NPGConfig value the step cannot use."""
    if cfg.line_search not in LINE_SEARCHES:
        raise IladBenchError(f"line_search={cfg.line_search!r} is not one of {', '.join(LINE_SEARCHES)}")
    check_number("kl_target", cfg.kl_target, gt=0)
    check_number("cg_iters", cfg.cg_iters, integer=True, ge=1)
    check_number("cg_damping", cfg.cg_damping, ge=0)
    check_number("max_backtracks", cfg.max_backtracks, integer=True, ge=1)
    check_number("backtrack_ratio", cfg.backtrack_ratio, gt=0, lt=1)
    check_number("gamma", cfg.gamma, ge=0, le=1)
    check_number("gae_lambda", cfg.gae_lambda, ge=0, le=1)


def npg_step(
    params: Sequence[nn.Parameter],
    surrogate_fn: Callable[[], torch.Tensor],
    kl_fn: Callable[[], torch.Tensor],
    cfg: NPGConfig,
    project: Callable[[], None] | None = None,
) -> dict[str, float]:
    """Take one natural-gradient step on `params` that maximizes `surrogate_fn` within KL `cfg.kl_target`.

    `surrogate_fn()` evaluates the surrogate at the current parameters (importance ratio against
    the fixed pre-step policy); `kl_fn()` the mean KL(pre-step || current). `project()`, when
    given, runs after every change of the parameters (e.g. the log-std floor), so the checks see
    the parameters as they will be. Parameters are left at the accepted step, or unchanged if no
    try satisfies `cfg.line_search`'s conditions (with "none": if the full step's KL or surrogate
    is not finite). Returns diagnostics: surrogate improvement, KL, step fraction, gradient norm.
    """
    check_npg_config(cfg)
    params = list(params)
    old = parameters_to_vector(params).detach().clone()
    surr_before = surrogate_fn()
    g = flat_grad(surr_before, params).detach()
    surr_before = float(surr_before.detach())
    stats = {"grad_norm": float(g.norm()), "kl": 0.0, "surrogate_gain": 0.0, "step_fraction": 0.0}
    if not torch.isfinite(g).all() or float(g.norm()) == 0.0:
        return stats
    fvp = fisher_vector_product(kl_fn, params, cfg.cg_damping)
    x = conjugate_gradient(fvp, g, cfg.cg_iters)
    xFx = float(x @ fvp(x))
    if not (xFx > 0.0):
        return stats
    full_step = (2.0 * cfg.kl_target / xFx) ** 0.5 * x
    frac = 1.0
    tries = 1 if cfg.line_search == "none" else cfg.max_backtracks
    with torch.no_grad():
        for _ in range(tries):
            vector_to_parameters(old + frac * full_step, params)
            if project is not None:
                project()
            kl = float(kl_fn())
            gain = float(surrogate_fn()) - surr_before
            ok = math.isfinite(kl) and math.isfinite(gain)
            if cfg.line_search != "none":  # mjrl's NPG/DAPG take the full step without a check
                ok = ok and kl <= cfg.kl_target and (gain >= 0.0 or cfg.line_search == "kl")
            if ok:
                stats.update(kl=kl, surrogate_gain=gain, step_fraction=frac)
                return stats
            frac *= cfg.backtrack_ratio
        vector_to_parameters(old, params)
    return stats
