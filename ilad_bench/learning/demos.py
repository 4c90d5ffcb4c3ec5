"""Demonstrations D_piE as flat tensors for BC pre-training (Eq. 2) and the demo terms of Eq. 1."""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from ilad_bench.api import DemoDataset
from ilad_bench.errors import IladBenchError


@dataclasses.dataclass
class DemoBatch:
    """All (s, a) pairs of the used demo trajectories, flattened to (M, ...)."""

    obs: dict[str, torch.Tensor]
    actions: torch.Tensor
    traj_index: torch.Tensor
    """Trajectory of each pair, (M,) long."""
    t: torch.Tensor
    """Time step of each pair within its trajectory, (M,) long."""
    num_trajectories: int

    def __len__(self) -> int:
        return int(self.actions.shape[0])


def prepare_demos(
    dataset: DemoDataset,
    num_demos: int,
    state_dim: int,
    action_dim: int,
    obs_keys: tuple[str, ...],
    device: str = "cpu",
) -> DemoBatch:
    """Take the first `num_demos` (0: all) trajectories of `dataset`, check them against the task, flatten."""
    trajs = dataset.trajectories()
    if num_demos <= 0:
        num_demos = len(trajs)
    if len(trajs) < num_demos:
        raise IladBenchError(
            f"the demo dataset holds {len(trajs)} trajectories but the method's config asks for num_demos={num_demos}; "
            "generate more demos (`ilad-bench demos ...`) or lower num_demos"
        )
    obs: dict[str, list[np.ndarray]] = {k: [] for k in obs_keys}
    acts, tidx, tt = [], [], []
    for i, tr in enumerate(trajs[:num_demos]):
        a = np.asarray(tr["actions"], dtype=np.float32)
        if a.ndim != 2 or a.shape[1] != action_dim:
            raise IladBenchError(f"demo {i} ({tr.get('object_id', '?')}): actions have shape {a.shape}, the task needs (T, {action_dim}); regenerate the demos for this task")
        T = a.shape[0]
        for k in obs_keys:
            if k not in tr["obs"]:
                raise IladBenchError(f"demo {i}: observation key {k!r} missing (has {sorted(tr['obs'])}); regenerate the demos with the task's observations")
            o = np.asarray(tr["obs"][k], dtype=np.float32)[:T]
            if o.shape[0] != T:
                raise IladBenchError(f"demo {i}: {o.shape[0]} observations for {T} actions; each action needs the observation it was taken in")
            obs[k].append(o)
        if obs["state"][-1].shape[-1] != state_dim:
            raise IladBenchError(f"demo {i}: state has {obs['state'][-1].shape[-1]} dims, the task's has {state_dim}; regenerate the demos for this task version")
        if np.abs(a).max(initial=0.0) > 1.0 + 1e-5:
            raise IladBenchError(f"demo {i}: actions outside [-1, 1]; demos must use the task's normalized action space")
        acts.append(a)
        tidx.append(np.full(T, i, dtype=np.int64))
        tt.append(np.arange(T, dtype=np.int64))
    if num_demos == 0 or sum(len(a) for a in acts) == 0:
        raise IladBenchError("no demonstration pairs to train on: the demo dataset is empty; generate demos (`ilad-bench demos ...`)")
    return DemoBatch(
        obs={k: torch.from_numpy(np.concatenate(v)).to(device) for k, v in obs.items()},
        actions=torch.from_numpy(np.concatenate(acts)).to(device),
        traj_index=torch.from_numpy(np.concatenate(tidx)).to(device),
        t=torch.from_numpy(np.concatenate(tt)).to(device),
        num_trajectories=num_demos,
    )


def demo_weight_schedule(k: int, lambda0: float, lambda1: float) -> float:
    """DAPG's decaying demo weight lambda0 * lambda1^k at iteration k (Rajeswaran et al. 2018; Eq. 1)."""
    return float(lambda0) * float(lambda1) ** int(k)


def advantage_weight_schedule(k: int, lambda0_prime: float, lambda1: float) -> float:
    """ILAD's growing weight lambda0' * (1 - lambda1^k) of the demo advantage term (Eq. 1, third term)."""
    return float(lambda0_prime) * (1.0 - float(lambda1) ** int(k))
