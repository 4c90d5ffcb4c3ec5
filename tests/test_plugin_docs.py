"""The plugin docs hold (issue 13, "Plugin docs and API"): `ilad-bench methods NAME` prints a
method's config fields with type, default and docstring; docs/plugins.md's "Test it" snippet runs
for a method that needs demos; the demo trajectory format is what the docs say."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs" / "plugins.md"


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    from ilad_bench.cli import main

    assert main(argv) == 0
    return capsys.readouterr().out


def test_methods_name_prints_fields_types_defaults_docstrings(capsys: pytest.CaptureFixture[str]) -> None:
    out = run_cli(["methods", "ilad"], capsys)
    lines = out.splitlines()
    i = lines.index("  iterations: int = 1500")
    assert "Training iterations" in lines[i + 1]
    # a field of a base class several levels up (PolicyConfig) and one of ILAD's own
    assert "  policy_hidden: tuple[int, ...] = (32, 32)" in lines
    assert "decision-making MLP" in lines[lines.index("  policy_hidden: tuple[int, ...] = (32, 32)") + 1]
    j = lines.index("  lambda0_prime: float = 0.01")
    assert "demo advantage term" in lines[j + 1]
    assert "--set method.ilad.FIELD=VALUE" in out
    smoke = next(line for line in lines if line.strip().startswith("smoke "))
    assert "iterations=3" in smoke and "num_demos=4" in smoke  # num_demos from the profile's demos.num


def test_methods_name_for_a_method_without_profile_sections(capsys: pytest.CaptureFixture[str]) -> None:
    out = run_cli(["methods", "scripted"], capsys)
    assert re.search(r"^  smoke\s+no settings: the defaults$", out, re.M), out
    assert "needs demos (default config): no" in out


def test_methods_name_json(capsys: pytest.CaptureFixture[str]) -> None:
    data = json.loads(run_cli(["methods", "rl", "--json"], capsys))
    fields = {f["name"]: f for f in data["fields"]}
    assert fields["iterations"]["type"] == "int" and fields["iterations"]["default"] == 1500
    assert "Training iterations" in fields["iterations"]["doc"]
    assert fields["policy_hidden"]["default"] == [32, 32]
    assert data["dist"] == "ilad-bench" and data["needs_demos"] is False
    assert data["profiles"]["smoke"]["iterations"] == 3


def test_methods_listing_still_lists_and_points_to_detail(capsys: pytest.CaptureFixture[str]) -> None:
    out = run_cli(["methods"], capsys)
    assert any(line.startswith("ilad ") for line in out.splitlines())
    assert "ilad-bench methods NAME" in out


@dataclasses.dataclass
class _Base:
    """Base."""

    a: int = 1
    """Doc of a."""
    b: tuple[int, ...] = (1, 2)
    """Doc of b,
    on two lines."""
    c: str = "x"


@dataclasses.dataclass
class _Child(_Base):
    """Child."""

    a: int = 2  # redeclared without a docstring: keeps the base's
    c: str = "y"
    """Child's doc of c."""
    d: float = 0.5
    """Doc of d."""


def test_field_docstrings_walk_bases() -> None:
    from ilad_bench.commands.methods import config_fields, field_docstrings

    docs = field_docstrings(_Child)
    assert docs == {"a": "Doc of a.", "b": "Doc of b,\non two lines.", "c": "Child's doc of c.", "d": "Doc of d."}
    fields = {f["name"]: f for f in config_fields(_Child)}
    assert fields["a"]["default"] == 2 and fields["b"]["type"] == "tuple[int, ...]" and fields["d"]["type"] == "float"


def docs_snippet() -> str:
    """The first python block of docs/plugins.md's "Test it" section."""
    text = DOCS.read_text(encoding="utf-8")
    section = text[text.index("## 5. Test it"):]
    section = section[: section.index("\n## ", 1)] if "\n## " in section[1:] else section
    m = re.search(r"```python\n(.*?)```", section, re.S)
    assert m, "no python block in the Test it section"
    return m.group(1)


def test_snippet_shows_demos_and_numbering() -> None:
    code = docs_snippet()
    assert "load_demos=load_demos" in code and "record_scripted_demos" in code
    assert "it == cfg.iterations" in code
    assert "tmp_path" not in code  # runs as a script


def test_test_it_snippet_runs_for_a_demo_method(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """The snippet, as written, trains, resumes and acts a method that needs demos (ILAD at
    smoke sizes, registered as "my_method")."""
    import torch

    import ilad_bench.methods
    import ilad_bench.tasks  # noqa: F401
    from ilad_bench.baselines.ilad import ILADConfig

    @dataclasses.dataclass
    class ToyILADConfig(ILADConfig):
        """ILAD at the smoke profile's sizes."""

        trajectories_per_iter: int = 2
        num_envs: int = 1
        checkpoint_every: int = 1
        joint_learning_interval: int = 2
        pointnet_widths: tuple[int, ...] = (16, 32, 32)
        pretrain_epochs: int = 2
        joint_batch_size: int = 256
        num_demos: int = 4

    real = ilad_bench.methods.load_method
    toy = dataclasses.replace(real("ilad"), name="my_method", config_cls=ToyILADConfig)
    assert toy.needs_demos(ToyILADConfig())
    monkeypatch.setattr(ilad_bench.methods, "load_method", lambda name: toy if name == "my_method" else real(name))
    run_dir = tmp_path / "run"
    monkeypatch.setattr("tempfile.mkdtemp", lambda *a, **k: run_dir.mkdir(exist_ok=True) or str(run_dir))
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        scope: dict[str, Any] = {"__name__": "plugins_md_snippet"}
        exec(compile(docs_snippet(), str(DOCS), "exec"), scope)  # noqa: S102 - the docs' own code
    finally:
        torch.set_num_threads(before)
    assert scope["it"] == 2 and (run_dir / "checkpoints").is_dir()
    action = scope["action"]
    assert isinstance(action, torch.Tensor) and action.shape == (1, 22) and float(action.abs().max()) <= 1.0



def test_demo_trajectories_have_t_observations_and_actions_in_range(tmp_path: Path) -> None:
    """What docs/plugins.md says about `trajectories()`: T observations (the file's last of T + 1
    dropped, obs[t] before actions[t]) and T actions in [-1, 1], float32."""
    from ilad_bench.demos.dataset import load_dataset, merge_parts, write_part

    rng = np.random.default_rng(0)
    parts = []
    for i, T in enumerate((3, 5)):
        arrays = {
            "obs": {"state": rng.standard_normal((T + 1, 7)).astype(np.float32),
                    "object_pointcloud": rng.standard_normal((T + 1, 4, 3)).astype(np.float32)},
            "actions": rng.uniform(-1, 1, (T, 22)).astype(np.float32),
        }
        path = tmp_path / f"part{i}.h5"
        write_part(path, {"object_id": f"obj-{i}"}, arrays, {"env_id": "X-v1"})
        parts.append((path, arrays))
    out = tmp_path / "ds.h5"
    merge_parts([p for p, _ in parts], out, {"category": "bottle"})
    trajs = load_dataset(out).trajectories()
    for tr, (_, arrays), T in zip(trajs, parts, (3, 5)):
        assert tr["actions"].shape == (T, 22) and tr["actions"].dtype == np.float32
        assert np.abs(tr["actions"]).max() <= 1.0
        for k in ("state", "object_pointcloud"):
            assert tr["obs"][k].shape[0] == T
            np.testing.assert_array_equal(tr["obs"][k], arrays["obs"][k][:T])
    assert [tr["object_id"] for tr in trajs] == ["obj-0", "obj-1"]
