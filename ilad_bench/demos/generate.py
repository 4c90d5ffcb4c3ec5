"""Demonstration generation (paper Sec. 3.1): per attempt, reset the task, take a valid grasp of
the episode's object that the hand can reach in the object's resting pose, plan toward it with
CEM-MPC (or RRT, or CEM on the palm-object distance for the "w/o grasp poses" ablation) in the
real task, and record the executed actions. An attempt that does not get below delta is logged
and skipped, never written. A demo that reaches delta then closes the grasp (`DemoSpec.close_steps`,
`hold_steps`, `squeeze`; docs/demos.md, "Demo end: closed grasp"): the base moves to the target
grasp's, the fingers to its joints pushed `squeeze` rad past them (past the contact, so the
drives press), then the grasp is held; these steps are recorded like the planner's.

Layout of a dataset folder `demos_dir()/{name}-{config hash}/` (or `--out`):
  {name}.h5, {name}.json   the dataset (see `ilad_bench.demos.dataset`), written last
  parts/attempt-NNNNN.h5/.json   one finished demo per file (what a resumed run keeps)
  attempts.jsonl           one line per finished attempt: ok or failed, why, cost, timings
The name is `{category}-{split}-{planner label}-{num}`, e.g. `bottle-train-cem-100`,
`bottle-train-cem-nograsp-100`, `bottle-train-cem-d0.1-100`, `bottle-train-rrt-100`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from ilad_bench import paths
from ilad_bench.demos.cem import EXECUTE, LAMBDA, CEMConfig, CEMPlanner, grasp_cost, palm_cost
from ilad_bench.demos.defaults import CLOSE_STEPS, PAPER_DELTA
from ilad_bench.demos.rrt import RRTConfig, rrt_plan, track_action
from ilad_bench.demos.sim import CONTROL_MODE
from ilad_bench.demos.synthesis import SynthesisConfig
from ilad_bench.demos.validate import ValidationConfig
from ilad_bench.errors import IladBenchError, unknown_choice
from ilad_bench.io import file_lock, hash_json, without_new_defaults
from ilad_bench.numerics import kernel_key

PLANNERS = ("cem", "rrt")
#: DemoSpec fields of the closing phase (in the dataset key only when it is on).
CLOSING_KEYS = ("close_steps", "hold_steps", "squeeze")
#: Version of the dataset key (`DemoSpec.config`): bumped when the same spec makes other content.
DEMO_KEY_VERSION = 3
#: Where the CEM candidates are simulated (the executing env is always physx_cpu).
BACKENDS = ("physx_cpu", "physx_cuda")
#: Rollout simulators of the physx_cpu backend: lean (`sim.CPURolloutSim`) or ManiSkill's full
#: control step (`sim.StepActionRolloutSim`, the reference; for timing).
CPU_ROLLOUTS = ("lean", "step-action")
#: The hand offsets of the target-grasp test's trials after the first (`DemoSpec.grasp_trials`):
#: the palm moved 5 mm in a random direction and each base rotation joint by +-0.07 rad, about
#: the closing's error at the grasp (docs/demos.md, "Demo end: closed grasp").
CHECK_OFFSET_M = 0.005
CHECK_OFFSET_RAD = 0.07


@dataclasses.dataclass
class DemoProfile:
    """Settings of one demo-generation profile."""

    cem: CEMConfig
    rrt: RRTConfig
    synthesis: SynthesisConfig
    validation: ValidationConfig
    train_objects: int
    """Use the first N objects of the split (0 = all)."""
    attempts_per_demo: float = 3.0
    """Give up after ceil(num * this) + 2 attempts."""


PROFILES: dict[str, DemoProfile] = {
    "smoke": DemoProfile(
        CEMConfig(samples=24, elites=4, horizon=3, iterations=2, max_steps=60),
        RRTConfig(max_nodes=3000),
        SynthesisConfig(batch=32, steps=150),
        ValidationConfig(batch=12),
        train_objects=2,
    ),
    "quick": DemoProfile(
        CEMConfig(samples=64, elites=8, horizon=5, iterations=2),
        RRTConfig(),
        SynthesisConfig(batch=48),
        ValidationConfig(),
        train_objects=10,
    ),
    "paper": DemoProfile(CEMConfig(), RRTConfig(), SynthesisConfig(batch=64), ValidationConfig(), train_objects=0),
}


def get_profile(name: str) -> DemoProfile:
    """A demo profile by name."""
    if name not in PROFILES:
        raise unknown_choice("demo profile", name, list(PROFILES))
    return PROFILES[name]


@dataclasses.dataclass(frozen=True)
class DemoSpec:
    """What dataset to make."""

    category: str
    num: int
    planner: str = "cem"
    grasp_pose: bool = True
    delta: float = PAPER_DELTA
    profile: str = "quick"
    split: str = "train"
    seed: int = 0
    objects: tuple[str, ...] = ()
    """Object ids to make demos on (empty: the first `train_objects` of the split, per the profile).
    The harness passes its job's training objects, so the demos cover what the policy trains on."""
    backend: str = "physx_cpu"
    """Where CEM candidates are simulated: physx_cpu (one after another) or physx_cuda (batched)."""
    execute: str = "best"
    """What CEM-MPC executes: "best" (lowest-cost sample) or "mean" (refit elite mean); see `cem`."""
    close_steps: int = CLOSE_STEPS
    """Steps of the closing phase after the reach: base toward the target grasp's base joints
    (bounded steps), fingers toward its finger joints plus `squeeze` (without grasp poses: base
    held, fingers toward the scripted `CLOSED_FINGERS`). 0 with `hold_steps` 0: the demos end at
    delta, as before."""
    hold_steps: int = 5
    """Steps after the closing phase holding the grasp: base still, fingers pressing."""
    squeeze: float = 0.3
    """How far (rad) past the target grasp's flexion the finger targets of the closing phase lie
    (abduction and thumb rotation not); the v2 lead limit bounds the pressing."""
    lam: float = LAMBDA
    """Weight lambda of the object-motion term of the CEM objective (the paper: 10)."""
    reach_open: float = 0.0
    """Plan the reach toward the target grasp with its flexion joints this much (rad) more open
    (within the joint limits): a pre-grasp whose fingers do not sweep into the object; the
    closing phase then closes them onto the grasp (0: the paper's target, the grasp itself)."""
    base_weight: float = 0.0
    """Weight of an extra cost term on the base keypoints (palm pose) in the reach (0: the paper's
    objective); delta then bounds the sum of both terms. See `cem.grasp_cost`."""
    grasp_trials: int = 0
    """Test the target grasp in the task before planning toward it (0: no test, the paper): the
    object's feasible grasps in random order, each tried `grasp_trials` times (the hand set at
    the grasp in the reset state, then offset by `CHECK_OFFSET_M` / `CHECK_OFFSET_RAD`), the
    oracle's lift-and-carry from there; the first grasp that succeeds every time is the target,
    else the one that succeeded most often (`DemoWorker._checked_grasp`)."""

    def __post_init__(self) -> None:
        if self.planner not in PLANNERS:
            raise unknown_choice("planner", self.planner, PLANNERS)
        if self.backend not in BACKENDS:
            raise unknown_choice("backend", self.backend, BACKENDS)
        if self.execute not in EXECUTE:
            raise unknown_choice("CEM execute mode", self.execute, EXECUTE)
        if self.planner == "rrt" and not self.grasp_pose:
            raise IladBenchError("--planner rrt plans toward the target grasp; it cannot be combined with --no-grasp-pose")
        if self.num < 1:
            raise IladBenchError(f"--num must be at least 1 (got {self.num})")
        if not self.delta > 0:
            raise IladBenchError(f"--delta must be positive (got {self.delta})")
        for key in ("close_steps", "hold_steps"):
            if int(getattr(self, key)) < 0:
                raise IladBenchError(f"--{key.replace('_', '-')} must be 0 or more (got {getattr(self, key)})")
        if not self.base_weight >= 0:
            raise IladBenchError(f"--base-weight must be 0 or more (got {self.base_weight})")
        if not self.lam >= 0:
            raise IladBenchError(f"--lam must be 0 or more (got {self.lam})")
        if not 0 <= self.reach_open <= 2.0:
            raise IladBenchError(f"--reach-open must lie in [0, 2] rad (got {self.reach_open})")
        if self.reach_open and not self.grasp_pose:
            raise IladBenchError("--reach-open opens the target grasp's fingers; it cannot be combined with --no-grasp-pose")
        if self.base_weight and not (self.grasp_pose and self.planner == "cem"):
            raise IladBenchError("--base-weight weights the CEM grasp objective; use it with --planner cem and grasp poses")
        if self.grasp_trials < 0 or (self.grasp_trials and not self.grasp_pose):
            raise IladBenchError(f"--grasp-trials must be 0 or more and needs grasp poses (got {self.grasp_trials}"
                                 f"{', --no-grasp-pose' if not self.grasp_pose else ''})")
        if not 0 <= self.squeeze <= 1.0:
            raise IladBenchError(f"--squeeze must lie in [0, 1] rad (got {self.squeeze})")
        get_profile(self.profile)

    @property
    def closes(self) -> bool:
        """Whether the demos end with a closing (or holding) phase after the reach."""
        return self.close_steps > 0 or self.hold_steps > 0

    def closing(self) -> dict[str, Any]:
        """The closing settings (recorded in the dataset's metadata)."""
        return {k: getattr(self, k) for k in CLOSING_KEYS}

    @property
    def label(self) -> str:
        """Planner label of the name: cem, cem-nograsp, cem-d0.1, rrt, ..."""
        s = self.planner + ("" if self.grasp_pose else "-nograsp")
        s += "" if self.execute == "best" or self.planner != "cem" else f"-{self.execute}"
        s += "" if not self.base_weight else f"-bw{self.base_weight:g}"
        s += "" if math.isclose(self.lam, LAMBDA) else f"-lam{self.lam:g}"
        s += "" if not self.reach_open else f"-open{self.reach_open:g}"
        s += "" if not self.grasp_trials else f"-gt{self.grasp_trials}"
        return s + ("" if math.isclose(self.delta, PAPER_DELTA) else f"-d{self.delta:g}")

    @property
    def name(self) -> str:
        """`{category}-{split}-{label}-{num}`."""
        return f"{self.category}-{self.split}-{self.label}-{self.num}"

    def config(self) -> dict[str, Any]:
        """Everything that determines the demos (hashed into the folder name)."""
        from ilad_bench.tasks.agents.floating_allegro import INTERFACE_VERSION, interface_key
        from ilad_bench.tasks.objects import OBJECT_FRICTION, PhysicsSettings

        # The task's physics is part of the key: demos simulated under other contact settings or
        # friction do not replay in today's task (v2: object friction 1.5/1.0 came in).
        physics = {"settings": PhysicsSettings().settle_key(), "object_friction": list(OBJECT_FRICTION)}
        # The hand's control interface too (v1: all deltas; v2: absolute finger targets): actions
        # recorded under one mean something else under the other. v1 keys stay as they were.
        if INTERFACE_VERSION[CONTROL_MODE] != 1:
            physics["interface"] = interface_key(CONTROL_MODE)
        spec = without_new_defaults(dataclasses.asdict(self), {"backend": "physx_cpu", "execute": "best", "base_weight": 0.0, "reach_open": 0.0, "lam": LAMBDA,
                                                                 "grasp_trials": 0})
        if not self.closes:  # no closing phase: the key of the datasets made before it existed
            for key in CLOSING_KEYS:
                del spec[key]
        profile = without_new_defaults(dataclasses.asdict(get_profile(self.profile)), {"cem": {"execute": "best"}})
        from ilad_bench.demos.library import LIBRARY_VERSION

        # v3: attempts are pure functions of their index (fresh scenes and seeds per attempt) and
        # a dataset is the first `num` successes by index (`chosen_attempts`): the same content
        # for any number of workers or interruptions. v2 datasets depended on both.
        # Torch's CPU kernels, where they are not the pinned AVX2 ones: other kernels plan other
        # demos from the same settings (docs/demos.md), so their datasets are kept apart.
        out = {"spec": spec, "profile": profile, "object_ids": self.object_ids(), "physics": physics,
               "grasp_library": LIBRARY_VERSION, "v": DEMO_KEY_VERSION, **kernel_key()}
        if self.grasp_trials:  # the grasp test's judge: another oracle chooses other grasps
            from ilad_bench.demos.lift import LIFT_STEPS
            from ilad_bench.tasks.oracle import OracleConfig

            # the judge runs from start="close", which plans no grasp: the top grasps' settings
            # (added after these keys existed) do not reach it and stay out of the key
            judge = without_new_defaults(dataclasses.asdict(OracleConfig()), {"top_close_steps": OracleConfig.top_close_steps})
            out["grasp_test"] = {"oracle": judge, "steps": LIFT_STEPS,
                                 "offset": [CHECK_OFFSET_M, CHECK_OFFSET_RAD]}
        return out

    def object_ids(self) -> list[str]:
        """The objects demos are made on."""
        from ilad_bench.assets import object_ids

        ids = object_ids(self.category, self.split)
        if self.objects:
            unknown = sorted(set(self.objects) - set(ids))
            if unknown:
                raise IladBenchError(f"demo objects {unknown} are not {self.category} {self.split} objects; "
                                     f"choose from `ilad-bench assets list --category {self.category}`")
            return list(self.objects)
        n = get_profile(self.profile).train_objects
        return ids[:n] if n else ids


def closing_targets(target_q: np.ndarray, squeeze: float) -> tuple[np.ndarray | None, np.ndarray]:
    """Base (6,) and finger (16,) joint targets of the closing phase: the target grasp's base
    joints and its finger joints with `squeeze` rad more flexion (within the joint limits; a
    negative `squeeze` opens them: the pre-grasp of `DemoSpec.reach_open`); for
    no target grasp (NaN, the "w/o grasp poses" ablation) no base target (held) and the
    scripted grasp's `CLOSED_FINGERS`, which lie past the contact too."""
    from ilad_bench.demos.validate import _flex_mask  # the joints the grasp validation squeezes too
    from ilad_bench.tasks.agents import floating_allegro as fa
    from ilad_bench.tasks.scripted import CLOSED_FINGERS

    if not np.isfinite(target_q).all():
        return None, np.array([CLOSED_FINGERS.get(n, 0.0) for n in fa.FINGER_JOINT_NAMES], dtype=np.float32)
    lim = fa.joint_limits()[6:]
    fingers = np.clip(target_q[6:] + squeeze * _flex_mask(), lim[:, 0], lim[:, 1])
    return target_q[:6].astype(np.float32), fingers.astype(np.float32)


def pregrasp_keypoints(hand: Any, target_q: np.ndarray, root: torch.Tensor, opening: float) -> torch.Tensor:
    """(17, 3) world keypoints of the hand model `hand` at the joints `target_q` (22, relative to
    the agent root at world position `root`) with the flexion joints `opening` rad more open
    (`closing_targets` with -opening): the reach target of `DemoSpec.reach_open`."""
    q = torch.as_tensor(target_q, dtype=torch.float32).clone()
    q[6:] = torch.as_tensor(closing_targets(np.asarray(target_q), -opening)[1])
    with torch.no_grad():
        return hand.keypoints(hand.joint_transforms(q[None], root))[0]


def nearest_base_target(target: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
    """The base joints (6,) of the hand pose `target` nearest the base joints `current`: of the
    two Euler triples of its rotation, each angle moved by 2 pi where that stays within the joint
    limits, the one with the least joint motion. The planner's cost sees keypoints only, so a
    reach can end near the target rotation on the other triple, from where joint steps toward
    the given one would swing the hand round through the object."""
    from ilad_bench.demos.sim import _euler_alternative

    best, best_d = target, math.inf
    for cand in (target.clone(), _euler_alternative(target)):
        moved = current[3:6] + torch.remainder(cand[3:6] - current[3:6] + torch.pi, 2 * torch.pi) - torch.pi
        cand[3:6] = torch.where(moved.abs() <= torch.pi, moved, cand[3:6])
        d = float((cand[3:6] - current[3:6]).abs().sum())
        if d < best_d:
            best, best_d = cand, d
    return best


def attempt_seed(spec: DemoSpec, index: int) -> int:
    """The reset (and planner) seed of attempt `index`: everything the attempt draws comes from it."""
    return int(spec.seed) * 1_000_003 + int(index)


def dataset_dir(spec: DemoSpec, out: str | Path | None = None) -> Path:
    """The folder of a spec's dataset."""
    base = Path(out) if out is not None else paths.demos_dir()
    return base / f"{spec.name}-{hash_json(spec.config())[:8]}"


class _Recording:
    """The demo being recorded: per executed step the action, observation, sim state, reward,
    flags, contact, and the object's displacement from where it lay at the start."""

    def __init__(self, env: Any, obs: dict[str, torch.Tensor], p1: torch.Tensor):
        self.env, self.u, self.p1 = env, env.unwrapped, p1
        self.states = [self.u.get_state_dict()]
        self.observations = [{k: v[0].cpu().numpy() for k, v in obs.items()}]
        self.actions: list[np.ndarray] = []
        self.rewards: list[float] = []
        self.terms: list[bool] = []
        self.truncs: list[bool] = []
        self.succ: list[bool] = []
        self.fail: list[bool] = []
        self.touch: list[bool] = []
        self.obj_moves: list[float] = []

    def execute(self, a: np.ndarray) -> bool:
        """Step the env with action `a`, record the step; returns whether the episode ended."""
        o, r, te, tr, info = self.env.step(torch.as_tensor(a)[None])
        self.actions.append(a.astype(np.float32))
        self.observations.append({k: v[0].cpu().numpy() for k, v in o.items()})
        self.states.append(self.u.get_state_dict())
        self.rewards.append(float(r[0]))
        self.terms.append(bool(te[0]))
        self.truncs.append(bool(tr[0]))
        self.succ.append(bool(info["success"][0]))
        self.fail.append(bool(info["fail"][0]))
        self.touch.append(bool(info["touching"][0]))
        self.obj_moves.append(self.displacement())
        return bool(te[0]) or bool(tr[0])

    def displacement(self) -> float:
        """How far (m) the object is from where it lay at the start."""
        return float((self.u.object_position()[0].cpu().float() - self.p1).norm())

    def arrays(self, target_q: np.ndarray) -> dict[str, Any]:
        """The episode's arrays in the dataset's layout (`dataset.write_part`)."""
        from ilad_bench.demos.dataset import stack_states

        return {
            "obs": {k: np.stack([o[k] for o in self.observations]) for k in self.observations[0]},
            "actions": np.stack(self.actions),
            "rewards": np.asarray(self.rewards, dtype=np.float32),
            "terminated": np.asarray(self.terms),
            "truncated": np.asarray(self.truncs),
            "success": np.asarray(self.succ),
            "fail": np.asarray(self.fail),
            "touching": np.asarray(self.touch),
            "env_states": stack_states(self.states),
            "target_qpos": target_q,
        }


class DemoWorker:
    """Makes demo attempts: the executing env, the planning env and the grasp library."""

    def __init__(self, spec: DemoSpec, rollout: str = "lean") -> None:
        from ilad_bench.demos import sim as rollout_sims
        from ilad_bench.demos.hand_model import hand_model

        torch.set_num_threads(1)
        if rollout not in CPU_ROLLOUTS:
            raise unknown_choice("rollout", rollout, CPU_ROLLOUTS)
        if spec.backend == "physx_cuda":
            rollout_sims.require_physx_gpu()  # before the first CPU scene of the process
        self.spec = spec
        self.profile = get_profile(spec.profile)
        self.cem_cfg = dataclasses.replace(self.profile.cem, delta=spec.delta, execute=spec.execute, lam=spec.lam)
        self.ids = spec.object_ids()
        self.rollout = rollout
        self.plan_env = None
        self._build_envs()
        self.hand = hand_model()
        from mani_skill.utils import gym_utils

        self.max_episode_steps = int(gym_utils.find_max_episode_steps_value(self.env))
        self._grasps: dict[str, Any] = {}
        self._fresh = True

    def _build_envs(self) -> None:
        """Make the executing env, the planning env and the candidate simulator."""
        from ilad_bench.demos import sim as rollout_sims

        spec = self.spec
        self.env = rollout_sims.make_task_env(spec.category, self.ids, spec.split)
        # the env the target grasps are tested in (`_checked_grasp`), apart from the executing one
        self.check_env = rollout_sims.make_task_env(spec.category, self.ids, spec.split) if spec.grasp_trials else None
        if spec.backend == "physx_cuda":
            self.sim = rollout_sims.GPURolloutSim(self.env, self.cem_cfg.samples)
        else:
            self.plan_env = rollout_sims.make_task_env(spec.category, self.ids, spec.split, obs_mode="none", reward_mode="none")
            sim_cls = rollout_sims.CPURolloutSim if self.rollout == "lean" else rollout_sims.StepActionRolloutSim
            self.sim = sim_cls(self.plan_env)

    def _start_attempt(self, seed: int) -> None:
        """Make the attempt a function of its seed alone, whatever ran in this process before
        (other attempts, grasp synthesis): fresh physics scenes (a PhysX scene keeps contact
        caches across resets, so the same actions after other episodes give other states; this
        is what made 1 and 2 workers, or a resume, give different datasets) and seeded global
        RNGs. Rebuilding the two envs costs about 3 s, against 30-150 s of planning."""
        if not self._fresh:
            self.close()
            self._build_envs()
        self._fresh = False
        torch.manual_seed(seed)
        np.random.seed(seed % 2**32)

    def env_info(self) -> dict[str, Any]:
        """ManiSkill's `env_info` of the recorded task."""
        from ilad_bench.demos.dataset import recorded_env_id
        from ilad_bench.demos.sim import task_env_kwargs

        return {
            "env_id": recorded_env_id(self.env.unwrapped.spec.id),
            "env_kwargs": task_env_kwargs(self.ids, self.spec.split),
            "max_episode_steps": self.max_episode_steps,
        }

    def grasps_for(self, asset, rest_index: int):
        """Valid grasps of an object in one resting pose (synthesized and validated on first use)."""
        from ilad_bench.demos.library import object_grasps

        key = f"{asset.object_id}/{rest_index}"
        if key not in self._grasps:
            self._grasps[key] = object_grasps(asset, self.profile.synthesis, self.profile.validation, rest_index=rest_index)
        return self._grasps[key]

    def attempt(self, index: int, parts_dir: Path) -> dict[str, Any]:
        """Run attempt `index` (its reset seed is derived from it); write its part if it
        reaches delta. Returns the log record (`status` "ok" or "failed" with a `reason`);
        an error inside the attempt is logged as a failure, not raised."""
        c0, t0 = time.process_time(), time.perf_counter()
        try:
            rec = self._attempt(index, parts_dir)
        except (IladBenchError, RuntimeError, ValueError) as e:
            rec = {"attempt": index, "status": "failed", "reason": f"{type(e).__name__}: {e}", "seconds": time.perf_counter() - t0}
        rec["cpu_seconds"] = time.process_time() - c0
        return rec

    def _attempt(self, index: int, parts_dir: Path) -> dict[str, Any]:
        """One attempt, in the order its randomness is drawn: reset with the attempt's seed,
        choose the target grasp (`_target`), plan toward it until the cost is below delta
        (`_reach`: CEM-MPC or RRT), close the grip on it and hold (`_close`), write the part."""
        from ilad_bench.demos.dataset import write_part

        t0 = time.perf_counter()
        self.sim.seconds = 0.0
        seed = attempt_seed(self.spec, index)
        self._start_attempt(seed)
        rng = np.random.default_rng(seed)
        obs, _ = self.env.reset(seed=seed)
        u = self.env.unwrapped
        asset = u.assets[int(u.asset_idx[0])]
        rec: dict[str, Any] = {"attempt": index, "seed": seed, "object_id": asset.object_id}
        self.grasp_checks: list[tuple[int, int]] = []
        t_grasp = time.perf_counter()
        target = self._target(asset, seed, rng, obs)
        if isinstance(target, str):
            return dict(rec, status="failed", reason=target, seconds=time.perf_counter() - t0)
        target_q, grasp_index, cost, obs, p1 = target
        t_grasp = time.perf_counter() - t_grasp

        ep = _Recording(self.env, obs, p1)
        c, done, reason = self._reach(ep, cost, target_q, rng, asset)
        if reason is not None:
            return dict(rec, status="failed", reason=reason, seconds=time.perf_counter() - t0)
        reach_steps = len(ep.actions)
        if c < self.spec.delta and ep.actions and not done:
            self._close(ep, target_q)
        end_cost = self._cost_now(cost)
        disp = ep.displacement()
        max_disp = float(max([disp] + ep.obj_moves))
        rec.update(cost=c, steps=len(ep.actions), reach_steps=reach_steps, end_cost=end_cost, object_displacement=disp,
                   max_object_displacement=max_disp, seconds=time.perf_counter() - t0, plan_seconds=self.sim.seconds,
                   grasp_seconds=t_grasp, grasp_index=grasp_index)
        if self.spec.grasp_trials:  # the target-grasp test: (grasp, successes) in the order tried
            rec["grasp_checks"] = [list(c) for c in self.grasp_checks]
        if c >= self.spec.delta:
            return dict(rec, status="failed", reason=f"cost {c:.4f} still above delta {self.spec.delta} after {len(ep.actions)} steps")
        if not ep.actions:
            return dict(rec, status="failed", reason=f"cost {c:.4f} already below delta at the reset: nothing to demonstrate")
        episode = {
            "episode_seed": seed,
            "reset_kwargs": {"seed": seed, "options": {}},
            "control_mode": CONTROL_MODE,
            "elapsed_steps": len(ep.actions),
            "success": ep.succ[-1],
            "fail": ep.fail[-1],
            "object_id": asset.object_id,
            "grasp_index": grasp_index,
            **({"grasp_wins": dict(self.grasp_checks)[grasp_index]} if self.spec.grasp_trials else {}),
            "target_qpos": target_q.tolist(),
            "final_cost": c,
            "reach_steps": reach_steps,
            "end_cost": end_cost,
            "touching_at_end": ep.touch[-1],
            "object_displacement": disp,
            "max_object_displacement": max_disp,
            "reached": True,
            "attempt": index,
        }
        write_part(parts_dir / f"attempt-{index:05d}.h5", episode, ep.arrays(target_q), self.env_info())
        rec["seconds"] = time.perf_counter() - t0
        return dict(rec, status="ok")

    def _target(self, asset, seed: int, rng: np.random.Generator,
                obs: dict) -> tuple[np.ndarray, int, Callable, dict, torch.Tensor] | str:
        """(target joints (NaN without grasp poses), grasp index (-1 without), the planning cost,
        the observation to start from, the object's start position), or the reason the attempt
        fails. With grasp poses: a
        feasible grasp of the object's resting pose drawn with `rng` and the keypoint cost of
        Sec. 4.1; without: the palm-to-object cost (Tab. 3 ablation). Synthesizing grasps in
        this process restarts the attempt (fresh scenes, the seed again)."""
        from ilad_bench.demos.sim import place_grasps, rest_index_of

        env, u = self.env, self.env.unwrapped
        p1 = u.object_position()[0].cpu().float()
        if not self.spec.grasp_pose:
            return np.full(22, np.nan, dtype=np.float32), -1, palm_cost(p1, self.cem_cfg.lam), obs, p1
        rest = rest_index_of(env, asset)
        if f"{asset.object_id}/{rest}" not in self._grasps:
            # Synthesis and validation (first use of this object's pose in this process)
            # build their own scenes and draw from the global RNGs: start this attempt over
            # from fresh scenes and seeds, as a process that found the grasps cached would.
            self.grasps_for(asset, rest)
            self._start_attempt(seed)
            env, u = self.env, self.env.unwrapped
            obs, _ = env.reset(seed=seed)
            p1 = u.object_position()[0].cpu().float()
        g = self.grasps_for(asset, rest).grasps
        if len(g) == 0:
            return f"no valid grasp for {asset.object_id}"
        q22, kp, ok = place_grasps(self.hand, env, g.wrist_pos, g.wrist_rot, g.qpos)
        feasible = np.flatnonzero(ok.numpy())
        if len(feasible) == 0:
            return f"unreachable: none of the {len(g)} grasps of {asset.object_id} clears the table in this pose"
        if self.spec.grasp_trials:
            grasp_index, self.grasp_checks = self._checked_grasp(q22, feasible, seed, rng)
        else:
            grasp_index = int(rng.choice(feasible))
        target_q = q22[grasp_index].numpy().astype(np.float32)
        if self.spec.reach_open:
            root = u.agent.robot.pose.raw_pose[0, :3].cpu().float()
            target_kp = pregrasp_keypoints(self.hand, target_q, root, self.spec.reach_open)
        else:
            target_kp = kp[grasp_index]
        return target_q, grasp_index, grasp_cost(target_kp, p1, self.cem_cfg.lam, self.spec.base_weight), obs, p1

    def _checked_grasp(self, q22: torch.Tensor, feasible: np.ndarray, seed: int,
                       rng: np.random.Generator) -> tuple[int, list[tuple[int, int]]]:
        """The target grasp by a test in the task (`DemoSpec.grasp_trials`): in the check env,
        reset like the executing env, the hand is set at a feasible grasp (`lift.hand_at`;
        trial 0 exactly, the others offset by `CHECK_OFFSET_M` in a random direction and
        +-`CHECK_OFFSET_RAD` on each base rotation joint, the closing's typical error), the
        fingers commanded `squeeze` past it, and the oracle lifts and carries for `LIFT_STEPS`.
        Grasps are tried in an order drawn from `rng`; the first that succeeds in every trial is
        returned, else the one with the most successes (the earlier on a tie). Also returns the
        tested grasps in order with their successes (a grasp's trials stop at its first failure)."""
        from ilad_bench.demos.lift import LIFT_STEPS, hand_at, oracle_lift
        from ilad_bench.tasks.oracle import RelocateOracle

        env, u = self.check_env, self.check_env.unwrapped
        env.reset(seed=seed)
        reset_state = self.env.unwrapped.get_state_dict()
        policy = RelocateOracle(control_mode=CONTROL_MODE, start="close")
        best, best_wins, checks = -1, -1, []
        for i in rng.permutation(feasible):
            q = q22[int(i)].numpy().astype(np.float32)
            held = torch.as_tensor(closing_targets(q, self.spec.squeeze)[1]).reshape(1, -1)
            wins = 0
            for trial in range(self.spec.grasp_trials):
                qt = q.copy()
                if trial:
                    d = rng.normal(size=3)
                    qt[:3] += CHECK_OFFSET_M * d / np.linalg.norm(d)
                    qt[3:6] += rng.choice([-CHECK_OFFSET_RAD, CHECK_OFFSET_RAD], 3)
                state = hand_at(reset_state, u.agent.robot.name, qt)
                if not oracle_lift(env, policy, state, held, LIFT_STEPS, CONTROL_MODE)[0]:
                    break
                wins += 1
            checks.append((int(i), wins))
            if wins == self.spec.grasp_trials:
                return int(i), checks
            if wins > best_wins:
                best, best_wins = int(i), wins
        return best, checks

    def _cost_now(self, cost: Callable) -> float:
        """The planning cost of the current state (keypoints and object position)."""
        u = self.env.unwrapped
        return float(cost(u.agent.keypoint_positions().cpu().float(), u.object_position().cpu().float())[0])

    def _reach(self, ep: "_Recording", cost: Callable, target_q: np.ndarray, rng: np.random.Generator,
               asset) -> tuple[float, bool, str | None]:
        """Plan toward the target until the cost is below delta, the step budget is spent, or
        (CEM) the cost stops improving for `patience` steps; every step is recorded in `ep`.
        Returns (cost reached, whether the episode ended, the reason the attempt fails or None)."""
        u = self.env.unwrapped
        max_steps = min(self.cem_cfg.max_steps, self.max_episode_steps)
        c = self._cost_now(cost)
        done = False
        if self.spec.planner == "cem":
            planner = CEMPlanner(self.sim, cost, 22, self.cem_cfg, rng)
            best, since = c, 0
            while c >= self.spec.delta and len(ep.actions) < max_steps and since < self.cem_cfg.patience:
                a, _ = planner.act(u.get_state_dict())
                done = ep.execute(a)
                c = self._cost_now(cost)
                best, since = (c, 0) if c < 0.98 * best else (best, since + 1)
                if done:
                    break
            return c, done, None
        t_rrt = time.perf_counter()
        path = self._rrt_path(target_q, rng, asset)
        self.sim.seconds += time.perf_counter() - t_rrt
        if path is None:
            return c, done, "RRT found no collision-free path"
        from ilad_bench.tasks.agents import floating_allegro as fa

        scale = fa.delta_scale()
        cursor = 0
        while c >= self.spec.delta and len(ep.actions) < max_steps:
            qpos = u.agent.robot.get_qpos()[0].cpu().numpy()
            a, cursor = track_action(qpos, path, cursor, scale)
            done = ep.execute(a)
            c = self._cost_now(cost)
            if done:
                break
        return c, done, None

    def _close(self, ep: "_Recording", target_q: np.ndarray) -> None:
        """The demo's end (issue 11 C): the base to the target grasp's wrist, the fingers closed
        past it (`spec.squeeze`) over `close_steps`, then held for `hold_steps`. After an open
        reach (`spec.reach_open`) the first half of the closing steps aligns the base with the
        fingers kept at the opened grasp, the second half closes them on a linear ramp of targets
        (as the oracle's `close_ramp`: a target that jumps slams the fingers into a lying object
        and rolls it), the base at the grasp."""
        base, fingers = closing_targets(target_q, self.spec.squeeze)
        align = self.spec.close_steps // 2 if self.spec.reach_open else 0
        opened = closing_targets(target_q, -self.spec.reach_open)[1] if align else fingers
        for t in range(self.spec.close_steps + self.spec.hold_steps):
            f = fingers
            if align:  # open reach: aligned with the fingers open, then closed on a linear ramp (no slam)
                frac = min(1.0, max(0.0, (t - align + 1) / max(1, self.spec.close_steps - align)))
                f = opened + frac * (fingers - opened)
            if len(ep.actions) >= self.max_episode_steps or self._close_step(ep.execute, base if t < self.spec.close_steps else None, f):
                break

    def _close_step(self, execute: Callable[[np.ndarray], bool], base: np.ndarray | None, fingers: np.ndarray) -> bool:
        """Execute one step of the closing phase: the base toward `base` (None: held where it
        is), the fingers toward `fingers`; returns whether the episode ended."""
        from ilad_bench.tasks.agents import floating_allegro as fa

        q = self.env.unwrapped.agent.robot.get_qpos()[:1].cpu().float()
        goal = q.clone()
        if base is not None:
            goal[0, :6] = nearest_base_target(torch.as_tensor(base), q[0, :6])
        goal[0, 6:] = torch.as_tensor(fingers)
        return execute(fa.joint_targets_to_action(goal, q, CONTROL_MODE)[0].numpy())

    def _rrt_path(self, target_q: np.ndarray, rng: np.random.Generator, asset) -> list[np.ndarray] | None:
        """Plan with RRT in joint space; kinematic collisions against the object and table."""
        from mani_skill.utils.geometry.rotation_conversions import quaternion_to_matrix

        from ilad_bench.demos.energy import object_sdf

        u = self.env.unwrapped
        sdf = object_sdf(asset.visual_mesh)
        pose = u.obj.pose.raw_pose[0].cpu().float()
        r_obj, p_obj = quaternion_to_matrix(pose[3:7]), pose[:3]
        root = u.agent.robot.pose.raw_pose[0, :3].cpu().float()
        start = u.agent.robot.get_qpos()[0].cpu().numpy()
        with torch.no_grad():
            tf = self.hand.joint_transforms(torch.as_tensor(target_q)[None], root)
            pts = (self.hand.surface_points(tf)[0] - p_obj) @ r_obj
            goal_pen = float(torch.relu(-sdf.query(pts)[0]).max())
        tol = max(0.005, goal_pen + 0.002)

        def in_collision(x: np.ndarray) -> bool:
            with torch.no_grad():
                tf = self.hand.joint_transforms(torch.as_tensor(x, dtype=torch.float32)[None], root)
                pw = self.hand.surface_points(tf)[0]
                if float(pw[:, 2].min()) < 0.0:
                    return True
                d, _ = sdf.query((pw - p_obj) @ r_obj)
                return float(d.min()) < -tol

        try:
            return rrt_plan(start, target_q, in_collision, self.profile.rrt, rng)
        except IladBenchError:
            return None

    def close(self) -> None:
        """Close the executing and the planning environments."""
        self.env.close()
        for env in (self.plan_env, self.check_env):
            if env is not None:
                env.close()
        if hasattr(self.sim, "close"):
            self.sim.close()


def read_attempts(log: Path) -> list[dict[str, Any]]:
    """Finished attempts of a (possibly interrupted) run; a torn last line is ignored."""
    out = []
    if log.exists():
        for line in log.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return out


def _append(log: Path, rec: dict[str, Any]) -> None:
    with open(log, "a", encoding="utf-8") as f:
        f.write(json.dumps(rec, sort_keys=True, default=float) + "\n")
        f.flush()
        os.fsync(f.fileno())


# Per-process state of pool workers (one DemoWorker per process, built by the initializer).
_PROCESS_WORKER: dict[str, DemoWorker] = {}


def _init_process(spec: DemoSpec, rollout: str) -> None:
    import os as _os

    _os.environ.setdefault("MS_SKIP_ASSET_DOWNLOAD_PROMPT", "1")
    _PROCESS_WORKER["w"] = DemoWorker(spec, rollout)


def _run_in_process(index: int, parts_dir: str) -> dict[str, Any]:
    return _PROCESS_WORKER["w"].attempt(index, Path(parts_dir))


def _close_process() -> None:
    """Close this process's DemoWorker (made by `_init_process`), if any."""
    worker = _PROCESS_WORKER.pop("w", None)
    if worker is not None:
        worker.close()


def chosen_attempts(records: list[dict[str, Any]], num: int) -> list[int] | None:
    """The attempts a dataset of `num` demos is made of: the first `num` successful attempts by
    index, once every attempt before the last of them has finished (its outcome is known);
    None while that is not yet so. The same set whatever the number of workers, the order in
    which attempts finished, or where a run was interrupted (attempts are pure functions of
    their index: `DemoWorker._start_attempt`)."""
    status = {int(r["attempt"]): r["status"] for r in records}
    ok: list[int] = []
    i = 0
    while len(ok) < num and i in status:
        if status[i] == "ok":
            ok.append(i)
        i += 1
    return ok if len(ok) == num else None


def generate(spec: DemoSpec, out: str | Path | None = None, workers: int = 1, progress: bool = True, max_attempts: int | None = None,
             rollout: str = "lean") -> Path:
    """Make (or finish, or repair) the dataset of `spec`; returns the .h5 path. Resumable:
    finished demos and logged attempts are kept; the run continues with the next attempt. The
    content depends on the spec alone (`chosen_attempts`), not on `workers` or interruptions.
    A merged dataset that does not match its SHA-256 is re-merged from its parts; a damaged
    part is regenerated (the same attempt gives the same demo). `rollout` picks the physx_cpu
    candidate simulator (`CPU_ROLLOUTS`; "step-action" only to time the reference). With
    `workers` > 1 the attempts run in spawn processes (`procs.imap_unordered`); one whose
    process dies (kill -9, out of memory, a crash in the simulator) raises IladBenchError naming
    it once the attempts beside it have finished: it is not logged, so running again redoes it.
    Two processes on one dataset do not both work: the second waits for the first."""
    from ilad_bench.demos.dataset import is_intact

    folder = dataset_dir(spec, out)
    final = folder / f"{spec.name}.h5"
    if is_intact(final):
        return final
    if spec.backend == "physx_cuda":  # a clear error before any folder is made
        from ilad_bench.demos.sim import require_physx_gpu

        require_physx_gpu()
    # One process makes a dataset at a time: a second `demos generate` or job on the same key
    # waits here, then finds it made (or resumes what the first left); without the lock both
    # ran every attempt and appended to one log.
    with file_lock(folder / ".generate.lock"):
        return _generate(spec, folder, final, workers, progress, max_attempts, rollout)


def _generate(spec: DemoSpec, folder: Path, final: Path, workers: int, progress: bool, max_attempts: int | None,
              rollout: str) -> Path:
    """`generate` under the dataset's lock."""
    from ilad_bench.demos.dataset import is_intact, merge_parts, part_readable
    from ilad_bench.io import atomic_write_json

    if is_intact(final):  # made by the process that held the lock before
        return final
    parts = folder / "parts"
    parts.mkdir(parents=True, exist_ok=True)
    atomic_write_json(folder / "config.json", spec.config())
    log = folder / "attempts.jsonl"
    done = read_attempts(log)
    part = lambda i: parts / f"attempt-{i:05d}.h5"  # noqa: E731
    lost = {int(r["attempt"]) for r in done if r["status"] == "ok" and not part_readable(part(int(r["attempt"])))}
    for i in lost:  # logged ok but the part is missing or damaged: redo the attempt
        for p in (part(i), part(i).with_suffix(".json")):
            p.unlink(missing_ok=True)
    done = [r for r in done if int(r["attempt"]) not in lost]
    tried = {int(r["attempt"]) for r in done}
    ok = sorted(int(r["attempt"]) for r in done if r["status"] == "ok")
    limit = max_attempts if max_attempts is not None else math.ceil(spec.num * get_profile(spec.profile).attempts_per_demo) + 2
    todo = [i for i in range(limit) if i not in tried]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=spec.num, initial=min(len(ok), spec.num), desc=spec.name, unit="demo")

    def record(rec: dict[str, Any]) -> None:
        _append(log, rec)
        done.append(rec)
        if rec["status"] == "ok":
            ok.append(rec["attempt"])
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.set_postfix(tries=len(done), reach=f"{len(ok) / max(1, len(done)):.0%}")

    def finished() -> bool:
        return chosen_attempts(done, spec.num) is not None

    died: list[str] = []  # attempts whose worker process died

    def more(i: int, in_flight: int) -> bool:
        # Attempts go in index order (imap_unordered submits `todo` in order, at most `workers`
        # in flight), and only while attempt i can still be chosen: fewer than `num` successes
        # before it, counting the attempts in flight as if they succeeded, plus workers - 1
        # tried ahead by the parallel workers. False once finished() (its chosen attempts all
        # precede i); a death stops submission too (the running attempts finish and are logged).
        return not died and sum(a < i for a in ok) + in_flight < spec.num + max(1, workers) - 1

    if not finished():
        from contextlib import closing
        from functools import partial

        from ilad_bench.procs import WorkerDied, imap_unordered

        attempt = partial(_run_in_process, parts_dir=str(parts))
        results = imap_unordered(attempt, todo, workers, initializer=_init_process, initargs=(spec, rollout), more=more)
        try:
            with closing(results):
                for i, rec in results:
                    if isinstance(rec, WorkerDied):  # not logged: the next run redoes it; no retry here
                        died.append(f"demo attempt {i} of {spec.name}: {rec}")
                    else:
                        record(rec)  # including, once finished or after a death, those still running
        finally:
            if workers <= 1:
                _close_process()
    if bar is not None:
        bar.close()
    if died:  # the attempts that ran beside it finished and were logged
        raise IladBenchError(f"{'; '.join(died)}; the attempt was not logged: running the same command again "
                             "resumes the dataset and redoes it")
    chosen = chosen_attempts(done, spec.num)
    if chosen is None:
        raise IladBenchError(
            f"only {len(ok)} of {spec.num} demos reached delta={spec.delta} in {len(done)} attempts (reasons in {log}); "
            "raise the attempt budget, use a larger profile, or check the grasps with `ilad-bench grasps preview`"
        )
    used = [r for r in done if int(r["attempt"]) <= chosen[-1]]
    meta = {
        "name": spec.name,
        "category": spec.category,
        "split": spec.split,
        "planner": spec.planner,
        "grasp_pose": spec.grasp_pose,
        "delta": spec.delta,
        "profile": spec.profile,
        "num": spec.num,
        "config_hash": hash_json(spec.config()),
        "config": spec.config(),
        "closing": spec.closing() if spec.closes else None,
        "attempts": len(used),
        "reached": sum(r["status"] == "ok" for r in used),
        "chosen_attempts": chosen,
    }
    merge_parts([part(i) for i in chosen], final, meta)
    return final
