"""The harness end to end with the toy task and method of test_harness_toy.py (a real batched
environment and a real learner, run through the same code path as the built-in methods)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from ilad_bench.checkpoints import FileCheckpointStore, MetricsLogger, read_metrics
from ilad_bench.commands import run as run_cmd
from ilad_bench.errors import IladBenchError
from ilad_bench.io import read_json

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
sys.path.insert(0, str(TESTS))
from test_harness_toy import TOY_SETTINGS  # noqa: E402


def _run_args(out: Path, *extra_set: str, method: str = "test_harness_toy:METHOD", seeds: str = "1") -> list[str]:
    return ["--method", method, "--category", "bottle", "--seeds", seeds, "--profile", "smoke",
            "--workers", "1", "--out", str(out), "--set", *TOY_SETTINGS, *extra_set]


def test_run_folder_layout_and_finished_jobs_are_skipped(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert run_cmd.main(_run_args(tmp_path, "method.toy.iterations=4")) == 0
    rd = tmp_path / "toy" / "bottle" / "seed0"
    for name in ("config.json", "command.txt", "provenance.json", "metrics.csv", "metrics.parquet", "eval_test.json",
                 "train_done.json"):
        assert (rd / name).is_file(), name
    assert list((rd / "tb").glob("events.out.tfevents.*"))
    assert [p.name for p in (rd / "checkpoints").iterdir()] == ["ckpt_00000003.pt", "ckpt_00000004.pt"]  # keep 2
    res = read_json(rd / "eval_test.json")
    assert res["trials"] == 4 and res["split"] == "test" and res["iteration"] == 4
    assert [t["seed"] for t in res["per_trial"]] == [1_000_000 + i for i in range(4)]
    assert 0.0 <= res["success_at_end"] <= 1.0 and res["success_at_end"] <= res["success_once"]
    prov = read_json(rd / "provenance.json")
    assert prov["plugin"]["method"] == "toy" and prov["versions"]["torch"] == torch.__version__
    assert "revision" in prov["git"] and "dirty" in prov["git"]
    # the CPU and the vector ISA torch dispatches to: float results can differ between machines
    assert prov["machine"]["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert isinstance(prov["machine"]["cpu_model"], str)
    metrics = read_metrics(rd / "metrics.csv")
    assert sorted(metrics) == [0, 1, 2, 3]
    assert all("eval_train/success_at_end" in metrics[i] for i in (0, 2, 3))  # every 2, and the last
    assert "eval_train/success_at_end" not in metrics[1]
    assert "--method test_harness_toy:METHOD" in (rd / "command.txt").read_text()
    # re-evaluation of the checkpoint gives the same trials; the learning-curve plot is drawn
    from ilad_bench.commands import eval as eval_cmd, plot as plot_cmd

    capsys.readouterr()
    assert eval_cmd.main([str(rd), "--out", str(tmp_path / "re.json")]) == 0
    assert read_json(tmp_path / "re.json")["per_trial"] == res["per_trial"]
    # the goal probe is for the relocate task's state layout: the toy's state is refused by name
    with pytest.raises(IladBenchError, match="relocate task"):
        eval_cmd.main([str(rd), "--goal-gain"])
    with pytest.raises(IladBenchError, match="--goal-shift must be a positive"):
        eval_cmd.main([str(rd), "--goal-gain", "--goal-shift", "0"])
    with pytest.raises(IladBenchError, match="relocate task"):
        eval_cmd.main([str(rd), "--hold-at-goal", "0.05"])
    with pytest.raises(IladBenchError, match="--hold-at-goal must be a distance"):
        eval_cmd.main([str(rd), "--hold-at-goal", "-0.05"])
    with pytest.raises(IladBenchError, match="give one of the two"):
        eval_cmd.main([str(rd), "--hold-at-goal", "0.05", "--goal-gain"])
    assert plot_cmd.main(["--runs", str(tmp_path), "--out", str(tmp_path / "curves.png")]) == 0
    assert (tmp_path / "curves.png").read_bytes()[:4] == b"\x89PNG"
    mtime = (rd / "eval_test.json").stat().st_mtime_ns
    capsys.readouterr()
    assert run_cmd.main(_run_args(tmp_path, "method.toy.iterations=4")) == 0
    assert "skipped" in capsys.readouterr().err
    assert (rd / "eval_test.json").stat().st_mtime_ns == mtime
    # an override of a method the run does not include is refused (it would change nothing); in a
    # sweep of both, it leaves this job's configuration alone (tests/test_validation.py)
    with pytest.raises(IladBenchError, match="method 'ilad' is not being run"):
        run_cmd.main(_run_args(tmp_path, "method.toy.iterations=4", "method.ilad.iterations=7"))
    # how rollouts run (lean or gym, cores per job) does not change a result: still skipped
    assert run_cmd.main(_run_args(tmp_path, "method.toy.iterations=4", "task.rollout=gym", "harness.cores_per_job=2")) == 0
    assert "skipped" in capsys.readouterr().err
    # a folder written before the hash rules changed (every method's section stored, no
    # demos.execute, another hash) is still recognized as the same configuration
    import json

    from ilad_bench.harness.leaderboard import settings_hash

    cfg_file = rd / "config.json"
    before = settings_hash(rd)
    old = json.loads(cfg_file.read_text())
    old["profile"]["method"]["ilad"] = {"iterations": 7}
    del old["profile"]["demos"]["execute"]
    old["config_hash"] = "0" * 64
    cfg_file.write_text(json.dumps(old))
    assert settings_hash(rd) == before
    assert run_cmd.main(_run_args(tmp_path, "method.toy.iterations=4")) == 0
    assert "skipped" in capsys.readouterr().err
    # the same folder with another configuration is refused, not mixed
    (rd / "eval_test.json").unlink()
    with pytest.raises(IladBenchError, match="different configuration"):
        from ilad_bench.harness.job import _run_job

        _run_job(run_cmd.make_jobs(run_cmd.tyro.cli(run_cmd.RunConfig, args=_run_args(tmp_path, "method.toy.iterations=5")))[0])
    # ... and the refusal is reported, not recorded in the other run's folder
    from ilad_bench.harness.job import run_job

    log_before = (rd / "log.txt").read_bytes()
    res = run_job(run_cmd.make_jobs(run_cmd.tyro.cli(run_cmd.RunConfig, args=_run_args(tmp_path, "method.toy.iterations=5")))[0])
    assert res["status"] == "failed" and "different configuration" in res["error"] and "log" not in res
    assert not (rd / "failed.json").exists() and (rd / "log.txt").read_bytes() == log_before


def test_a_code_edit_while_a_job_runs_is_recorded_in_its_provenance(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                   capsys: pytest.CaptureFixture) -> None:
    from ilad_bench.harness import provenance

    real, calls = provenance.git_revision, []

    def git_revision(root: Path = provenance.REPO_ROOT) -> dict:  # the checkout as is, its code hash scripted
        calls.append(root)
        return {**real(root), "code_sha256": code[min(len(calls), len(code)) - 1]}

    monkeypatch.setattr(provenance, "git_revision", git_revision)
    code = ["1" * 64]  # the same source at the job's start and end
    assert run_cmd.main(_run_args(tmp_path / "same", "method.toy.iterations=2")) == 0
    prov = read_json(tmp_path / "same" / "toy" / "bottle" / "seed0" / "provenance.json")
    assert len(calls) == 2 and prov["git"]["code_sha256"] == "1" * 64 and "git_at_end" not in prov["attempts"][-1]
    calls.clear()
    code = ["1" * 64, "2" * 64]  # edited between the start and the end
    capsys.readouterr()
    assert run_cmd.main(_run_args(tmp_path / "edited", "method.toy.iterations=2")) == 0
    rd = tmp_path / "edited" / "toy" / "bottle" / "seed0"
    prov = read_json(rd / "provenance.json")
    assert prov["git"]["code_sha256"] == "1" * 64 and prov["attempts"][-1]["git_at_end"]["code_sha256"] == "2" * 64
    assert provenance.revisions(prov)[-1].endswith(provenance.EDITED_MARK)
    assert "Python source changed while this attempt ran" in capsys.readouterr().err
    assert "Python source changed" in (rd / "log.txt").read_text()
    assert (rd / "eval_test.json").is_file()  # the result is still written, its record says what happened


def test_a_method_without_demos_is_not_hashed_by_the_demo_settings(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    import json

    from ilad_bench.harness import leaderboard
    from ilad_bench.harness.common import result_relevant
    from ilad_bench.io import hash_json

    assert run_cmd.main(_run_args(tmp_path, "method.toy.iterations=2")) == 0
    rd = tmp_path / "toy" / "bottle" / "seed0"
    cfg = read_json(rd / "config.json")
    assert cfg["uses_demos"] is False and "demos" in cfg["profile"]  # recorded, not hashed
    now, before_s29, legacy = leaderboard.config_settings_hashes(cfg)
    assert now != before_s29 and leaderboard.settings_hash(rd) == now
    # another demo setting is the same configuration for a method that uses no demos: skipped
    capsys.readouterr()
    assert run_cmd.main(_run_args(tmp_path, "method.toy.iterations=2", "demos.lam=3")) == 0
    assert "skipped" in capsys.readouterr().err
    other = read_json(rd / "config.json")
    assert leaderboard.config_settings_hash({**other, "profile": {**other["profile"], "demos": {**other["profile"]["demos"], "lam": 3.0}}}) == now
    # ... and its results' profile label and curve name leave the demo override out (a method
    # that learns from demos keeps it: there it changes the run)
    from ilad_bench.harness.curves import run_settings_label
    from ilad_bench.harness.job import unlabelled_overrides

    job = run_cmd.make_jobs(run_cmd.tyro.cli(run_cmd.RunConfig, args=_run_args(tmp_path, "method.toy.iterations=2", "demos.lam=3")))[0]
    spec, _, variant, _ = job.resolve()
    assert "demos.lam=3" in job.profile["overrides"] and "demos.lam=3" not in unlabelled_overrides(spec, job.profile, variant)
    assert "demos.lam=3" not in run_settings_label({**cfg, "profile": job.profile})
    assert "demos.lam=3" in run_settings_label({**cfg, "uses_demos": True, "profile": job.profile})
    # a folder of the rule before session 29 (no uses_demos, [demos] in both hashes) is the same run ...
    old_cfg = {k: v for k, v in cfg.items() if k not in ("uses_demos", "config_hash")}
    old_hash = hash_json(result_relevant(old_cfg))
    assert old_hash != cfg["config_hash"] and leaderboard.config_settings_hash(old_cfg) == before_s29
    (rd / "config.json").write_text(json.dumps({**old_cfg, "config_hash": old_hash}))
    res = read_json(rd / "eval_test.json")
    (rd / "eval_test.json").write_text(json.dumps({**res, "config_hash": old_hash}))
    assert run_cmd.main(_run_args(tmp_path, "method.toy.iterations=2")) == 0
    assert "skipped" in capsys.readouterr().err
    # ... with its own demo settings only: by that rule another [demos] was another run
    (rd / "config.json").write_text(json.dumps({**old_cfg, "config_hash": old_hash}))
    with pytest.raises(IladBenchError, match="different configuration"):
        from ilad_bench.harness.job import _run_job

        _run_job(run_cmd.make_jobs(run_cmd.tyro.cli(run_cmd.RunConfig, args=_run_args(tmp_path, "method.toy.iterations=2", "demos.lam=3")))[0])
    # the result alone (config.json deleted) proves the old rule's folder too
    (rd / "config.json").unlink()
    assert run_cmd.main(_run_args(tmp_path, "method.toy.iterations=2")) == 0
    assert "skipped" in capsys.readouterr().err
    assert legacy == leaderboard.config_settings_hash(old_cfg, legacy=True)


def test_checkpoint_store_skips_damaged_newest_and_restores_rng(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    store = FileCheckpointStore(tmp_path, keep=3, rng=rng)
    store.save(1, {"w": 1})
    torch.manual_seed(5)
    rng_before = rng.bit_generator.state
    store.save(2, {"w": 2})
    expected = (torch.rand(3), rng.random())
    store.path(3).write_bytes(b"PK\x03\x04 truncated")  # a damaged newest file
    with pytest.warns(UserWarning, match="skipping damaged checkpoint"):
        it, state = store.latest()
    assert (it, state) == (2, {"w": 2})
    assert rng.bit_generator.state == rng_before
    assert torch.equal(torch.rand(3), expected[0]) and rng.random() == expected[1]
    assert FileCheckpointStore(tmp_path / "empty").latest() is None


def test_load_finished_returns_the_pinned_checkpoint_and_names_each_fault(tmp_path: Path) -> None:
    store = FileCheckpointStore(tmp_path, keep=3)
    store.save(1, {"w": 1})
    store.save(2, {"w": 2})
    pin = {"iteration": 1, **store.fingerprint(1)}
    assert store.load_finished(pin) == (1, {"w": 1})  # the pinned one, not the newest
    store.path(1).write_bytes(b"not a checkpoint")
    with pytest.raises(IladBenchError, match="is damaged"):
        store.load_finished(pin)
    with pytest.raises(IladBenchError, match="cannot be read"):  # hash matches, content does not load
        store.load_finished({"iteration": 1, **store.fingerprint(1)})
    store.path(1).unlink()
    with pytest.raises(IladBenchError, match="is missing"):
        store.load_finished(pin)


def test_logger_drops_rows_past_the_checkpoint_on_resume(tmp_path: Path) -> None:
    log = MetricsLogger(tmp_path)
    for it in range(1, 6):
        log.scalars(it, {"train/return": float(it)})
    log.close()
    resumed = MetricsLogger(tmp_path, resume_after=3)
    resumed.close()
    assert sorted(read_metrics(tmp_path / "metrics.csv")) == [1, 2, 3]
    assert read_metrics(tmp_path / "metrics.csv")[3] == {"train/return": 3.0}


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS), env.get("PYTHONPATH", "")])
    return env


def test_resume_after_kill_gives_the_uninterrupted_result(tmp_path: Path) -> None:
    settings = ("method.toy.iterations=14", "method.toy.checkpoint_every=2", "method.toy.step_delay_s=0.25")
    straight, killed = tmp_path / "straight", tmp_path / "killed"
    assert run_cmd.main(_run_args(straight, *settings)) == 0
    cmd = [sys.executable, "-m", "ilad_bench.cli", "run", *_run_args(killed, *settings)]
    proc = subprocess.Popen(cmd, cwd=REPO, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    ckpts = killed / "toy" / "bottle" / "seed0" / "checkpoints"
    deadline = time.monotonic() + 120
    while not (ckpts.exists() and any(p.name >= "ckpt_00000006.pt" for p in ckpts.glob("ckpt_*.pt"))):
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline, "the job never reached iteration 6"
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    rd = killed / "toy" / "bottle" / "seed0"
    assert not (rd / "eval_test.json").exists()
    killed_at = max(int(p.stem.split("_")[1]) for p in ckpts.glob("ckpt_*.pt"))
    assert 6 <= killed_at < 14
    done = subprocess.run(cmd, cwd=REPO, env=_env(), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert f"resuming from checkpoint of iteration {killed_at}" in done.stderr
    a = read_json(straight / "toy" / "bottle" / "seed0" / "eval_test.json")
    b = read_json(rd / "eval_test.json")
    for key in ("per_trial", "success_at_end", "success_once", "iteration", "config_hash"):
        assert a[key] == b[key], key
    ma, mb = read_metrics(straight / "toy/bottle/seed0/metrics.csv"), read_metrics(rd / "metrics.csv")
    assert sorted(ma) == sorted(mb) == list(range(14))
    for it in ma:
        for k in ("train/return", "train/gain", "eval_train/success_at_end", "eval_train/return"):
            assert ma[it].get(k) == mb[it].get(k), (it, k)
    # the killed attempt's training time is counted too
    assert b["train_wall_s"] >= 0.25 * 14
    # provenance keeps both attempts, the resume's with its starting iteration
    attempts = read_json(rd / "provenance.json")["attempts"]
    assert [a["from_iteration"] for a in attempts] == [0, killed_at]
    assert all(a["git"] == attempts[0]["git"] and a["versions"]["torch"] == torch.__version__ for a in attempts)
    assert [a["from_iteration"] for a in read_json(straight / "toy/bottle/seed0/provenance.json")["attempts"]] == [0]


def test_unknown_method_or_category_lists_what_exists(tmp_path: Path) -> None:
    with pytest.raises(IladBenchError, match="known categories: bottle, camera, can, mug, remote"):
        run_cmd.main(["--method", "test_harness_toy:METHOD", "--category", "cup", "--out", str(tmp_path)])
    with pytest.raises(IladBenchError, match="ilad"):
        run_cmd.main(["--method", "no_such_method", "--category", "bottle", "--out", str(tmp_path)])
    with pytest.raises(IladBenchError, match="not an ilad_bench.api.MethodSpec"):
        run_cmd.main(["--method", "test_harness_toy:ToyConfig", "--out", str(tmp_path)])
    with pytest.raises(IladBenchError, match="its fields: .*iterations"):
        run_cmd.main(_run_args(tmp_path, "method.toy.iters=3"))


def test_two_methods_two_seeds_in_a_process_pool_then_table(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from ilad_bench.commands import table as table_cmd

    env_pp = os.environ.get("PYTHONPATH", "")
    os.environ["PYTHONPATH"] = os.pathsep.join([str(TESTS), env_pp])  # for the spawned workers
    try:
        args = ["--method", "test_harness_toy:METHOD", "test_harness_toy:METHOD_B", "--category", "mug", "--seeds", "2",
                "--profile", "smoke", "--workers", "2", "--out", str(tmp_path), "--set", *TOY_SETTINGS,
                "method.toy.iterations=3", "method.toy_b.iterations=3", "method.toy_b.gain0=0.5"]
        assert run_cmd.main(args) == 0
    finally:
        os.environ["PYTHONPATH"] = env_pp
    assert len(list(tmp_path.glob("*/mug/seed*/eval_test.json"))) == 4
    (tmp_path / "toy" / "can" / "seed0").mkdir(parents=True)
    (tmp_path / "toy" / "can" / "seed0" / "config.json").write_text("{}")  # an unfinished job
    capsys.readouterr()
    assert table_cmd.main(["--runs", str(tmp_path), "--reps", "200"]) == 0
    out, err = capsys.readouterr()
    assert "skipping unfinished run folder" in err and "toy/can/seed0" in err
    main = out.split("\n\n")[1].splitlines()  # title, blank, the table
    assert main[0] == "| Model | Bottle | Remote | Mug | Can | Camera | Average |"
    rows = {ln.split(" | ")[0][2:]: ln for ln in main[2:]}
    assert len(rows) == 2
    # each job carries only its own method's overrides, so the rows' settings differ and are shown
    toy = next(r for r in rows if r.startswith("toy ["))
    toy_b = next(r for r in rows if r.startswith("toy_b (k0=0.5) ["))
    assert "method.toy.iterations=3" in toy and "toy_b" not in toy
    assert "method.toy_b.iterations=3" in toy_b and "method.toy.iterations" not in toy_b
    # an override the row label shows ("k0=0.5" is gain0=0.5) is not repeated in the profile label
    assert "gain0" not in toy_b
    cells = rows[toy].strip("| ").split(" | ")
    assert len(cells) == 7 and "(n=2)" in cells[3] and cells[1] == "—" and cells[6] == "—"


@pytest.mark.slow
def test_ray_executor_runs_a_smoke_job(tmp_path: Path) -> None:
    pytest.importorskip("ray", reason='Ray is not installed (pip install "ilad-bench[ray]")')
    env_pp = os.environ.get("PYTHONPATH", "")
    os.environ["PYTHONPATH"] = os.pathsep.join([str(TESTS), str(REPO), env_pp])
    try:
        args = _run_args(tmp_path, "method.toy.iterations=3", seeds="2") + ["--executor", "ray"]
        assert run_cmd.main(args) == 0
    finally:
        os.environ["PYTHONPATH"] = env_pp
    for seed in (0, 1):
        res = read_json(tmp_path / "toy" / "bottle" / f"seed{seed}" / "eval_test.json")
        assert res["seed"] == seed and res["trials"] == 4


def test_a_failing_job_prints_one_line_and_keeps_the_traceback(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    flag = tmp_path / "broken"
    flag.touch()
    args = _run_args(tmp_path / "runs", "method.toy.iterations=4", f"method.toy.fail_while={flag}")
    assert run_cmd.main(args) == 1
    err = capsys.readouterr().err
    rd = tmp_path / "runs" / "toy" / "bottle" / "seed0"
    failed = [line for line in err.splitlines() if line.startswith("FAILED test_harness_toy/bottle/seed0")]
    assert len(failed) == 1 and "Traceback" not in err and "--verbose" in err
    # the cause (type, message on one line, where it was raised) and where the traceback went
    assert "RuntimeError: toy failure at iteration 2 second line of the message (at test_harness_toy.py:" in failed[0]
    assert "in toy_train)" in failed[0] and f"traceback in {rd / 'log.txt'}" in failed[0]
    assert "Traceback (most recent call last)" in (rd / "log.txt").read_text()
    mark = read_json(rd / "failed.json")
    assert "toy failure" in mark["error"] and "raise RuntimeError" in mark["traceback"]
    assert run_cmd.main([*args, "--verbose"]) == 1
    assert "Traceback (most recent call last)" in capsys.readouterr().err  # --verbose shows it
    # the cause removed, the same command resumes and finishes; the folder is no longer marked
    flag.unlink()
    assert run_cmd.main(args) == 0
    assert not (rd / "failed.json").exists() and (rd / "eval_test.json").exists()
    from ilad_bench.harness.job import failure_line

    # the suite's own errors stay as they are worded
    assert failure_line(IladBenchError("demo dataset x is corrupt; regenerate it")) == "demo dataset x is corrupt; regenerate it"


def test_a_resume_on_other_demos_is_refused(tmp_path: Path) -> None:
    from ilad_bench.harness.job import _check_same_demos

    now = {"path": "demos/x.h5", "sha256": "b" * 64}
    _check_same_demos(tmp_path, {"demos": {"sha256": "b" * 64}}, now)  # the same dataset: resumes
    _check_same_demos(tmp_path, {"demos": None}, now)  # no demo record: the config hash pins the settings
    with pytest.raises(IladBenchError, match="resuming would mix the two"):
        _check_same_demos(tmp_path, {"demos": {"sha256": "a" * 64}}, now)
