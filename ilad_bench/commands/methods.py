"""`ilad-bench methods`: list the method plugins (entry-point group `ilad_bench.methods`)."""

from __future__ import annotations

import dataclasses
import json

import tyro

from ilad_bench.methods import available


@dataclasses.dataclass
class MethodsConfig:
    """List every registered method with its distribution, version and one-line summary; plugins
    that fail to load are listed by name with their error."""

    json: bool = False
    """Print the listing as JSON."""


def main(argv: list[str]) -> int:
    """Print the method listing (plugins that failed to load are listed with their error)."""
    cfg = tyro.cli(MethodsConfig, args=argv, prog="ilad-bench methods")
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
    return 0
