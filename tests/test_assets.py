"""Object sets: generators, splits, processing, CoACD hulls, the API contract and the cache."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

from ilad_bench import assets
from ilad_bench.assets import processing
from ilad_bench.assets.categories import CATEGORIES, category_spec
from ilad_bench.assets.generators import generate
from ilad_bench.assets.splits import make_manifest, read_manifest
from ilad_bench.assets.store import build_object, effective_params, object_dir, recipes
from ilad_bench.errors import IladBenchError

SEEDS = (1, 7, 23, 101)

#: cheap CoACD settings for tests that are not about decomposition quality
CHEAP_COACD = {"threshold": 0.3, "mcts_iterations": 10, "mcts_nodes": 5, "mcts_depth": 1, "resolution": 500}


def _size_ok(category: str, ext: np.ndarray) -> list[str]:
    """Extents against the issue's ranges; details (lips, buttons, lens, grip, hump) may add a
    bounded amount beyond the main body."""
    s = category_spec(category).size
    x, y, z = ext
    bad = []

    def within(name: str, v: float, lo: float, hi: float) -> None:
        if not lo <= v <= hi:
            bad.append(f"{name}={v:.4f} not in [{lo:.4f}, {hi:.4f}]")

    if category == "bottle":
        within("height", z, *s["height"])
        within("radius", max(x, y) / 2, s["body_radius"][0] - 1e-4, s["body_radius"][1] + 1e-4)
    elif category == "can":
        within("height", z, *s["height"])
        within("radius", max(x, y) / 2, s["radius"][0] - 1e-4, s["radius"][1] + 1.5e-3)
    elif category == "mug":
        within("height", z, s["height"][0], s["height"][1] + 1e-3)
        within("radius", y / 2, s["radius"][0] * 0.78, s["radius"][1] * 1.12)
        if not x > y:
            bad.append("the handle does not stick out in +x")
    elif category == "remote":
        within("length", x, *s["length"])
        within("width", y, s["width"][0] * 0.99, s["width"][1] + 1e-4)
        within("thickness", z, s["thickness"][0], s["thickness"][1] + 0.003 + 1.2 * (x / 2) ** 2)
    elif category == "camera":
        within("width", x, s["width"][0], s["width"][1] + 0.003)
        within("height", z, s["height"][0], s["height"][1] * 1.25 + 0.008)
        within("depth", y, s["depth"][0], s["depth"][1] + 0.075 + 0.025)
    return bad


@pytest.mark.parametrize("category", CATEGORIES)
def test_generators_watertight_and_in_range(category: str) -> None:
    for seed in SEEDS:
        mesh = processing.normalize_pose(generate(category, seed))
        assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0, (category, seed)
        assert not _size_ok(category, mesh.extents), (category, seed, _size_ok(category, mesh.extents))
        assert len(mesh.split(only_watertight=False)) == 1, "one connected solid"


@pytest.mark.parametrize("category", CATEGORIES)
def test_generators_deterministic_and_diverse(category: str) -> None:
    a, b = generate(category, 5), generate(category, 5)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    feats = [np.r_[generate(category, s).extents, generate(category, s).volume ** (1 / 3)] for s in range(6)]
    for i in range(len(feats)):
        for j in range(i):
            rel = np.abs(feats[i] - feats[j]) / np.maximum(feats[i], feats[j])
            assert rel.max() > 0.03, f"{category} seeds {i} and {j} are near-copies"


def test_mug_has_a_real_cavity() -> None:
    for seed in SEEDS:
        mesh = processing.normalize_pose(generate("mug", seed))
        h = mesh.extents[2]
        # the axis of the body (x offset by the handle) at 70 % height is empty space
        body_axis_x = mesh.bounds[0][0] + mesh.extents[1] / 2
        assert not mesh.contains([[body_axis_x, 0.0, 0.7 * h]])[0]
        assert mesh.contains([[body_axis_x, 0.0, 0.003]])[0], "the floor is solid"


def test_splits_deterministic_disjoint_and_sized() -> None:
    for c in CATEGORIES:
        committed = read_manifest(c)
        assert committed == json.loads(json.dumps(make_manifest(c))), f"{c}: committed manifest differs from the root seed"
        spec = category_spec(c)
        train, test = set(assets.object_ids(c, "train", "procedural")), set(assets.object_ids(c, "test", "procedural"))
        assert len(train) == 40 == spec.n_train
        assert len(test) == spec.n_test
        assert not train & test
        assert len({o["seed"] for o in committed["objects"]}) == len(committed["objects"])
    assert [category_spec(c).n_test for c in CATEGORIES] == [36, 24, 19, 36, 39]
    assert make_manifest("can", root_seed=1) != make_manifest("can", root_seed=2)


def _inside_hulls(points: np.ndarray, hull_paths: tuple, tol: float = 1e-4) -> np.ndarray:
    inside = np.zeros(len(points), bool)
    for p in hull_paths:
        h = trimesh.load(p, force="mesh", process=False)
        eq = ConvexHull(h.vertices).equations
        inside |= np.all(points @ eq[:, :3].T + eq[:, 3] <= tol, axis=1)
    return inside


@pytest.fixture(scope="module")
def real_objects() -> list[assets.ObjectAsset]:
    """One bottle and one mug built with the real settings in the shared cache."""
    return assets.load_objects("bottle", object_ids=["bottle-000"]) + assets.load_objects("mug", object_ids=["mug-000"])


def test_coacd_hulls_cover_the_shape(real_objects: list[assets.ObjectAsset]) -> None:
    cap = effective_params()["coacd"]["max_convex_hull"]
    for a in real_objects:
        mesh = trimesh.load(a.visual_mesh, force="mesh", process=False)
        assert 1 <= a.n_hulls <= cap
        # every part of the shape is covered: points just inside the surface are inside the hulls
        with np.load(a.points_file) as d:
            pts = d["points"] - 5e-4 * d["normals"]
        frac = _inside_hulls(pts.astype(np.float64), a.collision_meshes, tol=1e-4).mean()
        assert frac > 0.97, f"{a.object_id}: only {frac:.3f} of points inside the surface are inside the hulls"
        hull_vol = sum(trimesh.load(p, force="mesh").volume for p in a.collision_meshes)
        assert 0.95 < hull_vol / a.volume_m3 < 1.8, (a.object_id, hull_vol / a.volume_m3)
        # mug: the cavity is not filled by the hulls
        if a.category == "mug":
            axis_x = mesh.bounds[0][0] + mesh.extents[1] / 2
            assert not _inside_hulls(np.array([[axis_x, 0.0, 0.8 * mesh.extents[2]]]), a.collision_meshes)[0]


def test_object_asset_contract(real_objects: list[assets.ObjectAsset]) -> None:
    for a in real_objects:
        assert a.source == "procedural" and a.split in ("train", "test")
        mesh = trimesh.load(a.visual_mesh, force="mesh", process=False)
        assert mesh.is_watertight
        assert abs(mesh.bounds[0][2]) < 1e-6, "base at z = 0"
        np.testing.assert_allclose((mesh.bounds[0][:2] + mesh.bounds[1][:2]) / 2, 0.0, atol=1e-6)
        np.testing.assert_allclose(a.extents, mesh.extents, rtol=1e-5)
        assert a.mass_kg == pytest.approx(category_spec(a.category).density * a.volume_m3, rel=1e-6)
        assert a.volume_m3 == pytest.approx(mesh.volume, rel=1e-4)
        assert a.center_of_mass.shape == (3,) and a.inertia.shape == (3, 3)
        np.testing.assert_allclose(a.inertia, a.inertia.T, atol=1e-12)
        assert np.all(np.linalg.eigvalsh(a.inertia) > 0)
        with np.load(a.points_file) as d:
            pts, nrm = d["points"], d["normals"]
        assert pts.dtype == np.float32 and nrm.dtype == np.float32 and pts.shape == nrm.shape and pts.shape[0] >= 2048
        np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-4)
        _, dist, _ = trimesh.proximity.closest_point(mesh, pts[:200])
        assert dist.max() < 1e-4, "samples lie on the surface"
        p1, p2, p3 = a.surface_points(512, seed=1), a.surface_points(512, seed=1), a.surface_points(512, seed=2)
        assert p1.shape == (512, 3)
        np.testing.assert_array_equal(p1, p2)
        assert not np.array_equal(p1, p3)
        assert a.surface_points(10000).shape == (10000, 3)
        assert a.thumbnail is not None and a.thumbnail.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (a.object_dir / "object.json").exists()  # type: ignore[operator]


# --------------------------------------------------------------------------------------------
# cache: hit, invalidation, corruption (in a temporary cache, cheap CoACD)


def test_cache_hit_invalidation_and_corruption(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("ILAD_BENCH_CACHE", str(tmp_path / "cache"))
    r = recipes("bottle", "train")[0]
    params = effective_params(coacd=CHEAP_COACD)
    a, redone = build_object(r, params)
    assert redone == ["mesh", "physics", "hulls", "points", "thumb"]
    assert a.visual_mesh.is_relative_to(tmp_path)
    _, redone = build_object(r, params)
    assert redone == [], "second build is a cache hit"
    # a changed CoACD parameter redoes the hulls (and the thumbnail showing them) only
    params2 = effective_params(coacd={**CHEAP_COACD, "threshold": 0.2})
    _, redone = build_object(r, params2)
    assert redone[0] == "hulls" and "mesh" not in redone and "points" not in redone
    # a corrupted visual mesh is detected and rebuilt; it comes out identical, so the hulls stay
    a.visual_mesh.write_text("garbage")
    _, redone = build_object(r, params2)
    assert "mesh" in redone and "hulls" not in redone
    assert trimesh.load(a.visual_mesh, force="mesh").is_watertight
    # a corrupted hull file / points file is rebuilt
    b, _ = build_object(r, params2)
    b.collision_meshes[0].write_bytes(b"\0\0")
    b.points_file.write_bytes(b"xx")
    _, redone = build_object(r, params2)
    assert "hulls" in redone and "points" in redone and "mesh" not in redone
    # a corrupted object.json rebuilds everything
    (object_dir("bottle", r.object_id) / "object.json").write_text("{not json")
    _, redone = build_object(r, params2)
    assert "mesh" in redone and "hulls" in redone


def test_load_objects_errors_and_no_build(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("ILAD_BENCH_CACHE", str(tmp_path / "cache"))
    with pytest.raises(IladBenchError, match="known categories: bottle, camera, can, mug, remote"):
        assets.load_objects("teapot")
    with pytest.raises(IladBenchError, match="known categories:"):
        assets.object_ids("teapot")
    with pytest.raises(IladBenchError, match="unknown object id.*remote-999.*remote-000"):
        assets.load_objects("remote", object_ids=["remote-999"])
    with pytest.raises(IladBenchError, match="unknown split"):
        assets.object_ids("remote", "validation")
    with pytest.raises(IladBenchError, match="not built"):
        assets.load_objects("remote", object_ids=["remote-001"], build=False)
    built = assets.load_objects("remote", object_ids=["remote-001", "remote-000"])
    assert [a.object_id for a in built] == ["remote-001", "remote-000"]
    again = assets.load_objects("remote", object_ids=["remote-000"], build=False)
    assert again[0].visual_mesh == built[1].visual_mesh


def test_build_batch_reports_failures_and_goes_on(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("ILAD_BENCH_CACHE", str(tmp_path / "cache"))
    from ilad_bench.assets.store import Recipe, build_many

    good = recipes("remote", "train")[:2]
    bad = Recipe("remote-broken", "remote", "train", "import", {"kind": "file", "file": "sources/missing.obj", "sha256": "0", "scale": 1.0, "up": "z"})
    ok, failures, _ = build_many([good[0], bad, good[1]], effective_params(coacd=CHEAP_COACD), workers=2, thumbnail=False)
    assert set(ok) == {good[0].object_id, good[1].object_id}
    assert "remote-broken" in failures and "source file" in failures["remote-broken"]
