"""The real relocate task as the planners see it: make the task's environments, simulate
candidate action sequences from a saved state (save/restore), and place a target grasp in the
world.

A planning copy of the task simulates the candidates from the executing environment's state;
the executing environment itself is never restored, so the recorded demo is exactly what a
replay from its initial state produces. Rollout simulators (`ilad_bench.demos.cem.RolloutSim`):
  * `CPURolloutSim` (default, physx_cpu): candidates one after another, stepped lean (the
    task's physics without ManiSkill's per-step bookkeeping; docs/demos.md, "Demo generation
    speed"). On the CPU, throughput comes from worker processes (one pair of envs each).
  * `StepActionRolloutSim`: the same through ManiSkill's `set_state_dict` + `_step_action`
    (the reference the lean one is checked and timed against).
  * `GPURolloutSim` (`--backend physx_cuda`): the candidates batched across the parallel scenes
    of a physx_cuda planning env, one scene per candidate.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch

from ilad_bench.demos.hand_model import HandModel, wrist_to_float_qpos
from ilad_bench.errors import IladBenchError

from ilad_bench.tasks.agents.floating_allegro import CONTROL_MODE  # the demos' control mode (interface v2)
from ilad_bench.tasks.vec_env import env_id_for  # importing ilad_bench.tasks registers the envs


def task_env_kwargs(object_ids: list[str], split: str, backend: str = "physx_cpu", num_envs: int = 1) -> dict[str, Any]:
    """gym.make kwargs of the task as demos record it (also what a replay uses). Its obs mode
    "state" is the env's flat state there (a replay needs no observation); `make_task_env`
    reads it as the suite's obs mode."""
    return dict(
        obs_mode="state",
        control_mode=CONTROL_MODE,
        sim_backend=backend,
        num_envs=num_envs,
        split=split,
        object_ids=list(object_ids),
        reward_mode="dense",
    )


def make_task_env(category: str, object_ids: list[str], split: str, backend: str = "physx_cpu", num_envs: int = 1, **extra: Any):
    """The relocate task's gym env (ManiSkill), with the TimeLimit of the registration. `obs_mode`
    is the suite's: "state" (the default) and "pointcloud" give the suite's observation
    {"state", "object_pointcloud"} (`tasks.vec_env.SuiteObservation` over the env's
    `ENV_OBS_MODES` mode, as the demos record it); "none" the bare env."""
    import gymnasium as gym

    from ilad_bench.tasks.vec_env import ENV_OBS_MODES, SuiteObservation

    kw = task_env_kwargs(object_ids, split, backend, num_envs)
    kw.update(extra)
    suite = kw["obs_mode"] in ENV_OBS_MODES
    if suite:
        kw["obs_mode"] = ENV_OBS_MODES[kw["obs_mode"]]
    env = gym.make(env_id_for(category), **kw)
    return SuiteObservation(env) if suite else env


class StepActionRolloutSim:
    """The reference rollout: candidates one after another through the task's own
    `set_state_dict` and `_step_action` (ManiSkill's full control step). `CPURolloutSim` gives
    the same results faster; this one is kept to check it and to time the difference
    (`ilad-bench bench demos --rollout step-action`)."""

    def __init__(self, env) -> None:
        self.env = env.unwrapped
        self.seconds = 0.0

    def rollout(self, state: dict, actions: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """See `ilad_bench.demos.cem.RolloutSim`."""
        t0 = time.perf_counter()
        u = self.env
        kps, objs = [], []
        for seq in torch.as_tensor(actions, dtype=torch.float32):
            u.set_state_dict(state)
            for a in seq:
                u._step_action(a[None])
            kps.append(u.agent.keypoint_positions()[0])
            objs.append(u.object_position()[0])
        self.seconds += time.perf_counter() - t0
        return torch.stack(kps).cpu().float(), torch.stack(objs).cpu().float()


class CPURolloutSim:
    """Candidates one after another in a planning copy of the task (physx_cpu), stepped lean.

    Same physics as `env._step_action` of the task (checked against it in
    tests/test_demos.py), minus ManiSkill's per-step bookkeeping, which the planner does not
    need (docs/demos.md, "Demo generation speed"):
      * the full state (`set_state_dict`: task variables, the active object of the pool, every
        actor) is restored once per `rollout` call; between candidates only what a candidate
        changes is restored: the hand's articulation state and the active object's pose and
        velocity. The task's `set_state_dict` puts the parked pool objects back to sleep
        (setting their state wakes them, and PhysX would then simulate 40 objects resting on the
        floor for its 0.4 s wake counter, i.e. for the whole 25-substep candidate: 2.3x the
        PhysX time).
      * per control step, the control mode's drive targets (`tasks.lean.drive_targets`: the law
        of the task's controllers) are written straight to the PhysX joint drives and the
        physics substeps are called directly; the scaled actions of all candidates are computed
        in one batched op.
      * keypoints and the object position are read once per candidate, at its end.
    Drive targets need no restore: every control step writes all of them before stepping.
    """

    def __init__(self, env) -> None:
        from ilad_bench.tasks.lean import controller_groups

        u = env.unwrapped
        if u.gpu_sim_enabled:
            raise IladBenchError("CPURolloutSim needs a physx_cpu planning env; use GPURolloutSim for physx_cuda")
        self._groups, self._joints = controller_groups(u)
        self.env = u
        self.seconds = 0.0
        self._px = u.scene.px
        self._art = u.agent.robot._objs[0]
        self._substeps = int(u._sim_steps_per_control)
        self._kp_links = [link._objs[0] for link in u.agent.keypoint_links]

    def rollout(self, state: dict, actions: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """See `ilad_bench.demos.cem.RolloutSim`."""
        import sapien

        from ilad_bench.tasks.lean import drive_targets

        t0 = time.perf_counter()
        u = self.env
        u.set_state_dict(state)  # the full task state; the task puts its parked objects back to sleep
        # what a candidate changes, as ManiSkill's CPU set_state writes it (same calls, same order)
        h = np.asarray(state["articulations"][u.agent.robot.name], dtype=np.float32).reshape(-1)
        dof = self._art.dof
        root_pose, root_v, root_w = sapien.Pose(h[0:3], h[3:7]), h[7:10], h[10:13]
        qpos, qvel = h[13:13 + dof], h[13 + dof:13 + 2 * dof]
        o = np.asarray(state["actors"][u.obj.name], dtype=np.float32).reshape(-1)
        obj_pose, obj_v, obj_w = sapien.Pose(o[0:3], o[3:7]), o[7:10], o[10:13]
        entity, body = u.obj._objs[0], u.obj._bodies[0]
        acts = torch.as_tensor(actions, dtype=torch.float32)
        scaled = [g.scale(acts) for g in self._groups]  # every candidate's targets in one op per group
        commands0 = {}
        for g in self._groups:
            if g.filtered:  # the filter's last command, from the saved controller state
                ctl = state.get("controller", {})
                commands0[g.uid] = np.asarray((ctl[g.uid] if g.uid else ctl)["command"], dtype=np.float32).reshape(-1)
        kps = np.empty((len(acts), len(self._kp_links), 3), dtype=np.float32)
        raw = np.empty((len(acts), 7), dtype=np.float32)
        art, px = self._art, self._px
        for n in range(len(acts)):
            art.set_root_pose(root_pose)
            art.set_root_linear_velocity(root_v)
            art.set_root_angular_velocity(root_w)
            art.set_qpos(qpos)
            art.set_qvel(qvel)
            entity.pose = obj_pose
            body.linear_velocity = obj_v
            body.angular_velocity = obj_w
            commands = {k: v.copy() for k, v in commands0.items()}
            for step in range(acts.shape[1]):
                q = art.get_qpos()
                for g, joints, a_all in zip(self._groups, self._joints, scaled):
                    target, cmd = drive_targets(g, a_all[n, step], q, commands.get(g.uid))
                    if cmd is not None:
                        commands[g.uid] = cmd
                    for joint, value in zip(joints, target.tolist()):
                        joint.set_drive_target(value)
                for _ in range(self._substeps):
                    px.step()
            for k, link in enumerate(self._kp_links):
                kps[n, k] = link.entity_pose.p
            pose = entity.pose
            raw[n, :3], raw[n, 3:] = pose.p, pose.q
        objs = u.centre_of_mass(torch.from_numpy(raw))  # the task's object_position, for every candidate
        self.seconds += time.perf_counter() - t0
        return torch.from_numpy(kps), objs.float()


def require_physx_gpu() -> None:
    """Enable SAPIEN's GPU PhysX, or raise an IladBenchError saying why it cannot be. Must run
    before any CPU PhysX scene of the process exists (SAPIEN enables GPU PhysX only first)."""
    from sapien import physx

    if physx.is_gpu_enabled():
        return
    if not torch.cuda.is_available():
        raise IladBenchError("--backend physx_cuda needs a CUDA GPU (torch.cuda.is_available() is False here); "
                             "use --backend physx_cpu (the default)")
    try:
        physx.enable_gpu()
    except Exception as e:  # no GPU library and no network to fetch it, or PhysX already in use on CPU
        raise IladBenchError(
            f"could not enable GPU PhysX ({type(e).__name__}: {e}); SAPIEN needs libPhysXGpu_64.so in "
            f"~/.sapien/physx/{physx.version()}/ (fetched from GitHub on first use) and must enable the GPU "
            "before any CPU scene is made in the process") from e


class GPURolloutSim:
    """Candidates batched across the parallel scenes of a physx_cuda planning copy of the task
    (the issue's GPU path): one scene per candidate, the executing env's state broadcast to all
    scenes, the K actions stepped for all candidates at once.

    Every scene of the planning env must hold the episode's object, so the planning env is
    (re)built with that single object whenever the executing env's object changes (a few
    seconds on the GPU, once per attempt at most). The executing env stays on physx_cpu, so
    the recorded demos replay on the CPU as before; the candidates' physics is GPU PhysX with
    the task's settings (not bitwise the CPU's: a planning model, as the paper's).

    `backend="physx_cpu"` (one scene, `num_envs=1`) runs the same code on the CPU, candidate by
    candidate: for checking this path without a GPU (tests, `gpu_check --dry-run`), not for speed."""

    def __init__(self, exec_env, num_envs: int, backend: str = "physx_cuda") -> None:
        if backend == "physx_cuda":
            require_physx_gpu()
        elif backend != "physx_cpu" or int(num_envs) != 1:
            raise IladBenchError(f"GPURolloutSim runs on physx_cuda, or on physx_cpu with num_envs=1 (got {backend}, {num_envs})")
        self.exec_env = exec_env.unwrapped
        self.backend = backend
        self.num_envs = int(num_envs)
        self.seconds = 0.0
        self.builds = 0
        self._env = None
        self._object_id: str | None = None

    def _planning_env(self, object_id: str):
        """The planning env whose scenes all hold `object_id`."""
        if self._object_id != object_id:
            if self._env is not None:
                self._env.close()
            u = self.exec_env
            # no renderer: a GPU machine need not have a Vulkan device for planning
            self._env = make_task_env(u.category, [object_id], u.split, backend=self.backend, num_envs=self.num_envs,
                                      obs_mode="none", reward_mode="none", render_backend="none")
            self._env.reset(seed=0)
            self._object_id = object_id
            self.builds += 1
        return self._env.unwrapped

    def broadcast_state(self, state: dict, g) -> dict:
        """The executing env's (1-scene) state as a state dict of the planning env `g`: its own
        object actor and asset index, everything else copied to all scenes."""
        n, dev = g.num_envs, g.device
        obj_key = self.exec_env.obj.name
        out = g.get_state_dict()
        for kind in ("actors", "articulations"):
            for key in out.get(kind, {}):
                src = state[kind][obj_key if key == g.obj.name else key]
                out[kind][key] = torch.as_tensor(src, dtype=torch.float32, device=dev).reshape(1, -1).expand(n, -1).clone()
        for key in ("goal_pos", "rest_com_height", "elapsed_steps"):
            out["task"][key] = torch.as_tensor(state["task"][key], device=dev).reshape(1, -1).expand(n, -1).clone()

        def broadcast(tree):  # controller state (the v2 finger filter's command), one row -> every scene
            if isinstance(tree, dict):
                return {k: broadcast(v) for k, v in tree.items()}
            return torch.as_tensor(tree, dtype=torch.float32, device=dev).reshape(1, -1).expand(n, -1).clone()

        if "controller" in state:
            out["controller"] = broadcast(state["controller"])
        return out

    def rollout(self, state: dict, actions: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """See `ilad_bench.demos.cem.RolloutSim`; candidates in chunks of `num_envs` scenes."""
        t0 = time.perf_counter()
        u = self.exec_env
        asset = u.assets[int(torch.as_tensor(state["task"]["asset_idx"]).reshape(-1)[0])]
        g = self._planning_env(asset.object_id)
        gstate = self.broadcast_state(state, g)
        acts = torch.as_tensor(actions, dtype=torch.float32, device=g.device)
        kps, objs = [], []
        for start in range(0, len(acts), self.num_envs):
            chunk = acts[start:start + self.num_envs]
            m = len(chunk)
            if m < self.num_envs:  # pad: the spare scenes repeat the last candidate
                chunk = torch.cat([chunk, chunk[-1:].expand(self.num_envs - m, -1, -1)], 0)
            g.set_state_dict(gstate)
            for k in range(chunk.shape[1]):
                g._step_action(chunk[:, k])
            kps.append(g.agent.keypoint_positions()[:m])
            objs.append(g.object_position()[:m])
        self.seconds += time.perf_counter() - t0
        return torch.cat(kps).cpu().float(), torch.cat(objs).cpu().float()

    def close(self) -> None:
        """Close the planning env."""
        if self._env is not None:
            self._env.close()
            self._env = None
            self._object_id = None


def _euler_alternative(q22: torch.Tensor) -> torch.Tensor:
    """The other Euler triple for the same rotation, (a+pi, pi-b, c+pi) wrapped to (-pi, pi]."""
    out = q22.clone()
    wrap = lambda x: torch.remainder(x + torch.pi, 2 * torch.pi) - torch.pi  # noqa: E731
    out[..., 3] = wrap(q22[..., 3] + torch.pi)
    out[..., 4] = wrap(torch.pi - q22[..., 4])
    out[..., 5] = wrap(q22[..., 5] + torch.pi)
    return out


def place_grasps(hand: HandModel, env, wrist_pos: np.ndarray, wrist_rot: np.ndarray, qpos: np.ndarray, table_margin: float = 0.003) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Object-frame grasps -> world, for the env's current object pose. Returns (22-D qpos
    relative to the agent root (N, 22), world keypoints (N, 17, 3), feasible (N,) bool: every
    hand surface sample above the table and the base within its joint limits)."""
    from mani_skill.utils.geometry.rotation_conversions import quaternion_to_matrix

    from ilad_bench.tasks.agents import floating_allegro as fa

    u = env.unwrapped
    pose = u.obj.pose.raw_pose[0].cpu().float()
    r_obj = quaternion_to_matrix(pose[3:7])
    root = u.agent.robot.pose.raw_pose[0].cpu().float()
    if not torch.allclose(root[3:7], torch.tensor([1.0, 0, 0, 0]), atol=1e-5):
        raise IladBenchError("the hand's root pose is rotated; place_grasps assumes an axis-aligned root")
    wp = torch.as_tensor(wrist_pos) @ r_obj.T + pose[:3]
    wr = r_obj @ torch.as_tensor(wrist_rot)
    q = torch.as_tensor(qpos)
    with torch.no_grad():
        tf = hand.link_transforms(wp, wr, q)
        above = hand.surface_points(tf)[..., 2].amin(-1) > table_margin
        kp = hand.keypoints(tf)
    q22 = wrist_to_float_qpos(wp - root[:3], wr, q)
    alt = _euler_alternative(q22)
    use_alt = alt[:, 3:6].norm(dim=-1) < q22[:, 3:6].norm(dim=-1)
    q22 = torch.where(use_alt[:, None], alt, q22)
    within = (q22[:, :3].abs() < fa.BASE_TRANSLATION_LIMIT).all(-1)
    return q22, kp, above & within


def rest_index_of(env, asset) -> int:
    """Which of the object's resting poses (`tasks.resting`) the episode started in: the one
    whose up axis in the object frame matches (a yaw about the vertical does not change it)."""
    from mani_skill.utils.geometry.rotation_conversions import quaternion_to_matrix

    from ilad_bench.tasks.resting import resting_poses

    q = env.unwrapped.obj.pose.raw_pose[0, 3:7].cpu().float()
    up_now = quaternion_to_matrix(q)[2, :]
    rest = torch.as_tensor(resting_poses(asset)[:, 3:7], dtype=torch.float32)
    ups = quaternion_to_matrix(rest)[:, 2, :]
    return int(torch.argmax(ups @ up_now))
