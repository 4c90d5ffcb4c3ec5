"""Grasp energy in the spirit of DexGraspNet (ilad-facts.md, "Grasp generation without MANO"):

    E = E_fc + w_dis E_dis + w_pen E_pen + w_spen E_spen + w_joint E_joint

with E_fc the force-closure residual ||G c|| of the finger contacts, E_dis the contact distance
of the finger pads to the surface, E_pen the penetration depth of hand surface samples into the
object, E_spen the overlap of the hand's own collision spheres, E_joint the joint-limit
violation. The object is a signed-distance grid (positive outside) with its gradient, sampled
trilinearly, so every term is differentiable and batched.
"""

from __future__ import annotations

import dataclasses
import functools
import os
from pathlib import Path

import numpy as np
import torch

from ilad_bench.demos.hand_model import HandModel


class ObjectSDF:
    """Signed distance to an object (object frame, metres), from a watertight mesh.

    The unsigned distance comes from a KD-tree over dense surface samples; the sign from the
    normal of the nearest sample (exact for convex shapes, good near any surface). Sampled on a
    regular grid once, then queried by trilinear interpolation.

    Args:
        vertices, faces: the watertight visual mesh.
        resolution: grid spacing (m).
        padding: margin around the bounding box (m); beyond it the grid's border value is used.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, resolution: float = 0.004, padding: float = 0.12) -> None:
        import trimesh
        from scipy.spatial import cKDTree

        mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
        pts, fid = trimesh.sample.sample_surface_even(mesh, 40000, seed=0)
        normals = mesh.face_normals[fid]
        lo, hi = mesh.bounds[0] - padding, mesh.bounds[1] + padding
        shape = np.ceil((hi - lo) / resolution).astype(int) + 1
        axes = [lo[i] + resolution * np.arange(shape[i]) for i in range(3)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        dist, nn = cKDTree(pts).query(grid, workers=1)
        sign = np.sign(((grid - pts[nn]) * normals[nn]).sum(-1))
        sign[sign == 0] = 1.0
        sdf = (dist * sign).reshape(shape)
        grad = np.stack(np.gradient(sdf, resolution), 0)
        grad /= np.linalg.norm(grad, axis=0, keepdims=True) + 1e-9
        # volume layout for grid_sample: (C, D=z, H=y, W=x)
        vol = np.concatenate([sdf[None], grad], 0).transpose(0, 3, 2, 1)
        self.volume = torch.tensor(vol[None], dtype=torch.float32)  # (1, 4, Z, Y, X)
        self.lo = torch.tensor(lo, dtype=torch.float32)
        self.hi = torch.tensor(lo + resolution * (shape - 1), dtype=torch.float32)
        self.bounds = mesh.bounds.astype(np.float32)
        self.center = torch.tensor(mesh.bounds.mean(0), dtype=torch.float32)
        self.surface = torch.tensor(pts[:: max(1, len(pts) // 4096)], dtype=torch.float32)

    @classmethod
    def from_mesh_file(cls, path: str | Path, **kw) -> "ObjectSDF":
        """Build from a mesh file (e.g. `ObjectAsset.visual_mesh`)."""
        import trimesh

        m = trimesh.load(path, force="mesh")
        return cls(np.asarray(m.vertices), np.asarray(m.faces), **kw)

    def query(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Signed distance (...,) and outward unit normal (..., 3) at points x (..., 3)."""
        shp = x.shape[:-1]
        u = (x - self.lo) / (self.hi - self.lo) * 2.0 - 1.0
        out = torch.nn.functional.grid_sample(
            self.volume, u.reshape(1, -1, 1, 1, 3), mode="bilinear", padding_mode="border", align_corners=True
        )[0, :, :, 0, 0]  # (4, N)
        # outside the grid, add the distance to the grid box so far points still pull inward
        outside = (x - x.clamp(self.lo, self.hi)).norm(dim=-1).reshape(-1)
        sdf = (out[0] + outside).reshape(shp)
        n = torch.nn.functional.normalize(out[1:].T, dim=-1).reshape(*shp, 3)
        return sdf, n


@functools.lru_cache(maxsize=8)
def _sdf_of(path: str, mtime_ns: int) -> ObjectSDF:
    return ObjectSDF.from_mesh_file(path)


def object_sdf(path: str | Path) -> ObjectSDF:
    """`ObjectSDF.from_mesh_file(path)`, built once per process and mesh file (keyed by path and
    modification time; 4 s per build, and grasps are made per object and resting pose). Shared:
    do not modify it."""
    p = str(Path(path).resolve())
    return _sdf_of(p, os.stat(p).st_mtime_ns)


@dataclasses.dataclass
class EnergyWeights:
    """Weights of the grasp energy (DexGraspNet's defaults)."""

    fc: float = 1.0
    """Force-closure residual."""
    dis: float = 100.0
    """Contact distance of the finger pads to the surface."""
    pen: float = 100.0
    """Penetration of the hand into the object."""
    spen: float = 10.0
    """Self-penetration of the hand."""
    joint: float = 1.0
    """Joint-limit violation."""
    palm: float = 10.0
    """Palm-facing term: the palm normal points at the object (keeps grasps palm-first)."""
    table: float = 100.0
    """Penetration of the hand below the table plane of the object's resting pose."""


def _skew(v: torch.Tensor) -> torch.Tensor:
    z = torch.zeros_like(v[..., 0])
    return torch.stack([z, -v[..., 2], v[..., 1], v[..., 2], z, -v[..., 0], -v[..., 1], v[..., 0], z], -1).reshape(
        *v.shape[:-1], 3, 3
    )


def force_closure_residual(contacts: torch.Tensor, normals: torch.Tensor, center: torch.Tensor) -> torch.Tensor:
    """DexGraspNet's E_fc = ||G c||: G = [I; [x_i]_x] stacked over contacts, c the inward
    normals; zero when unit normal forces at the contacts balance forces and torques. (B,)"""
    x = contacts - center
    inward = -normals
    force = inward.sum(1)  # (B, 3)
    torque = torch.cross(x, inward, dim=-1).sum(1)
    return torch.cat([force, torque], -1).norm(dim=-1)


def grasp_energy(
    hand: HandModel,
    sdf: ObjectSDF,
    wrist_pos: torch.Tensor,
    wrist_rot: torch.Tensor,
    qpos: torch.Tensor,
    weights: EnergyWeights | None = None,
    planes: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """All energy terms, each (B,), and their weighted sum under "total". `planes` (B, 4):
    per candidate the table plane (n, h) of a resting pose in the object frame (n.x + h >= 0 is
    above the table); without it there is no table term."""
    w = weights or EnergyWeights()
    tf = hand.link_transforms(wrist_pos, wrist_rot, qpos)
    contacts = hand.contact_points(tf)
    d_c, n_c = sdf.query(contacts)
    e_dis = d_c.abs().sum(-1)
    e_fc = force_closure_residual(contacts, n_c, sdf.center)
    surf = hand.surface_points(tf)
    d_s, _ = sdf.query(surf)
    e_pen = torch.relu(-d_s).sum(-1)
    if planes is not None:
        height = (surf * planes[:, None, :3]).sum(-1) + planes[:, None, 3]
        e_table = torch.relu(0.005 - height).sum(-1)
    else:
        e_table = torch.zeros_like(e_pen)
    sph = hand.spheres(tf)
    i, j = hand.sphere_pairs
    gap = (sph[:, i] - sph[:, j]).norm(dim=-1)
    e_spen = torch.relu(2 * hand.sphere_radius - gap).sum(-1)
    e_joint = (torch.relu(qpos - hand.upper) + torch.relu(hand.lower - qpos)).sum(-1)
    palm = hand.palm_face(tf)
    d_p, n_p = sdf.query(palm)
    e_palm = torch.relu((hand.palm_normal(wrist_rot) * n_p).sum(-1) + 0.5)  # normal should oppose outward normal
    total = w.fc * e_fc + w.dis * e_dis + w.pen * e_pen + w.spen * e_spen + w.joint * e_joint + w.palm * e_palm + w.table * e_table
    return {
        "table": e_table,
        "total": total,
        "fc": e_fc,
        "dis": e_dis,
        "pen": e_pen,
        "spen": e_spen,
        "joint": e_joint,
        "palm": e_palm,
        "palm_dist": d_p,
    }
