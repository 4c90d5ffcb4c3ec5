"""Run folders that cannot lie (issue 13), by fault injection on real toy runs: a truncated
config.json, a cut metrics.csv, a damaged final checkpoint, and two runs on one folder."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from filelock import FileLock

from ilad_bench.checkpoints import read_metrics
from ilad_bench.commands import eval as eval_cmd, run as run_cmd
from ilad_bench.errors import IladBenchError
from ilad_bench.harness.job import _run_job
from ilad_bench.io import read_json

TESTS = Path(__file__).resolve().parent
sys.path.insert(0, str(TESTS))
from test_harness import _run_args  # noqa: E402


def _job(out: Path, *extra: str):
    return run_cmd.make_jobs(run_cmd.tyro.cli(run_cmd.RunConfig, args=_run_args(out, *extra)))[0]


def _finished(out: Path, iterations: int = 4) -> Path:
    assert run_cmd.main(_run_args(out, f"method.toy.iterations={iterations}")) == 0
    return out / "toy" / "bottle" / "seed0"


def test_truncated_config_json_is_rebuilt_only_when_the_result_proves_it(tmp_path: Path) -> None:
    rd = _finished(tmp_path)
    good = (rd / "config.json").read_text()
    (rd / "config.json").write_text(good[: len(good) // 2])
    # the same command: the result carries this configuration's hash -> rebuilt, skipped
    assert _run_job(_job(tmp_path, "method.toy.iterations=4"))["status"] == "skipped"
    assert json.loads((rd / "config.json").read_text())["config_hash"] == json.loads(good)["config_hash"]
    # other settings over a truncated config.json: refused, never accepted as finished
    (rd / "config.json").write_text(good[:40])
    with pytest.raises(IladBenchError, match="unreadable"):
        _run_job(_job(tmp_path, "method.toy.iterations=5"))
    # an unfinished folder (checkpoints, no result) with an unreadable config.json: refused
    (rd / "eval_test.json").unlink()
    with pytest.raises(IladBenchError, match="unreadable"):
        _run_job(_job(tmp_path, "method.toy.iterations=4"))


def test_cut_metrics_file_is_rewritten_from_the_checkpoint_on_resume(tmp_path: Path) -> None:
    rd = _finished(tmp_path)
    whole = read_metrics(rd / "metrics.csv")
    # a killed attempt: no final files, newest checkpoint gone, metrics.csv cut inside a number
    for name in ("eval_test.json", "train_done.json"):
        (rd / name).unlink()
    (rd / "checkpoints" / "ckpt_00000004.pt").unlink()
    text = (rd / "metrics.csv").read_text()
    cut = text.rindex(",") + 3  # inside the last value of the last row
    (rd / "metrics.csv").write_text(text[:cut])
    assert _run_job(_job(tmp_path, "method.toy.iterations=4"))["status"] == "done"
    after = read_metrics(rd / "metrics.csv")
    assert {k: after[k] for k in (0, 1, 2)} == {k: whole[k] for k in (0, 1, 2)}  # exact, from the checkpoint
    untimed = lambda row: {k: v for k, v in row.items() if not k.startswith("time/")}  # noqa: E731
    assert untimed(after[3]) == untimed(whole[3])  # the redone iteration (only its wall time differs)
    # the curve-evaluation time of the attempt before the kill is carried over, not restarted: row 2
    # (iterations 0-2's evaluations) came from the checkpoint, row 3 adds the redone one
    assert after[3]["time/curve_eval_s"] >= after[2]["time/curve_eval_s"] > 0
    res = read_json(rd / "eval_test.json")
    assert res["curve_wall_s"] == read_json(rd / "train_done.json")["curve_wall_s"] >= after[3]["time/curve_eval_s"]


def test_eval_refuses_a_damaged_final_checkpoint(tmp_path: Path) -> None:
    rd = _finished(tmp_path)
    done = read_json(rd / "train_done.json")
    assert done["checkpoint"] == "ckpt_00000004.pt" and len(done["sha256"]) == 64
    ckpt = rd / "checkpoints" / done["checkpoint"]
    data = ckpt.read_bytes()
    ckpt.write_bytes(data[: len(data) // 2])
    with pytest.raises(IladBenchError, match="damaged"):
        eval_cmd.main([str(rd), "--out", str(tmp_path / "re.json")])
    assert not (tmp_path / "re.json").exists()


def test_a_busy_run_folder_is_refused(tmp_path: Path) -> None:
    job = _job(tmp_path, "method.toy.iterations=2")
    lock = FileLock(str(tmp_path / ".locks" / "toy-bottle-seed0.lock"))
    (tmp_path / ".locks").mkdir()
    with lock:
        with pytest.raises(IladBenchError, match="in use by another"):
            _run_job(job)
    assert not (tmp_path / "toy").exists()  # nothing written by the refused job
    assert _run_job(job)["status"] == "done"


def test_eval_of_a_chosen_iteration_is_what_the_shorter_run_ends_with(tmp_path: Path) -> None:
    long_rd = tmp_path / "long" / "toy" / "bottle" / "seed0"
    assert run_cmd.main(_run_args(tmp_path / "long", "method.toy.iterations=4", "harness.keep_checkpoints=5")) == 0
    short = read_json(_finished(tmp_path / "short", iterations=1) / "eval_test.json")
    assert eval_cmd.main([str(long_rd), "--iteration", "1", "--out", str(tmp_path / "it1.json")]) == 0
    it1 = read_json(tmp_path / "it1.json")
    assert it1["iteration"] == 1 and it1["per_trial"] == short["per_trial"]
    final = read_json(long_rd / "eval_test.json")
    assert it1["per_trial"] != final["per_trial"]  # the two policies differ: the choice mattered
    assert eval_cmd.main([str(long_rd), "--iteration", "4", "--out", str(tmp_path / "it4.json")]) == 0
    assert read_json(tmp_path / "it4.json")["per_trial"] == final["per_trial"]
    # a checkpoint the run no longer keeps: refused with the ones it has and the setting to change
    (long_rd / "checkpoints" / "ckpt_00000002.pt").unlink()
    with pytest.raises(IladBenchError, match=r"no checkpoint of iteration 2 \(it has 1, 3, 4\).*keep_checkpoints"):
        eval_cmd.main([str(long_rd), "--iteration", "2"])
    with pytest.raises(IladBenchError, match="--iteration must be"):
        eval_cmd.main([str(long_rd), "--iteration", "-1"])
    ckpt = long_rd / "checkpoints" / "ckpt_00000003.pt"
    ckpt.write_bytes(ckpt.read_bytes()[:100])  # a cut file: named, never replaced by another checkpoint
    with pytest.raises(IladBenchError, match="ckpt_00000003.pt is unreadable or damaged"):
        eval_cmd.main([str(long_rd), "--iteration", "3"])


def test_test_curve_leaves_training_and_the_result_alone(tmp_path: Path) -> None:
    from ilad_bench.commands import plot as plot_cmd

    plain = _finished(tmp_path / "plain")
    assert run_cmd.main(_run_args(tmp_path / "curve", "method.toy.iterations=4", "harness.test_every=1",
                                  "harness.keep_checkpoints=5")) == 0
    curve = tmp_path / "curve" / "toy" / "bottle" / "seed0"
    # not hashed: the same settings hash, the same trials at the end, the same training figures
    assert read_json(curve / "config.json")["config_hash"] == read_json(plain / "config.json")["config_hash"]
    assert read_json(curve / "eval_test.json")["per_trial"] == read_json(plain / "eval_test.json")["per_trial"]
    a, b = read_metrics(plain / "metrics.csv"), read_metrics(curve / "metrics.csv")
    kept = lambda row: {k: v for k, v in row.items() if k.startswith(("train/", "eval_train/"))}  # noqa: E731
    assert [kept(a[i]) for i in range(4)] == [kept(b[i]) for i in range(4)]
    assert not any(k.startswith("eval_test/") for row in a.values() for k in row)
    # the curves' time is reported as the part of train_wall_s it is, and only theirs: none without curves
    rb = read_json(curve / "eval_test.json")
    assert 0 < rb["curve_wall_s"] < rb["train_wall_s"]
    # a row's times include its own iteration's evaluations: row 0 already counts one test curve
    times = [b[i]["time/curve_eval_s"] for i in range(4)]
    assert 0 < times[0] < times[1] < times[2] < times[3] <= rb["curve_wall_s"]
    assert run_cmd.main(_run_args(tmp_path / "none", "method.toy.iterations=4", "harness.eval_every=0")) == 0
    assert read_json(tmp_path / "none" / "toy" / "bottle" / "seed0" / "eval_test.json")["curve_wall_s"] == 0.0
    # point k is the policy after iteration k: checkpoint k + 1, as `eval --iteration` sees it
    for k in range(4):
        assert eval_cmd.main([str(curve), "--iteration", str(k + 1), "--out", str(tmp_path / "e.json")]) == 0
        assert b[k]["eval_test/success_at_end"] == read_json(tmp_path / "e.json")["success_at_end"]
        assert b[k]["eval_test/return"] == pytest.approx(read_json(tmp_path / "e.json")["return"], rel=1e-9)
    assert plot_cmd.main(["--runs", str(tmp_path / "curve"), "--metric", "test-success", "--out", str(tmp_path / "t.png")]) == 0
    assert (tmp_path / "t.png").read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(IladBenchError, match="test_every"):
        run_cmd.main(_run_args(tmp_path / "bad", "harness.test_every=-1"))
