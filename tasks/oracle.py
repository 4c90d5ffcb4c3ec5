"""The scripted oracle of the relocate task: a closed-loop approach, close, lift and carry from
privileged observations, no learning. It is the task's ceiling in the tables (method plugin
`scripted`), the guard of every physics or control change (`ilad-bench bench control`, the
oracle test), and the judge of demo end states (`demos info`'s liftability).

It acts on the observation alone, so the harness evaluates it like any method: `obs["state"]`
(hand joints, palm pose, object pose, goal; layout `relocate.STATE_LAYOUT`) and, as its
privileged part, `obs["object_pointcloud"]` of obs mode "state", the object's exact surface
samples at its current pose (from which it reads the object's box and long axis). A camera
cloud (obs mode "pointcloud") is partial and noisy: the oracle refuses it only by doing worse.

Per environment, phases advance on measured conditions with step caps:
  approach  palm to a pre-grasp `retreat` m back along the palm normal, fingers open;
  descend   palm to the grasp pose (the object's centre `forward` m ahead of the palm along the
            fingers, `depth` m below it across the palm);
  close     fingers to `CLOSED_FINGERS` (past the contact, so the drives press), palm held
            (`close_steps`; `top_close_steps` for top grasps);
  lift      palm `lift` m up;
  carry     every step the base moves by goal - object (closed loop), fingers held closed;
            lift and carry move the palm at most `carry_speed` m per step.
The grasp ("top" across a flat lying object's long axis, "side" around anything thicker, upright
or lying: measured per category, `tests/test_oracle.py`) is planned
once per episode, from the first observation. A new episode is recognised by the hand's
reset configuration (base joints exactly at zero, no joint velocity), or by `reset()`.

`RelocateOracle(start="close")` skips the approach: it closes the hand where it is, then lifts
and carries (liftability of a demonstration's end state).
"""

from __future__ import annotations

import dataclasses

import torch

from mani_skill.utils.geometry.rotation_conversions import euler_angles_to_matrix, quaternion_apply, quaternion_invert

from ilad_bench.errors import IladBenchError, unknown_choice
from ilad_bench.tasks.agents import floating_allegro as fa
from ilad_bench.tasks.relocate import HAND_ROOT_POSITION, state_slices
from ilad_bench.tasks.scripted import _PALM_FROM_BASE, CLOSED_FINGERS

PHASES = ("approach", "descend", "close", "lift", "carry")
_APPROACH, _DESCEND, _CLOSE, _LIFT, _CARRY = range(len(PHASES))


@dataclasses.dataclass
class OracleConfig:
    """Geometry and schedule of the scripted oracle (defaults measured on the training objects)."""

    retreat: float = 0.10
    """Pre-grasp distance (m) of the palm from its grasp pose, against the palm normal."""
    forward: float = 0.075
    """Object centre ahead of the palm centre along the fingers (m), top grasps."""
    side_forward: float = 0.06
    """The same for side grasps (measured: 0.06 lifts more mugs, cans and cameras than 0.075)."""
    flat_thickness: float = 0.04
    """"auto" grasps a lying object from the side unless its thinnest extent is below this (m):
    a top grasp lifts flat objects (remotes) but not thick ones (cans, mugs, cameras, fat bottles)."""
    depth: float = 0.03
    """Gap (m) between the object's surface and the palm centre along the palm normal."""
    lift: float = 0.08
    """Height (m) of the lift before the carry starts."""
    reach_tolerance: float = 0.015
    """Palm distance (m) to a waypoint at which approach/descend end."""
    approach_steps: int = 30
    """Most control steps of the approach."""
    descend_steps: int = 20
    """Most control steps of the descent."""
    close_steps: int = 12
    """Control steps of closing the fingers (lead-limited and filtered targets take about 0.5 s);
    side grasps, and `start="close"` (liftability, the demos' grasp test), whose grasp is not planned."""
    top_close_steps: int = 4
    """The same for top grasps (flat lying objects: remotes): the lift starts while the fingers
    still close. A long squeeze on the table pushes a thin remote out of the pinch before the
    lift. Measured (session 37, no noise), 12 / 8 / 6 / 4 steps: training remotes (seeds 0-159)
    0.49 / 0.59 / 0.66 / 0.69 success (seeds 0-319: 6 0.65, 4 0.71); unseen remotes (100
    episodes) 0.50 / 0.60 / 0.72 / 0.62. Side grasps keep 12 (8 steps, 80 episodes: mug 0.93 ->
    0.85, bottle 0.74 -> 0.73). Shorter than `close_ramp`, the ramp stops halfway and the targets
    go to the closed pose as the lift starts (the v2 finger controller's lead cap paces them)."""
    close_ramp: int = 8
    """Steps over which the finger targets move linearly from open to closed (0: at once). A
    target that jumps to the closed pose slams the fingers shut and knocks lying objects away
    (bottles: 0.3 success against 0.7 with the ramp, interface v2); the v1 deltas ramp by
    construction (0.2 rad per step)."""
    squeeze_margin: float = 0.0
    """Finger targets lie at most this far (rad) beyond the fingers' positions (0: no cap). A
    target far past the contact squeezes lying objects out of the grasp (the PD drives are
    implicit springs; measured on bottles, v2: 0.35 success with targets at the closed pose,
    against 0.75 with a cap of 0.2, what one v1 delta step at action +1 adds). Interface v2's
    finger controller applies the same cap itself (`FINGER_MAX_LEAD`), so the default is off."""
    lift_steps: int = 10
    """Most control steps of the lift (it ends early once the object is `lift` / 2 up)."""
    carry_speed: float = 0.01
    """Largest palm translation (m) per control step in the lift and the carry (0: no cap but the
    interface's own, 2 cm per axis, up to 0.7 m/s at 20 Hz). A held object slips out of a hand
    that moves off at full speed: measured (session 22, 20 train episodes, no noise) 0 / 0.0075 /
    0.01 / 0.015: bottle 0.65 / 0.80 / 0.85 / 0.70, mug 0.70 / 0.70 / 0.90 / 0.85, can 0.70 /
    0.85 / 0.80 / 0.80, remote 0.50 / 0.70 / 0.55 / 0.55, camera 1.00 at 0 and 0.01."""
    mode: str = "auto"
    """"top", "side", or "auto" (top for flat lying objects, side for the rest; see flat_thickness)."""

    def __post_init__(self) -> None:
        if not self.carry_speed >= 0:
            raise IladBenchError(f"oracle carry_speed={self.carry_speed}: give a speed >= 0 (m per step; 0: no cap)")
        if self.mode not in ("auto", "top", "side"):
            raise unknown_choice("oracle mode", self.mode, ("auto", "top", "side"))
        for name in ("approach_steps", "descend_steps", "close_steps", "top_close_steps", "close_ramp", "lift_steps"):
            if int(getattr(self, name)) < 0:
                raise IladBenchError(f"oracle {name}={getattr(self, name)}: give a count >= 0")


def object_box(points: torch.Tensor, com: torch.Tensor, quat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Extents (B, 3) of the object's box in its own frame and its centre-of-mass height above
    its lowest point (B,), from world surface samples (B, N, 3), centre (B, 3), orientation (B, 4)."""
    inv = quaternion_invert(quat)[:, None, :].expand(-1, points.shape[1], -1)
    local = quaternion_apply(inv, points - com[:, None, :])
    extents = local.amax(1) - local.amin(1)
    height = com[:, 2] - points[..., 2].amin(1)
    return extents, height


class RelocateOracle:
    """Batched scripted oracle (see the module docstring); `act(obs)` -> (B, 22) actions of
    `control_mode`, in [-1, 1]."""

    def __init__(self, cfg: OracleConfig | None = None, control_mode: str = fa.CONTROL_MODE, start: str = "approach") -> None:
        if control_mode not in fa.CONTROL_MODES:
            raise unknown_choice("control mode", control_mode, fa.CONTROL_MODES)
        if start not in ("approach", "close"):
            raise unknown_choice("oracle start", start, ("approach", "close"))
        self.cfg = cfg or OracleConfig()
        self.control_mode = control_mode
        self.start = start
        self.sl = state_slices()
        self.closed = torch.tensor([CLOSED_FINGERS.get(n, 0.0) for n in fa.FINGER_JOINT_NAMES])
        lim = torch.as_tensor(fa.joint_limits())
        self.open = torch.clamp(torch.zeros(16), lim[6:, 0], lim[6:, 1])
        self.root = torch.tensor(HAND_ROOT_POSITION)
        self.plan: dict[str, torch.Tensor] | None = None

    def reset(self) -> None:
        """Forget every episode (the next `act` plans anew for all environments)."""
        self.plan = None

    # ------------------------------------------------------------------------------------------
    def _part(self, state: torch.Tensor, name: str) -> torch.Tensor:
        return state[:, self.sl[name]]

    def _new_episodes(self, state: torch.Tensor) -> torch.Tensor:
        """(B,) bool: the hand is in its reset configuration (base exactly at zero, at rest)."""
        q, v = self._part(state, "hand_qpos"), self._part(state, "hand_qvel")
        return (q[:, :6] == 0).all(1) & (v == 0).all(1)

    def _make_plan(self, state: torch.Tensor, points: torch.Tensor) -> dict[str, torch.Tensor]:
        """Per env: base rotation (Euler XYZ), the base joint targets of the pre-grasp and grasp."""
        cfg = self.cfg
        obj = self._part(state, "object_pose")
        com, quat = obj[:, :3], obj[:, 3:7]
        b = com.shape[0]
        ext, height = object_box(points, com, quat)
        long_local = torch.nn.functional.one_hot(ext.argmax(1), 3).float()
        axis = quaternion_apply(quat, long_local)
        upright = axis[:, 2].abs() > 0.7
        side = (upright | (ext.min(1).values >= cfg.flat_thickness)) if cfg.mode == "auto" else torch.full((b,), cfg.mode == "side")
        # top: yaw so that the fingers (+x) cross the object's long axis; side: palm facing +y
        yaw = torch.atan2(axis[:, 1], axis[:, 0]) + torch.pi / 2
        yaw = torch.remainder(yaw + torch.pi / 2, torch.pi) - torch.pi / 2
        euler = torch.zeros(b, 3)
        euler[:, 2] = torch.where(side, torch.zeros_like(yaw), yaw)
        euler[:, 0] = torch.where(side, torch.full_like(yaw, torch.pi / 2), torch.zeros_like(yaw))
        rot = euler_angles_to_matrix(euler, "XYZ")
        radius = torch.where(side, ext[:, :2].min(1).values / 2, height)
        forward = torch.where(side, torch.full((b,), cfg.side_forward), torch.full((b,), cfg.forward))
        local = torch.stack([forward, torch.zeros(b), -(radius + cfg.depth)], 1)
        palm = com - torch.einsum("bij,bj->bi", rot, local)
        normal = torch.einsum("bij,j->bi", rot, torch.tensor([0.0, 0.0, -1.0]))
        palm_off = torch.einsum("bij,j->bi", rot, torch.tensor(_PALM_FROM_BASE))
        grasp = palm - self.root - palm_off
        close_steps = torch.where(side, torch.full((b,), cfg.close_steps), torch.full((b,), cfg.top_close_steps))
        return dict(euler=euler, grasp=grasp, pre=grasp - cfg.retreat * normal, rest_z=com[:, 2].clone(),
                    fingers0=self.open.expand(b, -1).clone(), close_steps=close_steps,
                    phase=torch.full((b,), _APPROACH, dtype=torch.long), t=torch.zeros(b, dtype=torch.long))

    def _hold_plan(self, state: torch.Tensor) -> dict[str, torch.Tensor]:
        """Per env: hold the base where it is and start at the close phase."""
        q = self._part(state, "hand_qpos")
        b = q.shape[0]
        obj = self._part(state, "object_pose")
        return dict(euler=q[:, 3:6].clone(), grasp=q[:, :3].clone(), pre=q[:, :3].clone(), rest_z=obj[:, 2].clone(),
                    fingers0=q[:, 6:].clone(),  # the ramp starts from the fingers' pose, not the open hand
                    close_steps=torch.full((b,), self.cfg.close_steps),
                    phase=torch.full((b,), _CLOSE, dtype=torch.long), t=torch.zeros(b, dtype=torch.long))

    def _refresh(self, state: torch.Tensor, points: torch.Tensor) -> None:
        """Plan for the environments that started a new episode (all of them at first)."""
        fresh = self._make_plan(state, points) if self.start == "approach" else self._hold_plan(state)
        if self.plan is None or self.plan["phase"].shape[0] != state.shape[0]:
            self.plan = fresh
            return
        new = self._new_episodes(state)
        if bool(new.any()):
            for k, v in fresh.items():
                self.plan[k] = torch.where(new.reshape(-1, *([1] * (v.dim() - 1))), v, self.plan[k])

    @torch.no_grad()
    def targets(self, obs: dict) -> torch.Tensor:
        """(B, 22) joint targets of this step (advances each environment's phase)."""
        state = torch.as_tensor(obs["state"]).float().cpu()
        if "object_pointcloud" not in obs:
            raise IladBenchError("the scripted oracle needs obs['object_pointcloud'] (the suite's 'state' obs mode provides it)")
        points = torch.as_tensor(obs["object_pointcloud"]).float().cpu()
        self._refresh(state, points)
        p, cfg = self.plan, self.cfg
        q = self._part(state, "hand_qpos")
        obj = self._part(state, "object_pose")[:, :3]
        goal = self._part(state, "goal_pos")
        base_t = q[:, :3]
        phase, t = p["phase"], p["t"]
        # phase transitions on measured conditions, each phase capped in steps
        near_pre = (base_t - p["pre"]).norm(dim=1) < cfg.reach_tolerance
        near_grasp = (base_t - p["grasp"]).norm(dim=1) < cfg.reach_tolerance
        up = obj[:, 2] - p["rest_z"] > cfg.lift / 2
        advance = torch.stack([
            near_pre | (t >= cfg.approach_steps),
            near_grasp | (t >= cfg.descend_steps),
            t >= p["close_steps"],
            up | (t >= cfg.lift_steps),
            torch.zeros_like(near_pre),
        ], 1).gather(1, phase[:, None]).squeeze(1)
        phase = torch.where(advance, phase + 1, phase).clamp(max=_CARRY)
        t = torch.where(advance, torch.zeros_like(t), t + 1)
        p["phase"], p["t"] = phase, t
        lifted = p["grasp"] + torch.tensor([0.0, 0.0, cfg.lift])
        base = torch.where((phase == _APPROACH)[:, None], p["pre"], p["grasp"])
        base = torch.where((phase == _LIFT)[:, None], lifted, base)
        base = torch.where((phase == _CARRY)[:, None], base_t + (goal - obj), base)
        if cfg.carry_speed > 0:  # lift and carry at most `carry_speed` m per step
            step = base - base_t
            norm = step.norm(dim=1, keepdim=True).clamp(min=1e-9)
            capped = base_t + step * (norm.clamp(max=cfg.carry_speed) / norm)
            base = torch.where((phase >= _LIFT)[:, None], capped, base)
        # closing: finger targets ramp from open to closed over `close_ramp` steps, then stay closed
        frac = torch.where(phase > _CLOSE, torch.ones(len(t)), ((t + 1).float() / max(cfg.close_ramp, 1)).clamp(max=1.0))
        frac = torch.where(phase < _CLOSE, torch.zeros(len(t)), frac)
        fingers = p["fingers0"] + frac[:, None] * (self.closed - p["fingers0"])
        if cfg.squeeze_margin > 0:  # press: a target at most `squeeze_margin` rad beyond where each finger is
            fingers = torch.minimum(fingers, q[:, 6:] + cfg.squeeze_margin)
        return torch.cat([base, p["euler"], fingers], 1)

    def act(self, obs: dict, deterministic: bool = True) -> torch.Tensor:
        """The next (B, 22) normalized action (the oracle is deterministic either way)."""
        target = self.targets(obs)
        q = self._part(torch.as_tensor(obs["state"]).float().cpu(), "hand_qpos")
        return fa.joint_targets_to_action(target, q, self.control_mode)

    @property
    def phase_names(self) -> list[str]:
        """Each environment's current phase."""
        return [] if self.plan is None else [PHASES[int(i)] for i in self.plan["phase"]]
