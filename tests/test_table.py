"""Tables and the leaderboard from run folders with known results (the harness's file layout,
written the way the harness writes them)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from ilad_bench import paths
from ilad_bench.harness import leaderboard, results, tables
from ilad_bench.io import atomic_write_json, read_json


def _write(root: Path, method: str, variant: str, label: str, cat: str, seed: int, s_end: float, s_once: float,
           profile: str = "quick", lifted: float | None = None) -> Path:
    rd = root / (method + ("-" + variant.replace(" ", "") if variant else "")) / cat / f"seed{seed}"
    atomic_write_json(rd / "config.json", {"method": method, "label": label, "category": cat, "seed": seed,
                                           "profile": {"profile": profile, "demos": {"num": 20}, "method": {}, "overrides": []}})
    atomic_write_json(rd / "provenance.json", {
        "git": {"revision": "0" * 40, "dirty": False}, "versions": {"torch": "x"}, "plugin": {"method": method},
        "machine": {"host": "testhost", "cpus": 2}, "assets": None, "demos": None})
    atomic_write_json(rd / "eval_test.json", {
        "method": method, "variant": variant, "label": label, "category": cat, "seed": seed, "profile": profile,
        "success_at_end": s_end, "success_once": s_once, "trials": 100, "iteration": 10, "train_wall_s": 60.0,
        "eval_wall_s": 5.0, "config_hash": "a" * 64, **({} if lifted is None else {"lifted_at_end": lifted})})
    return rd


@pytest.fixture()
def runs(tmp_path: Path) -> Path:
    root = tmp_path / "runs"
    for seed, v in enumerate([0.2, 0.4, 0.6]):
        _write(root, "dapg_pc", "", "DAPG+PC", "bottle", seed, v, min(1.0, v + 0.1))
    for seed, v in enumerate([0.9, 1.0]):
        _write(root, "ilad", "", "ILAD", "bottle", seed, v, 1.0)
        _write(root, "ilad", "", "ILAD", "mug", seed, v - 0.5, 1.0)
    _write(root, "ilad", "T=20", "ILAD (T=20)", "bottle", 0, 0.7, 0.8)
    _write(root, "ilad", "w/o JL", "ILAD (w/o JL)", "bottle", 0, 0.5, 0.6)
    _write(root, "ilad", "RRT demos", "ILAD (RRT demos)", "bottle", 0, 0.1, 0.2)
    (root / "rl" / "bottle" / "seed0").mkdir(parents=True)
    atomic_write_json(root / "rl" / "bottle" / "seed0" / "config.json", {"method": "rl"})  # unfinished
    bad = root / "rl" / "mug" / "seed0"
    bad.mkdir(parents=True)
    (bad / "eval_test.json").write_text('{"method": "rl", "success_at_end": 0.')  # half-written
    _write(root, "rl", "", "RL", "can", 0, 1.5, 1.0)  # out of range: corrupt
    return root


def test_collect_skips_unfinished_and_corrupt(runs: Path) -> None:
    found, skipped = results.collect(runs)
    assert len(found) == 3 + 4 + 3
    assert sum(s.startswith("skipping unfinished") for s in skipped) == 1
    assert sum(s.startswith("skipping corrupt") for s in skipped) == 2
    assert any("outside [0, 1]" in s for s in skipped)


def test_main_table_cells_mean_std_n_and_missing(runs: Path) -> None:
    found, _ = results.collect(runs)
    t = tables.build(found, table="main", reps=200)
    assert t.rows == ["DAPG+PC", "ILAD (T=50)", "ILAD (T=20)"]
    c = t.cells[("DAPG+PC", "bottle")]
    assert (round(c.mean, 6), c.n) == (0.4, 3) and c.std == pytest.approx((0.08 / 3) ** 0.5)
    assert c.paper == (0.52, 0.11)
    assert t.cells[("DAPG+PC", "mug")].n == 0  # missing, not zero
    ilad = t.cells[("ILAD (T=50)", "mug")]
    assert ilad.mean == pytest.approx(0.45) and ilad.n == 2
    assert t.cells[("ILAD (T=50)", "average")].n == 0  # not every category: no average
    md = tables.render(t, "markdown", with_paper=True)
    assert "| DAPG+PC | 0.40 ± 0.16 (n=3) / 0.52 ± 0.11 | — / 0.56 ± 0.14 |" in md
    assert "0.00 ± 0.00 (n=0)" not in md
    # rliable aggregates: IQM of DAPG+PC's three bottle scores is their trimmed mean
    est, lo, hi, n = t.aggregates["DAPG+PC"]
    assert n == 3 and lo <= est <= hi
    # P(ILAD > DAPG+PC) on bottle: pairs (0.9|1.0 vs 0.2|0.4|0.6): all 6 greater
    assert t.improvement[("ILAD (T=50)", "DAPG+PC")] == pytest.approx(1.0)
    assert t.improvement[("DAPG+PC", "ILAD (T=50)")] == pytest.approx(0.0)
    csv = tables.render(t, "csv")
    assert "DAPG+PC,bottle,success_at_end,0.4000,0.1633,3,0.52,0.11" in csv
    assert "\\pm" in tables.render(t, "latex")


def test_full_average_and_success_once(tmp_path: Path) -> None:
    for seed in (0, 1):
        for i, cat in enumerate(tables.CATEGORIES):
            _write(tmp_path, "rl", "", "RL", cat, seed, 0.1 * i + 0.1 * seed, 0.5)
    found, _ = results.collect(tmp_path)
    t = tables.build(found, reps=100)
    avg = t.cells[("RL", "average")]
    # per-seed averages: seed0 mean(0, .1, .2, .3, .4) = 0.2, seed1 = 0.3
    assert avg.n == 2 and avg.mean == pytest.approx(0.25) and avg.std == pytest.approx(0.05)
    assert tables.build(found, metric="success_once", reps=100).cells[("RL", "camera")].mean == pytest.approx(0.5)


def test_ablation_demo_quality_and_t_sweep_select_their_rows(runs: Path) -> None:
    found, _ = results.collect(runs)
    ab = tables.build(found, table="ablation", reps=100)
    assert set(ab.rows) == {"DAPG+PC", "ILAD", "ILAD (w/o JL)"}
    assert ab.cells[("ILAD (w/o JL)", "bottle")].paper == (0.65, 0.24)
    dq = tables.build(found, table="demo-quality", reps=100)
    assert dq.columns == ["bottle"] and set(dq.rows) == {"ILAD", "ILAD (RRT demos)", "ILAD (T=20)"}
    assert dq.cells[("ILAD (RRT demos)", "bottle")].paper == (0.13, None)
    ts = tables.build(found, table="t-sweep", reps=100)
    assert ts.rows == ["ILAD (T=20)", "ILAD", "ILAD (w/o JL)"]  # by T, no joint learning last
    assert ts.cells[("ILAD", "bottle")].paper == (0.99, None)


def test_with_paper_lists_rows_we_lack(runs: Path) -> None:
    found, _ = results.collect(runs)
    t = tables.build(found, reps=100, paper_rows=True)
    assert "RL" in t.rows and t.cells[("RL", "bottle")].n == 0
    assert t.rows.index("RL") < t.rows.index("DAPG+PC") < t.rows.index("ILAD (T=20, large)")


def test_leaderboard_add_validate_and_readme(runs: Path, tmp_path: Path) -> None:
    board = tmp_path / "board"
    board.mkdir()
    shutil.copy(paths.leaderboard_dir() / "schema.json", board / "schema.json")
    written, warnings = leaderboard.add([runs], root=board)
    assert len(written) == 5 and warnings
    data = read_json(leaderboard.file_for("dapg_pc", "", "quick", board))
    assert [(e["category"], e["seed"]) for e in data["runs"]] == [("bottle", 0), ("bottle", 1), ("bottle", 2)]
    readme = (board / "README.md").read_text()
    assert "## Profile `quick`" in readme and "| DAPG+PC | 0.40 ± 0.16 (n=3) |" in readme and "testhost" in readme
    # adding again replaces runs of the same category and seed
    leaderboard.add([runs], root=board)
    assert len(read_json(leaderboard.file_for("dapg_pc", "", "quick", board))["runs"]) == 3
    # an invalid file is reported with its path
    data["runs"][0]["success_at_end"] = 2.0
    atomic_write_json(leaderboard.file_for("dapg_pc", "", "quick", board), data)
    with pytest.raises(Exception, match="success_at_end"):
        leaderboard.load_all(board)


def test_lifted_metric_is_missing_for_results_without_it(tmp_path: Path) -> None:
    _write(tmp_path, "rl", "", "RL", "bottle", 0, 0.0, 0.0, lifted=0.25)
    _write(tmp_path, "rl", "", "RL", "bottle", 1, 0.0, 0.0, lifted=0.75)
    _write(tmp_path, "rl", "", "RL", "bottle", 2, 0.0, 0.0)  # an older result: no lifted_at_end
    _write(tmp_path, "dapg_pc", "", "DAPG+PC", "bottle", 0, 0.0, 0.0)
    found, _ = results.collect(tmp_path)
    t = tables.build(found, metric="lifted_at_end", reps=100)
    c = t.cells[("RL", "bottle")]
    assert (c.n, c.mean) == (2, pytest.approx(0.5)) and c.paper is None
    assert t.cells[("DAPG+PC", "bottle")].n == 0  # missing, never zero
    assert tables.build(found, reps=100).cells[("RL", "bottle")].n == 3  # the headline has all three
    with pytest.raises(Exception, match="lifted_at_end"):
        tables.build(found, metric="lifted", reps=100)


def test_leaderboard_refuses_to_mix_settings_in_one_row(tmp_path: Path) -> None:
    board = tmp_path / "board"
    board.mkdir()
    shutil.copy(paths.leaderboard_dir() / "schema.json", board / "schema.json")
    old, new = tmp_path / "old", tmp_path / "new"
    for seed in (0, 1):
        _write(old, "rl", "", "RL", "bottle", seed, 0.1, 0.2)
    rd = _write(new, "rl", "", "RL", "bottle", 0, 0.5, 0.6, lifted=0.75)
    cfg = read_json(rd / "config.json")
    atomic_write_json(rd / "config.json", {**cfg, "profile": {**cfg["profile"], "method": {"rl": {"init_log_std": -1.0}}}})  # a changed profile
    leaderboard.add([old], root=board)
    path = leaderboard.file_for("rl", "", "quick", board)
    with pytest.raises(Exception, match="other settings.*--replace"):
        leaderboard.add([new], root=board)
    assert len(read_json(path)["runs"]) == 2  # untouched
    leaderboard.add([new], root=board, replace=True)
    runs = read_json(path)["runs"]
    assert [(e["seed"], e["success_at_end"]) for e in runs] == [(0, 0.5)]
    assert runs[0]["settings_hash"] == leaderboard.settings_hash(rd)
    readme = (board / "README.md").read_text()
    graded = readme.split("**lifted_at_end**")[1]
    assert "| RL | 0.75 ± 0.00 (n=1) |" in graded and "| RL | 0.50 ± 0.00 (n=1) |" in readme.split("**lifted_at_end**")[0]
