"""Issue 13: every job's resolved settings are checked before any job, demo or asset work starts.
A bad value is one line naming the setting, the value and what is allowed (IladBenchError: the CLI
prints it and exits 2), and leaves nothing under --out. No training runs here."""

from __future__ import annotations

import dataclasses
import re
import sys
from pathlib import Path

import pytest

from ilad_bench import cli
from ilad_bench.commands import run as run_cmd
from ilad_bench.errors import IladBenchError
from ilad_bench.profiles import available_profiles, load_profile, method_config

TESTS = Path(__file__).resolve().parent
sys.path.insert(0, str(TESTS))
from test_harness_toy import TOY_SETTINGS  # noqa: E402

BUILT_IN = ("rl", "rl_pc", "dapg_pc", "ilad", "scripted")
TOY = "test_harness_toy:METHOD"


def _args(out: Path, *settings: str, methods: tuple[str, ...] = ("rl",), profile: str = "smoke") -> list[str]:
    return ["--method", *methods, "--category", "bottle", "--seeds", "1", "--profile", profile, "--no-table",
            "--out", str(out), "--set", *settings]


def _refused(tmp_path: Path, args: list[str]) -> str:
    """The one-line error of `ilad-bench run ARGS` (through run.main), checking that nothing was
    written under --out."""
    out = tmp_path / "runs"
    with pytest.raises(IladBenchError) as e:
        run_cmd.main([*args, "--out", str(out)])
    assert not out.exists()
    msg = str(e.value)
    assert "\n" not in msg
    return msg


# (setting, what the message must say after the setting itself)
HARNESS_CASES = [
    ("harness.eval_trials=0", "integer >= 1"),
    ("harness.eval_train_trials=0", "integer >= 1"),
    ("harness.eval_every=-1", "integer >= 0"),
    ("harness.eval_seed=-5", "integer >= 0"),
    ("harness.keep_checkpoints=0", "integer >= 1"),
    ("harness.torch_threads=0", "integer >= 1"),
    ("harness.progress_every_s=0", "number > 0"),
    ("harness.cores_per_job=-1", "integer >= 0"),
    ("task.num_envs=0", "integer >= 1"),
    ("task.train_objects=-1", "integer >= 0"),
    ("task.test_objects=-2", "integer >= 0"),
    ('task.rollout="fast"', "one of lean, gym"),
    ('task.backend="gpu"', "one of physx_cpu, physx_cuda"),
    ("demos.num=0", "integer >= 1"),
    ("demos.delta=-0.1", "number > 0"),
    ('demos.planner="astar"', "one of cem, rrt"),
    ("demos.workers=0", "integer >= 1"),
    ('demos.execute="median"', "one of best, mean"),
]


@pytest.mark.parametrize("setting,allowed", HARNESS_CASES, ids=[c[0] for c in HARNESS_CASES])
def test_bad_harness_settings_are_refused_before_work_starts(tmp_path: Path, setting: str, allowed: str) -> None:
    key, _, value = setting.partition("=")
    msg = _refused(tmp_path, _args(tmp_path, *TOY_SETTINGS, setting, methods=(TOY,)))
    shown = repr(value.strip('"')) if value.startswith('"') else value
    assert msg.startswith(f"{key}={shown}: must be ") and allowed in msg, msg


def test_demo_count_flag_and_demo_combinations_are_checked(tmp_path: Path) -> None:
    args = _args(tmp_path, *TOY_SETTINGS, methods=(TOY,))
    assert _refused(tmp_path, [*args, "--demos", "0"]) == "demos.num=0: must be an integer >= 1"
    msg = _refused(tmp_path, _args(tmp_path, 'demos.planner="rrt"', "demos.grasp_pose=false", methods=("ilad",)))
    assert "demos.planner='rrt'" in msg and "demos.grasp_pose=true" in msg


# (method, setting, a regex the message must match)
METHOD_CASES = [
    ("rl", "method.rl.iterations=-3", r"^method\.rl\.iterations=-3: must be an integer >= 1$"),
    ("rl", "method.rl.iterations=0", r"^method\.rl\.iterations=0: must be an integer >= 1$"),
    ("rl", "method.rl.trajectories_per_iter=0", r"^method\.rl\.trajectories_per_iter=0: must be an integer >= 1$"),
    ("rl", "method.rl.num_envs=0", r"^method\.rl\.num_envs=0: must be an integer >= 1$"),
    ("rl", "method.rl.checkpoint_every=0", r"^method\.rl\.checkpoint_every=0: must be an integer >= 1$"),
    ("rl", 'method.rl.obs_norm="demo"', r"^method\.rl\.obs_norm='demo' is not one of auto, demos, running, none$"),
    ("rl", 'method.rl.obs_norm="demos"', r"^method\.rl\.obs_norm='demos' needs demonstrations, and method rl uses none"),
    ("rl", 'method.rl.line_search="full"', r"^method\.rl\.line_search='full' is not one of kl_surrogate, kl, none$"),
    ("rl", "method.rl.init_log_std=-4.0", r"^method\.rl\.init_log_std=-4\.0 is below min_log_std=-3\.0"),
    ("rl", "method.rl.gamma=1.5", r"^method\.rl\.gamma=1\.5: must be a number >= 0 and <= 1$"),
    ("rl", "method.rl.kl_target=0", r"^method\.rl\.kl_target=0\.0: must be a number > 0$"),
    ("rl", "method.rl.baseline_batch_size=0", r"^method\.rl\.baseline_batch_size=0: must be an integer >= 1$"),
    ("rl", "method.rl.policy_hidden=[32, 1.5]", r"^method\.rl\.policy_hidden=\[32, 1\.5\]: expected a list of int .*element 2 is 1\.5$"),
    ("rl", "method.rl.policy_hidden=[32, 0]", r"^method\.rl\.policy_hidden=\(32, 0\): must be a list of integers >= 1$"),
    ("dapg_pc", 'method.dapg_pc.pointnet_widths=[16,"a"]',
     r"^method\.dapg_pc\.pointnet_widths=\[16, 'a'\]: expected a list of int .*element 2 is 'a'$"),
    ("dapg_pc", "method.dapg_pc.pointnet_widths=[]", r"^method\.dapg_pc\.pointnet_widths=\(\): must be a list of integers >= 1 \(at least one\)$"),
    ("rl_pc", "method.rl_pc.joint_batch_size=0", r"^method\.rl_pc\.joint_batch_size=0: must be an integer >= 1$"),
    ("ilad", "method.ilad.pretrain_lr=0", r"^method\.ilad\.pretrain_lr=0\.0: must be a number > 0$"),
    ("ilad", "method.ilad.pretrain_epochs=-1", r"^method\.ilad\.pretrain_epochs=-1: must be an integer >= 0$"),
    ("scripted", "method.scripted.approach_steps=-1", r"^method 'scripted': oracle approach_steps=-1: give a count >= 0$"),
]


@pytest.mark.parametrize("method,setting,pattern", METHOD_CASES, ids=[c[1] for c in METHOD_CASES])
def test_bad_method_settings_are_refused_before_work_starts(tmp_path: Path, method: str, setting: str, pattern: str) -> None:
    msg = _refused(tmp_path, _args(tmp_path, setting, methods=(method,)))
    assert re.search(pattern, msg), msg


def test_an_override_of_a_method_not_being_run_is_refused(tmp_path: Path) -> None:
    msg = _refused(tmp_path, _args(tmp_path, "method.ilad.iterations=5", methods=("rl", "dapg_pc")))
    assert msg.startswith("--set method.ilad.iterations=5: method 'ilad' is not being run (methods being run: rl, dapg_pc)")
    # a plugin is named by its MethodSpec's name, not by its "module:object" reference
    msg = _refused(tmp_path, _args(tmp_path, *TOY_SETTINGS, "method.toy_b.gain0=0.5", methods=(TOY,)))
    assert "method 'toy_b' is not being run (methods being run: toy)" in msg
    # in a sweep that includes the method, its override is fine and leaves the other jobs alone
    out = tmp_path / "ok"
    both = run_cmd.make_jobs(run_cmd.tyro.cli(run_cmd.RunConfig, args=_args(out, *TOY_SETTINGS, "method.toy_b.gain0=0.5",
                                                                            methods=(TOY, "test_harness_toy:METHOD_B"))))
    alone = run_cmd.make_jobs(run_cmd.tyro.cli(run_cmd.RunConfig, args=_args(out, *TOY_SETTINGS, methods=(TOY,))))
    assert [j.profile for j in both if j.method == TOY] == [j.profile for j in alone]
    assert not out.exists()


def test_the_cli_prints_one_line_and_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "runs"
    assert cli.main(["run", *_args(out, "method.rl.iterations=-3")]) == 2
    err = capsys.readouterr().err
    assert err == "error: method.rl.iterations=-3: must be an integer >= 1\n"
    assert not out.exists()


@pytest.mark.parametrize("profile", available_profiles())
def test_the_shipped_profiles_pass_for_every_method(tmp_path: Path, profile: str) -> None:
    assert set(available_profiles()) >= {"smoke", "quick", "paper"}
    out = tmp_path / "runs"
    cfg = run_cmd.tyro.cli(run_cmd.RunConfig, args=["--method", *BUILT_IN, "--profile", profile, "--out", str(out)])
    jobs = run_cmd.make_jobs(cfg)
    assert len(jobs) == len(BUILT_IN) * 5 * 5  # methods x categories x seeds
    for job in jobs[: len(BUILT_IN)]:
        job.resolve()  # what a worker does first: the same config, checked again
    assert not out.exists()


def test_the_trainer_checks_the_same_rules(tmp_path: Path) -> None:
    from test_harness_toy import ToyTaskFactory

    from ilad_bench.baselines.dapg_pc import DAPGPCConfig
    from ilad_bench.baselines.ilad import ILADConfig
    from ilad_bench.baselines.rl import RLConfig
    from ilad_bench.baselines.rl_pc import RLPCConfig
    from ilad_bench.learning.context import local_context
    from ilad_bench.learning.trainer import Trainer, TrainerSpec

    for cls in (RLConfig, RLPCConfig, DAPGPCConfig, ILADConfig):
        cls().validate()  # the defaults (the paper's values) pass
    ctx = local_context(ToyTaskFactory("toy"), tmp_path, 0)
    with pytest.raises(IladBenchError, match=r"^iterations=0: must be an integer >= 1$"):
        Trainer(RLConfig(iterations=0), TrainerSpec(method="rl"), ctx)
    with pytest.raises(IladBenchError, match=r"^checkpoint_every=0: must be an integer >= 1$"):
        Trainer(RLConfig(checkpoint_every=0), TrainerSpec(method="rl"), ctx)
    assert not (tmp_path / "checkpoints").exists()


@dataclasses.dataclass
class _PluginCfg:
    pair: tuple[float, float] = (0.0, 1.0)
    names: list[str] = dataclasses.field(default_factory=lambda: ["a"])
    widths: tuple[int, ...] = (8,)


def test_list_fields_are_checked_against_their_annotations() -> None:
    def build(*settings: str) -> _PluginCfg:
        return method_config(_PluginCfg, load_profile("smoke", list(settings)), "p")

    cfg = build("method.p.pair=[1, 2.5]", 'method.p.names=["x", "y"]', "method.p.widths=[4, 2]")
    assert cfg.pair == (1.0, 2.5) and cfg.names == ["x", "y"] and cfg.widths == (4, 2)
    with pytest.raises(IladBenchError, match=r"method\.p\.pair=\[1\]: expected a list of 2 \(float, float\)"):
        build("method.p.pair=[1]")
    with pytest.raises(IladBenchError, match=r"method\.p\.names=\['x', 3\]: expected a list of str .*element 2 is 3"):
        build('method.p.names=["x", 3]')
    with pytest.raises(IladBenchError, match=r"method\.p\.widths=\[4, True\]: expected a list of int .*element 2 is True"):
        build("method.p.widths=[4, true]")


def test_a_variant_without_out_gets_a_run_root_of_its_own(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Without --out, overrides that change a result but not the row label (`demos.lam=100`) put a
    job under runs/<profile>-custom-<hash> (never into the profile's own folders, where it would
    be refused); how a job runs and what the label shows keep runs/<profile>; the hash ignores
    the order of the overrides; in a sweep, another method's override leaves a job where it was,
    and so does a demo setting for a method without demos."""
    monkeypatch.setenv("ILAD_BENCH_RUNS", str(tmp_path))

    def outs(*settings: str, methods: tuple[str, ...] = ("ilad", "rl")) -> dict[str, str]:
        args = ["--method", *methods, "--category", "bottle", "--seeds", "1", "--profile", "quick", "--no-table"]
        jobs = run_cmd.make_jobs(run_cmd.tyro.cli(run_cmd.RunConfig, args=args + (["--set", *settings] if settings else [])))
        return {j.method: Path(j.out).relative_to(tmp_path).as_posix() for j in jobs}

    assert outs() == {"ilad": "quick", "rl": "quick"}
    assert outs("harness.cores_per_job=1", "method.ilad.lambda0_prime=0") == {"ilad": "quick", "rl": "quick"}
    variant = outs("demos.lam=100", "harness.eval_trials=20")
    assert re.fullmatch(r"quick-custom-[0-9a-f]{8}", variant["ilad"])
    # RL learns from no demos: a demo setting is no variant of it (nor in its hash or label)
    assert variant["rl"] == outs("harness.eval_trials=20")["rl"] != variant["ilad"]
    lam = outs("demos.lam=100")
    assert lam["rl"] == "quick" and lam["ilad"].startswith("quick-custom-")
    assert outs("harness.eval_trials=20", "demos.lam=100") == variant
    assert outs("demos.lam=100", "harness.eval_trials=30")["ilad"] != variant["ilad"]
    only_ilad = outs("method.ilad.iterations=5")
    assert only_ilad["rl"] == "quick" and only_ilad["ilad"].startswith("quick-custom-")
    assert not any(tmp_path.iterdir())  # nothing written: jobs are only planned
