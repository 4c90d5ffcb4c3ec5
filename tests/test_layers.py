"""Layers (issue 14, docs/architecture.md "Layers"): imports point down the data order
assets -> tasks -> demos -> learning -> harness -> commands, never up, and no two modules
import each other, directly or round a longer circle.

The sources are parsed, not imported: every `import` and `from ... import` of the suite's own
modules counts, at the top of a module or inside a function (a lazy import is still a
dependency). `tasks/` and `baselines/` are the packages `ilad_bench.tasks` and
`ilad_bench.baselines` (pyproject.toml's package-dir). The "module:function" strings of the
command tables (`ilad_bench.cli.COMMANDS`, `ilad_bench.commands.bench.BENCHMARKS`) are imports
too for the layer rule; they are left out of the cycle check, since the commands they name
import the dispatcher that names them (resolved when a command runs, never at import)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: package -> its source folder (pyproject.toml, [tool.setuptools] package-dir)
SOURCES = {"ilad_bench": ROOT / "ilad_bench", "ilad_bench.tasks": ROOT / "tasks", "ilad_bench.baselines": ROOT / "baselines"}

#: Layer of each top-level part of the suite (`ilad_bench.X`, or the package itself). A module
#: may import its own layer and those below, never one above. Every module must have a layer.
LAYERS: dict[str, int] = {
    # 0: shared low-level modules: no suite imports beyond this layer
    "ilad_bench": 0,  # the package's __init__ (a docstring and the version)
    "ilad_bench.errors": 0,
    "ilad_bench.io": 0,
    "ilad_bench.paths": 0,
    "ilad_bench.procs": 0,
    "ilad_bench.stats": 0,
    "ilad_bench.api": 0,
    "ilad_bench.devices": 0,
    "ilad_bench.checkpoints": 0,
    "ilad_bench.numerics": 0,
    # 1-4: the data order
    "ilad_bench.assets": 1,
    "ilad_bench.tasks": 2,
    "ilad_bench.demos": 3,
    "ilad_bench.learning": 4,
    # 5: running methods: the harness, the method registry and its plugins, the profiles
    "ilad_bench.harness": 5,
    "ilad_bench.methods": 5,
    "ilad_bench.baselines": 5,
    "ilad_bench.profiles": 5,
    # 6: entry points: the CLI, its commands, the benchmarks and GPU checks
    "ilad_bench.cli": 6,
    "ilad_bench.commands": 6,
    "ilad_bench.bench": 6,
}

TARGET_RE = re.compile(r"^(ilad_bench(?:\.\w+)+):\w+$")


def modules() -> dict[str, Path]:
    """Module name -> source file, for every module of the suite."""
    out: dict[str, Path] = {}
    for pkg, folder in SOURCES.items():
        for path in sorted(folder.rglob("*.py")):
            parts = list(path.relative_to(folder).with_suffix("").parts)
            if any(p.startswith(".") or p == "__pycache__" for p in parts):
                continue
            if pkg == "ilad_bench" and parts and f"ilad_bench.{parts[0]}" in SOURCES:
                continue  # mapped elsewhere
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join([pkg, *parts])] = path
    return out


def _known(name: str, mods: dict[str, Path]) -> str | None:
    """The longest prefix of `name` that is a module of the suite."""
    while name and name not in mods:
        name = name.rpartition(".")[0]
    return name or None


def imports_of(name: str, path: Path, mods: dict[str, Path]) -> tuple[set[str], set[str]]:
    """(imported modules, modules named by "module:function" strings) of one module."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    is_pkg = path.name == "__init__.py"
    found: set[str | None] = set()
    strings: set[str | None] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(_known(a.name, mods) for a in node.names if a.name.split(".")[0] == "ilad_bench")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                src = ".".join(base + ([node.module] if node.module else []))
            else:
                src = node.module or ""
            if src.split(".")[0] != "ilad_bench":
                continue
            for a in node.names:  # `from pkg import submodule` imports the submodule
                found.add(f"{src}.{a.name}" if f"{src}.{a.name}" in mods else _known(src, mods))
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and (m := TARGET_RE.match(node.value)):
            strings.add(_known(m.group(1), mods))
    return {m for m in found if m and m != name}, {m for m in strings if m and m != name}


def graph() -> tuple[dict[str, set[str]], dict[str, set[str]]]:
    mods = modules()
    imports, strings = {}, {}
    for name, path in mods.items():
        imports[name], strings[name] = imports_of(name, path, mods)
    return imports, strings


def layer_of(module: str) -> int:
    parts = module.split(".")
    key = ".".join(parts[:2])
    assert key in LAYERS, f"{module} has no layer: add {key!r} to LAYERS in tests/test_layers.py (and docs/architecture.md)"
    return LAYERS[key]


def upward(imports: dict[str, set[str]]) -> list[str]:
    return sorted(f"{m} (layer {layer_of(m)}) imports {t} (layer {layer_of(t)})"
                  for m, targets in imports.items() for t in targets if layer_of(t) > layer_of(m))


def cycles(imports: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each as a sorted
    list; empty when the import graph has no cycle."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(imports.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(imports):
        if v not in index:
            visit(v)
    return out


def test_every_module_has_a_layer() -> None:
    for name in modules():
        layer_of(name)


def test_the_graph_sees_the_suite() -> None:
    """The parser finds what is there: a top-level import, a function-level one, a
    `from pkg import submodule` and a command table's string target."""
    imports, strings = graph()
    assert "ilad_bench.errors" in imports["ilad_bench.cli"]
    assert "ilad_bench.tasks.resting" in imports["ilad_bench.demos.sim"]  # inside a function (rest_index_of)
    assert "ilad_bench.paths" in imports["ilad_bench.commands.doctor"]  # from ilad_bench import paths
    assert "ilad_bench.commands.doctor" in strings["ilad_bench.cli"]
    assert "ilad_bench.bench.env" in strings["ilad_bench.commands.bench"]


def test_no_import_points_up_the_layers() -> None:
    imports, strings = graph()
    bad = upward(imports) + [f"{line} (a 'module:function' string)" for line in upward(strings)]
    assert not bad, "imports pointing up the layers (docs/architecture.md, \"Layers\"):\n  " + "\n  ".join(bad)


def test_no_import_cycle() -> None:
    imports, _ = graph()
    found = cycles(imports)
    assert not found, "modules importing each other (directly or round a circle):\n  " + "\n  ".join(" <-> ".join(c) for c in found)


@pytest.mark.parametrize("case", ["upward", "cycle"])
def test_the_checks_can_fail(case: str) -> None:
    """The checks catch what they are for, on a copy of the graph with one bad import added."""
    imports, _ = graph()
    imports = {k: set(v) for k, v in imports.items()}
    if case == "upward":
        imports["ilad_bench.tasks.relocate"].add("ilad_bench.commands.doctor")
        assert "ilad_bench.tasks.relocate (layer 2) imports ilad_bench.commands.doctor (layer 6)" in upward(imports)
    else:
        imports["ilad_bench.errors"].add("ilad_bench.io")
        imports["ilad_bench.io"].add("ilad_bench.errors")
        assert ["ilad_bench.errors", "ilad_bench.io"] in cycles(imports)
