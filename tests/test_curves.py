"""Learning-curve statistics and the run folders they are read from (harness/curves.py)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ilad_bench.errors import IladBenchError
from ilad_bench.harness import curves


def test_summarize_mean_std_and_per_category_normalization() -> None:
    a = [pd.Series([0.0, 10.0], index=[0, 5]), pd.Series([2.0, 14.0], index=[0, 5])]  # means 1, 12; stds 1, 2
    b = [pd.Series([4.0, 4.0], index=[0, 5])]
    other = [pd.Series([100.0, 300.0], index=[0, 5])]  # another category: its own range
    s = curves.summarize({("A", "bottle"): a, ("B", "bottle"): b, ("A", "can"): other})
    np.testing.assert_allclose(s[("A", "bottle")]["mean"], [1.0, 12.0])
    np.testing.assert_allclose(s[("A", "bottle")]["std"], [1.0, 2.0])
    np.testing.assert_allclose(s[("A", "bottle")]["norm_mean"], [0.0, 1.0])  # (m - 1) / 11
    np.testing.assert_allclose(s[("A", "bottle")]["norm_std"], [1 / 11, 2 / 11])
    np.testing.assert_allclose(s[("B", "bottle")]["norm_mean"], [3 / 11, 3 / 11])
    np.testing.assert_allclose(s[("A", "can")]["norm_mean"], [0.0, 1.0])
    assert list(s[("A", "bottle")]["n"]) == [2, 2]
    raw = curves.summarize({("A", "bottle"): a, ("B", "bottle"): b}, normalize=False)
    np.testing.assert_allclose(raw[("A", "bottle")]["norm_mean"], [1.0, 12.0])
    np.testing.assert_allclose(raw[("B", "bottle")]["norm_std"], [0.0, 0.0])


def _run(root: Path, name: str, label: str, success: float | None, metrics: str | None) -> None:
    d = root / name / "bottle" / "seed0"
    d.mkdir(parents=True)
    (d / "config.json").write_text(json.dumps({"label": label, "method": name, "category": "bottle"}))
    if success is not None:
        (d / "eval_test.json").write_text(json.dumps({"method": name, "label": label, "category": "bottle", "seed": 0,
                                                      "success_at_end": success, "success_once": success}))
    if metrics is not None:
        (d / "metrics.csv").write_text(metrics)


def test_load_curves_reads_curves_test_success_and_reference_lines(tmp_path: Path) -> None:
    _run(tmp_path, "m", "Method", 0.36, "iteration,train/success_rate,eval_train/success_at_end,eval_train/return\n"
         "0,0.0,0.1,5\n1,0.2,,7\n2,0.4,0.3,9\n")
    _run(tmp_path, "unfinished", "Unfinished", None, "iteration,train/success_rate\n0,0.5\n")
    _run(tmp_path, "scripted", "Oracle", 0.72, None)
    _run(tmp_path, "empty", "Empty", None, None)  # started, nothing written: neither curve nor line
    (tmp_path / "bad" / "bottle" / "seed0").mkdir(parents=True)
    (tmp_path / "bad" / "bottle" / "seed0" / "config.json").write_text("{not json")
    _run(tmp_path, "broken", "Broken", None, "iteration,eval_train/success_at_end\n0,0.2\n")
    (tmp_path / "broken" / "bottle" / "seed0" / "eval_test.json").write_text('{"success_at_end": 2.0}')

    data = curves.load_curves(tmp_path, "success")
    (series,) = data.curves[("Method", "bottle")]
    assert series.to_dict() == {0: 0.1, 2: 0.3}  # the evaluation column is preferred; gaps dropped
    (fallback,) = data.curves[("Unfinished", "bottle")]  # no evaluation yet: the training figure
    assert fallback.to_dict() == {0: 0.5}
    assert data.test == {("Method", "bottle"): [0.36]}
    assert data.references == {("Oracle", "bottle"): [0.72]}
    # a malformed result is reported and left out; its run's curve is still drawn
    assert data.curves[("Broken", "bottle")][0].to_dict() == {0: 0.2}
    assert len(data.skipped) == 2
    assert any(s.startswith("skipping run folder") and "/bad/" in s for s in data.skipped)
    assert any("test result" in s and "broken" in s and "malformed" in s for s in data.skipped)

    ret = curves.load_curves(tmp_path, "return")
    assert ret.curves[("Method", "bottle")][0].to_dict() == {0: 5, 1: 7, 2: 9}
    assert ("Unfinished", "bottle") not in ret.curves and any("unfinished" in s and "no return column" in s for s in ret.skipped)
    out = curves.plot(data, tmp_path / "fig" / "s.png", "success")
    assert out.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(IladBenchError, match="unknown curve metric 'speed': choose one of return, success"):
        curves.load_curves(tmp_path, "speed")


def test_demo_term_diagnostics_are_curves_of_their_columns(tmp_path: Path) -> None:
    import typing

    from ilad_bench.commands.plot import PlotConfig

    # the command offers exactly the metrics curves knows
    assert set(typing.get_args(typing.get_type_hints(PlotConfig)["metric"])) == set(curves.CURVE_METRICS)
    _run(tmp_path, "ilad", "ILAD", 0.2, "iteration,train/demo_weight_mean,train/demo_advantage_negative\n0,0.05,0.96\n1,0.04,0.4\n")
    _run(tmp_path, "rl", "RL", 0.0, "iteration,train/return\n0,1.0\n")
    neg = curves.load_curves(tmp_path, "demo-advantage-negative")
    assert neg.curves[("ILAD", "bottle")][0].to_dict() == {0: 0.96, 1: 0.4}
    assert ("RL", "bottle") not in neg.curves and any("no demo-advantage-negative column" in s for s in neg.skipped)
    s = curves.summarize(neg.curves, curves.curve_metric("demo-advantage-negative").normalize)
    np.testing.assert_allclose(s[("ILAD", "bottle")]["norm_mean"], [0.96, 0.4])  # drawn as it is
    assert curves.load_curves(tmp_path, "demo-weight").curves[("ILAD", "bottle")][0].to_dict() == {0: 0.05, 1: 0.04}


def test_legend_counts_unfinished_runs_and_raw_returns_are_drawn_as_they_are(tmp_path: Path) -> None:
    assert curves.legend_name("ILAD", 3, 3) == "ILAD (n=3)"
    assert curves.legend_name("ILAD", 3, 1) == "ILAD (n=3, 2 unfinished)"
    _run(tmp_path, "m", "Method", 0.36, "iteration,eval_train/return\n0,5\n1,9\n")
    _run(tmp_path, "u", "Unfinished", None, "iteration,eval_train/return\n0,50\n1,90\n")
    data = curves.load_curves(tmp_path, "return")
    import matplotlib.pyplot as plt

    drawn = {}
    real_plot = plt.Axes.plot

    def spy(ax, x, y, *a, **kw):
        drawn[kw["label"]] = list(y)
        return real_plot(ax, x, y, *a, **kw)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(plt.Axes, "plot", spy)
        curves.plot(data, tmp_path / "raw.png", "return", normalize=False)
        assert drawn == {"Method (n=1)": [5.0, 9.0], "Unfinished (n=1, 1 unfinished)": [50.0, 90.0]}
        curves.plot(data, tmp_path / "norm.png", "return")
        assert drawn["Method (n=1)"] == [0.0, pytest.approx(4 / 85)]  # (5 - 5) / (90 - 5), (9 - 5) / 85
    assert (tmp_path / "raw.png").stat().st_size > 0 and (tmp_path / "norm.png").stat().st_size > 0


def test_runs_of_one_label_on_other_settings_are_separate_curves_or_grouped_by_folder(tmp_path: Path) -> None:
    """Curves never average runs made with other settings: a label's runs split by their profile
    and overrides when those differ (a job option such as cores_per_job does not split them);
    `group="folder"` names the curves by the folders of a selection instead."""

    def run(folder: str, seed: int, overrides: list[str], values: str) -> None:
        d = tmp_path / folder / "ilad" / "bottle" / f"seed{seed}"
        d.mkdir(parents=True)
        (d / "config.json").write_text(json.dumps({"label": "ILAD", "method": "ilad", "category": "bottle",
                                                   "profile": {"profile": "cpu", "overrides": overrides}}))
        (d / "metrics.csv").write_text("iteration,eval_train/success_at_end\n" + values)

    run("paper reach", 0, ["harness.cores_per_job=1"], "0,0.0\n1,0.6\n")
    run("paper reach", 1, [], "0,0.2\n1,0.8\n")
    run("s22 reach", 0, ["demos.lam=100"], "0,0.0\n1,0.1\n")
    data = curves.load_curves(tmp_path, "success")
    assert sorted(data.curves) == [("ILAD [cpu + demos.lam=100]", "bottle"), ("ILAD [cpu]", "bottle")]
    assert len(data.curves[("ILAD [cpu]", "bottle")]) == 2  # cores_per_job does not change results
    s = curves.summarize(data.curves, normalize=False)
    np.testing.assert_allclose(s[("ILAD [cpu]", "bottle")]["mean"], [0.1, 0.7])
    np.testing.assert_allclose(s[("ILAD [cpu + demos.lam=100]", "bottle")]["mean"], [0.0, 0.1])
    by_folder = curves.load_curves(tmp_path, "success", group="folder")
    assert sorted(by_folder.curves) == [("paper reach: ILAD", "bottle"), ("s22 reach: ILAD", "bottle")]
    # one setting only: the label as it was
    shutil.rmtree(tmp_path / "s22 reach")
    assert list(curves.load_curves(tmp_path, "success").curves) == [("ILAD", "bottle")]
    with pytest.raises(IladBenchError, match="unknown curve grouping 'seed'"):
        curves.load_curves(tmp_path, "success", group="seed")


def test_a_legend_of_long_names_goes_below_the_panel_and_short_ones_stay_inside() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (short, long) = plt.subplots(1, 2, figsize=(8.4, 3.4))
    for ax, names in ((short, ["RL", "ILAD (T=50, 20 demos)"]),
                      (long, ["paper reach: ILAD (T=50, 20 demos) [cpu + demos.grasp_trials=4]", "s22: ILAD"])):
        for i, name in enumerate(names):
            ax.plot([0, 1], [i, i + 1], label=name)
        curves._legend(ax)
    fig.canvas.draw()
    inside, below = short.get_legend().get_window_extent(), long.get_legend().get_window_extent()
    assert short.get_window_extent().y0 <= inside.y0 and inside.y1 <= short.get_window_extent().y1
    assert below.y1 <= long.get_window_extent().y0  # under the axes: it covers no curve
    plt.close(fig)
