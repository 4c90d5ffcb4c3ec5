"""The CLI dispatcher and doctor."""

from __future__ import annotations

import json
import subprocess
import sys

from ilad_bench import cli


def test_help_lists_every_command(capsys) -> None:
    assert cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    for name in cli.COMMANDS:
        assert name in out


def test_unknown_command_lists_known(capsys) -> None:
    assert cli.main(["frobnicate"]) == 2
    err = capsys.readouterr().err
    assert "frobnicate" in err and "doctor" in err


def test_every_command_target_resolves() -> None:
    for name, (target, _) in cli.COMMANDS.items():
        assert callable(cli.resolve(target)), name


def test_doctor_json_reports_versions() -> None:
    out = subprocess.run([sys.executable, "-m", "ilad_bench.cli", "doctor", "--json"], capture_output=True, text=True, check=True)
    rep = json.loads(out.stdout)
    assert rep["versions"]["mani-skill"] == "3.0.1"
    assert set(rep) >= {"python", "vulkan", "cuda", "asset_cache"}


def test_repeated_multi_value_options_add_up() -> None:
    merge = cli.merge_repeated
    flags = ("--set", "--method")
    assert merge(["--set", "a=1", "--out", "x", "--set", "b=2", "c=3"], flags) == ["--set", "a=1", "b=2", "c=3", "--out", "x"]
    assert merge(["--method", "rl", "--set=a=-1.0", "--method", "ilad", "--set", "b=2"], flags) == [
        "--method", "rl", "ilad", "--set", "a=-1.0", "b=2"]
    assert merge(["--seeds", "3", "--set", "a=1"], ("--seed", "--set")) == ["--seeds", "3", "--set", "a=1"]  # exact names only
    assert merge(["--out", "x"], flags) == ["--out", "x"]


def test_run_keeps_every_repeated_override(tmp_path) -> None:
    from ilad_bench.commands import run as run_cmd

    argv = ["--method", "rl", "--category", "bottle", "--seeds", "1", "--profile", "smoke", "--out", str(tmp_path),
            "--set", "harness.eval_trials=3", "--method", "dapg_pc", "--set", "method.rl.iterations=2"]
    cfg = run_cmd.tyro.cli(run_cmd.RunConfig, args=cli.merge_repeated(argv, run_cmd.MULTI_VALUE_FLAGS))
    assert cfg.method == ("rl", "dapg_pc") and cfg.set == ("harness.eval_trials=3", "method.rl.iterations=2")
    jobs = run_cmd.make_jobs(cfg)
    assert [j.method for j in jobs] == ["rl", "dapg_pc"]
    assert all(j.profile["harness"]["eval_trials"] == 3 for j in jobs)
    assert jobs[0].profile["method"]["rl"]["iterations"] == 2
    assert jobs[1].profile["overrides"] == ["harness.eval_trials=3"]  # the RL override is not DAPG's
