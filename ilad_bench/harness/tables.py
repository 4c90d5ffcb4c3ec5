"""The paper's tables from finished runs: Tab. 1 (main), Tab. 2 (ablation), Tab. 3 (demo
quality) and the supplementary T sweep, with mean +/- std over seeds, the seed count, and
rliable aggregates (IQM with 95% stratified-bootstrap intervals, probability of improvement).
Missing cells are shown as missing, never as zero."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Sequence

import numpy as np

from ilad_bench import stats
from ilad_bench.assets.categories import CATEGORIES
from ilad_bench.demos.defaults import LARGE_NUM_DEMOS, PAPER_DELTA, PAPER_NUM_DEMOS
from ilad_bench.harness.common import ORACLE, TABLE_METHODS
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
#: Tab. 1's rows by the settings that make them (`paper_key`): method, joint-learning interval T
#: (None: the method has none), demo count (None: the method uses no demos).
PAPER_MAIN_KEYS: dict[tuple[str, int | None, int | None], str] = {
    ("rl", None, None): "RL",
    ("rl_pc", 50, None): "RL+PC",
    ("dapg_pc", None, PAPER_NUM_DEMOS): "DAPG+PC",
    ("dapg_pc", None, LARGE_NUM_DEMOS): "DAPG+PC (large)",
    ("ilad", 50, PAPER_NUM_DEMOS): "ILAD (T=50)",
    ("ilad", 20, LARGE_NUM_DEMOS): "ILAD (T=20, large)",
    ("ilad", 50, LARGE_NUM_DEMOS): "ILAD (T=50, large)",
}
#: Tab. 2, keyed by (method, without joint learning, lambda0' = 0).
PAPER_ABLATION: dict[tuple[str, bool, bool], dict[str, tuple[float, float]]] = {
    ("dapg_pc", False, False): _P((0.58, 0.17), (0.54, 0.20), (0.70, 0.23), (0.58, 0.24), (0.64, 0.16), (0.61, 0.20)),
    ("ilad", True, True): _P((0.61, 0.31), (0.52, 0.05), (0.72, 0.36), (0.61, 0.32), (0.69, 0.23), (0.63, 0.28)),
    ("ilad", True, False): _P((0.65, 0.24), (0.57, 0.26), (0.76, 0.26), (0.66, 0.33), (0.70, 0.25), (0.67, 0.27)),
    ("ilad", False, False): _P((0.95, 0.03), (0.91, 0.04), (0.94, 0.05), (0.67, 0.45), (0.99, 0.01), (0.89, 0.20)),
}
#: Tab. 3 (bottle; ILAD with T=50), keyed by (planner, grasp poses, delta); RRT from the supplementary.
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
    aggregates: dict[str, tuple[float, float, float, int, int]]
    """row -> (IQM, CI low, CI high, scores aggregated, scores the row has). rliable's
    stratified bootstrap takes a (runs x categories) matrix, so where categories have different
    numbers of seeds each contributes its first seeds, as many as the fewest has
    (`stats.score_matrix`): then fewer scores are aggregated than the row has."""
    improvement: dict[tuple[str, str], float]
    """(row x, row y) -> probability that x improves on y, over their shared categories."""
    notes: list[str]


@dataclasses.dataclass(frozen=True)
class Setting:
    """What the paper's tables tell runs apart by, read from a result's method config and demo
    settings (its config.json), never from its label."""

    method: str
    t: int | None
    """Joint-learning interval T; None when the method has none or it is off (ILAD "w/o JL")."""
    no_joint_learning: bool
    lambda0_prime_zero: bool
    """ILAD's Eq. 1 without the learned demo advantage (lambda0' = 0, Tab. 2)."""
    num_demos: int | None
    """Demonstrations the method learned from; None when it uses none."""
    planner: str = "cem"
    grasp_pose: bool = True
    delta: float = PAPER_DELTA

    @property
    def large(self) -> bool:
        """The paper's "large" demo set (1000 demos)."""
        return self.num_demos == LARGE_NUM_DEMOS

    @property
    def demo_ablation(self) -> bool:
        """Tab. 3's demo variants: RRT demos, no grasp poses, or another CEM threshold delta."""
        return (self.planner, self.grasp_pose) != ("cem", True) or not math.isclose(self.delta, PAPER_DELTA)

    @property
    def method_ablation(self) -> bool:
        """Tab. 2's method variants: no joint learning, or lambda0' = 0."""
        return self.no_joint_learning or self.lambda0_prime_zero


def setting_of(r: Result) -> Setting:
    """The `Setting` of a result. A field the method's config does not have takes the value that
    makes no ablation (a plugin without joint learning has T = None, and so on)."""
    mc, demos = r.method_config, r.demos
    no_jl = bool(mc.get("no_joint_learning", False))
    t = mc.get("joint_learning_interval")
    num = None if demos is None else int(mc.get("num_demos") or demos.get("num") or 0) or None
    return Setting(
        method=r.method,
        t=None if no_jl or t is None else int(t),
        no_joint_learning=no_jl,
        lambda0_prime_zero="lambda0_prime" in mc and float(mc["lambda0_prime"]) == 0.0,
        num_demos=num,
        planner=str((demos or {}).get("planner", "cem")),
        grasp_pose=bool((demos or {}).get("grasp_pose", True)),
        delta=float((demos or {}).get("delta", PAPER_DELTA)),
    )


def paper_key(s: Setting) -> tuple[str, int | None, int | None]:
    """The key of `PAPER_MAIN_KEYS` a setting would have."""
    return s.method, s.t, s.num_demos


def select(results: Sequence[Result], table: str) -> tuple[list[Result], list[str], dict[str, Any]]:
    """The results a table uses, its columns, and the paper's value per row label (the run's own
    label; the paper's row is found by the run's settings, `Setting`)."""
    rs = [(r, setting_of(r)) for r in results]
    if table == "main":
        chosen = [(r, s) for r, s in rs if not s.demo_ablation and not s.method_ablation]
        paper = {r.label: PAPER_MAIN[PAPER_MAIN_KEYS[paper_key(s)]] for r, s in chosen if paper_key(s) in PAPER_MAIN_KEYS}
        return [r for r, _ in chosen], [*CATEGORIES, "average"], paper
    if table == "ablation":
        chosen = [(r, s) for r, s in rs if r.method in ("dapg_pc", "ilad") and not s.demo_ablation and not s.large
                  and (r.method == "dapg_pc" or s.method_ablation or s.t in (50, None))]
        paper = {r.label: PAPER_ABLATION[key] for r, s in chosen
                 if (key := (r.method, s.no_joint_learning, s.lambda0_prime_zero)) in PAPER_ABLATION}
        return [r for r, _ in chosen], [*CATEGORIES, "average"], paper
    if table == "demo-quality":
        chosen = [(r, s) for r, s in rs if r.category == "bottle" and not s.method_ablation and not s.large
                  and (r.method == "ilad" or s.demo_ablation)]
        paper = {r.label: {"bottle": PAPER_DEMO_QUALITY[key]} for r, s in chosen
                 if r.method == "ilad" and s.t == 50 and (key := (s.planner, s.grasp_pose, s.delta)) in PAPER_DEMO_QUALITY}
        return [r for r, _ in chosen], ["bottle"], paper
    if table == "t-sweep":
        chosen = [(r, s) for r, s in rs if r.method == "ilad" and r.category == "bottle" and not s.demo_ablation
                  and not s.large and not s.lambda0_prime_zero]
        paper = {r.label: {"bottle": (PAPER_T_SWEEP[s.t], None)} for r, s in chosen if s.t in PAPER_T_SWEEP}
        return [r for r, _ in chosen], ["bottle"], paper
    from ilad_bench.errors import unknown_choice

    raise unknown_choice("table", table, TABLES)


def _row_order(labels: set[str], table: str, results: Sequence[Result]) -> list[str]:
    """Rows in Table 1's order: by method (RL, RL+PC, DAPG+PC, ILAD, then plugins, the scripted
    oracle last), within a method by the paper row the settings match, then by label. A label
    may carry a " [profile]" suffix; a paper row no run has (`paper_rows`) goes with its method."""
    if table == "t-sweep":
        def tkey(label: str) -> tuple[int, int]:
            t = next((setting_of(x).t for x in results if x.label == label), None)
            return (1, 0) if t is None else (0, t)
        return sorted(labels, key=tkey)
    canon = list(PAPER_MAIN)
    paper_method = {row: key[0] for key, row in PAPER_MAIN_KEYS.items()}
    first: dict[str, Result] = {}
    for r in results:
        first.setdefault(r.label, r)

    def key(label: str) -> tuple[int, int, str]:
        base = label.split(" [")[0]
        r = first.get(base)
        if r is None:  # a paper row no run has
            method, row = paper_method.get(base, ""), base
        else:
            method, row = r.method, PAPER_MAIN_KEYS.get(paper_key(setting_of(r)))
        rank = TABLE_METHODS.index(method) if method in TABLE_METHODS else len(TABLE_METHODS) + (method == ORACLE)
        return rank, canon.index(row) if row in canon else len(canon), label

    return sorted(labels, key=key)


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
        label = r.label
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
        matched = {PAPER_MAIN_KEYS.get(paper_key(setting_of(r))) for r in chosen}
        extra = [lb for lb in PAPER_MAIN if lb not in matched and lb not in by_row] if table == "main" else []
        for lb in extra:
            paper[lb] = PAPER_MAIN[lb]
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
    aggregates: dict[str, tuple[float, float, float, int, int]] = {}
    matrices: dict[str, tuple[list[str], dict[str, list[float]]]] = {}
    for row in rows:
        per_cat = {c: [v for _, v in sorted(by_row[row].get(c, {}).items())] for c in cats}
        present = [c for c in cats if per_cat[c]]
        matrices[row] = (present, per_cat)
        mat = stats.score_matrix(per_cat, present) if present else None
        if mat is not None:
            est, lo, hi = stats.iqm_ci(mat, reps=reps)
            aggregates[row] = (est, lo, hi, int(mat.size), sum(len(per_cat[c]) for c in present))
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


def _aggregate_text(agg: tuple[float, float, float, int, int]) -> str:
    """`0.79 [0.41, 0.95] (4 scores)`, or `(4 of 5 scores)` where only some were aggregated."""
    est, lo, hi, used, total = agg
    count = f"{used}" if used == total else f"{used} of {total}"
    return f"{est:.2f} [{lo:.2f}, {hi:.2f}] ({count} scores)"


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
        out += ["", "IQM over the (seed, category) scores, 95% stratified-bootstrap CI:", ""]
        for row in t.rows:
            if row in t.aggregates:
                out.append(f"- {row}: {_aggregate_text(t.aggregates[row])}")
        if any(a[3] < a[4] for a in t.aggregates.values()):
            out += ["", "\"k of n scores\": the row's categories have unequal seed counts; each contributes its first "
                    "seeds, as many as its category with the fewest has (the stratified bootstrap takes a seeds x "
                    "categories matrix); the probability of improvement below uses the same scores."]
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
