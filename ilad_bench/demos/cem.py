"""CEM with model-predictive control, exactly as the paper's Sec. 3.1 states it:

    min_{a_1..a_K} ||j_K^r - j^h||^2 + lambda ||p_K - p_1||^2,   lambda = 10

j: the 17 hand keypoints (palm centre, finger joints, fingertips; `KEYPOINT_LINKS`) in 3-D,
j^h those of the target grasp, p the object position (p_1 at the start of the demo). Each step:
sample action sequences from G(mu, diag(sigma^2)) (200 samples, horizon K = 5), simulate each
from the current state in the real task (state save/restore), refit mu and sigma to the 10
lowest-cost ones, repeat a few iterations; execute the first action of the best sequence,
replan from the new state warm-started with the shifted plan; stop when the cost of the
executed state is below delta (0.06).

What is executed: the paper says "update mu and sigma with these candidates, repeat, and use MPC
to execute the planned trajectories". `execute="best"` (the default, what the suite has always
done) takes the lowest-cost sample; `execute="mean"` takes the refit elite mean mu, the plan the
Gaussian converged to. Only the K-th state enters the cost, so a sample's first action is barely
constrained, and the demos' actions are noisy (bottle datasets, smoke and paper settings alike:
per-dimension std 0.57-0.62, lag-1 autocorrelation 0.04-0.16). The mean helps only in part (on a
toy sum-of-actions cost, 15-25% less change between consecutive actions; see tests/test_demos.py),
since every step samples afresh at `init_std`.

The "w/o grasp poses" ablation (Tab. 3) swaps the first term for the palm-to-object distance,
counted once per keypoint (x17) so that the same delta means the same distance scale as the
grasp term; a plain ||palm - p||^2 is below 0.06 already at the task's start (palm 0.22 m above
the object), which would make empty demos.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Protocol

import numpy as np
import torch

from ilad_bench.demos.defaults import PAPER_DELTA, PAPER_LAMBDA
from ilad_bench.errors import unknown_choice

#: The object-motion weight lambda of the paper's objective.
LAMBDA = PAPER_LAMBDA
#: Keypoints fixed to the hand's base (`KEYPOINT_LINKS` order): the palm centre and the proximal
#: links of the index, middle and ring fingers (their origins lie on the abduction axes). Four
#: non-collinear points: together they pin the palm's position and orientation.
BASE_KEYPOINTS = (0, 5, 9, 13)
#: What CEM-MPC executes each step (see the module docstring).
EXECUTE = ("best", "mean")


@dataclasses.dataclass
class CEMConfig:
    """CEM-MPC settings (defaults: the paper's)."""

    samples: int = 200
    """Action sequences sampled per CEM iteration."""
    elites: int = 10
    """Lowest-cost sequences the Gaussian is refit to."""
    horizon: int = 5
    """Actions per sequence (K)."""
    iterations: int = 3
    """CEM iterations per MPC step."""
    init_std: float = 0.5
    """Initial standard deviation of the normalized actions."""
    min_std: float = 0.05
    """Floor of the refit standard deviation."""
    lam: float = LAMBDA
    """Weight of the object-motion term."""
    delta: float = PAPER_DELTA
    """Stop when the cost of the executed state falls below this."""
    max_steps: int = 60
    """Give up (failed attempt) after this many executed actions."""
    patience: int = 12
    """Give up when the executed cost has not improved by 2% for this many steps."""
    execute: str = "best"
    """Executed plan: "best" (the lowest-cost sample) or "mean" (the refit elite mean)."""

    def __post_init__(self) -> None:
        if self.execute not in EXECUTE:
            raise unknown_choice("CEM execute mode", self.execute, EXECUTE)


class RolloutSim(Protocol):
    """Simulates candidate action sequences from a saved state of the real task."""

    def rollout(self, state: dict, actions: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """From `state`, run each sequence (N, K, A); return the final keypoints (N, 17, 3) and
        object positions (N, 3), world frame."""
        ...


CostFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def grasp_cost(target_keypoints: torch.Tensor, p1: torch.Tensor, lam: float = LAMBDA,
               base_weight: float = 0.0) -> CostFn:
    """The paper's objective ||j_K - j^h||^2 + lam ||p_K - p_1||^2 (sum over keypoints), plus,
    with `base_weight` w > 0 (not the paper's), w times the same squared distance over the base
    keypoints only (`BASE_KEYPOINTS`): a term on the palm's pose, so that the reach arrives at the
    grasp's orientation rather than at any hand pose whose 17 points fit (docs/demos.md)."""
    base = list(BASE_KEYPOINTS)

    def cost(kp: torch.Tensor, obj: torch.Tensor) -> torch.Tensor:
        c = ((kp - target_keypoints) ** 2).sum((-1, -2)) + lam * ((obj - p1) ** 2).sum(-1)
        if base_weight:
            c = c + base_weight * ((kp[..., base, :] - target_keypoints[base]) ** 2).sum((-1, -2))
        return c

    return cost


def palm_cost(p1: torch.Tensor, lam: float = LAMBDA, num_keypoints: int = 17) -> CostFn:
    """Ablation without grasp poses: 17 ||palm_K - p_K||^2 + lam ||p_K - p_1||^2 (keypoint 0 is
    the palm centre)."""

    def cost(kp: torch.Tensor, obj: torch.Tensor) -> torch.Tensor:
        return num_keypoints * ((kp[..., 0, :] - obj) ** 2).sum(-1) + lam * ((obj - p1) ** 2).sum(-1)

    return cost


@dataclasses.dataclass
class CEMPlanner:
    """Stateful CEM-MPC planner: call `act` once per executed step."""

    sim: RolloutSim
    cost: CostFn
    action_dim: int
    cfg: CEMConfig
    rng: np.random.Generator

    def __post_init__(self) -> None:
        self.mean = np.zeros((self.cfg.horizon, self.action_dim))
        self.sim_steps = 0

    def act(self, state: dict) -> tuple[np.ndarray, float]:
        """Plan from `state`; return the first action of the executed plan (the best sequence, or
        the refit mean with `execute="mean"`) and the lowest predicted cost among the samples."""
        c = self.cfg
        mean = self.mean.copy()
        std = np.full_like(mean, c.init_std)
        best_seq, best_cost = None, np.inf
        for _ in range(c.iterations):
            seqs = np.clip(mean + std * self.rng.standard_normal((c.samples, *mean.shape)), -1.0, 1.0)
            seqs[0] = np.clip(mean, -1.0, 1.0)  # the current mean is always a candidate
            kp, obj = self.sim.rollout(state, seqs)
            self.sim_steps += c.samples * c.horizon
            costs = self.cost(kp, obj).numpy()
            order = np.argsort(costs)
            elite = seqs[order[: c.elites]]
            mean, std = elite.mean(0), np.maximum(elite.std(0), c.min_std)
            if costs[order[0]] < best_cost:
                best_cost, best_seq = float(costs[order[0]]), seqs[order[0]].copy()
        plan = best_seq if c.execute == "best" else np.clip(mean, -1.0, 1.0)
        # warm start: the executed plan shifted by one step, last action repeated
        self.mean = np.concatenate([plan[1:], plan[-1:]], 0)
        return plan[0].astype(np.float32), best_cost
