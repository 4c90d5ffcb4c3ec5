"""Matplotlib previews of grasps: hand surface samples and keypoints drawn on the object."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ilad_bench.demos.hand_model import HandModel
from ilad_bench.io import atomic_path


def render_grasps(hand: HandModel, object_points: np.ndarray, wrist_pos: np.ndarray, wrist_rot: np.ndarray, qpos: np.ndarray, out: Path, title: str = "") -> Path:
    """Draw up to 4 grasps (one panel each, two views) on the object's surface points; PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = min(4, len(qpos))
    fig = plt.figure(figsize=(4 * max(n, 1), 8))
    with torch.no_grad():
        tf = hand.link_transforms(torch.as_tensor(wrist_pos[:n]), torch.as_tensor(wrist_rot[:n]), torch.as_tensor(qpos[:n]))
        surf = hand.surface_points(tf).numpy()
        kp = hand.keypoints(tf).numpy()
        cp = hand.contact_points(tf).numpy()
    for i in range(n):
        for row, (elev, azim) in enumerate(((20, 30), (70, -60))):
            ax = fig.add_subplot(2, max(n, 1), row * n + i + 1, projection="3d")
            o = object_points[:: max(1, len(object_points) // 1500)]
            ax.scatter(o[:, 0], o[:, 1], o[:, 2], s=1, c="tab:gray", alpha=0.4)
            ax.scatter(surf[i, :, 0], surf[i, :, 1], surf[i, :, 2], s=2, c="tab:orange")
            ax.scatter(kp[i, :, 0], kp[i, :, 1], kp[i, :, 2], s=10, c="tab:blue")
            ax.scatter(cp[i, :, 0], cp[i, :, 1], cp[i, :, 2], s=25, c="tab:red")
            allp = np.concatenate([o, surf[i]])
            c, r = allp.mean(0), (allp.max(0) - allp.min(0)).max() / 2
            ax.set_xlim(c[0] - r, c[0] + r)
            ax.set_ylim(c[1] - r, c[1] + r)
            ax.set_zlim(c[2] - r, c[2] + r)
            ax.view_init(elev=elev, azim=azim)
            ax.set_axis_off()
    if title:
        fig.suptitle(title)
    out = Path(out)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png", dpi=80)
    plt.close(fig)
    return out
