#!/usr/bin/env bash
# GPU check of the relocate tasks (issue 3) and of demo generation (issue 4), for a machine with a
# CUDA GPU; a few minutes.
#
#   scripts/gpu_check.sh                 # physx_cuda envs with 256, 1024 and 4096 parallel scenes
#   scripts/gpu_check.sh --dry-run       # same code path on physx_cpu, one env (no GPU needed)
#   scripts/gpu_check.sh --num-envs 512  # other sizes; any option of `python -m ilad_bench.bench.gpu_tasks --help`
#
# For each size: builds the env with a different object per parallel scene (8 bottles), checks
# the scenes hold distinct objects, steps random actions, checks the state stays finite, and
# prints steps/s (env steps x num_envs per wall second) and peak GPU memory. Exits non-zero on
# any failure. Uses ./.venv when present, else the python on PATH.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
py=python3
if [ -x "$root/.venv/bin/python" ]; then py="$root/.venv/bin/python"; fi
export MS_SKIP_ASSET_DOWNLOAD_PROMPT=1
export PYTHONUNBUFFERED=1
if [ "${1:-}" != "--dry-run" ]; then
  # SAPIEN's physx_cuda needs libPhysXGpu_64.so, which sapien.physx.enable_gpu() downloads from
  # GitHub on first use; a machine without internet must have it in place beforehand.
  if ! "$py" - <<'PY'
import pathlib, sys
import sapien.physx as px
d = pathlib.Path.home() / ".sapien" / "physx" / px.version()
if not (d / "libPhysXGpu_64.so").exists():
    sys.exit(f"gpu_check: {d}/libPhysXGpu_64.so is missing. SAPIEN downloads it from "
             f"https://github.com/sapien-sim/physx-precompiled/releases/download/{px.version()}/linux-so.zip "
             f"on first GPU use; without internet, unzip that file into {d} first.")
PY
  then exit 2; fi
  if command -v nvidia-smi >/dev/null 2>&1; then
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true
  else
    echo "gpu_check: nvidia-smi not found; is this a GPU machine? (use --dry-run on CPU)" >&2
  fi
fi
"$py" -m ilad_bench.bench.gpu_tasks "$@"

# Demos (issue 4): CEM candidates batched across physx_cuda scenes (one per candidate, paper
# profile: 200), the executing env on physx_cpu. Compares a GPU rollout with the CPU one, makes
# 2 demo attempts, prints demos/h. With --dry-run: the same code on one physx_cpu scene (smoke profile).
echo "== demos: CEM candidates on the GPU =="
if [ "${1:-}" = "--dry-run" ]; then
  "$py" -m ilad_bench.bench.gpu_demos --attempts 1 --profile smoke --dry-run
else
  "$py" -m ilad_bench.bench.gpu_demos --attempts 2
fi
