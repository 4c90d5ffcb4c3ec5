"""Small pieces of the run-folder conventions that `job`, `results`, `leaderboard` and
`executors` share: the result file's name, the folder form of a variant label, the view of a
resolved config the hashes see, and how durations are printed. Kept apart from `job` so reading
results or printing progress does not import the job machinery."""

from __future__ import annotations

import re
from typing import Any

from ilad_bench.demos.defaults import CLOSE_STEPS, PAPER_LAMBDA
from ilad_bench.io import without_new_defaults
from ilad_bench.profiles import NOT_HASHED, for_method

#: Table names of the built-in methods, in paper Tab. 1's order, the scripted oracle (its
#: ceiling) last; a plugin is shown by its name, after Tab. 1's methods and before the oracle.
DISPLAY_NAMES = {"rl": "RL", "rl_pc": "RL+PC", "dapg_pc": "DAPG+PC", "ilad": "ILAD", "scripted": "Scripted oracle (ceiling)"}
#: The oracle method plugin (baselines/scripted.py), whose row closes every table.
ORACLE = "scripted"
#: Tab. 1's methods, top to bottom.
TABLE_METHODS = tuple(m for m in DISPLAY_NAMES if m != ORACLE)


#: The final result of a job, written last and atomically: its presence means done.
RESULT_FILE = "eval_test.json"

#: Settings added after results existed, with the value every earlier run had: left out of the
#: hashes at that value, so earlier run folders and leaderboard rows keep theirs.
NEW_DEFAULTS = {"demos": {"execute": "best", "lam": PAPER_LAMBDA, "reach_open": 0.0, "base_weight": 0.0, "grasp_trials": 0,
                          "close_steps": CLOSE_STEPS}}


#: Settings once left out of the hashes as how a job runs (`profiles.NOT_HASHED`), then measured
#: to change results: hashed away from the value every earlier run had, so those keep their
#: hashes. torch's thread count changes the last bits of its reductions, which the contact
#: dynamics amplify (session 26: a cpu-profile ILAD policy evaluated with 2 threads instead of
#: its run's 1 scored 0.12 instead of 0.18 on the same 50 trials).
HASHED_AWAY_FROM = {"harness": {"torch_threads": 1}}


def slug(text: str) -> str:
    """Folder-safe form of a variant label ("T=20, large" -> "t20-large")."""
    text = text.replace("=", "").replace("'", "p").replace("/", "")
    return re.sub(r"[^a-z0-9.]+", "-", text.lower()).strip("-")


#: The config.json key (since session 29) that says whether the run's method learns from demos
#: (`MethodSpec.needs_demos`); when false, the profile's `[demos]` section is not hashed.
USES_DEMOS = "uses_demos"


def settings_view(config: dict[str, Any]) -> dict[str, Any]:
    """A run's resolved config as the hashes see it: the profile cut to the run's own method
    (`profiles.for_method`; earlier runs stored every method's section) and the `NEW_DEFAULTS`
    left out at their default value; without `uses_demos`, which `result_relevant` reads."""
    prof = without_new_defaults(for_method(config["profile"], config["method"]), NEW_DEFAULTS)
    return {**{k: v for k, v in config.items() if k not in ("config_hash", USES_DEMOS)}, "profile": prof}


def result_relevant(config: dict[str, Any], demos_hashed: bool = False) -> dict[str, Any]:
    """What of a run's config can change its result (`settings_view` without the overrides'
    wording, without `profiles.NOT_HASHED`, how a job runs, and without `HASHED_AWAY_FROM` at
    its old value): what the config hash covers. A run whose method uses no demos (config.json's
    `uses_demos` false) is hashed without the profile's `[demos]` section, so a change of the demo
    settings leaves RL's and the oracle's hashes alone; `demos_hashed=True` is the rule before
    session 29, which hashed every run's `[demos]` (the hashes of those run folders and rows)."""
    view = settings_view(config)
    prof = without_new_defaults({k: v for k, v in view["profile"].items() if k != "overrides"}, HASHED_AWAY_FROM)
    for section, keys in NOT_HASHED.items():
        for k in keys:
            prof.get(section, {}).pop(k, None)
    if config.get(USES_DEMOS) is False and not demos_hashed:
        prof.pop("demos", None)
    return {**view, "profile": prof}


def fmt_s(s: float) -> str:
    """A duration for progress lines: "4m07s", or "1h02m" from an hour on."""
    s = max(0, int(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"
