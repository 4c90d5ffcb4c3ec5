"""The four built-in methods through the harness entry point (`ilad_bench.harness.job.run_job`)
in the smoke profile, on the real task with the real demo pipeline (issue 5, "Done means")."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from ilad_bench.profiles import load_profile


@pytest.mark.slow
def test_builtin_methods_run_through_the_harness(tmp_path: Path) -> None:
    from ilad_bench.checkpoints import FileCheckpointStore
    from ilad_bench.harness.job import Job, run_job
    from ilad_bench.learning.context import local_context
    from ilad_bench.tasks import RelocateTaskFactory

    before = torch.get_num_threads()
    try:
        prof = load_profile("smoke")
        task = RelocateTaskFactory("bottle", obs_mode="state", backend="physx_cpu")
        for name in ("rl", "rl_pc", "dapg_pc", "ilad"):
            job = Job(method=name, category="bottle", seed=0, profile=prof, out=str(tmp_path))
            res = run_job(job)
            assert res["status"] == "done", res.get("traceback", res)
            spec, cfg, _, run_dir = job.resolve()
            it, state = FileCheckpointStore(Path(res["run_dir"])).latest(restore_rng=False)
            assert Path(res["run_dir"]) == run_dir and it == cfg.iterations
            agent = spec.load_agent(cfg, state, local_context(task, tmp_path / "act", 0))
            obs = {"state": torch.zeros(2, state["state_dim"]), "object_pointcloud": torch.zeros(2, 512, 3)}
            assert agent.act(obs).shape == (2, state["action_dim"])
    finally:
        torch.set_num_threads(before)
