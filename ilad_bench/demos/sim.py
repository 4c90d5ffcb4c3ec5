"""The real relocate task as the planners see it: make the task's environments, simulate
candidate action sequences from a saved state (save/restore), and place a target grasp in the
world.

One planning environment (a second copy of the task, same objects) replays the candidates one
after another from the executing environment's state; the executing environment itself is never
restored, so the recorded demo is exactly what a replay from its initial state produces. On the
CPU, throughput comes from running attempts in parallel worker processes (one pair of envs
each). Batched candidates on a physx_cuda planning env (one scene per candidate) are not
available yet: that path needs a GPU to be tested on.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch

from ilad_bench.demos.hand_model import HandModel, wrist_to_float_qpos
from ilad_bench.errors import IladBenchError

CONTROL_MODE = "pd_joint_delta_pos"


def env_id_for(category: str) -> str:
    """The registered relocate env id of a category."""
    import ilad_bench.tasks  # noqa: F401  (registers the envs)
    from ilad_bench.tasks.relocate import CATEGORY_ENV_IDS

    if category not in CATEGORY_ENV_IDS:
        from ilad_bench.errors import unknown_choice

        raise unknown_choice("category", category, list(CATEGORY_ENV_IDS))
    return CATEGORY_ENV_IDS[category]


def task_env_kwargs(object_ids: list[str], split: str, backend: str = "physx_cpu", num_envs: int = 1) -> dict[str, Any]:
    """gym.make kwargs of the task as demos record it (also what a replay uses)."""
    return dict(
        obs_mode="state",
        control_mode=CONTROL_MODE,
        sim_backend=backend,
        num_envs=num_envs,
        split=split,
        object_ids=list(object_ids),
        reward_mode="dense",
    )


def make_task_env(category: str, object_ids: list[str], split: str, backend: str = "physx_cpu", num_envs: int = 1, **extra: Any):
    """The relocate task's gym env (ManiSkill), with the TimeLimit of the registration."""
    import gymnasium as gym

    kw = task_env_kwargs(object_ids, split, backend, num_envs)
    kw.update(extra)
    return gym.make(env_id_for(category), **kw)


def _to_env_tensor(x: Any, device: torch.device) -> Any:
    if isinstance(x, dict):
        return {k: _to_env_tensor(v, device) for k, v in x.items()}
    return torch.as_tensor(x, device=device)


class CPURolloutSim:
    """Candidates one after another in a planning copy of the task (physx_cpu)."""

    def __init__(self, env) -> None:
        self.env = env.unwrapped
        self.seconds = 0.0

    def rollout(self, state: dict, actions: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """See `ilad_bench.demos.cem.RolloutSim`."""
        t0 = time.perf_counter()
        u = self.env
        kps, objs = [], []
        acts = torch.as_tensor(actions, dtype=torch.float32)
        for seq in acts:
            u.set_state_dict(state)
            for a in seq:
                u._step_action(a[None])
            kps.append(u.agent.keypoint_positions()[0])
            objs.append(u.object_position()[0])
        self.seconds += time.perf_counter() - t0
        return torch.stack(kps).cpu().float(), torch.stack(objs).cpu().float()


def _euler_alternative(q22: torch.Tensor) -> torch.Tensor:
    """The other Euler triple for the same rotation, (a+pi, pi-b, c+pi) wrapped to (-pi, pi]."""
    out = q22.clone()
    wrap = lambda x: torch.remainder(x + torch.pi, 2 * torch.pi) - torch.pi  # noqa: E731
    out[..., 3] = wrap(q22[..., 3] + torch.pi)
    out[..., 4] = wrap(torch.pi - q22[..., 4])
    out[..., 5] = wrap(q22[..., 5] + torch.pi)
    return out


def place_grasps(hand: HandModel, env, wrist_pos: np.ndarray, wrist_rot: np.ndarray, qpos: np.ndarray, table_margin: float = 0.003) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Object-frame grasps -> world, for the env's current object pose. Returns (22-D qpos
    relative to the agent root (N, 22), world keypoints (N, 17, 3), feasible (N,) bool: every
    hand surface sample above the table and the base within its joint limits)."""
    from mani_skill.utils.geometry.rotation_conversions import quaternion_to_matrix

    from ilad_bench.tasks.agents import floating_allegro as fa

    u = env.unwrapped
    pose = u.obj.pose.raw_pose[0].cpu().float()
    r_obj = quaternion_to_matrix(pose[3:7])
    root = u.agent.robot.pose.raw_pose[0].cpu().float()
    if not torch.allclose(root[3:7], torch.tensor([1.0, 0, 0, 0]), atol=1e-5):
        raise IladBenchError("the hand's root pose is rotated; place_grasps assumes an axis-aligned root")
    wp = torch.as_tensor(wrist_pos) @ r_obj.T + pose[:3]
    wr = r_obj @ torch.as_tensor(wrist_rot)
    q = torch.as_tensor(qpos)
    with torch.no_grad():
        tf = hand.link_transforms(wp, wr, q)
        above = hand.surface_points(tf)[..., 2].amin(-1) > table_margin
        kp = hand.keypoints(tf)
    q22 = wrist_to_float_qpos(wp - root[:3], wr, q)
    alt = _euler_alternative(q22)
    use_alt = alt[:, 3:6].norm(dim=-1) < q22[:, 3:6].norm(dim=-1)
    q22 = torch.where(use_alt[:, None], alt, q22)
    within = (q22[:, :3].abs() < fa.BASE_TRANSLATION_LIMIT).all(-1)
    return q22, kp, above & within


def rest_index_of(env, asset) -> int:
    """Which of the object's resting poses (`tasks.resting`) the episode started in: the one
    whose up axis in the object frame matches (a yaw about the vertical does not change it)."""
    from mani_skill.utils.geometry.rotation_conversions import quaternion_to_matrix

    from ilad_bench.tasks.resting import resting_poses

    q = env.unwrapped.obj.pose.raw_pose[0, 3:7].cpu().float()
    up_now = quaternion_to_matrix(q)[2, :]
    rest = torch.as_tensor(resting_poses(asset)[:, 3:7], dtype=torch.float32)
    ups = quaternion_to_matrix(rest)[:, 2, :]
    return int(torch.argmax(ups @ up_now))
