"""`RelocateTaskFactory`, the `ilad_bench.api.TaskFactory` of a relocate category: makes its
environments with `tasks.lean` (physx_cpu, the default) or `tasks.vec_env` (ManiSkill's env.step,
or the GPU batch). Apart from both, so that `lean` can build on `vec_env` without a circle."""

from __future__ import annotations

import dataclasses
from typing import Any

from ilad_bench.errors import IladBenchError, unknown_choice
from ilad_bench.tasks.vec_env import env_id_for, make_vec_env


#: How a factory's CPU environments are stepped: "lean" (`tasks.lean`, in-process batched, the
#: default) or "gym" (`tasks.vec_env.RelocateVecEnv`: ManiSkill's env.step, one process per env).
ROLLOUTS = ("lean", "gym")


@dataclasses.dataclass
class RelocateTaskFactory:
    """`ilad_bench.api.TaskFactory` of a relocate category: the harness's way to make envs."""

    category: str
    obs_mode: str = "state"
    backend: str = "physx_cpu"
    object_ids: list[str] | None = None
    env_kwargs: dict = dataclasses.field(default_factory=dict)
    rollout: str = "lean"
    """physx_cpu: "lean" (in-process batched lean steps, `tasks.lean`) or "gym" (ManiSkill's env.step,
    one worker process per env); both give the same numbers (tests/test_lean.py)."""
    workers: int = 1
    """physx_cpu lean rollouts: processes the envs are split over (the job's cores)."""

    def __post_init__(self) -> None:
        self.env_id = env_id_for(self.category)
        if self.rollout not in ROLLOUTS:
            raise unknown_choice("rollout", self.rollout, ROLLOUTS)
        if int(self.workers) < 1:
            raise IladBenchError(f"workers must be >= 1 (got {self.workers})")

    def make(self, num_envs: int, *, split: str = "train", seed: int = 0) -> Any:
        """Create `num_envs` parallel environments on objects of `split`."""
        if self.backend == "physx_cpu" and self.rollout == "lean":
            from ilad_bench.tasks.lean import LeanRelocateVecEnv

            return LeanRelocateVecEnv(self.category, num_envs, split=split, object_ids=self.object_ids,
                                      obs_mode=self.obs_mode, seed=seed, workers=self.workers, **self.env_kwargs)
        return make_vec_env(self.category, num_envs, split=split, object_ids=self.object_ids, obs_mode=self.obs_mode,
                            backend=self.backend, seed=seed, **self.env_kwargs)
