"""The grasp library: validated grasps per object, synthesized on demand and cached.

`cache_dir()/grasps/{category}/{object_id}-{key}.npz` holds every candidate of one synthesis
run (object frame), its validity from the physics test and its worst displacement; the key
hashes the object's visual mesh, the synthesis and validation settings, `LIBRARY_VERSION` and
torch's CPU kernels where they are not the pinned AVX2 ones (`ilad_bench.numerics.kernel_key`),
so a changed object or setting makes a new file and a finished one is never redone.
"""

from __future__ import annotations

import dataclasses
import io as _io
from pathlib import Path

import numpy as np

from ilad_bench import paths
from ilad_bench.demos.synthesis import Grasps, SynthesisConfig
from ilad_bench.demos.validate import ValidationConfig, diversity
from ilad_bench.errors import IladBenchError
from ilad_bench.io import atomic_write_bytes, hash_json, sha256_file
from ilad_bench.numerics import kernel_key

#: Bump when synthesis or validation code changes what they produce (2: flat resting poses are
#: approached from above, `SynthesisConfig.flat_top_fraction`).
LIBRARY_VERSION = 2


@dataclasses.dataclass
class ObjectGrasps:
    """All candidates of one object, with their physics verdict."""

    object_id: str
    candidates: Grasps
    valid: np.ndarray
    displacement: np.ndarray
    path: Path

    @property
    def grasps(self) -> Grasps:
        """The valid grasps."""
        return self.candidates.subset(self.valid)

    def summary(self) -> dict[str, float | int | str]:
        """Per-object report: candidates, valid, diversity (mean pairwise wrist distance, m)."""
        return {
            "object_id": self.object_id,
            "candidates": int(len(self.candidates)),
            "valid": int(self.valid.sum()),
            "diversity_m": round(diversity(self.grasps), 4),
        }


def _rest_hash(asset) -> str:
    from ilad_bench.io import sha256_bytes
    from ilad_bench.tasks.resting import resting_poses

    return sha256_bytes(np.ascontiguousarray(resting_poses(asset), dtype=np.float64).tobytes())


def library_path(asset, syn: SynthesisConfig, val: ValidationConfig, rest_index: int | None = None) -> Path:
    """Where the grasps of `asset` under these settings are cached (`rest_index`: grasps made
    for that resting pose only; None: candidates cycle through all resting poses)."""
    key = hash_json(
        {
            "mesh": sha256_file(asset.visual_mesh),
            "hulls": [sha256_file(h) for h in asset.collision_meshes],
            "mass": float(asset.mass_kg),
            "syn": dataclasses.asdict(syn),
            "val": dataclasses.asdict(val),
            "rest": _rest_hash(asset),
            "rest_index": rest_index,
            "v": LIBRARY_VERSION,
            **kernel_key(),  # other torch CPU kernels synthesize other bytes (ilad_bench.numerics)
        }
    )[:16]
    tag = "all" if rest_index is None else f"r{rest_index:02d}"
    return paths.cache_dir() / "grasps" / asset.category / f"{asset.object_id}-{tag}-{key}.npz"


def _read(path: Path, object_id: str) -> ObjectGrasps:
    try:
        with np.load(path) as d:
            cand = Grasps.from_dict(d)
            return ObjectGrasps(object_id, cand, d["valid"].astype(bool), d["displacement"], path)
    except (OSError, KeyError, ValueError) as e:
        raise IladBenchError(f"grasp file {path} is unreadable ({e}); delete it and run `ilad-bench grasps synthesize` again") from e


def object_grasps(
    asset, syn: SynthesisConfig | None = None, val: ValidationConfig | None = None, build: bool = True, rest_index: int | None = None
) -> ObjectGrasps:
    """Validated grasps of one object, synthesized and tested if not cached (when `build`).
    Each candidate stays above the table of one resting pose (`tasks.resting`): of pose
    `rest_index`, or cycling through all of them when None."""
    syn = syn or SynthesisConfig()
    val = val or ValidationConfig()
    path = library_path(asset, syn, val, rest_index)
    if path.exists():
        return _read(path, asset.object_id)
    if not build:
        raise IladBenchError(f"no grasps for {asset.object_id} yet; run `ilad-bench grasps synthesize --category {asset.category}`")
    from ilad_bench.demos.energy import object_sdf
    from ilad_bench.demos.hand_model import hand_model
    from ilad_bench.demos.synthesis import synthesize
    from ilad_bench.demos.validate import validate_grasps

    from ilad_bench.tasks.resting import resting_poses

    sdf = object_sdf(asset.visual_mesh)
    rest = resting_poses(asset)
    if rest_index is not None:
        rest = rest[rest_index : rest_index + 1]
    cand, keep = synthesize(hand_model(), sdf, syn, rest_poses=rest)
    passing = cand.subset(keep)
    valid = np.zeros(len(cand), dtype=bool)
    disp = np.full(len(cand), np.inf)
    v, w = validate_grasps(asset, passing, val)
    valid[keep] = v
    disp[keep] = w
    buf = _io.BytesIO()
    np.savez(buf, **cand.to_dict(), valid=valid, displacement=disp)
    atomic_write_bytes(path, buf.getvalue())
    return _read(path, asset.object_id)  # what a later process reads, to the bit


def library_files(asset) -> list[Path]:
    """The library files of `asset` (any settings, any resting pose)."""
    return sorted((paths.cache_dir() / "grasps" / asset.category).glob(f"{asset.object_id}-*.npz"))


def cached_grasps(asset) -> Grasps | None:
    """All valid grasps of `asset` already in the library (any settings, any resting pose), or
    None when there are none."""
    sets = [g for g in (_read(f, asset.object_id).grasps for f in library_files(asset)) if len(g)]
    return Grasps.concat(sets) if sets else None
