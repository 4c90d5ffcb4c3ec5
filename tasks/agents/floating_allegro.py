"""The floating right Allegro hand: the Allegro URDF and meshes shipped in the mani-skill wheel,
mounted on a 6-DoF floating base (prismatic x, y, z then revolute x, y, z dummy joints, the way
the wheel's `floating_ability_hand` does it), 22 DoF in all, registered as the ManiSkill agent
`floating_allegro_hand_right`.

The floating description is generated (never copied into the repo) by `floating_allegro_urdf()`
into `ilad_bench.paths.cache_dir()/robots/`, with absolute paths to the wheel's meshes.

Frames. Between the dummy chain and the Allegro `base_link` sits a fixed rotation of +90 deg about
y, so that at zero base rotation the palm faces down (-z world) and the fingers point along +x
world: the hand's neutral pose is the top-down grasping pose, far from the Euler singularity.
A virtual link `palm_center` marks the middle of the palm surface (the "palm" of the paper's
reward and of the CEM cost); it sits 2 cm in front of the palm plate.

Joint order (qpos, qvel and action order are all the same, see `JOINT_NAMES`):
  0-2   root_x_axis_joint, root_y_axis_joint, root_z_axis_joint   base translation (m, world)
  3-5   root_x_rot_joint, root_y_rot_joint, root_z_rot_joint      base rotation, R = Rx Ry Rz (rad)
  6-21  the 16 finger joints in PhysX's breadth-first order:
        joint_0.0, 4.0, 8.0, 12.0 (index, middle, ring abduction; thumb rotation),
        joint_1.0, 5.0, 9.0, 13.0, joint_2.0, 6.0, 10.0, 14.0, joint_3.0, 7.0, 11.0, 15.0.
  Fingers: index = joints 0-3, middle = 4-7, ring = 8-11, thumb = 12-15.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import sapien
import torch

from ilad_bench import io, paths

#: Name of the registered ManiSkill agent.
AGENT_UID = "floating_allegro_hand_right"

#: The 6 dummy base joints, in chain (and qpos) order.
BASE_JOINT_NAMES: tuple[str, ...] = (
    "root_x_axis_joint",
    "root_y_axis_joint",
    "root_z_axis_joint",
    "root_x_rot_joint",
    "root_y_rot_joint",
    "root_z_rot_joint",
)
#: The 16 finger joints in the articulation's (breadth-first) qpos order.
FINGER_JOINT_NAMES: tuple[str, ...] = tuple(
    f"joint_{i}.0" for i in (0, 4, 8, 12, 1, 5, 9, 13, 2, 6, 10, 14, 3, 7, 11, 15)
)
#: All 22 active joints: qpos, qvel and action order.
JOINT_NAMES: tuple[str, ...] = BASE_JOINT_NAMES + FINGER_JOINT_NAMES
NUM_DOF = len(JOINT_NAMES)

#: Fingertip links, order: thumb, index, middle, ring.
FINGERTIP_LINK_NAMES: tuple[str, ...] = ("link_15.0_tip", "link_3.0_tip", "link_7.0_tip", "link_11.0_tip")
#: Virtual link at the centre of the palm surface.
PALM_LINK_NAME = "palm_center"
#: Hand keypoints for the CEM cost ||j_K^r - j^h||^2 (paper Sec. 3.2): the palm centre, then per
#: finger (thumb, index, middle, ring) the origins of its links 1-3 (the knuckle, middle and
#: distal joints; each link's origin lies on the joint that moves it) and its fingertip. 17 in all.
KEYPOINT_LINK_NAMES: tuple[str, ...] = (PALM_LINK_NAME,) + tuple(
    name
    for base in (12, 0, 4, 8)  # thumb, index, middle, ring
    for name in (f"link_{base + 1}.0", f"link_{base + 2}.0", f"link_{base + 3}.0", f"link_{base + 3}.0_tip")
)
#: Links whose collision shapes get the high-friction fingertip material (distal phalanges,
#: tips and the thumb's two outer links).
FRICTION_LINK_NAMES: tuple[str, ...] = tuple(f"link_{i}.0" for i in (2, 3, 6, 7, 10, 11, 14, 15)) + FINGERTIP_LINK_NAMES

#: Outer links of the thumb and of the other fingers: the only self-collision pairs kept.
THUMB_OUTER_LINK_NAMES: tuple[str, ...] = ("link_14.0", "link_15.0", "link_15.0_tip")
FINGER_OUTER_LINK_NAMES: tuple[str, ...] = tuple(
    n for b in (0, 4, 8) for n in (f"link_{b + 2}.0", f"link_{b + 3}.0", f"link_{b + 3}.0_tip")
)

#: Neutral rotation between the floating chain and the Allegro base_link: +90 deg about y
#: (palm down, fingers along +x).
NEUTRAL_RPY = (0.0, np.pi / 2, 0.0)
#: Palm centre in the Allegro base_link frame (palm plate surface is at x = 0.0117 m).
PALM_CENTER_XYZ = (0.03, 0.0, -0.035)
#: Limits of the floating joints (m for translation, rad for rotation), relative to the root pose.
BASE_TRANSLATION_LIMIT = 1.0
BASE_ROTATION_LIMIT = float(np.pi)

_GENERATOR_VERSION = 1


def wheel_allegro_urdf() -> Path:
    """Path of the fixed-base right Allegro URDF inside the installed mani-skill wheel."""
    from mani_skill import PACKAGE_ASSET_DIR

    return Path(PACKAGE_ASSET_DIR) / "robots" / "allegro" / "allegro_hand_right.urdf"


def _floating_urdf_text(src: Path) -> str:
    """The floating hand's URDF text, built from the wheel's fixed-base URDF at `src`."""
    tree = ET.parse(src)
    robot = tree.getroot()
    robot.set("name", "floating_allegro_hand_right")
    for mesh in robot.iter("mesh"):  # absolute mesh paths into the wheel
        mesh.set("filename", str((src.parent / mesh.get("filename")).resolve()))
    elements = list(robot)
    for e in elements:
        robot.remove(e)

    def link(name: str, massless: bool = True) -> ET.Element:
        el = ET.SubElement(robot, "link", name=name)
        if massless:  # tiny inertia keeps PhysX happy; gravity is off for the hand anyway
            inertial = ET.SubElement(el, "inertial")
            ET.SubElement(inertial, "mass", value="0.01")
            ET.SubElement(inertial, "inertia", ixx="1e-6", ixy="0", ixz="0", iyy="1e-6", iyz="0", izz="1e-6")
        return el

    def joint(name: str, kind: str, parent: str, child: str, axis: str | None = None,
              limit: float | None = None, rpy: str = "0 0 0", xyz: str = "0 0 0") -> None:
        el = ET.SubElement(robot, "joint", name=name, type=kind)
        ET.SubElement(el, "origin", rpy=rpy, xyz=xyz)
        ET.SubElement(el, "parent", link=parent)
        ET.SubElement(el, "child", link=child)
        if axis is not None:
            ET.SubElement(el, "axis", xyz=axis)
        if limit is not None:
            ET.SubElement(el, "limit", effort="1000", lower=str(-limit), upper=str(limit), velocity="10")

    chain = ["root"] + [f"root_link_{i}" for i in range(1, 7)]
    for name in chain:
        link(name)
    axes = ["1 0 0", "0 1 0", "0 0 1"] * 2
    for i, jname in enumerate(BASE_JOINT_NAMES):
        kind = "prismatic" if i < 3 else "revolute"
        lim = BASE_TRANSLATION_LIMIT if i < 3 else BASE_ROTATION_LIMIT
        joint(jname, kind, chain[i], chain[i + 1], axes[i], lim)
    joint("neutral_mount_joint", "fixed", chain[6], "base_link", rpy=" ".join(f"{v:.10f}" for v in NEUTRAL_RPY))
    for e in elements:
        robot.append(e)
    link(PALM_LINK_NAME, massless=False)
    joint("palm_center_joint", "fixed", "base_link", PALM_LINK_NAME, xyz=" ".join(str(v) for v in PALM_CENTER_XYZ))
    ET.indent(tree)
    return ET.tostring(robot, encoding="unicode") + "\n"


def floating_allegro_urdf() -> Path:
    """Build (once, cached) the floating right Allegro URDF and return its path.

    The file lives in `cache_dir()/robots/`, is named by the hash of the wheel's URDF and this
    generator's version, references the wheel's meshes by absolute path, and is written
    atomically, so concurrent callers are safe.
    """
    src = wheel_allegro_urdf()
    if not src.exists():
        from ilad_bench.errors import IladBenchError

        raise IladBenchError(f"the Allegro URDF is missing from the mani-skill wheel ({src}); reinstall mani-skill==3.0.1")
    key = io.hash_json({"src": io.sha256_file(src), "dir": str(src.parent.resolve()), "v": _GENERATOR_VERSION})[:16]
    out = paths.cache_dir() / "robots" / f"floating_allegro_hand_right-{key}.urdf"
    if not out.exists():
        io.atomic_write_text(out, _floating_urdf_text(src))
    return out


# ---------------------------------------------------------------------------------------------
# ManiSkill agent
# ---------------------------------------------------------------------------------------------

#: The control modes (ManiSkill's per-group controller dicts, as its multi-part agents have them).
#: `pd_base_delta_finger_pos` (default, interface v2): the 6 base joints move by bounded deltas
#: from their current values (2 cm / 0.1 rad per step at action +-1), the 16 fingers take
#: *absolute* joint targets, action -1..1 mapped over each joint's limits (middle + a x
#: half-range), as the authors' code and DexPoint drive them: a constant action holds a grasp, and
#: exploration noise moves a target about its mean instead of integrating into a drift.
#: `pd_joint_delta_pos` (interface v1, the first datasets and results): every joint by deltas;
#: kept so that old datasets replay and `ilad-bench bench control` can compare the two.
#: `pd_joint_pos`: absolute targets for all 22 joints (base targets relative to the root pose).
CONTROL_MODE = "pd_base_delta_finger_pos"
LEGACY_CONTROL_MODE = "pd_joint_delta_pos"
CONTROL_MODES: tuple[str, ...] = (CONTROL_MODE, LEGACY_CONTROL_MODE, "pd_joint_pos")
#: Interface version of each control mode (part of demo dataset keys and results' settings).
INTERFACE_VERSION: dict[str, int] = {LEGACY_CONTROL_MODE: 1, CONTROL_MODE: 2, "pd_joint_pos": 3}

#: Bounds of one normalized delta step (action +-1): base translation (m), base rotation (rad),
#: finger joints (rad, v1 only). At 20 Hz: 0.4 m/s, 2 rad/s, 4 rad/s.
DELTA_TRANSLATION = 0.02
DELTA_ROTATION = 0.1
DELTA_FINGER = 0.2

#: PD drive gains (stiffness, damping, force limit). The hand's links have gravity disabled
#: (a floating hand stands for an arm holding it). Base translation: a 0.5 kg object sags the
#: hand by m g / k = 0.5 mm. Fingers: the Allegro's effort limit (10 Nm).
BASE_TRANSLATION_GAINS = (1e4, 3e2, 500.0)
BASE_ROTATION_GAINS = (1e3, 3e1, 200.0)
#: Finger drives of interface v1: stiffer fingers (1e3) measured worse in the scripted grasp
#: (objects squeezed out), see docs/tasks.md. With damping 10 the (nearly massless) fingers follow
#: a new target within a few substeps (time constant damping / stiffness = 33 ms).
FINGER_GAINS_V1 = (3e2, 1e1, 10.0)
#: Finger drives of interface v2: the same gains. DexPoint's (200, 60) and damping 30 were
#: measured worse with the oracle (0.30-0.40 success on bottles, against 0.75: heavily damped
#: fingers approach a lead-limited target slowly); docs/tasks.md, "Control".
FINGER_GAINS = (3e2, 1e1, 10.0)
#: Interface v2 holds each finger's drive target within this distance (rad) of the finger's
#: position. Measured with the scripted oracle on bottles (same gains, targets ramped closed): a
#: target at the closed pose, up to 1.1 rad past the contact, squeezes lying objects out (0.35
#: success_at_end), one 0.2 rad past it holds them (0.75, as v1, whose delta step at action +1
#: is 0.2 rad). The force limit alone does not make the two equal.
FINGER_MAX_LEAD = 0.2
#: alpha of interface v2's command filter c_t = alpha c_{t-1} + (1 - alpha) target(a_t): per-step
#: exploration noise on the (mid-range) abduction and thumb-rotation targets is what breaks a
#: carry; measured (oracle, bottles, noise std 0 / 0.37): alpha 0 0.75 / 0.05, 0.5 0.70 / 0.00,
#: 0.75 0.60 / 0.30. Session 38: 0.9 holds more at std 0.37 on side grasps (40 episodes, bottle 0.33
#: -> 0.43, can 0.33 -> 0.53) and fails every remote (the oracle's 4-step top closing: 0.90 -> 0.00
#: without noise); not adopted, another value is another interface (docs/tasks.md, "Where the noise acts").
FINGER_SMOOTHING = 0.75


def delta_scale() -> np.ndarray:
    """(22,) joint change at action +1 of the v1 delta interface (base, then fingers)."""
    return np.array([DELTA_TRANSLATION] * 3 + [DELTA_ROTATION] * 3 + [DELTA_FINGER] * len(FINGER_JOINT_NAMES))


def _xml_joint_limits() -> dict[str, tuple[float, float]]:
    """Finger joint limits read from the wheel's Allegro URDF (what PhysX loads)."""
    tree = ET.parse(wheel_allegro_urdf())
    out = {}
    for j in tree.getroot().iter("joint"):
        lim = j.find("limit")
        if lim is not None and j.get("type") == "revolute":
            out[j.get("name")] = (float(lim.get("lower")), float(lim.get("upper")))
    return out


@functools.lru_cache(maxsize=1)
def _joint_limits() -> np.ndarray:
    xml = _xml_joint_limits()
    base = [(-BASE_TRANSLATION_LIMIT, BASE_TRANSLATION_LIMIT)] * 3 + [(-BASE_ROTATION_LIMIT, BASE_ROTATION_LIMIT)] * 3
    return np.array(base + [xml[n] for n in FINGER_JOINT_NAMES], dtype=np.float32)


def joint_limits() -> np.ndarray:
    """(22, 2) float32 [lower, upper] of every joint in `JOINT_NAMES` order (base: the floating
    chain's limits; fingers: the Allegro URDF's), the same as the articulation's qlimits."""
    return _joint_limits().copy()


def interface_key(control_mode: str = CONTROL_MODE) -> dict:
    """What identifies a control interface in dataset keys and run configs: the mode, its
    version and the finger drive settings (gains, lead, filter)."""
    return {"control_mode": control_mode, "version": INTERFACE_VERSION[control_mode],
            "finger": [*FINGER_GAINS, FINGER_MAX_LEAD, FINGER_SMOOTHING]}


def joint_targets_to_action(target: torch.Tensor, qpos: torch.Tensor, control_mode: str = CONTROL_MODE) -> torch.Tensor:
    """The normalized action (B, 22) in [-1, 1] of `control_mode` that drives the joints from
    `qpos` towards `target` (both (B, 22)): the inverse of the controllers' mapping, clipped
    (a delta joint further than one step away moves one full step)."""
    if control_mode not in CONTROL_MODES:
        from ilad_bench.errors import unknown_choice

        raise unknown_choice("control mode", control_mode, CONTROL_MODES)
    dev = qpos.device
    scale = torch.as_tensor(delta_scale(), dtype=torch.float32, device=dev)
    lim = torch.as_tensor(joint_limits(), device=dev)
    mid, half = (lim[:, 0] + lim[:, 1]) / 2, (lim[:, 1] - lim[:, 0]) / 2
    delta = (target - qpos) / scale
    absolute = (target - mid) / half
    if control_mode == LEGACY_CONTROL_MODE:
        a = delta
    elif control_mode == CONTROL_MODE:
        a = torch.cat([delta[:, :6], absolute[:, 6:]], dim=1)
    else:
        a = absolute
    return a.clamp(-1.0, 1.0)


#: High-friction fingertip material (static, dynamic, restitution), as the wheel's Allegro agent.
FINGERTIP_FRICTION = (2.0, 1.5, 0.0)


def _register_agent_class() -> type:
    """Define and register the ManiSkill agent class (called once by `register_agent()`)."""
    import dataclasses

    from mani_skill.agents.base_agent import BaseAgent, Keyframe
    from mani_skill.agents.controllers import PDJointPosControllerConfig, deepcopy_dict
    from mani_skill.agents.controllers.pd_joint_pos import PDJointPosController
    from mani_skill.agents.registration import REGISTERED_AGENTS, register_agent as ms_register_agent
    from mani_skill.utils import sapien_utils

    if AGENT_UID in REGISTERED_AGENTS:
        return REGISTERED_AGENTS[AGENT_UID].agent_cls

    class FastPDJointPosController(PDJointPosController):
        """ManiSkill's PD joint position controller; on the CPU backend the 22 drive targets
        are written straight to the PhysX joints (ManiSkill's per-joint wrappers cost about
        0.4 ms per control step, measured; same effect)."""

        def set_drive_targets(self, targets):
            if self.scene.gpu_sim_enabled:
                return super().set_drive_targets(targets)
            joints = getattr(self, "_px_joints", None)
            if joints is None:
                joints = self._px_joints = [j._objs[0] for j in self.joints]
            for joint, value in zip(joints, targets[0].tolist()):
                joint.set_drive_target(value)

    @dataclasses.dataclass
    class FastPDJointPosControllerConfig(PDJointPosControllerConfig):
        controller_cls = FastPDJointPosController

    class PDJointPosLeadController(FastPDJointPosController):
        """Absolute joint targets (action -1..1 over the joint limits), each held within `max_lead`
        of the joint's current position: a target far past a contact presses like one just past
        it (see `FINGER_MAX_LEAD`)."""

        def set_action(self, action):
            action = self._preprocess_action(action)
            self._step = 0
            self._start_qpos = self.qpos
            lead, alpha = self.config.max_lead, self.config.smoothing
            wanted = torch.broadcast_to(action, self._start_qpos.shape)
            if alpha > 0:  # first-order filter of the commanded targets (state: the last command)
                wanted = alpha * self._command + (1 - alpha) * wanted
            self._command = wanted.clone()
            self._target_qpos = torch.clamp(wanted, self._start_qpos - lead, self._start_qpos + lead).clone()
            self.set_drive_targets(self._target_qpos)

        def reset(self):
            super().reset()
            cmd = getattr(self, "_command", None)
            if cmd is None:
                self._command = self.qpos.clone()
            else:
                self._command[self.scene._reset_mask] = self.qpos[self.scene._reset_mask].clone()

        def get_state(self) -> dict:
            return {"command": self._command}

        def set_state(self, state: dict):
            self._command = torch.as_tensor(state["command"], device=self.device).clone()

    @dataclasses.dataclass
    class PDJointPosLeadControllerConfig(PDJointPosControllerConfig):
        max_lead: float = FINGER_MAX_LEAD
        """Most distance (rad) of a drive target from the joint's position."""
        smoothing: float = FINGER_SMOOTHING
        """alpha of the command filter c_t = alpha c_{t-1} + (1 - alpha) target(a_t); 0: none."""
        controller_cls = PDJointPosLeadController

    class FloatingAllegroHandRight(BaseAgent):
        """Floating right Allegro hand (22 DoF). See the module docstring for frames and joint order."""

        uid = AGENT_UID
        urdf_config = dict(
            _materials=dict(
                tip=dict(static_friction=FINGERTIP_FRICTION[0], dynamic_friction=FINGERTIP_FRICTION[1],
                         restitution=FINGERTIP_FRICTION[2])
            ),
            link={name: dict(material="tip", patch_radius=0.05, min_patch_radius=0.02) for name in FRICTION_LINK_NAMES},
        )
        keyframes = dict(rest=Keyframe(qpos=np.zeros(NUM_DOF), pose=sapien.Pose()))
        # Self-collisions: only the thumb's outer links against the other fingers' outer links
        # (see `_after_init`); the boxes of neighbouring knuckles touch at rest and are ignored.
        disable_self_collisions = False

        @property
        def urdf_path(self) -> str:  # type: ignore[override]
            return str(floating_allegro_urdf())

        @property
        def _controller_configs(self):
            base, fingers = list(BASE_JOINT_NAMES), list(FINGER_JOINT_NAMES)
            n_f = len(fingers)

            def gains(finger_gains):
                g = [BASE_TRANSLATION_GAINS] * 3 + [BASE_ROTATION_GAINS] * 3 + [finger_gains] * n_f
                return [x[0] for x in g], [x[1] for x in g], [x[2] for x in g]

            delta = delta_scale()
            # v2: base by bounded deltas, fingers by absolute targets over their joint limits
            k2, d2, f2 = gains(FINGER_GAINS)
            base_delta = FastPDJointPosControllerConfig(base, list(-delta[:6]), list(delta[:6]), k2[:6], d2[:6], f2[:6],
                                                        use_delta=True)
            finger_pos = PDJointPosLeadControllerConfig(fingers, None, None, k2[6:], d2[6:], f2[6:],
                                                        max_lead=FINGER_MAX_LEAD, smoothing=FINGER_SMOOTHING)
            # v1: every joint by deltas, the v1 finger gains
            k1, d1, f1 = gains(FINGER_GAINS_V1)
            joint_delta_pos = FastPDJointPosControllerConfig(list(JOINT_NAMES), list(-delta), list(delta), k1, d1, f1, use_delta=True)
            joint_pos = FastPDJointPosControllerConfig(list(JOINT_NAMES), None, None, k2, d2, f2)
            return deepcopy_dict({
                CONTROL_MODE: dict(base=base_delta, fingers=finger_pos),
                LEGACY_CONTROL_MODE: joint_delta_pos,
                "pd_joint_pos": joint_pos,
            })

        def _after_init(self) -> None:
            links = self.robot.get_links()
            self.palm_link = sapien_utils.get_obj_by_name(links, PALM_LINK_NAME)
            self.tip_links = sapien_utils.get_objs_by_names(links, list(FINGERTIP_LINK_NAMES))
            self.keypoint_links = sapien_utils.get_objs_by_names(links, list(KEYPOINT_LINK_NAMES))
            self._filter_self_collisions()
            names = [j.name for j in self.robot.get_active_joints()]
            if tuple(names) != JOINT_NAMES:
                raise RuntimeError(f"unexpected joint order of the floating Allegro hand: {names}")

        def _filter_self_collisions(self) -> None:
            """Shapes sharing a bit of collision group 2 never collide. Bit 20 marks every link
            but the thumb's outer ones, bit 21 every link but the fingers' outer ones: so the
            only self-contacts left are thumb-outer against finger-outer (pinching)."""
            for link in self.robot.get_links():
                if link.name not in THUMB_OUTER_LINK_NAMES:
                    link.set_collision_group_bit(group=2, bit_idx=20, bit=1)
                if link.name not in FINGER_OUTER_LINK_NAMES:
                    link.set_collision_group_bit(group=2, bit_idx=21, bit=1)

        @property
        def palm_pose(self) -> torch.Tensor:
            """(B, 7) world pose [p, q(wxyz)] of the palm centre."""
            return self.palm_link.pose.raw_pose

        def keypoint_positions(self) -> torch.Tensor:
            """(B, K, 3) world positions of `KEYPOINT_LINK_NAMES` (the CEM cost's j_K^r)."""
            return torch.stack([link.pose.p for link in self.keypoint_links], dim=1)

        def fingertip_positions(self) -> torch.Tensor:
            """(B, 4, 3) world positions of the fingertips (thumb, index, middle, ring)."""
            return torch.stack([link.pose.p for link in self.tip_links], dim=1)

    FloatingAllegroHandRight.__module__ = __name__
    ms_register_agent()(FloatingAllegroHandRight)
    return FloatingAllegroHandRight


def register_agent() -> type:
    """Register the `floating_allegro_hand_right` ManiSkill agent (idempotent); return its class."""
    return _register_agent_class()


def base_qpos(position: "np.ndarray | list[float]", euler_xyz: "np.ndarray | list[float]" = (0.0, 0.0, 0.0)) -> np.ndarray:
    """The 6 base joint values for a palm-down hand whose base sits at `position` (relative to
    the agent's root pose) rotated by `euler_xyz` (R = Rx Ry Rz, applied before the neutral mount)."""
    return np.concatenate([np.asarray(position, dtype=np.float64), np.asarray(euler_xyz, dtype=np.float64)])


__all__ = [
    "AGENT_UID", "BASE_JOINT_NAMES", "FINGER_JOINT_NAMES", "JOINT_NAMES", "NUM_DOF",
    "FINGERTIP_LINK_NAMES", "PALM_LINK_NAME", "KEYPOINT_LINK_NAMES", "floating_allegro_urdf",
    "wheel_allegro_urdf", "register_agent", "base_qpos", "CONTROL_MODE", "LEGACY_CONTROL_MODE", "CONTROL_MODES",
    "INTERFACE_VERSION", "delta_scale", "joint_limits", "joint_targets_to_action", "interface_key",
]
