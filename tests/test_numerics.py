"""The CPU-numerics pin (ilad_bench.numerics): set only where it is safe, never over the user's
choice, and in effect in the processes the suite starts."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from ilad_bench import numerics

CPUINFO = """processor\t: 0
vendor_id\t: AuthenticAMD
model name\t: AMD EPYC 9R14
flags\t\t: fpu sse sse2 sse4_2 avx avx2 fma avx512f avx512vl
processor\t: 1
flags\t\t: fpu sse
"""


def test_cpuinfo_fields_come_from_the_first_matching_line() -> None:
    assert numerics.cpuinfo_value("model name", CPUINFO) == "AMD EPYC 9R14"
    assert numerics.cpuinfo_value("microcode", CPUINFO) is None
    flags = numerics.cpu_flags(CPUINFO)
    assert {"avx2", "fma", "avx512f"} <= flags and "avx512_vnni" not in flags
    assert numerics.simd_flags(flags) == ["sse4_2", "avx", "avx2", "fma", "avx512f", "avx512vl"]
    assert numerics.cpu_flags("processor : 0\n") == frozenset()


def test_pin_where_the_cpu_has_avx2_and_fma_and_never_over_the_users_value() -> None:
    env: dict[str, str] = {}
    assert numerics.pin_cpu_numerics(env, numerics.cpu_flags(CPUINFO), "x86_64") == "avx2"
    assert env == {"ATEN_CPU_CAPABILITY": "avx2"}
    env = {"ATEN_CPU_CAPABILITY": "avx512"}
    assert numerics.pin_cpu_numerics(env, numerics.cpu_flags(CPUINFO), "x86_64") == "avx512"
    assert env == {"ATEN_CPU_CAPABILITY": "avx512"}
    # no AVX2 + FMA, or not x86-64: torch keeps its own choice (a pinned AVX2 kernel would not run)
    for flags, machine in ((frozenset({"sse2", "avx", "avx2"}), "x86_64"), (frozenset({"avx2", "fma"}), "aarch64")):
        env = {}
        assert numerics.pin_cpu_numerics(env, flags, machine) is None and env == {}


@pytest.mark.skipif(not numerics.REQUIRED_FLAGS <= numerics.cpu_flags(), reason="the CPU has no AVX2 + FMA")
def test_the_pin_is_what_torch_runs_in_a_new_process_after_importing_torch() -> None:
    code = ("import torch\nfrom ilad_bench.numerics import pin_cpu_numerics\npin_cpu_numerics()\n"
            "print(torch.backends.cpu.get_cpu_capability())")
    env = {k: v for k, v in os.environ.items() if k != "ATEN_CPU_CAPABILITY"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "AVX2"
    # the user's own value wins (here the portable kernels, which give other bytes: docs/demos.md)
    out = subprocess.run([sys.executable, "-c", code], env={**env, "ATEN_CPU_CAPABILITY": "default"},
                         capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "DEFAULT"


@pytest.mark.skipif(not numerics.REQUIRED_FLAGS <= numerics.cpu_flags(), reason="the CPU has no AVX2 + FMA")
def test_the_command_pins_before_torch_runs_and_the_doctor_says_so() -> None:
    import json

    env = {k: v for k, v in os.environ.items() if k != "ATEN_CPU_CAPABILITY"}  # conftest pinned this process
    out = subprocess.run([sys.executable, "-m", "ilad_bench.cli", "doctor", "--json"], env=env,
                         capture_output=True, text=True, check=True)
    cpu = json.loads(out.stdout)["cpu"]
    assert cpu["torch_capability"] == "AVX2" and cpu["pinned"] == "avx2"
    assert {"avx2", "fma"} <= set(cpu["simd"])


@pytest.mark.skipif(not numerics.REQUIRED_FLAGS <= numerics.cpu_flags(), reason="the CPU has no AVX2 + FMA")
def test_demos_made_with_other_kernels_get_a_dataset_key_of_their_own() -> None:
    # The pinned kernels add nothing to the key (datasets made before the pin keep their folder:
    # these bottle demos were bottle-train-cem-20-6f1d21bb on every machine from session 9, and
    # are -13b38be2 since session 23's grasp library v2, `LIBRARY_VERSION`); the portable kernels,
    # which plan other bytes, name themselves in it.
    code = ("from ilad_bench.numerics import pin_cpu_numerics, kernel_key\npin_cpu_numerics()\n"
            "from ilad_bench.demos.generate import DemoSpec, dataset_dir\n"
            "ids = ('bottle-004', 'bottle-007', 'bottle-009', 'bottle-012', 'bottle-015', 'bottle-023',"
            " 'bottle-025', 'bottle-028', 'bottle-030', 'bottle-031')\n"  # profile cpu's training bottles
            "print(kernel_key(), dataset_dir(DemoSpec('bottle', 20, profile='smoke', objects=ids), '/d').name)")
    env = {k: v for k, v in os.environ.items() if k != "ATEN_CPU_CAPABILITY"}
    pinned = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    portable = subprocess.run([sys.executable, "-c", code], env={**env, "ATEN_CPU_CAPABILITY": "default"},
                              capture_output=True, text=True, check=True)
    assert pinned.stdout.split() == ["{}", "bottle-train-cem-20-13b38be2"]
    assert portable.stdout.startswith("{'torch_cpu': 'DEFAULT'} bottle-train-cem-20-")
    assert portable.stdout.split()[-1] != "bottle-train-cem-20-13b38be2"
