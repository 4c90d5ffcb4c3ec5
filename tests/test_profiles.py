"""Profiles: loading, typed overrides, method configs."""

from __future__ import annotations

import dataclasses

import pytest

from ilad_bench.errors import IladBenchError
from ilad_bench.profiles import available_profiles, for_method, load_profile, method_config


@pytest.mark.parametrize("name", ["smoke", "quick", "cpu", "paper"])
def test_shipped_profiles_have_the_harness_fields(name: str) -> None:
    prof = load_profile(name)
    assert prof["profile"] == name
    for key in ("factory", "backend", "obs_mode", "num_envs", "train_objects", "test_objects", "build_assets"):
        assert key in prof["task"]
    for key in ("num", "planner", "grasp_pose", "delta", "execute", "profile", "workers"):
        assert key in prof["demos"]
    for key in ("eval_trials", "eval_train_trials", "eval_every", "eval_seed", "torch_threads", "keep_checkpoints"):
        assert key in prof["harness"]


def test_paper_profile_is_the_papers_protocol() -> None:
    prof = load_profile("paper")
    assert prof["harness"]["eval_trials"] == 100
    assert prof["task"]["train_objects"] == 40
    assert prof["demos"]["num"] == 100 and prof["demos"]["delta"] == 0.06 and prof["demos"]["planner"] == "cem"
    # every profile shares the evaluation seeds, so methods face the same trials
    assert len({load_profile(n)["harness"]["eval_seed"] for n in available_profiles()}) == 1


def test_overrides_are_typed() -> None:
    prof = load_profile("smoke", ["harness.eval_trials=7", "demos.delta=0.1", "demos.grasp_pose=false",
                                  "demos.planner=rrt", "method.ilad.joint_learning_interval=20"])
    assert prof["harness"]["eval_trials"] == 7
    assert prof["demos"]["delta"] == 0.1 and prof["demos"]["grasp_pose"] is False
    assert prof["demos"]["planner"] == "rrt"
    assert prof["method"]["ilad"]["joint_learning_interval"] == 20
    assert load_profile("smoke", ["demos.delta=1"])["demos"]["delta"] == 1.0  # int where a float goes
    with pytest.raises(IladBenchError, match="expected int"):
        load_profile("smoke", ["harness.eval_trials=many"])
    with pytest.raises(IladBenchError, match="expected bool"):
        load_profile("smoke", ["demos.grasp_pose=1"])


def test_a_methods_view_of_a_profile_drops_the_other_methods_settings() -> None:
    prof = load_profile("quick", ["harness.eval_trials=7", "method.ilad.iterations=150", "method.rl.iterations=90"])
    rl = for_method(prof, "rl")
    assert rl["overrides"] == ["harness.eval_trials=7", "method.rl.iterations=90"]
    assert list(rl["method"]) == ["rl"] and rl["method"]["rl"]["iterations"] == 90
    assert rl["harness"]["eval_trials"] == 7 and rl["demos"] == prof["demos"]
    assert for_method(prof, "my_plugin")["method"] == {}
    rl["harness"]["eval_trials"] = 1  # a copy: the sweep's profile is left as it was
    assert prof["harness"]["eval_trials"] == 7 and "ilad" in prof["method"]


def test_unknown_keys_list_the_valid_ones() -> None:
    with pytest.raises(IladBenchError, match="valid keys of \\[harness\\]:.*eval_trials"):
        load_profile("smoke", ["harness.eval_trails=7"])
    with pytest.raises(IladBenchError, match="valid forms"):
        load_profile("smoke", ["tsk.num_envs=2"])
    with pytest.raises(IladBenchError, match="section.key=value"):
        load_profile("smoke", ["eval_trials"])
    with pytest.raises(IladBenchError, match="known profiles: .*paper.*quick.*smoke"):
        load_profile("fast")


@dataclasses.dataclass
class _Cfg:
    iterations: int = 10
    """Iterations."""
    lr: float = 1e-3
    """Learning rate."""
    hidden: tuple[int, ...] = (32, 32)
    """Widths."""


def test_method_config_checks_fields_and_types() -> None:
    prof = load_profile("smoke", ["method.m.iterations=3", "method.m.lr=1", "method.m.hidden=[8]"])
    cfg = method_config(_Cfg, prof, "m")
    assert cfg == _Cfg(iterations=3, lr=1.0, hidden=(8,))
    assert method_config(_Cfg, prof, "other") == _Cfg()
    with pytest.raises(IladBenchError, match="its fields: hidden, iterations, lr"):
        method_config(_Cfg, load_profile("smoke", ["method.m.iters=3"]), "m")
    with pytest.raises(IladBenchError, match="expected int"):
        method_config(_Cfg, load_profile("smoke", ["method.m.iterations=0.5"]), "m")
