"""`leaderboard add` is all or nothing: broken results files or runs are refused with one
IladBenchError line naming the file, before any file is written (real files in tmp_path)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from ilad_bench import paths
from ilad_bench.errors import IladBenchError
from ilad_bench.harness import leaderboard, results
from ilad_bench.io import atomic_write_json, read_json


def _write_run(root: Path, method: str, label: str, cat: str, seed: int, s_end: float, demos: str | None = None) -> Path:
    """A finished run folder as the harness writes it (config, provenance, eval_test.json);
    `demos`: the SHA-256 of the demo dataset it learned from."""
    rd = root / method / cat / f"seed{seed}"
    atomic_write_json(rd / "config.json", {"method": method, "label": label, "category": cat, "seed": seed,
                                           "profile": {"profile": "quick", "demos": {"num": 20}, "method": {}, "overrides": []}})
    atomic_write_json(rd / "provenance.json", {
        "git": {"revision": "0" * 40, "dirty": False}, "versions": {"torch": "x"}, "plugin": {"method": method},
        "machine": {"host": "testhost", "cpus": 2}, "assets": None,
        "demos": None if demos is None else {"path": "demos/x.h5", "sha256": demos}})
    atomic_write_json(rd / "eval_test.json", {
        "method": method, "variant": "", "label": label, "category": cat, "seed": seed, "profile": "quick",
        "success_at_end": s_end, "success_once": s_end, "trials": 100, "iteration": 10, "train_wall_s": 60.0,
        "eval_wall_s": 5.0, "config_hash": "a" * 64})
    return rd


def _truncate(path: Path) -> None:
    text = path.read_text()
    path.write_text(text[: len(text) // 2])


def _snapshot(board: Path) -> dict[str, bytes]:
    return {str(p.relative_to(board)): p.read_bytes() for p in sorted(board.rglob("*")) if p.is_file()}


@pytest.fixture()
def board(tmp_path: Path) -> Path:
    """A leaderboard root holding two results files (rl, dapg_pc) and its README."""
    b = tmp_path / "board"
    b.mkdir()
    shutil.copy(paths.leaderboard_dir() / "schema.json", b / "schema.json")
    first = tmp_path / "first"
    _write_run(first, "rl", "RL", "bottle", 0, 0.1)
    _write_run(first, "dapg_pc", "DAPG+PC", "bottle", 0, 0.3)
    leaderboard.add([first], root=b)
    assert leaderboard.file_for("rl", "", "quick", b).exists() and (b / "README.md").exists()
    return b


@pytest.fixture()
def new_runs(tmp_path: Path) -> Path:
    root = tmp_path / "new"
    _write_run(root, "rl", "RL", "bottle", 1, 0.2)
    return root


def _one_line(err: pytest.ExceptionInfo[IladBenchError]) -> str:
    msg = str(err.value)
    assert "\n" not in msg
    return msg


def test_truncated_unrelated_file_refuses_and_leaves_every_file_untouched(board: Path, new_runs: Path) -> None:
    unrelated = leaderboard.file_for("dapg_pc", "", "quick", board)
    _truncate(unrelated)
    before = _snapshot(board)
    with pytest.raises(IladBenchError) as err:
        leaderboard.add([new_runs], root=board)
    msg = _one_line(err)
    assert unrelated.name in msg and "is not valid JSON (line" in msg and "git checkout --" in msg
    assert _snapshot(board) == before  # the target rl file, the README and the broken file itself
    assert len(read_json(leaderboard.file_for("rl", "", "quick", board))["runs"]) == 1


def test_schema_invalid_unrelated_file_refuses_before_writing(board: Path, new_runs: Path) -> None:
    unrelated = leaderboard.file_for("dapg_pc", "", "quick", board)
    data = read_json(unrelated)
    data["runs"][0]["success_at_end"] = 2.0
    atomic_write_json(unrelated, data)
    before = _snapshot(board)
    with pytest.raises(IladBenchError) as err:
        leaderboard.add([new_runs], root=board)
    msg = _one_line(err)
    assert unrelated.name in msg and "success_at_end" in msg and "git checkout --" in msg
    assert _snapshot(board) == before


def test_truncated_target_file_is_one_line_naming_it(board: Path, new_runs: Path) -> None:
    target = leaderboard.file_for("rl", "", "quick", board)
    _truncate(target)
    before = _snapshot(board)
    with pytest.raises(IladBenchError) as err:
        leaderboard.add([new_runs], root=board)
    msg = _one_line(err)
    assert target.name in msg and "is not valid JSON (line" in msg
    assert _snapshot(board) == before
    # check and readme report the same line
    with pytest.raises(IladBenchError, match="is not valid JSON"):
        leaderboard.load_all(board)
    with pytest.raises(IladBenchError, match="is not valid JSON"):
        leaderboard.write_readme(board)
    assert _snapshot(board) == before


def test_truncated_eval_test_json_gives_the_reason_table_gives(board: Path, tmp_path: Path) -> None:
    run = _write_run(tmp_path / "broken", "rl", "RL", "bottle", 2, 0.5)
    _truncate(run / "eval_test.json")
    _, skipped = results.collect(tmp_path / "broken")  # what `ilad-bench table` prints
    assert len(skipped) == 1
    before = _snapshot(board)
    with pytest.raises(IladBenchError) as err:
        leaderboard.add([tmp_path / "broken"], root=board)
    msg = _one_line(err)
    assert msg.startswith("no finished runs below ")
    assert skipped[0] in msg and "corrupt eval_test.json" in msg and str(run) in msg
    assert _snapshot(board) == before


def test_no_run_folders_and_missing_root(board: Path, tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(IladBenchError, match="no run folders there"):
        leaderboard.add([tmp_path / "empty"], root=board)
    with pytest.raises(IladBenchError, match="does not exist"):
        leaderboard.add([tmp_path / "nowhere"], root=board)


def test_broken_run_among_good_ones_writes_nothing(board: Path, tmp_path: Path) -> None:
    """A later row's bad run (unreadable provenance) must not leave earlier rows written."""
    root = tmp_path / "mixed"
    _write_run(root, "dapg_pc", "DAPG+PC", "bottle", 1, 0.4)  # sorts first
    bad = _write_run(root, "rl", "RL", "bottle", 1, 0.2)
    _truncate(bad / "provenance.json")
    before = _snapshot(board)
    with pytest.raises(IladBenchError) as err:
        leaderboard.add([root], root=board)
    msg = _one_line(err)
    assert "rl/bottle/seed1/provenance.json unreadable" in msg
    assert _snapshot(board) == before


def test_mixed_settings_in_a_later_row_writes_nothing(board: Path, tmp_path: Path) -> None:
    root = tmp_path / "changed"
    _write_run(root, "dapg_pc", "DAPG+PC", "bottle", 1, 0.4)  # fine on its own
    rd = _write_run(root, "rl", "RL", "bottle", 1, 0.2)
    cfg = read_json(rd / "config.json")
    atomic_write_json(rd / "config.json", {**cfg, "profile": {**cfg["profile"], "method": {"rl": {"init_log_std": -1.0}}}})
    before = _snapshot(board)
    with pytest.raises(IladBenchError, match="other settings.*--replace"):
        leaderboard.add([root], root=board)
    assert _snapshot(board) == before


def test_good_add_writes_targets_and_readme(board: Path, new_runs: Path) -> None:
    written, warnings = leaderboard.add([new_runs], root=board)
    target = leaderboard.file_for("rl", "", "quick", board)
    assert written == [target] and not warnings
    assert [e["seed"] for e in read_json(target)["runs"]] == [0, 1]
    assert "| RL | 0.15 ± 0.05 (n=2) |" in (board / "README.md").read_text()
    assert not [p for p in board.rglob("*.tmp*")]  # no temporary files left behind


def test_runs_on_other_demos_are_refused_then_filed_apart_or_replaced(board: Path, tmp_path: Path) -> None:
    first, other = tmp_path / "a", tmp_path / "b"
    _write_run(first, "ilad", "ILAD", "bottle", 0, 0.24, demos="b6" * 32)
    leaderboard.add([first], root=board)
    _write_run(other, "ilad", "ILAD", "bottle", 1, 0.5, demos="0b" * 32)  # another seed, other demo bytes
    target = leaderboard.file_for("ilad", "", "quick", board)
    before = _snapshot(board)
    with pytest.raises(IladBenchError) as err:
        leaderboard.add([other], root=board)
    msg = _one_line(err)
    assert "trained on other demos" in msg and "b6b6b6b6b6b6 vs 0b0b0b0b0b0b" in msg and "--profile" in msg
    assert _snapshot(board) == before
    # filed under another profile name: a row of its own, the old row untouched
    written, _ = leaderboard.add([other], root=board, profile="quick (demos 0b0b0b0b)")
    apart = leaderboard.file_for("ilad", "", "quick (demos 0b0b0b0b)", board)
    assert written == [apart] and read_json(apart)["profile"] == "quick (demos 0b0b0b0b)"
    assert target.read_bytes() == before[str(target.relative_to(board))]
    assert "## Profile `quick (demos 0b0b0b0b)`" in (board / "README.md").read_text()
    # --replace drops the runs on the old demos
    leaderboard.add([other], root=board, replace=True)
    assert [(e["seed"], e["provenance"]["demos"]["sha256"][:2]) for e in read_json(target)["runs"]] == [(1, "0b")]
    # the same demos are no conflict; another category's demos are not compared
    _write_run(tmp_path / "c", "ilad", "ILAD", "bottle", 2, 0.3, demos="0b" * 32)
    _write_run(tmp_path / "c", "ilad", "ILAD", "can", 0, 0.1, demos="cc" * 32)
    leaderboard.add([tmp_path / "c"], root=board)
    assert [(e["category"], e["seed"]) for e in read_json(target)["runs"]] == [("bottle", 1), ("bottle", 2), ("can", 0)]


def test_new_runs_of_one_category_on_two_demo_datasets_are_refused(board: Path, tmp_path: Path) -> None:
    _write_run(tmp_path / "m" / "x", "ilad", "ILAD", "bottle", 0, 0.2, demos="aa" * 32)
    _write_run(tmp_path / "m" / "y", "ilad", "ILAD", "bottle", 1, 0.3, demos="bb" * 32)
    before = _snapshot(board)
    with pytest.raises(IladBenchError, match="bottle runs for .* were trained on different demos"):
        leaderboard.add([tmp_path / "m"], root=board)
    assert _snapshot(board) == before
    with pytest.raises(IladBenchError, match="profile name .* is empty"):
        leaderboard.add([tmp_path / "m" / "x"], root=board, profile=" ")


def _with_harness(rd: Path, cores: int, overrides: list[str]) -> Path:
    cfg = read_json(rd / "config.json")
    atomic_write_json(rd / "config.json", {**cfg, "profile": {**cfg["profile"], "harness": {"cores_per_job": cores, "eval_trials": 100},
                                                              "overrides": overrides}})
    return rd


def test_how_a_job_ran_does_not_split_a_row_and_legacy_hashes_still_match(board: Path, tmp_path: Path) -> None:
    target = leaderboard.file_for("ilad", "", "quick", board)
    plain = _with_harness(_write_run(tmp_path / "plain", "ilad", "ILAD", "bottle", 0, 0.1), 0, [])
    cores = _with_harness(_write_run(tmp_path / "cores", "ilad", "ILAD", "bottle", 1, 0.2), 1, ["harness.cores_per_job=1"])
    trials = _with_harness(_write_run(tmp_path / "trials", "ilad", "ILAD", "bottle", 2, 0.2), 0, ["harness.eval_trials=100"])
    assert leaderboard.settings_hash(cores) == leaderboard.settings_hash(plain) == leaderboard.settings_hash(trials)
    assert leaderboard.settings_hash(cores, legacy=True) != leaderboard.settings_hash(plain, legacy=True)
    leaderboard.add([tmp_path / "plain"], root=board)
    leaderboard.add([tmp_path / "cores"], root=board)  # one row: the cores a job used change no number
    assert [e["seed"] for e in read_json(target)["runs"]] == [0, 1]
    # an entry stored with the earlier rule's hash still matches a run made with the same settings
    data = read_json(target)
    data["runs"] = [{**e, "settings_hash": leaderboard.settings_hash(plain, legacy=True)} for e in data["runs"][:1]]
    atomic_write_json(target, data)
    _with_harness(_write_run(tmp_path / "again", "ilad", "ILAD", "bottle", 3, 0.3), 0, [])
    leaderboard.add([tmp_path / "again"], root=board)
    assert [e["seed"] for e in read_json(target)["runs"]] == [0, 3]
    # a setting that can change a result still splits the row
    other = _with_harness(_write_run(tmp_path / "other", "ilad", "ILAD", "bottle", 4, 0.3), 0, ["harness.eval_trials=7"])
    cfg = read_json(other / "config.json")
    atomic_write_json(other / "config.json", {**cfg, "profile": {**cfg["profile"], "harness": {"cores_per_job": 0, "eval_trials": 7}}})
    with pytest.raises(IladBenchError, match="other settings"):
        leaderboard.add([tmp_path / "other"], root=board)


def _with_demos(rd: Path, uses_demos: bool | None, lam: float) -> Path:
    cfg = read_json(rd / "config.json")
    cfg = {k: v for k, v in cfg.items() if k != "uses_demos"} | ({} if uses_demos is None else {"uses_demos": uses_demos})
    atomic_write_json(rd / "config.json", {**cfg, "profile": {**cfg["profile"], "demos": {"num": 20, "lam": lam}}})
    return rd


def test_rows_of_methods_without_demos_ignore_the_demo_settings_and_keep_earlier_rows(board: Path, tmp_path: Path) -> None:
    target = leaderboard.file_for("rl", "", "quick", board)
    # RL rows added before session 29 hashed [demos] (no uses_demos in their config.json)
    old = _with_demos(_write_run(tmp_path / "old", "rl", "RL", "bottle", 1, 0.1), None, 5.0)
    leaderboard.add([tmp_path / "old"], root=board, replace=True)
    assert [e["seed"] for e in read_json(target)["runs"]] == [1]
    # today's RL runs leave [demos] out of their settings hash: one with other demo settings
    # hashes alike; the one whose demo settings are the old row's also matches it by the old rule
    same = _with_demos(_write_run(tmp_path / "same", "rl", "RL", "bottle", 2, 0.2), False, 5.0)
    lam = _with_demos(_write_run(tmp_path / "lam", "rl", "RL", "bottle", 3, 0.3), False, 100.0)
    assert leaderboard.settings_hash(same) == leaderboard.settings_hash(lam) != leaderboard.settings_hash(old)
    before = _snapshot(board)
    with pytest.raises(IladBenchError, match="holds 1 run.* other settings"):  # the old row cannot prove RL's settings
        leaderboard.add([tmp_path / "lam"], root=board)
    assert _snapshot(board) == before
    leaderboard.add([tmp_path / "same"], root=board)
    leaderboard.add([tmp_path / "lam"], root=board, replace=True)  # drops only the old-rule row
    assert [e["seed"] for e in read_json(target)["runs"]] == [2, 3]
    # a method that learns from demos is split by them, as before
    dapg = leaderboard.file_for("dapg_pc", "", "quick", board)
    _with_demos(_write_run(tmp_path / "d10", "dapg_pc", "DAPG+PC", "bottle", 1, 0.1), True, 5.0)
    d100 = _with_demos(_write_run(tmp_path / "d100", "dapg_pc", "DAPG+PC", "bottle", 2, 0.1), True, 100.0)
    leaderboard.add([tmp_path / "d10"], root=board, replace=True)
    assert leaderboard.settings_hash(d100) != leaderboard.settings_hash(tmp_path / "d10" / "dapg_pc" / "bottle" / "seed1")
    with pytest.raises(IladBenchError, match="other settings"):
        leaderboard.add([tmp_path / "d100"], root=board)
    assert [e["seed"] for e in read_json(dapg)["runs"]] == [1]


def test_torch_threads_split_a_row_except_at_the_one_every_earlier_run_had(tmp_path: Path) -> None:
    from ilad_bench.profiles import changes_results, profile_label

    def threads(name: str, n: int | None) -> Path:
        rd = _write_run(tmp_path / name, "ilad", "ILAD", "bottle", 0, 0.1)
        cfg = read_json(rd / "config.json")
        harness = {"cores_per_job": 0, "eval_trials": 100, **({} if n is None else {"torch_threads": n})}
        atomic_write_json(rd / "config.json", {**cfg, "profile": {**cfg["profile"], "harness": harness}})
        return rd

    # another thread count gives other results (the contact dynamics amplify the last bits), so
    # it is hashed and labelled; at 1, what every earlier run used, the hashes stay as they were
    before, one, two = threads("before", None), threads("one", 1), threads("two", 2)
    assert leaderboard.settings_hash(one) == leaderboard.settings_hash(before) != leaderboard.settings_hash(two)
    assert changes_results("harness.torch_threads=2")
    assert profile_label("cpu", ["harness.torch_threads=2", "harness.cores_per_job=1"]) == "cpu + harness.torch_threads=2"


def test_note_sets_and_clears_a_profiles_note_and_refuses_unknown_names(board: Path) -> None:
    rl, dapg = leaderboard.file_for("rl", "", "quick", board), leaderboard.file_for("dapg_pc", "", "quick", board)
    written = leaderboard.set_note("quick", "Sweep at  abc123,\n one seed.", root=board)
    assert sorted(written) == sorted([rl, dapg])
    assert read_json(rl)["notes"] == read_json(dapg)["notes"] == "Sweep at abc123, one seed."
    readme = (board / "README.md").read_text()
    assert readme.count("Note: Sweep at abc123, one seed.") == 1  # one note per profile, not per file
    # one method's note only: the README shows both notes; an unchanged file is not rewritten
    assert leaderboard.set_note("quick", "RL paused 30 min.", methods=["rl"], root=board) == [rl]
    assert leaderboard.set_note("quick", "RL paused 30 min.", methods=["rl"], root=board) == []
    readme = (board / "README.md").read_text()
    assert "Note: RL paused 30 min." in readme and "Note: Sweep at abc123, one seed." in readme
    before = _snapshot(board)
    with pytest.raises(IladBenchError) as err:
        leaderboard.set_note("qiuck", "x", root=board)
    assert "no results file has profile 'qiuck'" in _one_line(err) and "'quick'" in str(err.value)
    with pytest.raises(IladBenchError) as err:
        leaderboard.set_note("quick", "x", methods=["ilad"], root=board)
    assert "no results of method(s) ilad" in _one_line(err) and "dapg_pc, rl" in str(err.value)
    assert _snapshot(board) == before
    # an empty text clears the note
    leaderboard.set_note("quick", "", root=board)
    assert "notes" not in read_json(rl) and "notes" not in read_json(dapg)
    assert "Note:" not in (board / "README.md").read_text()


def test_rename_files_a_profiles_rows_under_a_new_name_and_refuses_merges(board: Path, tmp_path: Path) -> None:
    rl, dapg = leaderboard.file_for("rl", "", "quick", board), leaderboard.file_for("dapg_pc", "", "quick", board)
    runs = {p.name: read_json(p)["runs"] for p in (rl, dapg)}
    before = _snapshot(board)
    with pytest.raises(IladBenchError) as err:  # an unknown profile names the known ones
        leaderboard.rename_profile("qiuck", "quick-old", root=board)
    assert "no results file has profile 'qiuck'" in _one_line(err) and "'quick'" in str(err.value)
    with pytest.raises(IladBenchError) as err:
        leaderboard.rename_profile("quick", " ", root=board)
    assert "new profile name" in _one_line(err)
    # a name that already has an RL row: the two rows would merge, so nothing moves
    _write_run(tmp_path / "other", "rl", "RL", "bottle", 3, 0.5)
    leaderboard.add([tmp_path / "other"], root=board, profile="quick-old")
    taken = _snapshot(board)
    with pytest.raises(IladBenchError) as err:
        leaderboard.rename_profile("quick", "quick-old", root=board)
    assert "rl.quick-old.json exists" in _one_line(err) and "must not merge" in str(err.value)
    assert _snapshot(board) == taken != before
    # a free name: both files move with their runs, the bare name is gone from files and README
    written = leaderboard.rename_profile("quick", "quick-s27", root=board)
    moved = [leaderboard.file_for(m, "", "quick-s27", board) for m in ("rl", "dapg_pc")]
    assert sorted(written) == sorted(moved) and not rl.exists() and not dapg.exists()
    for old, new in zip((rl, dapg), moved):
        data = read_json(new)
        assert data["profile"] == "quick-s27" and data["runs"] == runs[old.name]
    readme = (board / "README.md").read_text()
    assert "Profile `quick-s27`" in readme and "Profile `quick`" not in readme and "Profile `quick-old`" in readme
    assert {d["profile"] for _, d in leaderboard.load_all(board)} == {"quick-s27", "quick-old"}


def test_rename_of_some_methods_and_into_a_builtin_profile_only_with_its_settings(board: Path) -> None:
    rl, dapg = leaderboard.file_for("rl", "", "quick", board), leaderboard.file_for("dapg_pc", "", "quick", board)
    before = _snapshot(board)
    with pytest.raises(IladBenchError, match="has no results of method.* ilad; its methods are: dapg_pc, rl"):
        leaderboard.rename_profile("quick", "quick-x", root=board, methods=["ilad"])
    # the rows were not made with built-in profile cpu's settings: refused, nothing written
    with pytest.raises(IladBenchError, match="other settings than built-in profile 'cpu'"):
        leaderboard.rename_profile("quick", "cpu", root=board, methods=["rl"])
    assert _snapshot(board) == before
    # only RL moves; with cpu's settings hash (today's rule or an earlier one) it may take the name
    data = read_json(rl)
    expected = leaderboard.profile_settings_hashes("rl", "cpu")
    atomic_write_json(rl, {**data, "runs": [{**e, "settings_hash": expected[1]} for e in data["runs"]]})
    assert leaderboard.rename_profile("quick", "cpu", root=board, methods=["rl"]) == [leaderboard.file_for("rl", "", "cpu", board)]
    assert not rl.exists() and dapg.exists()
    assert {(d["method"], d["profile"]) for _, d in leaderboard.load_all(board)} == {("rl", "cpu"), ("dapg_pc", "quick")}


def test_check_warns_of_a_label_of_profile_and_overrides_that_no_longer_resolves_to_its_runs(board: Path, tmp_path: Path) -> None:
    label = "quick + method.rl.iterations=5"
    _write_run(tmp_path / "x", "rl", "RL", "bottle", 1, 0.2)
    leaderboard.add([tmp_path / "x"], root=board, profile=label)
    problems, warnings = leaderboard.stale_profile_rows(leaderboard.load_all(board))
    stale = [w for w in warnings if label in w]
    assert len(stale) == 1 and "1 of its 1 runs" in stale[0] and "profile 'quick' changed" in stale[0]
    # a run with what the label resolves to today is not warned of
    path = leaderboard.file_for("rl", "", label, board)
    data = read_json(path)
    today = leaderboard.profile_settings_hashes("rl", "quick", ["method.rl.iterations=5"])
    assert today != leaderboard.profile_settings_hashes("rl", "quick")
    atomic_write_json(path, {**data, "runs": [{**e, "settings_hash": today[0]} for e in data["runs"]]})
    assert not [w for w in leaderboard.stale_profile_rows(leaderboard.load_all(board))[1] if label in w]


def test_readme_lists_the_profiles_with_links_to_their_sections(board: Path, tmp_path: Path) -> None:
    assert leaderboard.heading_anchor("Profile `cpu (demos 0bffb083)`") == "profile-cpu-demos-0bffb083"
    assert leaderboard.heading_anchor("Profile `quick + method.rl.kl_target=0.05`") == "profile-quick--methodrlkl_target005"
    _write_run(tmp_path / "x", "rl", "RL", "bottle", 1, 0.2)
    leaderboard.add([tmp_path / "x"], root=board, profile="quick (demos 0b)")
    readme = (board / "README.md").read_text()
    assert "- [`quick`](#profile-quick): DAPG+PC: 1 run; RL: 1 run" in readme
    assert "- [`quick (demos 0b)`](#profile-quick-demos-0b): RL: 1 run" in readme
    assert readme.index("- [`quick`]") < readme.index("## Profile `quick`")


def test_committed_rows_under_builtin_profile_names_match_the_profiles() -> None:
    """Every committed row filed as `quick`, `cpu`, ... was made with what that profile resolves
    to today: a profile edited without relabelling its old rows fails here (and in `check`)."""
    files = leaderboard.load_all()
    checked = [p for p, d in files if d["profile"] in ("quick", "cpu")]
    assert len(checked) >= 4
    problems, warnings = leaderboard.stale_profile_rows(files)
    assert problems == [] and warnings == []


def test_a_row_whose_profile_changed_since_is_named(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from ilad_bench import profiles

    src = leaderboard.file_for("rl", "", "quick")
    data = read_json(src)
    relabelled = {**data, "profile": "quick-old"}
    files = [(tmp_path / src.name, data), (tmp_path / "rl.quick-old.json", relabelled)]
    assert leaderboard.stale_profile_rows(files) == ([], [])
    original = profiles.load_profile

    def edited(name: str, overrides=()):  # quick as if someone had changed its RL iterations
        prof = original(name, overrides)
        if name == "quick":
            prof["method"].setdefault("rl", {})["iterations"] = 7
        return prof

    monkeypatch.setattr(profiles, "load_profile", edited)
    problems, warnings = leaderboard.stale_profile_rows(files)
    assert warnings == [] and len(problems) == len(data["runs"])  # every run of the quick row, none of quick-old
    assert all(src.name in p and "profile 'quick'" in p and "changed" in p for p in problems)
    assert [f"seed {e['seed']} run" in p for e, p in zip(data["runs"], problems)] == [True] * len(problems)
    # a method this machine does not have cannot be checked: a warning, not a problem
    monkeypatch.setattr(profiles, "load_profile", original)
    problems, warnings = leaderboard.stale_profile_rows([(tmp_path / "x.quick.json", {**data, "method": "no_such_method"})])
    assert problems == [] and len(warnings) == 1 and "not checked" in warnings[0]


def test_an_entry_keeps_its_runs_attempts_and_the_readme_names_every_revision(tmp_path: Path) -> None:
    board = tmp_path / "board"
    board.mkdir()
    shutil.copy(paths.leaderboard_dir() / "schema.json", board / "schema.json")
    rd = _write_run(tmp_path / "runs", "rl", "RL", "bottle", 0, 0.1)
    prov = read_json(rd / "provenance.json")
    later = {"revision": "1" * 40, "dirty": True}
    prov["attempts"] = [{"from_iteration": 0, "git": prov["git"]}, {"from_iteration": 75, "git": later}]
    prov["git"] = later
    atomic_write_json(rd / "provenance.json", prov)
    leaderboard.add([tmp_path / "runs"], root=board)
    entry = read_json(leaderboard.file_for("rl", "", "quick", board))["runs"][0]
    assert [a["from_iteration"] for a in entry["provenance"]["attempts"]] == [0, 75]
    assert "| " + "0" * 10 + ", " + "1" * 10 + "+dirty |" in (board / "README.md").read_text()


def _cpu_files(board: Path) -> list[tuple[Path, dict]]:
    """The results files of `board` filed under profile cpu (the fixture's hand-made quick rows
    match no profile)."""
    return [(p, d) for p, d in leaderboard.load_all(board) if d["profile"] == "cpu"]


def _write_ablation_run(root: Path, overrides: list[str], seed: int = 0) -> Path:
    """A finished ILAD run folder of built-in profile cpu with `overrides`, its config.json built
    as `run` builds it (`job.run_config`) and its eval_test.json naming the overrides its row
    label shows (`job.overrides_in_label`), as the harness writes them."""
    from ilad_bench.harness.job import Job, overrides_in_label, resolve_method, run_config, scoped_profile
    from ilad_bench.profiles import load_profile

    spec = resolve_method("ilad")
    job = Job(method="ilad", category="can", seed=seed, profile=scoped_profile(spec, load_profile("cpu", overrides)), out=str(root))
    config = run_config(job, job.resolve())
    rd = _write_run(root, "ilad", config["label"], "can", seed, 0.5, demos="d" * 64)
    atomic_write_json(rd / "config.json", config)
    res = read_json(rd / "eval_test.json")
    atomic_write_json(rd / "eval_test.json", {**res, "variant": config["variant"], "profile": "cpu", "overrides": overrides,
                                              "overrides_in_label": overrides_in_label(spec, job.profile, config["variant"])})
    return rd


def test_a_row_of_a_builtin_profile_with_an_override_its_label_shows_is_checked_with_it(board: Path, tmp_path: Path) -> None:
    """`--set method.ilad.lambda0_prime=0` at cpu is the row "ILAD (T=50, lambda0'=0, 20 demos)"
    of profile cpu: `check` and `rename` resolve cpu with that override (session 33's ablation
    failed `check`, which resolved cpu without it)."""
    ablation = ["method.ilad.lambda0_prime=0"]
    _write_ablation_run(tmp_path / "abl", [*ablation, "harness.cores_per_job=1"])
    (path,), _ = leaderboard.add([tmp_path / "abl"], root=board)
    data = read_json(path)
    assert data["profile"] == "cpu" and "lambda0'=0" in data["label"]
    assert data["settings"]["label_overrides"] == ablation  # cores_per_job changes no result: not part of it
    assert leaderboard.stale_profile_rows(_cpu_files(board)) == ([], [])
    # the same file without the field (as added before it existed) is what check refused
    legacy = {**data, "settings": {k: v for k, v in data["settings"].items() if k != "label_overrides"}}
    problems, _ = leaderboard.stale_profile_rows([(path, legacy)])
    assert len(problems) == 1 and "profile 'cpu' resolves to today" in problems[0]
    # a run whose settings are not cpu's with the override is named with it
    off = {**data, "runs": [{**data["runs"][0], "settings_hash": "0" * 64}]}
    problems, _ = leaderboard.stale_profile_rows([(path, off)])
    assert len(problems) == 1 and "profile 'cpu' with method.ilad.lambda0_prime=0 (its label's overrides)" in problems[0]
    # a plain ILAD run of cpu has no label overrides: the field is left out
    _write_ablation_run(tmp_path / "plain", [])
    (plain,), _ = leaderboard.add([tmp_path / "plain"], root=board)
    assert plain != path and "label_overrides" not in read_json(plain)["settings"]
    # renamed away and back, the row keeps its override and may take the built-in name again
    moved = leaderboard.rename_profile("cpu", "cpu-x", root=board, methods=["ilad"])
    assert len(moved) == 2 and sorted(read_json(p)["settings"].get("label_overrides", []) for p in moved) == [[], ablation]
    back = leaderboard.rename_profile("cpu-x", "cpu", root=board, methods=["ilad"])
    assert sorted(back) == sorted([path, plain])
    assert leaderboard.stale_profile_rows(_cpu_files(board)) == ([], [])
