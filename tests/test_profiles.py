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


def test_result_labels_name_only_overrides_that_can_change_a_result() -> None:
    from ilad_bench.profiles import NOT_HASHED, changes_results, profile_label

    assert profile_label("cpu") == "cpu"
    assert profile_label("cpu", ["method.ilad.lambda0_prime=0", "harness.cores_per_job=1"]) == "cpu + method.ilad.lambda0_prime=0"
    assert profile_label("cpu", ["harness.cores_per_job=1", "demos.workers=2", "task.rollout=gym"]) == "cpu"
    assert profile_label("quick", ["harness.eval_trials=7", "demos.num=5"]) == "quick + harness.eval_trials=7 demos.num=5"
    # every setting left out of the config hash is left out of the label, and only those
    for section, keys in NOT_HASHED.items():
        for key in keys:
            assert not changes_results(f"{section}.{key}=1")
    assert changes_results("harness.eval_seed=1") and changes_results("method.rl.cores_per_job=1")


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
    # another method (a plugin) with an `iterations` field gets smoke's shared [methods] value
    assert method_config(_Cfg, prof, "other") == _Cfg(iterations=load_profile("smoke")["methods"]["iterations"])
    with pytest.raises(IladBenchError, match="its fields: hidden, iterations, lr"):
        method_config(_Cfg, load_profile("smoke", ["method.m.iters=3"]), "m")
    with pytest.raises(IladBenchError, match="expected int"):
        method_config(_Cfg, load_profile("smoke", ["method.m.iterations=0.5"]), "m")


def test_shared_method_settings_reach_every_method_with_the_field(tmp_path) -> None:
    path = tmp_path / "mine.toml"
    path.write_text('extends = "smoke"\n[methods]\niterations = 7\nlr = 0.5\n[method.m]\nlr = 0.25\n')
    prof = load_profile(str(path))
    assert prof["profile"] == "mine" and prof["harness"] == load_profile("smoke")["harness"]  # the base's sections
    assert method_config(_Cfg, prof, "m") == _Cfg(iterations=7, lr=0.25)  # its own section wins
    assert method_config(_Cfg, prof, "p") == _Cfg(iterations=7, lr=0.5)
    fields = {f.name for f in dataclasses.fields(_Cfg)}
    view = for_method(prof, "m", fields)
    assert view["method"] == {"m": {"iterations": 7, "lr": 0.25}} and "methods" not in view
    # the same settings written in the method's own section: the same view (so the same hashes)
    same = tmp_path / "same.toml"
    same.write_text('extends = "smoke"\n[methods]\n[method.m]\niterations = 7\nlr = 0.25\n')
    assert for_method(load_profile(str(same)), "m", fields)["method"] == view["method"]
    # a keyword the method does not have is not given to it
    assert "pointnet_widths" not in for_method(load_profile("smoke"), "m", fields)["method"].get("m", {})
    # --set methods.k wins over every method's own section and reaches each job's view
    over = load_profile(str(path), ["methods.lr=2"])
    assert method_config(_Cfg, over, "m").lr == 2.0 and method_config(_Cfg, over, "p").lr == 2.0
    assert for_method(over, "m", fields)["overrides"] == ["methods.lr=2"]
    assert for_method(over, "rl", {"iterations"})["overrides"] == []  # not a field of that method
    with pytest.raises(IladBenchError, match="expected float"):
        load_profile(str(path), ["methods.lr=fast"])


def test_a_shared_setting_no_method_has_is_refused() -> None:
    from ilad_bench.profiles import check_shared_overrides

    check_shared_overrides(load_profile("quick", ["methods.iterations=5"]), {"iterations", "lr"})
    with pytest.raises(IladBenchError, match="no method being run has a field 'iteratons'"):
        check_shared_overrides(load_profile("quick", ["methods.iteratons=5"]), {"iterations", "lr"})


def test_extends_merges_tables_and_refuses_cycles(tmp_path) -> None:
    cpu, quick = load_profile("cpu"), load_profile("quick")
    assert cpu["task"] == quick["task"] and cpu["demos"]["num"] == quick["demos"]["num"]
    assert (cpu["demos"]["lam"], quick["demos"]["lam"]) == (10.0, 100.0)  # cpu takes the paper's reach
    assert cpu["harness"]["eval_every"] != quick["harness"]["eval_every"]
    assert cpu["harness"]["eval_trials"] == quick["harness"]["eval_trials"]  # merged key by key
    assert cpu["methods"]["iterations"] > quick["methods"]["iterations"]
    assert cpu["methods"]["pointnet_widths"] == quick["methods"]["pointnet_widths"]
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text(f'extends = "{b}"\n')
    b.write_text(f'extends = "{a}"\n')
    with pytest.raises(IladBenchError, match="extends itself"):
        load_profile(str(a))


@pytest.mark.parametrize("name", ["smoke", "quick", "cpu", "paper"])
def test_shipped_shared_settings_are_fields_of_a_builtin_method(name: str) -> None:
    from ilad_bench.methods import load_method

    fields = set()
    for m in ("rl", "rl_pc", "dapg_pc", "ilad", "scripted"):
        fields |= {f.name for f in dataclasses.fields(load_method(m).config_cls)}
    assert set(load_profile(name)["methods"]) <= fields


def test_the_closing_length_reaches_the_demos_and_is_hashed_only_when_changed(monkeypatch) -> None:
    """`demos.close_steps`: a profile's closing length is handed to the demo generator; at its
    default (`CLOSE_STEPS`, what runs before the setting had) it stays out of the settings the
    config hash sees, so earlier run folders and leaderboard rows keep their hashes."""
    import ilad_bench.demos as demos
    from ilad_bench.demos.defaults import CLOSE_STEPS
    from ilad_bench.harness.common import settings_view
    from ilad_bench.harness.job import demo_path
    from ilad_bench.profiles import check_harness_sections

    seen: dict = {}
    monkeypatch.setattr(demos, "ensure_demos", lambda *a, **kw: seen.update(kw) or "x.h5")
    for sets, want in (([], CLOSE_STEPS), (["demos.close_steps=20"], 20)):
        prof = load_profile("smoke", sets)
        demo_path(prof, "bottle", ["bottle-004"])
        assert seen["close_steps"] == want
        view = settings_view({"profile": prof, "method": "ilad"})["profile"]["demos"]
        assert ("close_steps" in view) == (want != CLOSE_STEPS)
    with pytest.raises(IladBenchError, match="close_steps"):
        check_harness_sections(load_profile("smoke", ["demos.close_steps=-1"]))
