"""What devices this machine offers the suite: a Vulkan render device (SAPIEN) and CUDA (torch).

Low in the stack so that `ilad-bench doctor`, the commands that render and the benchmarks ask
the same probes. Nothing heavy is imported until a probe runs.
"""

from __future__ import annotations


def vulkan_status() -> tuple[bool, str]:
    """Whether SAPIEN finds a Vulkan render device, and a one-line description."""
    try:
        import sapien

        summary = sapien.render.get_device_summary()
    except Exception as e:  # noqa: BLE001 - any failure means no rendering
        return False, f"unavailable ({type(e).__name__}: {e})"
    ok = "Supported: 1" in summary or "supported: 1" in summary.lower()
    lines = [ln.strip() for ln in summary.splitlines() if ln.strip()]
    return ok, "; ".join(lines[:3]) if lines else "no devices"


def cuda_status() -> tuple[bool, str]:
    """Whether torch sees a CUDA device."""
    try:
        import torch

        if torch.cuda.is_available():
            return True, torch.cuda.get_device_name(0)
        return False, "no CUDA device"
    except Exception as e:  # noqa: BLE001
        return False, f"unavailable ({e})"
