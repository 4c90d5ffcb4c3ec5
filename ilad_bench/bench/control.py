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
actions), so the table shows how much of a grasp survives it under each interface. The columns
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
from ilad_bench.errors import IladBenchError
from ilad_bench.tasks.agents import floating_allegro as fa
from ilad_bench.tasks.oracle import OracleConfig, RelocateOracle

#: Interface label -> control mode, in the table's column order.
INTERFACES: dict[str, str] = {f"v{fa.INTERFACE_VERSION[m]}": m for m in (fa.LEGACY_CONTROL_MODE, fa.CONTROL_MODE)}
#: Figures per interface in the table (keys of `ilad_bench.harness.evaluate.evaluate`'s result).
FIGURES = ("success_at_end", "lifted_at_end")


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
    out: Path | None = None
    """Also write the table to this file, as JSON (.json) or CSV (.csv)."""


class NoisyAgent:
    """An agent whose actions get seeded N(0, std^2) noise, clipped to [-1, 1]."""

    def __init__(self, agent: Agent, std: float, seed: int = 0) -> None:
        if std < 0:
            raise IladBenchError(f"noise std {std} is negative; give a std >= 0")
        self.agent, self.std = agent, float(std)
        self.gen = torch.Generator().manual_seed(int(seed))

    def act(self, obs: Obs, deterministic: bool = True) -> torch.Tensor:
        """The wrapped agent's action plus noise (the noise is the point: `deterministic` is ignored)."""
        action = torch.as_tensor(self.agent.act(obs, deterministic=True)).float().cpu()
        if self.std > 0:
            action = action + self.std * torch.randn(action.shape, generator=self.gen)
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
                    physics: dict | None = None) -> dict[float, dict[str, Any]]:
    """Run the oracle (`oracle_cfg`, None: the defaults) for `episodes` episodes per noise std on
    one env (state obs, lean steps: the numbers of env.step) of `control_mode` and `physics`
    (PhysicsSettings overrides), the stds in order; {std: evaluate() result}."""
    from ilad_bench.harness.evaluate import evaluate
    from ilad_bench.tasks.lean import LeanRelocateVecEnv

    if episodes < 1:
        raise IladBenchError(f"episodes={episodes}: give at least 1")
    oracle = RelocateOracle(oracle_cfg, control_mode=control_mode)
    env = LeanRelocateVecEnv(category, 1, split=split, object_ids=object_ids, obs_mode="state", control_mode=control_mode,
                             history_independent=history_independent, physics=physics or {})
    try:
        out = {}
        for std in noise:
            oracle.reset()
            out[float(std)] = evaluate(NoisyAgent(oracle, std, seed), env, episodes, seed)
        return out
    finally:
        env.close()


def measure(cfg: BenchControlConfig) -> list[dict[str, Any]]:
    """The table: one row per (category, noise) with `<interface>_<figure>` columns."""
    from ilad_bench.harness.job import check_categories

    cats = check_categories(list(cfg.categories))
    if not cfg.noise:
        raise IladBenchError("no noise levels: give --noise STD [STD ...]")
    results = {(label, cat): oracle_episodes(cat, mode, cfg.noise, episodes=cfg.episodes, split=cfg.split, seed=cfg.seed,
                                             object_ids=object_subset(cat, cfg.split, cfg.objects), oracle_cfg=cfg.oracle,
                                             history_independent=cfg.history_independent)
               for cat in cats for label, mode in INTERFACES.items()}
    rows = []
    for cat in cats:
        for std in cfg.noise:
            row: dict[str, Any] = {"category": cat, "noise": float(std), "episodes": cfg.episodes}
            for label in INTERFACES:
                res = results[(label, cat)][float(std)]
                row.update({f"{label}_{k}": res[k] for k in FIGURES})
            rows.append(row)
    return rows


def render(rows: list[dict[str, Any]]) -> str:
    """The table as aligned text."""
    cols = [f"{label} {k.split('_')[0]}" for label in INTERFACES for k in FIGURES]
    lines = [f"{'category':<10}{'noise':>7}" + "".join(f"{c:>12}" for c in cols)]
    for r in rows:
        vals = [r[f"{label}_{k}"] for label in INTERFACES for k in FIGURES]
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
          + ", ".join(f"{label} = {mode}" for label, mode in INTERFACES.items()))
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
