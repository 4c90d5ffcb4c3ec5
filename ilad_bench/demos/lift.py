"""The scripted oracle's lift-and-carry from a given task state: the judge of `demos info`'s
liftability (`ilad_bench.demos.liftability`) and of the demos' target-grasp test
(`ilad_bench.demos.generate.DemoSpec.grasp_trials`), kept apart from both so neither imports the
other."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ilad_bench.errors import IladBenchError

if TYPE_CHECKING:
    import torch

#: Oracle steps from a demo's end state: its close (12 steps), lift (at most 10) and a carry of
#: the rest; a demo uses at most 60 planner + closing steps of the task's 100-step horizon, so
#: this is about what an episode has left after a demo, kept fixed so that datasets compare.
LIFT_STEPS = 60


def oracle_lift(env, policy, state: dict, held: "torch.Tensor | None", steps: int, mode: str) -> tuple[bool, bool]:
    """Restore `state` into the task env `env` (reset to the same episode beforehand) and run the
    oracle `policy` (a `RelocateOracle`) for `steps` control steps, the finger targets held at
    `held` (1, 16) or the oracle's own where None. Returns (success, lifted) at the last step;
    the task's fail (a blow-up) ends the run without success."""
    from ilad_bench.tasks.agents import floating_allegro as fa
    from ilad_bench.tasks.relocate import state_slices
    from ilad_bench.tasks.vec_env import suite_obs

    u = env.unwrapped
    hand = state_slices()["hand_qpos"]
    u.set_state_dict(state)
    obs = suite_obs(u.get_obs())
    policy.reset()
    info: dict = {}
    for _ in range(steps):
        if held is None:
            action = policy.act(obs)
        else:
            target = policy.targets(obs)
            target[:, 6:] = held
            action = fa.joint_targets_to_action(target, obs["state"][:, hand].float().cpu(), mode)
        obs, _, terminated, _, info = env.step(action)
        if bool(terminated[0]):
            break
    return bool(info["success"][0]) and not bool(info["fail"][0]), bool(info["lifted"][0])


def qpos_slice(row: "torch.Tensor", robot: str, dof: int) -> slice:
    """Where the joint positions lie in an articulation's env-state `row` (ManiSkill's layout:
    root pose 7, root velocity 6, qpos, qvel); refuses a row of another length, naming it."""
    if row.shape[-1] != 13 + 2 * dof:
        raise IladBenchError(f"the state of {robot} has {row.shape[-1]} values, not 13 + 2 x {dof} (root pose and velocity, qpos, qvel)")
    return slice(13, 13 + dof)


def hand_at(state: dict, robot: str, qpos: np.ndarray) -> dict:
    """A copy of the env state `state` with the articulation `robot` (the hand) at joints `qpos`
    (22,), at rest, and the v2 finger controller's last command at its finger joints."""
    import torch

    out = dict(state)
    arts = dict(out["articulations"])
    a = arts[robot].clone()
    q = qpos_slice(a, robot, len(qpos))
    a[..., q] = torch.as_tensor(qpos, dtype=a.dtype)
    a[..., q.stop:] = 0  # at rest
    arts[robot] = a
    out["articulations"] = arts
    out["controller"] = {"fingers": {"command": torch.as_tensor(qpos[6:], dtype=torch.float32).reshape(1, -1)}}
    return out
