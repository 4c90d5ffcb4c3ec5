"""Evaluation protocol (paper Sec. 5, "Success rate"): deterministic (mean) actions, a fixed list
of evaluation seeds shared by every method, success when the object ends within 0.1 of the goal.

Trial i resets its environment with seed `seed_base + i`, so two methods evaluated with the same
`seed_base` face the same objects, initial poses and goals (the task draws those from the reset
seed). An episode runs until truncation (the task's horizon) or a failure termination; reaching
the goal does not stop it, so `success_at_end` (the paper's headline) is the success flag at the
last step and `success_once` whether it was ever set.

Tasks whose info also has `lifted` (the relocate task: object held at least 1.5 cm above its
resting height) get `lifted_at_end`, and those with `obj_to_goal_dist` get `goal_dist_at_end`
(metres): graded figures for budgets too small to reach the goal, never the headline. Tasks whose
info has `object_pose` and `goal_pos` also get, per trial, `object_pos_at_end` and `goal_pos`
([x, y, z] in metres): where each trial ended against its goal, so a policy that carries to one
fixed place whatever the goal shows in `eval_test.json` without a replay. Envs with an
`object_ids()` method (the suite's: the object of each env's episode) give each trial its
`object_id`, and the result `per_object` (`per_object_success`): which unseen objects fail.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from ilad_bench.api import Agent, VecEnv


#: Seed offset per split: trial i on split s resets with `eval_seed + SPLIT_SEED_OFFSET[s] + i`.
SPLIT_SEED_OFFSET = {"test": 0, "train": 500_000}

#: Graded figures: task info key -> (result key, type), taken at each trial's last live step.
GRADED = {"lifted": ("lifted_at_end", bool), "obj_to_goal_dist": ("goal_dist_at_end", float)}

#: Per-trial positions: task info key -> per-trial key, the first 3 entries ([x, y, z]) of the info
#: value at each trial's last live step, rounded to 0.1 mm (None where not finite: a failed trial).
POSITIONS = {"object_pose": "object_pos_at_end", "goal_pos": "goal_pos"}


def to_numpy(x: Any) -> np.ndarray:
    """`x` (a torch tensor on any device, an array or a scalar) as a numpy array."""
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x)


def per_object_success(per_trial: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """{object_id: {"trials", "success_at_end" (share of them)}} over the trials that name their
    object, keyed in the order of the ids' first trials; empty when none does."""
    counts: dict[str, list[int]] = {}
    for t in per_trial:
        if t.get("object_id") is not None:
            c = counts.setdefault(str(t["object_id"]), [0, 0])
            c[0] += 1
            c[1] += bool(t["success_at_end"])
    return {oid: {"trials": n, "success_at_end": wins / n} for oid, (n, wins) in counts.items()}


def evaluate(agent: Agent, env: VecEnv, trials: int, seed_base: int) -> dict[str, Any]:
    """Run `trials` episodes of `agent` (deterministic) in `env`, batched by `env.num_envs`.

    Returns the means `success_at_end`, `success_once`, `return` (undiscounted episode return),
    `episode_len`, `lifted_at_end` and `goal_dist_at_end` when the task reports them (else None),
    and per-trial lists `per_trial` ({seed, success_at_end, success_once, return, ...}, with the
    `POSITIONS` when the task reports them, and `object_id` when the env has `object_ids()`),
    summed per object in `per_object` (`per_object_success`).
    """
    import torch

    if trials <= 0:
        raise ValueError("trials must be positive")
    n_env = int(env.num_envs)
    horizon = int(env.max_episode_steps)
    object_ids = getattr(env, "object_ids", None)  # optional: a plugin's VecEnv need not have it
    per_trial: list[dict[str, Any]] = []
    with torch.no_grad():
        for start in range(0, trials, n_env):
            seeds = [seed_base + start + j for j in range(n_env)]
            obs, _ = env.reset(seed=seeds)
            ids = list(object_ids()) if callable(object_ids) else None
            alive = np.ones(n_env, dtype=bool)
            at_end = np.zeros(n_env, dtype=bool)
            once = np.zeros(n_env, dtype=bool)
            graded: dict[str, np.ndarray] = {}  # info key -> value at the last live step
            positions: dict[str, np.ndarray] = {}  # info key -> (n_env, 3) at the last live step
            ret = np.zeros(n_env, dtype=np.float64)
            length = np.zeros(n_env, dtype=np.int64)
            for _ in range(horizon):
                action = agent.act(obs, deterministic=True)
                obs, reward, terminated, truncated, info = env.step(action)
                success = to_numpy(info["success"]).astype(bool).reshape(n_env)
                fail = to_numpy(info.get("fail", np.zeros(n_env, dtype=bool))).astype(bool).reshape(n_env)
                ret += np.where(alive, to_numpy(reward).astype(np.float64).reshape(n_env), 0.0)
                length += alive
                once |= success & alive
                at_end = np.where(alive, success, at_end)
                for key in GRADED.keys() & info.keys():
                    now = to_numpy(info[key]).astype(np.float64).reshape(n_env)
                    graded[key] = np.where(alive, now, graded.get(key, now))
                for key in POSITIONS.keys() & info.keys():
                    now = to_numpy(info[key]).astype(np.float64).reshape(n_env, -1)[:, :3]
                    positions[key] = np.where(alive[:, None], now, positions.get(key, now))
                done = to_numpy(truncated).astype(bool).reshape(n_env) | (to_numpy(terminated).astype(bool).reshape(n_env) & fail)
                alive &= ~done
                if not alive.any():
                    break
            for j in range(min(n_env, trials - start)):
                trial = {
                    "seed": seeds[j],
                    "success_at_end": bool(at_end[j]),
                    "success_once": bool(once[j]),
                    "return": float(ret[j]),
                    "episode_len": int(length[j]),
                    **({"object_id": str(ids[j])} if ids is not None else {}),
                }
                for key, values in graded.items():
                    name, kind = GRADED[key]
                    trial[name] = kind(values[j])
                for key, values in positions.items():
                    trial[POSITIONS[key]] = [round(float(v), 4) if np.isfinite(v) else None for v in values[j]]
                per_trial.append(trial)
    return {
        "trials": len(per_trial),
        "seed_base": int(seed_base),
        "success_at_end": float(np.mean([t["success_at_end"] for t in per_trial])),
        "success_once": float(np.mean([t["success_once"] for t in per_trial])),
        "return": float(np.mean([t["return"] for t in per_trial])),
        "episode_len": float(np.mean([t["episode_len"] for t in per_trial])),
        **{name: (float(np.mean([t[name] for t in per_trial])) if all(name in t for t in per_trial) else None)
           for name, _ in GRADED.values()},
        "per_object": per_object_success(per_trial),
        "per_trial": per_trial,
    }


def evaluate_split(agent: Agent, task: Any, split: str, trials: int, num_envs: int, eval_seed: int,
                   run: Callable[[Agent, VecEnv, int, int], dict[str, Any]] = evaluate) -> dict[str, Any]:
    """The harness's evaluation of `agent` on the `split` objects ("test": unseen, "train"): a
    fresh env of `task` (a `TaskFactory`; `num_envs` parallel scenes, made with seed
    `eval_seed`) and `trials` episodes with the split's fixed seeds (`SPLIT_SEED_OFFSET`), so
    every method, the final test, the learning curves and `ilad-bench eval` face the same trials.
    A fresh env each time: a PhysX scene is not history-independent across seeded resets.
    `run(agent, env, trials, seed_base)` runs the trials (`evaluate`; `goal_gain.goal_gain` adds
    its probe)."""
    env = task.make(int(num_envs), split=split, seed=int(eval_seed))
    try:
        return run(agent, env, int(trials), int(eval_seed) + SPLIT_SEED_OFFSET[split])
    finally:
        env.close()
