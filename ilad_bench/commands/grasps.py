"""`ilad-bench grasps`: the grasp affordance of the floating Allegro hand. Synthesize and
physically validate grasps per object (cached under the asset cache, `grasps/`), train the
GraspCVAE on the train split, and preview grasps drawn on an object."""

from __future__ import annotations

import dataclasses
import json
import time
from typing import Literal

import numpy as np

from ilad_bench.cli import run_subcommand
from ilad_bench.errors import IladBenchError


@dataclasses.dataclass
class Synthesize:
    """Synthesize grasps for every object of a category and split, validate them in SAPIEN,
    and print per object: candidates, valid, diversity (mean pairwise wrist distance)."""

    category: str
    """Object category."""
    split: Literal["train", "test"] = "train"
    """Which objects."""
    per_object: int = 64
    """Candidates optimized per object."""
    steps: int = 200
    """Optimization steps."""
    limit: int | None = None
    """Only the first N objects."""
    seed: int = 0
    """Random seed of the initial poses and the noise."""
    json: bool = False
    """Print JSON lines instead of a table."""


@dataclasses.dataclass
class TrainCvae:
    """Train the GraspCVAE on the valid grasps of the train split (synthesized first where
    missing); the checkpoint is stored with the hash of its training grasps."""

    category: str
    """Object category."""
    per_object: int = 64
    """Candidates per object of the grasp library it trains on."""
    limit: int | None = None
    """Only the first N train objects."""
    epochs: int = 200
    """Training epochs."""
    out: str | None = None
    """Checkpoint path (default: the asset cache's grasps/{category}/cvae-{data hash}.pt)."""


@dataclasses.dataclass
class Preview:
    """Draw up to four valid grasps of one object (lowest energy first) on its surface points:
    grasps already in its library (any resting pose) or, if none, freshly synthesized ones."""

    object: str
    """Object id, e.g. bottle-000."""
    out: str = "grasps.png"
    """Output PNG."""
    per_object: int = 64
    """Candidates per object of the grasp library to draw from."""
    source: Literal["library", "cvae"] = "library"
    """Synthesized-and-validated grasps, or GraspCVAE samples refined by test-time adaptation."""
    checkpoint: str | None = None
    """GraspCVAE checkpoint for --source cvae (default: the newest of the category)."""


def _category_of(object_id: str) -> str:
    from ilad_bench.assets import CATEGORIES

    cat = object_id.split("-")[0]
    if cat not in CATEGORIES:
        raise IladBenchError(f"cannot tell the category of object {object_id!r}; ids look like bottle-000")
    return cat


def run_synthesize(cfg: Synthesize) -> int:
    """`grasps synthesize`."""
    from tqdm import tqdm

    from ilad_bench.assets import load_objects
    from ilad_bench.demos.library import object_grasps
    from ilad_bench.demos.synthesis import SynthesisConfig

    objs = load_objects(cfg.category, cfg.split)[: cfg.limit]
    syn = SynthesisConfig(batch=cfg.per_object, steps=cfg.steps, seed=cfg.seed)
    rows = []
    for a in tqdm(objs, desc=f"grasps {cfg.category}/{cfg.split}", unit="object"):
        t0 = time.perf_counter()
        row = object_grasps(a, syn).summary()
        row["seconds"] = round(time.perf_counter() - t0, 1)
        rows.append(row)
    cand, valid = sum(r["candidates"] for r in rows), sum(r["valid"] for r in rows)
    if cfg.json:
        for r in rows:
            print(json.dumps(r))
    else:
        print(f"{'object':14s} {'candidates':>10s} {'valid':>6s} {'diversity_m':>11s} {'seconds':>8s}")
        for r in rows:
            print(f"{r['object_id']:14s} {r['candidates']:10d} {r['valid']:6d} {r['diversity_m']:11.3f} {r['seconds']:8.1f}")
        print(f"{'total':14s} {cand:10d} {valid:6d}   valid rate {valid / max(1, cand):.1%}")
    return 0


def training_data(category: str, per_object: int, limit: int | None, num_points: int):
    """The GraspCVAE's training set: all valid grasps in the library of each train object
    (synthesizing `per_object` candidates where an object has none yet) and its centred points.
    The data hash covers the grasp files used."""
    import torch

    from ilad_bench.assets import load_objects
    from ilad_bench.demos.cvae import GraspData, grasps_to_vectors, object_points
    from ilad_bench.demos.library import cached_grasps, library_files, object_grasps
    from ilad_bench.demos.synthesis import SynthesisConfig
    from ilad_bench.io import hash_json, sha256_file

    pts, vecs, hashes = [], [], []
    for a in load_objects(category, "train")[:limit]:
        g = cached_grasps(a)
        if g is None:
            g = object_grasps(a, SynthesisConfig(batch=per_object)).grasps
        if len(g) == 0:
            continue
        center, p = object_points(a, num_points)
        pts.append(torch.as_tensor(p))
        vecs.append(grasps_to_vectors(g, center))
        hashes.extend(sha256_file(f) for f in library_files(a))
    return GraspData(pts, vecs, hash_json(hashes))


def run_train_cvae(cfg: TrainCvae) -> int:
    """`grasps train-cvae`."""
    from pathlib import Path

    from ilad_bench import paths
    from ilad_bench.demos.cvae import CVAEConfig, save_checkpoint, train_cvae
    from ilad_bench.demos.hand_model import hand_model

    ccfg = CVAEConfig(epochs=cfg.epochs)
    data = training_data(cfg.category, cfg.per_object, cfg.limit, ccfg.num_points)
    print(f"training on {len(data)} valid grasps of {len(data.points)} objects (data hash {data.data_hash[:12]})")
    model, hist = train_cvae(data, ccfg, hand_model(), log=lambda e, l: print(f"epoch {e:4d} loss {l:.4f}") if e % 20 == 0 else None)
    out = Path(cfg.out) if cfg.out else paths.cache_dir() / "grasps" / cfg.category / f"cvae-{data.data_hash[:16]}.pt"
    save_checkpoint(model, data.data_hash, out, {"category": cfg.category, "loss_history": hist})
    print(out)
    return 0


def run_preview(cfg: Preview) -> int:
    """`grasps preview`."""
    import torch

    from ilad_bench import paths
    from ilad_bench.assets import load_objects
    from ilad_bench.demos.hand_model import hand_model
    from ilad_bench.demos.preview import render_grasps

    cat = _category_of(cfg.object)
    asset = load_objects(cat, object_ids=[cfg.object])[0]
    hand = hand_model()
    if cfg.source == "library":
        from ilad_bench.demos.library import cached_grasps, object_grasps
        from ilad_bench.demos.synthesis import SynthesisConfig

        g = cached_grasps(asset)  # any synthesized so far (all resting poses), else synthesize
        if g is None or len(g) == 0:
            g = object_grasps(asset, SynthesisConfig(batch=cfg.per_object)).grasps
        if len(g) == 0:
            raise IladBenchError(f"no valid grasp of {cfg.object} in its library; try a larger --per-object")
        g = g.subset(np.argsort(g.energy))
        title = f"{cfg.object}: {len(g)} valid grasps (synthesized)"
    else:
        from ilad_bench.demos.cvae import cvae_grasps, load_checkpoint

        ck = cfg.checkpoint
        if ck is None:
            found = sorted((paths.cache_dir() / "grasps" / cat).glob("cvae-*.pt"), key=lambda p: p.stat().st_mtime)
            if not found:
                raise IladBenchError(f"no GraspCVAE checkpoint for {cat}; run `ilad-bench grasps train-cvae --category {cat}`")
            ck = str(found[-1])
        model, _ = load_checkpoint(ck)
        g = cvae_grasps(model, asset, 16, torch.Generator().manual_seed(0))
        title = f"{cfg.object}: GraspCVAE + test-time refinement"
    render_grasps(hand, asset.surface_points(3000), g.wrist_pos, g.wrist_rot, g.qpos, cfg.out, title)
    print(cfg.out)
    return 0


SUBCOMMANDS = {
    "synthesize": (Synthesize, run_synthesize),
    "train-cvae": (TrainCvae, run_train_cvae),
    "preview": (Preview, run_preview),
}


def main(argv: list[str]) -> int:
    """Parse `ilad-bench grasps SUBCOMMAND ...` and run it."""
    return run_subcommand("ilad-bench grasps", SUBCOMMANDS, argv, doc=__doc__)
