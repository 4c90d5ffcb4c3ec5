"""Learning curves (paper Fig. 5): return (or success) on training objects against update
iterations, mean and spread over seeds per method, one panel per category. Returns are
normalized to [0, 1] per category so categories compare; success rates already share that range
and are drawn as they are, with each method's final success on unseen test objects and the
ceiling of untrained reference methods (the scripted oracle) beside the curves."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from ilad_bench.assets.categories import CATEGORIES
from ilad_bench.errors import IladBenchError
from ilad_bench.harness.common import RESULT_FILE
from ilad_bench.harness.results import load_result, run_dirs
from ilad_bench.io import read_json


@dataclasses.dataclass(frozen=True)
class CurveMetric:
    """What a curve shows."""

    columns: tuple[str, ...]
    """metrics.csv columns in order of preference: the harness's deterministic evaluation on
    training objects, then the method's own training figure."""
    normalize: bool
    """Min-max normalize per category (returns differ in scale between categories)."""
    with_test: bool
    """On the test objects' scale: name each method's final test success in its legend and draw
    reference runs (the oracle's ceiling) as lines."""
    ylabel: str


CURVE_METRICS: dict[str, CurveMetric] = {
    "return": CurveMetric(("eval_train/return", "train/return"), True, False, "normalized return (train objects)"),
    "success": CurveMetric(("eval_train/success_at_end", "train/success_rate"), False, True, "success_at_end (train objects)"),
    # The unseen objects along training: runs made with harness.test_every > 0 (others skipped).
    "test-success": CurveMetric(("eval_test/success_at_end",), False, True, "success_at_end (unseen objects)"),
    # Diagnostics of the demo terms of Eq. 1 (methods with demos; other runs are skipped).
    "demo-weight": CurveMetric(("train/demo_weight_mean",), False, False, "mean weight of the demo pairs"),
    "demo-advantage-negative": CurveMetric(("train/demo_advantage_negative",), False, False,
                                           "share of demo pairs with A_phi < 0 (ILAD)"),
}

Key = tuple[str, str]
"""(label, category)."""


@dataclasses.dataclass
class CurveData:
    """Everything a figure draws, read from run folders."""

    curves: dict[Key, list[Any]] = dataclasses.field(default_factory=dict)
    """Per (label, category): one pandas Series (iteration -> value) per seed."""
    test: dict[Key, list[float]] = dataclasses.field(default_factory=dict)
    """success_at_end on unseen test objects of the runs with a curve that have finished."""
    references: dict[Key, list[float]] = dataclasses.field(default_factory=dict)
    """success_at_end on test objects of finished runs without a curve (untrained methods such as
    the scripted oracle: the task's ceiling)."""
    skipped: list[str] = dataclasses.field(default_factory=list)
    """One warning line per unreadable run folder (or unreadable result of a drawn curve)."""


def curve_metric(name: str) -> CurveMetric:
    """The CurveMetric called `name`, or an error naming the choices."""
    try:
        return CURVE_METRICS[name]
    except KeyError:
        raise IladBenchError(f"unknown curve metric {name!r}: choose one of {', '.join(CURVE_METRICS)}") from None


def run_settings_label(cfg: dict[str, Any]) -> str:
    """A run's profile and the overrides that change results (`profiles.profile_label`), from
    its config.json content; "" when the config does not say. A run that used no demos
    (`uses_demos` false) leaves its `demos.*` overrides out: they changed nothing of it."""
    from ilad_bench.profiles import is_demo_setting, profile_label

    prof = cfg.get("profile")
    if not isinstance(prof, dict) or not prof.get("profile"):
        return ""
    overrides = [str(o) for o in prof.get("overrides") or []]
    unused = [o for o in overrides if is_demo_setting(o)] if cfg.get("uses_demos") is False else []
    return profile_label(str(prof["profile"]), overrides, unused)


def _curve_names(root: Path, configs: dict[Path, dict[str, Any]], group: str) -> dict[Path, str]:
    """The curve each run folder belongs to. `group="label"`: its label, with its settings
    (`run_settings_label`) in brackets when runs of one label below `root` were made with other
    settings (they are never averaged into one curve); `group="folder"`: the first folder below
    `root` it lies in (a folder of links named by the user: "paper reach/...") and its label."""
    dirs = list(configs)
    labels = {d: str(configs[d].get("label", configs[d].get("method", "?"))) for d in dirs}
    if group == "folder":
        return {d: f"{d.relative_to(root).parts[0]}: {labels[d]}" if d != root else labels[d] for d in dirs}
    if group != "label":
        raise IladBenchError(f"unknown curve grouping {group!r}: choose label or folder")
    settings = {d: run_settings_label(configs[d]) for d in dirs}
    mixed = {lab for lab in labels.values() if len({settings[d] for d in dirs if labels[d] == lab}) > 1}
    return {d: f"{labels[d]} [{settings[d] or 'no profile'}]" if labels[d] in mixed else labels[d] for d in dirs}


def load_curves(root: Path, metric: str = "return", group: str = "label") -> CurveData:
    """Curves of `metric` from every run folder below `root` with a metrics.csv (finished or
    not), final test successes, and reference lines from finished runs without a metrics.csv.
    Runs are averaged per category and curve name (`_curve_names`: by label, split by settings
    when they differ, or by the folder below `root` with `group="folder"`)."""
    import pandas as pd

    m = curve_metric(metric)
    data = CurveData()
    configs: dict[Path, dict[str, Any]] = {}
    for d in run_dirs(root):
        try:
            cfg = read_json(d / "config.json")
            if not isinstance(cfg, dict) or "category" not in cfg:
                raise ValueError("config.json names no category (not a run folder of this suite?)")
        except (OSError, ValueError, KeyError) as e:
            data.skipped.append(f"skipping run folder {d}: {type(e).__name__}: {e}")
            continue
        configs[d] = cfg
    names = _curve_names(Path(root), configs, group)
    for d, cfg in configs.items():
        try:
            key = (names[d], str(cfg["category"]))
            df = pd.read_csv(d / "metrics.csv", index_col="iteration") if (d / "metrics.csv").exists() else None
        except (OSError, ValueError, KeyError) as e:
            data.skipped.append(f"skipping run folder {d}: {type(e).__name__}: {e}")
            continue
        result = None
        if (d / RESULT_FILE).exists():
            try:
                result = load_result(d).success_at_end
            except ValueError as e:
                data.skipped.append(f"skipping the test result of {d}: {e}")
        if df is None:
            if result is not None:
                data.references.setdefault(key, []).append(result)
            continue
        col = next((c for c in m.columns if c in df.columns and df[c].notna().any()), None)
        if col is None:
            data.skipped.append(f"skipping run folder {d}: no {metric} column ({', '.join(m.columns)})")
            continue
        data.curves.setdefault(key, []).append(df[col].dropna())
        if result is not None:
            data.test.setdefault(key, []).append(result)
    return data


def summarize(curves: dict[Key, list[Any]], normalize: bool = True) -> dict[Key, dict[str, np.ndarray]]:
    """Per (label, category): iterations, mean and std over seeds (population std), and the
    drawn values `norm_mean` / `norm_std`: when `normalize`, scaled per category by the lowest
    and highest mean of any method on that category; otherwise the mean and std themselves."""
    import pandas as pd

    out: dict[Key, dict[str, np.ndarray]] = {}
    for key, series in curves.items():
        df = pd.concat(series, axis=1)
        out[key] = {"iteration": df.index.to_numpy(), "mean": df.mean(axis=1).to_numpy(),
                    "std": df.std(axis=1, ddof=0).to_numpy(), "n": np.asarray(df.notna().sum(axis=1))}
    for cat in {c for _, c in out}:
        keys = [k for k in out if k[1] == cat]
        lo, span = 0.0, 1.0
        if normalize:
            lo = min(float(np.nanmin(out[k]["mean"])) for k in keys)
            hi = max(float(np.nanmax(out[k]["mean"])) for k in keys)
            span = hi - lo if hi > lo else 1.0
        for k in keys:
            out[k]["norm_mean"] = (out[k]["mean"] - lo) / span
            out[k]["norm_std"] = out[k]["std"] / span
    return out


def legend_name(label: str, runs: int, finished: int) -> str:
    """A curve's legend entry: its label and how many runs it averages, saying how many of them
    have not finished (their curves end early): "ILAD (n=3, 1 unfinished)"."""
    return f"{label} (n={runs}" + (f", {runs - finished} unfinished)" if finished < runs else ")")


#: Legend entries longer than this (characters), or more entries than `LEGEND_INSIDE_MAX`, go
#: below the panel instead of over the curves (long names: a selection of folders, settings).
LEGEND_INSIDE_CHARS = 40
LEGEND_INSIDE_MAX = 4


def _legend(ax: Any) -> None:
    """The panel's legend: inside for a few short entries, else below the axes."""
    _, names = ax.get_legend_handles_labels()
    if len(names) <= LEGEND_INSIDE_MAX and max((len(n) for n in names), default=0) <= LEGEND_INSIDE_CHARS:
        ax.legend(fontsize=7)
    else:
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=1, frameon=False)


def plot(data: CurveData, out: Path, metric: str = "return", normalize: bool | None = None) -> Path:
    """Draw one panel per category (Agg backend) and save to `out`. For a metric `with_test`
    (success), each label names its mean final test success, and reference methods are dashed
    horizontal lines. `normalize` overrides the metric's own rule (False: raw returns, which
    compare across figures; a figure normalized per category compares only within itself)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = curve_metric(metric)
    norm = m.normalize if normalize is None else normalize
    summary = summarize(data.curves, norm)
    ylabel = ("normalized " if norm else "") + m.ylabel.removeprefix("normalized ")
    cats = sorted({c for _, c in summary}, key=lambda c: CATEGORIES.index(c) if c in CATEGORIES else 99)
    fig, axes = plt.subplots(1, len(cats), figsize=(4.2 * len(cats), 3.4), squeeze=False)
    for ax, cat in zip(axes[0], cats):
        for (label, c), s in sorted(summary.items()):
            if c != cat:
                continue
            name = legend_name(label, len(data.curves[(label, c)]), len(data.test.get((label, c), [])))
            if m.with_test and data.test.get((label, c)):
                name += f", test {np.mean(data.test[(label, c)]):.2f}"
            line, = ax.plot(s["iteration"], s["norm_mean"], label=name)
            ax.fill_between(s["iteration"], s["norm_mean"] - s["norm_std"], s["norm_mean"] + s["norm_std"],
                            color=line.get_color(), alpha=0.2)
        if m.with_test:
            for (label, c), values in sorted(data.references.items()):
                if c == cat:
                    ax.axhline(float(np.mean(values)), color="0.4", linestyle="--", linewidth=1,
                               label=f"{label}, test {np.mean(values):.2f} (n={len(values)})")
            ax.set_ylim(-0.02, 1.02)
        ax.set_title(cat.capitalize())
        ax.set_xlabel("iteration")
        ax.set_ylabel(ylabel)
        _legend(ax)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    from ilad_bench.io import atomic_path

    with atomic_path(out) as tmp:
        fig.savefig(tmp, format=out.suffix.lstrip(".") or "png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    return out
