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
