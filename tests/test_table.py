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
           profile: str = "quick", lifted: float | None = None, method_config: dict | None = None,
           demos: dict | None = None) -> Path:
    """A finished run folder with a hand-written config (`_write_job` makes the harness's own)."""
    rd = root / (method + ("-" + variant.replace(" ", "") if variant else "")) / cat / f"seed{seed}"
    atomic_write_json(rd / "config.json", {"method": method, "label": label, "category": cat, "seed": seed,
                                           "profile": {"profile": profile, "demos": demos or {"num": 20}, "method": {}, "overrides": []},
                                           "method_config": method_config or {}})
    atomic_write_json(rd / "provenance.json", {
        "git": {"revision": "0" * 40, "dirty": False}, "versions": {"torch": "x"}, "plugin": {"method": method},
        "machine": {"host": "testhost", "cpus": 2}, "assets": None,
        "demos": None if demos is None else {"path": "demos.h5", "sha256": "0" * 64}})
    atomic_write_json(rd / "eval_test.json", {
        "method": method, "variant": variant, "label": label, "category": cat, "seed": seed, "profile": profile,
        "success_at_end": s_end, "success_once": s_once, "trials": 100, "iteration": 10, "train_wall_s": 60.0,
        "eval_wall_s": 5.0, "config_hash": "a" * 64, **({} if lifted is None else {"lifted_at_end": lifted})})
    return rd


def _write_job(root: Path, method: str, overrides: list[str], cat: str, seed: int, s_end: float, s_once: float = 1.0,
               profile: str = "paper", name_overrides: bool = True) -> Path:
    """A finished run folder made the way the harness makes it: the job of `ilad-bench run --method
    METHOD --profile PROFILE --set OVERRIDES`, its run folder, config.json (`job.run_config`), the
    provenance's demo record when the method uses demos, and a result carrying the job's label.
    `name_overrides=False`: the result names the profile alone (as if the variant had a profile
    file of its own), so rows of several variants share one profile."""
    from ilad_bench.commands import run as run_cmd
    from ilad_bench.harness import job as job_mod

    cfg = run_cmd.tyro.cli(run_cmd.RunConfig, args=["--method", method, "--category", cat, "--seed", str(seed), "--profile", profile,
                                                     "--out", str(root), *(["--set", *overrides] if overrides else [])])
    (job,) = run_cmd.make_jobs(cfg)
    resolved = job.resolve()
    spec, mcfg, variant, rd = resolved
    config = job_mod.run_config(job, resolved)
    atomic_write_json(rd / "config.json", {**config, "config_hash": "b" * 64})
    atomic_write_json(rd / "provenance.json", {
        "git": {"revision": "0" * 40, "dirty": False}, "versions": {"torch": "x"}, "plugin": {"method": spec.name},
        "machine": {"host": "testhost", "cpus": 2}, "assets": None,
        "demos": {"path": "demos.h5", "sha256": "0" * 64} if spec.needs_demos(mcfg) else None})
    atomic_write_json(rd / "eval_test.json", {
        **{k: config[k] for k in ("method", "variant", "label", "category", "seed")}, "profile": profile, "overrides": overrides if name_overrides else [],
        "success_at_end": s_end, "success_once": s_once, "trials": 100, "iteration": 10, "train_wall_s": 60.0,
        "eval_wall_s": 5.0, "config_hash": "b" * 64})
    return rd


@pytest.fixture()
def runs(tmp_path: Path) -> Path:
    root = tmp_path / "runs"
    for seed, v in enumerate([0.2, 0.4, 0.6]):
        _write_job(root, "dapg_pc", [], "bottle", seed, v, min(1.0, v + 0.1), name_overrides=False)
    for seed, v in enumerate([0.9, 1.0]):
        _write_job(root, "ilad", [], "bottle", seed, v)
        _write_job(root, "ilad", [], "mug", seed, v - 0.5)
    _write_job(root, "ilad", ["method.ilad.joint_learning_interval=20"], "bottle", 0, 0.7, 0.8, name_overrides=False)
    _write_job(root, "ilad", ["method.ilad.no_joint_learning=true"], "bottle", 0, 0.5, 0.6, name_overrides=False)
    _write_job(root, "ilad", ["demos.planner=rrt"], "bottle", 0, 0.1, 0.2, name_overrides=False)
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


def test_collect_reads_the_overrides_a_label_shows_and_skips_malformed_ones(tmp_path: Path) -> None:
    """A result's `overrides_in_label` becomes its Result's `label_overrides` (what `leaderboard
    add` files as the row's settings); one that is not a list of strings makes the folder corrupt,
    named in the warning, instead of a label built from a string's characters."""
    rd = _write_job(tmp_path / "runs", "ilad", [], "can", 0, 0.5)
    res = read_json(rd / "eval_test.json")
    atomic_write_json(rd / "eval_test.json", {**res, "overrides_in_label": ["method.ilad.lambda0_prime=0"]})
    (found,), skipped = results.collect(tmp_path / "runs")
    assert found.label_overrides == ("method.ilad.lambda0_prime=0",) and skipped == []
    atomic_write_json(rd / "eval_test.json", {**res, "overrides_in_label": "method.ilad.lambda0_prime=0"})
    found, (warning,) = results.collect(tmp_path / "runs")
    assert found == [] and "skipping corrupt" in warning and "'overrides_in_label' is not a list of strings" in warning
    atomic_write_json(rd / "eval_test.json", {**res, "overrides": [1]})
    assert results.collect(tmp_path / "runs")[0] == []


def test_main_table_cells_mean_std_n_and_missing(runs: Path) -> None:
    found, _ = results.collect(runs)
    t = tables.build(found, table="main", reps=200)
    assert t.rows == ["DAPG+PC", "ILAD (T=50)", "ILAD (T=20)"]
    assert t.cells[("ILAD (T=50)", "bottle")].paper == (0.96, 0.03)  # found by its settings
    assert t.cells[("ILAD (T=20)", "bottle")].paper is None  # the paper has T=20 only with 1000 demos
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
    est, lo, hi, n, total = t.aggregates["DAPG+PC"]
    assert n == total == 3 and lo <= est <= hi
    # P(ILAD > DAPG+PC) on bottle: pairs (0.9|1.0 vs 0.2|0.4|0.6): all 6 greater
    assert t.improvement[("ILAD (T=50)", "DAPG+PC")] == pytest.approx(1.0)
    assert t.improvement[("DAPG+PC", "ILAD (T=50)")] == pytest.approx(0.0)
    csv = tables.render(t, "csv")
    assert "DAPG+PC,bottle,success_at_end,0.4000,0.1633,3,0.52,0.11" in csv
    assert "\\pm" in tables.render(t, "latex")


def test_aggregate_with_unequal_seeds_says_which_scores(tmp_path: Path) -> None:
    """Three bottle seeds and one can seed: the stratified bootstrap takes the first seed of
    each category (2 of the row's 4 scores), and the table says so rather than "all scores"."""
    for seed, v in enumerate([0.2, 0.4, 0.6]):
        _write(tmp_path, "rl", "", "RL", "bottle", seed, v, v)
    _write(tmp_path, "rl", "", "RL", "can", 0, 0.8, 0.8)
    found, _ = results.collect(tmp_path)
    t = tables.build(found, reps=100)
    est, lo, hi, used, total = t.aggregates["RL"]
    assert (used, total) == (2, 4) and est == pytest.approx(0.5)  # IQM of (0.2, 0.8): their mean
    md = tables.render(t, "markdown")
    assert "- RL: 0.50 [" in md and "(2 of 4 scores)" in md and "unequal seed counts" in md and "improvement below uses the same" in md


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
    assert set(ab.rows) == {"DAPG+PC", "ILAD (T=50)", "ILAD (w/o JL)"}
    assert ab.cells[("ILAD (w/o JL)", "bottle")].paper == (0.65, 0.24)
    dq = tables.build(found, table="demo-quality", reps=100)
    assert dq.columns == ["bottle"] and set(dq.rows) == {"ILAD (T=50)", "ILAD (T=50, RRT demos)", "ILAD (T=20)"}
    assert dq.cells[("ILAD (T=50, RRT demos)", "bottle")].paper == (0.13, None)
    ts = tables.build(found, table="t-sweep", reps=100)
    assert ts.rows == ["ILAD (T=20)", "ILAD (T=50)", "ILAD (w/o JL)"]  # by T, no joint learning last
    assert ts.cells[("ILAD (T=50)", "bottle")].paper == (0.99, None)


def test_with_paper_lists_rows_we_lack(runs: Path) -> None:
    found, _ = results.collect(runs)
    t = tables.build(found, reps=100, paper_rows=True)
    assert "RL" in t.rows and t.cells[("RL", "bottle")].n == 0
    assert t.rows.index("RL") < t.rows.index("DAPG+PC") < t.rows.index("ILAD (T=20, large)")


def test_rows_follow_table_1_by_method_with_the_oracle_last(tmp_path: Path) -> None:
    # the suite's own labels name settings ("RL+PC (T=50)", "DAPG+PC (20 demos)"), not the paper's
    # row names: the order comes from each run's method and the paper row its settings match
    for i, method in enumerate(("scripted", "ilad", "dapg_pc", "rl_pc", "rl")):
        _write_job(tmp_path, method, [], "bottle", 0, 0.1 * i)
    _write_job(tmp_path, "ilad", ["method.ilad.joint_learning_interval=20"], "bottle", 0, 0.5, name_overrides=False)
    found, _ = results.collect(tmp_path)
    t = tables.build(found, reps=50)
    by_method = {r.label: r.method for r in found}
    assert [by_method[row] for row in t.rows] == ["rl", "rl_pc", "dapg_pc", "ilad", "ilad", "scripted"]
    assert t.rows.index("ILAD (T=50)") < t.rows.index("ILAD (T=20)")  # the paper's row before the other T
    # with the paper's rows we lack (--with-paper): each beside the rows of its method
    tp = tables.build(found, reps=50, paper_rows=True)
    assert tp.rows.index("DAPG+PC (large)") < tp.rows.index("ILAD (T=50)") < tp.rows.index("ILAD (T=50, large)") < tp.rows.index(t.rows[-1])


def test_leaderboard_add_validate_and_readme(runs: Path, tmp_path: Path) -> None:
    board = tmp_path / "board"
    board.mkdir()
    shutil.copy(paths.leaderboard_dir() / "schema.json", board / "schema.json")
    written, warnings = leaderboard.add([runs], root=board)
    assert len(written) == 5 and warnings
    data = read_json(leaderboard.file_for("dapg_pc", "", "paper", board))
    assert data["settings"]["method_config"]["num_demos"] == 100 and data["settings"]["demos"]["planner"] == "cem"
    assert [(e["category"], e["seed"]) for e in data["runs"]] == [("bottle", 0), ("bottle", 1), ("bottle", 2)]
    readme = (board / "README.md").read_text()
    assert "## Profile `paper`" in readme and "| DAPG+PC | 0.40 ± 0.16 (n=3) |" in readme and "testhost" in readme
    assert "| ILAD (T=50, RRT demos) | 0.10" not in readme  # the main table selects by the stored settings
    # Tab. 2's rows are not in the main table; the README shows them in the profile's ablation block
    main, ablation = readme.split("Ablations of ILAD")
    assert "| ILAD (w/o JL) | 0.50" not in main and "| ILAD (w/o JL) | 0.50" in ablation.split("| Method | Runs")[0]
    # adding again replaces runs of the same category and seed
    leaderboard.add([runs], root=board)
    assert len(read_json(leaderboard.file_for("dapg_pc", "", "paper", board))["runs"]) == 3
    # an invalid file is reported with its path
    data["runs"][0]["success_at_end"] = 2.0
    atomic_write_json(leaderboard.file_for("dapg_pc", "", "paper", board), data)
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


#: Every built-in method and variant of Tab. 1-3 and the T sweep: (method, --set overrides of the
#: paper profile, the row label the method and harness give it, {table: the paper's bottle value
#: beside it, None when the table shows the row without one}); a table not named must not show it.
VARIANTS = [
    ("rl", [], "RL", {"main": (0.00, 0.00)}),
    ("rl_pc", [], "RL+PC (T=50)", {"main": (0.00, 0.00)}),
    ("dapg_pc", [], "DAPG+PC", {"main": (0.52, 0.11), "ablation": (0.58, 0.17)}),
    ("dapg_pc", ["demos.num=1000"], "DAPG+PC (large)", {"main": (0.33, 0.41)}),
    ("dapg_pc", ["demos.planner=rrt"], "DAPG+PC (RRT demos)", {"demo-quality": None}),
    ("ilad", [], "ILAD (T=50)", {"main": (0.96, 0.03), "ablation": (0.95, 0.03), "demo-quality": (0.65, 0.24), "t-sweep": (0.99, None)}),
    ("ilad", ["demos.num=1000"], "ILAD (T=50, large)", {"main": (0.99, 0.01)}),
    ("ilad", ["method.ilad.joint_learning_interval=20", "demos.num=1000"], "ILAD (T=20, large)", {"main": (0.83, 0.03)}),
    ("ilad", ["method.ilad.joint_learning_interval=110"], "ILAD (T=110)", {"main": None, "demo-quality": None, "t-sweep": (0.95, None)}),
    ("ilad", ["method.ilad.no_joint_learning=true"], "ILAD (w/o JL)", {"ablation": (0.65, 0.24), "t-sweep": (0.65, None)}),
    ("ilad", ["method.ilad.no_joint_learning=true", "method.ilad.lambda0_prime=0"], "ILAD (w/o JL, lambda0'=0)", {"ablation": (0.61, 0.31)}),
    ("ilad", ["demos.planner=rrt"], "ILAD (T=50, RRT demos)", {"demo-quality": (0.13, None)}),
    ("ilad", ["demos.grasp_pose=false"], "ILAD (T=50, w/o grasp poses)", {"demo-quality": (0.01, 0.01)}),
    ("ilad", ["demos.delta=0.1"], "ILAD (T=50, delta=0.1)", {"demo-quality": (0.40, 0.35)}),
    ("scripted", [], "Scripted oracle (ceiling)", {"main": None}),
]


def test_every_variant_reaches_its_rows_through_the_real_label_path(tmp_path: Path) -> None:
    """method -> job -> run folder -> result -> table row, for each variant of the paper's tables;
    the rows are chosen by the stored settings, and the paper's value found by them."""
    root = tmp_path / "runs"
    for i, (method, overrides, _, _) in enumerate(VARIANTS):
        # one profile for every row (the overrides would name the profile otherwise): a folder each
        _write_job(root / str(i), method, overrides, "bottle", 0, 0.5)
    found = []
    for i, (_, _, label, _) in enumerate(VARIANTS):
        (r,), skipped = results.collect(root / str(i))
        assert not skipped and r.label == label
        found.append(r)
    for table in tables.TABLES:
        for r, (method, overrides, label, where) in zip(found, VARIANTS):
            t = tables.build([r], table=table, reps=50)
            row = next((row for row in t.rows if row.startswith(label)), None)
            assert (row is not None) == (table in where), (table, label, t.rows)
            if row is not None:
                assert t.cells[(row, "bottle")].paper == where[table], (table, label)
    # one leaderboard row per variant keeps its settings, so the README's table selects the same rows
    board = tmp_path / "board"
    board.mkdir()
    shutil.copy(paths.leaderboard_dir() / "schema.json", board / "schema.json")
    written, _ = leaderboard.add([root / str(i) for i in range(len(VARIANTS))], root=board)
    from_board = [r for p in written for r in leaderboard.results_of(p, read_json(p))]
    assert {r.label for r in from_board} == {label for _, _, label, _ in VARIANTS}
    for table in tables.TABLES:
        ours, _, _ = tables.select(found, table)
        theirs, _, _ = tables.select(from_board, table)
        assert sorted(r.label for r in ours) == sorted(r.label for r in theirs), table


def test_an_ablation_set_by_override_is_a_row_of_its_profile_not_a_profile_of_its_own() -> None:
    """`--set method.ilad.lambda0_prime=0` on the cpu profile: the row label says "lambda0'=0", so
    the result's profile label stays `cpu` and the row sits in that profile's ablation table."""
    from ilad_bench.harness import job as job_mod
    from ilad_bench.profiles import load_profile, profile_label

    spec = job_mod.resolve_method("ilad")

    def shown(overrides: list[str]) -> tuple[str, list[str]]:
        prof = load_profile("cpu", overrides)
        variant = job_mod.variant_label(spec, job_mod.build_config(spec, prof), prof)
        return variant, job_mod.overrides_in_label(spec, prof, variant)

    assert shown(["method.ilad.lambda0_prime=0"]) == ("T=50, lambda0'=0, 20 demos", ["method.ilad.lambda0_prime=0"])
    # a setting the label does not show stays in the profile label; so does a non-zero lambda0'
    assert shown(["method.ilad.kl_target=0.05", "method.ilad.lambda0_prime=0.5"]) == ("T=50, 20 demos", [])
    variant, in_label = shown(["demos.num=1000", "method.ilad.joint_learning_interval=20", "method.ilad.kl_target=0.05"])
    assert variant == "T=20, large" and in_label == ["demos.num=1000", "method.ilad.joint_learning_interval=20"]
    assert profile_label("cpu", ["demos.num=1000", "method.ilad.joint_learning_interval=20", "method.ilad.kl_target=0.05",
                                 "harness.cores_per_job=1"], in_label) == "cpu + method.ilad.kl_target=0.05"
    assert profile_label("cpu", ["method.ilad.lambda0_prime=0"], ["method.ilad.lambda0_prime=0"]) == "cpu"


def test_collect_follows_symlinked_run_folders_once(runs: Path, tmp_path: Path) -> None:
    # a folder of links selects runs (here: the DAPG+PC bottle runs); a loop of links ends
    pick = tmp_path / "pick"
    (pick / "dapg_pc").mkdir(parents=True)
    (pick / "dapg_pc" / "bottle").symlink_to(runs / "dapg_pc" / "bottle", target_is_directory=True)
    (pick / "loop").symlink_to(pick, target_is_directory=True)
    (pick / "again").symlink_to(runs / "dapg_pc", target_is_directory=True)  # the same runs, a second way in
    found, skipped = results.collect(pick)
    assert sorted(r.seed for r in found) == [0, 1, 2] and {r.method for r in found} == {"dapg_pc"}
    assert sorted(r.success_at_end for r in found) == [0.2, 0.4, 0.6] and skipped == []
