"""The relocate tasks (issue 3): registration, observations (ManiSkill's obs modes, issue 14, and
the suite's), reward, physics sanity, errors, state save/restore, vectorized envs, CLI. Objects:
can-001 and bottle-004 (fast to build)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from ilad_bench import assets
from ilad_bench.errors import IladBenchError
from ilad_bench.tasks import RelocateTaskFactory, make_vec_env, register_tasks
from ilad_bench.tasks.relocate import (CATEGORY_ENV_IDS, GENERIC_ENV_ID, GOAL_HIGH, GOAL_LOW, MAX_DENSE_REWARD,
                                       STATE_DIM, STATE_LAYOUT, STATE_OBS_KEYS, state_from_obs, state_slices)
from ilad_bench.tasks.scripted import ScriptedGrasp
from ilad_bench.tasks.vec_env import ENV_OBS_MODES, SuiteObservation, suite_obs

register_tasks()  # the relocate envs and the hand agent, for gym.make

CAN, BOTTLE = "can-001", "bottle-004"
#: The task's quantities in `obs["extra"]`, in `STATE_LAYOUT` order.
EXTRA_KEYS = [name for name, _ in STATE_LAYOUT[2:]]


def _make(category: str = "can", oid: str = CAN, **kw):
    """The bare gym env (ManiSkill's obs modes; "state" by default)."""
    kw.setdefault("obs_mode", "state")
    if kw["obs_mode"] != "pointcloud":
        kw.setdefault("render_backend", "none")
    return gym.make(CATEGORY_ENV_IDS[category], object_ids=[oid], **kw)


def _suite(category: str = "can", oid: str = CAN, mode: str = "state", **kw):
    """The env as the suite runs it: its obs mode `mode` ("state", "pointcloud") asks the env
    for `ENV_OBS_MODES[mode]`, and reset/step return {"state", "object_pointcloud"}."""
    return SuiteObservation(_make(category, oid, obs_mode=ENV_OBS_MODES[mode], **kw))


@pytest.fixture(scope="module")
def can_env():
    env = _suite()
    yield env
    env.close()


def test_registration_is_explicit_and_idempotent() -> None:
    register_tasks()
    register_tasks()
    from mani_skill.utils.registration import REGISTERED_ENVS

    for env_id in (GENERIC_ENV_ID, *CATEGORY_ENV_IDS.values()):
        assert env_id in REGISTERED_ENVS and env_id in gym.registry


def test_state_obs_is_flat_in_state_layout(can_env) -> None:
    """obs_mode="state" (gym.make's default): ManiSkill's flat float tensor (B, STATE_DIM), laid out
    as `STATE_LAYOUT`, equal to the suite's state vector."""
    env = gym.make("ILADRelocateCan-v1", object_ids=[CAN], render_backend="none")  # the default obs mode
    try:
        u = env.unwrapped
        assert u.obs_mode == "state"
        obs, _ = env.reset(seed=0)
        assert isinstance(obs, torch.Tensor) and obs.shape == (1, STATE_DIM) and obs.dtype == torch.float32
        assert env.observation_space.shape == (1, STATE_DIM) and u.single_observation_space.shape == (STATE_DIM,)
        sl = state_slices()
        s = obs[0]
        obj, palm, goal = s[sl["object_pose"]][:3], s[sl["palm_pose"]][:3], s[sl["goal_pos"]]
        assert torch.equal(s[sl["hand_qpos"]], u.agent.robot.get_qpos()[0])
        assert torch.equal(s[sl["hand_qvel"]], u.agent.robot.get_qvel()[0])
        assert torch.allclose(obj, u.object_position()[0], atol=1e-5)
        assert torch.allclose(palm, u.agent.palm_pose[0, :3], atol=1e-6)
        assert torch.allclose(s[sl["palm_to_object"]], obj - palm, atol=1e-5)
        assert torch.allclose(s[sl["palm_to_goal"]], goal - palm, atol=1e-5)
        assert torch.allclose(s[sl["object_to_goal"]], goal - obj, atol=1e-5)
        assert all(lo <= g <= hi for lo, g, hi in zip(GOAL_LOW, goal.tolist(), GOAL_HIGH))
        assert torch.equal(obs, u.state_vector())
        suite, _ = can_env.reset(seed=0)  # the suite's state: the same vector
        assert torch.equal(obs, suite["state"])
        for _ in range(3):
            a = torch.full((1, 22), 0.3)
            obs = env.step(a)[0]
            assert torch.equal(obs, can_env.step(a)[0]["state"])
    finally:
        env.close()


def test_state_dict_obs_is_maniskills_nested_dict_and_flattens_to_state() -> None:
    """obs_mode="state_dict": {agent: {qpos, qvel}, extra: {the task's quantities,
    object_pointcloud}}; ManiSkill's `flatten_state_dict` of it without the cloud, and
    `state_from_obs`, give obs_mode="state"'s tensor bitwise."""
    from mani_skill.utils.common import flatten_state_dict

    flat, nested = _make(), _make(obs_mode="state_dict")
    try:
        u = nested.unwrapped
        s, _ = flat.reset(seed=4)
        d, _ = nested.reset(seed=4)
        for t in range(4):
            assert list(d) == ["agent", "extra"]
            assert list(d["agent"]) == ["qpos", "qvel"]  # no controller state
            assert list(d["extra"]) == [*EXTRA_KEYS, "object_pointcloud"]
            assert d["agent"]["qpos"].shape == d["agent"]["qvel"].shape == (1, 22)
            for name, width in STATE_LAYOUT:
                group, key = STATE_OBS_KEYS[name]
                assert d[group][key].shape == (1, width) and d[group][key].dtype == torch.float32
            pc = d["extra"]["object_pointcloud"]
            assert pc.shape == (1, 512, 3) and pc.dtype == torch.float32
            extra = {k: v for k, v in d["extra"].items() if k != "object_pointcloud"}
            assert torch.equal(flatten_state_dict(dict(agent=d["agent"], extra=extra), use_torch=True), s)
            assert torch.equal(state_from_obs(d), s)
            assert torch.equal(suite_obs(d)["state"], s) and suite_obs(d)["object_pointcloud"] is pc
            a = torch.full((1, 22), -0.2 + 0.1 * t)
            s, d = flat.step(a)[0], nested.step(a)[0]
        assert list(STATE_OBS_KEYS) == [name for name, _ in STATE_LAYOUT]
        # the cloud: the object's surface samples at its pose, around the centre of mass
        obj = u.object_position()[0]
        size = float(np.linalg.norm(u.assets[0].extents))
        pc = d["extra"]["object_pointcloud"][0]
        assert torch.equal(pc, u.object_pointcloud()[0])
        assert (torch.linalg.norm(pc - obj, dim=1) < size).all()
        assert torch.linalg.norm(pc.mean(0) - obj) < 0.25 * size
        assert u.single_observation_space["extra"]["object_pointcloud"].shape == (512, 3)
    finally:
        flat.close()
        nested.close()


def test_maniskill_vector_env_runs_the_state_obs() -> None:
    """ManiSkill's own vector wrapper (its PPO baseline's) takes the flat "state" obs as is."""
    from mani_skill.vector.wrappers.gymnasium import ManiSkillVectorEnv

    env = ManiSkillVectorEnv(_make(), 1, ignore_terminations=True, record_metrics=True)
    try:
        assert env.single_observation_space.shape == (STATE_DIM,)
        obs, _ = env.reset(seed=0)
        assert obs.shape == (1, STATE_DIM)
        obs, rew, term, trunc, info = env.step(torch.zeros(1, 22))
        assert obs.shape == (1, STATE_DIM) and rew.shape == (1,) and "success" in info
    finally:
        env.close()


def test_suite_observation_of_the_state_dict_env(can_env) -> None:
    """The suite's "state" (the methods' input): {"state", "object_pointcloud"} from the env's
    "state_dict"; the gym env and the suite's VecEnv agree."""
    obs, _ = can_env.reset(seed=0)
    u = can_env.unwrapped
    assert u.obs_mode == "state_dict" and set(obs) == {"state", "object_pointcloud"}
    assert obs["state"].shape == (1, STATE_DIM) and obs["state"].dtype == torch.float32
    assert obs["object_pointcloud"].shape == (1, 512, 3)
    assert torch.equal(obs["state"], u.state_vector()) and torch.equal(obs["object_pointcloud"], u.object_pointcloud())
    assert set(can_env.observation_space.keys()) == {"state", "object_pointcloud"}
    vec = make_vec_env("can", 1, object_ids=[CAN])
    try:
        vobs, _ = vec.reset(seed=0)
        assert vec.unwrapped.obs_mode == "state_dict"
        for k in obs:
            assert torch.equal(vobs[k], obs[k])
        for k, v in vec.get_obs().items():
            assert torch.equal(v, obs[k])
    finally:
        vec.close()
    with pytest.raises(IladBenchError, match="obs mode"):
        SuiteObservation(_make())  # the flat state has no object cloud


def test_seeded_reset_is_reproducible(can_env) -> None:
    a, _ = can_env.reset(seed=7)
    b, _ = can_env.reset(seed=8)
    c, _ = can_env.reset(seed=7)
    assert torch.equal(a["state"], c["state"]) and torch.equal(a["object_pointcloud"], c["object_pointcloud"])
    assert not torch.equal(a["state"], b["state"])


def test_reward_at_reset_is_the_distance_term(can_env) -> None:
    can_env.reset(seed=3)
    obs, reward, terminated, truncated, info = can_env.step(torch.zeros(1, 22))
    u = can_env.unwrapped
    assert not bool(info["touching"]) and not bool(info["lifted"])
    expected = -0.1 * torch.linalg.norm(u.agent.palm_pose[0, :3] - u.object_position()[0])
    # gym.make's default reward mode is ManiSkill's normalized dense reward
    assert torch.allclose(reward[0] * MAX_DENSE_REWARD, expected, atol=1e-4)
    assert torch.allclose(u.compute_dense_reward(obs, torch.zeros(1, 22), info)[0], expected, atol=1e-5)
    assert not bool(terminated) and not bool(info["success"]) and not bool(info["fail"])


@pytest.mark.parametrize("category,oid", [("can", CAN), ("bottle", BOTTLE)])
def test_objects_at_rest_stay_at_rest(category: str, oid: str) -> None:
    env = _make(category, oid)
    try:
        for seed in (0, 1):
            env.reset(seed=seed)
            u = env.unwrapped
            start = u.object_position().clone()
            for _ in range(100):  # 5 s at 20 Hz, the hand holding still above
                env.step(torch.zeros(1, 22))
            assert float(torch.linalg.norm(u.object_position() - start)) < 2e-3
    finally:
        env.close()


def _place_lying(env, yaw: float) -> None:
    """Put the object in its lowest resting pose, long axis along x rotated by `yaw`, at the origin."""
    from mani_skill.utils.geometry.rotation_conversions import quaternion_multiply
    from mani_skill.utils.structs.pose import Pose

    from ilad_bench.tasks.pointcloud import quat_rotate

    u = env.unwrapped
    rest = u._rest_all[u.asset_idx[0]]
    row = rest[torch.argmin(rest[:, 7])]
    q_yaw = torch.tensor([[math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]])
    u.obj.set_pose(Pose.create_from_pq(quat_rotate(q_yaw, row[None, :3]), quaternion_multiply(q_yaw, row[None, 3:7])))
    u.rest_com_height[:] = row[7]


@pytest.mark.parametrize("category,oid", [("can", CAN), ("bottle", BOTTLE)])
def test_scripted_grasp_lifts_without_tunnelling(category: str, oid: str) -> None:
    """The scripted top grasp is a heuristic: at its own light mass (0.1 kg) the can is sometimes
    squeezed out of the closing hand (the grasp presses past contact so that 0.5 kg holds, see
    `test_scripted_grasp_holds_half_a_kilogram`). Over four placements the object must be
    lifted 10 cm and kept in the hand at least once (the bottle: at least three times), and no
    placement may push the object into the table."""
    env = _make(category, oid)
    lifted = 0
    try:
        for yaw in (0.0, math.pi / 2, math.pi, 3 * math.pi / 2):
            env.reset(seed=0)
            _place_lying(env, yaw=yaw)
            u = env.unwrapped
            z0 = float(u.object_position()[0, 2])
            grasp = ScriptedGrasp(env)
            lowest = z0
            for _ in range(grasp.total_steps + 10):
                info = env.step(grasp.act())[-1]
                lowest = min(lowest, float(u.object_position()[0, 2]))
            obj, palm = u.object_position()[0], u.agent.palm_pose[0, :3]
            assert lowest > z0 - 5e-3, "the object sank into the table"
            held = float(obj[2]) - z0 > 0.1 and float(torch.linalg.norm(obj - palm)) < 0.12
            lifted += int(held)
            if held:  # the task's graded `lifted` flag agrees (10 cm up, in the hand)
                assert bool(info["lifted"][0])
    finally:
        env.close()
    need = 1 if category == "can" else 3
    assert lifted >= need, f"the object was lifted in only {lifted} of 4 placements"


def test_scripted_grasp_holds_half_a_kilogram() -> None:
    """Issue 3: a grasp holds a 0.5 kg object. The can's mass is overridden to 0.5 kg (five
    times its own); the scripted top grasp lifts it 10 cm and holds it for 2 s, in two
    placements."""
    env = _make(object_mass=0.5)
    try:
        u = env.unwrapped
        assert abs(float(u.obj._bodies[0].mass) - 0.5) < 1e-6
        for yaw in (0.0, math.pi / 2):
            env.reset(seed=0)
            _place_lying(env, yaw=yaw)
            z0 = float(u.object_position()[0, 2])
            grasp = ScriptedGrasp(env)
            for _ in range(grasp.total_steps):
                env.step(grasp.act())
            for t in range(40):  # 2 s at 20 Hz, the hand holding still
                env.step(grasp.act())
                obj, palm = u.object_position()[0], u.agent.palm_pose[0, :3]
                assert float(obj[2]) - z0 > 0.1, f"yaw {yaw:.2f}: the object dropped {t / 20:.2f} s into the hold"
                assert float(torch.linalg.norm(obj - palm)) < 0.12
    finally:
        env.close()


def test_seeded_reset_is_history_independent() -> None:
    """With `history_independent=True`, episode B (seed 5) after episode A (seed 3) in one env
    gives bitwise the observations of episode B in a fresh env, under the same actions."""
    def episode(env, seed: int, actions: list | None = None):
        obs, _ = env.reset(seed=seed)
        grasp, out, acts = ScriptedGrasp(env, carry=True), [obs["state"]], []
        for t in range(70):  # past the grasp (contacts from step ~40)
            a = grasp.act() if actions is None else actions[t]
            obs, *_ = env.step(a)
            acts.append(a)
            out.append(obs["state"])
        return torch.cat(out), acts, obs["object_pointcloud"]

    fresh = _suite(history_independent=True)
    try:
        ref, actions, ref_pc = episode(fresh, 5)
    finally:
        fresh.close()
    used = _suite(history_independent=True)
    try:
        episode(used, 3)
        again, _, pc = episode(used, 5, actions)
    finally:
        used.close()
    assert torch.equal(ref, again) and torch.equal(ref_pc, pc)


def test_blow_up_fails_the_episode_and_the_env_goes_on(can_env) -> None:
    can_env.reset(seed=0)
    u = can_env.unwrapped
    u.obj.set_linear_velocity(torch.tensor([[0.0, 0.0, 1e5]]))
    obs, reward, terminated, truncated, info = can_env.step(torch.zeros(1, 22))
    assert bool(info["fail"]) and bool(terminated)
    assert torch.isfinite(obs["state"]).all() and torch.isfinite(reward).all()
    obs, info = can_env.reset(seed=1)
    for _ in range(3):
        obs, reward, terminated, truncated, info = can_env.step(torch.zeros(1, 22))
    assert not bool(info["fail"]) and torch.isfinite(obs["state"]).all()


def test_bad_inputs_are_clear_errors() -> None:
    with pytest.raises(IladBenchError, match="category"):
        gym.make(GENERIC_ENV_ID, category="spoon", render_backend="none")
    with pytest.raises(IladBenchError, match="can-999"):
        _make("can", "can-999")
    with pytest.raises(IladBenchError, match="obs mode"):
        _make(obs_mode="rgbd")
    with pytest.raises(IladBenchError, match="object_mass"):
        _make(object_mass=0.0)
    with pytest.raises(IladBenchError, match="obs mode"):
        make_vec_env("can", 1, object_ids=[CAN], obs_mode="rgb")
    with pytest.raises(IladBenchError, match="obs mode"):  # the suite's modes: state, pointcloud
        make_vec_env("can", 1, object_ids=[CAN], obs_mode="state_dict")
    with pytest.raises(IladBenchError, match="backend"):
        make_vec_env("can", 1, object_ids=[CAN], backend="mujoco")


def test_train_and_test_splits_are_disjoint() -> None:
    from ilad_bench.assets import CATEGORIES, object_ids

    for category in CATEGORIES:
        train, test = set(object_ids(category, "train")), set(object_ids(category, "test"))
        assert train and test and not (train & test)


def test_resting_poses_are_cached_and_at_rest() -> None:
    from ilad_bench.assets import load_objects
    from ilad_bench.tasks.resting import resting_poses

    asset = load_objects("can", "train", [CAN])[0]
    poses = resting_poses(asset)
    assert poses.shape[0] >= 20 and poses.shape[1] == 8
    assert np.allclose(np.linalg.norm(poses[:, 3:7], axis=1), 1.0, atol=1e-5)
    radius = float(min(asset.extents[:2])) / 2
    assert (poses[:, 7] > radius - 3e-3).all()  # the centre of mass rests at least a radius up
    assert np.array_equal(resting_poses(asset), poses)


def test_vec_env_state_save_restore_and_keypoints() -> None:
    env = RelocateTaskFactory("can", object_ids=[CAN]).make(1, seed=0)
    try:
        from ilad_bench.api import VecEnv

        assert isinstance(env, VecEnv) and env.single_action_dim == 22 and env.max_episode_steps == 100
        env.reset(seed=0)
        snap = env.get_state()
        action = torch.full((1, 22), 0.5)
        first = [env.step(action)[0]["state"] for _ in range(3)]
        env.set_state(snap)
        again = [env.step(action)[0]["state"] for _ in range(3)]
        for a, b in zip(first, again):
            assert torch.allclose(a, b, atol=1e-5)
        assert env.keypoints().shape == (1, 17, 3)
    finally:
        env.close()


@pytest.mark.slow
def test_async_cpu_vec_env_batches_workers() -> None:
    env = make_vec_env("can", 2, object_ids=[CAN, "can-003"], seed=0)
    try:
        obs, _ = env.reset(seed=0)
        assert obs["state"].shape == (2, STATE_DIM) and obs["object_pointcloud"].shape == (2, 512, 3)
        assert not torch.equal(obs["state"][0], obs["state"][1])
        # each worker names its own episode's object: the one an in-process env draws for its seed
        one = make_vec_env("can", 1, object_ids=[CAN, "can-003"], seed=0)
        try:
            drawn = [(one.reset(seed=s), one.object_ids())[1][0] for s in (0, 1)]
        finally:
            one.close()
        assert env.object_ids() == drawn and set(drawn) <= {CAN, "can-003"}
        snap = env.get_state()
        o1, r1, te, tr, info = env.step(torch.zeros(2, 22))
        assert r1.shape == (2,) and te.shape == (2,) and info["success"].shape == (2,)
        env.set_state(snap)
        o2, *_ = env.step(torch.zeros(2, 22))
        assert torch.allclose(o1["state"], o2["state"], atol=1e-5)
    finally:
        env.close()


def test_camera_cloud_helper_segments_crops_and_resamples() -> None:
    from ilad_bench.tasks.pointcloud import CameraCloudConfig, object_points_from_camera

    xyz = torch.tensor([[[0.0, 0.0, 0.1], [0.1, 0.0, 0.1], [2.0, 0.0, 0.1], [0.0, 0.1, 0.1]]]).repeat(2, 1, 1)
    xyzw = torch.cat([xyz, torch.ones(2, 4, 1)], dim=-1)
    seg = torch.tensor([[5, 5, 5, 3], [3, 3, 3, 3]])
    pts, visible = object_points_from_camera(xyzw, seg, torch.tensor([5, 5]), CameraCloudConfig(num_points=16))
    assert pts.shape == (2, 16, 3) and visible.tolist() == [True, False]
    assert (pts[0, :, 0] <= 0.1 + 1e-6).all() and (pts[0, :, 1] == 0).all()  # cropped, segmented
    assert (pts[1] == 0).all()


def test_pointcloud_obs_is_maniskills_and_sees_the_object() -> None:
    """obs_mode="pointcloud": ManiSkill's point-cloud dict (agent, extra, sensor_param,
    sensor_data, pointcloud {xyzw, rgb, segmentation}) with the task's extras, whose
    `object_pointcloud` holds the object's points cut out of the camera cloud; the suite's
    "pointcloud" reads {"state", "object_pointcloud"} of it."""
    from conftest import vulkan_available

    if not vulkan_available():
        pytest.skip("no Vulkan render device: camera point clouds cannot be rendered")
    env, flat = _make(obs_mode="pointcloud", camera_resolution=64), _make()
    try:
        obs, _ = env.reset(seed=0)
        s, _ = flat.reset(seed=0)
        u = env.unwrapped
        assert list(obs) == ["agent", "extra", "sensor_param", "sensor_data", "pointcloud"]
        assert list(obs["agent"]) == ["qpos", "qvel"] and list(obs["extra"]) == [*EXTRA_KEYS, "object_pointcloud"]
        assert "workspace_camera" in obs["sensor_param"]
        cloud = obs["pointcloud"]
        assert set(cloud) == {"xyzw", "rgb", "segmentation"}
        assert cloud["xyzw"].shape == (1, 64 * 64, 4) and cloud["rgb"].shape == (1, 64 * 64, 3)
        assert cloud["segmentation"].shape == (1, 64 * 64, 1)
        seg_id = int(u.obj.per_scene_id[0])
        assert (cloud["segmentation"][0, :, 0] == seg_id).any()  # the consumer can cut the object out itself
        assert torch.equal(state_from_obs(obs), s)  # the same state as obs_mode="state"
        pc = obs["extra"]["object_pointcloud"][0]
        assert pc.shape == (512, 3)
        size = float(np.linalg.norm(u.assets[0].extents))
        assert (torch.linalg.norm(pc - u.object_position()[0], dim=1) < size).all()
        mine = suite_obs(obs)
        assert torch.equal(mine["state"], s) and mine["object_pointcloud"] is obs["extra"]["object_pointcloud"]
    finally:
        env.close()
        flat.close()
    suite = _suite(mode="pointcloud", camera_resolution=64)
    try:
        obs, _ = suite.reset(seed=0)
        assert set(obs) == {"state", "object_pointcloud"} and obs["object_pointcloud"].shape == (1, 512, 3)
        assert torch.equal(obs["state"], s)
    finally:
        suite.close()


def test_tasks_list_cli(capsys) -> None:
    from ilad_bench.commands.tasks import main

    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for env_id in CATEGORY_ENV_IDS.values():
        assert env_id in out


def test_gpu_check_dry_run_runs_on_cpu() -> None:
    from ilad_bench.bench.gpu_tasks import main

    assert main(["--dry-run", "--category", "can", "--num-objects", "1", "--steps", "3"]) == 0


def test_bench_env_times_an_object_of_the_category_it_is_given() -> None:
    from ilad_bench.bench.env import timed_object

    assert timed_object("can", None) == CAN  # the README's figures were timed on can-001
    bottle = timed_object("bottle", None)
    assert bottle.startswith("bottle-") and bottle in assets.object_ids("bottle", "train")
    assert timed_object("bottle", "bottle-007") == "bottle-007"  # an explicit object stands


def test_cpu_env_draws_an_object_per_reset_and_parks_the_others() -> None:
    env = gym.make(CATEGORY_ENV_IDS["can"], object_ids=[CAN, "can-003"], render_backend="none")
    try:
        u = env.unwrapped
        seen = set()
        for seed in range(8):
            env.reset(seed=seed)
            seen.add(int(u.asset_idx[0]))
            on_table = u.object_position()[0]
            assert float(on_table[:2].abs().max()) <= 0.1 + 1e-3
            for actor in u._pool:
                if actor is not u.obj:
                    assert float(actor.pose.p[0, 0]) > 10.0  # parked far from the table
        assert seen == {0, 1}
    finally:
        env.close()


@pytest.mark.slow
def test_tasks_render_cli_writes_a_frame_strip(tmp_path) -> None:
    from conftest import vulkan_available

    if not vulkan_available():
        pytest.skip("no Vulkan render device: rollouts cannot be rendered")
    import imageio.v2 as imageio

    from ilad_bench.commands.tasks import main

    out = tmp_path / "strip.png"
    assert main(["render", "--task", "ILADRelocateCan-v1", "--object-id", CAN, "--out", str(out),
                 "--steps", "3", "--frames", "2", "--size", "64"]) == 0
    img = imageio.imread(out)
    assert img.shape[:2] == (64, 128) and img.std() > 0
