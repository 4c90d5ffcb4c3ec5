"""Physics validation of synthesized grasps in SAPIEN (DexGraspNet's test, ilad-facts.md).

Each candidate gets its own floating Allegro hand (the task's agent URDF, same drive gains and
fingertip friction) and its own copy of the object (the asset's CoACD hulls, mass, inertia),
laid out 2 m apart in one SAPIEN scene so a batch simulates in one loop. Per gravity direction
(+-x, +-y, +-z): reset the object to the grasp pose, close the fingers a little past the grasp
(squeeze) without gravity, then pull the object with m g along the direction for `hold_s`
seconds while the hand holds still. A grasp is valid when, in every direction, the object moves
less than `max_displacement`.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import sapien

from ilad_bench.demos.hand_model import wrist_to_float_qpos
from ilad_bench.demos.synthesis import Grasps

DIRECTIONS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64)


@dataclasses.dataclass
class ValidationConfig:
    """Settings of the physics grasp test."""

    squeeze: float = 0.15
    """Extra closing of the flexion joints beyond the grasp (rad)."""
    close_s: float = 0.2
    """Time to close the fingers before the load (s)."""
    hold_s: float = 0.5
    """Time the object is pulled by its weight (s)."""
    max_displacement: float = 0.02
    """Largest allowed object displacement in any direction (m)."""
    timestep: float = 0.005
    """Physics step (s)."""
    friction: float = 1.0
    """Object friction (the fingertips use the agent's material)."""
    batch: int = 16
    """Hands simulated together in one scene."""


def _flex_mask() -> np.ndarray:
    """Flexion joints (all but the three abductions and the thumb rotation) in the agent's order."""
    from ilad_bench.tasks.agents import floating_allegro as fa

    return np.array([n not in ("joint_0.0", "joint_4.0", "joint_8.0", "joint_12.0") for n in fa.FINGER_JOINT_NAMES])


def _build_scene(asset, n: int, cfg: ValidationConfig):
    from ilad_bench.tasks.agents import floating_allegro as fa

    scene = sapien.Scene()
    scene.set_timestep(cfg.timestep)
    mat = sapien.physx.PhysxMaterial(cfg.friction, cfg.friction, 0.0)
    hands, objs = [], []
    for i in range(n):
        offset = np.array([2.0 * i, 0.0, 0.0])
        loader = scene.create_urdf_loader()
        loader.fix_root_link = True
        loader.set_material(cfg.friction, cfg.friction, 0.0)
        for name in fa.FRICTION_LINK_NAMES:
            loader.set_link_material(name, *fa.FINGERTIP_FRICTION)
        robot = loader.load(str(fa.floating_allegro_urdf()))
        robot.set_root_pose(sapien.Pose(offset))
        for link in robot.get_links():
            link.disable_gravity = True
        gains = [fa.BASE_TRANSLATION_GAINS] * 3 + [fa.BASE_ROTATION_GAINS] * 3 + [fa.FINGER_GAINS] * 16
        for j, (k, d, f) in zip(robot.get_active_joints(), gains):
            j.set_drive_properties(k, d, f)
        b = scene.create_actor_builder()
        for hull in asset.collision_meshes:
            b.add_convex_collision_from_file(str(hull), material=mat)
        b.set_mass_and_inertia(
            float(asset.mass_kg), sapien.Pose(np.asarray(asset.center_of_mass, dtype=np.float64)),
            np.maximum(np.diag(np.asarray(asset.inertia)), 1e-7),
        )
        obj = b.build(name=f"object_{i}")
        obj.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent).disable_gravity = True
        hands.append(robot)
        objs.append(obj)
    return scene, hands, objs


def validate_grasps(asset, grasps: Grasps, cfg: ValidationConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Simulate each grasp on `asset` (object frame). Returns (valid (N,) bool, worst
    displacement (N,) m)."""
    import torch

    cfg = cfg or ValidationConfig()
    n = len(grasps)
    valid = np.zeros(n, dtype=bool)
    worst = np.zeros(n)
    if n == 0:
        return valid, worst
    q22 = wrist_to_float_qpos(torch.as_tensor(grasps.wrist_pos), torch.as_tensor(grasps.wrist_rot), torch.as_tensor(grasps.qpos)).numpy()
    flex = _flex_mask()
    close_steps = int(round(cfg.close_s / cfg.timestep))
    hold_steps = int(round(cfg.hold_s / cfg.timestep))
    for start in range(0, n, cfg.batch):
        idx = np.arange(start, min(n, start + cfg.batch))
        scene, hands, objs = _build_scene(asset, len(idx), cfg)
        bodies = [o.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent) for o in objs]
        mass = float(asset.mass_kg)
        disp = np.zeros((len(idx), len(DIRECTIONS)))
        for di, direction in enumerate(DIRECTIONS):
            for k, gi in enumerate(idx):
                offset = np.array([2.0 * k, 0.0, 0.0])
                hands[k].set_qpos(q22[gi])
                hands[k].set_qvel(np.zeros(22))
                target = q22[gi].copy()
                target[6:][flex] += cfg.squeeze
                for j, t in zip(hands[k].get_active_joints(), target):
                    j.set_drive_target(float(t))
                objs[k].set_pose(sapien.Pose(offset))
                bodies[k].set_linear_velocity(np.zeros(3))
                bodies[k].set_angular_velocity(np.zeros(3))
            for _ in range(close_steps):
                scene.step()
            start_pos = np.stack([o.get_pose().p for o in objs])
            force = mass * 9.81 * direction
            for _ in range(hold_steps):
                for body in bodies:
                    body.add_force_torque(force, np.zeros(3))
                scene.step()
            end_pos = np.stack([o.get_pose().p for o in objs])
            base = np.stack([np.array([2.0 * k, 0.0, 0.0]) for k in range(len(idx))])
            # displacement from the grasp pose (includes any push while closing)
            disp[:, di] = np.maximum(np.linalg.norm(end_pos - base, axis=1), np.linalg.norm(end_pos - start_pos, axis=1))
        worst[idx] = disp.max(1)
        valid[idx] = worst[idx] < cfg.max_displacement
    return valid, worst


def diversity(grasps: Grasps) -> float:
    """Mean pairwise distance between wrist positions (m); 0 for fewer than two grasps."""
    p = grasps.wrist_pos
    if len(p) < 2:
        return 0.0
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    return float(d[np.triu_indices(len(p), 1)].mean())
