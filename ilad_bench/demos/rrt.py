"""RRT ablation of the paper's supplementary (Tab. 3): a rapidly-exploring random tree in the
floating hand's 22-D joint space from the current hand configuration to the target grasp,
10,000 nodes at most, step size 0.01, goal-sampling probability 0.5. Collisions are checked
kinematically (hand surface samples against the object's signed distance and the table plane).
The path is then executed in the real task by tracking its waypoints with normalized
actions of the task's control mode."""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from ilad_bench.errors import IladBenchError


@dataclasses.dataclass
class RRTConfig:
    """RRT settings (defaults: the paper's)."""

    max_nodes: int = 10_000
    """Largest tree size before giving up."""
    step: float = 0.01
    """Extension step (joint-space units: m and rad)."""
    goal_bias: float = 0.5
    """Probability of sampling the goal instead of a random configuration."""
    goal_tolerance: float = 0.01
    """A node this close to the goal ends the search."""
    sample_margin: float = 0.3
    """Random samples are drawn in the box around start and goal grown by this margin."""


def rrt_plan(start: np.ndarray, goal: np.ndarray, in_collision: Callable[[np.ndarray], bool], cfg: RRTConfig, rng: np.random.Generator) -> list[np.ndarray]:
    """Waypoints from `start` to `goal` (both included). Raises IladBenchError if no path is
    found within `cfg.max_nodes` nodes."""
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    lo = np.minimum(start, goal) - cfg.sample_margin
    hi = np.maximum(start, goal) + cfg.sample_margin
    nodes = np.empty((cfg.max_nodes, len(start)))
    parent = np.full(cfg.max_nodes, -1)
    nodes[0] = start
    n = 1
    while n < cfg.max_nodes:
        target = goal if rng.random() < cfg.goal_bias else rng.uniform(lo, hi)
        near = int(np.argmin(((nodes[:n] - target) ** 2).sum(-1)))
        d = target - nodes[near]
        dist = np.linalg.norm(d)
        if dist < 1e-9:
            continue
        new = nodes[near] + d * min(1.0, cfg.step / dist)
        if in_collision(new):
            continue
        nodes[n], parent[n] = new, near
        n += 1
        if np.linalg.norm(new - goal) < cfg.goal_tolerance:
            path = [goal]
            k = n - 1
            while k >= 0:
                path.append(nodes[k])
                k = parent[k]
            return path[::-1]
    raise IladBenchError(f"RRT found no collision-free path to the grasp within {cfg.max_nodes} nodes")


def track_action(qpos: np.ndarray, path: list[np.ndarray], cursor: int, scale: np.ndarray,
                 control_mode: str | None = None) -> tuple[np.ndarray, int]:
    """Normalized action of `control_mode` (default: the task's) toward the farthest waypoint at
    or after `cursor` that one step can reach from `qpos` (per-joint bound `scale`: the delta
    steps, which are also the v2 fingers' target lead); returns (action, new cursor)."""
    import torch

    from ilad_bench.tasks.agents import floating_allegro as fa

    k = cursor
    while k + 1 < len(path) and np.all(np.abs(path[k + 1] - qpos) <= scale):
        k += 1
    q = torch.as_tensor(np.asarray(qpos, dtype=np.float32))[None]
    target = torch.as_tensor(np.asarray(path[k], dtype=np.float32))[None]
    action = fa.joint_targets_to_action(target, q, control_mode or fa.CONTROL_MODE)[0].numpy()
    return action.astype(np.float32), k
