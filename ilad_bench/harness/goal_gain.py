"""Goal following: how much a policy's palm action moves with the goal (`ilad-bench eval --goal-gain`).

A relocate policy that succeeds must steer the held object to a goal drawn per episode. One that
lifts but never arrives may have learned a carry that ignores the goal (ILAD bottle seed 2 at the
`cpu` profile, session 15). This probe measures it without retraining: during the harness's own
evaluation (same trials, same actions) it also asks the policy, at every step, for its action with
the goal shifted by +-`shift` along x, y and z (every state entry that holds the goal moves with it:
in the relocate task goal_pos, palm_to_goal and object_to_goal), and reports the central
difference of the palm's translation action per metre of goal, by axis and episode phase:
    gain_a = (a_a(goal + shift e_a) - a_a(goal - shift e_a)) / (2 shift)     (action units / m)
and `cross`, the mean |d a_b / d goal_a| over the other palm axes b != a. A policy that ignores the
goal has gain ~0 on every axis.

`hold_at_goal` (`ilad-bench eval --hold-at-goal R`) asks the other half of goal following: does a
policy that arrives stay? It evaluates the same trials with the palm's translation action set to 0
whenever the object is within R of the goal (the relocate task's base actions are per-step moves,
so 0 holds the palm where it is); success_at_end with the hold minus without is the part of the
gap to success that is stopping at the goal, success_once what is left to arriving.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ilad_bench.api import Agent, VecEnv
from ilad_bench.errors import IladBenchError

#: The axes probed; axis a's palm translation is action column a (relocate: the root joints x, y, z).
AXES = ("x", "y", "z")

#: Episode phases reported, (first step, end step), None = to the end.
PHASES: tuple[tuple[int, int | None], ...] = ((0, 30), (30, 60), (60, None))


def relocate_goal_columns() -> dict[int, list[int]]:
    """The relocate task's flat-state columns holding the goal, per axis (0 x, 1 y, 2 z): the
    entries of goal_pos, palm_to_goal and object_to_goal (`tasks.relocate.STATE_LAYOUT`)."""
    from ilad_bench.tasks.relocate import state_slices

    sl = state_slices()
    return {axis: [sl[part].start + axis for part in ("goal_pos", "palm_to_goal", "object_to_goal")] for axis in range(3)}


def relocate_distance_columns() -> list[int]:
    """The relocate task's flat-state columns of object_to_goal (x, y, z): the object's offset
    from the goal (`tasks.relocate.STATE_LAYOUT`)."""
    from ilad_bench.tasks.relocate import state_slices

    sl = state_slices()["object_to_goal"]
    return list(range(sl.start, sl.stop))


def _check_columns(width: int, columns: list[int], what: str) -> None:
    if max(columns) >= width:
        raise IladBenchError(f"{what} needs the goal's columns {columns} in the policy's state, which has {width} "
                             "columns: it measures the relocate task (its flat state layout, "
                             "tasks.relocate.STATE_LAYOUT); this task's state is laid out otherwise")


def central_gains(agent: Agent, obs: dict[str, Any], goal_columns: dict[int, list[int]], shift: float) -> np.ndarray:
    """(B, A, A) d a_b / d goal_a of `agent`'s deterministic action at `obs` by central differences
    of +-`shift` on the `goal_columns` of obs["state"] (A = len(goal_columns); action column b is
    the palm's motion along axis b)."""
    import torch

    from ilad_bench.harness.evaluate import to_numpy

    axes = sorted(goal_columns)
    _check_columns(int(obs["state"].shape[1]), [c for cols in goal_columns.values() for c in cols], "--goal-gain")
    out = np.zeros((obs["state"].shape[0], len(axes), len(axes)))
    for i, axis in enumerate(axes):
        acts = []
        for sign in (1.0, -1.0):
            shifted = dict(obs)
            state = torch.as_tensor(obs["state"]).clone()
            state[:, goal_columns[axis]] += sign * shift
            shifted["state"] = state
            a = agent.act(shifted, deterministic=True)
            acts.append(to_numpy(a).astype(np.float64))
        out[:, i, :] = (acts[0][:, axes] - acts[1][:, axes]) / (2.0 * shift)
    return out


def summarize_gains(steps: np.ndarray, gains: np.ndarray, axes: tuple[str, ...] = AXES,
                    phases: tuple[tuple[int, int | None], ...] = PHASES) -> list[dict[str, Any]]:
    """Per phase, the mean same-axis gain by axis and the mean |cross-axis gain|, from per-sample
    step indices (N,) and gains (N, A, A) (`central_gains` rows). Phases without samples are left out."""
    rows = []
    n_axes = gains.shape[1]
    off = ~np.eye(n_axes, dtype=bool)
    for lo, hi in phases:
        m = (steps >= lo) & (steps < (hi if hi is not None else np.inf))
        if not m.any():
            continue
        g = gains[m]
        rows.append({"steps": f"{lo}-{hi - 1}" if hi is not None else f"{lo}-end",
                     "gain": {axes[a]: round(float(g[:, a, a].mean()), 4) for a in range(n_axes)},
                     "cross": round(float(np.abs(g[:, off]).mean()), 4) if n_axes > 1 else 0.0,
                     "samples": int(m.sum())})
    return rows


def goal_gain(agent: Agent, env: VecEnv, trials: int, seed_base: int, shift: float = 0.1,
              goal_columns: dict[int, list[int]] | None = None) -> dict[str, Any]:
    """`evaluate(agent, env, trials, seed_base)` (the same trials and actions) with the goal gains
    of every step: {"evaluation": evaluate's result, "shift_m", "phases": `summarize_gains` rows}.
    `goal_columns` defaults to the relocate task's (`relocate_goal_columns`)."""
    from ilad_bench.harness.evaluate import evaluate

    if shift <= 0:
        raise ValueError(f"goal shift must be positive, got {shift}")
    columns = goal_columns if goal_columns is not None else relocate_goal_columns()
    if not columns or not set(columns) <= set(range(len(AXES))):
        raise ValueError(f"goal_columns must map axes among 0 (x), 1 (y), 2 (z) to state columns, got {sorted(columns)}")
    n_env = int(env.num_envs)
    steps: list[np.ndarray] = []
    gains: list[np.ndarray] = []
    clock = {"t": 0, "resets": 0}

    class Probe:
        """The agent's action, with the gains at this observation recorded on the side (only for
        the envs that hold one of the `trials`: the last batch may have spare ones)."""

        def act(self, obs: dict[str, Any], deterministic: bool = True) -> Any:
            first = (clock["resets"] - 1) * n_env  # trial index of env 0 in this batch
            keep = first + np.arange(n_env) < trials
            gains.append(central_gains(agent, obs, columns, shift)[keep])
            steps.append(np.full(int(keep.sum()), clock["t"]))
            clock["t"] += 1
            return agent.act(obs, deterministic=True)

    class StepClock:
        """`env`, counting resets (batches) and the steps since the last one."""

        num_envs, max_episode_steps = env.num_envs, env.max_episode_steps
        object_ids = getattr(env, "object_ids", None)  # the trials' objects, where the env names them

        def reset(self, seed: Any = None, options: dict | None = None) -> Any:
            clock["t"], clock["resets"] = 0, clock["resets"] + 1
            return env.reset(seed=seed, options=options)

        def step(self, action: Any) -> Any:
            return env.step(action)

    result = evaluate(Probe(), StepClock(), trials, seed_base)  # type: ignore[arg-type]
    axes = tuple(AXES[a] for a in sorted(columns))
    return {"evaluation": result, "shift_m": float(shift),
            "phases": summarize_gains(np.concatenate(steps), np.concatenate(gains), axes=axes)}


def held_actions(actions: Any, state: Any, radius: float, distance_columns: list[int],
                 palm_columns: tuple[int, ...] = (0, 1, 2)) -> Any:
    """`actions` (B, A) with the `palm_columns` set to 0 in the rows whose object-goal offset
    (`state`'s `distance_columns`) is shorter than `radius`; a copy, the other entries unchanged."""
    import torch

    a = torch.as_tensor(actions).clone()
    offset = torch.as_tensor(state)[:, distance_columns].to(torch.float64)
    near = (torch.linalg.norm(offset, dim=1) < radius).to(a.device)
    cols = torch.as_tensor(list(palm_columns), device=a.device)
    a[near.nonzero()[:, 0][:, None], cols[None, :]] = 0
    return a


def hold_at_goal(agent: Agent, env: VecEnv, trials: int, seed_base: int, radius: float,
                 distance_columns: list[int] | None = None, palm_columns: tuple[int, ...] = (0, 1, 2)) -> dict[str, Any]:
    """`evaluate(agent, env, trials, seed_base)` on the same trials with the agent's palm
    translation held (`held_actions`) while the object is within `radius` (m) of the goal.
    `distance_columns` default to the relocate task's object_to_goal (`relocate_distance_columns`)."""
    from ilad_bench.harness.evaluate import evaluate

    if not radius > 0:
        raise ValueError(f"the hold radius must be a positive distance in metres, got {radius}")
    columns = distance_columns if distance_columns is not None else relocate_distance_columns()

    class Held:
        """The agent, its palm translation zeroed near the goal."""

        def act(self, obs: dict[str, Any], deterministic: bool = True) -> Any:
            _check_columns(int(obs["state"].shape[1]), columns, "--hold-at-goal")
            return held_actions(agent.act(obs, deterministic=True), obs["state"], radius, columns, palm_columns)

    return evaluate(Held(), env, trials, seed_base)  # type: ignore[arg-type]
