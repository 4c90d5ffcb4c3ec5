"""Reading finished results out of run folders. Unfinished, partial or corrupt folders are
skipped with a warning; nothing half-written is ever read as a result."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

from ilad_bench.harness.common import RESULT_FILE
from ilad_bench.io import read_json
from ilad_bench.profiles import profile_label

REQUIRED = {"method": str, "label": str, "category": str, "seed": int, "success_at_end": float, "success_once": float}
#: Metrics a table can show: the paper's success_at_end (headline), success_once, and the graded
#: lifted_at_end (object held above its resting height at the end; absent in older results).
METRICS = ("success_at_end", "success_once", "lifted_at_end")


@dataclasses.dataclass(frozen=True)
class Result:
    """One finished job's test result."""

    method: str
    variant: str
    label: str
    category: str
    seed: int
    profile: str
    """Profile name, plus its overrides when there were any (`profiles.profile_label`)."""
    success_at_end: float
    success_once: float
    trials: int
    train_wall_s: float
    run_dir: Path
    lifted_at_end: float | None = None
    """Share of test trials ending with the object lifted (None when the result predates it)."""
    method_config: dict[str, Any] = dataclasses.field(default_factory=dict)
    """The method's resolved config (config.json's `method_config`): what tables select rows by."""
    demos: dict[str, Any] | None = None
    """The demo settings the method learned from (the profile's [demos]); None when it used none."""
    label_overrides: tuple[str, ...] = ()
    """The profile overrides the row label shows and `profile` leaves out (the result's
    `overrides_in_label`, "lambda0'=0" for `method.ilad.lambda0_prime=0`); empty for a run that
    has none or predates the field."""

    def metric(self, name: str) -> float | None:
        """One of `METRICS` (None when this result does not have it)."""
        v = getattr(self, name)
        return None if v is None else float(v)


def _check(data: Any) -> str | None:
    if not isinstance(data, dict):
        return "not a JSON object"
    for k, t in REQUIRED.items():
        v = data.get(k)
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) if t is float else isinstance(v, t)
        if not ok:
            return f"field {k!r} missing or not {t.__name__}"
    for k in ("overrides", "overrides_in_label"):  # optional; what the profile label is made of
        v = data.get(k)
        if v is not None and not (isinstance(v, list) and all(isinstance(o, str) for o in v)):
            return f"field {k!r} is not a list of strings"
    for k in METRICS:  # the required ones were type-checked above; lifted_at_end is optional
        v = data.get(k)
        if v is None:
            continue
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            return f"field {k!r} is not a number"
        if not 0.0 <= float(v) <= 1.0:
            return f"{k} = {v} outside [0, 1]"
    return None


def run_settings(run_dir: Path) -> dict[str, Any]:
    """{"method_config", "demos"} of a run folder: the method's config from config.json (empty
    when it has none) and the profile's demo settings when the method used demos (None when
    not). Whether it did is provenance.json's demo record; where that file is unreadable (the
    leaderboard refuses such a folder anyway), whether the config has a `num_demos` field.
    ValueError when config.json is unreadable: a table must not guess which variant a result is
    (the next `run` of the folder rebuilds a lost config.json)."""
    try:
        config = read_json(Path(run_dir) / "config.json")
    except (OSError, ValueError) as e:
        raise ValueError(f"config.json unreadable ({e})") from e
    if not isinstance(config, dict):
        raise ValueError("config.json is not a JSON object")
    method_config = config.get("method_config") if isinstance(config.get("method_config"), dict) else {}
    try:
        prov = read_json(Path(run_dir) / "provenance.json")
        used_demos = isinstance(prov, dict) and prov.get("demos") is not None
    except (OSError, ValueError):
        used_demos = "num_demos" in method_config
    demos = (config.get("profile") or {}).get("demos") if used_demos else None
    return {"method_config": method_config, "demos": None if demos is None else dict(demos)}


def load_result(run_dir: Path) -> Result:
    """The result of one run folder (ValueError when it is missing, unreadable or malformed)."""
    path = Path(run_dir) / RESULT_FILE
    try:
        data = read_json(path)
    except OSError as e:
        raise ValueError(f"no {RESULT_FILE} ({e.strerror})") from e
    except ValueError as e:
        raise ValueError(f"corrupt {RESULT_FILE}: {e}") from e
    problem = _check(data)
    if problem:
        raise ValueError(f"malformed {RESULT_FILE}: {problem}")
    return Result(
        method=data["method"], variant=str(data.get("variant", "")), label=data["label"], category=data["category"],
        seed=int(data["seed"]), profile=profile_label(str(data.get("profile", "")), data.get("overrides") or [], data.get("overrides_in_label") or []), success_at_end=float(data["success_at_end"]),
        success_once=float(data["success_once"]), trials=int(data.get("trials", 0)),
        train_wall_s=float(data.get("train_wall_s", 0.0)), run_dir=Path(run_dir),
        lifted_at_end=None if data.get("lifted_at_end") is None else float(data["lifted_at_end"]),
        label_overrides=tuple(data.get("overrides_in_label") or ()), **run_settings(run_dir),
    )


def run_dirs(root: Path) -> list[Path]:
    """Every run folder below `root` (a folder holding config.json or eval_test.json). Symlinked
    folders are followed (a folder of links to chosen runs is a selection for `table` and
    `plot`); each real folder is read once, so a link loop ends."""
    found: set[Path] = set()
    seen: set[str] = set()
    for here, subdirs, files in os.walk(Path(root), followlinks=True):
        real = os.path.realpath(here)
        if real in seen:
            subdirs[:] = []
            continue
        seen.add(real)
        subdirs.sort()
        if "config.json" in files or RESULT_FILE in files:
            found.add(Path(here))
    return sorted(found)


def collect(root: Path) -> tuple[list[Result], list[str]]:
    """Finished results below `root`, and one warning line per skipped folder (unfinished,
    corrupt, or a duplicate of the same profile, label, category and seed)."""
    out: list[Result] = []
    skipped: list[str] = []
    seen: set[tuple[str, str, str, int]] = set()
    for d in run_dirs(root):
        try:
            r = load_result(d)
        except ValueError as e:
            kind = "unfinished" if f"no {RESULT_FILE}" in str(e) else "corrupt"
            skipped.append(f"skipping {kind} run folder {d}: {e}")
            continue
        key = (r.profile, r.label, r.category, r.seed)
        if key in seen:
            skipped.append(f"skipping duplicate result {d} ({r.label}, {r.category}, seed {r.seed})")
            continue
        seen.add(key)
        out.append(r)
    return out, skipped
