"""The method registry: every entry point in the group `ilad_bench.methods` (docs/architecture.md,
"Methods"; docs/plugins.md).

The built-in methods register through the project's own pyproject.toml exactly like a third-party
package does. Loading is lazy (a plugin is imported only when listed or used); a plugin that fails
to import, or that is not a `MethodSpec` of its own name, is reported by name with its error and
does not break the others; a third-party plugin may not take a built-in name.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata as md

from ilad_bench.api import MethodSpec
from ilad_bench.errors import IladBenchError, unknown_choice

GROUP = "ilad_bench.methods"
BUILTIN_DIST = "ilad-bench"


@dataclasses.dataclass(frozen=True)
class MethodEntry:
    """One registered method as `ilad-bench methods` lists it."""

    name: str
    dist: str
    """Distribution (package) that registers it."""
    version: str
    summary: str
    """`MethodSpec.summary`; empty when it failed to load."""
    error: str | None
    """Why it cannot be used (import failure, bad object, name clash); None when fine."""
    target: str = ""
    """The entry point's "module:object"."""


def _canon(dist: str) -> str:
    return dist.lower().replace("_", "-")


def _entry_points() -> list[tuple[md.EntryPoint, str, str]]:
    """(entry point, distribution, version) of the group, deduplicated, built-ins first."""
    seen: set[tuple[str, str, str]] = set()
    out: list[tuple[md.EntryPoint, str, str]] = []
    for ep in md.entry_points(group=GROUP):
        dist = ep.dist.name if ep.dist is not None else "?"
        version = ep.dist.version if ep.dist is not None else "?"
        key = (ep.name, ep.value, _canon(dist))
        if key in seen:
            continue
        seen.add(key)
        out.append((ep, dist, version))
    out.sort(key=lambda e: (_canon(e[1]) != BUILTIN_DIST, e[0].name, _canon(e[1])))
    return out


def _resolve(ep: md.EntryPoint) -> tuple[MethodSpec | None, str | None]:
    """Load an entry point; (spec, None) or (None, error message)."""
    try:
        obj = ep.load()
    except Exception as e:  # noqa: BLE001 - a broken plugin must not break the others
        return None, f"import failed: {type(e).__name__}: {e}"
    if not isinstance(obj, MethodSpec):
        return None, f"{ep.value} is a {type(obj).__name__}, not an ilad_bench.api.MethodSpec"
    if obj.name != ep.name:
        return None, f"{ep.value} is named {obj.name!r} but registered as {ep.name!r}; make them equal"
    return obj, None


def _scan(load: bool) -> dict[str, tuple[MethodEntry, md.EntryPoint | None, MethodSpec | None]]:
    entries: dict[str, tuple[MethodEntry, md.EntryPoint | None, MethodSpec | None]] = {}
    for ep, dist, version in _entry_points():
        if ep.name in entries:
            owner = entries[ep.name][0]
            kind = "a built-in method" if _canon(owner.dist) == BUILTIN_DIST else f"{owner.dist}'s method"
            key = f"{ep.name} ({dist})"
            entries[key] = (
                MethodEntry(key, dist, version, "", f"name {ep.name!r} is already taken by {kind}; register the plugin under another name", ep.value),
                None,
                None,
            )
            continue
        spec, err = _resolve(ep) if load else (None, None)
        entries[ep.name] = (MethodEntry(ep.name, dist, version, spec.summary if spec else "", err, ep.value), ep, spec)
    return entries


def available() -> dict[str, MethodEntry]:
    """Every method registered in the entry-point group, loaded to read its summary; failures and
    name clashes appear with `error` set (a clashing plugin is listed as "name (dist)")."""
    return {name: e for name, (e, _, _) in _scan(load=True).items()}


def load_method(name: str) -> MethodSpec:
    """The `MethodSpec` registered as `name` (only that plugin is imported)."""
    entries = _scan(load=False)
    if name not in entries or entries[name][1] is None:
        raise unknown_choice("method", name, [n for n, (_, ep, _) in entries.items() if ep is not None])
    entry, ep, _ = entries[name]
    spec, err = _resolve(ep)  # type: ignore[arg-type]
    if spec is None:
        raise IladBenchError(f"method {name!r} from {entry.dist} {entry.version} cannot be loaded: {err}; fix or uninstall that package")
    return spec
