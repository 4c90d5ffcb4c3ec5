"""Profiles: named sets of run settings (`ilad_bench/profiles/{smoke,quick,cpu,paper}.toml`).

A profile is data. Sections `[task]`, `[demos]` and `[harness]` are read by the harness,
`[method.<name>]` by the method's config dataclass (see `method_config`), and `[methods]` holds
settings shared by every method whose config has the field (a plugin's too): a method's own
section wins over it. A profile may start from another (`extends = "quick"`) and state only what
differs. Any field can be
overridden from the command line with `--set section.key=value`
(`--set method.ilad.joint_learning_interval=20`);
overrides are parsed as TOML values and must keep the type of the field they replace.

`ilad-bench run` checks every job's resolved settings before any work starts (`run.make_jobs`):
the harness sections here (`check_harness_sections`), overrides of methods the run does not
include (`check_method_overrides`), and each method's config (`method_config`: field names and
types, list elements included; then the config's own `validate()`, see `harness.job.build_config`).
"""

from __future__ import annotations

import collections.abc
import copy
import dataclasses
import re
import tomllib
import typing
from pathlib import Path
from typing import Any, Collection, Sequence

from ilad_bench.errors import IladBenchError, check_choice, check_number

PROFILES_DIR = Path(__file__).resolve().parent / "profiles"

#: Top-level table of settings shared by every method that has the field (`[methods]`).
SHARED_METHOD_SECTION = "methods"

#: Sections owned by the harness; their keys are checked strictly.
HARNESS_SECTIONS = ("task", "demos", "harness")

#: What the harness sections' settings may be: (section, key) -> check_number's bounds, or the
#: allowed values. Keys marked optional may be missing (profiles of earlier runs lack them).
HARNESS_RULES: dict[tuple[str, str], dict[str, Any] | tuple[str, ...]] = {
    ("task", "num_envs"): {"integer": True, "ge": 1},
    ("task", "train_objects"): {"integer": True, "ge": 0},
    ("task", "test_objects"): {"integer": True, "ge": 0},
    ("task", "backend"): ("physx_cpu", "physx_cuda"),
    ("task", "rollout"): ("lean", "gym"),
    ("demos", "num"): {"integer": True, "ge": 1},
    ("demos", "planner"): ("cem", "rrt"),
    ("demos", "delta"): {"gt": 0},
    ("demos", "execute"): ("best", "mean"),
    ("demos", "workers"): {"integer": True, "ge": 1},
    ("demos", "grasp_trials"): {"integer": True, "ge": 0},
    ("demos", "close_steps"): {"integer": True, "ge": 0},
    ("harness", "eval_trials"): {"integer": True, "ge": 1},
    ("harness", "eval_train_trials"): {"integer": True, "ge": 1},
    ("harness", "eval_every"): {"integer": True, "ge": 0},
    ("harness", "test_every"): {"integer": True, "ge": 0},
    ("harness", "eval_seed"): {"integer": True, "ge": 0},
    ("harness", "keep_checkpoints"): {"integer": True, "ge": 1},
    ("harness", "torch_threads"): {"integer": True, "ge": 1},
    ("harness", "progress_every_s"): {"gt": 0},
    ("harness", "cores_per_job"): {"integer": True, "ge": 0},
}
OPTIONAL_KEYS = {("task", "rollout"), ("demos", "execute"), ("demos", "grasp_trials"), ("demos", "close_steps"),
                 ("harness", "cores_per_job"), ("harness", "test_every")}


def available_profiles() -> list[str]:
    """Names of the profiles shipped with the suite."""
    return sorted(p.stem for p in PROFILES_DIR.glob("*.toml"))


def _profile_path(name: str) -> Path:
    """The .toml file of profile `name` (a shipped profile's name or a path)."""
    path = Path(name)
    if path.suffix != ".toml":
        path = PROFILES_DIR / f"{name}.toml"
    if not path.is_file():
        raise IladBenchError(f"unknown profile {name!r}; known profiles: {', '.join(available_profiles())}")
    return path


def merge_tables(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    """A copy of `base` with `top`'s values over it, tables merged key by key (lists replaced)."""
    out = copy.deepcopy(base)
    for key, value in top.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge_tables(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _read_profile(name: str, seen: tuple[Path, ...]) -> tuple[Path, dict[str, Any]]:
    """(path, data) of profile `name`, with the profile named by its top-level `extends` (a
    shipped profile's name) under it: a profile states only what differs from its base."""
    path = _profile_path(name)
    if path in seen:
        chain = " -> ".join(p.stem for p in (*seen, path))
        raise IladBenchError(f"profile {path} extends itself ({chain}); remove the cycle of `extends`")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise IladBenchError(f"profile {path} is not valid TOML: {e}") from e
    base = data.pop("extends", None)
    if base is None:
        return path, data
    if not isinstance(base, str):
        raise IladBenchError(f"profile {path}: extends = {base!r} must be a profile's name, e.g. extends = \"quick\"")
    return path, merge_tables(_read_profile(base, (*seen, path))[1], data)


def load_profile(name: str, overrides: Sequence[str] = ()) -> dict[str, Any]:
    """Load profile `name` (or a path to a .toml file) and apply `section.key=value` overrides.

    Raises IladBenchError for an unknown profile, an unknown section or key (listing the valid
    ones) or a value of the wrong type. The result has every harness section and a `method`
    table (possibly empty); `profile` holds the profile's name and `overrides` the overrides.
    """
    path, data = _read_profile(name, ())
    for section in HARNESS_SECTIONS:
        if not isinstance(data.get(section), dict):
            raise IladBenchError(f"profile {path} has no [{section}] section")
    data.setdefault("method", {})
    data.setdefault(SHARED_METHOD_SECTION, {})
    prof = copy.deepcopy(data)
    prof["profile"] = path.stem
    for item in overrides:
        apply_override(prof, item)
    prof["overrides"] = [o.strip() for o in overrides]
    return prof


def check_harness_sections(prof: dict[str, Any]) -> None:
    """Raise IladBenchError, naming the setting, its value and what is allowed, for a value of
    `[task]`, `[demos]` or `[harness]` the harness cannot use (`HARNESS_RULES`), or a missing key."""
    for (section, key), rule in HARNESS_RULES.items():
        table = prof.get(section, {})
        if key not in table:
            if (section, key) in OPTIONAL_KEYS:
                continue
            raise IladBenchError(f"profile {prof.get('profile')!r} has no {section}.{key}; add it to its [{section}] section")
        if isinstance(rule, tuple):
            check_choice(f"{section}.{key}", table[key], rule)
        else:
            check_number(f"{section}.{key}", table[key], **rule)
    d = prof["demos"]
    if d["planner"] == "rrt" and d.get("grasp_pose") is False:
        raise IladBenchError("demos.planner='rrt' plans toward the target grasp: it needs demos.grasp_pose=true")


def setting_path(item: str) -> list[str]:
    """The dotted name of an override `section.key=value` as its parts: ["method", "rl", "iterations"]."""
    return item.partition("=")[0].strip().split(".")


def check_shared_overrides(prof: dict[str, Any], fields: Collection[str]) -> None:
    """Raise IladBenchError for a `methods.<key>=...` override that is a field of none of the
    run's methods (`fields`: the union of their config fields): it would change nothing."""
    for item in prof.get("overrides", []):
        parts = setting_path(item)
        if parts[0] == SHARED_METHOD_SECTION and len(parts) == 2 and parts[1] not in fields:
            raise IladBenchError(f"--set {item}: no method being run has a field {parts[1]!r}; "
                                 "see `ilad-bench methods NAME` for a method's fields")


def check_method_overrides(prof: dict[str, Any], methods: Sequence[str]) -> None:
    """Raise IladBenchError for a `method.<name>.<key>=...` override of a method that is not among
    `methods` (the run's): it would change nothing, silently."""
    for item in prof.get("overrides", []):
        parts = setting_path(item)
        if parts[0] == "method" and len(parts) > 1 and parts[1] not in methods:
            raise IladBenchError(
                f"--set {item}: method {parts[1]!r} is not being run (methods being run: {', '.join(methods)}); "
                f"drop the setting or add --method {parts[1]}"
            )


def method_section(prof: dict[str, Any], method: str, fields: Collection[str]) -> dict[str, Any]:
    """The settings of `method`: the `[methods]` keys that are among its config's `fields`,
    under its own `[method.<name>]` section (which wins)."""
    shared = {k: v for k, v in prof.get(SHARED_METHOD_SECTION, {}).items() if k in fields}
    return copy.deepcopy({**shared, **prof.get("method", {}).get(method, {})})


def for_method(prof: dict[str, Any], method: str, fields: Collection[str] = ()) -> dict[str, Any]:
    """The part of a resolved profile that one method's jobs see: the harness sections, the
    method's settings (`method_section`: its own section over the `[methods]` keys among its
    config's `fields`), and the overrides outside other methods' sections (a `methods.<key>`
    override only when `key` is one of `fields`).

    A job's config hash, its run folder's check and its results' label are built from this, so
    `--set method.ilad.iterations=150` in a sweep of `rl ilad` leaves the RL jobs identical to a
    plain RL run (reused, and in the same leaderboard row), and moving a setting between a
    method's section and `[methods]` changes no hash."""
    out = copy.deepcopy({k: v for k, v in prof.items() if k not in ("method", "overrides", SHARED_METHOD_SECTION)})
    section = method_section(prof, method, fields)
    out["method"] = {method: section} if section or method in prof.get("method", {}) else {}

    def mine(o: str) -> bool:
        parts = setting_path(o)
        if parts[0] == "method":
            return len(parts) > 1 and parts[1] == method
        if parts[0] == SHARED_METHOD_SECTION:
            return len(parts) > 1 and parts[1] in fields
        return True

    out["overrides"] = [o for o in prof.get("overrides", []) if mine(o)]
    return out


#: Settings that change how a job runs but not its result: left out of the config hash
#: (`harness.job`) and of result labels (`profile_label`). Not `harness.torch_threads`: another
#: thread count changes results (`harness.common.HASHED_AWAY_FROM`).
NOT_HASHED: dict[str, tuple[str, ...]] = {
    "harness": ("progress_every_s", "keep_checkpoints", "cores_per_job", "test_every"),
    "demos": ("workers",),
    "task": ("rollout",),
}


def is_demo_setting(item: str) -> bool:
    """Whether override `section.key=value` sets the `[demos]` section (`demos.lam=100`): it changes
    nothing of a method that learns from no demos, which is hashed without it."""
    return setting_path(item)[0] == "demos"


def changes_results(item: str) -> bool:
    """Whether override `section.key=value` can change a result (False for `NOT_HASHED` settings)."""
    parts = setting_path(item)
    return not (len(parts) == 2 and parts[1] in NOT_HASHED.get(parts[0], ()))


def profile_label(name: str, overrides: Sequence[str] = (), in_label: Sequence[str] = ()) -> str:
    """How results name their settings: the profile, plus the overrides that can change a result
    (`quick + demos.num=20 method.rl.iterations=25`), so changed settings are never hidden; an
    override of how a job runs (`harness.cores_per_job=1`, `NOT_HASHED`) is left out, so a row
    run with it is the same row as one run without, and so are `in_label`, the overrides the
    row label already shows (`harness.job.overrides_in_label`: "ILAD (T=50, lambda0'=0)")."""
    shown = label_overrides(overrides, in_label)
    return name if not shown else f"{name} + {' '.join(shown)}"


def label_overrides(overrides: Sequence[str], in_label: Sequence[str] = ()) -> list[str]:
    """The overrides `profile_label` shows after " + ": those that can change a result
    (`changes_results`) and that the row label does not already show (`in_label`)."""
    return [o for o in overrides if changes_results(o) and o not in in_label]


def parse_value(text: str) -> Any:
    """Parse an override value as a TOML value (`3`, `0.5`, `true`, `"x"`, `[1, 2]`); anything
    that is not valid TOML is taken as a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_override(prof: dict[str, Any], item: str) -> None:
    """Apply one `section.key=value` (or `method.<name>.key=value`) override to `prof` in place."""
    key, sep, raw = item.partition("=")
    parts = setting_path(item)
    if not sep or len(parts) < 2 or not all(parts):
        raise IladBenchError(f"bad override {item!r}; expected section.key=value, e.g. harness.eval_trials=20")
    value = parse_value(raw.strip())
    section = parts[0]
    if section == "method":
        if len(parts) != 3:
            raise IladBenchError(f"bad override {item!r}; method fields are set as method.<name>.<field>=value")
        table = prof["method"].setdefault(parts[1], {})
        field = parts[2]
        if field in table:
            value = _coerce(value, table[field], item)
        table[field] = value
        return
    if section == SHARED_METHOD_SECTION:
        if len(parts) != 2:
            raise IladBenchError(f"bad override {item!r}; settings of every method are set as methods.<field>=value")
        field = parts[1]
        shared = prof.setdefault(SHARED_METHOD_SECTION, {})
        if field in shared:
            value = _coerce(value, shared[field], item)
        shared[field] = value
        for table in prof["method"].values():  # the command line wins over the methods' own sections
            if field in table:
                table[field] = _coerce(value, table[field], item)
        return
    if section not in HARNESS_SECTIONS or len(parts) != 2:
        valid = ", ".join(f"{s}.<key>" for s in HARNESS_SECTIONS) + ", method.<name>.<field>, methods.<field>"
        raise IladBenchError(f"unknown setting {key!r}; valid forms: {valid}")
    table = prof[section]
    field = parts[1]
    if field not in table:
        raise IladBenchError(
            f"unknown setting {key!r}; valid keys of [{section}]: {', '.join(sorted(table))}"
        )
    table[field] = _coerce(value, table[field], item)


def _coerce(value: Any, current: Any, item: str) -> Any:
    """Check `value` against the type of the value it replaces (an int may replace a float)."""
    if isinstance(current, bool):
        ok = isinstance(value, bool)
    elif isinstance(current, float):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        value = float(value) if ok else value
    elif isinstance(current, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:
        ok = isinstance(value, type(current))
    if not ok:
        raise IladBenchError(
            f"override {item!r}: expected {type(current).__name__} (like {current!r}), got {value!r}"
        )
    return value


def method_config(config_cls: type, prof: dict[str, Any], method: str) -> Any:
    """Build the method's typed config from the dataclass defaults, then `[methods]` (its fields
    only), then `[method.<name>]`.

    Unknown fields raise IladBenchError listing the dataclass's fields; values are checked
    against the default's type when there is one, list and tuple fields element by element
    against the field's annotation (`pointnet_widths = [16, "a"]` is refused); an error of the
    config's own `__post_init__` is named as the setting (`method_setting_error`).
    """
    if not dataclasses.is_dataclass(config_cls):
        raise IladBenchError(f"method {method!r}: config_cls {config_cls!r} is not a dataclass")
    fields = {f.name: f for f in dataclasses.fields(config_cls)}
    values = method_section(prof, method, fields)
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise IladBenchError(
            f"unknown field(s) {', '.join(unknown)} for method {method!r}; its fields: {', '.join(sorted(fields))}"
        )
    defaults = config_cls()
    try:
        hints = typing.get_type_hints(config_cls)
    except Exception:  # noqa: BLE001 - a plugin's annotation that does not resolve: checked by the defaults only
        hints = {}
    for k, v in list(values.items()):
        current = getattr(defaults, k)
        item = f"method.{method}.{k}={v!r}"
        if isinstance(current, (bool, int, float, str)):
            values[k] = _coerce(v, current, item)
        elif typing.get_origin(hints.get(k)) in (tuple, list, collections.abc.Sequence):
            values[k] = _coerce_sequence(v, hints[k], current, item)
        elif isinstance(current, tuple) and isinstance(v, list):
            values[k] = tuple(v)
    try:
        return dataclasses.replace(defaults, **values)
    except IladBenchError as e:  # the config's own __post_init__ checks
        raise method_setting_error(method, defaults, e) from None


def method_setting_error(method: str, cfg: Any, error: IladBenchError) -> IladBenchError:
    """`error` from the config of `method` named as a setting: "iterations=-3: ..." becomes
    "method.rl.iterations=-3: ..." (a message that starts with a field of `cfg`), anything else
    "method 'rl': ..."."""
    msg = str(error)
    m = re.match(r"(\w+)=", msg)
    fields = {f.name for f in dataclasses.fields(cfg)} if dataclasses.is_dataclass(cfg) else set()
    return IladBenchError(f"method.{method}.{msg}" if m and m.group(1) in fields else f"method {method!r}: {msg}")


_ELEMENT_TYPES = {bool: "bool", int: "int", float: "float", str: "str"}


def _coerce_sequence(value: Any, hint: Any, current: Any, item: str) -> Any:
    """Check a list value against a field annotated `tuple[int, ...]`, `tuple[float, float]`,
    `list[str]`, ...: a list whose elements have the annotated types (an int may stand for a
    float); a tuple for a tuple field. Elements of other annotated types are not checked."""
    args = typing.get_args(hint)
    fixed = typing.get_origin(hint) is tuple and bool(args) and args[-1] is not Ellipsis
    elem = None if fixed or not args else args[0]
    if fixed:
        expected = f"a list of {len(args)} ({', '.join(_ELEMENT_TYPES.get(a, 'any') for a in args)})"
    else:
        expected = f"a list of {_ELEMENT_TYPES[elem]}" if elem in _ELEMENT_TYPES else "a list"
    like = f" (like {list(current)!r})" if isinstance(current, (list, tuple)) else ""
    if not isinstance(value, (list, tuple)) or (fixed and len(value) != len(args)):
        raise IladBenchError(f"{item}: expected {expected}{like}")
    out = []
    for i, (x, t) in enumerate(zip(value, list(args) if fixed else [elem] * len(value))):
        if t in _ELEMENT_TYPES:
            try:
                x = _coerce(x, t(), item)
            except IladBenchError:
                raise IladBenchError(f"{item}: expected {expected}{like}; element {i + 1} is {x!r}") from None
        out.append(x)
    return tuple(out) if typing.get_origin(hint) is tuple or isinstance(current, tuple) else out
