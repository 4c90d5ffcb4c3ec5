"""Grasp synthesis for the Allegro hand on any object (DexGraspNet spirit, ilad-facts.md).

A batch of hands starts spread around the object, palm toward it (side approaches at several
heights for power grasps and wraps, top approaches for rim and cap grasps; a random roll about
the palm normal), then the energy of `ilad_bench.demos.energy` is minimized by annealed noisy
gradient descent (Adam steps plus Langevin noise whose temperature decays to zero). Candidates
whose final energy terms pass the thresholds go on to the physics check of `validate.py`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch

from ilad_bench.demos.energy import EnergyWeights, ObjectSDF, grasp_energy
from ilad_bench.demos.hand_model import HandModel, matrix_to_rot6d, rot6d_to_matrix


@dataclasses.dataclass
class SynthesisConfig:
    """Settings of grasp synthesis."""

    batch: int = 128
    """Candidates optimized together per object."""
    steps: int = 200
    """Optimization steps."""
    lr: float = 1e-2
    """Adam step size (translation in m, 6-D rotation and joint angles in their units)."""
    temperature: float = 2e-3
    """Initial Langevin noise scale; decays linearly to zero."""
    top_fraction: float = 0.25
    """Share of initial wrist poses approaching from above (the rest approach from the side)."""
    flat_height: float = 0.04
    """A resting pose is flat when the object's extent along the table's normal is below this (m;
    the oracle's `flat_thickness`): a lying remote, a camera on its back."""
    flat_top_fraction: float = 1.0
    """Share of top approaches in a flat resting pose, in place of `top_fraction`. A hand that
    comes from the side of a 1-3 cm thick object has no room below it; measured on 9 remote poses
    (32 candidates each, session 23): 0.25 gives 8 valid grasps of which 4 lift in the task, 0.75
    24 / 10, 1.0 35 / 14."""
    standoff: float = 0.03
    """Initial palm distance from the object's surface (m)."""
    max_pen: float = 0.02
    """Keep candidates whose summed penetration depth is below this (m)."""
    max_dis: float = 0.04
    """Keep candidates whose summed finger-pad distance is below this (m)."""
    max_spen: float = 0.01
    """Keep candidates whose self-penetration is below this (m)."""
    seed: int = 0
    """Random seed."""


@dataclasses.dataclass
class Grasps:
    """A set of grasps in the object frame (numpy, float32)."""

    wrist_pos: np.ndarray  # (N, 3)
    wrist_rot: np.ndarray  # (N, 3, 3)
    qpos: np.ndarray  # (N, 16)
    energy: np.ndarray  # (N,)

    def __len__(self) -> int:
        return len(self.qpos)

    def subset(self, mask: np.ndarray) -> "Grasps":
        """The grasps selected by a boolean mask or index array."""
        return Grasps(self.wrist_pos[mask], self.wrist_rot[mask], self.qpos[mask], self.energy[mask])

    def to_dict(self) -> dict[str, np.ndarray]:
        """Arrays for `np.savez`."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d) -> "Grasps":
        """Inverse of `to_dict` (accepts an `np.load` result)."""
        return cls(*(np.asarray(d[k], dtype=np.float32) for k in ("wrist_pos", "wrist_rot", "qpos", "energy")))

    @classmethod
    def concat(cls, items: "list[Grasps]") -> "Grasps":
        """Stack several grasp sets."""
        return cls(*(np.concatenate([getattr(g, f) for g in items]) for f in ("wrist_pos", "wrist_rot", "qpos", "energy")))


def _look_rotation(normal: torch.Tensor, roll: torch.Tensor) -> torch.Tensor:
    """Rotations whose +x (palm normal) is `normal` (B, 3), rolled by `roll` (B,) about it."""
    up = torch.tensor([0.0, 0.0, 1.0]).expand_as(normal)
    alt = torch.tensor([0.0, 1.0, 0.0]).expand_as(normal)
    ref = torch.where((normal * up).sum(-1, keepdim=True).abs() > 0.9, alt, up)
    z0 = torch.nn.functional.normalize(ref - (ref * normal).sum(-1, keepdim=True) * normal, dim=-1)
    y0 = torch.cross(z0, normal, dim=-1)
    c, s = roll.cos()[:, None], roll.sin()[:, None]
    z = c * z0 + s * y0
    y = torch.cross(z, normal, dim=-1)
    return torch.stack([normal, y, z], dim=-1)


def flat_poses(sdf: ObjectSDF, up: torch.Tensor, height: float) -> torch.Tensor:
    """(B,) bool: the object's extent along each up axis `up` (B, 3) (its height on the table in
    that resting pose, from the surface samples) is below `height` (m)."""
    along = sdf.surface @ up.T  # (S, B)
    return (along.amax(0) - along.amin(0)) < height


def initial_poses(
    hand: HandModel, sdf: ObjectSDF, cfg: SynthesisConfig, gen: torch.Generator, up: torch.Tensor | None = None
) -> tuple[torch.Tensor, ...]:
    """Wrist poses spread around the object, palm facing it, fingers half open: approach
    directions above the table (`up` (B, 3): the world up axis in the object frame of each
    candidate's resting pose; default +z), `cfg.top_fraction` of them from nearly straight above
    (`cfg.flat_top_fraction` where the pose is flat, `flat_poses`), aimed at random points of the
    object's middle, random roll about the palm normal. Returns
    (wrist_pos (B,3), wrist_rot (B,3,3), qpos (B,16))."""
    b = cfg.batch
    if up is None:
        up = torch.tensor([0.0, 0.0, 1.0]).expand(b, 3)
    lo, hi = torch.tensor(sdf.bounds[0]), torch.tensor(sdf.bounds[1])
    share = torch.where(flat_poses(sdf, up, cfg.flat_height), cfg.flat_top_fraction, cfg.top_fraction)
    top = torch.rand(b, generator=gen) < share
    theta = torch.rand(b, generator=gen) * 2 * math.pi
    elev = torch.where(top, 1.2 + 0.35 * torch.rand(b, generator=gen), 0.1 + 0.8 * torch.rand(b, generator=gen))
    ref = torch.where((up[:, 2:3].abs() > 0.9), torch.tensor([1.0, 0.0, 0.0]), torch.tensor([0.0, 0.0, 1.0]))
    e1 = torch.nn.functional.normalize(ref - (ref * up).sum(-1, keepdim=True) * up, dim=-1)
    e2 = torch.cross(up, e1, dim=-1)
    horiz = theta.cos()[:, None] * e1 + theta.sin()[:, None] * e2
    d = elev.cos()[:, None] * horiz + elev.sin()[:, None] * up  # approach from direction d
    aim = (lo + hi) / 2 + (torch.rand(b, 3, generator=gen) - 0.5) * 0.6 * (hi - lo)
    # distance from the aim point to the surface along d, from the surface samples
    rel = sdf.surface[None] - aim[:, None]
    along = (rel * d[:, None]).sum(-1)
    perp = (rel - along[..., None] * d[:, None]).norm(dim=-1)
    reach = torch.where(perp < 0.02, along, torch.full_like(along, -1.0)).amax(-1).clamp(min=0.0)
    palm = aim + d * (reach + cfg.standoff)[:, None]
    roll = torch.rand(b, generator=gen) * 2 * math.pi
    base_rot = _look_rotation(-d, roll)
    rot = base_rot @ hand.neutral.T  # wrist frame = base_link times the inverse neutral mount
    wrist_pos = palm - (base_rot @ hand.palm_face_local)
    u = torch.rand(b, 16, generator=gen)
    q = hand.lower + (hand.upper - hand.lower) * (0.1 + 0.25 * u)
    thumb_rot = hand.joint_names.index("joint_12.0")
    q[:, thumb_rot] = hand.upper[thumb_rot] - 0.3 * u[:, thumb_rot]
    return wrist_pos, rot, q


def optimize(
    hand: HandModel,
    sdf: ObjectSDF,
    wrist_pos: torch.Tensor,
    wrist_rot: torch.Tensor,
    qpos: torch.Tensor,
    steps: int,
    lr: float,
    temperature: float,
    gen: torch.Generator,
    weights: EnergyWeights | None = None,
    planes: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
    """Annealed noisy gradient descent on the grasp energy (Adam steps plus Langevin noise
    decaying linearly to zero; joint angles kept within limits). Returns the final
    (wrist_pos, wrist_rot, qpos, energy terms); `temperature=0` is plain refinement (GraspTTA's
    test-time adaptation uses it)."""
    params = [wrist_pos.clone().requires_grad_(True), matrix_to_rot6d(wrist_rot).clone().requires_grad_(True), qpos.clone().requires_grad_(True)]
    opt = torch.optim.Adam(params, lr=lr)
    scale = (1.0, 10.0, 20.0)  # noise per group, relative: m, rot6d, rad
    for step in range(steps):
        frac = 1.0 - step / max(1, steps - 1)
        for g in opt.param_groups:
            g["lr"] = lr * (0.2 + 0.8 * frac)
        e = grasp_energy(hand, sdf, params[0], rot6d_to_matrix(params[1]), params[2], weights, planes)
        opt.zero_grad()
        e["total"].sum().backward()
        opt.step()
        with torch.no_grad():
            if temperature > 0:
                for p, s in zip(params, scale):
                    p.add_(torch.randn(p.shape, generator=gen) * temperature * frac * s)
            params[2].copy_(hand.clamp_qpos(params[2]))
    with torch.no_grad():
        rot = rot6d_to_matrix(params[1])
        e = grasp_energy(hand, sdf, params[0], rot, params[2], weights, planes)
    return params[0].detach(), rot, params[2].detach(), e


def passes(e: dict[str, torch.Tensor], cfg: SynthesisConfig) -> np.ndarray:
    """Candidates whose penetration, contact distance and self-penetration pass the thresholds."""
    return ((e["pen"] < cfg.max_pen) & (e["dis"] < cfg.max_dis) & (e["spen"] < cfg.max_spen) & (e["table"] < cfg.max_pen)).numpy()


def table_planes(rest_poses: np.ndarray, n: int) -> torch.Tensor:
    """(n, 4) table planes (up axis, height) in the object frame, cycling through resting poses
    (R, >=7) given as [position, quaternion wxyz] of the object in the world (table top z = 0)."""
    from mani_skill.utils.geometry.rotation_conversions import quaternion_to_matrix

    r = quaternion_to_matrix(torch.as_tensor(rest_poses[:, 3:7], dtype=torch.float32))  # (R, 3, 3)
    up = r[:, 2, :]  # world z in object coordinates: row 2 of R
    h = torch.as_tensor(rest_poses[:, 2], dtype=torch.float32)
    planes = torch.cat([up, h[:, None]], -1)
    return planes[torch.arange(n) % len(planes)]


def synthesize(
    hand: HandModel, sdf: ObjectSDF, cfg: SynthesisConfig | None = None, weights: EnergyWeights | None = None,
    rest_poses: np.ndarray | None = None,
) -> tuple[Grasps, np.ndarray]:
    """Optimize `cfg.batch` grasps on one object. With `rest_poses` (R, 7+) each candidate
    belongs to one resting pose on the table and must stay above it. Returns (all candidates in
    the object frame, (B,) bool mask of those passing the energy thresholds)."""
    cfg = cfg or SynthesisConfig()
    gen = torch.Generator().manual_seed(cfg.seed)
    planes = table_planes(rest_poses, cfg.batch) if rest_poses is not None else None
    wp, rot, q = initial_poses(hand, sdf, cfg, gen, None if planes is None else planes[:, :3])
    wp, rot, q, e = optimize(hand, sdf, wp, rot, q, cfg.steps, cfg.lr, cfg.temperature, gen, weights, planes)
    allg = Grasps(wp.numpy(), rot.numpy(), q.numpy(), e["total"].numpy())
    return allg, passes(e, cfg)
