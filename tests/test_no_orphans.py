"""Issue 13, no orphans: worker processes die with their parent (kill -9 included), and SIGTERM
of a command stops it as Ctrl-C does. Real processes throughout: a parent python process with a
pool (`procs.imap_unordered`) whose workers sleep, killed from here; then `ilad-bench run` itself."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
sys.path.insert(0, str(TESTS))
from test_harness_toy import TOY_SETTINGS  # noqa: E402

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads process states from /proc")


def _alive(pid: int) -> bool:
    """True while `pid` runs (a zombie, dead but not yet reaped by its new parent, counts as gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rpartition(")")[2].split()[0] not in ("Z", "X")


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if int((d / "stat").read_text().rpartition(")")[2].split()[1]) == pid:
                    out.append(int(d.name))
            except (OSError, ValueError, IndexError):
                continue
    return out


def _descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        kids = _children(todo.pop())
        out += kids
        todo += kids
    return out


def _wait_until(cond, timeout_s: float, what: str, proc: subprocess.Popen | None = None) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the parent exited (code {proc.returncode}) before {what}")
        assert time.monotonic() < deadline, f"not within {timeout_s} s: {what}"
        time.sleep(0.05)


# A parent with a pool of 2 workers (`imap_unordered`); each writes its pid to DIR/<pid> and
# sleeps. With "die", a first item kills its worker at once, so one of the two sleeping workers is
# the replacement the pool started (from the same thread: it must die with the parent too). The
# parent runs under sigterm_as_interrupt and, once interrupted, reports which workers still run
# (before it exits, so what it reports is the pool's doing, not the parent-death signal).
PARENT = textwrap.dedent('''
    import os, signal, sys, time
    from pathlib import Path
    from ilad_bench.procs import imap_unordered, sigterm_as_interrupt

    def work(item):
        kind, d = item
        if kind == "die":
            os.kill(os.getpid(), signal.SIGKILL)
        (Path(d) / str(os.getpid())).write_text("")
        time.sleep(120)

    def alive(pid):
        try:
            return Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0] not in ("Z", "X")
        except OSError:
            return False

    if __name__ == "__main__":
        d = sys.argv[1]
        items = [("die", d)] * (sys.argv[2:] == ["die"]) + [("sleep", d)] * 2
        with sigterm_as_interrupt():
            try:
                for _ in imap_unordered(work, items, 2):
                    pass
            except KeyboardInterrupt:
                pids = [int(p.name) for p in Path(d).iterdir()]
                print("still running:", [p for p in pids if alive(p)], flush=True)
                sys.exit(130)
''')


def _start_parent(tmp_path: Path, *args: str) -> tuple[subprocess.Popen, list[int]]:
    script, pids = tmp_path / "parent.py", tmp_path / "pids"
    script.write_text(PARENT)
    pids.mkdir()
    proc = subprocess.Popen([sys.executable, str(script), str(pids), *args], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    _wait_until(lambda: len(list(pids.iterdir())) == 2, 60, "both workers started", proc)
    return proc, [int(p.name) for p in pids.iterdir()]


@pytest.mark.parametrize("replaced", [False, True], ids=["workers", "with-a-replacement-worker"])
def test_pool_workers_die_when_the_parent_is_killed_with_sigkill(tmp_path: Path, replaced: bool) -> None:
    proc, workers = _start_parent(tmp_path, *(["die"] if replaced else []))
    assert all(_alive(p) for p in workers)
    proc.kill()
    proc.wait()
    _wait_until(lambda: not any(_alive(p) for p in workers), 5, f"workers {workers} gone after kill -9 of their parent")


def test_sigterm_interrupts_the_parent_which_terminates_its_workers(tmp_path: Path) -> None:
    proc, workers = _start_parent(tmp_path)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)  # the jobs sleep 120 s: returning first means the pool did not wait for them
    assert proc.returncode == 130, err
    assert "still running: []" in out, (out, err)
    assert not any(_alive(p) for p in workers)


def test_the_pool_runs_the_callers_initializer_in_each_worker(tmp_path: Path) -> None:
    from ilad_bench.procs import imap_unordered

    cwds = {cwd for _, cwd in imap_unordered(os.path.realpath, ["."] * 4, 2, initializer=os.chdir,
                                             initargs=(str(tmp_path),))}  # realpath(".") in the worker: its cwd
    assert cwds == {os.path.realpath(tmp_path)}


def test_a_worker_whose_parent_is_already_gone_exits_at_once() -> None:
    # expected parent = its own pid, never its ppid: as if the parent died before the initializer ran
    code = "import os; from ilad_bench.procs import die_with_parent; die_with_parent(os.getpid()); print('alive')"
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert done.returncode == 1 and "alive" not in done.stdout, (done.stdout, done.stderr)


def test_the_watchdog_fallback_ends_an_orphan(tmp_path: Path) -> None:
    """Where prctl is unavailable: the watchdog thread alone (no parent-death signal) ends a
    process whose parent was killed."""
    pid_file = tmp_path / "child.pid"
    child = ("import os, time; from ilad_bench.procs import _watch_parent; _watch_parent(os.getppid(), 0.2); "
             "print(os.getpid(), flush=True); time.sleep(120)")
    parent = (f"import subprocess, sys, pathlib; p = subprocess.Popen([sys.executable, '-c', {child!r}], stdout=subprocess.PIPE); "
              f"pathlib.Path({str(pid_file)!r}).write_text(p.stdout.readline().decode()); p.wait()")
    proc = subprocess.Popen([sys.executable, "-c", parent], cwd=REPO)
    _wait_until(lambda: pid_file.exists() and pid_file.read_text().strip(), 60, "the child started", proc)
    pid = int(pid_file.read_text())
    assert _alive(pid)
    proc.kill()
    proc.wait()
    _wait_until(lambda: not _alive(pid), 3, f"the orphan {pid} ended by its watchdog")


@pytest.mark.slow  # ~20 s on 2 busy cores: three python processes import torch
def test_sigterm_of_ilad_bench_run_stops_like_ctrl_c_and_leaves_no_workers(tmp_path: Path) -> None:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS), env.get("PYTHONPATH", "")])
    out = tmp_path / "runs"
    cmd = [sys.executable, "-m", "ilad_bench.cli", "run", "--method", "test_harness_toy:METHOD", "--category", "bottle",
           "--seeds", "2", "--profile", "smoke", "--workers", "2", "--out", str(out), "--no-table",
           "--set", *TOY_SETTINGS, "method.toy.iterations=100000", "method.toy.step_delay_s=0.1"]
    with open(tmp_path / "stderr.txt", "w+") as err:
        proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=err)
        try:
            metrics = [out / "toy" / "bottle" / f"seed{s}" / "metrics.csv" for s in (0, 1)]
            _wait_until(lambda: all(m.exists() and m.stat().st_size > 0 for m in metrics), 300, "both jobs training", proc)
            tree = _descendants(proc.pid)
            assert len(tree) >= 2, tree  # the two pool workers (and multiprocessing's resource tracker)
            proc.send_signal(signal.SIGTERM)
            proc.wait(timeout=60)  # the jobs never end by themselves: returning at all is the stop
        finally:
            if proc.poll() is None:
                proc.kill()
        err.seek(0)
        log = err.read()
    assert proc.returncode == 130, log
    assert "interrupted" in log.splitlines(), log  # the Ctrl-C path of ilad_bench.cli
    _wait_until(lambda: not any(_alive(p) for p in tree), 20, f"no process of the run left ({tree})")
    assert not list(out.glob("*/*/seed*/eval_test.json"))  # stopped mid-training, resumable as after Ctrl-C
