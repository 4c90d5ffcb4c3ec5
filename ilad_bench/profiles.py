"""Profiles: named sets of run settings (`ilad_bench/profiles/{smoke,quick,paper}.toml`).

A profile is data. Sections `[task]`, `[demos]` and `[harness]` are read by the harness,
`[method.<name>]` by the method's config dataclass (see `method_config`). Any field can be
overridden from the command line with `--set section.key=value`
(`--set method.ilad.joint_learning_interval=20`);
overrides are parsed as TOML values and must keep the type of the field they replace.
"""

from __future__ import annotations

import copy
import dataclasses
import tomllib
from pathlib import Path
from typing import Any, Sequence

from ilad_bench.errors import IladBenchError

PROFILES_DIR = Path(__file__).resolve().parent / "profiles"

#: Sections owned by the harness; their keys are checked strictly.
HARNESS_SECTIONS = ("task", "demos", "harness")


def available_profiles() -> list[str]:
    """Names of the profiles shipped with the suite."""
    return sorted(p.stem for p in PROFILES_DIR.glob("*.toml"))


def load_profile(name: str, overrides: Sequence[str] = ()) -> dict[str, Any]:
    """Load profile `name` (or a path to a .toml file) and apply `section.key=value` overrides.

    Raises IladBenchError for an unknown profile, an unknown section or key (listing the valid
    ones) or a value of the wrong type. The result has every harness section and a `method`
    table (possibly empty); `profile` holds the profile's name and `overrides` the overrides.
    """
    path = Path(name)
    if path.suffix != ".toml":
        path = PROFILES_DIR / f"{name}.toml"
    if not path.is_file():
        raise IladBenchError(f"unknown profile {name!r}; known profiles: {', '.join(available_profiles())}")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise IladBenchError(f"profile {path} is not valid TOML: {e}") from e
    for section in HARNESS_SECTIONS:
        if not isinstance(data.get(section), dict):
            raise IladBenchError(f"profile {path} has no [{section}] section")
    data.setdefault("method", {})
    prof = copy.deepcopy(data)
    prof["profile"] = path.stem
    for item in overrides:
        apply_override(prof, item)
    prof["overrides"] = [o.strip() for o in overrides]
    return prof


def for_method(prof: dict[str, Any], method: str) -> dict[str, Any]:
    """The part of a resolved profile that one method's jobs see: the harness sections, the
    method's own `[method.<name>]` section, and the overrides outside other methods' sections.

    A job's config hash, its run folder's check and its results' label are built from this, so
    `--set method.ilad.iterations=150` in a sweep of `rl ilad` leaves the RL jobs identical to a
    plain RL run (reused, and in the same leaderboard row)."""
    out = copy.deepcopy({k: v for k, v in prof.items() if k not in ("method", "overrides")})
    out["method"] = {method: copy.deepcopy(prof["method"][method])} if method in prof.get("method", {}) else {}
    out["overrides"] = [o for o in prof.get("overrides", [])
                        if not o.startswith("method.") or o.startswith(f"method.{method}.")]
    return out


def profile_label(name: str, overrides: Sequence[str] = ()) -> str:
    """How results name their settings: the profile, plus the overrides when there are any
    (`quick + demos.num=20 method.rl.iterations=25`), so changed settings are never hidden."""
    return name if not overrides else f"{name} + {' '.join(overrides)}"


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
    parts = key.strip().split(".")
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
    if section not in HARNESS_SECTIONS or len(parts) != 2:
        valid = ", ".join(f"{s}.<key>" for s in HARNESS_SECTIONS) + ", method.<name>.<field>"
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
    """Build the method's typed config from the dataclass defaults and `[method.<name>]`.

    Unknown fields raise IladBenchError listing the dataclass's fields; values are checked
    against the default's type when there is one.
    """
    values = dict(prof.get("method", {}).get(method, {}))
    if not dataclasses.is_dataclass(config_cls):
        raise IladBenchError(f"method {method!r}: config_cls {config_cls!r} is not a dataclass")
    fields = {f.name: f for f in dataclasses.fields(config_cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise IladBenchError(
            f"unknown field(s) {', '.join(unknown)} for method {method!r}; its fields: {', '.join(sorted(fields))}"
        )
    defaults = config_cls()
    for k, v in list(values.items()):
        current = getattr(defaults, k)
        if isinstance(current, (bool, int, float, str)):
            values[k] = _coerce(v, current, f"method.{method}.{k}={v!r}")
        elif isinstance(current, tuple) and isinstance(v, list):
            values[k] = tuple(v)
    return dataclasses.replace(defaults, **values)
