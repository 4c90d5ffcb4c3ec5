"""Object point clouds for the policy (paper Sec. 4.1: the policy sees the object as a point
cloud; the authors sample mesh points without noise).

Two sources, same output `(B, N, 3)` in the table frame:

* `transform_points`: the object's precomputed surface samples moved by its current pose (obs
  mode "state"; what the paper's policy sees; costs one batched matmul).
* `object_points_from_camera`: ManiSkill's native camera point cloud, cropped to the workspace,
  restricted to the object's segmentation id and resampled to N points, with optional Gaussian
  noise and random occlusion (obs mode "pointcloud"; the sim-to-real variant the paper lists as
  a limitation, as DexPoint does).
"""

from __future__ import annotations

import dataclasses

import torch


def quat_rotate(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4) wxyz (two cross products)."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * torch.linalg.cross(u.expand_as(v), v, dim=-1)
    return v + w * t + torch.linalg.cross(u.expand_as(t), t, dim=-1)


def transform_points(points: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
    """Move object-frame points (B, N, 3) by poses (B, 7) [p, q wxyz]; returns (B, N, 3)."""
    return quat_rotate(pose[:, None, 3:7], points) + pose[:, None, :3]


@dataclasses.dataclass(frozen=True)
class CameraCloudConfig:
    """How the camera's point cloud becomes the object's point cloud."""

    num_points: int = 512
    """Points per observation (sampled with replacement when the camera sees fewer)."""
    workspace_low: tuple[float, float, float] = (-0.5, -0.5, -0.01)
    """Lower corner of the crop box (table frame, m)."""
    workspace_high: tuple[float, float, float] = (0.5, 0.5, 0.6)
    """Upper corner of the crop box (table frame, m)."""
    noise_std: float = 0.0
    """Standard deviation (m) of Gaussian noise added to every point."""
    occlusion_prob: float = 0.0
    """Probability that a random ball of radius `occlusion_radius` around a visible object point
    is removed from the cloud (a simple occlusion randomization)."""
    occlusion_radius: float = 0.03


def object_points_from_camera(
    xyzw: torch.Tensor,
    segmentation: torch.Tensor,
    object_seg_id: torch.Tensor,
    cfg: CameraCloudConfig = CameraCloudConfig(),
    generator: torch.Generator | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Crop, segment and resample a camera point cloud.

    Args:
        xyzw: (B, P, 4) points in the table frame, w = 1 for valid pixels (ManiSkill's
            "pointcloud" obs `["pointcloud"]["xyzw"]`).
        segmentation: (B, P, 1) or (B, P) per-point segmentation ids.
        object_seg_id: (B,) the object's id per environment.
        cfg: crop box, number of points, noise and occlusion.
        generator: torch generator for the resampling, noise and occlusion.

    Returns:
        points (B, N, 3) and `visible` (B,) bool: False where the camera saw no point of the
        object (those rows are all zeros).
    """
    xyz = xyzw[..., :3]
    seg = segmentation.reshape(segmentation.shape[0], -1)
    low = torch.as_tensor(cfg.workspace_low, dtype=xyz.dtype, device=xyz.device)
    high = torch.as_tensor(cfg.workspace_high, dtype=xyz.dtype, device=xyz.device)
    mask = (xyzw[..., 3] > 0) & (seg == object_seg_id.reshape(-1, 1).to(seg.dtype))
    mask &= ((xyz >= low) & (xyz <= high)).all(-1)
    if cfg.occlusion_prob > 0:
        b = xyz.shape[0]
        occlude = torch.rand(b, device=xyz.device, generator=generator) < cfg.occlusion_prob
        # centre of the removed ball: one random visible object point per environment
        w = mask.float() + (~mask.any(1, keepdim=True)).float()
        centre_idx = torch.multinomial(w, 1, generator=generator)[:, 0]
        centre = xyz[torch.arange(b, device=xyz.device), centre_idx]
        inside = torch.linalg.norm(xyz - centre[:, None], dim=-1) < cfg.occlusion_radius
        mask &= ~(inside & occlude[:, None])
    visible = mask.any(1)
    weights = mask.float() + (~visible[:, None]).float()  # rows with no point: any index, zeroed below
    idx = torch.multinomial(weights, cfg.num_points, replacement=True, generator=generator)
    pts = torch.gather(xyz, 1, idx[..., None].expand(-1, -1, 3))
    if cfg.noise_std > 0:
        pts = pts + cfg.noise_std * torch.randn(pts.shape, device=pts.device, dtype=pts.dtype, generator=generator)
    pts = torch.where(visible[:, None, None], pts, torch.zeros_like(pts))
    return pts, visible
