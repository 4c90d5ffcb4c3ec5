"""GraspCVAE for the Allegro hand (GraspTTA's model, ilad-facts.md, on a robot hand instead of
MANO): a PointNet over the object's point cloud gives the condition; the encoder maps
(grasp, condition) to a Gaussian latent, the decoder maps (latent, condition) to a grasp.
Trained on the physically validated synthesized grasps of the train split; sampling a grasp
for an unseen object takes one forward pass, followed by a short test-time refinement with the
synthesis energy (GraspTTA's test-time adaptation).

A grasp vector is (wrist position relative to the object centre (3), 6-D wrist rotation (6),
16 joint angles): 25 values, object frame.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ilad_bench.demos.hand_model import HandModel, matrix_to_rot6d, rot6d_to_matrix
from ilad_bench.demos.synthesis import Grasps
from ilad_bench.errors import IladBenchError

GRASP_DIM = 25


@dataclasses.dataclass
class CVAEConfig:
    """GraspCVAE architecture and training settings."""

    num_points: int = 1024
    """Object points fed to the PointNet."""
    pointnet: tuple[int, ...] = (64, 128, 256)
    """Per-point layer widths; the last is the condition size."""
    hidden: tuple[int, ...] = (256, 256)
    """Encoder and decoder MLP widths."""
    latent: int = 32
    """Latent dimension."""
    kl_weight: float = 1e-2
    """Weight of the KL term."""
    keypoint_weight: float = 10.0
    """Weight of the hand-keypoint reconstruction loss (GraspTTA's vertex loss analogue)."""
    lr: float = 1e-3
    """Adam learning rate."""
    epochs: int = 200
    """Training epochs."""
    batch: int = 64
    """Grasps per batch."""
    seed: int = 0
    """Random seed."""


class PointNet(nn.Module):
    """Shared per-point MLP (1-D convolutions) and max-pooling."""

    def __init__(self, widths: tuple[int, ...]) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c = 3
        for i, w in enumerate(widths):
            layers.append(nn.Conv1d(c, w, 1))
            if i < len(widths) - 1:
                layers.append(nn.ReLU())
            c = w
        self.net = nn.Sequential(*layers)

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """(B, N, 3) -> (B, widths[-1])."""
        return self.net(points.transpose(1, 2)).amax(-1)


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class GraspCVAE(nn.Module):
    """Conditional VAE over grasp vectors, conditioned on an object point cloud."""

    def __init__(self, cfg: CVAEConfig) -> None:
        super().__init__()
        self.cfg = cfg
        c = cfg.pointnet[-1]
        self.pointnet = PointNet(cfg.pointnet)
        self.encoder = _mlp([GRASP_DIM + c, *cfg.hidden, 2 * cfg.latent])
        self.decoder = _mlp([cfg.latent + c, *cfg.hidden, GRASP_DIM])

    def condition(self, points: torch.Tensor) -> torch.Tensor:
        """PointNet embedding of centred object points (B, N, 3)."""
        return self.pointnet(points)

    def forward(self, grasp: torch.Tensor, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Reconstruction (B, 25), latent mean and log-variance."""
        cond = self.condition(points)
        mu, logvar = self.encoder(torch.cat([grasp, cond], -1)).chunk(2, -1)
        z = mu + torch.randn_like(mu) * (0.5 * logvar).exp()
        return self.decoder(torch.cat([z, cond], -1)), mu, logvar

    @torch.no_grad()
    def sample(self, points: torch.Tensor, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """`n` grasp vectors (n, 25) for one object's centred points (N, 3)."""
        cond = self.condition(points[None]).expand(n, -1)
        z = torch.randn(n, self.cfg.latent, generator=generator)
        return self.decoder(torch.cat([z, cond], -1))


def grasps_to_vectors(g: Grasps, center: np.ndarray) -> torch.Tensor:
    """Object-frame grasps -> (N, 25) vectors relative to the object centre."""
    pos = torch.as_tensor(g.wrist_pos - center, dtype=torch.float32)
    return torch.cat([pos, matrix_to_rot6d(torch.as_tensor(g.wrist_rot)), torch.as_tensor(g.qpos)], -1)


def vectors_to_grasps(v: torch.Tensor, center: np.ndarray, hand: HandModel) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(N, 25) -> wrist_pos (object frame), wrist_rot, clamped qpos."""
    return v[:, :3] + torch.as_tensor(center, dtype=torch.float32), rot6d_to_matrix(v[:, 3:9]), hand.clamp_qpos(v[:, 9:])


def cvae_loss(model: GraspCVAE, hand: HandModel, grasp: torch.Tensor, points: torch.Tensor) -> dict[str, torch.Tensor]:
    """Reconstruction (vector + hand keypoints) and KL terms, and their weighted sum "total"."""
    recon, mu, logvar = model(grasp, points)
    rec = ((recon - grasp) ** 2).mean()
    kp_true = hand.keypoints(hand.link_transforms(grasp[:, :3], rot6d_to_matrix(grasp[:, 3:9]), grasp[:, 9:]))
    kp_pred = hand.keypoints(hand.link_transforms(recon[:, :3], rot6d_to_matrix(recon[:, 3:9]), recon[:, 9:]))
    kp = ((kp_pred - kp_true) ** 2).sum(-1).mean()
    kl = (-0.5 * (1 + logvar - mu**2 - logvar.exp()).sum(-1)).mean()
    total = rec + model.cfg.keypoint_weight * kp + model.cfg.kl_weight * kl
    return {"total": total, "recon": rec, "keypoints": kp, "kl": kl}


@dataclasses.dataclass
class GraspData:
    """Training set: per object its centred points and its valid grasps as vectors."""

    points: list[torch.Tensor]
    vectors: list[torch.Tensor]
    data_hash: str

    def __len__(self) -> int:
        return sum(len(v) for v in self.vectors)


def train_cvae(data: GraspData, cfg: CVAEConfig, hand: HandModel, log=None) -> tuple[GraspCVAE, list[float]]:
    """Train a GraspCVAE; returns it and the mean loss per epoch."""
    if len(data) == 0:
        raise IladBenchError("no valid grasps to train the GraspCVAE on; run `ilad-bench grasps synthesize` first")
    torch.manual_seed(cfg.seed)
    model = GraspCVAE(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    obj_idx = torch.cat([torch.full((len(v),), i) for i, v in enumerate(data.vectors)])
    vecs = torch.cat(data.vectors)
    pts = torch.stack(data.points)
    history = []
    gen = torch.Generator().manual_seed(cfg.seed)
    for epoch in range(cfg.epochs):
        perm = torch.randperm(len(vecs), generator=gen)
        total = 0.0
        for s in range(0, len(perm), cfg.batch):
            b = perm[s : s + cfg.batch]
            loss = cvae_loss(model, hand, vecs[b], pts[obj_idx[b]])
            opt.zero_grad()
            loss["total"].backward()
            opt.step()
            total += float(loss["total"].detach()) * len(b)
        history.append(total / len(perm))
        if log is not None:
            log(epoch, history[-1])
    return model, history


def save_checkpoint(model: GraspCVAE, data_hash: str, path: Path, extra: dict | None = None) -> Path:
    """Store the model with its config and the hash of the grasps it learned from."""
    from ilad_bench.io import atomic_torch_save

    atomic_torch_save({"state_dict": model.state_dict(), "config": dataclasses.asdict(model.cfg), "data_hash": data_hash, **(extra or {})}, path)
    return path


def load_checkpoint(path: Path) -> tuple[GraspCVAE, dict]:
    """Rebuild a GraspCVAE from `save_checkpoint`'s file."""
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
        cfg = CVAEConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in ckpt["config"].items()})
        model = GraspCVAE(cfg)
        model.load_state_dict(ckpt["state_dict"])
    except (OSError, KeyError, RuntimeError, TypeError) as e:
        raise IladBenchError(f"GraspCVAE checkpoint {path} is unreadable ({e}); retrain with `ilad-bench grasps train-cvae`") from e
    model.eval()
    return model, ckpt


def object_points(asset, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(centre (3,), centred surface points (n, 3)) of an object: the CVAE's input."""
    center = np.asarray(asset.surface_points(4096, seed=1).mean(0), dtype=np.float32)
    return center, (asset.surface_points(n, seed=0) - center).astype(np.float32)


def cvae_grasps(model: GraspCVAE, asset, n: int, generator: torch.Generator | None = None, refine_steps: int = 50) -> Grasps:
    """Sample `n` grasps for any object (seen or not) and refine them with the synthesis
    energy for `refine_steps` noise-free steps (GraspTTA's test-time adaptation)."""
    from ilad_bench.demos.energy import object_sdf
    from ilad_bench.demos.hand_model import hand_model
    from ilad_bench.demos.synthesis import optimize

    hand = hand_model()
    center, pts = object_points(asset, model.cfg.num_points)
    v = model.sample(torch.as_tensor(pts), n, generator)
    wp, wr, q = vectors_to_grasps(v, center, hand)
    if refine_steps > 0:
        sdf = object_sdf(asset.visual_mesh)
        gen = generator if generator is not None else torch.Generator().manual_seed(0)
        wp, wr, q, e = optimize(hand, sdf, wp, wr, q, refine_steps, 5e-3, 0.0, gen)
        energy = e["total"].numpy()
    else:
        energy = np.full(n, np.nan, dtype=np.float32)
    return Grasps(wp.numpy().astype(np.float32), wr.numpy().astype(np.float32), q.numpy().astype(np.float32), energy.astype(np.float32))
