"""pyproject lists every package, so a non-editable install ships all of them."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_every_package_dir_is_listed() -> None:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    mapping = {v: k for k, v in cfg["package-dir"].items()}
    found = set()
    for top_dir, top_pkg in mapping.items():
        for init in (ROOT / top_dir).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / top_dir)
            parts = [p for p in rel.parts]
            if any(p.startswith(".") or p == "__pycache__" for p in parts):
                continue
            found.add(".".join([top_pkg, *parts]))
    missing = found - listed
    assert not missing, f"add to [tool.setuptools] packages in pyproject.toml: {sorted(missing)}"
