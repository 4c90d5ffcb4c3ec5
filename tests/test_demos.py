"""Demonstrations: CEM-MPC in the real task (smoke profile), replay, dataset API, bad input,
ablation flags, resume."""

from __future__ import annotations

import dataclasses
import json
import os

import h5py
import numpy as np
import pytest
import torch

from ilad_bench.errors import IladBenchError

CATEGORY = "bottle"


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """A 2-demo smoke dataset, made through an interruption: the first run may try one attempt
    only (and fails for lack of demos), the second resumes."""
    from ilad_bench.demos.generate import DemoSpec, dataset_dir, generate, read_attempts

    out = tmp_path_factory.mktemp("demos")
    spec = DemoSpec(CATEGORY, 2, profile="smoke")
    with pytest.raises(IladBenchError, match="only"):
        generate(spec, out=out, progress=False, max_attempts=1)
    folder = dataset_dir(spec, out)
    first = read_attempts(folder / "attempts.jsonl")
    parts_before = {p.name: p.stat().st_mtime_ns for p in (folder / "parts").glob("*.h5")}
    path = generate(spec, out=out, progress=False)
    return {"spec": spec, "path": path, "folder": folder, "first": first, "parts_before": parts_before}


def test_cem_reaches_delta_in_smoke_profile(smoke):
    from ilad_bench.demos import load_dataset

    ds = load_dataset(smoke["path"])
    assert len(ds) == 2
    for ep in ds.episodes:
        assert ep["reached"] and ep["final_cost"] < 0.06
        assert ep["object_displacement"] < 0.05
        assert len(ep["target_qpos"]) == 22 and np.isfinite(ep["target_qpos"]).all()
    assert ds.meta["name"] == "bottle-train-cem-2"
    assert smoke["path"].name == "bottle-train-cem-2.h5"


def test_resume_keeps_finished_attempts(smoke):
    from ilad_bench.demos.generate import read_attempts

    assert len(smoke["first"]) == 1  # the interrupted run did exactly one attempt
    log = read_attempts(smoke["folder"] / "attempts.jsonl")
    idx = [r["attempt"] for r in log]
    assert len(idx) == len(set(idx)) and idx[0] == 0  # nothing redone
    for name, mtime in smoke["parts_before"].items():
        assert (smoke["folder"] / "parts" / name).stat().st_mtime_ns == mtime  # kept, not rewritten
    assert all(r["status"] in ("ok", "failed") for r in log)


def test_a_second_generation_of_one_dataset_waits_for_the_first(tmp_path):
    """`generate` holds the dataset's lock: while another process (here: this test) holds it, a
    generation of the same spec waits, and it goes on once the lock is released."""
    import threading

    from ilad_bench.demos.generate import DemoSpec, dataset_dir, generate
    from ilad_bench.io import file_lock

    spec = DemoSpec(CATEGORY, 1, profile="smoke")
    errors: list[Exception] = []

    def run() -> None:
        try:
            generate(spec, out=tmp_path, progress=False, max_attempts=0)  # no attempts: fails at once once it may run
        except IladBenchError as e:
            errors.append(e)

    folder = dataset_dir(spec, tmp_path)
    with file_lock(folder / ".generate.lock"):
        t = threading.Thread(target=run)
        t.start()
        t.join(timeout=2.0)
        assert t.is_alive() and not errors  # waiting for the lock:
        assert not (folder / "config.json").exists() and not (folder / "parts").exists()  # nothing written yet
    t.join(timeout=120)
    assert (folder / "config.json").exists()
    assert not t.is_alive() and len(errors) == 1 and "only 0 of 1 demos" in str(errors[0])


def test_recorded_demo_replays_to_same_final_state(smoke):
    from ilad_bench.demos import load_dataset
    from ilad_bench.demos.sim import make_task_env

    ds = load_dataset(smoke["path"])
    kw = ds.info["env_info"]["env_kwargs"]
    env = make_task_env(CATEGORY, kw["object_ids"], kw["split"])
    with h5py.File(smoke["path"], "r") as f:
        ep = ds.episodes[0]
        g = f[f"traj_{ep['episode_id']}"]
        obs, _ = env.reset(seed=ep["reset_kwargs"]["seed"])
        np.testing.assert_array_equal(obs["state"][0].numpy(), g["obs/state"][0])
        for a in g["actions"][:]:
            obs, *_ = env.step(torch.as_tensor(a)[None])
        final = env.unwrapped.get_state_dict()
        hand = "floating_allegro_hand_right"
        np.testing.assert_allclose(final["articulations"][hand].numpy()[0], g[f"env_states/articulations/{hand}"][-1], atol=1e-6)
        key = f"object-{ep['object_id']}"
        np.testing.assert_allclose(final["actors"][key].numpy()[0], g[f"env_states/actors/{key}"][-1], atol=1e-6)
        np.testing.assert_allclose(obs["state"][0].numpy(), g["obs/state"][-1], atol=1e-6)
    env.close()


def test_dataset_api_and_observation_keys(smoke):
    from ilad_bench.demos import load_dataset

    ds = load_dataset(smoke["path"].parent)  # the folder works too
    trajs = ds.trajectories()
    assert len(trajs) == len(ds) == 2
    for t in trajs:
        assert set(t["obs"]) == {"state", "object_pointcloud"}
        n = len(t["actions"])
        assert t["obs"]["state"].shape[0] == n and t["obs"]["object_pointcloud"].shape[1:] == (512, 3)
        assert t["actions"].shape == (n, 22) and np.abs(t["actions"]).max() <= 1.0
        assert t["object_id"].startswith("bottle-")


def test_bad_dataset_inputs(smoke, tmp_path):
    import shutil

    from ilad_bench.demos import load_dataset

    with pytest.raises(IladBenchError, match="does not exist"):
        load_dataset(tmp_path / "nope.h5")
    with pytest.raises(IladBenchError, match="made for task"):
        load_dataset(smoke["path"], env_id="ILADRelocateMug-v1")
    bad = tmp_path / "x.h5"
    shutil.copy(smoke["path"], bad)
    bad.with_suffix(".json").write_text("{not json")
    with pytest.raises(IladBenchError, match="corrupt"):
        load_dataset(bad)
    shutil.copy(smoke["path"].with_suffix(".json"), bad.with_suffix(".json"))
    with open(bad, "r+b") as f:
        f.seek(-16, os.SEEK_END)
        f.write(b"\xff" * 16)
    with pytest.raises(IladBenchError, match="SHA-256"):
        load_dataset(bad)


def test_demos_info_cli(smoke, capsys):
    from ilad_bench.commands.demos import main
    from ilad_bench.demos import load_dataset

    assert main(["info", str(smoke["path"]), "--json", "--lift-steps", "10"]) == 0
    stats = json.loads(capsys.readouterr().out)
    assert stats["demos"] == 2 and stats["env_id"] == "ILADRelocateBottle-v1"
    pool = load_dataset(smoke["path"]).info["env_info"]["env_kwargs"]["object_ids"]
    assert stats["objects"] + len(stats["objects_without_demos"]) == len(pool) and set(stats["objects_without_demos"]) < set(pool)
    assert 0 < stats["reach_rate"] <= 1
    assert stats["closing"] == {"close_steps": 12, "hold_steps": 5, "squeeze": 0.3}
    assert 0 < stats["end_palm_object_m_median"] < 0.5 and 0 <= stats["end_finger_error_rad_mean"] < 1.0
    assert 0 <= stats["end_touching_rate"] <= 1
    assert stats["liftability_demos"] == 2 and stats["liftability_steps"] == 10
    for key in ("liftability", "lifted_rate", "liftability_oracle_grip", "lifted_rate_oracle_grip",
                "liftability_target_grasp", "lifted_rate_target_grasp"):
        assert 0 <= stats[key] <= 1
    assert stats["liftability_target_grasp_demos"] == 2  # both demos have a target grasp
    assert main(["info", str(smoke["path"]), "--json", "--no-liftability"]) == 0
    assert "liftability" not in json.loads(capsys.readouterr().out)


def test_demo_ends_in_a_closing_phase(smoke, tmp_path):
    """A demo reaches delta, then closes toward the target grasp and holds: its last actions'
    finger part aims at the grasp's fingers pushed past it, and it ends more closed than the same
    attempt without the closing phase (which ends at delta, as before)."""
    from ilad_bench.demos import load_dataset
    from ilad_bench.demos.generate import DemoSpec, DemoWorker, closing_targets
    from ilad_bench.demos.validate import _flex_mask
    from ilad_bench.tasks.agents import floating_allegro as fa
    from ilad_bench.tasks.relocate import state_slices

    spec = smoke["spec"]
    ds = load_dataset(smoke["path"])
    ep = ds.episodes[0]
    hand, flex = state_slices()["hand_qpos"], _flex_mask()
    with h5py.File(smoke["path"], "r") as f:
        g = f[f"traj_{ep['episode_id']}"]
        actions, target, last = g["actions"][:], g["target_qpos"][:], g["obs/state"][-1][hand]
        assert len(g["touching"]) == len(actions)
    assert ep["final_cost"] < spec.delta and ep["reach_steps"] + spec.close_steps + spec.hold_steps == len(actions)
    _, fingers = closing_targets(target, spec.squeeze)
    lim = fa.joint_limits()[6:]
    aim = np.clip((fingers - lim.mean(1)) / ((lim[:, 1] - lim[:, 0]) / 2), -1, 1)
    np.testing.assert_allclose(actions[-1, 6:], aim, atol=1e-5)  # fingers: absolute targets (v2)
    np.testing.assert_allclose(actions[-spec.hold_steps:, :6], 0, atol=1e-6)  # holding: base still
    w = DemoWorker(DemoSpec(CATEGORY, 2, profile="smoke", close_steps=0, hold_steps=0))
    try:
        rec = w.attempt(ep["attempt"], tmp_path)
    finally:
        w.close()
    assert rec["status"] == "ok" and rec["steps"] == rec["reach_steps"]
    with h5py.File(tmp_path / f"attempt-{ep['attempt']:05d}.h5", "r") as f:
        open_last = f["traj_0/obs/state"][-1][hand]
    assert last[6:][flex].mean() > open_last[6:][flex].mean()


def test_closing_targets():
    """Closing targets: the grasp's fingers plus the squeeze on the flexion joints (within the
    limits) and its base; without a grasp the scripted closed fingers and the base held. The
    base target is the Euler triple nearest the hand's."""
    from ilad_bench.demos.generate import closing_targets, nearest_base_target
    from ilad_bench.demos.sim import _euler_alternative
    from ilad_bench.demos.validate import _flex_mask
    from ilad_bench.tasks.agents import floating_allegro as fa
    from ilad_bench.tasks.scripted import CLOSED_FINGERS

    lim = fa.joint_limits()
    target = np.concatenate([[0.1, 0.0, -0.1, 0.2, -0.3, 0.4], lim[6:].mean(1)]).astype(np.float32)
    target[6 + int(np.flatnonzero(_flex_mask())[0])] = lim[6 + int(np.flatnonzero(_flex_mask())[0]), 1]  # at its limit
    base, fingers = closing_targets(target, 0.3)
    np.testing.assert_allclose(base, target[:6])
    expect = np.minimum(target[6:] + 0.3 * _flex_mask(), lim[6:, 1])
    np.testing.assert_allclose(fingers, expect, atol=1e-6)
    base, fingers = closing_targets(np.full(22, np.nan, np.float32), 0.3)
    assert base is None and fingers.tolist() == pytest.approx([CLOSED_FINGERS[n] for n in fa.FINGER_JOINT_NAMES])
    t = torch.tensor([0.1, 0.0, -0.1, 0.2, -0.3, 0.4])
    near = nearest_base_target(t, _euler_alternative(t) + 0.01)  # the hand sits on the other triple
    np.testing.assert_allclose(near.numpy(), _euler_alternative(t).numpy(), atol=1e-6)
    np.testing.assert_allclose(nearest_base_target(t, t + 0.01).numpy(), t.numpy(), atol=1e-6)


def test_liftability_of_a_tiny_dataset(smoke):
    from ilad_bench.demos import load_dataset
    from ilad_bench.demos.liftability import demo_ends, liftability

    ds = load_dataset(smoke["path"])
    for grip in ("oracle", "demo", "grasp"):
        lift = liftability(ds, steps=5, max_demos=1, grip=grip)
        assert lift.demos == 1 and lift.steps == 5 and lift.grip == grip
        assert 0.0 <= lift.rate <= 1.0 and 0.0 <= lift.lifted_rate <= 1.0
    assert liftability(ds, steps=5, max_demos=0).demos == 0
    ends = demo_ends(ds)
    assert len(ends) == 2 and all(e.finger_error is not None and e.touching is not None for e in ends)
    with pytest.raises(IladBenchError, match="grip"):
        liftability(ds, grip="tight")
    with pytest.raises(IladBenchError, match="at least 1"):
        liftability(ds, steps=0)


def test_hand_at_sets_the_target_grasp_in_the_reset_state(smoke):
    """The "grasp" start of liftability: the demo's reset state with the hand's joints (and the
    finger controller's command) at the target grasp, at rest; the object where it lay."""
    from ilad_bench.demos import load_dataset
    from ilad_bench.demos.dataset import state_at
    from ilad_bench.demos.lift import hand_at
    from ilad_bench.demos.sim import make_task_env

    ds = load_dataset(smoke["path"])
    kw = ds.info["env_info"]["env_kwargs"]
    ep = ds.episodes[0]
    env = make_task_env(ds.meta["category"], kw["object_ids"], kw["split"], control_mode=ep["control_mode"])
    try:
        u = env.unwrapped
        with h5py.File(ds.path, "r") as f:
            g = f[f"traj_{ep['episode_id']}"]
            target = np.asarray(g["target_qpos"], dtype=np.float32)
            reset = state_at(g["env_states"], 0)
        env.reset(seed=ep["episode_seed"])
        state = hand_at(reset, u.agent.robot.name, target)
        assert not torch.equal(state["articulations"][u.agent.robot.name], reset["articulations"][u.agent.robot.name])
        u.set_state_dict(state)
        np.testing.assert_allclose(u.agent.robot.get_qpos()[0].cpu().numpy(), target, atol=1e-5)
        assert float(u.agent.robot.get_qvel().abs().max()) == 0.0
        for name, pose in reset["actors"].items():  # the object (and every other actor) where it lay
            np.testing.assert_allclose(state["actors"][name].numpy(), pose.numpy())
        with pytest.raises(IladBenchError, match="13 \\+ 2 x 21"):
            hand_at(reset, u.agent.robot.name, target[:21])
    finally:
        env.close()


def test_ablation_flags_change_what_is_planned(smoke):
    """Same reset seed: without the grasp pose the planner aims at the object centre with the
    palm, and delta 0.1 stops no later than delta 0.06."""
    from ilad_bench.demos import load_dataset
    from ilad_bench.demos.generate import DemoSpec, DemoWorker

    ds = load_dataset(smoke["path"])
    ep = ds.episodes[0]
    names = {DemoSpec(CATEGORY, 2, profile="smoke", grasp_pose=False).name, DemoSpec(CATEGORY, 2, profile="smoke", delta=0.1).name,
             DemoSpec(CATEGORY, 2, profile="smoke", planner="rrt").name, smoke["spec"].name}
    assert len(names) == 4
    w = DemoWorker(DemoSpec(CATEGORY, 2, profile="smoke", delta=0.1))
    try:
        parts = smoke["folder"] / "ablation"
        loose = w.attempt(ep["attempt"], parts)
        assert loose["status"] == "ok" and loose["cost"] < 0.1
        assert loose["steps"] <= ep["elapsed_steps"]
        w.spec = DemoSpec(CATEGORY, 2, profile="smoke", grasp_pose=False)
        palm = w.attempt(ep["attempt"], parts)
    finally:
        w.close()
    assert palm["grasp_index"] == -1  # no target grasp
    with h5py.File(smoke["path"], "r") as f:
        first = f[f"traj_{ep['episode_id']}"]["actions"][0]
    if palm["status"] == "ok":
        with h5py.File(parts / f"attempt-{ep['attempt']:05d}.h5", "r") as f:
            assert not np.allclose(f["traj_0/actions"][0], first)
            assert np.isnan(f["traj_0/target_qpos"][:]).all()


def test_unreachable_grasps_are_flagged():
    from ilad_bench.demos.generate import DemoSpec, DemoWorker
    from ilad_bench.demos.hand_model import hand_model
    from ilad_bench.demos.sim import place_grasps

    w = DemoWorker(DemoSpec(CATEGORY, 1, profile="smoke"))
    try:
        w.env.reset(seed=0)
        hand = hand_model()
        pos = np.array([[0.0, 0.0, 0.1], [0.0, 0.0, -0.3]], dtype=np.float32)  # above vs under the table
        rot = np.repeat(np.eye(3, dtype=np.float32)[None], 2, 0)
        up = np.array([[0.0, 0.0, 1.0]], dtype=np.float32)
        # express "0.3 m above the object's origin" in the object frame of this episode
        from mani_skill.utils.geometry.rotation_conversions import quaternion_to_matrix

        r = quaternion_to_matrix(w.env.unwrapped.obj.pose.raw_pose[0, 3:7]).numpy()
        pos = np.stack([r.T @ (up[0] * 0.3), r.T @ (up[0] * -0.3)]).astype(np.float32)
        _, _, ok = place_grasps(hand, w.env, pos, rot, np.zeros((2, 16), np.float32))
        assert ok.tolist() == [True, False]
    finally:
        w.close()


def test_rrt_finds_path_around_obstacle():
    from ilad_bench.demos.rrt import RRTConfig, rrt_plan, track_action

    def blocked(x):  # a wall at x0 in [0.4, 0.6] for x1 < 0.8
        return 0.4 < x[0] < 0.6 and x[1] < 0.8

    path = rrt_plan(np.zeros(2), np.array([1.0, 0.0]), blocked, RRTConfig(step=0.05, sample_margin=1.0), np.random.default_rng(0))
    assert np.allclose(path[0], 0) and np.allclose(path[-1], [1.0, 0.0])
    assert not any(blocked(p) for p in path)
    assert max(np.linalg.norm(a - b) for a, b in zip(path[:-2], path[1:-1])) <= 0.05 + 1e-9
    # tracking acts in the hand's 22-D joint space (the task's control modes)
    from ilad_bench.tasks.agents import floating_allegro as fa

    scale = fa.delta_scale()
    a, k = track_action(np.zeros(22), [np.zeros(22), 0.5 * scale, 3.0 * scale], 0, scale, control_mode=fa.LEGACY_CONTROL_MODE)
    assert k == 1 and np.allclose(a, 0.5)


def test_grasp_trials_choose_a_grasp_that_lifts(smoke):
    """`DemoSpec.grasp_trials`: before the reach, feasible grasps are tried in the task (the
    oracle's lift-and-carry from the hand set at each); the target is the first that succeeds
    in every trial, else the one with the most successes. Same attempt, same choice."""
    from ilad_bench.demos import load_dataset
    from ilad_bench.demos.generate import DemoSpec, DemoWorker

    ep = load_dataset(smoke["path"]).episodes[0]
    trials = 2
    w = DemoWorker(DemoSpec(CATEGORY, 2, profile="smoke", grasp_trials=trials))
    try:
        parts = smoke["folder"] / "grasp-trials"
        recs = [w.attempt(ep["attempt"], parts) for _ in range(2)]
    finally:
        w.close()
    first, again = recs
    assert first["status"] == "ok", first
    checks = first["grasp_checks"]
    assert checks and len({i for i, _ in checks}) == len(checks)  # each grasp tried once
    assert all(0 <= wins <= trials for _, wins in checks)
    wins = [n for _, n in checks]
    if trials in wins:  # the first that succeeds every time ends the search
        assert wins.index(trials) == len(checks) - 1 and first["grasp_index"] == checks[-1][0]
    else:  # none did: the most successes, the earlier on a tie
        assert first["grasp_index"] == checks[wins.index(max(wins))][0]
    assert again["grasp_checks"] == checks and again["grasp_index"] == first["grasp_index"]
    part = json.loads((parts / f"attempt-{ep['attempt']:05d}.json").read_text())["episodes"][0]
    assert part["grasp_index"] == first["grasp_index"] and part["grasp_wins"] == dict(map(tuple, checks))[first["grasp_index"]]


def test_spec_validation():
    from ilad_bench.demos.generate import DemoSpec

    with pytest.raises(IladBenchError, match="planner"):
        DemoSpec(CATEGORY, 2, planner="astar")
    with pytest.raises(IladBenchError, match="no-grasp-pose"):
        DemoSpec(CATEGORY, 2, planner="rrt", grasp_pose=False)
    with pytest.raises(IladBenchError, match="profile"):
        DemoSpec(CATEGORY, 2, profile="huge")
    with pytest.raises(IladBenchError, match="backend"):
        DemoSpec(CATEGORY, 2, backend="physx_tpu")
    cpu, gpu = DemoSpec(CATEGORY, 2), DemoSpec(CATEGORY, 2, backend="physx_cuda")
    assert "backend" not in cpu.config()["spec"] and gpu.config()["spec"]["backend"] == "physx_cuda"
    # explicit objects (the harness passes its training objects) replace the profile's choice
    from ilad_bench.assets import object_ids

    ids = object_ids(CATEGORY, "train")
    chosen = DemoSpec(CATEGORY, 2, profile="smoke", objects=(ids[5], ids[3]))
    assert chosen.object_ids() == [ids[5], ids[3]] and DemoSpec(CATEGORY, 2, profile="smoke").object_ids() == ids[:2]
    assert chosen.config() != DemoSpec(CATEGORY, 2, profile="smoke").config()
    with pytest.raises(IladBenchError, match="not .* train objects"):
        DemoSpec(CATEGORY, 2, objects=("no-such-object",)).object_ids()
    # what CEM executes: the default keeps the earlier datasets' names and hashes
    with pytest.raises(IladBenchError, match="execute mode.*best.*mean"):
        DemoSpec(CATEGORY, 2, execute="median")
    mean = DemoSpec(CATEGORY, 2, profile="smoke", execute="mean")
    assert mean.name == "bottle-train-cem-mean-2" and DemoSpec(CATEGORY, 2, profile="smoke").name == "bottle-train-cem-2"
    assert "execute" not in cpu.config()["spec"] and "execute" not in cpu.config()["profile"]["cem"]
    assert mean.config()["spec"]["execute"] == "mean"
    # the closing phase: in the key when on; off (0 and 0), the key of the datasets made before it
    off = DemoSpec(CATEGORY, 2, profile="smoke", close_steps=0, hold_steps=0)
    keys = [DemoSpec(CATEGORY, 2, profile="smoke", **kw).config() for kw in ({}, {"close_steps": 8}, {"hold_steps": 0}, {"squeeze": 0.5})]
    assert len({json.dumps(k, sort_keys=True) for k in keys + [off.config()]}) == 5
    assert not set(off.config()["spec"]) & {"close_steps", "hold_steps", "squeeze"}
    assert keys[0]["spec"]["close_steps"] == 12 and off.name == DemoSpec(CATEGORY, 2, profile="smoke").name
    with pytest.raises(IladBenchError, match="close-steps"):
        DemoSpec(CATEGORY, 2, close_steps=-1)
    with pytest.raises(IladBenchError, match="squeeze"):
        DemoSpec(CATEGORY, 2, squeeze=2.0)
    # the reach settings (lambda, an open pre-grasp, the palm-pose term): at their defaults the
    # earlier key and name; set, each its own key and a name that says so
    plain = DemoSpec(CATEGORY, 2, profile="smoke")
    assert not set(plain.config()["spec"]) & {"lam", "reach_open", "base_weight"}
    variants = [DemoSpec(CATEGORY, 2, profile="smoke", **kw) for kw in ({"lam": 100.0}, {"reach_open": 0.5}, {"base_weight": 10.0})]
    assert [v.name for v in variants] == ["bottle-train-cem-lam100-2", "bottle-train-cem-open0.5-2", "bottle-train-cem-bw10-2"]
    assert len({json.dumps(v.config(), sort_keys=True) for v in variants + [plain]}) == 4
    both = DemoSpec(CATEGORY, 2, profile="smoke", lam=100.0, reach_open=0.5, base_weight=10.0)
    assert both.name == "bottle-train-cem-bw10-lam100-open0.5-2"
    for kw, match in (({"lam": -1.0}, "lam"), ({"reach_open": 3.0}, "reach-open"), ({"base_weight": -1.0}, "base-weight"),
                      ({"reach_open": 0.5, "grasp_pose": False}, "no-grasp-pose"), ({"base_weight": 1.0, "planner": "rrt"}, "planner cem"),
                      ({"grasp_trials": -1}, "grasp-trials"), ({"grasp_trials": 2, "grasp_pose": False}, "grasp-trials.*no-grasp-pose")):
        with pytest.raises(IladBenchError, match=match):
            DemoSpec(CATEGORY, 2, **kw)
    # the target-grasp test: off (0), the earlier key; on, its own key and name
    tested = DemoSpec(CATEGORY, 2, profile="smoke", grasp_trials=3)
    assert "grasp_trials" not in plain.config()["spec"] and tested.config()["spec"]["grasp_trials"] == 3
    assert tested.name == "bottle-train-cem-gt3-2"
    from ilad_bench.tasks.oracle import OracleConfig

    # the test's judge is in the key: an oracle changed since chooses other grasps; the top
    # grasps' closing is not (the judge starts at "close" and plans no grasp; added later)
    judge = {k: v for k, v in dataclasses.asdict(OracleConfig()).items() if k != "top_close_steps"}
    assert "grasp_test" not in plain.config() and tested.config()["grasp_test"]["oracle"] == judge


def test_pregrasp_keypoints_open_the_fingers_and_keep_the_palm():
    """The open reach's target: with no opening the grasp's own keypoints (what `place_grasps`
    gives); opened, the base keypoints (palm centre, proximal links on the abduction axes) stay
    put and the fingertips move out."""
    from ilad_bench.demos.cem import BASE_KEYPOINTS
    from ilad_bench.demos.generate import pregrasp_keypoints
    from ilad_bench.demos.hand_model import float_qpos_to_wrist, hand_model
    from ilad_bench.tasks.agents import floating_allegro as fa

    hand = hand_model()
    lim = fa.joint_limits()
    q = np.concatenate([[0.05, -0.02, -0.1, 0.3, -0.2, 0.5], lim[6:].mean(1)]).astype(np.float32)
    root = torch.tensor([0.0, 0.0, 0.3])
    wp, wr, fingers = float_qpos_to_wrist(torch.as_tensor(q)[None])
    with torch.no_grad():
        grasp_kp = hand.keypoints(hand.link_transforms(wp + root, wr, fingers))[0]
    np.testing.assert_allclose(pregrasp_keypoints(hand, q, root, 0.0).numpy(), grasp_kp.numpy(), atol=1e-6)
    opened = pregrasp_keypoints(hand, q, root, 0.5)
    base = list(BASE_KEYPOINTS)
    np.testing.assert_allclose(opened[base].numpy(), grasp_kp[base].numpy(), atol=1e-5)
    tips = [4, 8, 12, 16]
    assert float((opened[tips] - grasp_kp[tips]).norm(dim=-1).min()) > 0.01


def test_cem_executing_the_elite_mean_changes_less_from_step_to_step():
    """Only the K-th state enters the cost (as in the paper's objective), so a sample's first
    action is barely constrained. Executing the refit elite mean (and warm-starting from it) makes
    consecutive executed actions closer than executing the best sample; both head for the goal."""
    from ilad_bench.demos.cem import CEMConfig, CEMPlanner

    target = torch.tensor([0.5, -0.3, 0.2])

    class SumSim:  # the "keypoint" is the sum of the K actions' first three components
        def rollout(self, state, actions):
            a = torch.as_tensor(actions, dtype=torch.float32)
            return a[:, :, :3].sum(1)[:, None, :], torch.zeros(a.shape[0], 3)

    def cost(kp, obj):
        return ((kp[:, 0] - target) ** 2).sum(-1)

    change, heading = {}, {}
    for execute in ("best", "mean"):
        cfg = CEMConfig(samples=24, elites=4, horizon=3, iterations=2, execute=execute)  # the smoke settings
        runs = []
        for seed in range(5):
            planner = CEMPlanner(SumSim(), cost, 4, cfg, np.random.default_rng(seed))
            runs.append(np.stack([planner.act({})[0] for _ in range(20)]))
        change[execute] = float(np.mean([np.abs(np.diff(a, axis=0)).mean() for a in runs]))
        heading[execute] = float(np.dot(np.concatenate(runs).mean(0)[:3], target.numpy()))
    assert change["mean"] < 0.85 * change["best"]
    assert heading["best"] > 0 and heading["mean"] > 0
    with pytest.raises(IladBenchError, match="execute mode"):
        CEMConfig(execute="median")


def test_lean_rollout_matches_maniskill_control_step():
    """The lean CPU rollout simulates what ManiSkill's `set_state_dict` + `_step_action` do
    (hand in free space: no contact history in play), leaves the parked objects asleep and
    where they were, and never touches the executing env."""
    from ilad_bench.demos.generate import DemoSpec
    from ilad_bench.demos.sim import CPURolloutSim, StepActionRolloutSim, make_task_env

    ids = DemoSpec(CATEGORY, 1, profile="smoke").object_ids()
    env = make_task_env(CATEGORY, ids, "train")
    plan = make_task_env(CATEGORY, ids, "train", obs_mode="none", reward_mode="none")
    try:
        u, p = env.unwrapped, plan.unwrapped
        env.reset(seed=3)
        state = u.get_state_dict()
        seqs = np.clip(0.7 * np.random.default_rng(0).standard_normal((6, 3, 22)), -1, 1)
        kp_ref, obj_ref = StepActionRolloutSim(plan).rollout(state, seqs)
        kp, obj = CPURolloutSim(plan).rollout(state, seqs)
        np.testing.assert_allclose(kp.numpy(), kp_ref.numpy(), atol=1e-6)
        np.testing.assert_allclose(obj.numpy(), obj_ref.numpy(), atol=1e-5)
        assert float((kp[1:] - kp[:1]).norm(dim=-1).max()) > 0.01  # the candidates differ
        parked = [a for a in p._pool if a is not p.obj]
        assert parked and all(a._bodies[0].is_sleeping for a in parked)
        for a in parked:
            np.testing.assert_allclose(a.get_state().numpy()[0], state["actors"][a.name].numpy()[0], atol=1e-6)
        after = u.get_state_dict()
        for k, v in state["articulations"].items():
            assert torch.equal(after["articulations"][k], v)
    finally:
        env.close()
        plan.close()


def test_batched_rollout_path_on_one_cpu_scene():
    """The GPU path's code (state broadcast into a planning env holding only the episode's
    object, batched `_step_action`) run on a one-scene physx_cpu env: same results as the lean
    CPU rollout in free space; the planning env is rebuilt only when the object changes."""
    from ilad_bench.demos.generate import DemoSpec
    from ilad_bench.demos.sim import CPURolloutSim, GPURolloutSim, make_task_env

    ids = DemoSpec(CATEGORY, 1, profile="smoke").object_ids()
    env = make_task_env(CATEGORY, ids, "train")
    plan = make_task_env(CATEGORY, ids, "train", obs_mode="none", reward_mode="none")
    batched = GPURolloutSim(env, 1, backend="physx_cpu")
    try:
        u = env.unwrapped
        seqs = np.clip(0.7 * np.random.default_rng(1).standard_normal((3, 3, 22)), -1, 1)
        changes, prev = 0, None
        for seed in (3, 4, 5, 6):
            env.reset(seed=seed)
            changes, prev = changes + (u.obj.name != prev), u.obj.name
            state = u.get_state_dict()
            kp, obj = batched.rollout(state, seqs)
            kp_ref, obj_ref = CPURolloutSim(plan).rollout(state, seqs)
            np.testing.assert_allclose(kp.numpy(), kp_ref.numpy(), atol=1e-5)
            np.testing.assert_allclose(obj.numpy(), obj_ref.numpy(), atol=1e-4)
        assert batched.builds == changes
        assert batched._env.unwrapped.obj.name == u.obj.name
    finally:
        batched.close()
        env.close()
        plan.close()
    with pytest.raises(IladBenchError, match="num_envs=1"):
        GPURolloutSim(env, 4, backend="physx_cpu")


def test_gpu_backend_needs_cuda():
    """`--backend physx_cuda` on a machine without CUDA is a clear error, raised before any env
    is made (the batched path itself runs in scripts/gpu_check.sh on a GPU machine)."""
    from ilad_bench.demos.generate import DemoSpec, DemoWorker

    if torch.cuda.is_available():
        pytest.skip("CUDA present: the GPU path is checked by scripts/gpu_check.sh")
    with pytest.raises(IladBenchError, match="CUDA"):
        DemoWorker(DemoSpec(CATEGORY, 1, profile="smoke", backend="physx_cuda"))


def test_grasps_preview_cli(smoke, tmp_path):
    from ilad_bench.commands.grasps import main
    from ilad_bench.demos import load_dataset

    oid = load_dataset(smoke["path"]).episodes[0]["object_id"]  # has grasps in the library
    out = tmp_path / "g.png"
    assert main(["preview", "--object", oid, "--per-object", "32", "--out", str(out)]) == 0
    assert out.stat().st_size > 10_000
    with pytest.raises(IladBenchError, match="category"):
        main(["preview", "--object", "teapot-001", "--out", str(out)])


@pytest.mark.render
@pytest.mark.slow
def test_demos_render_cli(smoke, tmp_path):
    from conftest import vulkan_available

    if not vulkan_available():
        pytest.skip("no Vulkan render device (see `ilad-bench doctor`)")
    import imageio.v2 as imageio

    from ilad_bench.commands.demos import main

    out = tmp_path / "d.mp4"
    assert main(["render", str(smoke["path"]), "--out", str(out), "--max-demos", "1"]) == 0
    reader = imageio.get_reader(str(out), format="FFMPEG")
    first = reader.get_data(0)
    assert reader.count_frames() >= 2 and first.ndim == 3 and first.std() > 1  # not a blank frame
    reader.close()


def test_demos_generate_cli_returns_existing_dataset(smoke, capsys):
    from ilad_bench.commands.demos import main

    out = smoke["folder"].parent
    assert main(["generate", "--category", CATEGORY, "--num", "2", "--profile", "smoke", "--out", str(out)]) == 0
    assert capsys.readouterr().out.strip().endswith("bottle-train-cem-2.h5")


def test_chosen_attempts_is_the_first_successes_of_a_finished_prefix():
    from ilad_bench.demos.generate import chosen_attempts

    rec = lambda i, ok: {"attempt": i, "status": "ok" if ok else "failed"}  # noqa: E731
    # attempts 0-3 known: 0 ok, 1 failed, 2 ok -> {0, 2}, whatever finished in which order
    assert chosen_attempts([rec(2, True), rec(0, True), rec(1, False), rec(3, True)], 2) == [0, 2]
    # 3 succeeded before 1 finished (two workers): not decided until 1 is known
    assert chosen_attempts([rec(0, True), rec(3, True), rec(2, True)], 2) is None
    assert chosen_attempts([rec(0, True), rec(3, True), rec(2, True), rec(1, True)], 2) == [0, 1]
    assert chosen_attempts([rec(0, False), rec(1, False)], 1) is None


@pytest.mark.slow
def test_same_spec_same_content_with_two_workers(smoke, tmp_path):
    """The smoke dataset was made by one worker through an interruption (and, on a fresh
    cache, with the grasps synthesized in that process); two workers make it bit for bit."""
    from ilad_bench.demos.generate import generate
    from ilad_bench.io import sha256_file

    path = generate(smoke["spec"], out=tmp_path, progress=False, workers=2)
    assert sha256_file(path) == sha256_file(smoke["path"])
    a = json.loads(path.with_suffix(".json").read_text())["ilad"]
    b = json.loads(smoke["path"].with_suffix(".json").read_text())["ilad"]
    assert a["chosen_attempts"] == b["chosen_attempts"] and a["attempts"] == b["attempts"]


@pytest.mark.slow
def test_damaged_dataset_is_repaired_to_the_same_content(smoke, tmp_path):
    import shutil

    from ilad_bench.demos import load_dataset
    from ilad_bench.demos.generate import generate
    from ilad_bench.io import sha256_file

    folder = tmp_path / smoke["folder"].name
    shutil.copytree(smoke["folder"], folder)
    final = folder / smoke["path"].name
    want = sha256_file(smoke["path"])
    with open(final, "r+b") as f:  # a cut merged file
        f.truncate(final.stat().st_size // 2)
    with pytest.raises(IladBenchError, match="re-merged from"):
        load_dataset(final)
    assert sha256_file(generate(smoke["spec"], out=tmp_path, progress=False)) == want
    # a cut part: regenerated (the attempt is a function of its index), then merged again
    part = sorted((folder / "parts").glob("attempt-*.h5"))[0]
    with open(part, "r+b") as f:
        f.truncate(100)
    final.unlink()
    assert sha256_file(generate(smoke["spec"], out=tmp_path, progress=False)) == want


@pytest.mark.slow
def test_maniskills_own_replay_tool_replays_a_dataset(smoke, tmp_path):
    """The dataset records its task as "ilad_bench.tasks:<EnvId>", which gymnasium resolves by
    importing the module: ManiSkill's replay_trajectory needs nothing of the suite's."""
    import shutil
    import subprocess
    import sys

    from ilad_bench.demos import load_dataset

    info = json.loads(smoke["path"].with_suffix(".json").read_text())["env_info"]
    assert info["env_id"] == "ilad_bench.tasks:ILADRelocateBottle-v1"
    assert load_dataset(smoke["path"]).env_id == "ILADRelocateBottle-v1"  # the registered id
    copy = tmp_path / smoke["path"].name
    shutil.copy(smoke["path"], copy)
    shutil.copy(smoke["path"].with_suffix(".json"), copy.with_suffix(".json"))
    out = subprocess.run([sys.executable, "-m", "mani_skill.trajectory.replay_trajectory", "--traj-path", str(copy),
                          "--allow-failure"], capture_output=True, text=True, timeout=600,
                         env={**os.environ, "MS_SKIP_ASSET_DOWNLOAD_PROMPT": "1"})
    assert out.returncode == 0, out.stderr[-2000:]
    assert "Replayed 2 episodes" in out.stdout + out.stderr
