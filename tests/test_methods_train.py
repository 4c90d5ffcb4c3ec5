"""Every built-in method trains a few iterations on the real relocate task in the smoke profile,
through the plugin API, with a small MethodContext (issue 5, "Done means"): checkpoints load and
act, the same seed gives identical results, and a killed run resumed equals an uninterrupted one.

DAPG+PC and ILAD train here on SCRIPTED stand-in demos (`ilad_bench.learning.scripted`: recorded
rollouts of a hand-written reach-and-close policy), not on the paper's demo pipeline.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import pytest
import torch

from ilad_bench.errors import IladBenchError
from ilad_bench.learning.context import local_context
from ilad_bench.learning.scripted import RecordedDemos, record_scripted_demos
from ilad_bench.methods import load_method
from ilad_bench.profiles import load_profile

CATEGORY = "bottle"


@pytest.fixture(scope="module", autouse=True)
def one_thread() -> Any:
    """Jobs run single-threaded (the harness's torch_threads = 1); 2 shared cores thrash otherwise."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def task() -> Any:
    from ilad_bench import assets
    from ilad_bench.tasks import RelocateTaskFactory

    ids = list(assets.object_ids(CATEGORY, "train"))[:2]
    return RelocateTaskFactory(CATEGORY, obs_mode="state", backend="physx_cpu", object_ids=ids)


@pytest.fixture(scope="module")
def demos(task: Any) -> RecordedDemos:
    """SCRIPTED stand-in demos (4 partial reach trajectories of 20 steps), recorded on the task."""
    return record_scripted_demos(task, 4, num_envs=1, seed=0, steps=20)


def smoke_config(name: str, **changes: Any) -> Any:
    from ilad_bench.harness.job import build_config

    spec = load_method(name)
    return spec, dataclasses.replace(build_config(spec, load_profile("smoke")), **changes)


def train(name: str, task: Any, demos: RecordedDemos, run_dir: Path, seed: int = 0, **changes: Any):
    spec, cfg = smoke_config(name, **changes)
    ctx = local_context(task, run_dir, seed, load_demos=(lambda: demos) if spec.needs_demos(cfg) else None)
    spec.train(cfg, ctx)
    return spec, cfg, ctx


def assert_same_state(a: Any, b: Any, path: str = "state") -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            if k != "__ilad_bench_harness__":
                assert_same_state(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same_state(x, y, f"{path}[{i}]")
    elif isinstance(a, torch.Tensor):
        assert torch.equal(a, b), path
    else:
        assert a == b, path


def learning_rows(ctx: Any) -> list[tuple[int, dict[str, float]]]:
    return [(it, {k: v for k, v in row.items() if not k.startswith("time_")}) for it, row in ctx.logger.rows]


@pytest.mark.parametrize("name", ["rl", "rl_pc", "dapg_pc", "ilad"])
def test_method_trains_in_smoke_profile_and_checkpoint_acts(name: str, task: Any, demos: RecordedDemos, tmp_path: Path) -> None:
    spec, cfg, ctx = train(name, task, demos, tmp_path)
    rows = ctx.logger.rows
    assert [it for it, _ in rows] == list(range(cfg.iterations))
    for _, row in rows:
        assert all(math.isfinite(v) for v in row.values()), row
        assert row["env_steps"] > 0 and 0.0 < row["kl"] <= cfg.kl_target
    jl = [it for it, row in rows if "bc_joint_loss" in row]
    uses_demos = name in ("dapg_pc", "ilad")
    assert jl == ([k for k in range(cfg.iterations) if k % cfg.joint_learning_interval == 0] if name in ("rl_pc", "ilad") else [])
    assert all(("demo_weight_mean" in row) == uses_demos for _, row in rows)
    # only ILAD learns a demo advantage A_phi; its statistics are logged every iteration
    assert all(("demo_advantage_std" in row) == (name == "ilad") for _, row in rows)
    if name == "ilad":
        assert all(row["demo_advantage_std"] >= 0.0 and 0.0 <= row["demo_advantage_negative"] <= 1.0 for _, row in rows)
    it, state = ctx.checkpoints.latest()
    assert it == cfg.iterations == state["iteration"]
    agent = spec.load_agent(cfg, state, ctx)
    env = task.make(1, split="train", seed=5)
    try:
        obs, _ = env.reset(seed=[5])
        batch = {k: torch.cat([v, v, v]) for k, v in obs.items()}
        a1, a2 = agent.act(batch, deterministic=True), agent.act(batch, deterministic=True)
        assert a1.shape == (3, env.single_action_dim) and torch.equal(a1, a2) and torch.equal(a1[0], a1[2])
        assert float(a1.abs().max()) <= 1.0
        assert not torch.equal(agent.act(batch, deterministic=False), a1)
        obs, reward, *_ = env.step(a1[:1])
        assert torch.isfinite(torch.as_tensor(reward)).all()
    finally:
        env.close()


def test_same_seed_gives_identical_results(task: Any, demos: RecordedDemos, tmp_path: Path) -> None:
    _, _, a = train("ilad", task, demos, tmp_path / "a", seed=3, iterations=2)
    _, _, b = train("ilad", task, demos, tmp_path / "b", seed=3, iterations=2)
    assert learning_rows(a) == learning_rows(b)
    assert_same_state(a.checkpoints.latest()[1], b.checkpoints.latest()[1])
    _, _, c = train("ilad", task, demos, tmp_path / "c", seed=4, iterations=2)
    assert learning_rows(c) != learning_rows(a)


class Killed(Exception):
    pass


@pytest.mark.slow
def test_killed_run_resumes_to_the_uninterrupted_result(task: Any, demos: RecordedDemos, tmp_path: Path) -> None:
    _, cfg, full = train("ilad", task, demos, tmp_path / "full", seed=1)
    spec, cfg = smoke_config("ilad")

    def kill_at_2(it: int, metrics: dict, agent: Any) -> None:
        if it == 2:
            raise Killed

    ctx = local_context(task, tmp_path / "killed", 1, load_demos=lambda: demos, on_report=kill_at_2)
    with pytest.raises(Killed):
        spec.train(cfg, ctx)
    assert ctx.checkpoints.latest()[0] == 2
    resumed = local_context(task, tmp_path / "killed", 1, load_demos=lambda: demos)
    spec.train(cfg, resumed)
    assert [it for it, _ in resumed.logger.rows] == [2]
    assert learning_rows(resumed)[0] == learning_rows(full)[2]
    assert_same_state(resumed.checkpoints.latest()[1], full.checkpoints.latest()[1])


def test_demo_method_without_demos_is_an_error(task: Any, tmp_path: Path) -> None:
    spec, cfg = smoke_config("ilad")
    with pytest.raises(IladBenchError, match="needs demonstrations"):
        spec.train(cfg, local_context(task, tmp_path, 0))


def test_example_plugin_trains_through_the_api(task: Any, tmp_path: Path) -> None:
    from test_methods_registry import install_example_plugin

    install_example_plugin()
    spec = load_method("example_reinforce")
    cfg = spec.config_cls(iterations=2, trajectories_per_iter=2, num_envs=1)
    ctx = local_context(task, tmp_path, 0)
    spec.train(cfg, ctx)
    assert [it for it, _ in ctx.logger.rows] == [0, 1]
    it, state = ctx.checkpoints.latest()
    agent = spec.load_agent(cfg, state, ctx)
    env = task.make(1, split="train", seed=0)
    try:
        obs, _ = env.reset(seed=[0])
        assert agent.act(obs).shape == (1, env.single_action_dim)
    finally:
        env.close()
