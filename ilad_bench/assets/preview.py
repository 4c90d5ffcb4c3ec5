"""Contact sheets of built objects (visual mesh and its coloured convex parts per instance) and
the rows of `ilad-bench assets list`."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

from ilad_bench.assets.store import ObjectAsset
from ilad_bench.io import atomic_write_bytes

LIST_COLUMNS = ("object_id", "category", "split", "source", "height_m", "width_m", "depth_m", "volume_m3",
                "mass_kg", "n_hulls", "watertight", "visual_mesh", "collision_meshes")


def asset_row(a: ObjectAsset) -> dict[str, Any]:
    """One `list` row: width is the x extent, depth the y extent, height the z extent."""
    return {
        "object_id": a.object_id, "category": a.category, "split": a.split, "source": a.source,
        "height_m": round(float(a.extents[2]), 4), "width_m": round(float(a.extents[0]), 4),
        "depth_m": round(float(a.extents[1]), 4), "volume_m3": float(f"{a.volume_m3:.4g}"),
        "mass_kg": round(a.mass_kg, 4), "n_hulls": a.n_hulls, "watertight": a.watertight,
        "visual_mesh": str(a.visual_mesh), "collision_meshes": [str(p) for p in a.collision_meshes],
    }


def contact_sheet(assets: list[ObjectAsset], out: str | Path, columns: int = 4) -> Path:
    """Tile the objects' thumbnails (visual mesh | coloured CoACD parts) into one PNG."""
    from PIL import Image

    thumbs = [Image.open(a.thumbnail).convert("RGB") for a in assets if a.thumbnail is not None and a.thumbnail.exists()]
    if not thumbs:
        from ilad_bench.errors import IladBenchError

        raise IladBenchError("no thumbnails to show; build the objects first (`ilad-bench assets build`)")
    w = max(t.width for t in thumbs)
    h = max(t.height for t in thumbs)
    cols = min(columns, len(thumbs))
    rows = (len(thumbs) + cols - 1) // cols
    sheet = Image.new("RGB", (cols * w, rows * h), "white")
    for i, t in enumerate(thumbs):
        sheet.paste(t, ((i % cols) * w, (i // cols) * h))
    buf = io.BytesIO()
    sheet.save(buf, format="PNG")
    out = Path(out)
    atomic_write_bytes(out, buf.getvalue())
    return out
