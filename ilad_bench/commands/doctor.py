"""`ilad-bench doctor`: what this machine offers the suite."""

from __future__ import annotations

import dataclasses
import importlib.metadata as md
import platform
import sys

import tyro

from ilad_bench import paths
from ilad_bench.devices import cuda_status, vulkan_status


@dataclasses.dataclass
class DoctorConfig:
    """Report versions of python, torch, mani-skill, sapien and coacd; whether a Vulkan render
    device and CUDA are usable; where the asset cache is and what it holds."""

    json: bool = False
    """Print the report as JSON instead of text."""


def _version(dist: str) -> str:
    try:
        return md.version(dist)
    except md.PackageNotFoundError:
        return "not installed"


def cache_summary() -> dict[str, object]:
    """Location of the asset cache and how many built objects it holds per category."""
    root = paths.cache_dir()
    counts: dict[str, int] = {}
    total_bytes = 0
    if root.exists():
        for f in root.rglob("*"):
            if f.is_file():
                total_bytes += f.stat().st_size
                if f.name == "object.json":
                    cat = f.parent.parent.name
                    counts[cat] = counts.get(cat, 0) + 1
    return {"path": str(root), "exists": root.exists(), "objects": counts, "megabytes": round(total_bytes / 2**20, 1)}


def _cpu() -> dict[str, object]:
    """The CPU's model and vector extensions, and the kernels torch runs (ilad_bench.numerics)."""
    import os

    import torch

    from ilad_bench import numerics
    from ilad_bench.harness.provenance import cpu_model

    return {"model": cpu_model(), "simd": numerics.simd_flags(), "torch_capability": torch.backends.cpu.get_cpu_capability(),
            "pinned": os.environ.get(numerics.PIN_VAR)}


def report() -> dict[str, object]:
    """Collect the doctor report as a dict."""
    vk_ok, vk = vulkan_status()
    cuda_ok, cuda = cuda_status()
    return {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "versions": {d: _version(d) for d in ("ilad-bench", "torch", "mani-skill", "sapien", "coacd", "trimesh", "gymnasium")},
        "cpu": _cpu(),
        "vulkan": {"usable": vk_ok, "detail": vk},
        "cuda": {"usable": cuda_ok, "detail": cuda},
        "asset_cache": cache_summary(),
    }


def main(argv: list[str]) -> int:
    """Print the doctor report."""
    cfg = tyro.cli(DoctorConfig, args=argv, prog="ilad-bench doctor")
    rep = report()
    if cfg.json:
        import json

        print(json.dumps(rep, indent=2))
        return 0
    print(f"python      {rep['python']}  ({rep['platform']})")
    for d, v in rep["versions"].items():  # type: ignore[union-attr]
        print(f"{d:<12}{v}")
    cpu = rep["cpu"]
    # the `ilad-bench` command pins the kernels (ilad_bench.numerics) unless the user set them
    pin = f" (ATEN_CPU_CAPABILITY={cpu['pinned']})" if cpu["pinned"] else " (torch's own choice)"  # type: ignore[index]
    print(f"cpu         {cpu['model'] or 'unknown'}  ({' '.join(cpu['simd']) or 'no flags'}); torch kernels {cpu['torch_capability']}{pin}")  # type: ignore[index]
    vk, cu, cache = rep["vulkan"], rep["cuda"], rep["asset_cache"]
    print(f"vulkan      {'yes' if vk['usable'] else 'NO'}  {vk['detail']}")  # type: ignore[index]
    if not vk["usable"]:  # type: ignore[index]
        print("            camera (pointcloud) observations need Vulkan; state obs work without it.")
        print("            fix (root, Debian bookworm): ./scripts/bootstrap.sh installs Mesa lavapipe from bookworm-backports")
    print(f"cuda        {'yes' if cu['usable'] else 'no'}  {cu['detail']}")  # type: ignore[index]
    objs = cache["objects"] or {}  # type: ignore[index]
    held = ", ".join(f"{k}: {v}" for k, v in sorted(objs.items())) or "empty"
    print(f"asset cache {cache['path']}  ({held}; {cache['megabytes']} MB)")  # type: ignore[index]
    return 0
