"""`ilad-bench leaderboard`: add finished runs to the committed leaderboard; regenerate its table."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Annotated

import tyro

from ilad_bench.cli import dispatch


@dataclasses.dataclass
class AddConfig:
    """Add every finished run below the given folders to leaderboard/results/ (one file per
    method variant and profile; a run of the same category and seed replaces the old one), then
    regenerate leaderboard/README.md. All or nothing: every results file is read and validated
    first, and a broken one (or a broken run) leaves every file as it was."""

    run_dirs: tyro.conf.Positional[tuple[Path, ...]]
    """Run folders, or folders holding run folders (e.g. runs/quick)."""
    replace: bool = False
    """Drop runs of a results file that were made with other settings (a changed profile) or,
    in the same category, on other demo bytes, instead of refusing to mix them into one row."""
    profile: str | None = None
    """File the runs under this profile name instead of their own, e.g. "cpu (demos 0bffb083)"
    for runs whose demos differ from those of the runs already in the profile's rows."""


@dataclasses.dataclass
class NoteConfig:
    """Set the note shown under a profile's tables in leaderboard/README.md (how the runs were
    made, what they show), on every results file of the profile or only on --methods; an empty
    text clears it. Then regenerate the README."""

    profile: Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="PROFILE")]
    """The profile, as its section title shows it, e.g. "cpu (demos 0bffb083)"."""
    text: Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="TEXT")]
    """The note, one paragraph ("" clears it)."""
    methods: tuple[str, ...] = ()
    """Only the results files of these methods (default: every method of the profile)."""


@dataclasses.dataclass
class RenameConfig:
    """File every results file of a profile (or only --methods') under another profile name (the
    files' "profile" and their names), e.g. a built-in profile's rows before the profile changed,
    so that the bare name is free for runs of the profile as it is now. Then regenerate the
    README. Refuses, with every file left as it was, when the new name already has rows of one of
    the methods, or is a built-in profile whose settings the rows were not made with."""

    old: Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="OLD")]
    """The profile, as its section title shows it, e.g. "cpu"."""
    new: Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="NEW")]
    """The name to file its rows under, e.g. "cpu-s27"; a built-in profile's name only for rows
    whose settings hash is that profile's today (what `leaderboard check` tests)."""
    methods: tuple[str, ...] = ()
    """Only the results files of these methods (default: every method of the profile)."""


@dataclasses.dataclass
class ReadmeConfig:
    """Regenerate leaderboard/README.md from the results files."""


@dataclasses.dataclass
class CheckConfig:
    """Validate every leaderboard results file against leaderboard/schema.json, and check that
    the rows filed under a built-in profile's name (quick, cpu, ...) were made with the settings
    that profile resolves to today."""


def add_main(argv: list[str]) -> int:
    """`leaderboard add RUN_DIR...`."""
    from ilad_bench import paths
    from ilad_bench.harness import leaderboard

    cfg = tyro.cli(AddConfig, args=argv, prog="ilad-bench leaderboard add")
    written, warnings = leaderboard.add(list(cfg.run_dirs), replace=cfg.replace, profile=cfg.profile)
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)
    for p in written:
        print(f"updated {p}")
    print(f"wrote {paths.leaderboard_dir() / 'README.md'}")
    return 0


def note_main(argv: list[str]) -> int:
    """`leaderboard note PROFILE TEXT`."""
    from ilad_bench import paths
    from ilad_bench.harness import leaderboard

    cfg = tyro.cli(NoteConfig, args=argv, prog="ilad-bench leaderboard note")
    for p in leaderboard.set_note(cfg.profile, cfg.text, list(cfg.methods) or None):
        print(f"updated {p}")
    print(f"wrote {paths.leaderboard_dir() / 'README.md'}")
    return 0


def rename_main(argv: list[str]) -> int:
    """`leaderboard rename OLD NEW`."""
    from ilad_bench import paths
    from ilad_bench.harness import leaderboard

    cfg = tyro.cli(RenameConfig, args=argv, prog="ilad-bench leaderboard rename")
    for p in leaderboard.rename_profile(cfg.old, cfg.new, methods=list(cfg.methods)):
        print(f"wrote {p}")
    print(f"wrote {paths.leaderboard_dir() / 'README.md'}")
    return 0


def readme_main(argv: list[str]) -> int:
    """`leaderboard readme`."""
    from ilad_bench.harness import leaderboard

    tyro.cli(ReadmeConfig, args=argv, prog="ilad-bench leaderboard readme")
    print(f"wrote {leaderboard.write_readme()}")
    return 0


def check_main(argv: list[str]) -> int:
    """`leaderboard check`."""
    from ilad_bench.errors import IladBenchError
    from ilad_bench.harness import leaderboard

    tyro.cli(CheckConfig, args=argv, prog="ilad-bench leaderboard check")
    files = leaderboard.load_all()
    problems, warnings = leaderboard.stale_profile_rows(files)
    for w in warnings:
        print(f"warning: {w}")
    if problems:
        raise IladBenchError(f"{len(problems)} run(s) no longer match their profile; the first: {problems[0]}")
    print(f"{len(files)} results file(s) valid; the rows under built-in profile names match the profiles")
    return 0


COMMANDS = {
    "add": ("ilad_bench.commands.leaderboard:add_main", "Add finished runs (RUN_DIR...) and regenerate the README."),
    "note": ("ilad_bench.commands.leaderboard:note_main", "Set the note under a profile's tables (PROFILE TEXT)."),
    "rename": ("ilad_bench.commands.leaderboard:rename_main", "File a profile's rows under another profile name (OLD NEW)."),
    "readme": ("ilad_bench.commands.leaderboard:readme_main", "Regenerate leaderboard/README.md."),
    "check": ("ilad_bench.commands.leaderboard:check_main", "Validate the results files against the schema."),
}


def main(argv: list[str]) -> int:
    """Dispatch `ilad-bench leaderboard SUBCOMMAND`."""
    return dispatch("ilad-bench leaderboard", COMMANDS, argv, doc=__doc__.splitlines()[0])
