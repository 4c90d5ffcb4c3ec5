"""Scripted oracle: the task's ceiling, not a method of the paper.

It learns nothing. It acts with `ilad_bench.tasks.oracle.RelocateOracle`, a closed-loop approach,
close, lift and carry from privileged observations: the exact object surface samples of obs mode
"state" (from which it reads the object's box and long axis) and the object pose in
`obs["state"]`. Its row in the tables says what the task, the hand interface and the physics
allow a controller that knows the object; a learned method near it has little left to gain.

Through the harness it is a method like the others: `train` saves one checkpoint holding its
config (so run folders, resuming and the final evaluation on unseen test objects work
unchanged) and reports no iterations, so it has no learning curve and does not rescale the
other methods' normalized curves. The agent drives the control mode of the job's task (the task
factory's `env_kwargs["control_mode"]`, else the task's default).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from ilad_bench.api import MethodContext, MethodSpec
from ilad_bench.errors import IladBenchError
from ilad_bench.tasks.oracle import OracleConfig, RelocateOracle

CHECKPOINT_FORMAT = "ilad-bench/scripted-1"


@dataclasses.dataclass
class ScriptedConfig(OracleConfig):
    """The scripted oracle's grasp geometry and phase schedule (ilad_bench.tasks.oracle); nothing is trained."""


def control_mode(ctx: MethodContext) -> str:
    """The control mode of the job's environments: the task factory's `env_kwargs["control_mode"]`,
    else the hand's default (`floating_allegro.CONTROL_MODE`, the first of its controllers)."""
    from ilad_bench.tasks.agents import floating_allegro as fa

    env_kwargs = getattr(ctx.task, "env_kwargs", None) or {}
    return str(env_kwargs.get("control_mode") or fa.CONTROL_MODE)


def train(cfg: ScriptedConfig, ctx: MethodContext) -> None:
    """Save the one checkpoint (iteration 0: nothing trained) unless it exists."""
    if ctx.checkpoints.latest() is not None:
        ctx.logger.info("scripted oracle: checkpoint present, nothing to train")
        return
    RelocateOracle(cfg, control_mode=control_mode(ctx))  # fail here, not at evaluation, on a bad mode
    ctx.checkpoints.save(0, {"format": CHECKPOINT_FORMAT, "oracle_cfg": dataclasses.asdict(cfg)})
    ctx.logger.info(f"scripted oracle: nothing to train; saved its config (control mode {control_mode(ctx)})")


def load_agent(cfg: ScriptedConfig, state: dict[str, Any], ctx: MethodContext) -> RelocateOracle:
    """The oracle of the checkpoint's config, acting in the task's control mode."""
    if state.get("format") != CHECKPOINT_FORMAT:
        raise IladBenchError(f"not a scripted-oracle checkpoint (format {state.get('format')!r}, expected {CHECKPOINT_FORMAT!r})")
    saved = dict(state["oracle_cfg"])
    # checkpoints made before `top_close_steps` existed closed every grasp for `close_steps`:
    # evaluating one again acts as it did
    saved.setdefault("top_close_steps", saved.get("close_steps", ScriptedConfig.close_steps))
    return RelocateOracle(ScriptedConfig(**saved), control_mode=control_mode(ctx))


METHOD = MethodSpec(
    name="scripted",
    summary="Scripted oracle (the task's ceiling, not a paper method): closed-loop grasp and carry from privileged state.",
    config_cls=ScriptedConfig,
    train=train,
    load_agent=load_agent,
)
