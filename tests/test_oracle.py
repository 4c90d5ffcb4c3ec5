"""The scripted oracle (ilad_bench.tasks.oracle), its method plugin `scripted` and
`ilad-bench bench control`: geometry and interface checks (fast), the control benchmark on a tiny
budget (fast), and the oracle's success per category (slow)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

from ilad_bench.errors import IladBenchError
from ilad_bench.io import read_json
from ilad_bench.tasks.agents import floating_allegro as fa
from ilad_bench.bench.control import (INTERFACES, NOISE_GROUPS, BenchControlConfig, NoisyAgent, check_interfaces, measure,
                                      noise_dims, oracle_episodes, render, write)
from ilad_bench.tasks.oracle import OracleConfig, RelocateOracle, object_box

CATEGORIES = ("bottle", "remote", "mug", "can", "camera")
#: The oracle's floor per category (success_at_end, default control mode, train objects).
MIN_SUCCESS = 0.4


def _box_surface(half: torch.Tensor, n: int = 600, seed: int = 0) -> torch.Tensor:
    """(n, 3) points on the faces of the box [-half, half] (its corners included)."""
    g = torch.Generator().manual_seed(seed)
    pts = (torch.rand(n, 3, generator=g) * 2 - 1) * half
    face = torch.randint(0, 3, (n,), generator=g)
    sign = torch.where(torch.rand(n, generator=g) < 0.5, -1.0, 1.0)
    pts[torch.arange(n), face] = sign * half[face]
    corners = torch.tensor([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=torch.float32)
    return torch.cat([pts, corners * half])


def _quat(axis: tuple[float, float, float], angle: float) -> torch.Tensor:
    a = torch.tensor(axis, dtype=torch.float32)
    a = a / torch.linalg.norm(a)
    return torch.cat([torch.tensor([math.cos(angle / 2)]), math.sin(angle / 2) * a])


def test_object_box_of_a_rotated_box() -> None:
    from mani_skill.utils.geometry.rotation_conversions import quaternion_apply

    half = torch.tensor([0.10, 0.04, 0.02])
    local = _box_surface(half)
    # env 0: lying flat, yawed 30 deg; env 1: rolled 90 deg about x (stands on a long side face).
    # The centre of mass sits 1 cm off the box centre along the box's x (extents do not change).
    quats = torch.stack([_quat((0, 0, 1), math.radians(30)), _quat((1, 0, 0), math.pi / 2)])
    offset = torch.tensor([0.01, 0.0, 0.0])
    clouds, coms = [], []
    for q, lowest in zip(quats, (0.02, 0.04)):
        world = quaternion_apply(q.expand(len(local), 4), local) + torch.tensor([0.05, -0.03, lowest])  # bottom at z = 0
        clouds.append(world)
        coms.append(quaternion_apply(q, offset) + torch.tensor([0.05, -0.03, lowest]))
    ext, height = object_box(torch.stack(clouds), torch.stack(coms), quats)
    torch.testing.assert_close(ext, (2 * half).expand(2, 3), atol=1e-5, rtol=0)
    # centre height above the lowest point: the bottom face lies at z = 0, the centre of mass
    # at the half thickness across it (the x offset is horizontal in both poses)
    torch.testing.assert_close(height, torch.tensor([0.02, 0.04]), atol=1e-5, rtol=0)


def test_oracle_refuses_unknown_control_mode() -> None:
    with pytest.raises(IladBenchError, match="control mode"):
        RelocateOracle(control_mode="pd_ee_delta_pose")


def test_oracle_caps_its_lift_and_carry_speed() -> None:
    """`OracleConfig.carry_speed`: once lifting, the palm's target lies at most that far from
    where the palm is (0: the interface's own bound); earlier phases are not capped."""
    with pytest.raises(IladBenchError, match="carry_speed"):
        OracleConfig(carry_speed=-0.01)
    from ilad_bench.tasks.oracle import _CARRY, _CLOSE, _LIFT
    from ilad_bench.tasks.relocate import STATE_LAYOUT, state_slices

    sl = state_slices()
    state = torch.zeros(3, sum(n for _, n in STATE_LAYOUT))
    state[:, sl["hand_qpos"]][:, 6:] = 0.1
    state[:, sl["hand_qvel"]] = 0.5  # not a reset configuration
    state[:, sl["object_pose"]] = torch.tensor([0.0, 0.0, 0.1, 1.0, 0.0, 0.0, 0.0])
    state[:, sl["goal_pos"]] = torch.tensor([0.3, -0.2, 0.25])  # far: an uncapped step is the whole way
    obs = {"state": state, "object_pointcloud": _box_surface(torch.tensor([0.03, 0.03, 0.08])).expand(3, -1, -1) + torch.tensor([0, 0, 0.1])}
    for speed in (0.0, 0.01):
        oracle = RelocateOracle(OracleConfig(carry_speed=speed), start="close")
        oracle.targets(obs)  # plans: the base held where it is, phase close
        oracle.plan["phase"] = torch.tensor([_CLOSE, _LIFT, _CARRY])
        oracle.plan["t"] = torch.zeros(3, dtype=torch.long)
        step = (oracle.targets(obs)[:, :3] - state[:, sl["hand_qpos"]][:, :3]).norm(dim=1)
        assert float(step[0]) == pytest.approx(0.0, abs=1e-6)  # closing: the palm held
        if speed:
            assert torch.allclose(step[1:], torch.full((2,), speed), atol=1e-6)
        else:  # the lift's 8 cm, the carry's goal - object
            assert float(step[1]) == pytest.approx(0.08, abs=1e-5) and float(step[2]) > 0.3


def test_top_grasps_close_for_top_close_steps() -> None:
    """`OracleConfig.top_close_steps`: a flat lying object (a top grasp) leaves the close phase
    after that many steps, an upright one (a side grasp) after `close_steps`; `start="close"`
    plans no grasp and closes for `close_steps` whatever the object."""
    from ilad_bench.tasks.oracle import _CLOSE, _LIFT
    from ilad_bench.tasks.relocate import STATE_LAYOUT, state_slices

    with pytest.raises(IladBenchError, match="top_close_steps"):
        OracleConfig(top_close_steps=-1)
    sl = state_slices()
    state = torch.zeros(2, sum(n for _, n in STATE_LAYOUT))  # the hand's reset configuration
    halves = (torch.tensor([0.08, 0.025, 0.01]), torch.tensor([0.03, 0.03, 0.08]))  # flat remote, upright can
    centres = [torch.tensor([0.0, 0.0, float(h[2])]) for h in halves]
    for i, c in enumerate(centres):
        state[i, sl["object_pose"]] = torch.cat([c, torch.tensor([1.0, 0.0, 0.0, 0.0])])
    obs = {"state": state, "object_pointcloud": torch.stack([_box_surface(h) + c for h, c in zip(halves, centres)])}
    cfg = OracleConfig(close_steps=9, top_close_steps=3)
    for start, expected in (("approach", [3, 9]), ("close", [9, 9])):
        oracle = RelocateOracle(cfg, start=start)
        oracle.targets(obs)  # plans from the reset configuration
        moving = state.clone()
        moving[:, sl["hand_qvel"]] = 0.5  # no longer a reset configuration: the plan is kept
        moving[:, sl["hand_qpos"]][:, :3] = oracle.plan["grasp"]  # the palm at its grasp pose
        oracle.plan["phase"] = torch.full((2,), _CLOSE)
        oracle.plan["t"] = torch.zeros(2, dtype=torch.long)
        closing = torch.zeros(2, dtype=torch.long)
        for _ in range(20):
            oracle.targets({**obs, "state": moving})
            closing += (oracle.plan["phase"] == _CLOSE).long()
        assert closing.tolist() == expected, start
        assert (oracle.plan["phase"] >= _LIFT).all()


def test_noisy_agent_is_seeded_and_clipped() -> None:
    class Const:
        def act(self, obs: dict, deterministic: bool = True) -> torch.Tensor:
            return torch.full((3, 22), 0.9)

    a, b = NoisyAgent(Const(), 0.5, seed=7), NoisyAgent(Const(), 0.5, seed=7)
    x, y = a.act({}), b.act({})
    assert torch.equal(x, y) and x.shape == (3, 22)
    assert float(x.max()) <= 1.0 and float(x.min()) >= -1.0 and bool((x == 1.0).any())
    assert torch.equal(NoisyAgent(Const(), 0.0).act({}), torch.full((3, 22), 0.9))
    with pytest.raises(IladBenchError, match="negative"):
        NoisyAgent(Const(), -0.1)


def test_noisy_agent_restricts_noise_to_action_groups_and_phases() -> None:
    class Phased:
        def act(self, obs: dict, deterministic: bool = True) -> torch.Tensor:
            return torch.full((3, 22), 0.2)

        @property
        def phase_names(self) -> list[str]:
            return ["approach", "carry", "lift"]

    full = NoisyAgent(Phased(), 0.3, seed=3).act({})
    base = NoisyAgent(Phased(), 0.3, seed=3, dims=noise_dims(["base-translation"])).act({})
    assert torch.equal(base[:, :3], full[:, :3])  # the same draws on the noisy entries
    assert torch.equal(base[:, 3:], torch.full((3, 19), 0.2)) and not torch.equal(base[:, :3], torch.full((3, 3), 0.2))
    carry = NoisyAgent(Phased(), 0.3, seed=3, phases=("lift", "carry")).act({})
    assert torch.equal(carry[0], torch.full((22,), 0.2)) and torch.equal(carry[1:], full[1:])
    both = NoisyAgent(Phased(), 0.3, seed=3, dims=noise_dims(("fingers",)), phases=("approach",)).act({})
    assert torch.equal(both[0, 6:], full[0, 6:]) and torch.equal(both[0, :6], torch.full((6,), 0.2))
    assert torch.equal(both[1:], torch.full((2, 22), 0.2))

    class Plain:
        def act(self, obs: dict, deterministic: bool = True) -> torch.Tensor:
            return torch.zeros(1, 22)

    with pytest.raises(IladBenchError, match="phase_names"):
        NoisyAgent(Plain(), 0.3, phases=("carry",))


def test_noise_groups_and_interfaces_are_checked() -> None:
    assert noise_dims(["all"]) == tuple(range(22)) == noise_dims(["base-translation", "base-rotation", "fingers"])
    assert noise_dims(["base-rotation", "base-translation"]) == (0, 1, 2, 3, 4, 5)
    assert set(NOISE_GROUPS["fingers"]) == {fa.JOINT_NAMES.index(n) for n in fa.FINGER_JOINT_NAMES}
    with pytest.raises(IladBenchError, match="unknown noise group 'wrist'.*base-rotation"):
        noise_dims(["wrist"])
    with pytest.raises(IladBenchError, match="--noise-on names none"):
        noise_dims([])
    assert check_interfaces(("v2", "v1", "v2")) == tuple(INTERFACES)
    with pytest.raises(IladBenchError, match="unknown interface 'v3'"):
        check_interfaces(("v3",))
    for bad, match in (({"noise_on": ("wrist",)}, "noise group"), ({"noise_phase": "hold"}, "noise phase"),
                       ({"interfaces": ()}, "--interfaces names none")):  # before any simulation
        with pytest.raises(IladBenchError, match=match):
            measure(BenchControlConfig(categories=("can",), noise=(0.37,), episodes=1, **bad))


def test_scripted_method_trains_nothing_and_drives_the_task_control_mode(tmp_path: Path) -> None:
    from ilad_bench.learning.context import local_context
    from ilad_bench.methods import load_method
    from ilad_bench.tasks import RelocateTaskFactory

    spec = load_method("scripted")
    assert not spec.needs_demos(spec.config_cls()) and spec.variant(spec.config_cls()) == ""
    cfg = spec.config_cls(lift=0.1)
    for env_kwargs, mode in (({}, fa.CONTROL_MODE), ({"control_mode": fa.LEGACY_CONTROL_MODE}, fa.LEGACY_CONTROL_MODE)):
        ctx = local_context(RelocateTaskFactory("bottle", env_kwargs=env_kwargs), tmp_path / mode, seed=0)
        spec.train(cfg, ctx)
        spec.train(cfg, ctx)  # resumed: the checkpoint is there, nothing happens
        it, state = ctx.checkpoints.latest()
        assert it == 0 and ctx.checkpoints.iterations() == [0]
        agent = spec.load_agent(cfg, state, ctx)
        assert isinstance(agent, RelocateOracle) and agent.control_mode == mode and agent.cfg.lift == 0.1
        assert agent.cfg.top_close_steps == cfg.top_close_steps != cfg.close_steps
    # a checkpoint from before top_close_steps existed: its top grasps closed for close_steps
    old = {**state, "oracle_cfg": {k: v for k, v in state["oracle_cfg"].items() if k != "top_close_steps"}}
    assert spec.load_agent(cfg, old, ctx).cfg.top_close_steps == cfg.close_steps
    with pytest.raises(IladBenchError, match="not a scripted-oracle checkpoint"):
        spec.load_agent(cfg, {"format": "other"}, ctx)


def test_bench_control_table_shape(tmp_path: Path) -> None:
    cfg = BenchControlConfig(categories=("can",), noise=(0.37,), episodes=2, objects=2)
    rows = measure(cfg)
    assert len(rows) == 1
    row = rows[0]
    assert row["category"] == "can" and row["noise"] == 0.37 and row["episodes"] == 2
    for label in INTERFACES:
        for key in ("success_at_end", "lifted_at_end"):
            v = row[f"{label}_{key}"]
            assert 0.0 <= v <= 1.0 and v * 2 == round(v * 2)  # a fraction of 2 episodes
    write(rows, tmp_path / "control.json", {"config": {"episodes": 2}})
    assert read_json(tmp_path / "control.json")["rows"] == rows
    write(rows, tmp_path / "control.csv", {})
    lines = (tmp_path / "control.csv").read_text().splitlines()
    assert len(lines) == 2 and lines[0].startswith("category,noise,episodes,v1_success_at_end")
    with pytest.raises(IladBenchError, match=".json or .csv"):
        write(rows, tmp_path / "control.txt", {})
    # one interface, the noise on the fingers during the lift and carry only
    one = measure(BenchControlConfig(categories=("can",), noise=(0.37,), episodes=2, objects=2, interfaces=("v2",),
                                     noise_on=("fingers",), noise_phase="lift-carry"))
    assert sorted(one[0]) == ["category", "episodes", "noise", "v2_lifted_at_end", "v2_success_at_end"]
    assert render(one).splitlines()[0].split() == ["category", "noise", "v2", "success", "v2", "lifted"]


def test_bench_control_is_listed() -> None:
    from ilad_bench.commands.bench import BENCHMARKS

    assert BENCHMARKS["control"][0] == "ilad_bench.bench.control:main"


@pytest.mark.slow
@pytest.mark.parametrize("category", CATEGORIES)
def test_oracle_success_per_category(category: str) -> None:
    """20 episodes on the training objects (seeds 0..19), default control mode, no noise."""
    cfg = OracleConfig()
    res = oracle_episodes(category, fa.CONTROL_MODE, (0.0,), episodes=20, split="train", seed=0, oracle_cfg=cfg)[0.0]
    assert res["success_at_end"] >= MIN_SUCCESS, (
        f"{category}: scripted oracle success_at_end {res['success_at_end']:.2f} < {MIN_SUCCESS} "
        f"(lifted_at_end {res['lifted_at_end']:.2f}, default oracle settings)")
