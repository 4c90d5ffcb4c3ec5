"""Initial object poses by drop settling (paper Sec. 5, "Initial object poses": sample a pose in
the air, let the object fall on the table, use the pose where it comes to rest).

`resting_poses(asset)` drops `n` copies of the object, each from a uniformly random orientation,
onto a plane with the task's physics settings, simulates until every copy is at rest and keeps
the poses. Results are cached under `cache_dir()/resting/`, keyed by the object's content hash
(`objects.asset_key`), the physics settings and the sampling parameters.

A pose row is 8 numbers: position (3) and quaternion wxyz (4) of the object frame, then the
height of the centre of mass above the table (1). Positions are shifted so that the centre of
mass is at x = y = 0: the task places the object by its centre of mass.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ilad_bench import io, paths
from ilad_bench.tasks.objects import TABLE_FRICTION, PhysicsSettings, add_object_shapes, asset_key

#: Version of the settling procedure (bump to invalidate caches).
_SETTLE_VERSION = 1


@dataclasses.dataclass(frozen=True)
class SettleConfig:
    """How resting poses are generated."""

    num_poses: int = 24
    """Resting poses per object (the authors use 20)."""
    seed: int = 0
    """Seed of the random drop orientations."""
    drop_clearance: float = 0.02
    """Gap (m) between the object's bounding sphere and the table at release."""
    max_seconds: float = 6.0
    """Give up waiting for rest after this much simulated time (the pose is kept anyway)."""
    rest_linear_speed: float = 2e-3
    rest_angular_speed: float = 2e-2
    rest_steps: int = 20
    """Consecutive steps below both speeds that count as resting."""


def _random_quaternions(rng: np.random.Generator, n: int) -> np.ndarray:
    """Uniform random unit quaternions (wxyz)."""
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q * np.sign(q[:, :1] + 1e-12)


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vector v (3,) by quaternion q (wxyz)."""
    w, xyz = q[0], q[1:]
    t = 2.0 * np.cross(xyz, v)
    return v + w * t + np.cross(xyz, t)


def settle(asset: Any, physics: PhysicsSettings = PhysicsSettings(), cfg: SettleConfig = SettleConfig()) -> np.ndarray:
    """Drop-settle `cfg.num_poses` copies of `asset`; return (n, 8) resting poses (see module doc)."""
    import sapien

    physics.apply_to_sapien()
    scene = sapien.Scene()
    scene.set_timestep(1.0 / physics.sim_freq)
    table_mat = sapien.physx.PhysxMaterial(TABLE_FRICTION[0], TABLE_FRICTION[1], 0.0)
    ground = scene.create_actor_builder()
    ground.add_plane_collision(sapien.Pose(q=[0.7071068, 0, -0.7071068, 0]), material=table_mat)
    ground.build_static(name="table")

    rng = np.random.default_rng(cfg.seed)
    quats = _random_quaternions(rng, cfg.num_poses)
    com = np.asarray(asset.center_of_mass, dtype=np.float64)
    radius = float(np.linalg.norm(np.asarray(asset.extents, dtype=np.float64))) + cfg.drop_clearance
    spacing = 2.0 * radius + 0.2
    side = int(np.ceil(np.sqrt(cfg.num_poses)))
    actors = []
    for i, q in enumerate(quats):
        builder = scene.create_actor_builder()
        add_object_shapes(builder, asset, visual=False)
        # release with the centre of mass at height `radius` above the table
        centre = np.array([(i % side) * spacing, (i // side) * spacing, radius])
        p = centre - _rotate(q, com)
        builder.set_initial_pose(sapien.Pose(p, q))
        actors.append(builder.build(name=f"drop_{i}"))
    bodies = [a.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent) for a in actors]

    calm = np.zeros(len(bodies), dtype=np.int64)
    for _ in range(int(cfg.max_seconds * physics.sim_freq)):
        scene.step()
        lin = np.array([np.linalg.norm(b.linear_velocity) for b in bodies])
        ang = np.array([np.linalg.norm(b.angular_velocity) for b in bodies])
        still = (lin < cfg.rest_linear_speed) & (ang < cfg.rest_angular_speed)
        calm = np.where(still, calm + 1, 0)
        if np.all(calm >= cfg.rest_steps):
            break

    out = np.zeros((len(actors), 8), dtype=np.float64)
    for i, a in enumerate(actors):
        pose = a.get_pose()
        q = np.asarray(pose.q, dtype=np.float64)
        q /= np.linalg.norm(q)
        com_world = np.asarray(pose.p, dtype=np.float64) + _rotate(q, com)
        p = np.asarray(pose.p, dtype=np.float64) - np.array([com_world[0], com_world[1], 0.0])
        out[i, :3], out[i, 3:7], out[i, 7] = p, q, com_world[2]
    return out


def resting_poses(asset: Any, physics: PhysicsSettings = PhysicsSettings(), cfg: SettleConfig = SettleConfig()) -> np.ndarray:
    """Cached `settle(asset)`: (n, 8) float64 resting poses of `asset`, computed once per object
    content, physics settings and settle config."""
    key = io.hash_json({"asset": asset_key(asset), "physics": physics.settle_key(),
                        "settle": dataclasses.asdict(cfg), "v": _SETTLE_VERSION})[:16]
    path = paths.cache_dir() / "resting" / f"{asset.object_id}-{key}.npy"
    if path.exists():
        try:
            return np.load(path)
        except (OSError, ValueError):
            pass  # a corrupt cache entry is recomputed
    poses = settle(asset, physics, cfg)
    with io.atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.save(f, poses)
    return poses
