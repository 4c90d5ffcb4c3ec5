"""Provenance of a run: git revision (and whether the tree was dirty), versions of the suite, its
dependencies and the method plugin's distribution, the machine, hashes of assets and demos."""

from __future__ import annotations

import importlib.metadata as md
import os
import platform
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Iterable

from ilad_bench import numerics
from ilad_bench.api import MethodSpec
from ilad_bench.io import hash_json, sha256_file
from ilad_bench.paths import REPO_ROOT

DEPENDENCIES = ("ilad-bench", "torch", "mani-skill", "sapien", "numpy", "gymnasium", "coacd", "trimesh", "manifold3d", "scipy", "rliable")


def _version(dist: str) -> str | None:
    try:
        return md.version(dist)
    except md.PackageNotFoundError:
        return None


#: How many uncommitted paths provenance names (the count is always complete).
DIRTY_PATHS_SHOWN = 50


def git_revision(root: Path = REPO_ROOT) -> dict[str, Any]:
    """{"revision": sha or None, "dirty": bool or None, "dirty_paths": the first
    `DIRTY_PATHS_SHOWN` uncommitted or untracked paths (git status), "dirty_count": how many} of
    the suite's checkout; the paths say whether a dirty run changed code or only, say, results."""
    unknown = {"revision": None, "dirty": None, "dirty_paths": None, "dirty_count": None}
    try:
        rev = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
        st = subprocess.run(["git", "-C", str(root), "status", "--porcelain"], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return unknown
    if rev.returncode != 0:
        return unknown
    if st.returncode != 0:
        return {**unknown, "revision": rev.stdout.strip()}
    paths = [line[3:] for line in st.stdout.splitlines() if line.strip()]  # "XY path" (porcelain v1)
    return {"revision": rev.stdout.strip(), "dirty": bool(paths), "dirty_paths": paths[:DIRTY_PATHS_SHOWN],
            "dirty_count": len(paths), "code_sha256": code_sha256(root)}


def code_sha256(root: Path = REPO_ROOT) -> str | None:
    """Hash of the checkout's Python source as it is on disk: every tracked or untracked,
    not ignored `*.py` file (path and content). Independent of commits that change no code (a
    leaderboard commit keeps it); None outside a git checkout. A job compares it at its start
    and its end (`note_code_change`): modules are imported lazily, so an edit during a run
    reaches the code that imports after it."""
    try:
        ls = subprocess.run(["git", "-C", str(root), "ls-files", "-z", "--cached", "--others", "--exclude-standard", "--", "*.py"],
                            capture_output=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    if ls.returncode != 0:
        return None
    names = sorted({n for n in ls.stdout.decode("utf-8", "surrogateescape").split("\0") if n})
    # a tracked file deleted on disk is a change too: it hashes as absent
    return hash_json([(n, sha256_file(root / n) if (root / n).is_file() else None) for n in names])


def plugin_distribution(ref: str, spec: MethodSpec) -> dict[str, Any]:
    """Distribution name and version that provides the method (entry point, or the module)."""
    if ":" not in ref:
        try:
            from ilad_bench.methods import available

            entry = available().get(ref)
            if entry is not None:
                return {"name": getattr(entry, "dist", None), "version": getattr(entry, "version", None)}
        except ImportError:
            pass
    module = getattr(spec.train, "__module__", None)
    top = (module or "").split(".")[0]
    dists = md.packages_distributions().get(top, [])
    if dists:
        return {"name": dists[0], "version": _version(dists[0]), "module": module}
    return {"name": None, "version": None, "module": module}


def cpu_model() -> str:
    """The CPU's model name (Linux /proc/cpuinfo; else what `platform` says, possibly "")."""
    return numerics.cpuinfo_value("model name") or platform.processor()


def machine() -> dict[str, Any]:
    """Host, platform, python, CPU count and model, and the vector instruction set torch
    dispatches to: two machines of one platform can still give different floating-point results
    (measured: the same bottle demo settings gave other dataset bytes on another VM)."""
    import torch

    return {
        "host": socket.gethostname(),
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "cpus": os.cpu_count(),
        "cpu_model": cpu_model(),
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "cpu_simd": numerics.simd_flags(),  # what the machine has; the capability above is what ran (ilad_bench.numerics)
    }


def hash_path(path: Path) -> str:
    """SHA-256 over a file, or over every file below a folder (relative names included); a
    dataset file's sidecars with the same stem (e.g. `.json` beside `.h5`) are included."""
    path = Path(path)
    if path.is_dir():
        files = sorted(p for p in path.rglob("*") if p.is_file() and not p.name.startswith("."))
        return hash_json([(str(p.relative_to(path)), sha256_file(p)) for p in files])
    files = sorted(p for p in path.parent.glob(path.stem + ".*") if p.is_file()) or [path]
    return hash_json([(p.name, sha256_file(p)) for p in files])


def hash_assets(objects: Iterable[Any]) -> dict[str, Any]:
    """Per-object hash of the visual and collision meshes, and one hash over all of them."""
    per = {}
    for o in objects:
        files = [o.visual_mesh, *o.collision_meshes]
        per[o.object_id] = hash_json([sha256_file(f) for f in files])
    return {"objects": per, "sha256": hash_json(per)}


def collect(ref: str, spec: MethodSpec, *, assets: dict[str, Any], demos: dict[str, Any] | None) -> dict[str, Any]:
    """The provenance.json of a run folder."""
    return {
        "git": git_revision(),
        "versions": {d: _version(d) for d in DEPENDENCIES},
        "plugin": {"method": spec.name, "ref": ref, **plugin_distribution(ref, spec)},
        "machine": machine(),
        "assets": assets,
        "demos": demos,
    }


#: What an attempt record (`with_attempts`) keeps of the provenance the attempt ran with.
ATTEMPT_KEYS = ("git", "versions", "machine")


def with_attempts(current: dict[str, Any], previous: dict[str, Any] | None, from_iteration: int | None) -> dict[str, Any]:
    """`current` (what `collect` gives for this attempt) plus `attempts`: one record per attempt
    that trained this run folder, oldest first, this one last: the iteration it started from
    (0: from scratch), when (UTC), and its git record, versions and machine. A resumed run
    (`from_iteration` set) keeps the records of `previous` (the folder's provenance.json before
    this attempt, None when unreadable); a folder from before attempts were recorded turns its one
    record into an attempt whose starting iteration is unknown (None). The top-level record stays
    this attempt's: the code that evaluated the result. A run whose attempts' revisions differ
    was trained by more than one version of the code."""
    earlier: list[dict[str, Any]] = []
    if from_iteration is not None:
        if previous is None:
            earlier = [{"from_iteration": None, "unreadable": True}]
        elif isinstance(previous.get("attempts"), list):
            earlier = list(previous["attempts"])
        else:
            earlier = [{"from_iteration": None, **{k: previous.get(k) for k in ATTEMPT_KEYS}}]
    this = {"from_iteration": int(from_iteration or 0), "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            **{k: current.get(k) for k in ATTEMPT_KEYS}}
    return {**current, "attempts": [*earlier, this]}


def note_code_change(prov: dict[str, Any], now: dict[str, Any]) -> dict[str, Any] | None:
    """`prov` (a job's provenance.json as `with_attempts` wrote it, its last attempt the one
    running) with that attempt's `git_at_end` set to `now` (`git_revision()` at the attempt's end)
    when the suite's Python source changed while the attempt ran (`code_sha256` differs), else
    None (unchanged, or a hash unknown at either end). Such an attempt may have run two versions
    of the code."""
    attempts = prov.get("attempts") or []
    if not attempts:
        raise ValueError("note_code_change needs the provenance with_attempts wrote (no attempts)")
    before, after = (attempts[-1].get("git") or {}).get("code_sha256"), now.get("code_sha256")
    if before is None or after is None or before == after:
        return None
    return {**prov, "attempts": [*attempts[:-1], {**attempts[-1], "git_at_end": now}]}


#: Marks the revision an attempt ended with when its code changed while it ran (`note_code_change`).
EDITED_MARK = "+edited-mid-run"


def revisions(prov: dict[str, Any]) -> list[str]:
    """The git revisions (first 10 characters, "+dirty" when the tree was) a run was trained and
    evaluated with, in attempt order without repeats: its attempts', else its one git record. An
    attempt whose Python source changed while it ran adds its end record's, marked `EDITED_MARK`."""
    records = [r for a in prov.get("attempts") or [] for r in ((a.get("git") or {}, ""), (a.get("git_at_end"), EDITED_MARK))
               if r[0] is not None] or [(prov.get("git") or {}, "")]
    out: list[str] = []
    for g, mark in records:
        rev = (g.get("revision") or "?")[:10] + ("+dirty" if g.get("dirty") else "") + mark
        if rev not in out:
            out.append(rev)
    return out
