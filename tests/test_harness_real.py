"""The harness on the real relocate task with the built-in methods (smoke profile)."""

from __future__ import annotations

from pathlib import Path

import pytest

import ilad_bench.demos  # noqa: F401  (the real stack: fails, not skips, when it does not import)
from ilad_bench.io import read_json
from ilad_bench.tasks import register_tasks

register_tasks()  # the relocate envs and the hand agent, for gym.make


@pytest.mark.slow
def test_smoke_sweep_two_methods_two_seeds_then_table(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from ilad_bench.commands import run as run_cmd, table as table_cmd

    methods = ("rl", "ilad")
    args = ["--method", *methods, "--category", "bottle", "--seeds", "2", "--profile", "smoke", "--out", str(tmp_path)]
    assert run_cmd.main(args) == 0
    folders = sorted(p.name for p in tmp_path.iterdir() if p.is_dir() and not p.name.startswith("."))  # .locks: the run folders' locks
    assert len(folders) == 2 and folders[0].startswith("ilad") and folders[1] == "rl"
    for folder in folders:
        for seed in (0, 1):
            rd = tmp_path / folder / "bottle" / f"seed{seed}"
            res = read_json(rd / "eval_test.json")
            assert res["split"] == "test" and res["trials"] == 4 and res["seed"] == seed
            assert all(t["success_once"] or not t["success_at_end"] for t in res["per_trial"])
            # each trial names its unseen object; the per-object sums cover every trial
            assert {t["object_id"] for t in res["per_trial"]} <= set(res["test_objects"])
            assert sum(v["trials"] for v in res["per_object"].values()) == res["trials"]
            prov = read_json(rd / "provenance.json")
            assert prov["assets"]["test"]["sha256"] and prov["assets"]["train"]["sha256"]
            if folder.startswith("ilad"):
                assert prov["demos"]["sha256"]
    # both methods faced the same test trials (objects, poses, goals drawn from the same seeds)
    a = read_json(tmp_path / folders[1] / "bottle" / "seed0" / "eval_test.json")
    b = read_json(tmp_path / folders[0] / "bottle" / "seed0" / "eval_test.json")
    assert [t["seed"] for t in a["per_trial"]] == [t["seed"] for t in b["per_trial"]]
    assert [t["goal_pos"] for t in a["per_trial"]] == [t["goal_pos"] for t in b["per_trial"]]
    assert a["test_objects"] == b["test_objects"]
    # each trial records where its object ended against its goal: their distance is goal_dist_at_end
    for t in a["per_trial"] + b["per_trial"]:
        gap = sum((o - g) ** 2 for o, g in zip(t["object_pos_at_end"], t["goal_pos"])) ** 0.5
        assert gap == pytest.approx(t["goal_dist_at_end"], abs=2e-4)
    capsys.readouterr()
    assert table_cmd.main(["--runs", str(tmp_path), "--reps", "200"]) == 0
    table = capsys.readouterr().out.split("\n\n")[1].splitlines()
    assert table[0] == "| Model | Bottle | Remote | Mug | Can | Camera | Average |"
    assert len(table) == 2 + 2
    for row in table[2:]:
        cells = row.strip("| ").split(" | ")
        assert len(cells) == 7 and "(n=2)" in cells[1] and cells[2] == "—"
    # re-evaluation of a checkpoint reproduces the run's own trials; a video when Vulkan works
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from conftest import vulkan_available

    from ilad_bench.commands import eval as eval_cmd

    import torch

    rd = tmp_path / "rl" / "bottle" / "seed0"
    video = ["--video", str(tmp_path / "rl.mp4"), "--video-trials", "1"] if vulkan_available() else []
    # in a process with other torch threads than the run's (a fresh shell has one per core): eval
    # sets the profile's harness.torch_threads, as the run did (another count gives other trials)
    torch.set_num_threads(2)
    assert eval_cmd.main([str(rd), "--out", str(tmp_path / "re.json"), *video]) == 0
    assert torch.get_num_threads() == read_json(rd / "config.json")["profile"]["harness"]["torch_threads"] == 1
    assert read_json(tmp_path / "re.json")["per_trial"] == read_json(rd / "eval_test.json")["per_trial"]
    if video:
        assert (tmp_path / "rl.mp4").stat().st_size > 1000
    # the goal probe on ILAD (point-cloud policy) evaluates the same trials and reports every axis
    ilad = tmp_path / folders[0] / "bottle" / "seed0"
    assert eval_cmd.main([str(ilad), "--goal-gain", "--out", str(tmp_path / "gain.json")]) == 0
    probed = read_json(tmp_path / "gain.json")
    assert probed["per_trial"] == read_json(ilad / "eval_test.json")["per_trial"]
    phases = probed["goal_gain"]["phases"]
    assert phases and all(sorted(p["gain"]) == ["x", "y", "z"] for p in phases)
    assert sum(p["samples"] for p in phases) >= sum(t["episode_len"] for t in probed["per_trial"])
    # the hold probe reads the relocate state's object_to_goal and evaluates the same trials
    assert eval_cmd.main([str(ilad), "--hold-at-goal", "0.05", "--out", str(tmp_path / "held.json")]) == 0
    held = read_json(tmp_path / "held.json")
    assert held["hold_at_goal_m"] == 0.05
    assert [t["seed"] for t in held["per_trial"]] == [t["seed"] for t in probed["per_trial"]]


@pytest.mark.slow
def test_real_method_resumes_after_kill_to_the_uninterrupted_result(tmp_path: Path) -> None:
    import os
    import signal
    import subprocess
    import sys
    import time

    from ilad_bench.commands import run as run_cmd

    repo = Path(__file__).resolve().parent.parent
    args = ["--method", "rl", "--category", "bottle", "--seeds", "1", "--profile", "smoke", "--no-table",
            "--set", "method.rl.iterations=6"]
    assert run_cmd.main([*args, "--out", str(tmp_path / "straight")]) == 0
    cmd = [sys.executable, "-m", "ilad_bench.cli", "run", *args, "--out", str(tmp_path / "killed")]
    proc = subprocess.Popen(cmd, cwd=repo, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rd = tmp_path / "killed" / "rl" / "bottle" / "seed0"
    deadline = time.monotonic() + 300
    while not (rd / "checkpoints" / "ckpt_00000003.pt").exists():
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (rd / "eval_test.json").exists()
    done = subprocess.run(cmd, cwd=repo, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "resuming from checkpoint of iteration" in done.stderr
    a = read_json(tmp_path / "straight" / "rl" / "bottle" / "seed0" / "eval_test.json")
    b = read_json(rd / "eval_test.json")
    assert a["per_trial"] == b["per_trial"] and a["iteration"] == b["iteration"] == 6
    import pandas as pd

    ma = pd.read_csv(tmp_path / "straight" / "rl" / "bottle" / "seed0" / "metrics.csv", index_col="iteration")
    mb = pd.read_csv(rd / "metrics.csv", index_col="iteration")
    assert ma.index.tolist() == mb.index.tolist() == list(range(6))
    for col in ("train/return_mean", "train/kl", "eval_train/success_at_end", "eval_train/return"):
        pd.testing.assert_series_equal(ma[col], mb[col])
