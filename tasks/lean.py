"""Lean batched CPU rollouts of the relocate task (issue 12): several environments in one process,
one PhysX CPU scene each, stepped without ManiSkill's per-step bookkeeping.

ManiSkill's env stays the public face (gym.make, the GPU backend, replay, `env.step`); this is how
the suite's own training and evaluation rollouts run on physx_cpu. A control step here does
exactly what `env.step` does, in fewer Python calls (tests/test_lean.py checks bitwise equal
observations, rewards and flags over whole episodes against `env.step`, for every category and
obs mode):

  * the controllers' targets of all environments in one batched op (`controller_groups`,
    `drive_targets`: the same law as the task's ManiSkill controllers), written straight to the
    PhysX joint drives;
  * the physics substeps called directly on each scene;
  * poses, velocities and contacts read once per scene, then the task's evaluation, observation
    and reward computed batched for all environments by the same pure functions the env uses
    (`tasks.relocate.evaluate_poses`, `state_from_info`, `dense_reward`).
Resets, state save/restore and the camera ("pointcloud" obs mode) go through each env's own
ManiSkill code. Observations are the suite's {"state", "object_pointcloud"} (`tasks.vec_env`,
"Observations").

```python
from ilad_bench.tasks.lean import LeanRelocateVecEnv
env = LeanRelocateVecEnv("bottle", num_envs=4)            # 4 scenes in this process
env = LeanRelocateVecEnv("bottle", num_envs=4, workers=2) # 2 processes with 2 scenes each
```
Which scene runs which episode does not depend on `workers`: env i always lives in its own
scene, so the numbers are the same for any worker count (and the same as the one-process-per-env
`RelocateVecEnv`).
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import os
import time
from typing import Any

import numpy as np
import torch

from ilad_bench.errors import IladBenchError
from ilad_bench.tasks.vec_env import (SUITE_OBS_MODES, _env_kwargs, _make_suite, _slice_tree, _stack_trees, env_id_for,
                                      env_seeds, suite_obs)


#: The parts of a lean step's wall time (`LeanRelocateVecEnv.step_breakdown_s`): the controllers'
#: law for every env's drive targets (batched), the writes to the PhysX joint drives, the physics
#: substeps, the pose and velocity reads, the hand-object contact scan, and the task's evaluation,
#: observation and reward (batched; in "pointcloud" obs mode also each scene's camera).
STEP_PARTS = ("controller_law", "drive_writes", "physics", "state_reads", "contact_scan", "task_math")


# ----------------------------------------------------------------------------------------------
# the control law of the task's PD joint controllers, in numpy (shared with demos.sim.CPURolloutSim)
@dataclasses.dataclass
class ControllerGroup:
    """One PD joint controller of the task's control mode, as a lean step drives it."""

    uid: str | None
    """Its name in the combined controller (None: the mode is a single controller)."""
    dof: np.ndarray
    """Indices of its joints in qpos."""
    actions: slice
    """Its part of the action vector."""
    low: torch.Tensor
    high: torch.Tensor
    """Its action space before normalization (what `clip_and_scale_action` maps -1..1 to)."""
    kind: str
    """"delta" (qpos + action), "lead" (absolute, held within `lead` of qpos) or "absolute"."""
    lead: float | None
    alpha: float
    """The command filter's alpha (lead controllers; 0: none)."""

    @property
    def filtered(self) -> bool:
        """Whether its command passes the first-order filter (state: the last command)."""
        return self.kind == "lead" and self.alpha > 0

    def scale(self, actions: torch.Tensor) -> np.ndarray:
        """Its part of normalized actions (..., A) clipped and scaled to joint units (as the
        controller's `set_action`), for any leading batch shape."""
        from mani_skill.utils.gym_utils import clip_and_scale_action

        return clip_and_scale_action(actions[..., self.actions], self.low, self.high).numpy()


def controller_groups(u: Any) -> tuple[list[ControllerGroup], list[list[Any]]]:
    """The PD joint controllers of env `u`'s control mode (physx_cpu) and each one's PhysX joints.
    Raises if the mode uses a controller a lean step cannot reproduce."""
    from mani_skill.agents.controllers.pd_joint_pos import PDJointPosController

    from ilad_bench.tasks.relocate import controller_parts

    if u.gpu_sim_enabled:
        raise IladBenchError("lean stepping needs a physx_cpu env; the GPU batch steps through ManiSkill")
    groups, joints, start = [], [], 0
    for uid, c in controller_parts(u.agent.controller).items():
        cfg = getattr(c, "config", None)
        if not isinstance(c, PDJointPosController) or cfg.use_target or cfg.interpolate or not cfg.normalize_action:
            raise IladBenchError(f"lean stepping drives normalized PD joint controllers without targets or interpolation; got {c!r}")
        n = len(c.joints)
        lead = getattr(cfg, "max_lead", None)
        groups.append(ControllerGroup(
            uid=uid, dof=np.asarray(c.active_joint_indices.cpu().numpy()), actions=slice(start, start + n),
            low=c.action_space_low.cpu(), high=c.action_space_high.cpu(),
            kind="delta" if cfg.use_delta else ("lead" if lead is not None else "absolute"),
            lead=lead, alpha=float(getattr(cfg, "smoothing", 0.0))))
        joints.append([j._objs[0] for j in c.joints])
        start += n
    check_plain_hooks(u)
    return groups, joints


def check_plain_hooks(u: Any) -> None:
    """Raise if the task overrides a per-step hook of ManiSkill's BaseEnv a lean step would skip."""
    from mani_skill.envs.sapien_env import BaseEnv

    hooks = ("_before_control_step", "_after_control_step", "_before_simulation_step", "_after_simulation_step")
    overridden = [h for h in hooks if getattr(type(u), h) is not getattr(BaseEnv, h)]
    if overridden:
        raise IladBenchError(f"the task overrides {overridden}; a lean step would skip them: step it with env.step instead")


def drive_targets(g: ControllerGroup, scaled: np.ndarray, qpos: np.ndarray, command: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
    """Drive targets of group `g` for its scaled actions `scaled` (..., n) at joint positions
    `qpos` (..., dof: the whole articulation's), and the filter's new command (None when
    unfiltered), for one env or a batch (rows are independent): the law of the
    task's controllers (`PDJointPosController` deltas, `floating_allegro.PDJointPosLeadController`)
    in float32 numpy, bitwise as ManiSkill's torch ops."""
    q = qpos[..., g.dof]
    if g.kind == "delta":
        return q + scaled, command
    if g.kind == "lead":
        a = scaled
        if g.filtered:
            a = np.float32(g.alpha) * command + np.float32(1 - g.alpha) * a
            command = a
        return np.clip(a, q - np.float32(g.lead), q + np.float32(g.lead)), command
    return scaled, command


def controller_commands(u: Any, groups: list[ControllerGroup]) -> dict[str, np.ndarray]:
    """The filtered groups' last commands, read from env `u`'s controllers (one env)."""
    from ilad_bench.tasks.relocate import controller_parts

    subs = controller_parts(u.agent.controller)
    return {g.uid: subs[g.uid]._command[0].cpu().numpy().astype(np.float32) for g in groups if g.filtered}


# ----------------------------------------------------------------------------------------------



class _Scene:
    """One environment's PhysX handles and its episode constants, as the lean step reads them."""

    def __init__(self, env: Any, time_s: dict[str, float]) -> None:
        u = env.unwrapped
        self.env, self.u = env, u
        self.px = u.scene.px
        self.art = u.agent.robot._objs[0]
        self.palm = u.agent.palm_link._objs[0]
        self.substeps = int(u._sim_steps_per_control)
        self.groups, self.joints = controller_groups(u)
        self.time_s = time_s
        """Where the step's wall time goes (`STEP_PARTS`), summed over the vec env's scenes."""
        self.episode()

    def episode(self) -> None:
        """Re-read what a reset or state restore changes: the active object, the hand, the
        controllers' commands."""
        u = self.u
        self.entity, self.body = u.obj._objs[0], u.obj._bodies[0]
        self.hand_entities = u._hand_entities
        self.commands = controller_commands(u, self.groups)
        self.qpos = self.art.get_qpos()
        self.unsynced = 0

    def step(self, targets: list[np.ndarray]) -> None:
        """One control step: this env's drive targets of each group, then the physics substeps."""
        t0 = time.perf_counter()
        for joints, target in zip(self.joints, targets):
            for joint, value in zip(joints, target.tolist()):
                joint.set_drive_target(value)
        t1 = time.perf_counter()
        for _ in range(self.substeps):
            self.px.step()
        t2 = time.perf_counter()
        self.time_s["drive_writes"] += t1 - t0
        self.time_s["physics"] += t2 - t1
        self.unsynced += 1

    def read(self) -> tuple[np.ndarray, ...]:
        """(object raw pose 7, qpos, qvel, object linear and angular velocity, palm raw pose 7, touching)."""
        from ilad_bench.tasks.relocate import cpu_hand_touches

        t0 = time.perf_counter()
        pose, palm = self.entity.pose, self.palm.entity_pose
        self.qpos = self.art.get_qpos()  # also the next step's start (what the controllers read)
        out = (np.concatenate([pose.p, pose.q]), self.qpos, self.art.get_qvel(), self.body.linear_velocity,
               self.body.angular_velocity, np.concatenate([palm.p, palm.q]))
        t1 = time.perf_counter()
        touching = cpu_hand_touches(self.px, self.entity, self.hand_entities)
        self.time_s["state_reads"] += t1 - t0
        self.time_s["contact_scan"] += time.perf_counter() - t1
        return (*out, touching)

    def sync(self) -> None:
        """Write what ManiSkill's own steps would have left behind (the controllers' commands, the
        step counter), so that `get_state_dict` and `env.step` can follow lean steps."""
        if not self.unsynced:
            return
        from ilad_bench.tasks.relocate import controller_parts

        u = self.u
        subs = controller_parts(u.agent.controller)
        for uid, cmd in self.commands.items():
            subs[uid]._command = torch.from_numpy(cmd.copy())[None]
        u._elapsed_steps += self.unsynced
        u._stepped_since_build = True
        self.unsynced = 0


class LeanRelocateVecEnv:
    """`ilad_bench.api.VecEnv` of `num_envs` relocate environments stepped lean (module docstring),
    in this process (`workers=1`) or split over `workers` processes."""

    def __init__(self, category: str, num_envs: int = 1, *, split: str = "train", object_ids: list[str] | None = None,
                 obs_mode: str = "state", seed: int = 0, workers: int = 1, **env_kwargs: Any) -> None:
        if num_envs < 1:
            raise IladBenchError(f"num_envs must be >= 1 (got {num_envs})")
        if workers < 1:
            raise IladBenchError(f"workers must be >= 1 (got {workers})")
        if obs_mode not in SUITE_OBS_MODES:
            raise IladBenchError(f"unsupported obs mode {obs_mode!r}; lean rollouts support: {', '.join(SUITE_OBS_MODES)}")
        if env_kwargs.get("reward_mode", "dense") not in ("dense", "normalized_dense"):
            raise IladBenchError(f"lean rollouts compute the dense reward; got reward_mode={env_kwargs['reward_mode']!r} "
                                 "(use RelocateVecEnv for other reward modes)")
        env_id_for(category)
        self.category, self.split, self.obs_mode, self.backend = category, split, obs_mode, "physx_cpu"
        self.num_envs, self.seed = int(num_envs), int(seed)
        self.workers = min(int(workers), self.num_envs)
        self.device = torch.device("cpu")
        self.env_time_s = 0.0
        kwargs = _env_kwargs(obs_mode, split, object_ids, "physx_cpu", env_kwargs)
        kwargs["num_envs"] = 1
        self._normalized = kwargs.get("reward_mode") == "normalized_dense"
        self._shards: list[_ShardClient] = []
        self._scenes: list[_Scene] = []
        self._time_s = dict.fromkeys((*STEP_PARTS, "step_wall"), 0.0)
        self.steps_taken = 0
        """Batched control steps taken in this process (one per `step` call; 0 with workers)."""
        if self.workers == 1:
            self._scenes = [_Scene(_make_suite(category, dict(kwargs)), self._time_s) for _ in range(self.num_envs)]
            u = self._scenes[0].u
            self.max_episode_steps = int(self._scenes[0].env.get_wrapper_attr("_max_episode_steps"))
            self.single_action_dim = int(u.single_action_space.shape[0])
        else:
            bounds = np.linspace(0, self.num_envs, self.workers + 1).round().astype(int)
            self._shards = [_ShardClient(category, int(b - a), dict(obs_mode=obs_mode, split=split, object_ids=object_ids,
                                                                    seed=seed, **env_kwargs), list(range(a, b)))
                            for a, b in zip(bounds[:-1], bounds[1:])]
            meta = [s.recv() for s in self._shards]
            self.max_episode_steps, self.single_action_dim = meta[0]
        self._consts: tuple[torch.Tensor, ...] | None = None
        self._t = np.zeros(self.num_envs, dtype=np.int64)

    @property
    def physics_time_s(self) -> float:
        """Wall time spent inside the PhysX substeps so far (in-process envs only; 0 with workers)."""
        return self._time_s["physics"]

    def step_breakdown_s(self) -> dict[str, float]:
        """Wall time of the lean steps so far by part (`STEP_PARTS`; in-process envs only, zeros
        with workers; kept after `close`), and `step_wall`, the wall time of the `step` calls they
        are part of."""
        return dict(self._time_s)

    @property
    def unwrapped(self) -> None:
        """No single in-process ManiSkill env (see `envs`)."""
        return None

    @property
    def envs(self) -> list[Any]:
        """The in-process ManiSkill envs (empty when the envs live in worker processes)."""
        return [s.env for s in self._scenes]

    # ------------------------------------------------------------------------------------------
    def _seeds(self, seed: int | list[int] | None) -> list[int | None]:
        return env_seeds(seed, self.num_envs) or [None] * self.num_envs

    def reset(self, seed: int | list[int] | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Reset every environment through its own ManiSkill reset (`seed` int: env i gets
        seed + i; or one seed per env)."""
        seeds = self._seeds(seed)
        t0 = time.perf_counter()
        self._t[:] = 0
        if self._shards:
            for s in self._shards:
                s.send(("reset", [seeds[i] for i in s.rows], options))
            out = [s.recv() for s in self._shards]
            self.env_time_s += time.perf_counter() - t0
            return _stack_trees([o[0] for o in out]), _stack_trees([o[1] for o in out])
        obs, infos = [], []
        self._consts = None
        for s, sd in zip(self._scenes, seeds):
            s.sync()  # e.g. a history_independent reset asks whether the scene was stepped
            o, i = s.env.reset(seed=sd, options=options)
            s.episode()
            obs.append(o)
            infos.append({k: v for k, v in i.items() if k != "reconfigure"})
        self.env_time_s += time.perf_counter() - t0
        return _stack_trees(obs), _stack_trees(infos)

    def step(self, action: Any) -> tuple[dict, torch.Tensor, torch.Tensor, torch.Tensor, dict]:
        """Step all environments with (B, A) actions in [-1, 1] (clipped like `env.step`)."""
        a = torch.as_tensor(action.detach().cpu() if isinstance(action, torch.Tensor) else np.asarray(action),
                            dtype=torch.float32).reshape(self.num_envs, self.single_action_dim)
        t0 = time.perf_counter()
        if self._shards:
            for s in self._shards:
                s.send(("step", a[s.rows]))
            out = [s.recv() for s in self._shards]
            self.env_time_s += time.perf_counter() - t0
            return tuple(_stack_trees([o[j] for o in out]) if j in (0, 4) else torch.cat([o[j] for o in out]) for j in range(5))
        result = self._step_local(a)
        dt = time.perf_counter() - t0
        self.env_time_s += dt
        self._time_s["step_wall"] += dt
        return result

    def _step_local(self, a: torch.Tensor) -> tuple[dict, torch.Tensor, torch.Tensor, torch.Tensor, dict]:
        from ilad_bench.tasks.relocate import MAX_DENSE_REWARD, dense_reward, evaluate_poses, object_pose_from, state_from_info
        from ilad_bench.tasks.pointcloud import transform_points

        scenes = self._scenes
        t0 = time.perf_counter()
        # every env's drive targets in one op per group (scenes are independent: the order of
        # reads and writes across them does not matter)
        qpos = np.stack([s.qpos for s in scenes])
        targets = []
        for g in scenes[0].groups:
            cmd = np.stack([s.commands[g.uid] for s in scenes]) if g.filtered else None
            target, cmd = drive_targets(g, g.scale(a), qpos, cmd)
            if cmd is not None:
                for s, c in zip(scenes, cmd):
                    s.commands[g.uid] = c
            targets.append(target)
        self._time_s["controller_law"] += time.perf_counter() - t0
        for i, s in enumerate(scenes):
            s.step([t[i] for t in targets])
        reads = [s.read() for s in scenes]
        t0 = time.perf_counter()
        raw, qpos, qvel, lin, ang, palm = (torch.from_numpy(np.stack([r[j] for r in reads]).astype(np.float32)) for j in range(6))
        touching = torch.tensor([r[6] for r in reads], dtype=torch.bool)
        us = [s.u for s in scenes]
        if self._consts is None:
            self._consts = self._episode_constants()
        goal, rest, com, surface = self._consts
        info = evaluate_poses(object_pose_from(raw, com), goal, rest, qpos, qvel, lin, ang, touching, palm)
        self._t += 1
        info["elapsed_steps"] = torch.as_tensor(self._t.astype(np.int32))
        state = state_from_info(info, goal)
        if self.obs_mode == "state":
            points = transform_points(surface, raw)
            points = torch.nan_to_num(points.float(), nan=0.0, posinf=0.0, neginf=0.0).clamp(-1e3, 1e3)
        else:  # the camera's cloud: each env renders its own scene
            for s in scenes:
                s.sync()
            points = torch.cat([u.get_obs({k: v[i:i + 1] for k, v in info.items()})["extra"]["object_pointcloud"]
                                for i, u in enumerate(us)])
        reward = dense_reward(info, goal, rest)
        if self._normalized:
            reward = reward / MAX_DENSE_REWARD
        terminated = info["fail"].clone()
        truncated = torch.as_tensor(self._t >= self.max_episode_steps)
        self._time_s["task_math"] += time.perf_counter() - t0
        self.steps_taken += 1
        return dict(state=state, object_pointcloud=points), reward.float(), terminated, truncated, info

    def _episode_constants(self) -> tuple[torch.Tensor, ...]:
        """(goal (B, 3), resting centre-of-mass height (B,), centre of mass in the object frame
        (B, 3), surface samples (B, N, 3)) of the current episodes (re-read after resets and restores)."""
        us = [s.u for s in self._scenes]
        return (torch.cat([u.goal_pos for u in us]), torch.cat([u.rest_com_height for u in us]),
                torch.cat([u._com_all[u.asset_idx] for u in us]), torch.stack([u._points_all[u.asset_idx[0]] for u in us]))

    # ------------------------------------------------------------------------------------------
    def _each(self, name: str, *args: Any) -> list[Any]:
        """Call a method of every base env (in order of env index)."""
        if self._shards:
            for s in self._shards:
                s.send(("call", name, args))
            return [x for s in self._shards for x in s.recv()]
        for s in self._scenes:
            s.sync()
        self._consts = None  # the call may change an episode
        return [getattr(s.u, name)(*args) for s in self._scenes]

    def get_state(self) -> dict:
        """Batched snapshot of every environment (as `RelocateVecEnv.get_state`)."""
        return _stack_trees(self._each("get_state_dict"))

    def set_state(self, state: dict, env_idx: list[int] | torch.Tensor | None = None) -> None:
        """Restore a snapshot from `get_state` (all environments, or those in `env_idx`)."""
        idx = list(range(self.num_envs)) if env_idx is None else [int(i) for i in env_idx]
        if self._shards:
            for s in self._shards:
                mine = [(row, i) for row, i in enumerate(idx) if i in s.rows]
                s.send(("set_state", [(s.rows.index(i), _slice_tree(state, row)) for row, i in mine]))
            for s in self._shards:
                s.recv()
            return
        self._consts = None
        for row, i in enumerate(idx):
            self._scenes[i].sync()
            self._scenes[i].u.set_state_dict(_slice_tree(state, row))
            self._scenes[i].episode()

    def get_obs(self) -> dict:
        """Current observations (e.g. after `set_state`)."""
        return _stack_trees([suite_obs(o) for o in self._each("get_obs")])

    def render(self) -> Any:
        """Frames of the envs' render cameras (B, H, W, 3), after syncing the lean steps (make the
        env with `render_mode="rgb_array"`; in-process envs only)."""
        if self._shards:
            raise IladBenchError("render() needs the envs in this process (workers=1)")
        return torch.cat([torch.as_tensor(f) for f in self._each("render")])

    def keypoints(self) -> torch.Tensor:
        """(B, K, 3) world positions of the hand keypoints."""
        return torch.cat(self._each("hand_keypoints"))

    def object_ids(self) -> list[str]:
        """The object id of each environment's current episode (what the evaluation records per trial)."""
        return [oid for ids in self._each("current_object_ids") for oid in ids]

    def close(self) -> None:
        """Close the environments and worker processes."""
        for s in self._scenes:
            s.env.close()
        self._scenes = []
        for s in self._shards:
            s.close()
        self._shards = []


# ----------------------------------------------------------------------------------------------
# worker processes: each holds a LeanRelocateVecEnv over its rows and answers the parent's pipe
def _shard_main(conn: Any, category: str, num_envs: int, kwargs: dict, parent_pid: int) -> None:
    """A worker's loop; it exits when the parent says so, its pipe closes, or the parent dies."""
    from ilad_bench.procs import die_with_parent

    die_with_parent(parent_pid)
    torch.set_num_threads(1)
    env = LeanRelocateVecEnv(category, num_envs, workers=1, **kwargs)
    conn.send((env.max_episode_steps, env.single_action_dim))
    try:
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                return
            kind = msg[0]
            if kind == "step":
                conn.send(env._step_local(msg[1]))
            elif kind == "reset":
                conn.send(env.reset(seed=msg[1], options=msg[2]))
            elif kind == "call":
                conn.send(env._each(msg[1], *msg[2]))
            elif kind == "set_state":
                for i, st in msg[1]:
                    env.set_state(st, [i])
                conn.send(None)
            elif kind == "close":
                return
    finally:
        env.close()


class _ShardClient:
    """The parent's end of one worker process."""

    def __init__(self, category: str, num_envs: int, kwargs: dict, rows: list[int]) -> None:
        ctx = mp.get_context("spawn")
        self.rows = rows
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_shard_main, args=(child, category, num_envs, kwargs, os.getpid()), daemon=True)
        self.proc.start()
        child.close()

    def send(self, msg: Any) -> None:
        self.conn.send(msg)

    def recv(self) -> Any:
        try:
            return self.conn.recv()
        except EOFError as e:
            raise IladBenchError(f"a lean rollout worker (envs {self.rows}) died (exit code {self.proc.exitcode})") from e

    def close(self) -> None:
        try:
            self.conn.send(("close",))
        except (BrokenPipeError, OSError):
            pass
        self.proc.join(timeout=10)
        if self.proc.is_alive():
            self.proc.terminate()
        self.conn.close()
