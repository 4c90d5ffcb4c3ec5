"""Issue 14, one pool helper: `ilad_bench.procs.imap_unordered` gives the same results with one
worker (in this process) and with several; a worker process that dies fails only its item; the
`more` rule holds submission back; a sweep loses only the job whose process died.

The toy functions are module-level (spawn pickles them by name) and this module imports nothing
heavy: each worker imports it."""

from __future__ import annotations

import contextlib
import itertools
import os
import signal
import sys
import time
from pathlib import Path

import pytest

from ilad_bench.errors import IladBenchError
from ilad_bench.procs import RemoteTraceback, WorkerDied, imap_unordered

TESTS = Path(__file__).resolve().parent

_OFFSET = {"value": 0}


def _set_offset(value: int) -> None:
    _OFFSET["value"] = value


def _square_plus_offset(x: int) -> tuple[int, int]:
    return x * x + _OFFSET["value"], os.getpid()


def _die_on(x: int) -> int:
    """Item 3 kills its own process (as kill -9 or the OOM killer would), item 5 exits with code
    7 (os._exit: no cleanup, as a crash in native code); the rest take a moment."""
    if x == 3:
        os.kill(os.getpid(), signal.SIGKILL)
    if x == 5:
        os._exit(7)
    time.sleep(0.1)
    return x * 10


def _raise_on_two(x: int) -> int:
    if x == 2:
        raise ValueError(f"bad item {x}")
    return x


def _failing_init() -> None:
    raise IladBenchError("no simulator here")


def _sleep_then(x: tuple[str, float]) -> str:
    time.sleep(x[1])
    return x[0]


def test_one_and_two_workers_give_the_same_results_initializer_included() -> None:
    runs = {}
    for workers in (1, 2):
        out = list(imap_unordered(_square_plus_offset, range(7), workers, initializer=_set_offset, initargs=(100,)))
        runs[workers] = sorted((item, res[0]) for item, res in out)
        pids = {res[1] for _, res in out}
        if workers == 1:
            assert pids == {os.getpid()}  # in this process
        else:
            assert os.getpid() not in pids and 1 <= len(pids) <= 2
    assert runs[1] == runs[2] == [(x, x * x + 100) for x in range(7)]
    _OFFSET["value"] = 0


def test_a_worker_that_dies_fails_only_its_item_and_is_replaced() -> None:
    out = dict(imap_unordered(_die_on, range(8), 2))
    assert sorted(out) == list(range(8))
    for x in (0, 1, 2, 4, 6, 7):
        assert out[x] == x * 10
    killed, exited = out[3], out[5]
    assert isinstance(killed, WorkerDied) and isinstance(killed, IladBenchError)
    assert killed.exitcode == -signal.SIGKILL
    assert "died (killed by SIGKILL: killed, or out of memory?)" in str(killed)
    assert isinstance(exited, WorkerDied) and exited.exitcode == 7 and "exit code 7" in str(exited)


def test_exceptions_of_fn_and_of_the_initializer_propagate() -> None:
    with pytest.raises(ValueError, match="bad item 2"):
        list(imap_unordered(_raise_on_two, range(4), 1))
    with pytest.raises(ValueError, match="bad item 2") as info:
        list(imap_unordered(_raise_on_two, range(4), 2))
    assert isinstance(info.value.__cause__, RemoteTraceback) and "_raise_on_two" in str(info.value.__cause__)
    with pytest.raises(IladBenchError, match="no simulator here"):
        list(imap_unordered(_square_plus_offset, range(4), 2, initializer=_failing_init))


@pytest.mark.parametrize("workers", [1, 2])
def test_more_holds_submission_back_and_ends_the_iteration(workers: int) -> None:
    asked: list[tuple[int, int]] = []

    def more(item: int, in_flight: int) -> bool:
        asked.append((item, in_flight))
        return item < 5

    # an endless iterator: `more` alone ends it; the item it refused is never run
    got = [item for item, _ in imap_unordered(_square_plus_offset, itertools.count(), workers, more=more)]
    assert sorted(got) == [0, 1, 2, 3, 4]
    assert max(n for _, n in asked) <= workers - 1  # at most `workers` in flight
    assert [i for i, _ in asked if i >= 5] == [5] * len([i for i, _ in asked if i >= 5])  # 5 held back, never 6

    # one at a time: False while one is in flight, asked again once it finished
    asked.clear()
    one_at_a_time = [item for item, _ in imap_unordered(_square_plus_offset, range(4), workers,
                                                        more=lambda item, n: asked.append((item, n)) or n == 0)]
    assert one_at_a_time == [0, 1, 2, 3] and all(n <= 1 for _, n in asked)


def test_closing_early_terminates_the_busy_workers() -> None:
    items = [("fast", 0.0), ("slow", 120.0)]
    results = imap_unordered(_sleep_then, items, 2)
    t0 = time.monotonic()
    with contextlib.closing(results):
        assert next(results) == (("fast", 0.0), "fast")
    assert time.monotonic() - t0 < 60  # did not wait for the slow item
    # and the processes are gone: none of this process's children is left
    import multiprocessing as mp

    assert not [p for p in mp.active_children() if p.name == "ilad-bench-worker"]


# --- the local executor: a sweep loses only the job whose process died --------------------------

@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="kills a process with SIGKILL")
def test_a_sweep_with_one_killed_worker_finishes_the_other_job_and_resumes_it(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    sys.path.insert(0, str(TESTS))
    from test_harness_toy import TOY_SETTINGS

    from ilad_bench.commands import run as run_cmd
    from ilad_bench.io import read_json

    flag = tmp_path / "die-once"
    flag.touch()  # the first job to reach iteration 2 removes it and kills its own process
    out = tmp_path / "runs"
    args = ["--method", "test_harness_toy:METHOD", "--category", "bottle", "--seeds", "2", "--profile", "smoke",
            "--workers", "2", "--out", str(out), "--no-table", "--set", *TOY_SETTINGS,
            "method.toy.iterations=4", f"method.toy.die_while={flag}"]
    env_pp = os.environ.get("PYTHONPATH", "")
    os.environ["PYTHONPATH"] = os.pathsep.join([str(TESTS), env_pp])  # for the spawned workers
    try:
        assert run_cmd.main(args) == 1
        err = capsys.readouterr().err
        failed = [ln for ln in err.splitlines() if ln.startswith("FAILED ")]
        assert len(failed) == 1, err
        assert "worker process" in failed[0] and "died (killed by SIGKILL: killed, or out of memory?)" in failed[0]
        assert "resumes it from its newest checkpoint" in failed[0]
        died = int(failed[0].split(":")[0].rsplit("seed", 1)[1])
        assert not flag.exists()
        assert (out / "toy" / "bottle" / f"seed{1 - died}" / "eval_test.json").exists()  # the other job finished
        assert not (out / "toy" / "bottle" / f"seed{died}" / "eval_test.json").exists()
        # the parent recorded the death where run_job records failures
        marker = read_json(out / "toy" / "bottle" / f"seed{died}" / "failed.json")
        assert "died (killed by SIGKILL" in marker["error"]
        assert "FAILED: worker process" in (out / "toy" / "bottle" / f"seed{died}" / "log.txt").read_text()
        assert run_cmd.main(args) == 0  # the same command: the died job resumes, the finished one is skipped
    finally:
        os.environ["PYTHONPATH"] = env_pp
    for seed in (0, 1):
        assert read_json(out / "toy" / "bottle" / f"seed{seed}" / "eval_test.json")["seed"] == seed
    log = (out / "toy" / "bottle" / f"seed{died}" / "log.txt").read_text()
    assert "resuming from checkpoint of iteration 2" in log, log  # where it died: before iteration 2's report
    assert not (out / "toy" / "bottle" / f"seed{died}" / "failed.json").exists()  # the new start removed it


# --- demo generation: a died attempt stops the run with an error that says how to resume ---------

def test_generate_raises_on_a_died_attempt_and_does_not_log_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """generate's side only (a real attempt costs a simulator): the pool is replaced by one that
    reports attempt 0 failed as an ordinary attempt and attempt 1's worker dead, and asks `more`
    as imap_unordered does."""
    from ilad_bench import procs
    from ilad_bench.demos.generate import DemoSpec, dataset_dir, generate, read_attempts

    asked = []

    def pool(fn, items, workers, *, initializer=None, initargs=(), more=None):  # noqa: ANN001, ANN202
        for i in items:
            asked.append(i)
            if not more(i, 0):
                return
            yield i, ({"attempt": i, "status": "failed", "reason": "toy"} if i == 0 else WorkerDied(4242, -9))

    monkeypatch.setattr(procs, "imap_unordered", pool)
    spec = DemoSpec("bottle", 2, profile="smoke")
    with pytest.raises(IladBenchError) as info:
        generate(spec, out=tmp_path, workers=2, progress=False)
    msg = str(info.value)
    assert f"demo attempt 1 of {spec.name}: worker process 4242 died (killed by SIGKILL" in msg
    assert "not logged" in msg and "running the same command again resumes" in msg
    assert asked == [0, 1, 2]  # no submission after the death (2 was refused), no retry of 1
    assert [r["attempt"] for r in read_attempts(dataset_dir(spec, tmp_path) / "attempts.jsonl")] == [0]


def test_build_many_lists_an_object_whose_worker_died_among_its_failures(monkeypatch: pytest.MonkeyPatch) -> None:
    """build_many's side only (the pool is replaced: the second object's worker died, the others
    are built as _build_one reports them)."""
    from ilad_bench import procs
    from ilad_bench.assets.categories import CATEGORIES
    from ilad_bench.assets.store import build_many, recipes

    def pool(fn, items, workers, **_):  # noqa: ANN001, ANN202
        for n, job in enumerate(items):
            yield job, WorkerDied(99, -9) if n == 1 else (job[0].object_id, f"asset of {job[0].object_id}", [], None)

    monkeypatch.setattr(procs, "imap_unordered", pool)
    rs = recipes(CATEGORIES[0], "train")[:3]
    ok, failures, _ = build_many(rs, {"any": "params"}, workers=2)
    assert set(ok) == {rs[0].object_id, rs[2].object_id}  # one category: the pool's order is the list's
    assert failures == {rs[1].object_id: "worker process 99 died (killed by SIGKILL: killed, or out of memory?) "
                                         "while building it"}
