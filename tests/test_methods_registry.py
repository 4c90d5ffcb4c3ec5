"""The method registry and plugin API (issue 5): built-ins, broken and shadowing plugins, the
`ilad-bench methods` listing, and the installable example plugin."""

from __future__ import annotations

import importlib.metadata as md
import site
import subprocess
import sys
import sysconfig
import textwrap
from pathlib import Path

import pytest

from ilad_bench import methods
from ilad_bench.api import MethodSpec
from ilad_bench.errors import IladBenchError

BUILTINS = ("rl", "rl_pc", "dapg_pc", "ilad")
EXAMPLE = Path(__file__).parent / "example_plugin"


def test_builtins_register_through_entry_points() -> None:
    entries = methods.available()
    for name in BUILTINS:
        e = entries[name]
        assert e.error is None, e.error
        assert e.dist == "ilad-bench" and e.version == md.version("ilad-bench")
        assert e.summary and e.target == f"ilad_bench.baselines.{name}:METHOD"
        spec = methods.load_method(name)
        assert isinstance(spec, MethodSpec) and spec.name == name
        cfg = spec.config_cls()
        assert spec.variant(cfg) == ("T=50" if name in ("ilad", "rl_pc") else "")  # demo settings: the harness
    assert methods.load_method("ilad").needs_demos(methods.load_method("ilad").config_cls())
    assert not methods.load_method("rl").needs_demos(methods.load_method("rl").config_cls())


def test_unknown_method_names_the_known_ones() -> None:
    with pytest.raises(IladBenchError, match="unknown method 'nope'.*ilad"):
        methods.load_method("nope")


@pytest.fixture
def fake_dist(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A real (unpacked) distribution on sys.path whose entry points are broken or clash."""
    (tmp_path / "fake_broken_mod.py").write_text("raise ImportError('missing dependency frobnicate')\n")
    (tmp_path / "fake_other_mod.py").write_text("NOT_A_SPEC = 42\n")
    info = tmp_path / "fake_methods-1.2.3.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: fake-methods\nVersion: 1.2.3\n")
    (info / "entry_points.txt").write_text(
        textwrap.dedent(
            """\
            [ilad_bench.methods]
            broken = fake_broken_mod:METHOD
            notaspec = fake_other_mod:NOT_A_SPEC
            rl = ilad_bench.baselines.rl_pc:METHOD
            """
        )
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    yield tmp_path
    for mod in ("fake_broken_mod", "fake_other_mod"):
        sys.modules.pop(mod, None)


def test_broken_and_shadowing_plugins_are_reported_not_fatal(fake_dist: Path) -> None:
    entries = methods.available()
    assert "missing dependency frobnicate" in (entries["broken"].error or "")
    assert entries["broken"].dist == "fake-methods" and entries["broken"].version == "1.2.3"
    assert "not an ilad_bench.api.MethodSpec" in (entries["notaspec"].error or "")
    # the built-in keeps its name; the clashing plugin is listed with an error
    assert entries["rl"].dist == "ilad-bench" and entries["rl"].error is None
    assert "already taken by a built-in" in (entries["rl (fake-methods)"].error or "")
    assert methods.load_method("rl").name == "rl"
    for name in BUILTINS:
        assert entries[name].error is None
    with pytest.raises(IladBenchError, match="broken.*fake-methods.*frobnicate"):
        methods.load_method("broken")


def test_methods_command_lists_names_dists_and_errors(fake_dist: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from ilad_bench.cli import main

    assert main(["methods"]) == 0
    out = capsys.readouterr().out
    for name in BUILTINS:
        assert any(line.startswith(name + " ") and "ilad-bench" in line for line in out.splitlines())
    assert "broken" in out and "ERROR: import failed" in out


def install_example_plugin() -> None:
    """pip-install tests/example_plugin (editable) into this venv once, and make it importable here."""
    try:
        dist = md.distribution("ilad-example-plugin")
        installed = str(EXAMPLE.resolve()) in (dist.read_text("direct_url.json") or "")
    except md.PackageNotFoundError:
        installed = False
    if not installed:
        subprocess.run(
            [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", "-e", str(EXAMPLE)],
            check=True,
        )
    site.addsitedir(sysconfig.get_paths()["purelib"])  # process the editable install's .pth


def test_example_plugin_installs_and_registers() -> None:
    install_example_plugin()
    entries = methods.available()
    e = entries["example_reinforce"]
    assert e.error is None, e.error
    assert e.dist == "ilad-example-plugin" and e.version == "0.0.1"
    spec = methods.load_method("example_reinforce")
    assert spec.config_cls().iterations == 100
