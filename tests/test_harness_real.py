"""The harness on the real relocate task with the built-in methods (smoke profile)."""

from __future__ import annotations

from pathlib import Path

import pytest

from ilad_bench.io import read_json


def _need_real_stack(methods: tuple[str, ...]) -> None:
    try:
        from ilad_bench.tasks import RelocateTaskFactory  # noqa: F401
    except ImportError as e:
        pytest.skip(f"not available yet: ilad_bench.tasks.RelocateTaskFactory ({e})")
    from ilad_bench.harness.job import build_config, resolve_method
    from ilad_bench.profiles import load_profile

    prof = load_profile("smoke")
    for m in methods:
        spec = resolve_method(m)
        if spec.needs_demos(build_config(spec, prof)):
            try:
                from ilad_bench.demos import ensure_demos  # noqa: F401
            except ImportError as e:
                pytest.skip(f"not available yet: ilad_bench.demos.ensure_demos ({e})")


@pytest.mark.slow
def test_smoke_sweep_two_methods_two_seeds_then_table(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from ilad_bench.commands import run as run_cmd, table as table_cmd

    methods = ("rl", "ilad")
    _need_real_stack(methods)
    args = ["--method", *methods, "--category", "bottle", "--seeds", "2", "--profile", "smoke", "--out", str(tmp_path)]
    assert run_cmd.main(args) == 0
    folders = sorted(p.name for p in tmp_path.iterdir() if p.is_dir())
    assert len(folders) == 2 and folders[0].startswith("ilad") and folders[1] == "rl"
    for folder in folders:
        for seed in (0, 1):
            rd = tmp_path / folder / "bottle" / f"seed{seed}"
            res = read_json(rd / "eval_test.json")
            assert res["split"] == "test" and res["trials"] == 4 and res["seed"] == seed
            assert all(t["success_once"] or not t["success_at_end"] for t in res["per_trial"])
            prov = read_json(rd / "provenance.json")
            assert prov["assets"]["test"]["sha256"] and prov["assets"]["train"]["sha256"]
            if folder.startswith("ilad"):
                assert prov["demos"]["sha256"]
    # both methods faced the same test trials (objects, poses, goals drawn from the same seeds)
    a = read_json(tmp_path / folders[1] / "bottle" / "seed0" / "eval_test.json")
    b = read_json(tmp_path / folders[0] / "bottle" / "seed0" / "eval_test.json")
    assert [t["seed"] for t in a["per_trial"]] == [t["seed"] for t in b["per_trial"]]
    assert a["test_objects"] == b["test_objects"]
    capsys.readouterr()
    assert table_cmd.main(["--runs", str(tmp_path), "--reps", "200"]) == 0
    table = capsys.readouterr().out.split("\n\n")[1].splitlines()
    assert table[0] == "| Model | Bottle | Remote | Mug | Can | Camera | Average |"
    assert len(table) == 2 + 2
    for row in table[2:]:
        cells = row.strip("| ").split(" | ")
        assert len(cells) == 7 and "(n=2)" in cells[1] and cells[2] == "—"
