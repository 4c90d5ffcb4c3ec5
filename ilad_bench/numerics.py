"""Pinned CPU numerics: the same settings give the same bytes on x86-64 machines of different
generations.

PyTorch picks its CPU kernels at run time by the vector instructions the CPU has (ATen's
DEFAULT, AVX2 or AVX512 kernels). Kernels of other widths may sum in another order and round
differently. Measured (2 smoke-CEM bottle demos, fresh grasp cache each time; docs/demos.md): on
an AVX2 VM, `ATEN_CPU_CAPABILITY=default` gave every grasp-library file and the demo file other
bytes, while numpy's, OpenBLAS's and MKL's dispatch changed nothing; on an AVX-512 VM, the AVX512
kernels and the AVX2 ones gave the AVX2 VM's bytes. So the suite pins ATen's kernels to AVX2
wherever the CPU has AVX2 and FMA (every x86-64 machine of the last decade): one kernel width
for every run, at no measured cost in bytes, and leaves machines without them to torch's own
choice. Grasps and demos made under other kernels get cache keys of their own (`kernel_key`).
Provenance records the capability in effect (`machine.torch_cpu_capability`).

The pin must be set before torch runs its first CPU operation (importing torch is fine): the
`ilad-bench` command and the tests do it first thing (`pin_cpu_numerics`), and worker
processes inherit it. Library users call `ilad_bench.numerics.pin_cpu_numerics()` first. A value
the user set (`ATEN_CPU_CAPABILITY=avx512`, say) is kept.
"""

from __future__ import annotations

import os
import platform
from collections.abc import MutableMapping
from pathlib import Path

#: The environment variable ATen reads once, at its first CPU dispatch, and the value pinned.
PIN_VAR = "ATEN_CPU_CAPABILITY"
PIN_VALUE = "avx2"
#: CPU flags (as /proc/cpuinfo names them) the pinned kernels need.
REQUIRED_FLAGS = frozenset({"avx2", "fma"})
#: The vector-extension flags provenance records (what the machine could have used).
SIMD_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512vl", "avx512_vnni", "avx512_bf16", "amx_tile")


def cpuinfo_value(key: str, cpuinfo: str | None = None) -> str | None:
    """The value of the first `key` line of /proc/cpuinfo (or of the text `cpuinfo`), e.g.
    "model name" or "flags"; None where there is none (not Linux, or no such line)."""
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace")
        except OSError:
            return None
    for line in cpuinfo.splitlines():
        name, sep, value = line.partition(":")
        if sep and name.strip() == key:
            return value.strip()
    return None


def cpu_flags(cpuinfo: str | None = None) -> frozenset[str]:
    """The CPU's feature flags (/proc/cpuinfo's `flags`, or those of the text `cpuinfo`); empty
    where there are none (not Linux, not x86)."""
    return frozenset((cpuinfo_value("flags", cpuinfo) or "").split())


def simd_flags(flags: frozenset[str] | None = None) -> list[str]:
    """The vector extensions of `SIMD_FLAGS` that the CPU has, in that order."""
    have = cpu_flags() if flags is None else flags
    return [f for f in SIMD_FLAGS if f in have]


def pin_cpu_numerics(environ: MutableMapping[str, str] | None = None, flags: frozenset[str] | None = None,
                     machine: str | None = None) -> str | None:
    """Pin ATen's CPU kernels to AVX2 (`ATEN_CPU_CAPABILITY=avx2` in `environ`, default
    os.environ) when it is unset and the CPU is x86-64 with AVX2 and FMA. Returns the value in
    effect: the pinned or the user's own, or None where torch chooses (no AVX2, not x86-64)."""
    env = os.environ if environ is None else environ
    if env.get(PIN_VAR):
        return env[PIN_VAR]
    arch = (machine or platform.machine()).lower()
    if arch not in ("x86_64", "amd64"):
        return None
    if not REQUIRED_FLAGS <= (cpu_flags() if flags is None else flags):
        return None
    env[PIN_VAR] = PIN_VALUE
    return PIN_VALUE


def kernel_key() -> dict[str, str]:
    """The part of a cache key that names torch's CPU kernels: empty under AVX2 (the pinned
    kernels, so every key made before the pin stays valid), else `{"torch_cpu": capability}`
    (e.g. DEFAULT or AVX512), so that grasps and demos made with other kernels, whose bytes
    may differ (the portable ones did, docs/demos.md), get a cache entry of their own instead of
    being mixed with the AVX2 ones."""
    import torch

    capability = torch.backends.cpu.get_cpu_capability()
    return {} if capability == "AVX2" else {"torch_cpu": capability}
