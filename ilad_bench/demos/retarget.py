"""The door for human grasps: retarget 21 human hand keypoints (MANO joint order, e.g. from
GraspTTA or a human grasp dataset) to an Allegro grasp by keypoint optimization, as the paper
feeds human affordances to its planner (Sec. 3.1: j^h = J_h(beta, alpha)).

MANO joint order (manopth's 16 joints, then the 5 fingertips):
  0 wrist; 1-3 index MCP, PIP, DIP; 4-6 middle; 7-9 pinky; 10-12 ring; 13-15 thumb CMC, MCP, IP;
  16-20 tips of thumb, index, middle, ring, pinky.
The Allegro has no pinky: index, middle and ring map to the human's index, middle and ring, the
thumb to the thumb; the human wrist maps to the bottom of the Allegro palm.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from ilad_bench.demos.hand_model import HandModel, matrix_to_rot6d, rot6d_to_matrix
from ilad_bench.demos.synthesis import Grasps
from ilad_bench.errors import IladBenchError

NUM_MANO_KEYPOINTS = 21
#: Bottom centre of the Allegro palm, base_link coordinates: the human wrist's counterpart.
ALLEGRO_WRIST_LOCAL = (0.0, 0.0, -0.095)
#: (MANO index, Allegro keypoint index in `KEYPOINT_LINKS` order; -1 = the palm-bottom wrist point).
#: Allegro keypoints: 0 palm centre, 1-4 thumb (link 13, 14, 15, tip), 5-8 index, 9-12 middle, 13-16 ring.
CORRESPONDENCE: tuple[tuple[int, int], ...] = (
    (0, -1),
    (14, 2), (15, 3), (16, 4),  # thumb MCP, IP, tip
    (1, 5), (2, 6), (3, 7), (17, 8),  # index
    (4, 9), (5, 10), (6, 11), (18, 12),  # middle
    (10, 13), (11, 14), (12, 15), (19, 16),  # ring
)
#: Fingertips weigh more: they decide the contacts.
TIP_WEIGHT = 3.0


@dataclasses.dataclass
class RetargetConfig:
    """Keypoint-optimization settings."""

    restarts: int = 64
    """Random initial wrist rotations optimized together; the best is kept."""
    steps: int = 300
    """Adam steps."""
    lr: float = 1e-2
    """Adam step size."""
    scale: float = 1.0
    """Scale applied to the human keypoints about the wrist (an Allegro is ~1.3x a human hand)."""
    seed: int = 0
    """Random seed of the restarts."""


def allegro_keypoints_with_wrist(hand: HandModel, tf: torch.Tensor) -> torch.Tensor:
    """(B, 18, 3): the 17 Allegro keypoints, then the palm-bottom wrist point."""
    wrist = hand._apply(tf, torch.tensor([hand.palm_link]), torch.tensor([ALLEGRO_WRIST_LOCAL], dtype=torch.float32))
    return torch.cat([hand.keypoints(tf), wrist], 1)


def allegro_to_mano(hand: HandModel, wrist_pos: torch.Tensor, wrist_rot: torch.Tensor, qpos: torch.Tensor) -> np.ndarray:
    """(B, 21, 3) human-layout keypoints of Allegro grasps: the corresponded points filled in,
    the rest (thumb CMC, pinky) interpolated. Used to test retargeting on known grasps."""
    with torch.no_grad():
        kp = allegro_keypoints_with_wrist(hand, hand.link_transforms(wrist_pos, wrist_rot, qpos))
    out = torch.zeros(len(qpos), NUM_MANO_KEYPOINTS, 3)
    for m, a in CORRESPONDENCE:
        out[:, m] = kp[:, a]
    out[:, 13] = 0.5 * (kp[:, -1] + kp[:, 2])  # thumb CMC between wrist and thumb MCP
    # a pinky beside the ring finger
    side = kp[:, 13] - kp[:, 9]
    for m, r in ((7, 10), (8, 11), (9, 12), (20, 19)):
        out[:, m] = out[:, r] + side
    return out.numpy()


def retarget(hand: HandModel, human: np.ndarray, cfg: RetargetConfig | None = None) -> tuple[Grasps, float]:
    """Allegro grasp whose keypoints best match 21 human keypoints (MANO order, metres, the
    frame the grasp should be in). Returns (one grasp, RMS keypoint error in m)."""
    cfg = cfg or RetargetConfig()
    human = np.asarray(human, dtype=np.float32)
    if human.shape != (NUM_MANO_KEYPOINTS, 3) or not np.isfinite(human).all():
        raise IladBenchError(f"human keypoints must be a finite (21, 3) array in MANO order, got shape {human.shape}")
    gen = torch.Generator().manual_seed(cfg.seed)
    h = torch.as_tensor(human)
    h = h[0] + cfg.scale * (h - h[0])
    m_idx = torch.tensor([m for m, _ in CORRESPONDENCE])
    a_idx = torch.tensor([a if a >= 0 else 17 for _, a in CORRESPONDENCE])
    target = h[m_idx]
    w = torch.ones(len(CORRESPONDENCE))
    w[[3, 7, 11, 15]] = TIP_WEIGHT
    b = cfg.restarts
    q4 = torch.nn.functional.normalize(torch.randn(b, 4, generator=gen), dim=-1)
    from mani_skill.utils.geometry.rotation_conversions import quaternion_to_matrix

    rot = quaternion_to_matrix(q4)
    base_rot = rot @ hand.neutral
    centroid = target.mean(0)
    pos = centroid - (base_rot @ torch.tensor([0.0, 0.0, -0.04]))  # hand centre on the keypoints' centroid
    q = (hand.lower + hand.upper) / 2 + torch.zeros(b, 16)
    params = [pos.clone().requires_grad_(True), matrix_to_rot6d(rot).clone().requires_grad_(True), q.clone().requires_grad_(True)]
    opt = torch.optim.Adam(params, lr=cfg.lr)
    for _ in range(cfg.steps):
        tf = hand.link_transforms(params[0], rot6d_to_matrix(params[1]), params[2])
        kp = allegro_keypoints_with_wrist(hand, tf)[:, a_idx]
        loss = (w * ((kp - target) ** 2).sum(-1)).sum(-1)
        limit = (torch.relu(params[2] - hand.upper) + torch.relu(hand.lower - params[2])).sum(-1)
        opt.zero_grad()
        (loss + 10 * limit).sum().backward()
        opt.step()
        with torch.no_grad():
            params[2].copy_(hand.clamp_qpos(params[2]))
    with torch.no_grad():
        rot = rot6d_to_matrix(params[1])
        kp = allegro_keypoints_with_wrist(hand, hand.link_transforms(params[0], rot, params[2]))[:, a_idx]
        err = ((kp - target) ** 2).sum(-1).mean(-1)
        i = int(torch.argmin(err))
    g = Grasps(params[0][i : i + 1].detach().numpy(), rot[i : i + 1].numpy(), params[2][i : i + 1].detach().numpy(), err[i : i + 1].numpy())
    return g, float(err[i].sqrt())
