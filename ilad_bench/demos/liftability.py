"""How a dataset's demos end (issue 11): the hand's end state relative to the object and the
target grasp, and *liftability*, the share of end states from which the scripted oracle's
lift-and-carry succeeds (`ilad-bench demos info`; docs/demos.md, "Demo end: closed grasp").

Liftability restores each demo's last env state (the task's `set_state_dict`: sim, task variables
and the v2 finger filter's last command) into a task env of the dataset's objects and control
mode, runs `RelocateOracle(start="close")` (close where the hand is, lift 8 cm, carry to the
goal, closed loop) for `LIFT_STEPS` control steps and reads `success` (object within 0.1 m of
the goal) and `lifted` at the last step. `grip` says what the fingers do meanwhile:
  "demo"    (the headline `liftability`) the fingers keep the demo's last finger command (the v2
            controller's filtered target, restored with the state; the final finger joints where
            none is saved): the oracle's lift and carry of the grasp the demo ends in;
  "oracle"  (`liftability_oracle_grip`) the oracle's own closing: targets ramped from the
            fingers' end pose to the scripted `CLOSED_FINGERS` over 8 steps, so a synthesized
            grasp's finger configuration is replaced by the scripted one;
  "grasp"   (`liftability_target_grasp`, the dataset's ceiling) not the demo's end but its reset
            state with the hand set exactly at the demo's target grasp (joints, at rest), the
            fingers commanded the closing's `squeeze` past it: how well the target grasps
            themselves lift, whatever the reach and the closing do (demos without a target
            grasp, the "w/o grasp poses" ablation, are skipped).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import h5py
import numpy as np

from ilad_bench.demos.lift import LIFT_STEPS, hand_at, oracle_lift, qpos_slice
from ilad_bench.errors import IladBenchError

if TYPE_CHECKING:
    import torch

    from ilad_bench.demos.dataset import Dataset
    from ilad_bench.tasks.oracle import OracleConfig

#: What the fingers do during the oracle's lift-and-carry (see the module docstring).
GRIPS = ("demo", "oracle", "grasp")


@dataclasses.dataclass(frozen=True)
class DemoEnd:
    """A demo's last state."""

    palm_object_distance: float
    """Palm centre to the object's centre of mass (m)."""
    finger_error: float | None
    """Mean absolute difference of the 16 finger joints from the target grasp's (rad); None
    without a target grasp (the "w/o grasp poses" ablation)."""
    touching: bool | None
    """The task's hand-object contact at the last step; None where not recorded (datasets made
    before the closing phase)."""


def demo_ends(ds: Dataset) -> list[DemoEnd]:
    """The last state of every demo of `ds`, read from its file (no simulation)."""
    from ilad_bench.tasks.relocate import state_slices

    sl = state_slices()
    out = []
    with h5py.File(ds.path, "r") as f:
        for ep in ds.episodes:
            g = f[f"traj_{ep['episode_id']}"]
            last = np.asarray(g["obs/state"][-1])
            target = _target_qpos(g)
            fingers = last[sl["hand_qpos"]][6:]
            err = float(np.abs(fingers - target[6:]).mean()) if np.isfinite(target).all() else None
            touching = bool(g["touching"][-1]) if "touching" in g else None
            out.append(DemoEnd(float(np.linalg.norm(last[sl["palm_to_object"]])), err, touching))
    return out


@dataclasses.dataclass(frozen=True)
class Liftability:
    """Oracle lift-and-carry from the demos' end states."""

    steps: int
    """Oracle steps run from each end state."""
    grip: str
    """What the fingers did (`GRIPS`)."""
    success: list[bool]
    """Per demo tried: success at the last oracle step."""
    lifted: list[bool]
    """Per demo tried: the object lifted (held above its resting height) at the last step."""

    @property
    def demos(self) -> int:
        """Demos tried."""
        return len(self.success)

    @property
    def rate(self) -> float:
        """Liftability: the share of end states from which the oracle succeeds (0 for no demos)."""
        return float(np.mean(self.success)) if self.success else 0.0

    @property
    def lifted_rate(self) -> float:
        """The share of end states from which the oracle ends holding the object up."""
        return float(np.mean(self.lifted)) if self.lifted else 0.0


def liftability(ds: Dataset, steps: int = LIFT_STEPS, max_demos: int | None = None, oracle: OracleConfig | None = None,
                grip: str = "demo") -> Liftability:
    """Run the oracle's close-lift-carry from the end state of each of the first `max_demos`
    demos of `ds` (None: all) for `steps` control steps, the fingers as `grip` says (see the
    module docstring; "grasp" starts from the reset state with the hand at the target grasp)."""
    import torch

    from ilad_bench.demos.dataset import state_at
    from ilad_bench.demos.generate import DemoSpec, closing_targets
    from ilad_bench.demos.sim import make_task_env
    from ilad_bench.errors import unknown_choice
    from ilad_bench.tasks.oracle import RelocateOracle

    if grip not in GRIPS:
        raise unknown_choice("liftability grip", grip, GRIPS)
    if steps < 1:
        raise IladBenchError(f"liftability needs at least 1 oracle step (got {steps})")
    category = ds.meta.get("category")
    if category is None:
        raise IladBenchError(f"{ds.path} has no ilad metadata (category); was it made by `ilad-bench demos generate`?")
    eps = ds.episodes if max_demos is None else ds.episodes[: max(0, max_demos)]
    modes = {ep.get("control_mode") for ep in eps}
    if len(modes) > 1:
        raise IladBenchError(f"{ds.path} mixes control modes {sorted(map(str, modes))}; liftability restores one env for all demos")
    kw = ds.info["env_info"]["env_kwargs"]
    success, lifted = [], []
    if not eps:
        return Liftability(steps, grip, success, lifted)
    mode = modes.pop() or kw["control_mode"]
    env = make_task_env(category, kw["object_ids"], kw["split"], control_mode=mode)
    try:
        u = env.unwrapped
        policy = RelocateOracle(oracle, control_mode=mode, start="close")
        # the dataset's own squeeze; DemoSpec's default for datasets made before the closing phase
        squeeze = float((ds.meta.get("closing") or {}).get("squeeze", DemoSpec.__dataclass_fields__["squeeze"].default))
        with h5py.File(ds.path, "r") as f:
            for ep in eps:
                g = f[f"traj_{ep['episode_id']}"]
                target = _target_qpos(g)
                if grip == "grasp" and not np.isfinite(target).all():
                    continue  # no target grasp (the "w/o grasp poses" ablation)
                env.reset(seed=ep["episode_seed"])
                state = state_at(g["env_states"], 0 if grip == "grasp" else -1)
                if grip == "grasp":
                    state = hand_at(state, u.agent.robot.name, target)
                held = None
                if grip == "demo":
                    held = _finger_command(state, u.agent.robot.name)
                elif grip == "grasp":
                    held = torch.as_tensor(closing_targets(target, squeeze)[1]).reshape(1, -1)
                ok, up = oracle_lift(env, policy, state, held, steps, mode)
                success.append(ok)
                lifted.append(up)
    finally:
        env.close()
    return Liftability(steps, grip, success, lifted)


def _target_qpos(g: h5py.Group) -> np.ndarray:
    """(22,) float32 target grasp joints of a demo's group; NaN where it has none (the "w/o
    grasp poses" ablation, or a dataset that does not record it)."""
    return np.asarray(g["target_qpos"], dtype=np.float32) if "target_qpos" in g else np.full(22, np.nan, np.float32)


def _finger_command(state: dict, robot: str) -> "torch.Tensor":
    """(1, 16) the fingers' last drive command saved in `state` (v2), else the finger joints of
    the articulation `robot` in it (the hand's 22 joints: base 6, fingers 16)."""
    saved = state.get("controller", {}).get("fingers", {}).get("command")
    if saved is None:
        row = state["articulations"][robot]
        saved = row[..., qpos_slice(row, robot, 22)][..., 6:]
    return saved.reshape(1, -1).float().cpu().clone()
