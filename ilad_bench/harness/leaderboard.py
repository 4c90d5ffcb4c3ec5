"""The committed leaderboard: `leaderboard/results/<method>[-<variant>].<profile>.json`, one file
per method variant and profile with per-seed, per-category test success and the provenance of
each run, validated against `leaderboard/schema.json`; `leaderboard/README.md` is generated."""

from __future__ import annotations

import copy
import json
import re
import time
from pathlib import Path
from typing import Any

from ilad_bench import paths
from ilad_bench.errors import IladBenchError
from ilad_bench.harness import provenance
from ilad_bench.harness import results as results_mod
from ilad_bench.harness import tables
from ilad_bench.harness.common import result_relevant, settings_view, slug
from ilad_bench.io import atomic_write_json, atomic_write_text, hash_json, read_json

SCHEMA_VERSION = 1


def _show(path: Path) -> str:
    """`path` as the user would type it: relative to the working directory when below it."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except (ValueError, OSError):
        return str(path)


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def _restore_hint(path: Path) -> str:
    return f"fix or restore it (git checkout -- {_show(path)})"


def read_file(path: Path) -> Any:
    """The JSON content of a leaderboard file; IladBenchError naming the file when it is missing,
    unreadable or not valid JSON (a truncated file, say)."""
    shown = _show(path)
    try:
        return read_json(path)
    except FileNotFoundError as e:
        raise IladBenchError(f"{shown} is missing: restore it (git checkout -- {shown})") from e
    except json.JSONDecodeError as e:
        raise IladBenchError(f"{shown} is not valid JSON (line {e.lineno}: {e.msg}): {_restore_hint(path)}") from e
    except UnicodeDecodeError as e:
        raise IladBenchError(f"{shown} is not UTF-8 text (byte {e.start}): {_restore_hint(path)}") from e
    except OSError as e:
        raise IladBenchError(f"{shown} cannot be read ({e.strerror or e}): {_restore_hint(path)}") from e


def schema(root: Path | None = None) -> dict[str, Any]:
    """The results-file JSON schema."""
    return read_file((root or paths.leaderboard_dir()) / "schema.json")


def validate(data: Any, root: Path | None = None) -> None:
    """Raise IladBenchError naming the first schema violation of a results file's content."""
    import jsonschema

    sch = schema(root)
    try:
        jsonschema.validate(data, sch)
    except jsonschema.ValidationError as e:
        where = "/".join(str(p) for p in e.absolute_path) or "(top level)"
        raise IladBenchError(_one_line(f"leaderboard entry invalid at {where}: {e.message}")) from e
    except jsonschema.SchemaError as e:
        path = (root or paths.leaderboard_dir()) / "schema.json"
        raise IladBenchError(_one_line(f"{_show(path)} is not a valid JSON schema ({e.message}): {_restore_hint(path)}")) from e


def file_for(method: str, variant: str, profile: str, root: Path | None = None) -> Path:
    """Results file of a method variant under a profile."""
    name = method + (f"-{slug(variant)}" if variant else "")
    prof = slug(profile)
    if len(prof) > 40:  # a profile with overrides: its name and a hash of the rest
        prof = f"{slug(profile.split(' + ')[0])}-custom-{hash_json(profile)[:8]}"
    return (root or paths.leaderboard_dir()) / "results" / f"{name}.{prof}.json"


def settings_hash(run_dir: Path, legacy: bool = False) -> str:
    """Hash of what of a run's resolved configuration can change its result (`result_relevant`,
    what the config hash covers) without its seed and category: equal for every run of one table
    row. `legacy`: the rule of entries added before session 9, which also hashed the overrides'
    wording and how a job runs (`harness.cores_per_job`, ...); `add` accepts a match by any rule
    (`config_settings_hashes`)."""
    config = _run_json(run_dir, "config.json")
    try:
        return config_settings_hash(config, legacy)
    except (KeyError, TypeError, AttributeError) as e:
        raise IladBenchError(f"{_show(Path(run_dir) / 'config.json')} lacks {e} (not a run folder of this suite?)") from e


def config_settings_hash(config: dict[str, Any], legacy: bool = False, demos_hashed: bool = False) -> str:
    """`settings_hash` of a run's config.json content `config` (same rules); `demos_hashed`: the
    rule of entries added before session 29, which hashed the `[demos]` of methods without demos
    too (`common.result_relevant`)."""
    view = settings_view(config) if legacy else result_relevant(config, demos_hashed)
    return hash_json({k: v for k, v in view.items() if k not in ("seed", "category")})


def config_settings_hashes(config: dict[str, Any]) -> tuple[str, str, str]:
    """The settings hashes by which a row's entries may name a run of `config`: today's rule, the
    rule before session 29 (`[demos]` hashed for every method) and the legacy one (before
    session 9). The first two are equal for a method that learns from demos."""
    return (config_settings_hash(config), config_settings_hash(config, demos_hashed=True),
            config_settings_hash(config, legacy=True))


def _run_json(run_dir: Path, name: str) -> dict[str, Any]:
    path = Path(run_dir) / name
    try:
        data = read_json(path)
    except (OSError, ValueError) as e:
        raise IladBenchError(_one_line(f"{_show(path)} unreadable: {e}")) from e
    if not isinstance(data, dict):
        raise IladBenchError(f"{_show(path)} is not a JSON object")
    return data


def _entry(r: results_mod.Result) -> dict[str, Any]:
    res = _run_json(r.run_dir, results_mod.RESULT_FILE)
    prov = _run_json(r.run_dir, "provenance.json")
    try:
        return {
            "category": r.category,
            "seed": r.seed,
            "success_at_end": r.success_at_end,
            "success_once": r.success_once,
            **({} if r.lifted_at_end is None else {"lifted_at_end": r.lifted_at_end}),
            "trials": int(res.get("trials", 0)),
            "iteration": int(res.get("iteration", 0)),
            "train_wall_s": float(res.get("train_wall_s", 0.0)),
            "eval_wall_s": float(res.get("eval_wall_s", 0.0)),
            "config_hash": res["config_hash"],
            "settings_hash": settings_hash(r.run_dir),
            "added": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "provenance": {**{k: prov.get(k) for k in ("git", "versions", "plugin", "machine", "assets", "demos")},
                           **({"attempts": prov["attempts"]} if "attempts" in prov else {})},  # runs since session 33
        }
    except KeyError as e:
        raise IladBenchError(f"{_show(r.run_dir / results_mod.RESULT_FILE)} lacks {e}") from e
    except (TypeError, ValueError) as e:
        raise IladBenchError(_one_line(f"{_show(r.run_dir / results_mod.RESULT_FILE)}: {e}")) from e


def label_overrides(data: dict[str, Any]) -> list[str]:
    """The overrides that results file content `data`'s row label shows and its profile label
    leaves out (`settings.label_overrides`; none for files from before session 34): part of what
    its runs' settings are, with the profile and the overrides after " + "."""
    return list((data.get("settings") or {}).get("label_overrides") or [])


def _with_label_overrides(data: dict[str, Any]) -> str:
    """" with X Y (its label's overrides)" for a message about a profile resolved with the
    overrides results file content `data`'s label shows (`label_overrides`); "" without them."""
    shown = label_overrides(data)
    return f" with {' '.join(shown)} (its label's overrides)" if shown else ""


def _no_runs(run_roots: list[Path], skipped: list[str], shown: int = 5) -> str:
    """The one-line error of an `add` that found nothing to add, with the reasons `table` gives."""
    where = ", ".join(_show(rr) for rr in run_roots)
    if not skipped:
        return f"no finished runs below {where}: no run folders there (a run folder holds config.json or {results_mod.RESULT_FILE})"
    more = f"; and {len(skipped) - shown} more" if len(skipped) > shown else ""
    return _one_line(f"no finished runs below {where}: " + "; ".join(skipped[:shown]) + more)


def demos_sha(entry: dict[str, Any]) -> str | None:
    """SHA-256 of the demo dataset a leaderboard entry's run learned from (None: no demos)."""
    demos = (entry.get("provenance") or {}).get("demos") or {}
    return demos.get("sha256")


def add(run_roots: list[Path], root: Path | None = None, replace: bool = False,
        profile: str | None = None) -> tuple[list[Path], list[str]]:
    """Add every finished run below `run_roots` to its results file (a run of the same category
    and seed replaces the old one); regenerate the README. Returns (files written, warnings).

    All or nothing: every results file under `root` and every new entry is read and validated,
    and the README rendered, before anything is written; any problem is one IladBenchError line
    naming the file, with every file left as it was. A row must not mix settings, nor demo
    datasets within a category: when the file already holds runs made with other settings (a
    changed profile, say; `settings_hash`) or with other demo bytes (`demos_sha`), this is an
    IladBenchError, unless `replace`, which drops those older runs. `profile` files the runs
    under that profile name instead of their own (e.g. to keep runs on other demos apart)."""
    root = root or paths.leaderboard_dir()
    if profile is not None and not profile.strip():
        raise IladBenchError("the profile name to file the runs under is empty; give a name such as 'cpu (demos 0bffb083)'")
    files = dict(load_all(root))  # refuse before writing when any results file is broken
    grouped: dict[tuple[str, str, str, str], list[results_mod.Result]] = {}
    warnings: list[str] = []
    for rr in run_roots:
        if not Path(rr).exists():
            raise IladBenchError(f"{_show(rr)} does not exist")
        found, skipped = results_mod.collect(rr)
        warnings += skipped
        for r in found:
            grouped.setdefault((r.method, r.variant, r.label, profile or r.profile), []).append(r)
    if not grouped:
        raise IladBenchError(_no_runs(list(run_roots), warnings))
    updated: dict[Path, dict[str, Any]] = {}
    for (method, variant, label, profile), rs in sorted(grouped.items()):
        path = file_for(method, variant, profile, root)
        base = updated.get(path) or files.get(path) or {
            "schema_version": SCHEMA_VERSION, "method": method, "variant": variant, "label": label,
            "profile": profile, "runs": []}
        data = copy.deepcopy(base)
        # what tables select rows by: one settings per file (the runs share their settings_hash)
        # the overrides its label shows and its profile label leaves out: `check` resolves the profile with them
        data["settings"] = {"method_config": rs[0].method_config, "demos": rs[0].demos,
                            **({"label_overrides": list(rs[0].label_overrides)} if rs[0].label_overrides else {})}
        new = []
        for r in rs:
            e = _entry(r)
            try:
                validate({**{k: v for k, v in data.items() if k != "runs"}, "runs": [e]}, root)
            except IladBenchError as err:
                raise IladBenchError(f"{_show(r.run_dir)} cannot be added to {_show(path)}: {err}") from err
            new.append(e)
        incoming = {e["settings_hash"] for e in new}
        if len(incoming) > 1:
            raise IladBenchError(f"the runs for {path.name} were made with {len(incoming)} different settings; add them from separate --out folders")
        same = {h for r in rs for h in config_settings_hashes(_run_json(r.run_dir, "config.json"))}  # entries hashed by earlier rules
        stale = [e for e in data["runs"] if e.get("settings_hash") not in same]
        if stale and not replace:
            raise IladBenchError(
                f"{_show(path)} holds {len(stale)} run(s) made with other settings than these (settings hash "
                f"{next(iter(incoming))[:12]}, e.g. a changed profile); one row must not mix them. Keep the old "
                f"rows under another name (`ilad-bench leaderboard rename '{profile}' '{profile}-old'`), or pass "
                "--replace to drop those runs")
        # one row must not average policies trained on different demonstrations: the same settings
        # can give other demo bytes on another kind of machine (docs/demos.md)
        new_demos: dict[str, set[str | None]] = {}
        for e in new:
            new_demos.setdefault(e["category"], set()).add(demos_sha(e))
        mixed = sorted(c for c, shas in new_demos.items() if len(shas) > 1)
        if mixed:
            raise IladBenchError(f"the {mixed[0]} runs for {path.name} were trained on different demos (demos sha256 in their "
                                 "provenance.json); add them separately, one of them with --profile NAME")
        other = [e for e in data["runs"] if e not in stale and e["category"] in new_demos
                 and demos_sha(e) not in new_demos[e["category"]]]
        if other and not replace:
            e = other[0]
            (mine,) = new_demos[e["category"]]
            raise IladBenchError(
                f"{_show(path)} holds {len(other)} {e['category']} run(s) trained on other demos than these "
                f"(demos sha256 {(demos_sha(e) or 'none')[:12]} vs {(mine or 'none')[:12]}; the same settings give "
                "other demo bytes on another kind of machine, docs/demos.md); one row must not mix them. File these "
                "under another name with --profile NAME, or pass --replace to drop those runs")
        stale += other
        runs = {(e["category"], e["seed"]): e for e in data["runs"] if e not in stale}
        for e in new:
            runs[(e["category"], e["seed"])] = e
        data["runs"] = [runs[k] for k in sorted(runs, key=lambda k: (tables.CATEGORIES.index(k[0]) if k[0] in tables.CATEGORIES else 99, k[1]))]
        try:
            validate(data, root)
        except IladBenchError as err:
            raise IladBenchError(f"{_show(path)} would not be valid after this add: {err}") from err
        updated[path] = data
    readme = render_readme(sorted({**files, **updated}.items()))
    for path, data in updated.items():  # nothing was written before this point
        atomic_write_json(path, data)
    atomic_write_text(root / "README.md", readme)
    return list(updated), warnings


def _profile_files(files: list[tuple[Path, dict[str, Any]]], profile: str) -> list[tuple[Path, dict[str, Any]]]:
    """The results files of `profile` among `files`; an IladBenchError naming the leaderboard's
    profiles when there are none."""
    mine = [(p, d) for p, d in files if d["profile"] == profile]
    if not mine:
        known = sorted({d["profile"] for _, d in files})
        raise IladBenchError(f"no results file has profile {profile!r}; the leaderboard's profiles are: "
                             + ", ".join(repr(k) for k in known))
    return mine


def _of_methods(mine: list[tuple[Path, dict[str, Any]]], profile: str,
                methods: list[str] | None) -> list[tuple[Path, dict[str, Any]]]:
    """The files of `mine` (profile `profile`'s) of `methods` (None or empty: all); an
    IladBenchError naming the profile's methods when one of `methods` has none."""
    have = sorted({d["method"] for _, d in mine})
    unknown = sorted(set(methods or []) - set(have))
    if unknown:
        raise IladBenchError(f"profile {profile!r} has no results of method(s) {', '.join(unknown)}; "
                             f"its methods are: {', '.join(have)}")
    return [(p, d) for p, d in mine if not methods or d["method"] in methods]


def set_note(profile: str, text: str, methods: list[str] | None = None,
             root: Path | None = None) -> list[Path]:
    """Set the note of a profile's results files (shown under the profile's tables in the README;
    empty `text` clears it), for every method of the profile or only `methods`; regenerate the
    README. Returns the files written. All or nothing, like `add`: an unknown profile or method is
    an IladBenchError naming the known ones, with every file left as it was."""
    root = root or paths.leaderboard_dir()
    files = load_all(root)
    mine = _of_methods(_profile_files(files, profile), profile, methods)
    text = _one_line(text)
    updated: dict[Path, dict[str, Any]] = {}
    for p, d in mine:
        data = copy.deepcopy(d)
        if text:
            data["notes"] = text  # in place when the file has a note: the key order is kept
        else:
            data.pop("notes", None)
        if data != d:
            validate(data, root)
            updated[p] = data
    readme = render_readme(sorted({**dict(files), **updated}.items()))
    for path, data in updated.items():  # nothing was written before this point
        atomic_write_json(path, data)
    atomic_write_text(root / "README.md", readme)
    return list(updated)


def rename_profile(old: str, new: str, root: Path | None = None, methods: list[str] | None = None) -> list[Path]:
    """File every results file of profile `old` (or only those of `methods`) under profile `new`
    (its "profile" field and its file name, `file_for`); regenerate the README. Returns the files
    written. For a built-in profile that changed: its earlier rows keep their runs under a name of
    their own (as `cpu-s21`) while the bare name is free for runs of the profile as it is now; and
    rows whose settings are a built-in profile's as it is today can be filed under it (RL's rows
    of `cpu (demos 0bffb083)`, a name given for the demo methods' demo bytes). All or nothing like
    `add`: an unknown `old` or method, an empty `new`, a `new` that already has a results file of
    one of the methods (rows must not merge: `add --profile` files runs into an existing one), or
    a built-in `new` whose settings hash a run's does not match (`profile_settings_hashes`, what
    `check` tests) is an IladBenchError, with every file left as it was."""
    from ilad_bench.profiles import available_profiles

    root = root or paths.leaderboard_dir()
    new = new.strip()
    files = load_all(root)
    mine = _of_methods(_profile_files(files, old), old, methods)
    if not new or new == old:
        raise IladBenchError(f"give a new profile name other than {old!r} (e.g. '{old}-old')")
    moves: dict[Path, tuple[Path, dict[str, Any]]] = {}
    for p, d in mine:
        target = file_for(d["method"], d["variant"], new, root)
        if target.exists() or target in {t for t, _ in moves.values()}:
            raise IladBenchError(f"{_show(target)} exists: profile {new!r} already has {d['label']} rows; "
                                 "choose another name (rows of two profiles must not merge)")
        if new in available_profiles():
            expected, other = runs_off_profile(d, new)
            if other:
                raise IladBenchError(
                    f"{_show(p)}: its {other[0]['category']} seed {other[0]['seed']} run was made with other settings than "
                    f"built-in profile {new!r}{_with_label_overrides(d)} resolves to today (settings hash {str(other[0].get('settings_hash'))[:12]}, "
                    f"expected {expected[0][:12]}); file the rows under a name of their own")
        data = {**copy.deepcopy(d), "profile": new}
        validate(data, root)
        moves[p] = (target, data)
    kept = [(p, d) for p, d in files if p not in moves]
    readme = render_readme(sorted(kept + list(moves.values())))
    for target, data in moves.values():  # nothing was written before this point
        atomic_write_json(target, data)
    for p in moves:
        p.unlink()
    atomic_write_text(root / "README.md", readme)
    return [t for t, _ in moves.values()]


def load_all(root: Path | None = None) -> list[tuple[Path, dict[str, Any]]]:
    """Every results file, read and validated (a one-line IladBenchError naming the first broken
    file otherwise: not valid JSON, or not valid against the schema)."""
    out = []
    for p in sorted(((root or paths.leaderboard_dir()) / "results").glob("*.json")):
        data = read_file(p)
        try:
            validate(data, root)
        except IladBenchError as e:
            raise IladBenchError(f"{_show(p)}: {e}: {_restore_hint(p)}") from e
        out.append((p, data))
    return out


def profile_settings_hashes(method: str, profile: str, overrides: list[str] | None = None) -> tuple[str, str, str]:
    """The settings hashes (`config_settings_hashes`: today's rule, then the earlier ones) that a run of
    `method` under built-in `profile` as it resolves today, with `overrides` (default none), would
    have: its config.json built as `run` builds it (`harness.job.run_config`), without running. The
    same for every category and seed (the hashes leave them out)."""
    from ilad_bench.harness.job import Job, resolve_method, run_config, scoped_profile
    from ilad_bench.profiles import load_profile

    spec = resolve_method(method)
    job = Job(method=method, category="", seed=0, profile=scoped_profile(spec, load_profile(profile, list(overrides or []))),
              out=str(Path.cwd()))
    return config_settings_hashes(run_config(job, job.resolve()))


def runs_off_profile(data: dict[str, Any], profile: str,
                     overrides: list[str] | None = None) -> tuple[tuple[str, str, str], list[dict[str, Any]]]:
    """(the settings hashes built-in `profile` with `overrides` and the overrides `data`'s label
    shows (`label_overrides`) resolves to today for the method of results file content `data`,
    `profile_settings_hashes`; the runs of `data` whose settings hash is none of them)."""
    expected = profile_settings_hashes(data["method"], profile, [*(overrides or []), *label_overrides(data)])
    return expected, [e for e in data["runs"] if e.get("settings_hash") not in expected]


def _stale_label_warning(path: Path, data: dict[str, Any], builtin: set[str]) -> str | None:
    """A warning when a results file's label is a built-in profile plus overrides ("quick +
    method.rl.iterations=150") and that no longer resolves to its runs' settings: the profile
    changed after they ran, so the label names other settings today. None when it does resolve
    to them, or the label is no such thing."""
    name, sep, rest = data["profile"].partition(" + ")
    if not sep or name not in builtin:
        return None
    try:
        _, stale = runs_off_profile(data, name, rest.split())
    except IladBenchError as err:
        return f"{_show(path)}: label {data['profile']!r} not checked against profile {name!r}: {_one_line(err)}"
    if not stale:
        return None
    return (f"{_show(path)}: {len(stale)} of its {len(data['runs'])} runs were made with other settings than "
            f"{data['profile']!r} resolves to today (profile {name!r} changed since they ran): the label names "
            f"other settings now; file them under a name of their own (`ilad-bench leaderboard rename`)")


def stale_profile_rows(files: list[tuple[Path, dict[str, Any]]]) -> tuple[list[str], list[str]]:
    """(problems, warnings) of the results files filed under a built-in profile's bare name
    (`quick`, `cpu`, ...): a run whose settings hash is not what that profile resolves to today
    means the profile changed after the run, and the row no longer says what `--profile NAME`
    gives. The fix is to file such runs under the old profile's own name (as `quick-60it`).
    Files of methods not installed here cannot be checked: a warning each; so is a file labelled
    with a built-in profile plus overrides that no longer resolves to its runs' settings
    (`_stale_label_warning`: rows of ablations kept from earlier sessions, not a failure)."""
    from ilad_bench.profiles import available_profiles

    builtin = set(available_profiles())
    problems, warnings = [], []
    for path, data in files:
        if data["profile"] not in builtin:
            stale = _stale_label_warning(path, data, builtin)
            warnings += [stale] if stale else []
            continue
        try:
            expected, stale = runs_off_profile(data, data["profile"])
        except IladBenchError as err:
            warnings.append(f"{_show(path)} not checked against profile {data['profile']!r}: {_one_line(err)}")
            continue
        for e in stale:
            problems.append(
                f"{_show(path)}: its {e['category']} seed {e['seed']} run (revision "
                f"{str(((e.get('provenance') or {}).get('git') or {}).get('revision'))[:7]}) was made with other "
                f"settings than profile {data['profile']!r}{_with_label_overrides(data)} resolves to today (settings hash "
                f"{str(e.get('settings_hash'))[:12]}, expected {expected[0][:12]}): the profile changed "
                f"since. File the profile's rows under a name of their own (`ilad-bench leaderboard rename "
                f"{data['profile']} {data['profile']}-old`), or restore the profile")
    return problems, warnings


def results_of(path: Path, data: dict[str, Any]) -> list[results_mod.Result]:
    """The runs of one validated results file as `Result`s (with the file's settings, so tables
    select them as they select run folders)."""
    settings = data.get("settings") or {}
    return [results_mod.Result(method=data["method"], variant=data["variant"], label=data["label"],
                               category=e["category"], seed=e["seed"], profile=data["profile"],
                               success_at_end=e["success_at_end"], success_once=e["success_once"],
                               lifted_at_end=e.get("lifted_at_end"), trials=e["trials"], train_wall_s=e["train_wall_s"],
                               run_dir=path, method_config=settings.get("method_config") or {}, demos=settings.get("demos"))
            for e in data["runs"]]


def write_readme(root: Path | None = None) -> Path:
    """Regenerate leaderboard/README.md from the results files (all read and validated first)."""
    root = root or paths.leaderboard_dir()
    text = render_readme(load_all(root))
    path = root / "README.md"
    atomic_write_text(path, text)
    return path


def _markdown_tables(t: tables.Table) -> list[str]:
    """The tables of `t` rendered as markdown (its cells and probability-of-improvement tables),
    without the title, notes and aggregate lines, separated by blank lines."""
    blocks = "\n".join(tables.render(t, "markdown").splitlines()[2:]).split("\n\n")
    return "\n\n".join(b for b in (x.strip("\n") for x in blocks) if b.startswith("|")).splitlines()


def heading_anchor(title: str) -> str:
    """The link anchor GitHub gives a markdown heading: lower case, punctuation but `-` and `_`
    dropped, spaces as hyphens ("Profile `cpu (demos 0bffb083)`" -> "profile-cpu-demos-0bffb083")."""
    return re.sub(r"[^\w\- ]", "", title.strip().lower()).replace(" ", "-")


def _contents_line(profile: str, datas: list[dict[str, Any]]) -> str:
    """One line of the README's list of profiles: link, rows and their runs."""
    rows = "; ".join(f"{d['label']}: {len(d['runs'])} run{'s' if len(d['runs']) != 1 else ''}" for d in datas)
    return f"- [`{profile}`](#{heading_anchor(f'Profile `{profile}`')}): {rows}"


def render_readme(files: list[tuple[Path, dict[str, Any]]]) -> str:
    """The text of leaderboard/README.md for validated results files (`load_all`)."""
    lines = ["# Leaderboard", "",
             "Generated by `ilad-bench leaderboard readme` from `results/*.json` (validated against",
             "`schema.json`); add runs with `ilad-bench leaderboard add RUN_DIR...` and a profile's note",
             "with `ilad-bench leaderboard note PROFILE TEXT`. Success on unseen test objects",
             "(success_at_end), mean ± std over seeds (n seeds), per profile. Honest numbers of the runs",
             "actually done, with the machine and wall time.", ""]
    profiles = sorted({d["profile"] for _, d in files})
    if not files:
        lines.append("No results yet.")
    else:
        lines += ["Profiles:", ""] + [_contents_line(prof, [d for _, d in files if d["profile"] == prof]) for prof in profiles] + [""]
    for prof in profiles:
        rs = []
        for p, d in files:
            if d["profile"] != prof:
                continue
            rs += results_of(p, d)
        t = tables.build(rs, table="main", reps=1000)
        lines += [f"## Profile `{prof}`", ""]
        lines += tables.render(t, "markdown").splitlines()[2:]
        if any(r.lifted_at_end is not None for r in rs):
            lifted = tables.build(rs, table="main", metric="lifted_at_end", reps=1000)
            lines += ["", "Graded figure (not the paper's): **lifted_at_end**, the share of test trials ending with the",
                      "object held at least 1.5 cm above its resting height (missing for results that predate it).", ""]
            lines += _markdown_tables(lifted)
        if any(tables.setting_of(r).method_ablation for r in rs):
            # Tab. 2's rows (w/o JL, lambda0' = 0) are not in the main table: show them beside DAPG+PC and ILAD
            ablation = tables.build(rs, table="ablation", reps=1000)
            lines += ["", "Ablations of ILAD (the paper's Tab. 2 rows), same profile:", ""]
            lines += _markdown_tables(ablation)
        lines += ["", "| Method | Runs | Trials per run | Train wall time (sum) | Machines | Revision |", "|---|---|---|---|---|---|"]
        for p, d in files:
            if d["profile"] != prof:
                continue
            runs = d["runs"]
            hosts = sorted({f"{e['provenance']['machine'].get('host')} ({e['provenance']['machine'].get('cpus')} CPUs)" for e in runs})
            revs = sorted({rev for e in runs for rev in provenance.revisions(e["provenance"])})
            trials = sorted({e["trials"] for e in runs})
            wall = sum(e["train_wall_s"] + e.get("eval_wall_s", 0.0) for e in runs)
            lines.append(f"| {d['label']} | {len(runs)} | {', '.join(map(str, trials))} | {wall / 3600:.2f} h | "
                         f"{', '.join(hosts)} | {', '.join(revs)} |")
        notes = sorted({d["notes"] for _, d in files if d["profile"] == prof and d.get("notes")})
        lines += [""] + [f"Note: {n}" for n in notes]
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"
