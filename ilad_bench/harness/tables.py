"""The paper's tables from finished runs: Tab. 1 (main), Tab. 2 (ablation), Tab. 3 (demo
quality) and the supplementary T sweep, with mean +/- std over seeds, the seed count, and
rliable aggregates (IQM with 95% stratified-bootstrap intervals, probability of improvement).
Missing cells are shown as missing, never as zero."""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Any, Sequence

import numpy as np

from ilad_bench import stats
from ilad_bench.assets.categories import CATEGORIES
from ilad_bench.demos.defaults import PAPER_DELTA
from ilad_bench.harness.results import METRICS, Result

TABLES = ("main", "ablation", "demo-quality", "t-sweep")
FORMATS = ("markdown", "latex", "csv")
MISSING = "—"

# The paper's numbers (success on unseen objects, 100 trials x 5 seeds); ilad-facts.md.
_P = lambda *vals: dict(zip((*CATEGORIES, "average"), vals))  # noqa: E731
PAPER_MAIN: dict[str, dict[str, tuple[float, float]]] = {
    "RL": _P((0.00, 0.00), (0.62, 0.24), (0.01, 0.01), (0.00, 0.00), (0.15, 0.20), (0.16, 0.14)),
    "RL+PC": _P((0.00, 0.00), (0.05, 0.02), (0.37, 0.11), (0.00, 0.00), (0.09, 0.04), (0.11, 0.05)),
    "DAPG+PC": _P((0.52, 0.11), (0.56, 0.14), (0.73, 0.16), (0.58, 0.22), (0.66, 0.12), (0.61, 0.20)),
    "DAPG+PC (large)": _P((0.33, 0.41), (0.79, 0.02), (0.95, 0.02), (0.62, 0.21), (0.52, 0.03), (0.64, 0.21)),
    "ILAD (T=50)": _P((0.96, 0.03), (0.90, 0.02), (0.96, 0.02), (0.63, 0.35), (0.99, 0.01), (0.89, 0.25)),
    "ILAD (T=20, large)": _P((0.83, 0.03), (0.95, 0.03), (0.99, 0.01), (0.97, 0.01), (0.91, 0.02), (0.93, 0.02)),
    "ILAD (T=50, large)": _P((0.99, 0.01), (0.94, 0.02), (0.96, 0.03), (0.93, 0.02), (0.99, 0.02), (0.96, 0.02)),
}
#: Rows the paper names differently in Tab. 1 (ILAD's default T=50 is left out of its label).
MAIN_NAMES = {"ILAD": "ILAD (T=50)"}
#: Tab. 2, keyed by (method, without joint learning, lambda0' = 0).
PAPER_ABLATION: dict[tuple[str, bool, bool], dict[str, tuple[float, float]]] = {
    ("dapg_pc", False, False): _P((0.58, 0.17), (0.54, 0.20), (0.70, 0.23), (0.58, 0.24), (0.64, 0.16), (0.61, 0.20)),
    ("ilad", True, True): _P((0.61, 0.31), (0.52, 0.05), (0.72, 0.36), (0.61, 0.32), (0.69, 0.23), (0.63, 0.28)),
    ("ilad", True, False): _P((0.65, 0.24), (0.57, 0.26), (0.76, 0.26), (0.66, 0.33), (0.70, 0.25), (0.67, 0.27)),
    ("ilad", False, False): _P((0.95, 0.03), (0.91, 0.04), (0.94, 0.05), (0.67, 0.45), (0.99, 0.01), (0.89, 0.20)),
}
#: Tab. 3 (bottle), keyed by (planner, grasp poses, delta); RRT from the supplementary.
PAPER_DEMO_QUALITY: dict[tuple[str, bool, float], tuple[float, float | None]] = {
    ("cem", False, 0.06): (0.01, 0.01),
    ("cem", True, 0.1): (0.40, 0.35),
    ("cem", True, 0.06): (0.65, 0.24),
    ("rrt", True, 0.06): (0.13, None),
}
#: Supplementary: bottle success against the joint-learning interval T (None: no joint learning).
PAPER_T_SWEEP: dict[int | None, float] = {10: 0.81, 20: 0.85, 50: 0.99, 70: 0.94, 110: 0.95, 150: 0.93,
                                          200: 0.91, 400: 0.88, None: 0.65}


@dataclasses.dataclass
class Cell:
    """mean +/- std over n seeds, and the paper's value when there is one."""

    mean: float = math.nan
    std: float = math.nan
    n: int = 0
    paper: tuple[float, float | None] | None = None


@dataclasses.dataclass
class Table:
    """A rendered-agnostic table: rows x columns of cells, plus aggregates per row."""

    name: str
    metric: str
    rows: list[str]
    columns: list[str]
    cells: dict[tuple[str, str], Cell]
    aggregates: dict[str, tuple[float, float, float, int]]
    """row -> (IQM, CI low, CI high, number of scores)."""
    improvement: dict[tuple[str, str], float]
    """(row x, row y) -> probability that x improves on y, over their shared categories."""
    notes: list[str]


def _variant_parts(r: Result) -> list[str]:
    return [p.strip() for p in r.variant.split(",") if p.strip()]


def _no_jl(r: Result) -> bool:
    v = r.variant.lower()
    return "w/o jl" in v or "w/o joint" in v or "no joint" in v or "no jl" in v


def _lambda_zero(r: Result) -> bool:
    v = r.variant.lower().replace(" ", "").replace("λ", "lambda")
    return bool(re.search(r"lambda0(?:'|p|_prime)=0(?![.\d])", v))


def _demo_setting(r: Result) -> tuple[str, bool, float]:
    parts = _variant_parts(r)
    planner = "rrt" if "RRT demos" in parts else "cem"
    grasp = "w/o grasp poses" not in parts
    delta = PAPER_DELTA
    for p in parts:
        if p.startswith("delta="):
            delta = float(p.split("=", 1)[1])
    return planner, grasp, delta


def _t_value(r: Result) -> int | None:
    """Joint-learning interval of an ILAD row (its label omits the paper's T=50)."""
    m = re.search(r"\bT=(\d+)", r.variant)
    if m:
        return int(m.group(1))
    return 50 if r.method == "ilad" and not _no_jl(r) else None


def _is_demo_ablation(r: Result) -> bool:
    return _demo_setting(r) != ("cem", True, PAPER_DELTA)


def _is_method_ablation(r: Result) -> bool:
    return _no_jl(r) or _lambda_zero(r)


def select(results: Sequence[Result], table: str) -> tuple[list[Result], list[str], dict[str, Any]]:
    """The results a table uses, its columns, and the paper's value per row label."""
    rs = list(results)
    if table == "main":
        chosen = [r for r in rs if not _is_demo_ablation(r) and not _is_method_ablation(r)]
        paper = {label: vals for label, vals in PAPER_MAIN.items()}
        return chosen, [*CATEGORIES, "average"], paper
    if table == "ablation":
        chosen = [r for r in rs if r.method in ("dapg_pc", "ilad") and not _is_demo_ablation(r)
                  and "large" not in _variant_parts(r)
                  and (r.method == "dapg_pc" or _is_method_ablation(r) or _t_value(r) in (50, None))]
        paper = {}
        for r in chosen:
            key = (r.method, _no_jl(r), _lambda_zero(r))
            if key in PAPER_ABLATION:
                paper[r.label] = PAPER_ABLATION[key]
        return chosen, [*CATEGORIES, "average"], paper
    if table == "demo-quality":
        chosen = [r for r in rs if r.category == "bottle" and not _is_method_ablation(r)
                  and "large" not in _variant_parts(r) and (r.method == "ilad" or _is_demo_ablation(r))]
        paper = {}
        for r in chosen:
            if r.method == "ilad" and _demo_setting(r) in PAPER_DEMO_QUALITY:
                paper[r.label] = {"bottle": PAPER_DEMO_QUALITY[_demo_setting(r)]}
        return chosen, ["bottle"], paper
    if table == "t-sweep":
        chosen = [r for r in rs if r.method == "ilad" and r.category == "bottle" and not _is_demo_ablation(r)
                  and "large" not in _variant_parts(r) and not _lambda_zero(r)]
        paper = {}
        for r in chosen:
            t = None if _no_jl(r) else _t_value(r)
            if t in PAPER_T_SWEEP:
                paper[r.label] = {"bottle": (PAPER_T_SWEEP[t], None)}
        return chosen, ["bottle"], paper
    from ilad_bench.errors import unknown_choice

    raise unknown_choice("table", table, TABLES)


def _row_order(labels: set[str], table: str, results: Sequence[Result]) -> list[str]:
    canon = list(PAPER_MAIN)
    if table == "t-sweep":
        def tkey(label: str) -> tuple[int, int]:
            r = next(x for x in results if x.label == label)
            t = None if _no_jl(r) else _t_value(r)
            return (1, 0) if t is None else (0, t)
        return sorted(labels, key=tkey)
    return sorted(labels, key=lambda lb: (canon.index(lb) if lb in canon else len(canon), lb))


def build(results: Sequence[Result], *, table: str = "main", metric: str = "success_at_end",
          reps: int = 2000, paper_rows: bool = False) -> Table:
    """Build `table` from results (one profile's, or rows get the profile in brackets); with
    `paper_rows`, rows the paper reports but no run has are listed with missing cells."""
    if metric not in METRICS:
        from ilad_bench.errors import unknown_choice

        raise unknown_choice("metric", metric, METRICS)
    chosen, columns, paper = select(results, table)
    if metric != "success_at_end":
        paper = {}  # the paper reports success at the end only
    profiles = sorted({r.profile for r in chosen})
    notes = []

    def row_of(r: Result) -> str:
        label = MAIN_NAMES.get(r.label, r.label) if table == "main" else r.label
        return label if len(profiles) <= 1 else f"{label} [{r.profile}]"

    by_row: dict[str, dict[str, dict[int, float]]] = {}
    for r in chosen:
        cell = by_row.setdefault(row_of(r), {}).setdefault(r.category, {})
        value = r.metric(metric)
        if value is not None:  # a result without this metric is missing, never zero
            cell[r.seed] = value
    rows = _row_order(set(by_row), table, chosen)
    cats = [c for c in columns if c != "average"]
    if paper_rows and len(profiles) <= 1:
        extra = [lb for lb in paper if lb not in by_row]
        for lb in extra:
            by_row[lb] = {}
        rows = _row_order(set(by_row), table, chosen) if table != "t-sweep" else rows + extra
    cells: dict[tuple[str, str], Cell] = {}
    for row in rows:
        label = row.split(" [")[0]
        per_cat = by_row[row]
        for c in cats:
            vals = [per_cat[c][s] for s in sorted(per_cat.get(c, {}))]
            m, sd, n = stats.mean_std(vals)
            cells[(row, c)] = Cell(m, sd, n, _paper(paper, label, c))
        if "average" in columns:
            seeds = set.intersection(*(set(per_cat.get(c, {})) for c in cats)) if cats else set()
            per_seed = [float(np.mean([per_cat[c][s] for c in cats])) for s in sorted(seeds)]
            m, sd, n = stats.mean_std(per_seed)
            cells[(row, "average")] = Cell(m, sd, n, _paper(paper, label, "average"))
    if "average" in columns:
        notes.append("Average: mean over categories per seed, then mean ± std over the seeds that have every category.")
    aggregates: dict[str, tuple[float, float, float, int]] = {}
    matrices: dict[str, tuple[list[str], dict[str, list[float]]]] = {}
    for row in rows:
        per_cat = {c: [v for _, v in sorted(by_row[row].get(c, {}).items())] for c in cats}
        present = [c for c in cats if per_cat[c]]
        matrices[row] = (present, per_cat)
        mat = stats.score_matrix(per_cat, present) if present else None
        if mat is not None:
            est, lo, hi = stats.iqm_ci(mat, reps=reps)
            aggregates[row] = (est, lo, hi, int(mat.size))
    improvement: dict[tuple[str, str], float] = {}
    for x in rows:
        for y in rows:
            if x == y:
                continue
            shared = [c for c in matrices[x][0] if c in matrices[y][0]]
            if not shared:
                continue
            mx = stats.score_matrix(matrices[x][1], shared)
            my = stats.score_matrix(matrices[y][1], shared)
            if mx is not None and my is not None:
                improvement[(x, y)] = stats.probability_of_improvement(mx, my)
    return Table(table, metric, rows, list(columns), cells, aggregates, improvement, notes)


def _paper(paper: dict[str, Any], label: str, col: str) -> tuple[float, float | None] | None:
    vals = paper.get(label)
    return None if vals is None else vals.get(col)


def _fmt(mean: float, std: float | None, fmt: str) -> str:
    if std is None or (isinstance(std, float) and math.isnan(std)):
        return f"{mean:.2f}"
    return f"${mean:.2f}\\pm{std:.2f}$" if fmt == "latex" else f"{mean:.2f} ± {std:.2f}"


def _cell_text(cell: Cell | None, fmt: str, with_paper: bool) -> str:
    if cell is None or cell.n == 0:
        ours = MISSING if fmt != "latex" else "--"
    else:
        ours = f"{_fmt(cell.mean, cell.std, fmt)} (n={cell.n})"
    if with_paper:
        theirs = MISSING if cell is None or cell.paper is None else _fmt(cell.paper[0], cell.paper[1], fmt)
        return f"{ours} / {theirs}"
    return ours


def render(t: Table, fmt: str = "markdown", with_paper: bool = False) -> str:
    """The table as markdown, LaTeX or CSV (CSV: one line per cell, with the paper's value)."""
    heads = [c.capitalize() for c in t.columns]
    title = {"main": "Model", "ablation": "Model", "demo-quality": "Demonstration", "t-sweep": "Model"}[t.name]
    if fmt == "csv":
        lines = ["row,column,metric,mean,std,n,paper_mean,paper_std"]
        for row in t.rows:
            for c in t.columns:
                cell = t.cells.get((row, c), Cell())
                p = cell.paper or (None, None)
                vals = ["" if cell.n == 0 else f"{cell.mean:.4f}", "" if cell.n == 0 else f"{cell.std:.4f}", str(cell.n),
                        "" if p[0] is None else f"{p[0]:.2f}", "" if p[1] is None else f"{p[1]:.2f}"]
                lines.append(",".join([_csv(row), c, t.metric, *vals]))
        return "\n".join(lines) + "\n"
    suffix = " (ours / paper)" if with_paper else ""
    if fmt == "latex":
        out = ["\\begin{tabular}{l|" + "c" * len(heads) + "}", " & ".join([title, *heads]) + " \\\\ \\hline"]
        for row in t.rows:
            out.append(" & ".join([_tex(row), *(_cell_text(t.cells.get((row, c)), fmt, with_paper) for c in t.columns)]) + " \\\\")
        out.append("\\end{tabular}")
        out.append(f"% {t.metric} on unseen objects{suffix}; mean ± std over seeds (n seeds)")
        return "\n".join(out) + "\n"
    if fmt != "markdown":
        from ilad_bench.errors import unknown_choice

        raise unknown_choice("format", fmt, FORMATS)
    out = [f"{t.name} table: {t.metric} on unseen objects{suffix}, mean ± std over seeds (n = seeds)", "",
           "| " + " | ".join([title, *heads]) + " |", "|" + "---|" * (len(heads) + 1)]
    for row in t.rows:
        out.append("| " + " | ".join([row, *(_cell_text(t.cells.get((row, c)), fmt, with_paper) for c in t.columns)]) + " |")
    if not t.rows:
        out.append("| (no finished runs) |" + f" {MISSING} |" * len(heads))
    out += [""] + [f"- {n}" for n in t.notes]
    if t.aggregates:
        out += ["", "IQM over all (seed, category) scores, 95% stratified-bootstrap CI:", ""]
        for row in t.rows:
            if row in t.aggregates:
                est, lo, hi, n = t.aggregates[row]
                out.append(f"- {row}: {est:.2f} [{lo:.2f}, {hi:.2f}] ({n} scores)")
    if t.improvement:
        rows = [r for r in t.rows if r in t.aggregates]
        out += ["", "Probability of improvement P(row > column), over shared categories:", ""]
        out.append("| P(X > Y) | " + " | ".join(rows) + " |")
        out.append("|" + "---|" * (len(rows) + 1))
        for x in rows:
            vals = [MISSING if (x, y) not in t.improvement else f"{t.improvement[(x, y)]:.2f}" for y in rows]
            out.append("| " + " | ".join([x, *vals]) + " |")
    return "\n".join(out) + "\n"


def _csv(text: str) -> str:
    return f'"{text}"' if ("," in text or '"' in text) else text


def _tex(text: str) -> str:
    return text.replace("λ", "$\\lambda$").replace("_", "\\_").replace("&", "\\&")
