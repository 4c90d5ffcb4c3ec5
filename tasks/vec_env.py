"""Batched relocate environments behind one interface (`ilad_bench.api.VecEnv`): torch tensors
in and out with leading `num_envs`, no auto-reset, batched state save/restore for planners.

* physx_cpu, num_envs = 1: the ManiSkill env in this process.
* physx_cpu, num_envs > 1: gymnasium's `AsyncVectorEnv` of ManiSkill's `CPUGymWrapper`, one
  process per environment (autoreset disabled), converted to batched torch tensors.
* physx_cuda: ManiSkill's GPU batch (one object per parallel scene).

```python
from ilad_bench.tasks import make_vec_env
env = make_vec_env("mug", num_envs=4)
obs, info = env.reset(seed=0)            # obs["state"] (4, 70), obs["object_pointcloud"] (4, 512, 3)
obs, rew, term, trunc, info = env.step(torch.zeros(4, 22))
snap = env.get_state(); ...; env.set_state(snap)   # restore all envs (CEM planning)
kp = env.keypoints()                     # (4, 17, 3) hand keypoints (KEYPOINT_LINK_NAMES)
```

Observations. The suite's methods read {"state": (B, STATE_DIM) (layout
`relocate.STATE_LAYOUT`), "object_pointcloud": (B, N, 3)}. The suite's obs modes keep their
meaning ("state": the object's exact surface samples; "pointcloud": the object's points cut out
of the workspace camera's cloud); each asks the env for the ManiSkill obs mode
`ENV_OBS_MODES[mode]` ("state_dict", "pointcloud") and `suite_obs` takes the suite's two entries
out of its nested dict (`SuiteObservation` does so for a gym env).
"""

from __future__ import annotations

import os
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from ilad_bench.errors import IladBenchError, unknown_choice

BACKENDS = ("physx_cpu", "physx_cuda")
#: The suite's obs modes (profiles' `task.obs_mode`) -> the env's (ManiSkill) obs mode each asks for.
ENV_OBS_MODES: dict[str, str] = {"state": "state_dict", "pointcloud": "pointcloud"}
SUITE_OBS_MODES = tuple(ENV_OBS_MODES)


def env_id_for(category: str) -> str:
    """The registered env id of a category (`ILADRelocateMug-v1`, ...)."""
    from ilad_bench.tasks.relocate import CATEGORY_ENV_IDS

    if category not in CATEGORY_ENV_IDS:
        raise unknown_choice("category", category, list(CATEGORY_ENV_IDS))
    return CATEGORY_ENV_IDS[category]


def suite_obs(obs: dict[str, Any]) -> dict[str, Any]:
    """The suite's observation {"state", "object_pointcloud"} of the env's nested one (obs modes
    "state_dict", "pointcloud"): `relocate.state_from_obs` and `extra.object_pointcloud`. Batched
    torch in, batched torch out; an unbatched numpy observation (`CPUGymWrapper`'s) gives numpy."""
    from ilad_bench.tasks.relocate import state_from_obs

    return dict(state=state_from_obs(obs), object_pointcloud=obs["extra"]["object_pointcloud"])


class SuiteObservation(gym.ObservationWrapper):
    """A relocate env of obs mode "state_dict" or "pointcloud" (or a `CPUGymWrapper` of one)
    whose reset and step return the suite's observation (`suite_obs`)."""

    def __init__(self, env: gym.Env) -> None:
        from mani_skill.utils import common, gym_utils
        from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper
        from gymnasium.vector.utils import batch_space

        super().__init__(env)
        base = env.unwrapped
        if base.obs_mode not in ENV_OBS_MODES.values():
            raise IladBenchError(f"SuiteObservation needs an env of obs mode {' or '.join(ENV_OBS_MODES.values())}; got {base.obs_mode!r}")
        single = gym_utils.convert_observation_to_space(common.to_numpy(suite_obs(base._init_raw_obs)), unbatched=True)
        self.observation_space = single if isinstance(env, CPUGymWrapper) else batch_space(single, n=base.num_envs)

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        return suite_obs(observation)


def _env_kwargs(obs_mode: str, split: str, object_ids: list[str] | None, backend: str, env_kwargs: dict) -> dict:
    """gym.make kwargs of the env behind the suite's obs mode `obs_mode` (`ENV_OBS_MODES`)."""
    kw = dict(obs_mode=ENV_OBS_MODES[obs_mode], split=split, sim_backend=backend, reward_mode="dense")
    if object_ids:
        kw["object_ids"] = list(object_ids)
    if obs_mode != "pointcloud":
        kw["render_backend"] = "none"  # state obs need no renderer (and no Vulkan)
    kw.update(env_kwargs)
    return kw


def _make_single(category: str, kwargs: dict, seed: int | None = None):
    """One ManiSkill env (importable by worker processes)."""
    os.environ.setdefault("MS_SKIP_ASSET_DOWNLOAD_PROMPT", "1")
    from ilad_bench.tasks.registration import register_tasks

    register_tasks()  # idempotent; a spawned worker has them registered already by importing this package

    return gym.make(env_id_for(category), **kwargs)


def _make_suite(category: str, kwargs: dict) -> SuiteObservation:
    """One ManiSkill env (`_env_kwargs`) returning the suite's observation."""
    return SuiteObservation(_make_single(category, kwargs))


def _make_cpu_worker(category: str, kwargs: dict):
    """Factory of one CPU-wrapped worker env (for AsyncVectorEnv), returning the suite's
    observation (unbatched numpy, converted in the worker: only it crosses the pipe)."""
    from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper

    return SuiteObservation(CPUGymWrapper(_make_single(category, kwargs)))


def _to_tensor_tree(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _to_tensor_tree(v) for k, v in x.items()}
    if isinstance(x, torch.Tensor):
        return x
    return torch.as_tensor(np.asarray(x))


def _stack_trees(trees: list[Any]) -> Any:
    """Concatenate per-env (1, ...) arrays or tensors (scalars: one row each) of nested dicts
    along the batch."""
    if isinstance(trees[0], dict):
        return {k: _stack_trees([t[k] for t in trees]) for k in trees[0]}
    ts = [t if isinstance(t, torch.Tensor) else torch.as_tensor(np.asarray(t)) for t in trees]
    return torch.cat([t if t.dim() > 0 else t.reshape(1) for t in ts], dim=0)


def _slice_tree(tree: Any, i: int) -> Any:
    if isinstance(tree, dict):
        return {k: _slice_tree(v, i) for k, v in tree.items()}
    return tree[i : i + 1]


def env_seeds(seed: int | list[int] | None, num_envs: int) -> list[int] | None:
    """Per-env reset seeds of a batch: None stays None, an int s gives s, s + 1, ..., a list is
    checked against the batch size."""
    if seed is None:
        return None
    if isinstance(seed, (list, tuple)):
        if len(seed) != num_envs:
            raise IladBenchError(f"got {len(seed)} seeds for {num_envs} environments")
        return [int(s) for s in seed]
    return [int(seed) + i for i in range(num_envs)]


class RelocateVecEnv:
    """`ilad_bench.api.VecEnv` over the relocate task (see the module docstring)."""

    def __init__(self, category: str, num_envs: int = 1, *, split: str = "train", object_ids: list[str] | None = None,
                 obs_mode: str = "state", backend: str = "physx_cpu", seed: int = 0, **env_kwargs: Any):
        if backend not in BACKENDS:
            raise unknown_choice("backend", backend, BACKENDS)
        if obs_mode not in SUITE_OBS_MODES:
            raise IladBenchError(f"unsupported obs mode {obs_mode!r}; make_vec_env supports: {', '.join(SUITE_OBS_MODES)}")
        if num_envs < 1:
            raise IladBenchError(f"num_envs must be >= 1 (got {num_envs})")
        if backend == "physx_cuda" and not torch.cuda.is_available():
            raise IladBenchError("backend physx_cuda needs a CUDA GPU, and torch sees none; use backend='physx_cpu'")
        env_id_for(category)
        self.category, self.split, self.obs_mode, self.backend = category, split, obs_mode, backend
        self.num_envs = int(num_envs)
        self.seed = int(seed)
        kwargs = _env_kwargs(obs_mode, split, object_ids, backend, env_kwargs)
        self._async = None
        self._env = None
        if backend == "physx_cpu" and num_envs > 1:
            import functools

            from gymnasium.vector import AutoresetMode

            fns = [functools.partial(_make_cpu_worker, category, kwargs) for _ in range(num_envs)]
            self._async = gym.vector.AsyncVectorEnv(fns, context="spawn", autoreset_mode=AutoresetMode.DISABLED,
                                                    shared_memory=False)
            self.max_episode_steps = int(self._call("_max_episode_steps")[0])
            self.single_action_dim = int(self._async.single_action_space.shape[0])
            self.device = torch.device("cpu")
        else:
            self._env = _make_suite(category, dict(kwargs, num_envs=num_envs))
            self.max_episode_steps = int(self._env.get_wrapper_attr("_max_episode_steps"))
            self.single_action_dim = int(self._env.unwrapped.single_action_space.shape[0])
            self.device = self._env.unwrapped.device

    # ------------------------------------------------------------------------------------------
    @property
    def unwrapped(self):
        """The in-process ManiSkill env (None for the CPU multi-process batch)."""
        return None if self._env is None else self._env.unwrapped

    def _seeds(self, seed: int | list[int] | None) -> list[int] | None:
        return env_seeds(seed, self.num_envs)

    def reset(self, seed: int | list[int] | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Reset every environment (`seed` int: env i gets seed + i; or one seed per env)."""
        seeds = self._seeds(seed)
        if self._async is not None:
            obs, info = self._async.reset(seed=seeds, options=options)
            return _to_tensor_tree(obs), _to_tensor_tree(info)
        obs, info = self._env.reset(seed=seeds, options=options)
        return obs, info

    def step(self, action: Any) -> tuple[dict, torch.Tensor, torch.Tensor, torch.Tensor, dict]:
        """Step all environments with (B, 22) actions in [-1, 1]."""
        if self._async is not None:
            a = action.detach().cpu().numpy() if isinstance(action, torch.Tensor) else np.asarray(action)
            obs, rew, term, trunc, info = self._async.step(a.astype(np.float32))
            info = {k: v for k, v in info.items() if not k.startswith("_")}
            return (_to_tensor_tree(obs), torch.as_tensor(rew, dtype=torch.float32), torch.as_tensor(term),
                    torch.as_tensor(trunc), _to_tensor_tree(info))
        a = torch.as_tensor(action, dtype=torch.float32, device=self.device)
        obs, rew, term, trunc, info = self._env.step(a)
        return obs, rew.float(), term, trunc, info

    # ------------------------------------------------------------------------------------------
    def _call(self, name: str, *args: Any) -> list[Any]:
        return list(self._async.call(name, *args))

    def get_state(self) -> dict:
        """Batched snapshot of every environment (nested dict of (B, ...) tensors): the
        simulator's actors and articulations plus the task's goal, object and step counter."""
        if self._async is not None:
            return _stack_trees([_to_tensor_tree(s) for s in self._call("get_state_dict")])
        return self._env.unwrapped.get_state_dict()

    def set_state(self, state: dict, env_idx: list[int] | torch.Tensor | None = None) -> None:
        """Restore a snapshot from `get_state` (all environments, or those in `env_idx`, whose
        rows `state` then holds in order)."""
        if self._async is not None:
            idx = list(range(self.num_envs)) if env_idx is None else [int(i) for i in env_idx]
            for row, i in enumerate(idx):
                self._call_one(i, "set_state_dict", _slice_tree(state, row))
            return
        u = self._env.unwrapped
        if env_idx is not None:
            env_idx = torch.as_tensor(env_idx, device=u.device, dtype=torch.long)
        u.set_state_dict(state, env_idx)

    def _call_one(self, i: int, name: str, *args: Any) -> Any:
        """Call a method of the base env of worker `i` only (gymnasium's `call` sends the same
        arguments to every worker; this speaks its worker protocol to one pipe)."""
        pipe = self._async.parent_pipes[i]
        pipe.send(("_call", (name, args, {})))
        result, ok = pipe.recv()
        if not ok:
            raise IladBenchError(f"worker {i} failed in {name}: {result}")
        return result

    def get_obs(self) -> dict:
        """Current observations (e.g. after `set_state`)."""
        if self._async is not None:
            return _stack_trees([suite_obs(_to_tensor_tree(o)) for o in self._call("get_obs")])
        return suite_obs(self._env.unwrapped.get_obs())

    def keypoints(self) -> torch.Tensor:
        """(B, K, 3) world positions of the hand keypoints (`KEYPOINT_LINK_NAMES`)."""
        if self._async is not None:
            return _stack_trees(self._call("hand_keypoints"))
        return self._env.unwrapped.agent.keypoint_positions()

    def object_ids(self) -> list[str]:
        """The object id of each environment's current episode (what the evaluation records per trial)."""
        if self._async is not None:
            return [oid for ids in self._call("current_object_ids") for oid in ids]
        return self._env.unwrapped.current_object_ids()

    def close(self) -> None:
        """Close the environment(s) and worker processes."""
        if self._async is not None:
            self._async.close()
            self._async = None
        if self._env is not None:
            self._env.close()
            self._env = None


def make_vec_env(category: str, num_envs: int = 1, *, split: str = "train", object_ids: list[str] | None = None,
                 obs_mode: str = "state", backend: str = "physx_cpu", seed: int = 0, **env_kwargs: Any) -> RelocateVecEnv:
    """Make `num_envs` relocate environments of `category` (see the module docstring)."""
    return RelocateVecEnv(category, num_envs, split=split, object_ids=object_ids, obs_mode=obs_mode,
                          backend=backend, seed=seed, **env_kwargs)
