"""A scripted top-down grasp-and-lift for the relocate task: open hand above the object,
descend, close, lift (and optionally carry to the goal). It exists for the physics sanity tests,
`ilad-bench tasks render` and the benchmark; it is not a baseline method.

`ScriptedGrasp(env).act()` returns normalized `pd_joint_delta_pos` actions (B, 22) that drive
the joints towards per-phase targets; call it once per control step.
"""

from __future__ import annotations

import dataclasses

import torch

from ilad_bench.tasks.agents import floating_allegro as fa

#: Palm centre relative to the base joints' origin at zero base rotation (see HAND_ROOT_POSITION).
_PALM_FROM_BASE = torch.tensor([-0.035, 0.0, -0.03])
#: Closed-hand finger targets by joint name (rad): fingers flexed, thumb opposed.
CLOSED_FINGERS: dict[str, float] = {
    **{f"joint_{b}.0": 0.0 for b in (0, 4, 8)},
    **{f"joint_{b + 1}.0": 1.2 for b in (0, 4, 8)},
    **{f"joint_{b + 2}.0": 1.0 for b in (0, 4, 8)},
    **{f"joint_{b + 3}.0": 0.8 for b in (0, 4, 8)},
    "joint_12.0": 1.35, "joint_13.0": 0.6, "joint_14.0": 0.9, "joint_15.0": 0.9,
}


@dataclasses.dataclass
class ScriptedGrasp:
    """Phase schedule (control steps) and geometry of the scripted grasp."""

    env: object
    approach_steps: int = 20
    descend_steps: int = 15
    close_steps: int = 15
    lift_steps: int = 20
    carry: bool = False
    """After lifting, move the object's centre towards the goal."""
    hover: float = 0.12
    """Height (m) of the palm centre above the object's centre of mass while approaching."""
    grasp_height: float = 0.0
    """Palm centre height above the object's top... relative offset added to the object's
    centre-of-mass height when grasping (0 = palm at COM height + the object's half-height)."""
    x_offset: float = -0.01
    """Palm centre offset along x from the object's centre of mass (fingers point +x)."""
    lift: float = 0.2
    step: int = 0

    def __post_init__(self) -> None:
        u = self.env.unwrapped if hasattr(self.env, "unwrapped") else self.env
        self.u = u
        dev = u.device
        names = list(fa.JOINT_NAMES)
        self.closed = torch.tensor([CLOSED_FINGERS.get(n, 0.0) for n in names[6:]], device=dev)
        self.open = u.initial_hand_qpos()[0, 6:].to(dev)
        self.delta = torch.tensor([fa.DELTA_TRANSLATION] * 3 + [fa.DELTA_ROTATION] * 3 + [fa.DELTA_FINGER] * 16, device=dev)
        self.root = torch.tensor(u.agent.robot.pose.p[0].tolist(), device=dev)
        self.palm_from_base = _PALM_FROM_BASE.to(dev)
        self.target_obj = None

    def reset(self) -> None:
        """Start a new grasp (call after env.reset)."""
        self.step = 0
        self.target_obj = None

    def _grasp_yaw(self) -> torch.Tensor:
        """(B,) hand yaw that puts the fingers across the object's longest axis when that axis
        lies flat (else 0)."""
        import numpy as np
        from mani_skill.utils.geometry.rotation_conversions import quaternion_apply

        u = self.u
        ext = torch.as_tensor(np.stack([np.asarray(a.extents, dtype=np.float32) for a in u.assets]), device=u.device)
        axis_local = torch.nn.functional.one_hot(ext.argmax(1), 3).float()[u.asset_idx]
        axis = quaternion_apply(u.obj.pose.q, axis_local)
        yaw = torch.atan2(axis[:, 1], axis[:, 0]) + torch.pi / 2
        yaw = torch.remainder(yaw + torch.pi / 2, torch.pi) - torch.pi / 2
        return torch.where(axis[:, 2].abs() < 0.7, yaw, torch.zeros_like(yaw))

    def act(self) -> torch.Tensor:
        """The next (B, 22) normalized action."""
        u = self.u
        qpos = u.agent.robot.get_qpos()
        b = qpos.shape[0]
        if self.target_obj is None:
            self.target_obj = u.object_position().clone()
            self.half_height = u.rest_com_height.clone()
            self.yaw = self._grasp_yaw()
        obj = self.target_obj
        t = self.step
        a1, a2, a3 = self.approach_steps, self.approach_steps + self.descend_steps, self.approach_steps + self.descend_steps + self.close_steps
        palm = obj.clone()
        palm[:, 0] += self.x_offset
        fingers = self.open.expand(b, -1)
        if t < a1:
            palm[:, 2] = obj[:, 2] + self.half_height + self.hover
        else:
            palm[:, 2] = obj[:, 2] + self.half_height + self.grasp_height + 0.015
            if t >= a2:
                fingers = self.closed.expand(b, -1)
            if t >= a3:
                palm[:, 2] += self.lift
                if self.carry:
                    palm = palm + (u.goal_pos - obj) * torch.tensor([1.0, 1.0, 0.0], device=u.device)
                    palm[:, 2] = u.goal_pos[:, 2] + self.half_height + 0.015
        yaw = self.yaw
        rot = torch.zeros(b, 3, device=u.device)
        rot[:, 2] = yaw
        c, s_ = torch.cos(yaw), torch.sin(yaw)
        off = self.palm_from_base
        palm_off = torch.stack([c * off[0] - s_ * off[1], s_ * off[0] + c * off[1], off[2].expand(b)], dim=1)
        palm = palm + torch.stack([c * self.x_offset, s_ * self.x_offset, torch.zeros(b, device=u.device)], 1) - torch.tensor([self.x_offset, 0, 0], device=u.device)
        target = torch.cat([palm - self.root - palm_off, rot, fingers], dim=1)
        self.step += 1
        return torch.clamp((target - qpos) / self.delta, -1.0, 1.0)

    @property
    def total_steps(self) -> int:
        """Steps until the end of the lift phase."""
        return self.approach_steps + self.descend_steps + self.close_steps + self.lift_steps
