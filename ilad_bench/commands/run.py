"""`ilad-bench run`: train and evaluate methods over categories and seeds."""

from __future__ import annotations

import dataclasses
import shlex
import sys
from pathlib import Path
from typing import Any, Literal

import tyro

from ilad_bench import paths
from ilad_bench.cli import merge_repeated
from ilad_bench.errors import IladBenchError


@dataclasses.dataclass
class RunConfig:
    """Train METHOD on the training objects of each category for each seed, then evaluate it on
    the unseen test objects (deterministic actions, fixed evaluation seeds shared by every
    method). One run folder per (method, category, seed) under --out; running the same command
    again skips finished jobs and resumes unfinished ones from their newest checkpoint."""

    method: tuple[str, ...]
    """Method(s) to run: names from `ilad-bench methods`, or "module:object" for a plugin that is
    not installed yet."""
    category: tuple[str, ...] = ("all",)
    """Categories (bottle remote mug can camera), or "all"."""
    seeds: int = 5
    """Number of seeds: seeds 0..N-1 (ignored when --seed is given)."""
    seed: tuple[int, ...] = ()
    """Explicit seeds (instead of --seeds)."""
    profile: str = "quick"
    """Profile: smoke (whole pipeline in about a minute), quick (the fast look: about an hour per
    category on 2 cores), cpu (quick with 4x the training episodes: 0.9-3.2 h of training per job
    in the filed runs, two jobs at a time on 2 cores; up to 5 h on a slower VM), paper (the
    paper's settings), or a path to a .toml file."""
    demos: int | None = None
    """Demonstrations per category (100, or 1000 = "large"); same as --set demos.num=N."""
    set: tuple[str, ...] = ()
    """Overrides section.key=value, e.g. harness.eval_trials=20 or method.ilad.joint_learning_interval=20
    (several after one --set, or --set repeated)."""
    executor: Literal["local", "ray"] = "local"
    """local: a process pool on this machine; ray: Ray tasks on a cluster (pip install ilad-bench[ray])."""
    workers: int | None = None
    """Parallel jobs of the local executor (default: the CPU count)."""
    ray_address: str | None = None
    """Ray cluster address ("auto" after `ray start`, or "ray://host:10001"); default: a local instance."""
    out: Path | None = None
    """Root of the run folders (default: $ILAD_BENCH_RUNS/<profile>, i.e. runs/<profile>; with
    --set overrides that can change a result and that the row label does not show,
    runs/<profile>-custom-<hash>, see `default_out`)."""
    table: bool = True
    """Print the main table of everything finished under --out at the end."""
    verbose: bool = False
    """Print the traceback of each failed job (always kept in its run folder's log.txt)."""


#: Options that take several values; given twice (`--set a=1 --set b=2`) they add up.
MULTI_VALUE_FLAGS = ("--method", "--category", "--seed", "--set")


def make_jobs(cfg: RunConfig, command: str = "") -> list:
    """The jobs of a run command. Everything is checked here, before any job, demo or asset
    work starts: methods, categories, seeds, the harness sections (`check_harness_sections`),
    overrides of methods the run does not include, and every method's resolved config
    (`build_config`: fields, types, the config's own `validate()`)."""
    from ilad_bench.harness.job import Job, build_config, check_categories, resolve_method, scoped_profile
    from ilad_bench.profiles import check_harness_sections, check_method_overrides, check_shared_overrides, load_profile

    overrides = list(cfg.set)
    if cfg.demos is not None:
        overrides.append(f"demos.num={cfg.demos}")
    prof = load_profile(cfg.profile, overrides)
    check_harness_sections(prof)
    cats = check_categories(list(cfg.category))
    seeds = list(cfg.seed) if cfg.seed else list(range(cfg.seeds))
    if not seeds:
        raise IladBenchError("no seeds: give --seeds N (N >= 1) or --seed S ...")
    specs = {m: resolve_method(m) for m in cfg.method}
    check_method_overrides(prof, list(dict.fromkeys(spec.name for spec in specs.values())))
    fields = {m: {f.name for f in dataclasses.fields(spec.config_cls)} for m, spec in specs.items()}
    check_shared_overrides(prof, set().union(*fields.values()))
    scoped, outs = {}, {}
    for m, spec in specs.items():
        build_config(spec, prof)  # fail fast: unknown fields, wrong types, values the method cannot use
        scoped[m] = scoped_profile(spec, prof)  # each job sees only its own method's settings
        outs[m] = cfg.out if cfg.out is not None else default_out(spec, scoped[m])
    # seed-major order: the first jobs of a sweep cover every method
    return [Job(method=m, category=c, seed=s, profile=scoped[m], out=str(Path(outs[m]).resolve()), command=command)
            for s in seeds for c in cats for m in cfg.method]


def default_out(spec: Any, prof: dict[str, Any]) -> Path:
    """Where a job's run folders go without --out: runs/<profile>, or, for a variant of the
    profile that its row label does not show (`--set demos.lam=100`: overrides that can change
    the result, `harness.job.unlabelled_overrides`), runs/<profile>-custom-<8 hex digits of a
    hash of those overrides, sorted>, so a variant never lands in the profile's own folders (where
    it would be refused: "holds a run with a different configuration"). Overrides of how a job
    runs (`harness.cores_per_job=1`) and those the label shows (`method.ilad.lambda0_prime=0`,
    "lambda0'=0") keep the profile's folder."""
    from ilad_bench.harness.job import build_config, unlabelled_overrides, variant_label
    from ilad_bench.io import hash_json

    custom = unlabelled_overrides(spec, prof, variant_label(spec, build_config(spec, prof), prof))
    name = str(prof["profile"]) + (f"-custom-{hash_json(sorted(custom))[:8]}" if custom else "")
    return paths.runs_dir() / name


def main(argv: list[str]) -> int:
    """Run the sweep; exit 1 when a job failed. SIGTERM stops it as Ctrl-C does (no workers left)."""
    from ilad_bench.procs import sigterm_as_interrupt

    with sigterm_as_interrupt():
        return _sweep(argv)


def _sweep(argv: list[str]) -> int:
    from ilad_bench.harness.executors import run_jobs

    cfg = tyro.cli(RunConfig, args=merge_repeated(argv, MULTI_VALUE_FLAGS), prog="ilad-bench run")
    command = shlex.join(["ilad-bench", "run", *argv])
    jobs = make_jobs(cfg, command)
    outs = list(dict.fromkeys(j.out for j in jobs))
    print(f"{len(jobs)} job(s): {', '.join(cfg.method)} x {len({j.category for j in jobs})} categories x "
          f"{len({j.seed for j in jobs})} seeds, profile {jobs[0].profile['profile']}, out {' '.join(outs)}", file=sys.stderr)
    if cfg.executor == "local":
        from ilad_bench.harness.executors import default_workers
        from ilad_bench.harness.job import prepare_shared

        prepare_shared(jobs, workers=cfg.workers or default_workers())
    # imported before the jobs run, so that a sweep of hours ends on the code it began with (a
    # checkout updated meanwhile once broke the final table's import after the results were written)
    from ilad_bench.harness import results as results_mod, tables

    results = run_jobs(jobs, cfg.executor, cfg.workers, cfg.ray_address)
    failed = [r for r in results if r.get("status") == "failed"]
    for r in failed:
        where = f" (traceback in {r['log']})" if r.get("log") else ""
        print(f"FAILED {r['job']}: {r['error']}{where}", file=sys.stderr)
        if cfg.verbose and r.get("traceback"):
            print(r["traceback"].rstrip(), file=sys.stderr)
    if failed and not cfg.verbose:
        print("(add --verbose for the tracebacks)", file=sys.stderr)
    if not failed:
        print(f"all {len(results)} job(s) finished; tables: ilad-bench table --runs {outs[0] if len(outs) == 1 else paths.runs_dir()}", file=sys.stderr)
    if cfg.table:
        found = [r for out in outs for r in results_mod.collect(Path(out))[0]]
        sys.stdout.write(tables.render(tables.build(found, reps=1000), "markdown"))
    return 1 if failed else 0
