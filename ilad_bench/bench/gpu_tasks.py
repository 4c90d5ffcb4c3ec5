"""GPU check of the relocate task (run by `scripts/gpu_check.sh` on a CUDA machine).

For each batch size (default 256, 1024, 4096): make a `physx_cuda` env over several objects
(a different object per parallel scene), check that the scenes really hold different objects,
reset, step random actions, check that the state stays finite, and print steps/s (env steps x
num_envs per second). Exits non-zero on any failure. `--dry-run` runs the same code path on
physx_cpu with one env (no GPU needed), so the script is tested where there is no GPU.
"""

from __future__ import annotations

import dataclasses
import sys
import time

import tyro


@dataclasses.dataclass
class GpuCheckConfig:
    """Create, step and time physx_cuda relocate envs at several batch sizes."""

    category: str = "bottle"
    num_objects: int = 8
    """Distinct train objects spread over the parallel scenes."""
    num_envs: tuple[int, ...] = (256, 1024, 4096)
    steps: int = 50
    """Timed control steps per batch size (after 5 warm-up steps)."""
    dry_run: bool = False
    """Run on physx_cpu with a single env (checks the code path without a GPU)."""


def check(cfg: GpuCheckConfig) -> list[dict]:
    """Run the check; returns one result row per batch size; raises on failure."""
    import torch

    from ilad_bench.assets import object_ids
    from ilad_bench.tasks import make_vec_env, register_tasks

    register_tasks()

    ids = object_ids(cfg.category, "train")[: cfg.num_objects]
    backend = "physx_cpu" if cfg.dry_run else "physx_cuda"
    sizes = (1,) if cfg.dry_run else cfg.num_envs
    rows = []
    for n in sizes:
        t0 = time.perf_counter()
        env = make_vec_env(cfg.category, n, object_ids=ids, backend=backend, seed=0)
        build_s = time.perf_counter() - t0
        try:
            u = env.unwrapped
            distinct = int(torch.unique(u.asset_idx).numel())
            want = min(len(ids), n) if not cfg.dry_run else 1
            if distinct != want:
                raise RuntimeError(f"{n} envs hold {distinct} distinct objects, expected {want}")
            obs, _ = env.reset(seed=0)
            gen = torch.Generator(device=env.device).manual_seed(0)

            def act() -> torch.Tensor:
                return torch.rand(n, env.single_action_dim, generator=gen, device=env.device) * 2 - 1

            for _ in range(5):
                env.step(act())
            if env.device.type == "cuda":
                torch.cuda.synchronize()
            t1 = time.perf_counter()
            fails = 0
            for _ in range(cfg.steps):
                obs, rew, term, trunc, info = env.step(act())
                fails += int(info["fail"].sum())
            if env.device.type == "cuda":
                torch.cuda.synchronize()
            wall = time.perf_counter() - t1
            if not torch.isfinite(obs["state"]).all() or not torch.isfinite(rew).all():
                raise RuntimeError(f"non-finite observations or rewards at num_envs={n}")
            row = dict(num_envs=n, build_s=round(build_s, 1), steps_per_s=round(cfg.steps * n / wall, 1),
                       control_steps_per_s=round(cfg.steps / wall, 2), fails=fails, distinct_objects=distinct)
            if env.device.type == "cuda":
                row["gpu_mem_gb"] = round(torch.cuda.max_memory_allocated() / 2**30, 2)
            print(row, flush=True)
            rows.append(row)
        finally:
            env.close()
    return rows


def main(argv: list[str] | None = None) -> int:
    """Entry point: print one row per batch size; exit status 1 on failure."""
    cfg = tyro.cli(GpuCheckConfig, args=sys.argv[1:] if argv is None else argv, prog="gpu_check")
    import torch

    if not cfg.dry_run and not torch.cuda.is_available():
        print("gpu_check: no CUDA device (use --dry-run to check the code path on CPU)", file=sys.stderr)
        return 1
    try:
        check(cfg)
    except Exception as e:  # noqa: BLE001 - any failure is the check failing
        print(f"gpu_check FAILED: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    print("gpu_check OK")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
