"""The floating Allegro hand (issue 3): generated description, agent registration, control."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import torch

import ilad_bench.tasks  # noqa: F401  (registers)
from ilad_bench import paths
from ilad_bench.tasks.agents import floating_allegro as fa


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
    assert set(agent.supported_control_modes) >= {"pd_joint_delta_pos", "pd_joint_pos"}
    assert agent.control_mode == "pd_joint_delta_pos"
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
