"""The method plugin API: what a method is, and what the harness hands it.

A method is a `MethodSpec` object published under the entry-point group `ilad_bench.methods`
(`name = "module:object"`). The built-in methods in `baselines/` register in the project's own
pyproject.toml the same way a third-party package does. The harness owns seeds, run folders,
evaluation and tables; the method owns only training and acting:

    spec.train(cfg, ctx)                  # trains; reports each iteration; checkpoints via ctx
    agent = spec.load_agent(cfg, state, ctx)   # rebuilds an acting policy from a checkpoint
    action = agent.act(obs, deterministic=True)   # (B, 22) float32 torch tensor in [-1, 1]

Observations are dicts of batched torch tensors, as the relocate tasks return them:
`obs["state"]` (B, D) and `obs["object_pointcloud"]` (B, N, 3). Iterations count from 0;
checkpoint n holds the state after n finished iterations (`CheckpointStore`). docs/plugins.md
has the whole contract; `ilad-bench methods NAME` prints a method's config fields.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np

Obs = dict  # dict[str, torch.Tensor], batched on the first axis


@runtime_checkable
class VecEnv(Protocol):
    """A batched environment (ManiSkill's GPU envs, or CPU envs in worker processes) with
    torch tensors in and out, leading dimension `num_envs`, auto-reset off. Optional (the
    suite's envs have it): `object_ids() -> list[str]`, the object of each env's episode, which
    the evaluation records per trial (`harness.evaluate`)."""

    num_envs: int
    max_episode_steps: int
    single_action_dim: int

    def reset(self, seed: int | list[int] | None = None, options: dict | None = None) -> tuple[Obs, dict]: ...

    def step(self, action: Any) -> tuple[Obs, Any, Any, Any, dict]: ...

    def close(self) -> None: ...


class TaskFactory(Protocol):
    """Makes environments of the task a run trains on (train split objects by default)."""

    env_id: str
    category: str

    def make(self, num_envs: int, *, split: str = "train", seed: int = 0) -> VecEnv:
        """Create `num_envs` parallel environments on objects of `split`."""
        ...


class DemoDataset(Protocol):
    """Demonstrations for a category (issue 4's dataset), as the methods consume them."""

    def __len__(self) -> int: ...

    def trajectories(self) -> list[dict[str, Any]]:
        """Each: {"obs": {"state": (T, D), "object_pointcloud": (T, N, 3)}, "actions": (T, A),
        "object_id": str} as float32 numpy arrays, T varying per trajectory. Observations and
        actions have the same T rows: obs[t] is the observation in which actions[t] was taken
        (the file keeps T + 1 observations; the one after the last action is dropped). Actions
        are the task's normalized actions, in [-1, 1], as `VecEnv.step` takes them."""
        ...


class Logger(Protocol):
    """Scalar logging (CSV/Parquet and TensorBoard behind it) and human messages."""

    def scalars(self, step: int, values: dict[str, float]) -> None: ...

    def info(self, message: str) -> None: ...


class CheckpointStore(Protocol):
    """Atomic checkpoints in the run folder. `latest()` is how a method resumes.

    The number is the count of FINISHED iterations: after `ctx.report(k, ...)` for iteration k
    (counting from 0), save `save(k + 1, state)`; `save(0, ...)` is the state before any
    iteration, and the last checkpoint is `save(cfg.iterations, ...)`. A resumed run gets
    `(n, state)` from `latest()` and continues with iteration n; the harness keeps the metrics
    rows of iterations < n and drops the rest (`harness.job`). Saving `save(k, ...)` after
    iteration k therefore loses row k on resume."""

    def save(self, iteration: int, state: dict[str, Any]) -> Path:
        """Save `state` (a dict; torch.save-able) as checkpoint `iteration` = iterations done."""
        ...

    def latest(self) -> tuple[int, dict[str, Any]] | None:
        """(iterations done, state as saved) of the newest loadable checkpoint, or None for a
        fresh run; the production store also restores the RNG states saved with it."""
        ...


@runtime_checkable
class Agent(Protocol):
    """An acting policy: batched observations in, batched actions in [-1, 1] out."""

    def act(self, obs: Obs, deterministic: bool = True) -> Any:
        """(B, A) actions for a dict of (B, ...) torch tensors (on the env's device). Return a
        float32 torch tensor (the built-ins do; any device): the harness hands it to
        `VecEnv.step` unchanged, under `torch.no_grad()`. The suite's envs also accept a numpy
        array; values outside [-1, 1] are clipped."""
        ...


@dataclasses.dataclass
class MethodContext:
    """Everything the harness hands a method for one (method, category, seed) job."""

    task: TaskFactory
    """Environment factory for the job's category (train split for training)."""
    seed: int
    """The job's seed; `rng` and torch are already seeded from it."""
    rng: np.random.Generator
    """Seeded numpy generator for the method's own randomness."""
    logger: Logger
    checkpoints: CheckpointStore
    run_dir: Path
    load_demos: Callable[[], DemoDataset] | None = None
    """Present when the method's `needs_demos(cfg)` is true (else None); loads the job's demos.
    Outside the harness pass one to `learning.context.local_context(..., load_demos=...)`."""
    report: Callable[[int, dict[str, float], Agent], None] = lambda it, metrics, agent: None
    """Call once per training iteration k = 0, 1, ... (then `checkpoints.save(k + 1, ...)`):
    the harness logs `metrics` as row k and, on its schedule, evaluates `agent` on training
    objects for the learning curves."""
    device: str = "cpu"


@dataclasses.dataclass(frozen=True)
class MethodSpec:
    """A method plugin."""

    name: str
    """Short name used on the command line (`--method NAME`)."""
    summary: str
    """One line for `ilad-bench methods`."""
    config_cls: type
    """Typed dataclass; defaults are the paper's values. Its field docstrings are what
    `ilad-bench methods NAME` prints; profiles set fields in `[method.<name>]` sections keyed by
    `name` (a method without one runs with these defaults), `--set method.<name>.FIELD=VALUE`."""
    train: Callable[[Any, MethodContext], None]
    """Train to completion (resuming from `ctx.checkpoints.latest()` when present)."""
    load_agent: Callable[[Any, dict[str, Any], MethodContext], Agent]
    """Rebuild an acting agent from a checkpoint state."""
    needs_demos: Callable[[Any], bool] = lambda cfg: False
    """Whether the harness must provide demonstrations for this config."""
    variant: Callable[[Any], str] = lambda cfg: ""
    """Label of the config's own settings for table rows, e.g. "T=20" (empty: none to name). The
    harness appends the demo settings of methods that use demos ("large", "RRT demos"); tables
    select rows by the configs themselves, so the label is for people only."""
