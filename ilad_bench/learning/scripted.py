"""SCRIPTED stand-in demonstrations: recorded env rollouts of a hand-written reach-and-close
policy, as an `ilad_bench.api.DemoDataset`.

These are NOT the paper's demos (affordance grasps + CEM planning, `ilad_bench.demos`). They exist
so the learning core, the tests and `ilad-bench bench methods` can exercise BC pre-training and
the demo terms on real simulator data of the right shapes without the demo pipeline.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from ilad_bench.api import TaskFactory
from ilad_bench.learning.rollout import derive_seeds

#: Base translation per step at action 1 (m), as in the floating Allegro's normalized deltas.
_STEP_M = 0.02


class RecordedDemos:
    """`ilad_bench.api.DemoDataset` over trajectories held in memory."""

    def __init__(self, trajectories: list[dict[str, Any]]) -> None:
        self._trajs = trajectories

    def __len__(self) -> int:
        return len(self._trajs)

    def trajectories(self) -> list[dict[str, Any]]:
        """Each {"obs": {"state", "object_pointcloud"}, "actions", "object_id"} as numpy arrays."""
        return self._trajs


def scripted_reach_action(state: torch.Tensor, palm_to_object: slice, action_dim: int, close_within: float = 0.04) -> torch.Tensor:
    """Move the palm straight at the object (base translation) and close the fingers when near."""
    d = state[:, palm_to_object]
    a = torch.zeros(state.shape[0], action_dim, dtype=state.dtype, device=state.device)
    a[:, 0:3] = (d / _STEP_M).clamp(-1.0, 1.0)
    near = d.norm(dim=1) < close_within
    a[:, 6:] = torch.where(near.unsqueeze(1), torch.ones_like(a[:, 6:]), -torch.ones_like(a[:, 6:]))
    return a


@torch.no_grad()
def record_scripted_demos(task: TaskFactory, num: int, *, num_envs: int = 2, seed: int = 0, steps: int = 30) -> RecordedDemos:
    """Record `num` partial demos (the first `steps` steps, like the paper's reach-and-grasp demos)."""
    from ilad_bench.tasks.relocate import state_slices

    p2o = state_slices()["palm_to_object"]
    env = task.make(num_envs, split="train", seed=seed)
    trajs: list[dict[str, Any]] = []
    try:
        r = 0
        while len(trajs) < num:
            obs, _ = env.reset(seed=derive_seeds(seed, 77, r, n=env.num_envs))
            states, points, acts = [], [], []
            for _ in range(min(steps, env.max_episode_steps)):
                s = torch.as_tensor(obs["state"]).float()
                a = scripted_reach_action(s, p2o, env.single_action_dim)
                states.append(s.cpu().numpy())
                points.append(torch.as_tensor(obs["object_pointcloud"]).float().cpu().numpy())
                acts.append(a.cpu().numpy())
                obs, *_ = env.step(a)
            S, P, A = np.stack(states, 1), np.stack(points, 1), np.stack(acts, 1)
            for e in range(env.num_envs):
                if len(trajs) < num:
                    trajs.append({"obs": {"state": S[e], "object_pointcloud": P[e]}, "actions": A[e], "object_id": f"scripted-{r}-{e}"})
            r += 1
    finally:
        env.close()
    return RecordedDemos(trajs)
