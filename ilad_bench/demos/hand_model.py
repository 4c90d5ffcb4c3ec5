"""Differentiable, batched model of the Allegro hand: forward kinematics from the URDF
(pytorch-kinematics), the 3-D keypoints of the paper's Sec. 3.1 (palm, finger joints,
fingertips), surface samples of the links (penetration), penetration spheres (self-penetration)
and the finger-pad contact points of grasp synthesis.

Wrist-pose convention (the one place it is defined): a grasp is `wrist_pos` (B, 3) and
`wrist_rot` (B, 3, 3), the pose of the floating hand's wrist frame (the end of its six dummy
joints, prismatic x, y, z then revolute x, y, z, so R = Rx(a) Ry(b) Rz(c)) in the object or world
frame, plus the 16 finger angles `qpos` (B, 16) in the URDF's depth-first joint order. The
Allegro `base_link` is the wrist frame times the agent's fixed neutral mount (+90 deg about y,
palm down at zero rotation; `ilad_bench.tasks.agents.floating_allegro`). `wrist_to_float_qpos` /
`float_qpos_to_wrist` convert to and from the agent's 22-D qpos (its breadth-first order).
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch

from ilad_bench.errors import IladBenchError
from ilad_bench.tasks.agents import floating_allegro as fa

#: The four fingers of the right Allegro hand, each (joint links..., tip link); the thumb is last.
FINGERS: tuple[tuple[str, ...], ...] = (
    ("link_1.0", "link_2.0", "link_3.0", "link_3.0_tip"),
    ("link_5.0", "link_6.0", "link_7.0", "link_7.0_tip"),
    ("link_9.0", "link_10.0", "link_11.0", "link_11.0_tip"),
    ("link_13.0", "link_14.0", "link_15.0", "link_15.0_tip"),
)
#: Keypoint links of the paper's j (Sec. 3.1), exactly the agent's: the palm centre, then per
#: finger (thumb, index, middle, ring) its three joint links and its tip.
KEYPOINT_LINKS: tuple[str, ...] = fa.KEYPOINT_LINK_NAMES
#: Palm-centre point in `base_link` coordinates (the agent's virtual `palm_center` link).
PALM_CENTER_LOCAL = tuple(fa.PALM_CENTER_XYZ)
#: Front face of the palm plate, middle (base_link coordinates): the palm-facing energy term.
PALM_FACE_LOCAL = (0.012, 0.0, -0.045)
#: Fingertip sphere radius of the Allegro collision mesh (m).
TIP_RADIUS = 0.012
NUM_HAND_JOINTS = 16


def allegro_urdf_path() -> Path:
    """The fixed-base right Allegro URDF shipped in the mani-skill wheel."""
    import mani_skill

    path = Path(mani_skill.__file__).parent / "assets" / "robots" / "allegro" / "allegro_hand_right.urdf"
    if not path.exists():
        raise IladBenchError(f"Allegro URDF not found at {path}; reinstall mani-skill==3.0.1")
    return path


def rot6d_to_matrix(r6: torch.Tensor) -> torch.Tensor:
    """Continuous 6-D rotation (first two columns) -> (..., 3, 3) (Zhou et al. 2019)."""
    a1, a2 = r6[..., 0:3], r6[..., 3:6]
    b1 = torch.nn.functional.normalize(a1, dim=-1)
    b2 = torch.nn.functional.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def matrix_to_rot6d(rot: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> the 6-D representation used by `rot6d_to_matrix`."""
    return torch.cat([rot[..., :, 0], rot[..., :, 1]], dim=-1)


def _rx(a: torch.Tensor) -> torch.Tensor:
    c, s, o, z = a.cos(), a.sin(), torch.ones_like(a), torch.zeros_like(a)
    return torch.stack([o, z, z, z, c, -s, z, s, c], -1).reshape(*a.shape, 3, 3)


def _ry(a: torch.Tensor) -> torch.Tensor:
    c, s, o, z = a.cos(), a.sin(), torch.ones_like(a), torch.zeros_like(a)
    return torch.stack([c, z, s, z, o, z, -s, z, c], -1).reshape(*a.shape, 3, 3)


def _rz(a: torch.Tensor) -> torch.Tensor:
    c, s, o, z = a.cos(), a.sin(), torch.ones_like(a), torch.zeros_like(a)
    return torch.stack([c, -s, z, s, c, z, z, z, o], -1).reshape(*a.shape, 3, 3)


def _neutral_rotation() -> torch.Tensor:
    r, p, y = (torch.tensor(v, dtype=torch.float32) for v in fa.NEUTRAL_RPY)
    return _rz(y) @ _ry(p) @ _rx(r)  # URDF rpy: R = Rz(yaw) Ry(pitch) Rx(roll)


def _finger_permutation(urdf_order: list[str]) -> torch.Tensor:
    """Index into URDF-order finger angles giving the agent's breadth-first order."""
    return torch.tensor([urdf_order.index(n) for n in fa.FINGER_JOINT_NAMES])


def wrist_to_float_qpos(wrist_pos: torch.Tensor, wrist_rot: torch.Tensor, qpos: torch.Tensor) -> torch.Tensor:
    """(B,3), (B,3,3), (B,16 URDF order) -> (B,22) qpos of the floating agent (x, y, z, a, b, c,
    fingers in the agent's order), with R = Rx(a) Ry(b) Rz(c); positions relative to the agent's
    root pose."""
    r = wrist_rot
    b = torch.asin(r[..., 0, 2].clamp(-1.0, 1.0))
    a = torch.atan2(-r[..., 1, 2], r[..., 2, 2])
    c = torch.atan2(-r[..., 0, 1], r[..., 0, 0])
    perm = _finger_permutation([f"joint_{i}.0" for i in range(16)])
    return torch.cat([wrist_pos, torch.stack([a, b, c], -1), qpos[..., perm]], dim=-1)


def float_qpos_to_wrist(qpos22: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Inverse of `wrist_to_float_qpos`: (B,22) -> wrist_pos (B,3), wrist_rot (B,3,3), qpos (B,16)."""
    a, b, c = qpos22[..., 3], qpos22[..., 4], qpos22[..., 5]
    perm = _finger_permutation([f"joint_{i}.0" for i in range(16)])
    fingers = torch.empty_like(qpos22[..., 6:])
    fingers[..., perm] = qpos22[..., 6:]
    return qpos22[..., :3], _rx(a) @ _ry(b) @ _rz(c), fingers


def _box_surface_samples(size: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Area-weighted uniform samples on the surface of a centred box."""
    sx, sy, sz = size
    areas = np.array([sy * sz, sy * sz, sx * sz, sx * sz, sx * sy, sx * sy])
    face = rng.choice(6, size=n, p=areas / areas.sum())
    pts = (rng.random((n, 3)) - 0.5) * size
    axis = face // 2
    sign = np.where(face % 2 == 0, 0.5, -0.5)
    pts[np.arange(n), axis] = sign * size[axis]
    return pts


@dataclasses.dataclass(frozen=True)
class _LinkGeometry:
    boxes: tuple[tuple[np.ndarray, np.ndarray], ...]  # (origin xyz, size)
    meshes: tuple[Path, ...]


def _parse_collision(urdf: Path) -> dict[str, _LinkGeometry]:
    root = ET.parse(urdf).getroot()
    out: dict[str, _LinkGeometry] = {}
    for link in root.findall("link"):
        boxes, meshes = [], []
        for col in link.findall("collision"):
            origin = col.find("origin")
            xyz = np.array([float(v) for v in origin.get("xyz").split()]) if origin is not None else np.zeros(3)
            geom = col.find("geometry")
            box, mesh = geom.find("box"), geom.find("mesh")
            if box is not None:
                boxes.append((xyz, np.array([float(v) for v in box.get("size").split()])))
            elif mesh is not None:
                meshes.append(urdf.parent / mesh.get("filename"))
        out[link.get("name")] = _LinkGeometry(tuple(boxes), tuple(meshes))
    return out


class HandModel:
    """Batched Allegro kinematics and geometry (all tensors float32 on `device`).

    Args:
        urdf: the fixed-base right Allegro URDF (default: the one in the mani-skill wheel).
        points_per_link: surface samples per collision box / mesh, for penetration.
        device: torch device.
    """

    def __init__(self, urdf: Path | None = None, points_per_link: int = 24, device: str = "cpu") -> None:
        import pytorch_kinematics as pk

        self.urdf = Path(urdf) if urdf else allegro_urdf_path()
        self.device = torch.device(device)
        self.chain = pk.build_chain_from_urdf(self.urdf.read_bytes()).to(dtype=torch.float32, device=self.device)
        self.joint_names: list[str] = self.chain.get_joint_parameter_names()
        lo, hi = self.chain.get_joint_limits()
        self.lower = torch.tensor(lo, dtype=torch.float32, device=self.device)
        self.upper = torch.tensor(hi, dtype=torch.float32, device=self.device)
        self.link_names: list[str] = list(self.chain.get_link_names())
        self._link_index = {n: i for i, n in enumerate(self.link_names)}

        rng = np.random.default_rng(0)
        geom = _parse_collision(self.urdf)
        pts, idx, sph, sph_idx = [], [], [], []
        import trimesh

        for name, g in geom.items():
            li = self._link_index[name]
            for xyz, size in g.boxes:
                p = _box_surface_samples(size, points_per_link, rng) + xyz
                pts.append(p)
                idx.append(np.full(len(p), li))
                # penetration spheres along the box's long axis (self-penetration, radius below)
                k = int(np.argmax(size))
                n_s = max(1, int(round(size[k] / 0.02)))
                for t in np.linspace(-0.5, 0.5, n_s + 2)[1:-1]:
                    c = xyz.copy()
                    c[k] += t * size[k]
                    sph.append(c)
                    sph_idx.append(li)
            for mesh_path in g.meshes:
                m = trimesh.load(mesh_path, force="mesh")
                p, _ = trimesh.sample.sample_surface_even(m, points_per_link, seed=0)
                pts.append(np.asarray(p))
                idx.append(np.full(len(p), li))
                sph.append(np.asarray(m.bounds).mean(0))
                sph_idx.append(li)
        self.surface_local = torch.tensor(np.concatenate(pts), dtype=torch.float32, device=self.device)
        self.surface_link = torch.tensor(np.concatenate(idx), dtype=torch.long, device=self.device)
        self.sphere_local = torch.tensor(np.stack(sph), dtype=torch.float32, device=self.device)
        self.sphere_link = torch.tensor(sph_idx, dtype=torch.long, device=self.device)
        self.sphere_radius = 0.0095
        self.palm_link = self._link_index["base_link"]
        # sphere pairs that may collide: different links that are not parent/child
        adj = self._adjacent_links()
        a, b = np.triu_indices(len(sph_idx), k=1)
        sl = np.asarray(sph_idx)
        keep = (sl[a] != sl[b]) & ~np.array([(sl[i], sl[j]) in adj for i, j in zip(a, b)], dtype=bool)
        self.sphere_pairs = torch.tensor(np.stack([a[keep], b[keep]]), dtype=torch.long, device=self.device)

        self.keypoint_link = torch.tensor(
            [self._link_index[n if n != fa.PALM_LINK_NAME else "base_link"] for n in KEYPOINT_LINKS], device=self.device
        )
        kp_local = torch.zeros(len(KEYPOINT_LINKS), 3)
        kp_local[0] = torch.tensor(PALM_CENTER_LOCAL)
        self.keypoint_local = kp_local.to(self.device)
        # finger-pad contact points: tip centre pushed along the tip's local +x (toward the palm side)
        tips = [f[-1] for f in FINGERS]
        self.contact_link = torch.tensor([self._link_index[n] for n in tips], device=self.device)
        self.contact_local = torch.tensor([[TIP_RADIUS, 0.0, 0.0]] * len(tips), dtype=torch.float32, device=self.device)
        self.palm_local = torch.tensor(PALM_CENTER_LOCAL, dtype=torch.float32, device=self.device)
        self.palm_face_local = torch.tensor(PALM_FACE_LOCAL, dtype=torch.float32, device=self.device)
        self.neutral = _neutral_rotation().to(self.device)
        if self.joint_names != [f"joint_{i}.0" for i in range(16)]:
            raise IladBenchError(f"unexpected Allegro joint order {self.joint_names}; use mani-skill==3.0.1's URDF")

    def _adjacent_links(self) -> set[tuple[int, int]]:
        root = ET.parse(self.urdf).getroot()
        adj: set[tuple[int, int]] = set()
        parent: dict[str, str] = {}
        for j in root.findall("joint"):
            p, c = j.find("parent").get("link"), j.find("child").get("link")
            parent[c] = p
        for c, p in parent.items():
            # treat links joined by fixed joints and their parents as one rigid group
            chain = [c, p] + ([parent[p]] if p in parent else [])
            for u in chain:
                for v in chain:
                    if u != v:
                        adj.add((self._link_index[u], self._link_index[v]))
        for n in self.link_names:  # palm-attached proximal links all touch the palm boxes
            if n.startswith("link_") and parent.get(n) == "base_link":
                adj.add((self._link_index[n], self.palm_link))
                adj.add((self.palm_link, self._link_index[n]))
        return adj

    def clamp_qpos(self, qpos: torch.Tensor) -> torch.Tensor:
        """Clip joint angles to the URDF limits."""
        return torch.maximum(torch.minimum(qpos, self.upper), self.lower)

    def link_transforms(self, wrist_pos: torch.Tensor, wrist_rot: torch.Tensor, qpos: torch.Tensor) -> torch.Tensor:
        """World transforms of all links, (B, L, 4, 4), in `self.link_names` order."""
        fk = self.chain.forward_kinematics(qpos)
        local = torch.stack([fk[n].get_matrix() for n in self.link_names], dim=1)  # (B, L, 4, 4)
        base = torch.zeros(qpos.shape[0], 4, 4, dtype=qpos.dtype, device=qpos.device)
        base[:, :3, :3] = wrist_rot @ self.neutral
        base[:, :3, 3] = wrist_pos
        base[:, 3, 3] = 1.0
        return base[:, None] @ local

    def joint_transforms(self, qpos22: torch.Tensor, root: torch.Tensor) -> torch.Tensor:
        """`link_transforms` of the agent's 22-D joints `qpos22` (B, 22; relative to the agent root
        at world position `root`): `float_qpos_to_wrist`, then the root added."""
        wrist_pos, wrist_rot, qpos = float_qpos_to_wrist(qpos22)
        return self.link_transforms(wrist_pos + root, wrist_rot, qpos)

    @staticmethod
    def _apply(tf: torch.Tensor, link: torch.Tensor, local: torch.Tensor) -> torch.Tensor:
        t = tf[:, link]  # (B, P, 4, 4)
        return (t[..., :3, :3] @ local[None, :, :, None]).squeeze(-1) + t[..., :3, 3]

    def keypoints(self, tf: torch.Tensor) -> torch.Tensor:
        """(B, 17, 3) keypoints in `KEYPOINT_LINKS` order (the CEM cost's j)."""
        return self._apply(tf, self.keypoint_link, self.keypoint_local)

    def surface_points(self, tf: torch.Tensor) -> torch.Tensor:
        """(B, P, 3) samples on the hand's collision geometry."""
        return self._apply(tf, self.surface_link, self.surface_local)

    def contact_points(self, tf: torch.Tensor) -> torch.Tensor:
        """(B, 4, 3) finger-pad contact points (index, middle, ring, thumb)."""
        return self._apply(tf, self.contact_link, self.contact_local)

    def palm_center(self, tf: torch.Tensor) -> torch.Tensor:
        """(B, 3) the agent's palm centre (2 cm in front of the palm plate)."""
        return self._apply(tf, torch.tensor([self.palm_link], device=tf.device), self.palm_local[None])[:, 0]

    def palm_face(self, tf: torch.Tensor) -> torch.Tensor:
        """(B, 3) centre of the palm plate's front face."""
        return self._apply(tf, torch.tensor([self.palm_link], device=tf.device), self.palm_face_local[None])[:, 0]

    def spheres(self, tf: torch.Tensor) -> torch.Tensor:
        """(B, S, 3) centres of the self-penetration spheres."""
        return self._apply(tf, self.sphere_link, self.sphere_local)

    def palm_normal(self, wrist_rot: torch.Tensor) -> torch.Tensor:
        """(B, 3) outward normal of the palm (base_link +x)."""
        return (wrist_rot @ self.neutral)[..., :, 0]


@lru_cache(maxsize=4)
def hand_model(device: str = "cpu") -> HandModel:
    """A shared `HandModel` per device (construction parses meshes; it is immutable after)."""
    return HandModel(device=device)
