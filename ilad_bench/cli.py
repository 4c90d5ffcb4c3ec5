"""The `ilad-bench` command: one tool, one subcommand per job.

Subcommands are named here, explicitly, as "module:function" targets that are imported only
when used, so `ilad-bench --help` and every command start fast. Each target takes the remaining
argv and parses it with tyro, whose help text comes from the config dataclass docstrings.
"""

from __future__ import annotations

import importlib
import sys
from typing import Any, Callable, Sequence

from ilad_bench.errors import IladBenchError

#: name -> (target, one-line summary). The summary is shown by `ilad-bench --help`.
COMMANDS: dict[str, tuple[str, str]] = {
    "doctor": ("ilad_bench.commands.doctor:main", "Versions, render/CUDA devices and the asset cache."),
    "assets": ("ilad_bench.commands.assets:main", "Build, list, preview and import the object sets."),
    "tasks": ("ilad_bench.commands.tasks:main", "List the relocate tasks; render a rollout."),
    "grasps": ("ilad_bench.commands.grasps:main", "Synthesize, learn and preview grasp affordances."),
    "demos": ("ilad_bench.commands.demos:main", "Generate, inspect and render demonstration datasets."),
    "methods": ("ilad_bench.commands.methods:main", "List the method plugins; `methods NAME`: one method's config fields."),
    "run": ("ilad_bench.commands.run:main", "Train and evaluate methods over categories and seeds."),
    "eval": ("ilad_bench.commands.eval:main", "Re-evaluate a run's checkpoint, optionally with a video."),
    "table": ("ilad_bench.commands.table:main", "Print the paper's tables from finished runs."),
    "plot": ("ilad_bench.commands.plot:main", "Plot learning curves from runs."),
    "leaderboard": ("ilad_bench.commands.leaderboard:main", "Add runs to the leaderboard; regenerate its table."),
    "bench": ("ilad_bench.commands.bench:main", "Measure speed and memory of the suite's parts."),
}


def merge_repeated(argv: Sequence[str], flags: Sequence[str]) -> list[str]:
    """Join repeated multi-value options into one: `--set a=1 --set b=2` becomes `--set a=1 b=2`
    (argparse, under tyro, would keep only the last occurrence and drop the rest without a word).
    The values of every occurrence of a flag in `flags` (also `--flag=value`) go, in order, to its
    first occurrence; a value is every token up to the next one that starts with `--`."""
    argv = list(argv)
    values: dict[str, list[str]] = {}
    rest: list[str | tuple[str]] = []  # tuple(flag) marks where a merged flag goes
    i = 0
    while i < len(argv):
        tok = argv[i]
        flag, eq, inline = tok.partition("=")
        if tok == "--":
            rest.extend(argv[i:])
            break
        if flag in flags:
            if flag not in values:
                values[flag] = []
                rest.append((flag,))
            if eq:
                values[flag].append(inline)
            i += 1
            while i < len(argv) and not argv[i].startswith("--"):
                values[flag].append(argv[i])
                i += 1
            continue
        rest.append(tok)
        i += 1
    out: list[str] = []
    for tok in rest:
        out.extend([tok[0], *values[tok[0]]] if isinstance(tok, tuple) else [tok])
    return out


def resolve(target: str) -> Callable[[list[str]], int | None]:
    """Import a "module:function" target."""
    module_name, _, attr = target.partition(":")
    return getattr(importlib.import_module(module_name), attr)


def dispatch(prog: str, commands: dict[str, tuple[str, str]], argv: Sequence[str], doc: str = "") -> int:
    """Run the subcommand named by argv[0] from `commands`, or print the listing."""
    argv = list(argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(f"usage: {prog} COMMAND [ARGS...]\n")
        if doc:
            print(doc.strip() + "\n")
        print("commands:")
        width = max(len(n) for n in commands)
        for name, (_, summary) in commands.items():
            print(f"  {name.ljust(width)}  {summary}")
        print(f"\nRun `{prog} COMMAND --help` for a command's options.")
        return 0
    name = argv[0]
    if name not in commands:
        known = ", ".join(commands)
        print(f"error: unknown command {name!r} for {prog}; known: {known}", file=sys.stderr)
        return 2
    fn = resolve(commands[name][0])
    result = fn(argv[1:])
    return int(result or 0)


def run_subcommand(prog: str, subcommands: dict[str, tuple[type, Callable[[Any], int]]], argv: Sequence[str], doc: str | None = None) -> int:
    """Parse `prog SUBCOMMAND ...` with tyro, one config dataclass per subcommand, and call the
    subcommand's function with the parsed config. `subcommands` maps a name to (config class,
    function)."""
    import tyro

    cfg = tyro.extras.subcommand_cli_from_dict({k: v[0] for k, v in subcommands.items()}, prog=prog, description=doc, args=list(argv))
    for cls, fn in subcommands.values():
        if isinstance(cfg, cls):
            return int(fn(cfg) or 0)
    raise IladBenchError(f"unhandled subcommand {type(cfg).__name__} of {prog}")  # pragma: no cover


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `ilad-bench` console script."""
    argv = sys.argv[1:] if argv is None else list(argv)
    from ilad_bench.numerics import pin_cpu_numerics

    pin_cpu_numerics()  # before torch's first CPU op: the same bytes on AVX2 and AVX-512 machines
    try:
        code = dispatch("ilad-bench", COMMANDS, argv, doc=__doc__.splitlines()[0])
    except IladBenchError as e:
        print(f"error: {e}", file=sys.stderr)
        code = 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        code = 130
    return code


if __name__ == "__main__":
    sys.exit(main())
