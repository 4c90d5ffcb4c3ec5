"""Simulation bodies of the task objects: one place that turns an `ObjectAsset` (issue 2's
asset pipeline) into PhysX shapes, used both by the relocate task and by the drop-settling of
initial poses (`ilad_bench.tasks.resting`), so that both simulate the same body."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import sapien

from ilad_bench import io

#: Friction of the objects (static, dynamic), as DexPoint uses (1.5, 1.0): with 1.0/1.0 the
#: scripted grasp let a 0.5 kg can slip in some placements (docs/tasks.md, "Grasp strength").
#: Not part of the resting-pose cache key (resting poses barely depend on it).
OBJECT_FRICTION = (1.5, 1.0)
#: Friction of the table top (static, dynamic).
TABLE_FRICTION = (0.5, 0.5)


@dataclasses.dataclass(frozen=True)
class PhysicsSettings:
    """The PhysX settings the relocate task runs with (and settles its objects with).
    See `ilad_bench/bench/env.py` for the measured effect of each."""

    sim_freq: int = 100
    """Physics steps per second (timestep 1 / sim_freq)."""
    control_freq: int = 20
    """Control steps per second; sim_freq / control_freq substeps per control step."""
    solver_position_iterations: int = 8
    """TGS position iterations (ManiSkill's default is 15)."""
    solver_velocity_iterations: int = 1
    contact_offset: float = 0.005
    """Distance (m) at which contacts are generated (ManiSkill's default is 0.02)."""
    rest_offset: float = 0.0
    bounce_threshold: float = 2.0
    enable_pcm: bool = True
    """Persistent contact manifolds (needed for stable resting of convex hulls)."""
    enhanced_determinism: bool = False
    """PhysX enhanced determinism (`SceneConfig.enable_enhanced_determinism`). Measured: it does
    not make a used scene behave like a fresh one (the task's `history_independent` rebuilds
    the scene instead, see docs/tasks.md "Determinism")."""

    def sim_config(self) -> dict[str, Any]:
        """These settings as ManiSkill's `sim_config` dict."""
        return dict(
            sim_freq=self.sim_freq,
            control_freq=self.control_freq,
            scene_config=dict(
                solver_position_iterations=self.solver_position_iterations,
                solver_velocity_iterations=self.solver_velocity_iterations,
                contact_offset=self.contact_offset,
                rest_offset=self.rest_offset,
                bounce_threshold=self.bounce_threshold,
                enable_pcm=self.enable_pcm,
                enable_enhanced_determinism=self.enhanced_determinism,
            ),
        )

    def apply_to_sapien(self) -> None:
        """Set SAPIEN's global PhysX configuration for scenes created afterwards."""
        import sapien.physx as physx

        physx.set_shape_config(contact_offset=self.contact_offset, rest_offset=self.rest_offset)
        physx.set_body_config(solver_position_iterations=self.solver_position_iterations,
                              solver_velocity_iterations=self.solver_velocity_iterations)
        physx.set_scene_config(bounce_threshold=self.bounce_threshold, enable_pcm=self.enable_pcm,
                               enable_enhanced_determinism=self.enhanced_determinism)

    def settle_key(self) -> dict[str, Any]:
        """The fields that the drop-settling of resting poses depends on (the cache key of
        `tasks.resting`): fields added later with their default value are left out, so old
        caches stay valid."""
        out = dataclasses.asdict(self)
        for name in _NOT_IN_SETTLE_KEY:
            if out[name] == getattr(PhysicsSettings, name):
                out.pop(name)
        return out


#: PhysicsSettings fields left out of the resting-pose cache key while at their defaults.
_NOT_IN_SETTLE_KEY = ("enhanced_determinism",)


def principal_inertia(inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal moments (3,) and the rotation (quaternion wxyz) of the principal axes of a 3x3
    inertia tensor given in the object frame."""
    from scipy.spatial.transform import Rotation

    inertia = np.asarray(inertia, dtype=np.float64).reshape(3, 3)
    inertia = 0.5 * (inertia + inertia.T)
    moments, axes = np.linalg.eigh(inertia)
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1
    x, y, z, w = Rotation.from_matrix(axes).as_quat()
    return np.maximum(moments, 1e-9), np.array([w, x, y, z])


def add_object_shapes(builder: Any, asset: Any, material: "sapien.physx.PhysxMaterial | None" = None,
                      visual: bool = True, mass_kg: float | None = None) -> Any:
    """Add an object's CoACD hulls (collision), visual mesh and mass properties to a SAPIEN or
    ManiSkill actor builder; returns the builder. `mass_kg` overrides the manifest's mass
    (the inertia is scaled by the same factor: a uniform change of density)."""
    if material is None:
        material = sapien.physx.PhysxMaterial(OBJECT_FRICTION[0], OBJECT_FRICTION[1], 0.0)
    for hull in asset.collision_meshes:
        builder.add_convex_collision_from_file(str(hull), material=material)
    if visual:
        builder.add_visual_from_file(str(asset.visual_mesh))
    moments, q = principal_inertia(np.asarray(asset.inertia))
    mass = float(asset.mass_kg)
    if mass_kg is not None:
        moments, mass = moments * (float(mass_kg) / mass), float(mass_kg)
    builder.set_mass_and_inertia(mass, sapien.Pose(np.asarray(asset.center_of_mass, dtype=np.float64), q), moments)
    return builder


def asset_key(asset: Any) -> str:
    """Content hash of what the simulation sees of an object: hull files, mass properties."""
    return io.hash_json({
        "hulls": [io.sha256_file(p) for p in asset.collision_meshes],
        "mass": float(asset.mass_kg),
        "com": [float(v) for v in np.asarray(asset.center_of_mass).ravel()],
        "inertia": [float(v) for v in np.asarray(asset.inertia).ravel()],
    })
