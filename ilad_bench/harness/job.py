"""One job = (method, variant config, category, seed): prepare, train, evaluate, in a run folder.

Run folder (docs/architecture.md, "Harness"): `<out>/<method>[-<variant>]/<category>/seed<k>/`
with `config.json` (resolved), `command.txt`, `provenance.json`, `metrics.csv` +
`metrics.parquet`, `tb/`, `checkpoints/`, `train_done.json` (training returned; it pins the
final checkpoint by SHA-256) and `eval_test.json`, the final result, written last and
atomically: its presence means done; `failed.json` (error and traceback) while the job's last
start failed (the traceback is also at the end of `log.txt`; `run` prints one line, `--verbose`
the traceback). `<out>/.locks/` holds one lock per run folder while a job runs in it.
A job run again resumes where it stopped: finished jobs are skipped, an unfinished one restarts
the method from its newest checkpoint, a trained one goes straight to the final evaluation.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import math
import random
import sys
import time
import traceback
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from ilad_bench import paths
from ilad_bench.api import Agent, MethodContext, MethodSpec
from ilad_bench.checkpoints import FileCheckpointStore, MetricsLogger, append_log
from ilad_bench.demos.defaults import LARGE_NUM_DEMOS, PAPER_DELTA, PAPER_NUM_DEMOS
from ilad_bench.errors import IladBenchError, unknown_choice
from ilad_bench.harness import provenance
from ilad_bench.harness.common import DISPLAY_NAMES, NEW_DEFAULTS, RESULT_FILE, USES_DEMOS, fmt_s, result_relevant, slug
from ilad_bench.harness.evaluate import evaluate_split
from ilad_bench.io import atomic_write_json, atomic_write_text, file_lock, hash_json, read_json
from ilad_bench.profiles import method_config

#: The paper's demo settings; runs with other demo settings carry them in their label.
PAPER_DEMOS = {"num": PAPER_NUM_DEMOS, "planner": "cem", "grasp_pose": True, "delta": PAPER_DELTA}


def categories() -> tuple[str, ...]:
    """The task categories (ilad_bench.assets.categories.CATEGORIES)."""
    from ilad_bench.assets.categories import CATEGORIES

    return CATEGORIES


def check_categories(names: list[str]) -> list[str]:
    """Expand `all` and check every category name (IladBenchError listing the known ones)."""
    known = categories()
    if not names or names == ["all"]:
        return list(known)
    for n in names:
        if n not in known:
            raise unknown_choice("category", n, known)
    return list(dict.fromkeys(names))


def resolve_method(ref: str) -> MethodSpec:
    """A method by registry name (`ilad_bench.methods.load_method`) or as "module:object"
    (a plugin under development that is not installed as an entry point yet)."""
    if ":" in ref:
        mod, _, attr = ref.partition(":")
        try:
            obj = getattr(importlib.import_module(mod), attr)
        except (ImportError, AttributeError) as e:
            raise IladBenchError(f"cannot import method {ref!r}: {e}") from e
        if not isinstance(obj, MethodSpec):
            raise IladBenchError(f"{ref!r} is a {type(obj).__name__}, not an ilad_bench.api.MethodSpec")
        return obj
    from ilad_bench.methods import load_method

    return load_method(ref)


def demo_variant(prof: dict[str, Any]) -> list[str]:
    """Label parts for demo settings that differ from the paper's: the count ("large" = 1000,
    else "<n> demos"), and Tab. 3's "RRT demos", "w/o grasp poses", "delta=0.1". The one place
    a label names demo settings; tables select by the settings themselves (config.json)."""
    d = prof["demos"]
    parts = []
    if d["num"] == LARGE_NUM_DEMOS:
        parts.append("large")
    elif d["num"] != PAPER_DEMOS["num"]:
        parts.append(f"{d['num']} demos")
    if d["planner"] != PAPER_DEMOS["planner"]:
        parts.append(f"{str(d['planner']).upper()} demos")
    if not d["grasp_pose"]:
        parts.append("w/o grasp poses")
    if not math.isclose(float(d["delta"]), PAPER_DEMOS["delta"]):
        parts.append(f"delta={float(d['delta']):g}")
    return parts


def variant_label(spec: MethodSpec, cfg: Any, prof: dict[str, Any]) -> str:
    """The full variant: the method's own settings (`spec.variant(cfg)`, e.g. "T=20") then the
    demo settings when the method learns from demos (`demo_variant`), e.g. "T=20, large"."""
    parts = [p.strip() for p in str(spec.variant(cfg) or "").split(",") if p.strip()]
    if spec.needs_demos(cfg):
        parts += [p for p in demo_variant(prof) if p not in parts]
    return ", ".join(parts)


def overrides_in_label(spec: MethodSpec, prof: dict[str, Any], variant: str) -> list[str]:
    """The profile's overrides that the row label already shows: without any one of them the
    variant label would differ (`method.ilad.lambda0_prime=0` gives "lambda0'=0", `--demos 100`
    "100 demos"); and, for a method that learns from no demos, its `demos.*` overrides, which
    change nothing of its run (nor its hash, `common.result_relevant`). Results leave them out of
    their profile label (`profiles.profile_label`), so an ablation run with `--set` is a row of its
    profile's table, not a profile of its own. Only built-in profiles are re-resolved; for a
    profile file every other override stays in the label."""
    from ilad_bench.profiles import available_profiles, changes_results, is_demo_setting, load_profile

    overrides = list(prof.get("overrides", []))
    unused = [] if spec.needs_demos(build_config(spec, prof)) else [o for o in overrides if is_demo_setting(o)]
    if prof.get("profile") not in available_profiles():
        return unused
    shown = list(unused)
    for o in overrides:
        if not changes_results(o) or o in unused:
            continue
        try:
            without = load_profile(str(prof["profile"]), [x for x in overrides if x != o])
            other = variant_label(spec, build_config(spec, without), without)
        except IladBenchError:  # the rest alone is not a valid setting: keep the override in the label
            continue
        if other != variant:
            shown.append(o)
    return shown


def unlabelled_overrides(spec: MethodSpec, prof: dict[str, Any], variant: str) -> list[str]:
    """The profile's overrides that can change a result and that the row label does not show
    (`--set demos.lam=100`, `--set harness.eval_trials=20`; not `harness.cores_per_job=1`,
    not `method.ilad.lambda0_prime=0`, which is "lambda0'=0"): what the results' profile label
    adds after " + " (`profiles.label_overrides`)."""
    from ilad_bench.profiles import label_overrides

    return label_overrides(prof.get("overrides", []), overrides_in_label(spec, prof, variant))


def row_label(method: str, variant: str) -> str:
    """Table row: display name plus variant in parentheses, e.g. "ILAD (T=20, large)"."""
    name = DISPLAY_NAMES.get(method, method)
    return f"{name} ({variant})" if variant else name


@dataclasses.dataclass
class Job:
    """Everything a worker needs to run one job (picklable, for process pools and Ray)."""

    method: str
    """Method reference: registry name or "module:object"."""
    category: str
    seed: int
    profile: dict[str, Any]
    """Resolved profile (overrides applied)."""
    out: str
    """Root of the run folders."""
    command: str = ""
    """The command line that made the job (for command.txt)."""
    cores: int = 1
    """CPU cores the executor gives this job (the task's rollout workers when
    `harness.cores_per_job` is 0)."""

    def resolve(self) -> tuple[MethodSpec, Any, str, Path]:
        """(spec, method config, variant label, run folder)."""
        spec = resolve_method(self.method)
        cfg = build_config(spec, self.profile)
        variant = variant_label(spec, cfg, self.profile)
        folder = spec.name + (f"-{slug(variant)}" if variant else "")
        return spec, cfg, variant, Path(self.out) / folder / self.category / f"seed{self.seed}"

    @property
    def name(self) -> str:
        """Short job name for progress lines."""
        method = self.method.split(":")[0].split(".")[-1] if ":" in self.method else self.method
        return f"{method}/{self.category}/seed{self.seed}"


def scoped_profile(spec: MethodSpec, prof: dict[str, Any]) -> dict[str, Any]:
    """Resolved profile `prof` as a job of `spec` sees it: only its own method's settings
    (`profiles.for_method` over the fields of the method's config)."""
    from ilad_bench.profiles import for_method

    return for_method(prof, spec.name, {f.name for f in dataclasses.fields(spec.config_cls)})


def build_config(spec: MethodSpec, prof: dict[str, Any]) -> Any:
    """The method's config from its defaults and `[method.<name>]`. A `num_demos` field is set
    from `demos.num` (`--demos N`), the one place the demo count is chosen. The config is then
    checked by its own `validate()` when it has one (the built-in methods' rules live on
    `learning.trainer.PGConfig`, which the trainer calls too), plus the policy's input
    normalization against whether the method has demos (`trainer.resolve_obs_norm`); an error
    names the setting as `method.<name>.<field>`."""
    from ilad_bench.profiles import method_setting_error

    cfg = method_config(spec.config_cls, prof, spec.name)
    if "num_demos" in {f.name for f in dataclasses.fields(cfg)}:
        section = prof.get("method", {}).get(spec.name, {})
        num = int(prof["demos"]["num"])
        if "num_demos" in section and int(section["num_demos"]) != num:
            raise IladBenchError(
                f"method.{spec.name}.num_demos={section['num_demos']} disagrees with demos.num={num}; "
                "set the demo count with --demos N (or --set demos.num=N) only"
            )
        cfg = dataclasses.replace(cfg, num_demos=num)
    try:
        if callable(getattr(cfg, "validate", None)):
            cfg.validate()
        from ilad_bench.learning.trainer import PolicyConfig, resolve_obs_norm

        if isinstance(cfg, PolicyConfig):
            resolve_obs_norm(cfg, spec.name, bool(spec.needs_demos(cfg)))
    except IladBenchError as e:
        raise method_setting_error(spec.name, cfg, e) from None
    return cfg


def is_done(run_dir: Path) -> bool:
    """Whether `run_dir` holds a readable final result."""
    try:
        data = read_json(run_dir / RESULT_FILE)
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and "success_at_end" in data


def _import_factory(ref: str) -> Callable[..., Any]:
    mod, _, attr = ref.partition(":")
    try:
        module = importlib.import_module(mod)
    except ModuleNotFoundError as e:
        if e.name is None or not (mod == e.name or mod.startswith(e.name + ".")):
            raise  # the module exists but a dependency of it is missing: its own error
        raise IladBenchError(f"task factory {ref!r}: no module named {e.name!r}") from e
    try:
        return getattr(module, attr)
    except AttributeError as e:
        raise IladBenchError(f"task factory {ref!r}: module {mod!r} has no attribute {attr!r}") from e


def _object_ids(prof: dict[str, Any], category: str) -> tuple[list[str] | None, list[str] | None, dict[str, Any]]:
    """Train and test object ids (limited by the profile) and the asset hashes; builds missing
    assets under a lock shared by all jobs. (None, None, {}) when assets are not used."""
    task = prof["task"]
    if not task["build_assets"]:
        return None, None, {}
    from ilad_bench import assets

    ids: dict[str, list[str]] = {}
    hashes: dict[str, Any] = {}
    for split, limit in (("train", task["train_objects"]), ("test", task["test_objects"])):
        all_ids = list(assets.object_ids(category, split))
        chosen = all_ids[: int(limit)] if int(limit) > 0 else all_ids
        with file_lock(paths.cache_dir() / ".locks" / f"{category}-{split}.lock"):
            objs = assets.load_objects(category, split, object_ids=chosen, build=True)
        ids[split] = [o.object_id for o in objs]
        hashes[split] = provenance.hash_assets(objs)
    return ids["train"], ids["test"], hashes


def _takes_keyword(fn: Callable[..., Any], name: str) -> bool:
    """Whether `fn` accepts the keyword argument `name` (by name or through **kwargs)."""
    import inspect

    params = inspect.signature(fn).parameters.values()
    return any(p.kind is p.VAR_KEYWORD or (p.name == name and p.kind is not p.POSITIONAL_ONLY) for p in params)


def _make_factory(prof: dict[str, Any], cfg: Any, category: str, object_ids: list[str] | None,
                  env_kwargs: dict[str, Any] | None = None, workers: int = 1) -> Any:
    task = prof["task"]
    factory = _import_factory(task["factory"])
    obs_mode = getattr(cfg, "obs_mode", None) or task["obs_mode"]
    kwargs: dict[str, Any] = {"obs_mode": obs_mode, "backend": task["backend"]}
    # how CPU rollouts run (not hashed: the same numbers either way), for factories that take it
    if task.get("rollout") is not None and _takes_keyword(factory, "rollout"):
        kwargs["rollout"] = task["rollout"]
    if _takes_keyword(factory, "workers"):
        kwargs["workers"] = int(workers)
    if object_ids is not None:
        kwargs["object_ids"] = object_ids
    if env_kwargs:
        kwargs["env_kwargs"] = env_kwargs
    return factory(category, **kwargs)


def make_tasks(prof: dict[str, Any], cfg: Any, category: str, env_kwargs: dict[str, Any] | None = None,
               workers: int = 1) -> dict[str, Any]:
    """The job's task factories on its train and test objects (building missing assets), their
    CPU rollouts split over `workers` processes:
    {"train": factory, "test": factory, "train_ids", "test_ids", "asset_hashes"}."""
    train_ids, test_ids, hashes = _object_ids(prof, category)
    return {
        "train": _make_factory(prof, cfg, category, train_ids, env_kwargs, workers),
        "test": _make_factory(prof, cfg, category, test_ids, env_kwargs, workers),
        "train_ids": train_ids,
        "test_ids": test_ids,
        "asset_hashes": hashes,
    }


def job_from_run_dir(run_dir: Path) -> Job:
    """Rebuild the Job of a run folder from its config.json."""
    try:
        config = read_json(Path(run_dir) / "config.json")
    except (OSError, ValueError) as e:
        raise IladBenchError(f"{run_dir} is not a run folder (no readable config.json: {e})") from e
    out = Path(run_dir).resolve().parent.parent.parent
    return Job(method=config["method_ref"], category=config["category"], seed=int(config["seed"]),
               profile=config["profile"], out=str(out), command="")


def prepare_shared(jobs: list["Job"], workers: int = 1) -> None:
    """Build the assets and demonstrations the jobs share, once, before they start (each job
    would otherwise build them under a lock while the others wait); demos with `workers`
    processes."""
    done: set[tuple[str, str]] = set()
    for job in jobs:
        spec, cfg, _, run_dir = job.resolve()
        if is_done(run_dir):
            continue
        prof = job.profile
        key = (job.category, hash_json({k: prof[k] for k in ("task", "demos")}))
        if key in done:
            continue
        needs = spec.needs_demos(cfg)
        if not needs and (job.category, "assets") in done:
            continue
        train_ids = _object_ids(prof, job.category)[0]
        done.add((job.category, "assets"))
        if needs:
            print(f"preparing demos for {job.category} ({prof['demos']['num']}, {prof['demos']['planner']}) "
                  f"with {workers} worker(s)", file=sys.stderr, flush=True)
            demo_path(prof, job.category, train_ids, workers=max(workers, int(prof["demos"]["workers"])))
            done.add(key)


def demo_path(prof: dict[str, Any], category: str, train_ids: list[str] | None, workers: int | None = None) -> Path:
    """The job's demo dataset, made on its training objects `train_ids` (the policy trains on
    the same ones; None: the demo profile's own choice)."""
    from ilad_bench.demos import ensure_demos

    d = prof["demos"]
    new = {k: d.get(k, default) for k, default in NEW_DEFAULTS["demos"].items()}  # profiles of earlier runs lack them
    # parallel jobs on one dataset: `demos.generate` holds the dataset's own lock
    return Path(
        ensure_demos(category, int(d["num"]), planner=d["planner"], grasp_pose=bool(d["grasp_pose"]),
                     delta=float(d["delta"]), profile=d["profile"], execute=str(new["execute"]), lam=float(new["lam"]),
                     reach_open=float(new["reach_open"]), base_weight=float(new["base_weight"]),
                     grasp_trials=int(new["grasp_trials"]), close_steps=int(new["close_steps"]),
                     workers=int(d["workers"]) if workers is None else workers, object_ids=train_ids)
    )


def _check_same_demos(run_dir: Path, previous: dict[str, Any], demos_id: dict[str, Any]) -> None:
    """Refuse to resume a run on demos other than those it started with (the dataset's identity
    is its content hash, recorded in `previous`, the folder's provenance.json): the checkpoints
    learned from the others."""
    before = (previous.get("demos") or {}).get("sha256")
    if before is not None and before != demos_id["sha256"]:
        raise IladBenchError(
            f"{run_dir} was trained on demos with SHA-256 {before[:12]}..., but {demos_id['path']} now has "
            f"{demos_id['sha256'][:12]}...; resuming would mix the two: restore that dataset, or delete {run_dir} to start over"
        )


def _load_demos(path: Path) -> Any:
    from ilad_bench.demos import load_dataset

    return load_dataset(path)


class _Progress:
    """Plain progress lines for one job: iteration, rate, current success, time left."""

    def __init__(self, job: Job, logger: MetricsLogger, total: int | None, every_s: float):
        self.job, self.logger, self.total, self.every_s = job, logger, total, every_s
        self.t0 = time.monotonic()
        self.first_it: int | None = None
        self.last_print = 0.0
        self.success: float | None = None

    def update(self, it: int, force: bool = False) -> None:
        now = time.monotonic()
        if self.first_it is None:
            self.first_it = it - 1
        if not force and now - self.last_print < self.every_s:
            return
        self.last_print = now
        done = it - self.first_it
        rate = done / max(now - self.t0, 1e-9)
        total = f"/{self.total}" if self.total else ""
        eta = ""
        if self.total and rate > 0:
            eta = f"  left ~{fmt_s((self.total - it - 1) / rate)}"
        succ = "" if self.success is None else f"  train success {self.success:.2f}"
        # iteration `it` counts from 0: it + 1 iterations are done
        self.logger.info(f"iteration {it + 1}{total}  {rate * 60:.1f} it/min{succ}{eta}")


@contextlib.contextmanager
def _rng_preserved() -> Iterator[None]:
    """Restore the torch, numpy and `random` global RNG states on exit."""
    import torch

    np_state, py_state = np.random.get_state(), random.getstate()
    with torch.random.fork_rng(devices=[]):
        try:
            yield
        finally:
            np.random.set_state(np_state)
            random.setstate(py_state)


def hand_interface() -> dict[str, Any]:
    """The hand's control interface runs train and are evaluated with (the task's default control
    mode; recorded in config.json and hashed, so results of interface v1, which had no such entry,
    never mix with v2's)."""
    from ilad_bench.tasks.agents import floating_allegro as fa

    return fa.interface_key(fa.CONTROL_MODE)


def _rehash(config: dict[str, Any], demos_hashed: bool = False) -> str | None:
    """The config hash of a stored config.json under today's rules, or with `demos_hashed` the
    rule before session 29 (`result_relevant`); None if it is malformed."""
    try:
        return hash_json(result_relevant(config, demos_hashed))
    except (KeyError, TypeError, AttributeError):
        return None


#: What a failed job leaves in its run folder (removed when the job next starts).
FAILED_FILE = "failed.json"


class RunFolderRefused(IladBenchError):
    """A job refused its run folder (in use by another `run`, holding another configuration's
    run, or with no readable config.json): the folder is not this job's, so its failure is
    reported but not recorded there (no failed.json, nothing appended to log.txt)."""


def run_job(job: Job) -> dict[str, Any]:
    """Run one job to completion (or skip it when done); return a summary dict with `status`
    ("done", "skipped" or "failed"), `run_dir` and, when finished, `success_at_end`. A failure
    is summarized in one line (`error`); its traceback goes to the run folder's log.txt and
    failed.json (`log`), and comes back as `traceback` for `run --verbose`."""
    run_dir = None
    try:
        resolved = job.resolve()
        run_dir = resolved[3]
        return _run_job(job, resolved)
    except RunFolderRefused as e:
        return _failed(job, None, failure_line(e), traceback.format_exc())
    except Exception as e:  # noqa: BLE001 - a failed job must not stop the sweep
        return _failed(job, run_dir, failure_line(e), traceback.format_exc())


def lost_job(job: Job, cause: BaseException) -> dict[str, Any]:
    """The failure summary of a job whose worker process died (`procs.WorkerDied`): the job could
    not record it itself, so it is recorded here, in the parent, as `run_job` records failures
    (log.txt, failed.json); the next run resumes the job from its newest checkpoint."""
    try:
        run_dir: Path | None = job.resolve()[3]
    except Exception:  # noqa: BLE001 - the summary alone still reports the death
        run_dir = None
    return _failed(job, run_dir, f"{cause}; the next `ilad-bench run` resumes it from its newest checkpoint",
                   f"{type(cause).__name__}: {cause} (the process died; no traceback)\n")


def _failed(job: Job, run_dir: Path | None, error: str, tb: str) -> dict[str, Any]:
    """A failed job's summary ({job, status, error, traceback}, and `log` when the failure is
    recorded in the run folder: `_record_failure`; nothing is recorded without one)."""
    summary = {"job": job.name, "status": "failed", "error": error, "traceback": tb}
    log = None if run_dir is None else _record_failure(run_dir, job.command, summary)
    return summary if log is None else {**summary, "log": str(log)}


def failure_line(e: BaseException) -> str:
    """One line naming a job's failure: the suite's own message as it is; anything else as its
    type, message and the innermost frame that raised it (file:line in function)."""
    msg = " ".join(str(e).split()) or "(no message)"
    if isinstance(e, IladBenchError):
        return msg
    frames = traceback.extract_tb(e.__traceback__)
    where = f" (at {Path(frames[-1].filename).name}:{frames[-1].lineno} in {frames[-1].name})" if frames else ""
    return f"{type(e).__name__}: {msg}{where}"


def _record_failure(run_dir: Path, command: str, summary: dict[str, Any]) -> Path | None:
    """Append the failure's traceback to the run folder's log.txt and mark the folder with
    failed.json (the next start of the job removes it); returns the log's path, None when the
    folder does not exist yet (the job failed before making it: nothing to mark)."""
    try:
        if not run_dir.is_dir():
            return None
        append_log(run_dir, f"FAILED: {summary['error']}\n{summary['traceback'].rstrip()}")
        atomic_write_json(run_dir / FAILED_FILE, {"error": summary["error"], "traceback": summary["traceback"],
                                                   "time": time.strftime("%Y-%m-%dT%H:%M:%S"), "command": command})
        return run_dir / "log.txt"
    except Exception:  # noqa: BLE001 - reporting must not hide the failure itself
        return None


def _run_job(job: Job, resolved: tuple[MethodSpec, Any, str, Path] | None = None) -> dict[str, Any]:
    """One job under its run folder's lock (kept beside the folders, so a refused job leaves
    nothing behind): a second `run` on a busy folder is refused, not run twice. `resolved`:
    `job.resolve()`, when the caller has it."""
    from filelock import Timeout

    resolved = resolved or job.resolve()
    run_dir = resolved[3]
    rel = run_dir.relative_to(Path(job.out)) if run_dir.is_relative_to(Path(job.out)) else Path(run_dir.name)
    lock = file_lock(Path(job.out) / ".locks" / ("-".join(rel.parts) + ".lock"))
    try:
        lock.acquire(timeout=0)
    except Timeout:
        raise RunFolderRefused(f"{run_dir} is in use by another `ilad-bench run` (lock {lock.lock_file}); "
                             "wait for it to finish, or use another --out") from None
    try:
        return _run_job_locked(job, resolved)
    finally:
        lock.release()


def _unreadable_config(run_dir: Path, config: dict[str, Any], config_hash: str, known: set[str | None]) -> None:
    """config.json of `run_dir` is unreadable or missing: rebuild it when the folder provably holds this
    configuration's run (a finished result carrying one of its `known` hashes), refuse otherwise."""
    try:
        res = read_json(run_dir / RESULT_FILE)
    except (OSError, ValueError):
        res = None
    if isinstance(res, dict) and res.get("config_hash") in known:
        atomic_write_json(run_dir / "config.json", {**config, "config_hash": config_hash})
        return
    raise RunFolderRefused(f"{run_dir / 'config.json'} is unreadable or missing, so nothing says which configuration this folder's "
                         "run has; delete the folder to restart it, or use another --out")


def run_config(job: Job, resolved: tuple[MethodSpec, Any, str, Path]) -> dict[str, Any]:
    """The run folder's config.json (without its config_hash): method, variant and row label,
    category, seed, the resolved profile, the method's resolved config, whether it uses demos
    (`uses_demos`: when not, the profile's `[demos]` is not hashed) and the hand interface.
    `resolved` is `job.resolve()`."""
    spec, cfg, variant, _ = resolved
    return {
        "method": spec.name,
        "method_ref": job.method,
        "variant": variant,
        "label": row_label(spec.name, variant),
        "category": job.category,
        "seed": job.seed,
        "profile": job.profile,
        "method_config": dataclasses.asdict(cfg),
        USES_DEMOS: bool(spec.needs_demos(cfg)),
        "interface": hand_interface(),
    }


def job_context(prof: dict[str, Any], task: Any, seed: int, run_dir: Path, *, rng: np.random.Generator, logger: Any,
                checkpoints: Any, demos_file: Path | None = None,
                report: Callable[[int, dict[str, float], Agent], None] | None = None) -> MethodContext:
    """The `MethodContext` the harness hands a method (training, and `ilad-bench eval`'s
    `load_agent`): the train task, the job's seed and rng, its logger and checkpoint store, the
    demos (loaded on first use) when `demos_file` is given, and the torch device of the
    profile's backend. (Outside the harness: `learning.context.local_context`.)"""
    device = "cuda" if str(prof["task"]["backend"]).startswith("physx_cuda") else "cpu"
    kwargs: dict[str, Any] = {} if report is None else {"report": report}
    return MethodContext(task=task, seed=seed, rng=rng, logger=logger, checkpoints=checkpoints, run_dir=run_dir,
                         load_demos=(lambda: _load_demos(demos_file)) if demos_file is not None else None,
                         device=device, **kwargs)


def _check_folder(run_dir: Path, config: dict[str, Any]) -> tuple[str, dict[str, Any] | None]:
    """(config hash, the finished result or None) of `run_dir` for a job of `config`. Refuses a
    folder that holds another configuration's run, or a result its config.json disowns; an
    unreadable or deleted config.json is rebuilt only when the result proves it
    (`_unreadable_config`)."""
    config_hash = hash_json(result_relevant(config))
    before_s29 = _rehash(config, demos_hashed=True)  # every run hashed [demos]; differs only without demos
    cfg_file = run_dir / "config.json"
    known_hashes = {config_hash, before_s29}
    if cfg_file.exists():
        try:
            old = read_json(cfg_file)
            if not isinstance(old, dict):
                raise ValueError("not a JSON object")
        except ValueError:
            _unreadable_config(run_dir, config, config_hash, known_hashes)
            old = {"config_hash": config_hash}
        # re-hashed from its content: folders written before a hash change are still recognized
        if (config_hash not in (old.get("config_hash"), _rehash(old))
                and before_s29 not in (old.get("config_hash"), _rehash(old, demos_hashed=True))):
            raise RunFolderRefused(
                f"{run_dir} holds a run with a different configuration; use another --out, or delete the folder to restart it"
            )
        known_hashes.add(old.get("config_hash"))
    elif (run_dir / RESULT_FILE).exists() or (run_dir / "checkpoints").exists():
        _unreadable_config(run_dir, config, config_hash, known_hashes)  # config.json deleted: the same rule
    if not is_done(run_dir):
        return config_hash, None
    res = read_json(run_dir / RESULT_FILE)
    if res.get("config_hash") not in known_hashes:
        raise RunFolderRefused(f"{run_dir / RESULT_FILE} was made with another configuration than its config.json says; "
                             "delete the folder to restart it")
    return config_hash, res


def seed_job(seed: int, torch_threads: int) -> np.random.Generator:
    """Seed Python's, numpy's and torch's global RNGs from the job's seed and set torch's
    threads (`harness.torch_threads`); returns the job's own numpy Generator (`ctx.rng`). The
    thread count is part of what a run computes: another count changes the last bits of torch's
    reductions, and the contact dynamics amplify them (a cpu-profile ILAD policy re-evaluated with
    2 threads instead of 1: success_at_end 0.12 instead of 0.18 on the same 50 trials), so
    `ilad-bench eval` sets it as the run did."""
    import torch

    torch.set_num_threads(int(torch_threads))
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    return np.random.default_rng(seed)


#: The evaluation figures a learning-curve point logs (eval_train/*, eval_test/*).
CURVE_KEYS = ("success_at_end", "success_once", "return", "lifted_at_end", "goal_dist_at_end")


def _run_job_locked(job: Job, resolved: tuple[MethodSpec, Any, str, Path]) -> dict[str, Any]:
    """Check the folder, prepare (tasks, demos, provenance, resume state), train with the
    learning-curve evaluations, evaluate on the unseen objects, write the result."""
    spec, cfg, variant, run_dir = resolved
    summary = {"job": job.name, "run_dir": str(run_dir)}
    prof = job.profile
    h = prof["harness"]
    config = run_config(job, resolved)
    config_hash, finished = _check_folder(run_dir, config)
    if finished is not None:
        return {**summary, "status": "skipped", "success_at_end": finished["success_at_end"]}
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / FAILED_FILE).unlink(missing_ok=True)  # an earlier failure: this start replaces it
    atomic_write_json(run_dir / "config.json", {**config, "config_hash": config_hash})
    atomic_write_text(run_dir / "command.txt", job.command + "\n")
    rng = seed_job(job.seed, int(h["torch_threads"]))

    # -- prepare: tasks, demos, provenance, the checkpoint to resume from ------------------------
    cores = int(h.get("cores_per_job") or 0) or int(job.cores)  # 0: what the executor gives the job
    if cores < 1:
        raise IladBenchError(f"harness.cores_per_job={h.get('cores_per_job')}: give 0 (the executor's share) or a positive count")
    tasks = make_tasks(prof, cfg, job.category, workers=cores)
    train_task, test_task, test_ids = tasks["train"], tasks["test"], tasks["test_ids"]
    demos_file = demo_path(prof, job.category, tasks["train_ids"]) if spec.needs_demos(cfg) else None
    demos_id = None if demos_file is None else {"path": str(demos_file), "sha256": provenance.hash_path(demos_file)}
    store0 = FileCheckpointStore(run_dir, keep=int(h["keep_checkpoints"]))
    found = store0.load_latest()
    resume_it = None if found is None else found[0]
    try:  # a resume: the folder's record of the earlier attempts, read once for both uses below
        previous = read_json(run_dir / "provenance.json") if resume_it is not None else None
    except (OSError, ValueError):
        previous = None  # no readable record: the config hash already pins the demo settings
    if previous is not None and demos_id is not None:
        _check_same_demos(run_dir, previous, demos_id)
    current = provenance.collect(job.method, spec, assets=tasks["asset_hashes"], demos=demos_id)
    prov = provenance.with_attempts(current, previous, resume_it)
    atomic_write_json(run_dir / "provenance.json", prov)
    elapsed_before = 0.0 if found is None else float(found[2].get("elapsed_s", 0.0))
    curve_before = 0.0 if found is None else float(found[2].get("curve_s", 0.0))  # 0 in checkpoints before it
    # checkpoint c = c iterations done: rows of iterations >= c came from a killed attempt and
    # are redone (api.CheckpointStore)
    rows = None if found is None else found[2].get("metrics")  # the rows the checkpoint was saved with
    logger = MetricsLogger(run_dir, prefix=f"[{job.name}] ", resume_after=-1 if resume_it is None else resume_it - 1, rows=rows)
    del found
    store = FileCheckpointStore(run_dir, keep=int(h["keep_checkpoints"]), rng=rng, logger=logger, elapsed_s=elapsed_before,
                                curve_s=curve_before)
    progress = _Progress(job, logger, getattr(cfg, "iterations", None), float(h["progress_every_s"]))
    if resume_it is not None:
        logger.info(f"resuming from checkpoint of iteration {resume_it}")

    # -- training, with the learning-curve evaluations on the training objects -----------------
    num_envs = int(prof["task"]["num_envs"])
    eval_seed = int(h["eval_seed"])
    state = {"last_it": None, "last_agent": None, "evaluated": set()}

    def curve_point(it: int, agent: Agent, split: str, task: Any, trials: int) -> dict[str, Any]:
        # a learning-curve evaluation must not change training: global RNGs are put back. A
        # fresh env each time: a PhysX scene is not history-independent across seeded resets, and
        # a resumed run must evaluate exactly as an uninterrupted one (measured: the 4th evaluation
        # in a reused env differed from the 2nd in a fresh one, interface v2)
        t0 = time.monotonic()
        with _rng_preserved():
            res = evaluate_split(agent, task, split, trials, num_envs, eval_seed)
        store.add_curve_time(time.monotonic() - t0)
        logger.scalars(it, {f"eval_{split}/{k}": res[k] for k in CURVE_KEYS if res.get(k) is not None})
        return res

    def eval_train(it: int, agent: Agent) -> None:
        res = curve_point(it, agent, "train", train_task, int(h["eval_train_trials"]))
        progress.success = res["success_at_end"]
        state["evaluated"].add(it)

    def report(it: int, metrics: dict[str, float], agent: Agent) -> None:
        logger.scalars(it, {f"train/{k}": v for k, v in metrics.items()})
        state["last_it"], state["last_agent"] = it, agent
        test_every = int(h.get("test_every", 0) or 0)
        if test_every > 0 and it % test_every == 0:
            # the generalization curve: the final test's trials on the unseen objects
            curve_point(it, agent, "test", test_task, int(h["eval_trials"]))
        every = int(h["eval_every"])
        evaluated = every > 0 and it % every == 0
        if evaluated:
            eval_train(it, agent)
        # after this iteration's own evaluations, so the row's times include them
        logger.scalars(it, {"time/elapsed_s": store.elapsed_s(), "time/curve_eval_s": store.curve_s})
        progress.update(it, force=evaluated)

    ctx = job_context(prof, train_task, job.seed, run_dir, rng=rng, logger=logger, checkpoints=store,
                      demos_file=demos_file, report=report)
    try:
        done_file = run_dir / "train_done.json"
        if not done_file.exists():
            spec.train(cfg, ctx)
            if state["last_it"] is not None and int(h["eval_every"]) > 0 and state["last_it"] not in state["evaluated"]:
                eval_train(state["last_it"], state["last_agent"])
            logger.flush()
            latest_its = store.iterations()
            if not latest_its:
                raise IladBenchError(f"method {spec.name!r} finished training without saving a checkpoint (ctx.checkpoints.save)")
            atomic_write_json(done_file, {"iteration": latest_its[-1], "train_wall_s": store.elapsed_s(),
                                          "curve_wall_s": store.curve_s,
                                          **store.fingerprint(latest_its[-1])})
        done = read_json(done_file)
        train_wall = float(done.get("train_wall_s", 0.0))
        curve_wall = None if done.get("curve_wall_s") is None else float(done["curve_wall_s"])  # absent before session 31
        it, ckpt_state = store.load_finished(done)
        # -- the final evaluation on the unseen objects; the result is written last ------------
        agent = spec.load_agent(cfg, ckpt_state, ctx)
        t0 = time.monotonic()
        res = evaluate_split(agent, test_task, "test", int(h["eval_trials"]), num_envs, eval_seed)
        result = {
            **{k: config[k] for k in ("method", "variant", "label", "category", "seed")},
            "profile": prof["profile"],
            "overrides": list(prof.get("overrides", [])),
            "overrides_in_label": overrides_in_label(spec, prof, config["variant"]),
            "split": "test",
            "iteration": it,
            "test_objects": test_ids,
            "train_wall_s": train_wall,
            # the part of train_wall_s spent in learning-curve evaluations (eval_every, test_every)
            "curve_wall_s": curve_wall,
            "eval_wall_s": time.monotonic() - t0,
            "config_hash": config_hash,
            **res,
        }
        # modules import lazily: an edit of the suite's code while the job ran reaches what
        # imported after it; the attempt's record says so (its revision marked in the leaderboard)
        edited = provenance.note_code_change(prov, provenance.git_revision())
        if edited is not None:
            atomic_write_json(run_dir / "provenance.json", edited)
            logger.info("warning: the suite's Python source changed while this attempt ran (provenance.json, the last "
                        "attempt's git_at_end): code imported after the edit ran the new version; rerun it on a fixed checkout")
        atomic_write_json(run_dir / RESULT_FILE, result)
        lifted = "" if res.get("lifted_at_end") is None else f", lifted_at_end {res['lifted_at_end']:.2f}"
        logger.info(f"done: test success_at_end {res['success_at_end']:.2f}, success_once {res['success_once']:.2f}{lifted} "
                    f"({res['trials']} trials, train {fmt_s(train_wall)}"
                    + ("" if not curve_wall else f", {fmt_s(curve_wall)} of it curve evaluations") + ")")
    finally:
        logger.close()
    return {**summary, "status": "done", "success_at_end": result["success_at_end"], "train_wall_s": train_wall}
