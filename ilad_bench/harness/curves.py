"""Learning curves (paper Fig. 5): return on training objects against update iterations, mean
and spread over seeds per method, normalized to [0, 1] per category so categories compare."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ilad_bench.assets.categories import CATEGORIES
from ilad_bench.harness.results import run_dirs
from ilad_bench.io import read_json

#: Curve columns in order of preference: the harness's deterministic evaluation on training
#: objects, then the method's own training return.
CURVE_COLUMNS = ("eval_train/return", "train/return")


def load_curves(root: Path) -> tuple[dict[tuple[str, str], list[Any]], list[str]]:
    """{(label, category): [pandas Series (iteration -> return), one per seed]} from every run
    folder below `root` with a metrics.csv (finished or not), and warnings for unreadable ones."""
    import pandas as pd

    curves: dict[tuple[str, str], list[Any]] = {}
    skipped: list[str] = []
    for d in run_dirs(root):
        if not (d / "metrics.csv").exists():
            continue
        try:
            cfg = read_json(d / "config.json")
            df = pd.read_csv(d / "metrics.csv", index_col="iteration")
        except (OSError, ValueError, KeyError) as e:
            skipped.append(f"skipping run folder {d}: {type(e).__name__}: {e}")
            continue
        col = next((c for c in CURVE_COLUMNS if c in df.columns and df[c].notna().any()), None)
        if col is None:
            skipped.append(f"skipping run folder {d}: no return column ({', '.join(CURVE_COLUMNS)})")
            continue
        label = cfg.get("label", cfg.get("method", "?"))
        curves.setdefault((label, cfg["category"]), []).append(df[col].dropna())
    return curves, skipped


def summarize(curves: dict[tuple[str, str], list[Any]]) -> dict[tuple[str, str], dict[str, np.ndarray]]:
    """Per (label, category): iterations, mean and std over seeds, normalized per category by
    the lowest and highest mean return of any method on that category."""
    import pandas as pd

    out: dict[tuple[str, str], dict[str, np.ndarray]] = {}
    for key, series in curves.items():
        df = pd.concat(series, axis=1)
        out[key] = {"iteration": df.index.to_numpy(), "mean": df.mean(axis=1).to_numpy(),
                    "std": df.std(axis=1, ddof=0).to_numpy(), "n": np.asarray(df.notna().sum(axis=1))}
    for cat in {c for _, c in out}:
        keys = [k for k in out if k[1] == cat]
        lo = min(float(np.nanmin(out[k]["mean"])) for k in keys)
        hi = max(float(np.nanmax(out[k]["mean"])) for k in keys)
        span = hi - lo if hi > lo else 1.0
        for k in keys:
            out[k]["norm_mean"] = (out[k]["mean"] - lo) / span
            out[k]["norm_std"] = out[k]["std"] / span
    return out


def plot(summary: dict[tuple[str, str], dict[str, np.ndarray]], out: Path) -> Path:
    """Draw one panel per category (Agg backend) and save to `out`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cats = sorted({c for _, c in summary}, key=lambda c: CATEGORIES.index(c) if c in CATEGORIES else 99)
    fig, axes = plt.subplots(1, len(cats), figsize=(4.2 * len(cats), 3.4), squeeze=False)
    for ax, cat in zip(axes[0], cats):
        for (label, c), s in sorted(summary.items()):
            if c != cat:
                continue
            line, = ax.plot(s["iteration"], s["norm_mean"], label=f"{label} (n={int(s['n'].max())})")
            ax.fill_between(s["iteration"], s["norm_mean"] - s["norm_std"], s["norm_mean"] + s["norm_std"],
                            color=line.get_color(), alpha=0.2)
        ax.set_title(cat.capitalize())
        ax.set_xlabel("iteration")
        ax.set_ylabel("normalized return (train objects)")
        ax.legend(fontsize=7)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    from ilad_bench.io import atomic_path

    with atomic_path(out) as tmp:
        fig.savefig(tmp, format=out.suffix.lstrip(".") or "png", dpi=120)
    plt.close(fig)
    return out
