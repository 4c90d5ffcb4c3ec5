"""Grasp affordance: hand kinematics, energy terms, synthesis, SAPIEN validation, GraspCVAE."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from ilad_bench.demos.energy import ObjectSDF, force_closure_residual, grasp_energy
from ilad_bench.demos.hand_model import (
    KEYPOINT_LINKS,
    float_qpos_to_wrist,
    hand_model,
    wrist_to_float_qpos,
)
from ilad_bench.demos.synthesis import Grasps, SynthesisConfig, flat_poses, initial_poses, synthesize


@pytest.fixture(scope="module")
def hand():
    return hand_model()


@pytest.fixture(scope="module")
def can_sdf():
    """A 7 cm wide, 20 cm tall cylinder standing on z = 0."""
    m = trimesh.creation.cylinder(radius=0.035, height=0.2)
    m.apply_translation([0, 0, 0.1])
    return ObjectSDF(np.asarray(m.vertices), np.asarray(m.faces))


def _pose(b: int, x: float = 0.0, z: float = 0.1):
    return torch.tensor([[x, 0.0, z]]).repeat(b, 1), torch.eye(3).expand(b, 3, 3).clone(), torch.zeros(b, 16)


def test_sdf_sign_and_distance(can_sdf):
    d, n = can_sdf.query(torch.tensor([[0.0, 0.0, 0.1], [0.1, 0.0, 0.1], [1.0, 0.0, 0.1]]))
    assert d[0] < -0.02  # inside
    assert d[1] == pytest.approx(0.065, abs=0.005)
    assert d[2] == pytest.approx(0.965, abs=0.01)  # beyond the grid: still the distance
    assert n[1, 0] > 0.9  # outward normal


def test_fk_matches_sapien_floating_hand(hand):
    import sapien

    from ilad_bench.tasks.agents.floating_allegro import floating_allegro_urdf

    scene = sapien.Scene()
    loader = scene.create_urdf_loader()
    loader.fix_root_link = True
    robot = loader.load(str(floating_allegro_urdf()))
    links = {link.name: link for link in robot.get_links()}
    q22 = torch.rand(3, 22, generator=torch.Generator().manual_seed(0)) * 0.8 - 0.4
    wp, wr, q = float_qpos_to_wrist(q22)
    kp = hand.keypoints(hand.link_transforms(wp, wr, q))
    for i in range(3):
        robot.set_qpos(q22[i].numpy())
        sim = np.stack([links[n].entity_pose.p for n in KEYPOINT_LINKS])
        np.testing.assert_allclose(sim, kp[i].numpy(), atol=1e-5)
    np.testing.assert_allclose(wrist_to_float_qpos(wp, wr, q).numpy(), q22.numpy(), atol=1e-5)


def test_hand_inside_object_penetrates(hand, can_sdf):
    inside = grasp_energy(hand, can_sdf, *_pose(1, x=0.0))
    away = grasp_energy(hand, can_sdf, *_pose(1, x=-0.5))
    assert float(inside["pen"]) > 0.5
    assert float(away["pen"]) == 0.0


def test_open_hand_far_away_has_large_contact_distance(hand, can_sdf):
    far = grasp_energy(hand, can_sdf, *_pose(1, x=-0.5))
    assert float(far["dis"]) > 4 * 0.3  # four finger pads, each > 30 cm from the surface


def test_force_closure_residual():
    c = torch.tensor([[[0.05, 0, 0], [-0.05, 0, 0]]])
    opposing = force_closure_residual(c, torch.tensor([[[1.0, 0, 0], [-1.0, 0, 0]]]), torch.zeros(3))
    same_side = force_closure_residual(c, torch.tensor([[[1.0, 0, 0], [1.0, 0, 0]]]), torch.zeros(3))
    assert float(opposing) < 1e-6
    assert float(same_side) > 1.5


def test_self_penetration_and_joint_limits(hand, can_sdf):
    wp, wr, q = _pose(2, x=-0.5)
    q[1] = hand.upper.clone()
    q[1, 12] = hand.upper[12]  # thumb rotated in and every finger curled: fingers collide
    q[1, 13:] = hand.upper[13:]
    e = grasp_energy(hand, can_sdf, wp, wr, q)
    over = grasp_energy(hand, can_sdf, wp, wr, q + 0.3)
    assert float(e["spen"][1]) > float(e["spen"][0])
    assert float(over["joint"][1]) == pytest.approx(16 * 0.3, rel=1e-4)


def test_initial_poses_face_the_object(hand, can_sdf):
    cfg = SynthesisConfig(batch=32)
    wp, wr, q = initial_poses(hand, can_sdf, cfg, torch.Generator().manual_seed(0))
    tf = hand.link_transforms(wp, wr, q)
    to_obj = torch.nn.functional.normalize(can_sdf.center - hand.palm_face(tf), dim=-1)
    assert float((hand.palm_normal(wr) * to_obj).sum(-1).min()) > 0.3
    assert float(can_sdf.query(hand.palm_face(tf))[0].min()) > 0.0  # all start outside
    spread = torch.cdist(wp, wp).mean()
    assert float(spread) > 0.08  # spread around the object


def test_flat_resting_poses_are_approached_from_above(hand):
    """`SynthesisConfig.flat_top_fraction`: a 2 cm thick remote-like box lying on its face is
    flat (its height along the up axis is below `flat_height`) and every start comes from above
    (palm normal pointing down); standing on its end it is not flat and most starts come from the
    side (`top_fraction`)."""
    m = trimesh.creation.box(extents=[0.18, 0.05, 0.02])
    sdf = ObjectSDF(np.asarray(m.vertices), np.asarray(m.faces))
    lying, standing = torch.tensor([[0.0, 0.0, 1.0]]), torch.tensor([[1.0, 0.0, 0.0]])
    assert flat_poses(sdf, torch.cat([lying, standing]), 0.04).tolist() == [True, False]
    assert flat_poses(sdf, lying, 0.015).tolist() == [False]  # 2 cm is not below 1.5 cm
    from ilad_bench.tasks.oracle import OracleConfig

    # the same threshold as the oracle's choice of a top grasp (its docstring says so)
    assert SynthesisConfig().flat_height == OracleConfig().flat_thickness
    cfg = SynthesisConfig(batch=64)
    for up, top_share in ((lying, (1.0, 1.0)), (standing, (0.05, 0.5))):
        wp, wr, q = initial_poses(hand, sdf, cfg, torch.Generator().manual_seed(0), up.expand(64, 3))
        from_above = (hand.palm_normal(wr) @ up[0]) < -0.8  # elevation >= 1.2 rad: cos < -0.93
        assert top_share[0] <= float(from_above.float().mean()) <= top_share[1]


def test_synthesis_lowers_energy_and_passes(hand, can_sdf):
    cfg = SynthesisConfig(batch=8, steps=80)
    gen = torch.Generator().manual_seed(cfg.seed)
    e0 = grasp_energy(hand, can_sdf, *initial_poses(hand, can_sdf, cfg, gen))["total"]
    grasps, ok = synthesize(hand, can_sdf, cfg)
    assert len(grasps) == 8 and ok.shape == (8,)
    assert np.median(grasps.energy) < 0.5 * float(e0.median())
    assert ok.sum() >= 2


@pytest.fixture(scope="module")
def bottle():
    from ilad_bench.assets import load_objects, object_ids

    return load_objects("bottle", object_ids=object_ids("bottle", "train")[:1])[0]


def test_validation_rejects_a_hand_that_holds_nothing(bottle):
    from ilad_bench.demos.validate import ValidationConfig, validate_grasps

    wp, wr, q = _pose(1, x=-0.4)
    far = Grasps(wp.numpy(), wr.numpy(), q.numpy(), np.zeros(1, np.float32))
    valid, disp = validate_grasps(bottle, far, ValidationConfig(hold_s=0.3))
    assert not valid[0] and disp[0] > 0.02


def test_library_grasps_are_valid_and_diverse(bottle):
    """A synthesized-and-validated grasp holds the object (re-checked) and grasps spread out."""
    from ilad_bench.demos.library import object_grasps
    from ilad_bench.demos.validate import ValidationConfig, validate_grasps

    syn = SynthesisConfig(batch=32, steps=150)
    val = ValidationConfig(batch=12)
    og = object_grasps(bottle, syn, val, rest_index=0)
    s = og.summary()
    assert s["candidates"] == 32 and s["valid"] >= 2, s
    assert s["diversity_m"] > 0.01
    again, _ = validate_grasps(bottle, og.grasps.subset(np.arange(min(2, s["valid"]))), val)
    assert again.all()
    assert object_grasps(bottle, syn, val, rest_index=0).path == og.path  # cached


def test_cvae_sample_shapes_and_training_lowers_loss(hand, can_sdf):
    from ilad_bench.demos.cvae import CVAEConfig, GraspCVAE, GraspData, cvae_loss, grasps_to_vectors, train_cvae

    grasps, ok = synthesize(hand, can_sdf, SynthesisConfig(batch=12, steps=40))
    center = can_sdf.center.numpy()
    pts = torch.as_tensor(can_sdf.surface[:256] - can_sdf.center)
    data = GraspData([pts], [grasps_to_vectors(grasps, center)], "test")
    cfg = CVAEConfig(num_points=256, pointnet=(32, 64), hidden=(64, 64), latent=8, epochs=30, batch=12)
    model = GraspCVAE(cfg)
    assert model.sample(pts, 5).shape == (5, 25)
    torch.manual_seed(0)
    with torch.no_grad():
        before = float(cvae_loss(model, hand, data.vectors[0], pts[None].expand(12, -1, -1))["total"])
    trained, hist = train_cvae(data, cfg, hand)
    assert hist[-1] < 0.8 * hist[0]
    torch.manual_seed(0)
    with torch.no_grad():
        after = float(cvae_loss(trained, hand, data.vectors[0], pts[None].expand(12, -1, -1))["total"])
    assert after < before


def test_retargeting_recovers_a_known_grasp(hand, can_sdf):
    from ilad_bench.demos.retarget import RetargetConfig, allegro_to_mano, retarget

    grasps, ok = synthesize(hand, can_sdf, SynthesisConfig(batch=4, steps=60))
    g = grasps.subset(np.array([0]))
    human = allegro_to_mano(hand, torch.as_tensor(g.wrist_pos), torch.as_tensor(g.wrist_rot), torch.as_tensor(g.qpos))[0]
    got, rms = retarget(hand, human, RetargetConfig(restarts=32, steps=200))
    assert rms < 0.01
    assert np.linalg.norm(got.wrist_pos[0] - g.wrist_pos[0]) < 0.015
    tf_true = hand.link_transforms(torch.as_tensor(g.wrist_pos), torch.as_tensor(g.wrist_rot), torch.as_tensor(g.qpos))
    tf_got = hand.link_transforms(torch.as_tensor(got.wrist_pos), torch.as_tensor(got.wrist_rot), torch.as_tensor(got.qpos))
    tips = (hand.contact_points(tf_true) - hand.contact_points(tf_got)).norm(dim=-1)
    assert float(tips.max()) < 0.015


def test_retarget_rejects_bad_keypoints(hand):
    from ilad_bench.demos.retarget import retarget
    from ilad_bench.errors import IladBenchError

    with pytest.raises(IladBenchError, match="21, 3"):
        retarget(hand, np.zeros((20, 3)))
