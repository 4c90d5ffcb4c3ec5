"""The floating Allegro hand (issue 3): generated description, agent registration, control."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import torch

from ilad_bench import paths
from ilad_bench.tasks.agents import floating_allegro as fa
from ilad_bench.tasks import register_tasks

register_tasks()  # the relocate envs and the hand agent, for gym.make


def test_floating_urdf_is_generated_in_cache_with_wheel_meshes() -> None:
    path = fa.floating_allegro_urdf()
    assert path.parent == paths.cache_dir() / "robots"
    root = ET.parse(path).getroot()
    joints = {j.get("name"): j for j in root.iter("joint")}
    for name, kind in zip(fa.BASE_JOINT_NAMES, ["prismatic"] * 3 + ["revolute"] * 3):
        assert joints[name].get("type") == kind
    wheel = fa.wheel_allegro_urdf().parent.resolve()
    meshes = [Path(m.get("filename")) for m in root.iter("mesh")]
    assert meshes and all(m.is_absolute() and m.exists() and wheel in m.parents for m in meshes)
    assert fa.floating_allegro_urdf() == path  # cached, same content key


@pytest.fixture(scope="module")
def env():
    import gymnasium as gym

    e = gym.make("ILADRelocateCan-v1", object_ids=["can-001"], obs_mode="state", render_backend="none")
    e.reset(seed=0)
    yield e
    e.close()


def test_agent_joint_order_control_modes_and_keypoints(env) -> None:
    agent = env.unwrapped.agent
    assert agent.uid == fa.AGENT_UID
    assert [j.name for j in agent.robot.get_active_joints()] == list(fa.JOINT_NAMES)
    assert set(agent.supported_control_modes) >= set(fa.CONTROL_MODES)
    assert agent.control_mode == fa.CONTROL_MODE == "pd_base_delta_finger_pos"
    assert env.unwrapped.single_action_space.shape == (22,)
    kp = agent.keypoint_positions()
    assert kp.shape == (1, len(fa.KEYPOINT_LINK_NAMES), 3) and torch.isfinite(kp).all()
    # palm down at the start: the fingertips are level with each other and in front (+x) of the palm
    tips, palm = agent.fingertip_positions()[0], agent.palm_pose[0, :3]
    assert (tips[1:, 0] > palm[0] + 0.1).all()


def test_delta_action_moves_base_by_bounded_steps(env) -> None:
    env.reset(seed=1)
    agent = env.unwrapped.agent
    start = agent.robot.get_qpos()[0, :3].clone()
    action = torch.zeros(1, 22)
    action[0, 2] = 1.0  # +z at full speed
    for _ in range(5):
        env.step(action)
    moved = agent.robot.get_qpos()[0, :3] - start
    assert 0.5 * 5 * fa.DELTA_TRANSLATION < moved[2] <= 5 * fa.DELTA_TRANSLATION + 1e-3
    assert moved[:2].abs().max() < 2e-3


def test_fingers_close_and_reopen(env) -> None:
    env.reset(seed=2)
    agent = env.unwrapped.agent
    action = torch.zeros(1, 22)
    action[0, 6:] = 1.0
    for _ in range(10):
        env.step(action)
    closed = agent.robot.get_qpos()[0, 6:].clone()
    limits = agent.robot.get_qlimits()[0, 6:]
    assert (closed > limits[:, 0] + 0.3 * (limits[:, 1] - limits[:, 0])).sum() >= 10  # flexion joints moved
    for _ in range(15):
        env.step(-action)
    assert (agent.robot.get_qpos()[0, 6:] < closed - 0.2).sum() >= 10


def test_v2_fingers_take_absolute_targets_and_a_constant_action_holds(env) -> None:
    """Interface v2: a constant finger action settles each finger at middle + a x half-range of
    its limits and keeps it there (a v1 delta action of 0 would leave it wherever it was)."""
    env.reset(seed=3)
    agent = env.unwrapped.agent
    lim = torch.as_tensor(fa.joint_limits())[6:]
    action = torch.zeros(1, 22)
    action[0, 6:] = 0.5
    for _ in range(40):
        env.step(action)
    want = (lim[:, 0] + lim[:, 1]) / 2 + 0.5 * (lim[:, 1] - lim[:, 0]) / 2
    q1 = agent.robot.get_qpos()[0, 6:].clone()
    err = (q1 - want).abs()  # contacts between the fingers hold a few short of their targets
    assert (err < 0.07).sum() >= 12 and err.max() < 0.15
    for _ in range(10):
        env.step(action)
    assert (agent.robot.get_qpos()[0, 6:] - q1).abs().max() < 0.01


def test_v2_finger_targets_lead_the_joints_by_at_most_max_lead(env) -> None:
    env.reset(seed=4)
    u = env.unwrapped
    action = torch.zeros(1, 22)
    action[0, 6:] = 1.0  # far from the open start: the drive targets are held FINGER_MAX_LEAD ahead
    env.step(action)
    fingers = u.agent.controller.controllers["fingers"]
    q_start = fingers._start_qpos
    lead = (fingers._target_qpos - q_start).abs().max()
    assert lead <= fa.FINGER_MAX_LEAD + 1e-6 and lead > 0.5 * fa.FINGER_MAX_LEAD


def test_joint_targets_to_action_inverts_both_interfaces() -> None:
    lim = torch.as_tensor(fa.joint_limits())
    q = torch.zeros(1, 22)
    q[0, 6:] = lim[6:, 0]
    target = q.clone()
    target[0, 0] = fa.DELTA_TRANSLATION / 2  # half a base step
    target[0, 6:] = (lim[6:, 0] + lim[6:, 1]) / 2  # the fingers' mid-range
    v2 = fa.joint_targets_to_action(target, q, fa.CONTROL_MODE)
    assert torch.allclose(v2[0, :6], torch.tensor([0.5, 0, 0, 0, 0, 0]), atol=1e-6)
    assert torch.allclose(v2[0, 6:], torch.zeros(16), atol=1e-6)
    v1 = fa.joint_targets_to_action(target, q, fa.LEGACY_CONTROL_MODE)
    assert v1[0, 0] == pytest.approx(0.5) and (v1[0, 6:] == 1.0).all()  # > one 0.2 rad delta away: clipped
    with pytest.raises(Exception, match="control mode"):
        fa.joint_targets_to_action(target, q, "pd_ee_delta_pose")
