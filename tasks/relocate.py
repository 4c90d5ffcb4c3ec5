"""The relocate task of ILAD (paper Sec. 5): an object lies on a table in a random resting pose;
the floating Allegro hand must grasp it and carry it to a random goal in the air.

Registered as `ILADRelocate-v1` (kwargs `category`, `split`, `object_ids`) and one alias per
category, `ILADRelocate{Bottle,Remote,Mug,Can,Camera}-v1`, by `register_envs()` (which
`ilad_bench.tasks.register_tasks()` calls).

Timing. Control at 20 Hz (5 physics substeps of 10 ms), horizon 100 steps = 5 s of simulated
time. The authors run 100 Hz x 200 steps (2 s) with absolute joint targets on Adroit. The default
control mode (interface v2, `agents.floating_allegro.CONTROL_MODE`) gives the fingers absolute
targets over their limits, as the authors and DexPoint do, and moves the base by bounded deltas
(2 cm, 0.1 rad per step at action 1), as DexPoint's palm velocity; interface v1 (all deltas) is
`pd_joint_delta_pos`. At the
base's top speed of 0.4 m/s, the longest motion of the task, hand start to the far side of the
object range (~0.35 m), then the object to the farthest goal (~0.45 m), takes 2 s; closing the
fingers takes ~0.5 s: 5 s leaves the policy more than twice the minimum time while keeping an
iteration of 200 trajectories at 20k steps. Pass `max_episode_steps` to `gym.make` to change it.

Frames. The table top is the plane z = 0 of the world frame, centred at the origin, so table
frame = world frame. The object's position everywhere (observation, reward, success) is its
centre of mass. Goals as in the authors' code: x ~ U(-0.30, 0.10), y ~ U(-0.15, 0.15),
z ~ U(0.15, 0.25). Objects: one of the precomputed drop-settled resting poses
(`ilad_bench.tasks.resting`), centre of mass at x, y ~ U(-0.10, 0.10), yaw ~ U(-pi, pi). The hand
starts palm down with the palm centre at (0, 0, 0.25), fingers open and pointing along +x.

Objects per environment. On `physx_cuda` each parallel scene holds one object (ManiSkill's
`set_scene_idxs` pattern), scene i gets the object `perm[i % n]` of the selected objects, with
`perm` drawn from the reconfiguration seed; use `reconfiguration_freq` to redraw. On `physx_cpu`
(one scene) every selected object is loaded once and parked far from the table (at rest, on the
floor, so PhysX keeps it asleep); each reset draws one object and moves it onto the table: no
scene rebuild per episode (a rebuild costs as much as an episode). `cpu_pool_size` caps how many
objects are loaded (a seeded subset).

Observations (ManiSkill's conventions, so ManiSkill's wrappers and baselines run on the task):
  * "state" (the default): a flat float32 tensor (B, STATE_DIM), layout `STATE_LAYOUT`:
    hand qpos and qvel (22 each), palm pose and object pose (7 each, [p, q wxyz], the object's
    position its centre of mass), goal position, palm->object, palm->goal, object->goal (3 each).
    ManiSkill's own flattening of "state_dict" (below) without `extra.object_pointcloud`.
  * "state_dict": ManiSkill's nested dict {"agent": {qpos, qvel}, "extra": {palm_pose,
    object_pose, goal_pos, palm_to_object, palm_to_goal, object_to_goal, object_pointcloud}},
    `object_pointcloud` (B, N, 3) the object's precomputed surface samples at its current pose
    (privileged: the exact, complete surface). `flatten_state_dict` of it without
    `object_pointcloud` (a (B, N, 3) array ManiSkill cannot flatten) is exactly "state";
    `STATE_OBS_KEYS` maps each `STATE_LAYOUT` part to its key, `state_from_obs` concatenates them.
  * "pointcloud": ManiSkill's point-cloud dict {"agent", "extra", "sensor_param", "sensor_data"
    (empty: ManiSkill turns the camera images into the cloud), "pointcloud": {xyzw, rgb,
    segmentation} (B, P, ...)} of the workspace camera (P its pixels, world frame),
    "agent" and "extra" as in "state_dict", except that `extra.object_pointcloud` (B, N, 3) holds
    the object's points cut out of the camera cloud by segmentation (`camera_cloud`: crop,
    resampling to N points, noise, occlusion; `pointcloud.object_points_from_camera`). The raw
    cloud stays for consumers that segment it themselves (the object's segmentation ids:
    `env.unwrapped.obj.per_scene_id`).
  * "none": an empty dict.
Every entry of "state", "agent" and "extra" is finite: NaN set to 0, entries clamped to
+-`OBS_LIMIT` (`sanitize_obs`). The suite's methods read {"state", "object_pointcloud"} through
`ilad_bench.tasks.vec_env`, which asks the env for "state_dict" (the suite's obs mode "state") or
"pointcloud" and takes `state_from_obs` and `extra.object_pointcloud` (`vec_env.suite_obs`).

Episode end. `evaluate()` gives `success` (object within 0.1 m of the goal, the paper's
criterion) and `fail` (physics blow-up: a non-finite or exploding state). Only `fail` terminates
(success is judged at the end of the episode, as in the paper), so ManiSkill's `success_at_end`
is the headline metric and `success_once` comes with it. A failed environment's observation is
sanitized (finite) and stays so until it is reset; the other environments go on.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import sapien
import torch

from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.geometry.rotation_conversions import quaternion_multiply
from mani_skill.utils.registration import REGISTERED_ENVS, register_env
from mani_skill.utils.structs.actor import Actor
from mani_skill.utils.structs.pose import Pose
from mani_skill.utils.structs.types import GPUMemoryConfig, SceneConfig, SimConfig

from ilad_bench.assets.categories import CATEGORIES
from ilad_bench.errors import IladBenchError, unknown_choice
from ilad_bench.tasks.agents import floating_allegro as fa
from ilad_bench.tasks.objects import TABLE_FRICTION, PhysicsSettings, add_object_shapes
from ilad_bench.tasks.pointcloud import CameraCloudConfig, object_points_from_camera, quat_rotate, transform_points
from ilad_bench.tasks.resting import SettleConfig, resting_poses

#: One registered task per category: ILADRelocateBottle-v1, ..., ILADRelocateCamera-v1.
CATEGORY_ENV_IDS: dict[str, str] = {c: f"ILADRelocate{c.capitalize()}-v1" for c in CATEGORIES}
GENERIC_ENV_ID = "ILADRelocate-v1"
MAX_EPISODE_STEPS = 100
#: The env's obs modes (ManiSkill's conventions, see the module docstring); the first is the default.
SUPPORTED_OBS = ("state", "state_dict", "pointcloud", "none")

#: Goal box in the table frame (authors' code): x, y, z ranges of the object's centre of mass.
GOAL_LOW = (-0.30, -0.15, 0.15)
GOAL_HIGH = (0.10, 0.15, 0.25)
#: Half-width (m) of the square where the object's centre of mass starts.
OBJECT_XY_RANGE = 0.10
#: Success radius (m): final object position within this distance of the goal.
SUCCESS_DISTANCE = 0.10
#: The authors' "lifted" condition: the object's centre at least this far above its resting height
#: while the hand touches it (it gates the reward's goal terms; `evaluate()` reports it as `lifted`).
LIFT_THRESHOLD = 0.015
#: Root pose of the floating hand: with zero base joints the palm centre is at (0, 0, 0.25).
HAND_ROOT_POSITION = (0.035, 0.0, 0.28)
#: Table top half extents (m) and thickness; the floor lies `TABLE_HEIGHT` below the top.
TABLE_HALF_SIZE = (0.6, 0.6)
TABLE_THICKNESS = 0.04
TABLE_HEIGHT = 0.75
#: Blow-up thresholds for `fail`.
MAX_LINEAR_SPEED = 100.0
MAX_ANGULAR_SPEED = 1000.0
MAX_JOINT_SPEED = 1000.0
#: Maximum of the dense reward (for ManiSkill's normalized dense reward):
#: 0.1 + 50 * 0.25 (lift, capped by the goal height) + 2 + 1 / 0.01.
MAX_DENSE_REWARD = 0.1 + 50 * 0.25 + 2.0 + 100.0
#: Layout of the flat state (obs mode "state", and the suite's `obs["state"]`): (name, width),
#: concatenated in this order. It is ManiSkill's flattening order of the nested observation
#: (`mani_skill.utils.common.flatten_state_dict` of {agent, extra}, `extra.object_pointcloud` left out).
STATE_LAYOUT: tuple[tuple[str, int], ...] = (
    ("hand_qpos", fa.NUM_DOF),
    ("hand_qvel", fa.NUM_DOF),
    ("palm_pose", 7),
    ("object_pose", 7),
    ("goal_pos", 3),
    ("palm_to_object", 3),
    ("palm_to_goal", 3),
    ("object_to_goal", 3),
)
STATE_DIM = sum(w for _, w in STATE_LAYOUT)
#: Where each `STATE_LAYOUT` part lies in the nested observation (obs modes "state_dict",
#: "pointcloud"): (group, key), e.g. `obs["agent"]["qpos"]` is "hand_qpos".
STATE_OBS_KEYS: dict[str, tuple[str, str]] = {
    "hand_qpos": ("agent", "qpos"),
    "hand_qvel": ("agent", "qvel"),
    **{name: ("extra", name) for name, _ in STATE_LAYOUT[2:]},
}
#: Largest magnitude of an observation entry (a blown-up state is clamped to it, NaN set to 0).
OBS_LIMIT = 1e3
#: Parking spots of unused objects on CPU: on the floor, far from the table.
_PARK_X0, _PARK_SPACING = 20.0, 1.0


def default_render_backend() -> str:
    """The render backend the task uses when `render_backend` is not given: ManiSkill's default
    "gpu" with CUDA; "cpu" without, which is the device ManiSkill falls back to then, minus its
    'CUDA device was not found' warning (the same renderer, so the same camera observations)."""
    return "gpu" if torch.cuda.is_available() else "cpu"


def state_slices() -> dict[str, slice]:
    """Where each part of `obs["state"]` lies (see `STATE_LAYOUT`)."""
    out, start = {}, 0
    for name, width in STATE_LAYOUT:
        out[name] = slice(start, start + width)
        start += width
    return out


class ILADRelocateEnv(BaseEnv):
    """Relocate an object with a floating Allegro hand (ILAD, CoRL 2022). See the module
    docstring for timing, frames, objects per environment and episode end.

    Args:
        category: object category (bottle, remote, mug, can, camera).
        split: "train" or "test" objects.
        object_ids: optional subset of the split's object ids (also imported objects).
        num_points: points N of `obs["extra"]["object_pointcloud"]` (obs modes "state_dict", "pointcloud").
        camera_cloud: crop/noise/occlusion settings of the "pointcloud" obs mode (a dict of
            `CameraCloudConfig` fields).
        camera_resolution: width = height of the workspace camera (pixels).
        cpu_pool_size: on physx_cpu, load at most this many objects (a seeded subset).
        physics: overrides of `PhysicsSettings` fields (dict), e.g. {"solver_position_iterations": 15}.
        settle_poses: resting poses per object (>= 20).
        object_mass: override every object's mass (kg), inertia scaled alike (a uniform
            density change; the resting poses stay those of the nominal mass): for grasp
            strength checks, e.g. 0.5 kg (issue 3).
        history_independent: on physx_cpu, a seeded reset rebuilds the scene (unless it was
            not stepped since it was built), so that `reset(seed=s)` and the same actions give
            bitwise the same trajectory as in a fresh env, whatever ran before. Off by default:
            a rebuild costs about as much as an episode (docs/tasks.md, "Determinism").
        render_backend (ManiSkill's): defaults to `default_render_backend()` ("cpu" without CUDA).
    """

    SUPPORTED_ROBOTS = [fa.AGENT_UID]
    SUPPORTED_OBS_MODES = SUPPORTED_OBS
    SUPPORTED_REWARD_MODES = ("normalized_dense", "dense", "sparse", "none")
    agent: Any

    def __init__(
        self,
        *args: Any,
        category: str = "bottle",
        split: str = "train",
        object_ids: list[str] | None = None,
        num_points: int = 512,
        camera_cloud: dict | None = None,
        camera_resolution: int = 128,
        cpu_pool_size: int | None = None,
        physics: dict | None = None,
        settle_poses: int = 24,
        object_mass: float | None = None,
        history_independent: bool = False,
        robot_uids: str = fa.AGENT_UID,
        **kwargs: Any,
    ):
        from ilad_bench.assets import CATEGORIES, load_objects

        if category not in CATEGORIES:
            raise unknown_choice("category", category, CATEGORIES)
        if split not in ("train", "test"):
            raise unknown_choice("split", split, ["train", "test"])
        obs_mode = kwargs.get("obs_mode") or "state"
        if obs_mode not in SUPPORTED_OBS:
            raise IladBenchError(f"unsupported obs mode {obs_mode!r} for {GENERIC_ENV_ID}; supported: {', '.join(SUPPORTED_OBS)}")
        if settle_poses < 20:
            raise IladBenchError(f"settle_poses={settle_poses}: the task needs at least 20 resting poses per object")
        self.category, self.split = category, split
        self.physics = PhysicsSettings(**(physics or {}))
        self.num_points = int(num_points)
        self.camera_cloud = CameraCloudConfig(**{"num_points": self.num_points, **(camera_cloud or {})})
        self.camera_resolution = int(camera_resolution)
        self.cpu_pool_size = cpu_pool_size
        self.history_independent = bool(history_independent)
        if object_mass is not None and not float(object_mass) > 0:
            raise IladBenchError(f"object_mass={object_mass}: give a positive mass in kg, or None for the manifest's")
        self.object_mass = None if object_mass is None else float(object_mass)
        self._stepped_since_build = False
        self._pool_assets: np.ndarray | None = None
        self.assets = load_objects(category, split, list(object_ids) if object_ids else None)
        if not self.assets:
            raise IladBenchError(f"no {split} objects for category {category!r}; build them with `ilad-bench assets build`")
        settle_cfg = SettleConfig(num_poses=int(settle_poses))
        self._rest_np = np.stack([resting_poses(a, self.physics, settle_cfg) for a in self.assets])  # (A, R, 8)
        self._points_np = np.stack([a.surface_points(self.num_points, seed=0) for a in self.assets]).astype(np.float32)
        self._com_np = np.stack([np.asarray(a.center_of_mass, dtype=np.float32) for a in self.assets])
        kwargs.setdefault("render_backend", default_render_backend())  # an explicit choice stays
        super().__init__(*args, robot_uids=robot_uids, **kwargs)

    # ------------------------------------------------------------------------------------------
    # configuration
    @property
    def _default_sim_config(self) -> SimConfig:
        # GPU buffers sized for a 22-DoF hand in contact with a multi-hull object in every scene.
        n = max(self.num_envs, 1)
        gpu = GPUMemoryConfig(
            max_rigid_contact_count=max(2**19, 256 * n),
            max_rigid_patch_count=max(2**18, 128 * n),
            found_lost_pairs_capacity=2**26,
            temp_buffer_capacity=2**25,
            heap_capacity=2**27,
        )
        cfg = self.physics.sim_config()
        return SimConfig(
            sim_freq=cfg["sim_freq"], control_freq=cfg["control_freq"], spacing=5.0, gpu_memory_config=gpu,
            scene_config=SceneConfig(**cfg["scene_config"]),
        )

    @property
    def _default_sensor_configs(self) -> list[CameraConfig]:
        pose = sapien_utils.look_at(eye=[0.45, 0.35, 0.5], target=[-0.05, 0.0, 0.08])
        r = self.camera_resolution
        return [CameraConfig("workspace_camera", pose, r, r, 1.1, 0.05, 2.0)]

    @property
    def _default_human_render_camera_configs(self) -> CameraConfig:
        pose = sapien_utils.look_at(eye=[0.55, 0.55, 0.55], target=[-0.05, 0.0, 0.1])
        return CameraConfig("render_camera", pose, 512, 512, 1.0, 0.01, 5.0)

    # ------------------------------------------------------------------------------------------
    # scene
    def _load_agent(self, options: dict) -> None:
        super()._load_agent(options, sapien.Pose(p=list(HAND_ROOT_POSITION)))

    def _load_scene(self, options: dict) -> None:
        table_mat = sapien.physx.PhysxMaterial(TABLE_FRICTION[0], TABLE_FRICTION[1], 0.0)
        b = self.scene.create_actor_builder()
        half = [TABLE_HALF_SIZE[0], TABLE_HALF_SIZE[1], TABLE_THICKNESS / 2]
        b.add_box_collision(half_size=half, material=table_mat)
        b.add_box_visual(half_size=half, material=sapien.render.RenderMaterial(base_color=[0.55, 0.42, 0.3, 1]))
        b.initial_pose = sapien.Pose(p=[0, 0, -TABLE_THICKNESS / 2])
        self.table = b.build_static(name="table")
        f = self.scene.create_actor_builder()
        f.add_plane_collision(sapien.Pose(p=[0, 0, -TABLE_HEIGHT], q=[0.7071068, 0, -0.7071068, 0]), material=table_mat)
        f.initial_pose = sapien.Pose()
        self.floor = f.build_static(name="floor")

        n_assets = len(self.assets)
        rng = np.random.default_rng(int(self._batched_episode_rng[0].randint(2**31)) if self._batched_episode_rng is not None else 0)
        if self.gpu_sim_enabled:
            perm = rng.permutation(n_assets)
            idx = np.array([perm[i % n_assets] for i in range(self.num_envs)])
            actors = []
            for i, a in enumerate(idx):
                builder = self.scene.create_actor_builder()
                add_object_shapes(builder, self.assets[a], mass_kg=self.object_mass)
                builder.set_scene_idxs([i])
                builder.initial_pose = sapien.Pose(p=[0, 0, 1.0])  # placed by _initialize_episode
                actors.append(builder.build(name=f"object-{i}"))
                self.remove_from_state_dict_registry(actors[-1])
            self._object = Actor.merge(actors, name="object")
            self.add_to_state_dict_registry(self._object)
            self._pool: list[Actor] = []
            pool_idx = idx
        else:
            pool = np.arange(n_assets)
            if self._pool_assets is not None:  # a rebuild keeps the objects of the first build
                pool = self._pool_assets
            elif self.cpu_pool_size is not None and self.cpu_pool_size < n_assets:
                pool = np.sort(rng.choice(n_assets, size=int(self.cpu_pool_size), replace=False))
            self._pool = []
            for j, a in enumerate(pool):
                builder = self.scene.create_actor_builder()
                add_object_shapes(builder, self.assets[a], mass_kg=self.object_mass)
                builder.initial_pose = self._park_pose(j, int(a))
                self._pool.append(builder.build(name=f"object-{self.assets[a].object_id}"))
            self._pool_assets = pool
            self._active = 0
            self._object = self._pool[0]
            pool_idx = pool[:1]

        with torch.device(self.device):
            self._rest_all = torch.as_tensor(self._rest_np, dtype=torch.float32)
            self._points_all = torch.as_tensor(self._points_np)
            self._com_all = torch.as_tensor(self._com_np)
            self.asset_idx = torch.tensor(np.array(pool_idx), dtype=torch.long).reshape(-1)  # a copy: _activate writes it
            self.goal_pos = torch.zeros(self.num_envs, 3)
            self.rest_com_height = torch.zeros(self.num_envs)
        goal = self.scene.create_actor_builder()
        goal.add_sphere_visual(radius=0.02, material=sapien.render.RenderMaterial(base_color=[0.1, 0.8, 0.1, 0.6]))
        goal.initial_pose = sapien.Pose(p=[0, 0, 0.2])
        self.goal_site = goal.build_kinematic(name="goal_site")
        self._hidden_objects.append(self.goal_site)
        self._contact_query = None

    def _park_pose(self, slot: int, asset: int) -> sapien.Pose:
        """Where an unused object waits on CPU: resting on the floor, far from the table."""
        row = self._rest_np[asset, 0]
        p = row[:3] + np.array([_PARK_X0 + _PARK_SPACING * slot, 0.0, -TABLE_HEIGHT])
        return sapien.Pose(p=p, q=row[3:7])

    @property
    def obj(self) -> Actor:
        """The object being relocated (batched over environments)."""
        return self._object

    def _after_reconfigure(self, options: dict) -> None:
        links = [l for l in self.agent.robot.get_links() if len(l._bodies[0].get_collision_shapes()) > 0]
        self._hand_collision_links = links
        self._hand_entities = {l._bodies[0].entity for l in links} if not self.gpu_sim_enabled else set()
        self._stepped_since_build = False

    # ------------------------------------------------------------------------------------------
    # episode
    def reset(self, seed: int | list[int] | None = None, options: dict | None = None):
        """ManiSkill's reset. The task's own randomness (object, resting pose, placement, goal)
        comes from a torch generator seeded by `seed` and continued by unseeded resets, so a
        seeded reset followed by any sequence of resets is reproducible. With
        `history_independent` (physx_cpu), a seeded reset of a scene that has been stepped
        rebuilds it: PhysX keeps contact and broad-phase state across teleports that no
        pose/velocity reset clears (docs/tasks.md, "Determinism")."""
        if (seed is not None and self.history_independent and self._stepped_since_build
                and not self.gpu_sim_enabled):
            options = dict(options or {}, reconfigure=True)
        if seed is not None or getattr(self, "_gen", None) is None:
            seeds = [2022] if seed is None else ([seed] if np.isscalar(seed) else list(seed))
            s, s_obs = (int(v) for v in np.random.SeedSequence([int(v) for v in seeds]).generate_state(2))
            self._gen = torch.Generator(device=self.device).manual_seed(s)
            # the camera cloud's resampling, noise and occlusion: its own stream, so that the
            # observation does not depend on the process's global RNG (or on other envs in it)
            self._obs_gen = torch.Generator(device=self.device).manual_seed(s_obs)
        out = super().reset(seed=seed, options=options)
        self._sleep_parked()
        return out

    def _sleep_parked(self) -> None:
        """physx_cpu: put the parked pool objects back to sleep. ManiSkill's reset and state
        restore wake every body, and PhysX then simulates all parked objects until they fall
        asleep again (about 10 control steps after each reset; measured for planners' restores:
        1.6x slower rollouts). They lie at rest on the floor, far from the table."""
        if self.gpu_sim_enabled or not hasattr(self, "_pool"):
            return
        for slot, actor in enumerate(self._pool):
            if slot != self._active:
                for body in actor._bodies:
                    body.put_to_sleep()

    def _rand(self, *shape: int) -> torch.Tensor:
        return torch.rand(shape, generator=self._gen, device=self.device)

    def _randint(self, high: int, *shape: int) -> torch.Tensor:
        return torch.randint(high, shape, generator=self._gen, device=self.device)

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict) -> None:
        with torch.device(self.device):
            b = len(env_idx)
            if not self.gpu_sim_enabled:
                self._activate(int(self._randint(len(self._pool), 1).item()))
            rest = self._rest_all[self.asset_idx[env_idx]]  # (b, R, 8)
            row = rest[torch.arange(b), self._randint(rest.shape[1], b)]
            xy = (self._rand(b, 2) * 2 - 1) * OBJECT_XY_RANGE
            yaw = (self._rand(b) * 2 - 1) * torch.pi
            q_yaw = torch.stack([torch.cos(yaw / 2), torch.zeros(b), torch.zeros(b), torch.sin(yaw / 2)], dim=1)
            q = quaternion_multiply(q_yaw, row[:, 3:7])
            p = quat_rotate(q_yaw, row[:, :3]) + torch.cat([xy, torch.zeros(b, 1)], dim=1)
            self.obj.set_pose(Pose.create_from_pq(p, q))
            self.obj.set_linear_velocity(torch.zeros(b, 3))
            self.obj.set_angular_velocity(torch.zeros(b, 3))
            self.rest_com_height[env_idx] = row[:, 7]

            low, high = torch.tensor(GOAL_LOW), torch.tensor(GOAL_HIGH)
            goal = low + self._rand(b, 3) * (high - low)
            self.goal_pos[env_idx] = goal
            self.goal_site.set_pose(Pose.create_from_pq(goal))

            self.agent.reset(self.initial_hand_qpos().expand(b, -1).clone())

    def initial_hand_qpos(self) -> torch.Tensor:
        """(1, 22) start configuration: base at its root pose, fingers open (joint lower limits
        where zero is outside them)."""
        limits = self.agent.robot.get_qlimits()[0].to(self.device)
        return torch.clamp(torch.zeros(fa.NUM_DOF, device=self.device), limits[:, 0], limits[:, 1])[None]

    def _activate(self, slot: int) -> None:
        """CPU only: park the current object, make pool member `slot` the task object."""
        if slot == self._active:
            return
        old = self._pool[self._active]
        old.set_pose(Pose.create(self._park_pose(self._active, int(self._pool_assets[self._active]))))
        old.set_linear_velocity(torch.zeros(1, 3))
        old.set_angular_velocity(torch.zeros(1, 3))
        self._active = slot
        self._object = self._pool[slot]
        self.asset_idx[:] = int(self._pool_assets[slot])

    # ------------------------------------------------------------------------------------------
    # quantities
    def centre_of_mass(self, raw_pose: torch.Tensor) -> torch.Tensor:
        """(N, 3) world centre of mass of the episode's object at actor poses `raw_pose` (N, 7)
        (N = B, or any N of poses of a single-env object, e.g. a planner's candidates)."""
        return com_position(raw_pose, self._com_all[self.asset_idx].to(raw_pose.device))

    def object_position(self) -> torch.Tensor:
        """(B, 3) world position of the object's centre of mass."""
        return self.centre_of_mass(self.obj.pose.raw_pose)

    def current_object_ids(self) -> list[str]:
        """The object id of each env's current episode (B names; the pool's asset of the reset)."""
        return [self.assets[int(i)].object_id for i in self.asset_idx.reshape(-1).tolist()]

    def object_pose(self) -> torch.Tensor:
        """(B, 7) [centre of mass, quaternion wxyz] of the object."""
        return object_pose_from(self.obj.pose.raw_pose, self._com_all[self.asset_idx])

    def hand_keypoints(self) -> torch.Tensor:
        """(B, K, 3) world positions of the hand keypoints (`floating_allegro.KEYPOINT_LINK_NAMES`)."""
        return self.agent.keypoint_positions()

    def object_pointcloud(self) -> torch.Tensor:
        """(B, N, 3) the object's precomputed surface samples at its current pose (table frame)."""
        return transform_points(self._points_all[self.asset_idx], self.obj.pose.raw_pose)

    def hand_object_contact(self) -> torch.Tensor:
        """(B,) bool: some hand link pushes on the object (nonzero contact impulse)."""
        if self.gpu_sim_enabled:
            if self._contact_query is None:
                pairs = [pair for link in self._hand_collision_links for pair in zip(link._bodies, self.obj._bodies)]
                self._contact_query = self.scene.px.gpu_create_contact_pair_impulse_query(pairs)
            self.scene.px.gpu_query_contact_pair_impulses(self._contact_query)
            imp = self._contact_query.cuda_impulses.torch().reshape(len(self._hand_collision_links), self.num_envs, 3)
            return torch.linalg.norm(imp, dim=-1).amax(0) > 1e-7
        touching = cpu_hand_touches(self.scene.px, self.obj._bodies[0].entity, self._hand_entities)
        return torch.full((1,), touching, dtype=torch.bool, device=self.device)

    def evaluate(self) -> dict[str, torch.Tensor]:
        """success, fail, lifted (the authors' condition), the object-goal distance, hand-object contact, and the poses the
        observation and reward reuse this step (`object_pose`, `palm_pose`, `qpos`, `qvel`); see `evaluate_poses`."""
        robot = self.agent.robot
        return evaluate_poses(self.object_pose(), self.goal_pos, self.rest_com_height, robot.get_qpos(), robot.get_qvel(),
                              self.obj.get_linear_velocity(), self.obj.get_angular_velocity(), self.hand_object_contact(),
                              self.agent.palm_pose)

    def step(self, action: Any):
        """ManiSkill's step, except that only `fail` terminates (success is judged at the end)."""
        self._stepped_since_build = True
        obs, reward, _, truncated, info = super().step(action)
        return obs, reward, info["fail"].clone(), truncated, info

    # ------------------------------------------------------------------------------------------
    # observations
    def state_vector(self, info: dict | None = None) -> torch.Tensor:
        """(B, STATE_DIM) float32 flat state, layout `STATE_LAYOUT` (what obs mode "state"
        returns; reuses the poses of `info` from `evaluate()` when given)."""
        info = info if info is not None and "object_pose" in info else self.evaluate()
        return state_from_info(info, self.goal_pos)

    def _get_obs_agent(self) -> dict[str, torch.Tensor]:
        """{qpos, qvel} (B, 22) of the hand, sanitized (finite, within `OBS_LIMIT`). ManiSkill's
        default would add the controllers' state (the v2 finger filter's last command): it is not
        part of the task's observation."""
        robot = self.agent.robot
        return dict(qpos=sanitize_obs(robot.get_qpos()), qvel=sanitize_obs(robot.get_qvel()))

    def _get_obs_extra(self, info: dict) -> dict[str, torch.Tensor]:
        """The task's quantities (`task_obs_extra`: palm_pose, object_pose, goal_pos, palm_to_object,
        palm_to_goal, object_to_goal); in obs mode "state_dict" also `object_pointcloud` (B, N, 3),
        the object's surface samples at its pose ("pointcloud" adds the camera's object points in
        `get_obs`)."""
        info = info if "object_pose" in info else self.evaluate()
        extra = task_obs_extra(info, self.goal_pos)
        if self._obs_mode == "state_dict":
            extra["object_pointcloud"] = sanitize_obs(self.object_pointcloud())
        return extra

    def get_obs(self, info: dict | None = None, unflattened: bool = False):
        """ManiSkill's observation of the obs mode (module docstring, "Observations"): "state"
        (B, STATE_DIM); "state_dict" {agent, extra}; "pointcloud" ManiSkill's point-cloud dict with
        `extra.object_pointcloud` (B, N, 3) cut out of the camera cloud (`camera_cloud`
        settings); nothing in "none"."""
        obs = super().get_obs(info, unflattened)
        if self._obs_mode == "pointcloud":
            pc = obs["pointcloud"]
            seg_id = self.obj.per_scene_id.to(self.device)
            points, _ = object_points_from_camera(pc["xyzw"], pc["segmentation"], seg_id, self.camera_cloud,
                                                  generator=self._obs_gen)
            obs["extra"]["object_pointcloud"] = sanitize_obs(points)
        return obs

    # ------------------------------------------------------------------------------------------
    # reward (authors' relocate reward, see ilad-facts.md; DexMV/DexPoint share its structure)
    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict) -> torch.Tensor:
        return dense_reward(info, self.goal_pos, self.rest_com_height)

    def compute_normalized_dense_reward(self, obs: Any, action: torch.Tensor, info: dict) -> torch.Tensor:
        return self.compute_dense_reward(obs, action, info) / MAX_DENSE_REWARD

    # ------------------------------------------------------------------------------------------
    # state save / restore (for planners): ManiSkill's sim state plus the task's own variables
    def get_state_dict(self) -> dict:
        state = super().get_state_dict()
        state["task"] = dict(
            goal_pos=self.goal_pos.clone(),
            rest_com_height=self.rest_com_height.clone()[:, None],
            asset_idx=self.asset_idx.clone().float()[:, None],
            elapsed_steps=self._elapsed_steps.clone().float()[:, None],
        )
        return state

    def set_state_dict(self, state: dict, env_idx: torch.Tensor | None = None) -> None:
        state = dict(state)
        task = state.pop("task", None)
        if task is not None:
            idx = slice(None) if env_idx is None else env_idx
            if not self.gpu_sim_enabled:
                want = int(torch.as_tensor(task["asset_idx"]).reshape(-1)[0].item())
                slots = np.nonzero(self._pool_assets == want)[0]
                if len(slots) == 0:
                    raise IladBenchError(f"the state's object (asset {want}) is not loaded in this environment")
                self._activate(int(slots[0]))
            dev = self.device
            self.goal_pos[idx] = torch.as_tensor(task["goal_pos"], device=dev, dtype=torch.float32)
            self.rest_com_height[idx] = torch.as_tensor(task["rest_com_height"], device=dev, dtype=torch.float32).reshape(-1)
            self._elapsed_steps[idx] = torch.as_tensor(task["elapsed_steps"], device=dev).reshape(-1).to(torch.int32)
            if self.gpu_sim_enabled:
                want = torch.as_tensor(task["asset_idx"], device=dev).reshape(-1).long()
                if not torch.equal(want, self.asset_idx[idx]):
                    raise IladBenchError("the state was saved with other objects in these parallel scenes; restore it into an env made with the same objects and seed")
            self.goal_site.set_pose(Pose.create_from_pq(self.goal_pos))
        super().set_state_dict(state, env_idx)
        if "controller" in state:  # ManiSkill restores only the sim: the v2 finger filter's last command too
            self._set_controller_state(state["controller"], env_idx)
        self._sleep_parked()

    def _set_controller_state(self, saved: dict, env_idx: torch.Tensor | None) -> None:
        """Restore the controllers' state (all environments, or the rows `env_idx`)."""
        for uid, c in controller_parts(self.agent.controller).items():
            part = saved.get(uid, {}) if uid is not None else saved
            if not part:
                continue
            now = c.get_state()
            for key, value in part.items():
                v = torch.as_tensor(value, device=self.device, dtype=torch.float32).reshape(-1, now[key].shape[-1])
                if env_idx is None:
                    now[key] = v.expand_as(now[key]).clone()
                else:
                    now[key] = now[key].clone()
                    now[key][env_idx] = v
            c.set_state(now)


# ----------------------------------------------------------------------------------------------
# The task's quantities as pure functions of poses, batched over environments: the env's own
# evaluate / observation / reward and the lean batched step (`tasks.lean`) both compute them here.
def controller_parts(controller: Any) -> dict[str | None, Any]:
    """The per-group controllers of an agent's controller ({uid: controller} of a combined one;
    {None: controller} when it is a single one)."""
    return getattr(controller, "controllers", None) or {None: controller}


def com_position(raw_pose: torch.Tensor, com: torch.Tensor) -> torch.Tensor:
    """(N, 3) world centre of mass of objects at actor poses `raw_pose` (N, 7) whose centre of
    mass lies at `com` (N, 3 or 1, 3) in the object frame."""
    return raw_pose[:, :3] + quat_rotate(raw_pose[:, 3:7], com.expand(len(raw_pose), 3))


def object_pose_from(raw_pose: torch.Tensor, com: torch.Tensor) -> torch.Tensor:
    """(N, 7) [centre of mass, quaternion wxyz] of objects at actor poses `raw_pose` (N, 7) (see
    `com_position`)."""
    return torch.cat([com_position(raw_pose, com), raw_pose[:, 3:7]], dim=1)


def cpu_hand_touches(px: Any, obj_entity: Any, hand_entities: set) -> bool:
    """physx_cpu: whether some hand link pushes on the object (nonzero contact impulse) in the scene `px`."""
    for c in px.get_contacts():
        e0, e1 = c.bodies[0].entity, c.bodies[1].entity
        if (e0 is obj_entity and e1 in hand_entities) or (e1 is obj_entity and e0 in hand_entities):
            if any(np.linalg.norm(pt.impulse) > 1e-7 for pt in c.points):
                return True
    return False


def evaluate_poses(obj_pose: torch.Tensor, goal_pos: torch.Tensor, rest_com_height: torch.Tensor, qpos: torch.Tensor,
                   qvel: torch.Tensor, lin_vel: torch.Tensor, ang_vel: torch.Tensor, touching: torch.Tensor,
                   palm_pose: torch.Tensor) -> dict[str, torch.Tensor]:
    """The task's evaluation from (B, ...) poses: success, fail (non-finite or exploding state),
    lifted (touching and the centre of mass `LIFT_THRESHOLD` above rest), the object-goal distance,
    the goal (`goal_pos`, so an evaluation can record where each trial ended against its goal) and
    the inputs the observation and reward reuse."""
    obj_pos = obj_pose[:, :3]
    dist = torch.linalg.norm(obj_pos - goal_pos, dim=1)
    finite = torch.isfinite(torch.cat([qpos, qvel, obj_pose, lin_vel, ang_vel], dim=1)).all(1)
    exploding = (torch.linalg.norm(lin_vel, dim=1) > MAX_LINEAR_SPEED) | (torch.linalg.norm(ang_vel, dim=1) > MAX_ANGULAR_SPEED)
    exploding |= qvel.abs().amax(1) > MAX_JOINT_SPEED
    fail = ~finite | exploding
    success = (dist < SUCCESS_DISTANCE) & ~fail
    lifted = touching & (obj_pos[:, 2] - rest_com_height > LIFT_THRESHOLD) & ~fail
    return dict(success=success, fail=fail, lifted=lifted, obj_to_goal_dist=torch.nan_to_num(dist, nan=1e3),
                touching=touching, object_pose=obj_pose, goal_pos=goal_pos, palm_pose=palm_pose, qpos=qpos, qvel=qvel)


def sanitize_obs(x: torch.Tensor) -> torch.Tensor:
    """float32 `x` with NaN and infinities set to 0 and entries clamped to +-`OBS_LIMIT` (a failed
    environment's observation stays finite). Elementwise: sanitizing the parts of a state is
    sanitizing their concatenation."""
    return torch.nan_to_num(x.float(), nan=0.0, posinf=0.0, neginf=0.0).clamp(-OBS_LIMIT, OBS_LIMIT)


def state_parts(info: dict[str, torch.Tensor], goal_pos: torch.Tensor) -> dict[str, torch.Tensor]:
    """The parts of the flat state by `STATE_LAYOUT` name, not sanitized, from `evaluate_poses`'
    output: hand_qpos, hand_qvel (B, 22), palm_pose (B, 7) and object_pose (B, 7) [p, q wxyz]
    (the object's position is its centre of mass), goal_pos (B, 3), palm_to_object, palm_to_goal,
    object_to_goal (B, 3) differences of positions."""
    palm, obj = info["palm_pose"], info["object_pose"]
    return dict(hand_qpos=info["qpos"], hand_qvel=info["qvel"], palm_pose=palm, object_pose=obj, goal_pos=goal_pos,
                palm_to_object=obj[:, :3] - palm[:, :3], palm_to_goal=goal_pos - palm[:, :3],
                object_to_goal=goal_pos - obj[:, :3])


def task_obs_extra(info: dict[str, torch.Tensor], goal_pos: torch.Tensor) -> dict[str, torch.Tensor]:
    """The task's part of the observation (`obs["extra"]`, sanitized): the `state_parts` after
    the hand's, in `STATE_LAYOUT` order (palm_pose, object_pose, goal_pos, palm_to_object,
    palm_to_goal, object_to_goal)."""
    parts = state_parts(info, goal_pos)
    return {name: sanitize_obs(parts[name]) for name, _ in STATE_LAYOUT[2:]}


def state_from_info(info: dict[str, torch.Tensor], goal_pos: torch.Tensor) -> torch.Tensor:
    """(B, STATE_DIM) flat state (layout `STATE_LAYOUT`, what obs mode "state" returns) from
    `evaluate_poses`' output (sanitized once: the same numbers as sanitizing each part)."""
    return sanitize_obs(torch.cat(list(state_parts(info, goal_pos).values()), dim=1))


def state_from_obs(obs: dict[str, Any]) -> Any:
    """The flat state (layout `STATE_LAYOUT`) of a nested observation (obs modes "state_dict",
    "pointcloud"), by `STATE_OBS_KEYS`: (B, STATE_DIM) of batched torch tensors, (STATE_DIM,) of
    an unbatched numpy observation (`CPUGymWrapper`'s)."""
    parts = [obs[group][key] for group, key in STATE_OBS_KEYS.values()]
    if isinstance(parts[0], torch.Tensor):
        return torch.cat(parts, dim=-1)
    return np.concatenate(parts, axis=-1)


def dense_reward(info: dict[str, torch.Tensor], goal_pos: torch.Tensor, rest_com_height: torch.Tensor) -> torch.Tensor:
    """(B,) the authors' relocate reward (ilad-facts.md; DexMV/DexPoint share its structure)."""
    palm = info["palm_pose"][:, :3]
    obj = info["object_pose"][:, :3]
    reward = -0.1 * torch.linalg.norm(palm - obj, dim=1)
    touching = info["touching"].float()
    # lift = max(min(obj_z, goal_z) - h/2, 0), h/2 = the object's resting centre-of-mass height
    lift = torch.clamp(torch.minimum(obj[:, 2], goal_pos[:, 2]) - rest_com_height, min=0.0)
    reward = reward + touching * (0.1 + 50.0 * lift)
    lifted = info["lifted"].float()  # touching and lift > LIFT_THRESHOLD
    d = torch.linalg.norm(obj - goal_pos, dim=1)
    reward = reward + lifted * (2.0 - 0.5 * torch.linalg.norm(palm - goal_pos, dim=1) - 1.5 * d)
    reward = reward + lifted * (d < SUCCESS_DISTANCE).float() / (d + 0.01)
    return torch.nan_to_num(reward, nan=0.0) * (~info["fail"]).float()


def register_envs() -> None:
    """Register `ILADRelocate-v1` and the per-category aliases with ManiSkill/gymnasium
    (idempotent)."""
    if GENERIC_ENV_ID not in REGISTERED_ENVS:
        register_env(GENERIC_ENV_ID, max_episode_steps=MAX_EPISODE_STEPS)(ILADRelocateEnv)
    for category, env_id in CATEGORY_ENV_IDS.items():
        if env_id not in REGISTERED_ENVS:
            register_env(env_id, max_episode_steps=MAX_EPISODE_STEPS, category=category)(ILADRelocateEnv)
