"""A scripted grasp-and-lift for the relocate task: open hand at a pre-grasp pose, approach,
close, lift (and optionally carry to the goal). It exists for the physics sanity tests,
`ilad-bench tasks render` and the benchmark; it is not a baseline method.

Two grasps: "top" (palm down, fingers across a lying object's long axis, the object under the
middle phalanges) and "side" (palm facing +y, fingers wrapping around an upright object).
`ScriptedGrasp(env).act()` returns normalized actions (B, 22) of the env's control mode that
drive the joints towards per-phase targets; call it once per control step. (Open loop; the
closed-loop oracle that carries to the goal is `ilad_bench.tasks.oracle`.)
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from mani_skill.utils.geometry.rotation_conversions import euler_angles_to_matrix, quaternion_apply

from ilad_bench.tasks.agents import floating_allegro as fa

#: Palm centre relative to the base joints' origin at zero base rotation (chain frame).
_PALM_FROM_BASE = (-0.035, 0.0, -0.03)
#: Closed-hand finger targets by joint name (rad): flexion joints at their upper limits (1.6 rad),
#: thumb curled to oppose the fingers. They lie past the contact on purpose: the joint PDs then
#: press with up to their force limit. The earlier targets (1.2/1.0/0.8, thumb 0.8/0.6/0.6) were
#: reached without squeezing and let a 0.5 kg can slip (docs/tasks.md, "Grasp strength").
CLOSED_FINGERS: dict[str, float] = {
    **{f"joint_{b}.0": 0.0 for b in (0, 4, 8)},
    **{f"joint_{b + k}.0": 1.6 for b in (0, 4, 8) for k in (1, 2, 3)},
    "joint_12.0": 1.396, "joint_13.0": 1.1, "joint_14.0": 1.4, "joint_15.0": 1.4,
}
#: The closed targets before the 0.5 kg work (reached without squeezing), kept for the benchmark.
PREVIOUS_CLOSED_FINGERS: dict[str, float] = {
    **{f"joint_{b}.0": 0.0 for b in (0, 4, 8)},
    **{f"joint_{b + 1}.0": 1.2 for b in (0, 4, 8)},
    **{f"joint_{b + 2}.0": 1.0 for b in (0, 4, 8)},
    **{f"joint_{b + 3}.0": 0.8 for b in (0, 4, 8)},
    "joint_12.0": 1.396, "joint_13.0": 0.8, "joint_14.0": 0.6, "joint_15.0": 0.6,
}


@dataclasses.dataclass
class ScriptedGrasp:
    """Phase schedule (control steps) and geometry of the scripted grasp."""

    env: object
    mode: str = "auto"
    """"top", "side", or "auto" (side for upright objects, top for lying ones)."""
    approach_steps: int = 25
    descend_steps: int = 15
    close_steps: int = 15
    lift_steps: int = 20
    carry: bool = False
    """After lifting, move the object's centre towards the goal."""
    retreat: float = 0.1
    """Pre-grasp distance (m) of the palm from its grasp pose, against the palm normal."""
    forward: float = 0.075
    """Object centre ahead of the palm centre along the fingers (m)."""
    depth: float = 0.03
    """Gap (m) between the object's surface and the palm centre along the palm normal."""
    lift: float = 0.2
    squeeze: float = 1.0
    """Gain on the finger errors once closing (1: plain tracking; the closed targets already
    lie past the contact, see `CLOSED_FINGERS`)."""
    closed_fingers: dict[str, float] | None = None
    """Override of `CLOSED_FINGERS` (by joint name), e.g. for the benchmark's comparison rows."""
    step: int = 0

    def __post_init__(self) -> None:
        u = self.env.unwrapped if hasattr(self.env, "unwrapped") else self.env
        self.u = u
        dev = u.device
        names = list(fa.JOINT_NAMES)
        closed = CLOSED_FINGERS if self.closed_fingers is None else self.closed_fingers
        self.closed = torch.tensor([closed.get(n, 0.0) for n in names[6:]], device=dev)
        self.open = u.initial_hand_qpos()[0, 6:].to(dev)
        self.delta = torch.as_tensor(fa.delta_scale(), dtype=torch.float32, device=dev)
        self.root = u.agent.robot.pose.p[0].to(dev)
        self.plan = None

    def reset(self) -> None:
        """Start a new grasp (call after env.reset)."""
        self.step = 0
        self.plan = None

    def _make_plan(self) -> dict[str, torch.Tensor]:
        """Hand rotation and palm waypoints from the object's current pose."""
        u = self.u
        dev = u.device
        obj = u.object_position().clone()
        ext = torch.as_tensor(np.stack([np.asarray(a.extents, dtype=np.float32) for a in u.assets]), device=dev)[u.asset_idx]
        long_local = torch.nn.functional.one_hot(ext.argmax(1), 3).float()
        axis = quaternion_apply(u.obj.pose.q, long_local)
        upright = axis[:, 2].abs() > 0.7
        b = obj.shape[0]
        euler = torch.zeros(b, 3, device=dev)
        side = upright if self.mode == "auto" else torch.full((b,), self.mode == "side", device=dev)
        # top: yaw so that the fingers (+x) cross the object's long axis
        yaw = torch.atan2(axis[:, 1], axis[:, 0]) + torch.pi / 2
        yaw = torch.remainder(yaw + torch.pi / 2, torch.pi) - torch.pi / 2
        euler[:, 2] = torch.where(side, torch.zeros_like(yaw), yaw)
        euler[:, 0] = torch.where(side, torch.full_like(yaw, torch.pi / 2), torch.zeros_like(yaw))
        rot = euler_angles_to_matrix(euler, "XYZ")
        # radius of the object across the palm normal: half its smallest extent
        radius = torch.where(side, ext[:, :2].min(1).values / 2, u.rest_com_height)
        local = torch.stack([torch.full((b,), self.forward, device=dev), torch.zeros(b, device=dev), -(radius + self.depth)], 1)
        palm = obj - torch.einsum("bij,bj->bi", rot, local)
        normal = torch.einsum("bij,j->bi", rot, torch.tensor([0.0, 0.0, -1.0], device=dev))
        pre = palm - self.retreat * normal
        palm_off = torch.einsum("bij,j->bi", rot, torch.tensor(_PALM_FROM_BASE, device=dev))
        return dict(obj=obj, euler=euler, palm=palm, pre=pre, palm_off=palm_off)

    def act(self) -> torch.Tensor:
        """The next (B, 22) normalized action."""
        u = self.u
        qpos = u.agent.robot.get_qpos()
        b = qpos.shape[0]
        if self.plan is None:
            self.plan = self._make_plan()
        p = self.plan
        t = self.step
        a1 = self.approach_steps
        a2 = a1 + self.descend_steps
        a3 = a2 + self.close_steps
        fingers = self.open.expand(b, -1)
        palm = p["pre"] if t < a1 else p["palm"].clone()
        if t >= a2:
            fingers = self.closed.expand(b, -1)
        if t >= a3:
            palm = palm + torch.tensor([0.0, 0.0, self.lift], device=u.device)
            if self.carry:
                palm = p["palm"] + (u.goal_pos - p["obj"])
        target = torch.cat([palm - self.root - p["palm_off"], p["euler"], fingers], dim=1)
        self.step += 1
        if u.agent.control_mode != fa.LEGACY_CONTROL_MODE:  # v2: the finger lead limit bounds the squeeze
            return fa.joint_targets_to_action(target, qpos, u.agent.control_mode)
        gain = torch.ones(fa.NUM_DOF, device=u.device)
        if t >= a2:
            gain[6:] = self.squeeze  # saturate the finger drives near the closed targets: squeeze
        return torch.clamp(gain * (target - qpos) / self.delta, -1.0, 1.0)

    @property
    def total_steps(self) -> int:
        """Steps until the end of the lift phase."""
        return self.approach_steps + self.descend_steps + self.close_steps + self.lift_steps
