"""`ilad-bench bench control`: the scripted oracle (`ilad_bench.tasks.oracle`) under Gaussian
action noise, with the old and the new hand interface side by side.

For each category and noise std, the oracle's normalized actions get N(0, std^2) noise per
component, clipped to [-1, 1], and the episodes run to the task's horizon under the harness's
evaluation protocol (`ilad_bench.harness.evaluate`: episode i resets with seed `seed + i`). Both
interfaces see the same resets and the same noise draws. The cells of one (category, interface)
share one env and run in noise order; an env already stepped is not history-independent
(docs/tasks.md, "Determinism"), so a cell repeats exactly with the same `--noise` list, or with
any list under `--history-independent` (a scene rebuild per episode, about twice the time).

  v1  `pd_joint_delta_pos` (every joint by bounded deltas; the first datasets and results)
  v2  `pd_base_delta_finger_pos` (the default: base deltas, absolute finger targets with a lead
      limit and a command filter; `ilad_bench.tasks.agents.floating_allegro`)

An RL policy's exploration noise is of this kind (the policy's initial std is 1.0 in normalized
actions), so the table shows how much of a grasp survives it under each interface. Where it does
the damage: `--noise-on` puts the noise on some action groups only (`NOISE_GROUPS`: the base's
translation or rotation, the fingers) and `--noise-phase` only while the oracle grasps (approach,
descend, close) or only while it lifts and carries (`NOISE_PHASES`); docs/tasks.md, "Where the
noise acts". The columns
are `success_at_end` (object within 0.1 m of the goal at the last step) and `lifted_at_end`
(held above its resting height at the last step).
"""

from __future__ import annotations

import csv
import dataclasses
import io
from pathlib import Path
from typing import Any, Literal

import torch
import tyro

from ilad_bench.api import Agent, Obs
from ilad_bench.errors import IladBenchError, unknown_choice
from ilad_bench.tasks.agents import floating_allegro as fa
from ilad_bench.tasks.oracle import PHASES, OracleConfig, RelocateOracle

#: Interface label -> control mode, in the table's column order.
INTERFACES: dict[str, str] = {f"v{fa.INTERFACE_VERSION[m]}": m for m in (fa.LEGACY_CONTROL_MODE, fa.CONTROL_MODE)}
#: Figures per interface in the table (keys of `ilad_bench.harness.evaluate.evaluate`'s result).
FIGURES = ("success_at_end", "lifted_at_end")
#: Action groups that can take the noise (`--noise-on`): indices into the hand's 22 actions, the
#: same joint order in every interface (6 base joints, then 16 finger joints).
NOISE_GROUPS: dict[str, tuple[int, ...]] = {
    "all": tuple(range(len(fa.JOINT_NAMES))),
    "base-translation": (0, 1, 2),
    "base-rotation": (3, 4, 5),
    "fingers": tuple(range(6, len(fa.JOINT_NAMES))),
}
#: When the noise applies (`--noise-phase`): the oracle phases (`ilad_bench.tasks.oracle.PHASES`)
#: in which an environment's action gets it.
NOISE_PHASES: dict[str, tuple[str, ...]] = {"always": PHASES, "grasp": ("approach", "descend", "close"),
                                       "lift-carry": ("lift", "carry")}


def _check_names(kind: str, flag: str, names: tuple[str, ...] | list[str], known: tuple[str, ...]) -> None:
    """Raise for no `names` or one not in `known` (the error names the flag or the unknown one)."""
    if not names:
        raise IladBenchError(f"{flag} names none; give one or more of {', '.join(known)}")
    for name in names:
        if name not in known:
            raise unknown_choice(kind, name, known)


def noise_dims(groups: tuple[str, ...] | list[str]) -> tuple[int, ...]:
    """The sorted action indices of the named `NOISE_GROUPS` (an error names an unknown group)."""
    _check_names("noise group", "--noise-on", groups, tuple(NOISE_GROUPS))
    return tuple(sorted({i for g in groups for i in NOISE_GROUPS[g]}))


@dataclasses.dataclass
class BenchControlConfig:
    """The scripted oracle's success and lift under action noise, interface v1 vs v2."""

    categories: tuple[str, ...] = ("bottle", "can")
    """Object categories (bottle remote mug can camera)."""
    noise: tuple[float, ...] = (0.0, 0.2, 0.37, 0.6, 1.0)
    """Standard deviations of the Gaussian noise added to the normalized actions."""
    episodes: int = 20
    """Episodes per (category, noise, interface)."""
    split: Literal["train", "test"] = "train"
    """Objects of this split."""
    objects: int = 0
    """Use only the first N objects of the split (0: all of them)."""
    seed: int = 0
    """Episode i resets with seed `seed + i`; the noise of each cell is drawn from `seed` too."""
    history_independent: bool = False
    """Rebuild the scene on every seeded reset: each cell is then independent of the others."""
    oracle: OracleConfig = dataclasses.field(default_factory=OracleConfig)
    """The oracle's settings (its defaults unless given, e.g. --oracle.mode side)."""
    noise_on: tuple[str, ...] = ("all",)
    """Action groups that get the noise (all, base-translation, base-rotation, fingers); the other
    actions are the oracle's own."""
    noise_phase: Literal["always", "grasp", "lift-carry"] = "always"
    """When an episode's actions get the noise: every step, only while the oracle grasps
    (approach, descend, close) or only while it lifts and carries."""
    interfaces: tuple[str, ...] = tuple(INTERFACES)
    """Interfaces to run (v1, v2); the table's columns keep the order v1, v2."""
    out: Path | None = None
    """Also write the table to this file, as JSON (.json) or CSV (.csv)."""


class NoisyAgent:
    """An agent whose actions get seeded N(0, std^2) noise, clipped to [-1, 1]: on the action
    indices `dims` only (None: all), and, given `phases`, only in the environments whose agent is
    in one of those phases after choosing the action (the agent's `phase_names` property, as
    `RelocateOracle` has). The full noise is drawn every step either way, so a restricted run sees
    the same draws on its noisy entries as the unrestricted one."""

    def __init__(self, agent: Agent, std: float, seed: int = 0, dims: tuple[int, ...] | None = None,
                 phases: tuple[str, ...] | None = None) -> None:
        if std < 0:
            raise IladBenchError(f"noise std {std} is negative; give a std >= 0")
        if phases is not None and not hasattr(agent, "phase_names"):
            raise IladBenchError(f"noise by phase needs an agent with a phase_names property (the scripted oracle); got {type(agent).__name__}")
        self.agent, self.std = agent, float(std)
        self.dims, self.phases = (None if dims is None else tuple(dims)), (None if phases is None else tuple(phases))
        self.gen = torch.Generator().manual_seed(int(seed))

    def act(self, obs: Obs, deterministic: bool = True) -> torch.Tensor:
        """The wrapped agent's action plus noise (the noise is the point: `deterministic` is ignored)."""
        action = torch.as_tensor(self.agent.act(obs, deterministic=True)).float().cpu()
        if self.std > 0:
            noise = self.std * torch.randn(action.shape, generator=self.gen)
            if self.dims is not None:
                mask = torch.zeros(action.shape[-1], dtype=torch.bool)
                mask[list(self.dims)] = True
                noise = torch.where(mask, noise, torch.zeros_like(noise))
            if self.phases is not None:
                on = torch.tensor([p in self.phases for p in self.agent.phase_names], dtype=torch.bool)  # type: ignore[attr-defined]
                noise = torch.where(on.reshape(-1, *([1] * (noise.dim() - 1))), noise, torch.zeros_like(noise))
            action = action + noise
        return action.clamp(-1.0, 1.0)


def object_subset(category: str, split: str, limit: int) -> list[str] | None:
    """The first `limit` object ids of a category's split (None: all of them, `limit` <= 0)."""
    if limit <= 0:
        return None
    from ilad_bench import assets

    return list(assets.object_ids(category, split))[:limit]


def oracle_episodes(category: str, control_mode: str, noise: tuple[float, ...] = (0.0,), *, episodes: int = 20,
                    split: str = "train", seed: int = 0, object_ids: list[str] | None = None,
                    oracle_cfg: OracleConfig | None = None, history_independent: bool = False,
                    physics: dict | None = None, noise_on: tuple[str, ...] = ("all",),
                    noise_phase: str = "always") -> dict[float, dict[str, Any]]:
    """Run the oracle (`oracle_cfg`, None: the defaults) for `episodes` episodes per noise std on
    one env (state obs, lean steps: the numbers of env.step) of `control_mode` and `physics`
    (PhysicsSettings overrides), the stds in order, the noise on the action groups `noise_on`
    during the phases `noise_phase` (`NOISE_GROUPS`, `NOISE_PHASES`); {std: evaluate() result}."""
    from ilad_bench.harness.evaluate import evaluate
    from ilad_bench.tasks.lean import LeanRelocateVecEnv

    if episodes < 1:
        raise IladBenchError(f"episodes={episodes}: give at least 1")
    if noise_phase not in NOISE_PHASES:
        raise unknown_choice("noise phase", noise_phase, tuple(NOISE_PHASES))
    dims = noise_dims(noise_on)
    dims_or_all = None if dims == NOISE_GROUPS["all"] else dims
    phases = None if noise_phase == "always" else NOISE_PHASES[noise_phase]
    oracle = RelocateOracle(oracle_cfg, control_mode=control_mode)
    env = LeanRelocateVecEnv(category, 1, split=split, object_ids=object_ids, obs_mode="state", control_mode=control_mode,
                             history_independent=history_independent, physics=physics or {})
    try:
        out = {}
        for std in noise:
            oracle.reset()
            out[float(std)] = evaluate(NoisyAgent(oracle, std, seed, dims_or_all, phases), env, episodes, seed)
        return out
    finally:
        env.close()


def measure(cfg: BenchControlConfig) -> list[dict[str, Any]]:
    """The table: one row per (category, noise) with `<interface>_<figure>` columns."""
    from ilad_bench.harness.job import check_categories

    cats = check_categories(list(cfg.categories))
    if not cfg.noise:
        raise IladBenchError("no noise levels: give --noise STD [STD ...]")
    labels = check_interfaces(cfg.interfaces)
    # oracle_episodes checks noise_on and noise_phase before it makes its env
    results = {(label, cat): oracle_episodes(cat, INTERFACES[label], cfg.noise, episodes=cfg.episodes, split=cfg.split, seed=cfg.seed,
                                             object_ids=object_subset(cat, cfg.split, cfg.objects), oracle_cfg=cfg.oracle,
                                             history_independent=cfg.history_independent, noise_on=cfg.noise_on,
                                             noise_phase=cfg.noise_phase)
               for cat in cats for label in labels}
    rows = []
    for cat in cats:
        for std in cfg.noise:
            row: dict[str, Any] = {"category": cat, "noise": float(std), "episodes": cfg.episodes}
            for label in labels:
                res = results[(label, cat)][float(std)]
                row.update({f"{label}_{k}": res[k] for k in FIGURES})
            rows.append(row)
    return rows


def check_interfaces(labels: tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """`labels` in `INTERFACES` order, duplicates dropped (an error names an unknown one or none)."""
    _check_names("interface", "--interfaces", labels, tuple(INTERFACES))
    return tuple(label for label in INTERFACES if label in labels)


def render(rows: list[dict[str, Any]]) -> str:
    """The table as aligned text (the interfaces whose columns the rows have)."""
    labels = [label for label in INTERFACES if rows and f"{label}_{FIGURES[0]}" in rows[0]]
    cols = [f"{label} {k.split('_')[0]}" for label in labels for k in FIGURES]
    lines = [f"{'category':<10}{'noise':>7}" + "".join(f"{c:>12}" for c in cols)]
    for r in rows:
        vals = [r[f"{label}_{k}"] for label in labels for k in FIGURES]
        lines.append(f"{r['category']:<10}{r['noise']:>7.2f}" + "".join("-".rjust(12) if v is None else f"{v:>12.2f}" for v in vals))
    return "\n".join(lines)


def write(rows: list[dict[str, Any]], path: Path, meta: dict[str, Any]) -> None:
    """Write the table atomically: JSON ({meta..., "rows": [...]}) or CSV, by `path`'s extension."""
    from ilad_bench.io import atomic_write_json, atomic_write_text

    suffix = Path(path).suffix.lower()
    if suffix == ".json":
        atomic_write_json(path, {**meta, "rows": rows})
    elif suffix == ".csv":
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
        atomic_write_text(path, buf.getvalue())
    else:
        raise IladBenchError(f"--out {path}: give a .json or .csv file")


def main(argv: list[str]) -> int:
    """Print the control benchmark."""
    cfg = tyro.cli(BenchControlConfig, args=argv, prog="ilad-bench bench control", description=__doc__)
    if cfg.out is not None and Path(cfg.out).suffix.lower() not in (".json", ".csv"):
        raise IladBenchError(f"--out {cfg.out}: give a .json or .csv file")
    torch.set_num_threads(1)
    rows = measure(cfg)
    print(f"scripted oracle, {cfg.episodes} episodes per cell on {cfg.split} objects (seeds {cfg.seed}..{cfg.seed + cfg.episodes - 1}); "
          + ", ".join(f"{label} = {INTERFACES[label]}" for label in check_interfaces(cfg.interfaces))
          + f"; noise on {' + '.join(cfg.noise_on)}, {cfg.noise_phase}")
    print(render(rows))
    if cfg.out is not None:
        write(rows, cfg.out, {"config": dataclasses.asdict(cfg), "interfaces": INTERFACES})
        print(f"wrote {cfg.out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    import sys

    from ilad_bench.numerics import pin_cpu_numerics

    pin_cpu_numerics()  # before torch's first CPU op, as the `ilad-bench` command does
    raise SystemExit(main(sys.argv[1:]))
