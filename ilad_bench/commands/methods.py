"""`ilad-bench methods`: list the method plugins (entry-point group `ilad_bench.methods`);
`ilad-bench methods NAME`: one method's config fields (type, default, docstring) and what each
shipped profile sets for it."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import json
import textwrap
import typing
from typing import Annotated, Any

import tyro

from ilad_bench.methods import available


@dataclasses.dataclass
class MethodsConfig:
    """List every registered method with its distribution, version and one-line summary; plugins
    that fail to load are listed by name with their error. With NAME (a registered name, or
    "module:object" like `--method`), show that method's config: every field with its type,
    default and docstring, and the values the shipped profiles' `[method.NAME]` sections set."""

    name: Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="NAME")] = ""
    """A method to describe (registered name or "module:object"); omit to list all."""
    json: bool = False
    """Print the listing (or the method's description) as JSON."""


def field_docstrings(cls: type) -> dict[str, str]:
    """{field: docstring} of a dataclass, read from the string literal under each annotated
    attribute in the source of `cls` and its bases (a subclass's docstring wins; a field
    redeclared without one keeps its base's). Classes without source are skipped."""
    docs: dict[str, str] = {}
    for klass in reversed(inspect.getmro(cls)):
        if klass is object:
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError, SyntaxError):
            continue
        node = next((n for n in tree.body if isinstance(n, ast.ClassDef)), None)
        if node is None:
            continue
        for stmt, nxt in zip(node.body, node.body[1:]):
            if (isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name)
                    and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str)):
                docs[stmt.target.id] = inspect.cleandoc(nxt.value.value)
    return docs


def _type_text(f: dataclasses.Field, hints: dict[str, Any]) -> str:
    if isinstance(f.type, str):  # `from __future__ import annotations`: the source text
        return f.type
    t = hints.get(f.name, f.type)
    if isinstance(t, type) and not typing.get_args(t):
        return t.__name__
    return str(t).replace("typing.", "")


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        return f.default_factory()  # type: ignore[misc]
    return dataclasses.MISSING


def config_fields(config_cls: type) -> list[dict[str, Any]]:
    """[{name, type, default, doc}] of a method's config dataclass, in field order (`default` is
    `dataclasses.MISSING` for a required field; `doc` is "" without a docstring)."""
    try:
        hints = typing.get_type_hints(config_cls)
    except Exception:  # noqa: BLE001 - a plugin's annotation that does not resolve: shown as written
        hints = {}
    docs = field_docstrings(config_cls)
    return [{"name": f.name, "type": _type_text(f, hints), "default": _default(f), "doc": docs.get(f.name, "")}
            for f in dataclasses.fields(config_cls) if f.init]


def _profile_sections(method: str, fields: set[str]) -> dict[str, dict[str, Any] | None]:
    """{profile: the method's settings in it (`profiles.method_section`: its `[method.<method>]`
    section over the `[methods]` keys among its config `fields`; None: neither)} for the shipped
    profiles; a `num_demos` field shows the profile's `demos.num`, which the harness sets it from."""
    from ilad_bench.profiles import available_profiles, load_profile, method_section

    out: dict[str, dict[str, Any] | None] = {}
    for p in available_profiles():
        prof = load_profile(p)
        section = method_section(prof, method, fields) or None
        if section is not None and "num_demos" in fields:
            section["num_demos"] = int(prof["demos"]["num"])
        out[p] = section
    return out


def _jsonable(v: Any) -> Any:
    if v is dataclasses.MISSING:
        return None
    if isinstance(v, tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, (bool, int, float, str, type(None), list, dict)):
        return v
    return repr(v)


def describe(ref: str) -> dict[str, Any]:
    """What `ilad-bench methods NAME` prints, as data."""
    from ilad_bench.harness.job import resolve_method

    spec = resolve_method(ref)
    entry = available().get(ref) if ":" not in ref else None
    cls = spec.config_cls
    fields = config_fields(cls) if dataclasses.is_dataclass(cls) else []
    try:
        cfg = cls()
        needs, variant = bool(spec.needs_demos(cfg)), spec.variant(cfg)
    except Exception as e:  # noqa: BLE001 - a config without defaults, or a failing hook: say so
        needs, variant = None, f"(cannot build the default config: {type(e).__name__}: {e})"
    return {
        "name": spec.name,
        "ref": ref,
        "dist": entry.dist if entry else None,
        "version": entry.version if entry else None,
        "target": entry.target if entry else ref,
        "summary": spec.summary,
        "config": f"{cls.__module__}.{cls.__qualname__}",
        "config_doc": inspect.cleandoc(cls.__doc__ or "") if not (cls.__doc__ or "").startswith(cls.__name__ + "(") else "",
        "needs_demos": needs,
        "variant": variant,
        "fields": fields,
        "profiles": _profile_sections(spec.name, {f["name"] for f in fields}),
    }


def _print_description(d: dict[str, Any]) -> None:
    name = d["name"]
    origin = f"{d['dist']} {d['version']}, {d['target']}" if d["dist"] else d["target"]
    print(f"{name} ({origin})")
    print(f"  {d['summary']}")
    print(f"needs demos (default config): {'?' if d['needs_demos'] is None else ('yes' if d['needs_demos'] else 'no')}"
          + (f"; variant label: {d['variant']}" if d["variant"] else ""))
    print(f"\nconfig {d['config']}")
    if d["config_doc"]:
        print(textwrap.indent(textwrap.fill(" ".join(d["config_doc"].split()), 96), "  "))
    print(f"\nfields (profile key [method.{name}] FIELD = VALUE; command line --set method.{name}.FIELD=VALUE):")
    for f in d["fields"]:
        default = "(required)" if f["default"] is dataclasses.MISSING else f"= {f['default']!r}"
        print(f"  {f['name']}: {f['type']} {default}")
        if f["doc"]:
            print(textwrap.indent(textwrap.fill(" ".join(f["doc"].split()), 92), "      "))
    print(f"\nprofiles (their [methods] keys that are fields above, under [method.{name}]; none: the defaults above):")
    width = max((len(p) for p in d["profiles"]), default=0)
    for p, section in d["profiles"].items():
        text = "no settings: the defaults" if section is None else " ".join(f"{k}={v!r}" for k, v in section.items())
        print(f"  {p.ljust(width)}  {text}")


def main(argv: list[str]) -> int:
    """Print the method listing (plugins that failed to load are listed with their error), or
    one method's description."""
    cfg = tyro.cli(MethodsConfig, args=argv, prog="ilad-bench methods")
    if cfg.name:
        d = describe(cfg.name)
        if cfg.json:
            out = {**d, "fields": [{**f, "default": _jsonable(f["default"])} for f in d["fields"]]}
            print(json.dumps(out, indent=2, default=repr))
        else:
            _print_description(d)
        return 0
    entries = available()
    if cfg.json:
        print(json.dumps([dataclasses.asdict(e) for e in entries.values()], indent=2))
    else:
        if not entries:
            print("no methods registered (is ilad-bench installed? `pip install -e .`)")
        width = max((len(n) for n in entries), default=4)
        for name, e in entries.items():
            line = f"{name.ljust(width)}  {e.dist} {e.version}  "
            print(line + (e.summary if e.error is None else f"ERROR: {e.error}"))
        print("\n`ilad-bench methods NAME` shows a method's config fields, defaults and profile settings.")
    return 0
