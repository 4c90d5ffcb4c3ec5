"""Importing real meshes: broken inputs the tests build themselves (holes, several bodies, mm
units, y-up, GLB scenes), every bad-input error, ShapeNet layout, and the CLI."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from ilad_bench import assets
from ilad_bench.assets import processing
from ilad_bench.assets.importing import guess_scale, import_mesh, import_shapenet, orientation_hint
from ilad_bench.commands import assets as assets_cli
from ilad_bench.errors import IladBenchError


@pytest.fixture()
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A fresh, temporary asset cache."""
    c = tmp_path / "cache"
    monkeypatch.setenv("ILAD_BENCH_CACHE", str(c))
    return c


def _cylinder(h: float, r: float) -> trimesh.Trimesh:
    m = trimesh.creation.cylinder(radius=r, height=h, sections=32)
    m.apply_translation([0.0, 0.0, h / 2])
    return m


def test_mesh_with_holes_mm_units_is_repaired_and_scaled(cache: Path, tmp_path: Path) -> None:
    m = _cylinder(120.0, 33.0)  # a can in millimetres
    keep = np.ones(len(m.faces), bool)
    keep[[0, 5, 40]] = False  # punch holes
    holed = trimesh.Trimesh(m.vertices, m.faces[keep], process=False)
    assert not holed.is_watertight
    f = tmp_path / "holed_can.stl"
    holed.export(f)
    res = import_mesh(f, "can")
    assert "mm" in res.scale_note and res.scale == pytest.approx(0.001)
    assert "warning" not in res.scale_note
    a = res.asset
    assert a.source == "import" and a.object_id == "can-holed_can"
    vis = trimesh.load(a.visual_mesh, force="mesh")
    assert vis.is_watertight
    assert a.extents[2] == pytest.approx(0.12, rel=0.03)
    assert a.volume_m3 == pytest.approx(np.pi * 0.033**2 * 0.12, rel=0.08)
    assert abs(vis.bounds[0][2]) < 1e-6
    # loadable by id and listed in its split
    assert a.object_id in assets.object_ids("can", "train")
    loaded = assets.load_objects("can", object_ids=[a.object_id])[0]
    assert loaded.visual_mesh == a.visual_mesh and loaded.n_hulls >= 1


def test_several_bodies_y_up_glb(cache: Path, tmp_path: Path) -> None:
    # a bottle-ish object, y-up, as two overlapping parts in a GLB scene: body and neck
    body = trimesh.creation.cylinder(radius=0.035, height=0.16, sections=32)
    neck = trimesh.creation.cylinder(radius=0.012, height=0.08, sections=24)
    neck.apply_translation([0.0, 0.0, 0.1])
    rot = trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0])  # z-up -> y-up
    scene = trimesh.Scene()
    scene.add_geometry(body.copy().apply_transform(rot), node_name="body")
    scene.add_geometry(neck.copy().apply_transform(rot), node_name="neck")
    f = tmp_path / "twoparts.glb"
    scene.export(f)
    res = import_mesh(f, "bottle", name="Two Parts", up="y", scale=1.0)
    a = res.asset
    assert a.object_id == "bottle-two-parts"
    assert res.watertight_method in ("union", "remeshed")
    vis = trimesh.load(a.visual_mesh, force="mesh")
    assert vis.is_watertight and len(vis.split(only_watertight=False)) == 1
    assert a.extents[2] == pytest.approx(0.22, rel=0.03), "y-up turned upright"
    assert a.extents[0] == pytest.approx(0.07, rel=0.05)
    expected = np.pi * 0.035**2 * 0.16 + np.pi * 0.012**2 * (0.14 - 0.08)
    assert a.volume_m3 == pytest.approx(expected, rel=0.05), "overlap counted once"


def test_missing_lid_is_capped_and_voxel_remesh_closes_holes(cache: Path, tmp_path: Path) -> None:
    m = _cylinder(0.12, 0.033)
    open_top = trimesh.Trimesh(m.vertices, m.faces[m.face_normals[:, 2] < 0.9], process=False)
    assert not open_top.is_watertight
    f = tmp_path / "open_can.obj"
    open_top.export(f)
    a = import_mesh(f, "can", scale=1.0).asset
    assert trimesh.load(a.visual_mesh, force="mesh").is_watertight
    assert a.volume_m3 == pytest.approx(m.volume, rel=0.02)
    # the robust fallback on its own: a voxel remesh of a mesh with holes is a closed solid
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    keep = np.ones(len(ball.faces), bool)
    keep[::37] = False
    holed = trimesh.Trimesh(ball.vertices, ball.faces[keep], process=False)
    assert not holed.is_watertight
    rem = processing.voxel_remesh(holed, 48)
    assert rem.is_watertight and rem.volume == pytest.approx(ball.volume, rel=0.1)


def test_guess_scale_units() -> None:
    assert guess_scale(230.0, "bottle")[0] == pytest.approx(0.001)
    assert guess_scale(23.0, "bottle")[0] == pytest.approx(0.01)
    assert guess_scale(0.23, "bottle")[0] == pytest.approx(1.0)
    assert guess_scale(9.0, "bottle")[0] == pytest.approx(0.0254)


def test_orientation_hint() -> None:
    assert "not standing" in orientation_hint("bottle", np.array([0.2, 0.06, 0.06]))
    assert orientation_hint("bottle", np.array([0.06, 0.06, 0.2])) == ""
    assert "not lying flat" in orientation_hint("remote", np.array([0.04, 0.02, 0.17]))
    assert orientation_hint("remote", np.array([0.17, 0.04, 0.02])) == ""


def test_bad_meshes_are_rejected_with_the_reason(cache: Path, tmp_path: Path) -> None:
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing here\nv 0 0 0\nv 1 0 0\n")
    with pytest.raises(IladBenchError, match="empty"):
        import_mesh(empty, "mug")
    flat = tmp_path / "flat.stl"
    trimesh.Trimesh([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0]], [[0, 1, 2], [1, 3, 2]]).export(flat)
    with pytest.raises(IladBenchError, match="zero volume"):
        import_mesh(flat, "mug", scale=1.0)
    # a sparse soup of loose triangles: not flat, but it encloses nothing
    rng = np.random.default_rng(0)
    centres = rng.uniform(0, 0.2, (6, 3))
    verts = np.concatenate([c + rng.normal(0, 0.005, (3, 3)) for c in centres])
    soup = tmp_path / "soup.ply"
    trimesh.Trimesh(verts, np.arange(18).reshape(6, 3)).export(soup)
    with pytest.raises(IladBenchError, match="cannot be made watertight"):
        import_mesh(soup, "remote", scale=1.0)
    with pytest.raises(IladBenchError, match="does not exist"):
        import_mesh(tmp_path / "nope.obj", "mug")
    bad_fmt = tmp_path / "mesh.xyz"
    bad_fmt.write_text("1 2 3\n")
    with pytest.raises(IladBenchError, match="unsupported mesh format"):
        import_mesh(bad_fmt, "mug")
    with pytest.raises(IladBenchError, match="known categories: bottle, camera, can, mug, remote"):
        import_mesh(flat, "teapot")
    assert assets.object_ids("mug", "all", "import") == [], "nothing registered by failed imports"


def _fake_shapenet(root: Path, synset: str, n: int) -> None:
    for i in range(n):
        d = root / synset / f"model{i:04d}abcdef" / "models"
        d.mkdir(parents=True)
        m = trimesh.creation.cylinder(radius=0.3 + 0.05 * i, height=0.9, sections=24)  # unit-normalised, y-up
        m.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
        m.export(d / "model_normalized.obj")


def test_shapenet_import_and_missing_synsets(cache: Path, tmp_path: Path) -> None:
    root = tmp_path / "ShapeNetCore.v2"
    _fake_shapenet(root, "02946921", 2)  # can
    with pytest.raises(IladBenchError, match=r"bottle \(02876657\).*remote \(04074963\).*mug \(03797390\).*camera \(02942699\)"):
        import_shapenet(root)
    with pytest.raises(IladBenchError, match="not a folder"):
        import_shapenet(tmp_path / "missing")
    ok, failures = import_shapenet(root, ["can"])
    assert not failures and len(ok) == 2
    ids = assets.object_ids("can", "all", "shapenet")
    assert sorted(ids) == sorted(ok)
    for a in assets.load_objects("can", object_ids=ids):
        assert a.source == "shapenet" and a.split == "train"
        assert a.extents[2] > a.extents[0], "y-up ShapeNet model stands upright"
        assert 0.08 < a.extents.max() < 0.16, "scaled to a can's size"


def test_cli_import_list_preview(cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "box.obj"
    trimesh.creation.box([0.15, 0.045, 0.02]).export(f)
    assert assets_cli.main(["import-mesh", str(f), "--category", "remote", "--name", "tv"]) == 0
    out = capsys.readouterr().out
    assert "units guessed as m" in out and "imported remote-tv" in out
    assert assets_cli.main(["list", "--category", "remote", "--source", "import", "--format", "csv"]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert len(rows) == 1 and rows[0]["object_id"] == "remote-tv"
    for col in ("category", "split", "source", "height_m", "width_m", "depth_m", "volume_m3", "mass_kg", "n_hulls", "watertight", "visual_mesh"):
        assert rows[0][col] != ""
    assert float(rows[0]["width_m"]) == pytest.approx(0.15, rel=1e-3)
    assert all(Path(p).exists() for p in rows[0]["collision_meshes"].split(";"))
    assert assets_cli.main(["list", "--category", "remote", "--source", "import", "--format", "json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data[0]["n_hulls"] == len(data[0]["collision_meshes"])
    assert assets_cli.main(["list", "--category", "remote", "--source", "import"]) == 0
    assert "remote-tv" in capsys.readouterr().out
    png = tmp_path / "sheet.png"
    assert assets_cli.main(["preview", "--category", "remote", "--source", "import", "--out", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(IladBenchError, match="known categories:"):
        assets_cli.main(["list", "--category", "teapot"])
    with pytest.raises(IladBenchError, match="no remote objects"):
        assets_cli.main(["preview", "--category", "remote", "--source", "shapenet", "--out", str(png)])


def test_cli_build_reports_and_counts(cache: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert assets_cli.main(["build", "--category", "remote", "--split", "test", "--limit", "1", "--workers", "1"]) == 0
    assert "built 1/1 objects" in capsys.readouterr().out
    assert len(list(cache.glob("remote/*/object.json"))) == 1
    assert assets_cli.main(["build", "--category", "remote", "--split", "test", "--limit", "1"]) == 0
    assert "0 (re)built, 1 from cache" in capsys.readouterr().out
    with pytest.raises(IladBenchError, match="known categories:"):
        assets_cli.main(["build", "--category", "teapot"])


# --------------------------------------------------------------------------------------------
# import checks (issue 13): size/mass range, up axis, re-import, paths, nothing left behind


def _box(path: Path, extents: list[float]) -> Path:
    trimesh.creation.box(extents).export(path)
    return path


def _nothing_written(cache: Path) -> None:
    assert not cache.exists(), f"a refused import wrote {sorted(str(p.relative_to(cache)) for p in cache.rglob('*'))}"


def test_category_range_from_the_spec() -> None:
    from ilad_bench.assets.importing import MIN_FILL, category_range

    r = category_range("can")  # height 0.08-0.16, radius 0.025-0.045, density 350
    assert r.largest_extent == pytest.approx((0.08, 0.16))
    assert r.mass == pytest.approx((350 * MIN_FILL * 0.08 * 0.05 * 0.05, 350 * 0.16 * 0.09 * 0.09))
    cam = category_range("camera")  # width 0.09-0.14, height 0.055-0.09, depth 0.03-0.05
    assert cam.largest_extent == pytest.approx((0.09, 0.14))
    assert cam.mass == pytest.approx((550 * MIN_FILL * 0.09 * 0.055 * 0.03, 550 * 0.14 * 0.09 * 0.05))


def test_huge_cube_is_refused_and_nothing_is_written(cache: Path, tmp_path: Path) -> None:
    f = _box(tmp_path / "huge.obj", [5000.0, 5000.0, 5000.0])
    # units guessed as mm -> a 5 m, 43,750 kg can
    with pytest.raises(IladBenchError, match=r"^can-huge: largest extent 5 m is 31.2x above the can range 0.08-0.16 m; "
                                             r"mass 43,750 kg is 96,45.x above the can range 0.007-0.454 kg "
                                             r"\(assets/categories.toml\), more than a factor of 2 outside; "
                                             r"check the units: --scale 2.4e-05 makes .*--force") as e:
        import_mesh(f, "can")
    assert "\n" not in str(e.value)
    with pytest.raises(IladBenchError, match=r"largest extent 5,000 m is 31,250x above .*mass 4.38e\+13 kg .*--scale 2.4e-05"):
        import_mesh(f, "can", scale=1.0)  # 5 km
    _nothing_written(cache)
    res = import_mesh(f, "can", scale=1e-4, force=True)  # 0.5 m: still far out, imported because forced
    assert any("imported anyway (--force)" in w for w in res.warnings)
    assert res.asset.extents.max() == pytest.approx(0.5, rel=1e-3)
    assert json.loads((cache / "imported.json").read_text())["can-huge"]["warnings"] == list(res.warnings[:2])


def test_tiny_duck_in_inches_is_refused_and_near_misses_warn(cache: Path, tmp_path: Path) -> None:
    # a y-up, duck-sized glTF in inches: guessed as inches -> 4.2 cm, below a camera's 9-14 cm
    duck = _box(tmp_path / "duck.glb", [1.65, 1.6, 1.0])
    with pytest.raises(IladBenchError, match=r"^camera-duck: largest extent 0.0419 m is 2.15x below the camera range "
                                             r"0.09-0.14 m .*--scale 0.0727 makes its largest extent 0.12 m"):
        import_mesh(duck, "camera")
    tiny = _box(tmp_path / "tiny.stl", [0.02, 0.02, 0.02])
    with pytest.raises(IladBenchError, match=r"camera-tiny: largest extent 0.02 m is 4.5x below"):
        import_mesh(tiny, "camera", scale=1.0)
    _nothing_written(cache)
    # within a factor of 2: imported with a warning
    small = _box(tmp_path / "small.stl", [0.07, 0.04, 0.05])
    res = import_mesh(small, "camera", scale=1.0)
    assert res.warnings == ("warning: camera-small: largest extent 0.07 m is 1.29x below the camera range 0.09-0.14 m "
                            "(assets/categories.toml); check --scale and --category",)
    assert res.scale_note.endswith(res.warnings[0])
    # size in range, mass not: a solid 16 cm block is no can
    block = _box(tmp_path / "block.stl", [0.16, 0.16, 0.16])
    with pytest.raises(IladBenchError, match=r"can-block: mass 1.43 kg is 3.16x above the can range 0.007-0.454 kg .*"
                                             r"check the mesh .*--force"):
        import_mesh(block, "can", scale=1.0)


def test_up_axis_detection(cache: Path, tmp_path: Path) -> None:
    yup = [0.07, 0.22, 0.06]  # a bottle lying along y (as a y-up file stores an upright one)
    res = import_mesh(_box(tmp_path / "ybottle.glb", yup), "bottle")  # glTF: y-up by spec
    assert res.up == "y" and res.asset.extents[2] == pytest.approx(0.22, rel=1e-3)
    assert any(w.startswith("warning: up axis y (rotated to z-up): .glb files are y-up by the glTF spec") for w in res.warnings)
    res = import_mesh(_box(tmp_path / "ybottle2.obj", yup), "bottle")  # OBJ: proportions say y-up
    assert res.up == "y" and res.asset.extents[2] == pytest.approx(0.22, rel=1e-3)
    assert any("up axis y (rotated to z-up): .obj files are often y-up" in w for w in res.warnings)
    # z-up OBJ / STL of the same bottle: left alone, no warning
    for name in ("zbottle.obj", "zbottle1.stl"):
        res = import_mesh(_box(tmp_path / name, [0.07, 0.06, 0.22]), "bottle")
        assert res.up == "z" and res.warnings == () and res.asset.extents[2] == pytest.approx(0.22, rel=1e-3)
    # a GLB written z-up against the spec: its proportions keep it z-up (with a warning)
    res = import_mesh(_box(tmp_path / "zbottle3.glb", [0.07, 0.06, 0.22]), "bottle")
    assert res.up == "z" and any("up axis kept z although .glb files are y-up" in w for w in res.warnings)
    # --up given: no detection; a y-up file read z-up lies down and says so
    res = import_mesh(tmp_path / "ybottle.glb", "bottle", name="forced-z", up="z")
    assert res.up == "z" and res.asset.extents[2] == pytest.approx(0.06, rel=1e-3)
    assert res.warnings == ("warning: this bottle is not standing (height 0.060 m < width 0.220 m); check --up",)
    # a cube gives no hint: OBJ stays z-up
    assert import_mesh(_box(tmp_path / "cube.obj", [0.1, 0.1, 0.1]), "can").up == "z"
    with pytest.raises(IladBenchError, match="unknown up axis 'w'"):
        import_mesh(tmp_path / "cube.obj", "can", name="other", up="w")


def test_reimport_needs_replace(cache: Path, tmp_path: Path) -> None:
    f = _box(tmp_path / "tin.stl", [0.07, 0.07, 0.12])
    first = import_mesh(f, "can")
    assert not first.replaced
    with pytest.raises(IladBenchError, match=r"^object can-tin already exists \(import of .*tin.stl, split train\); "
                                             r"pass --replace to replace it, or --name to import under another name$"):
        import_mesh(_box(tmp_path / "other.stl", [0.06, 0.06, 0.1]), "can", name="tin")
    assert assets.load_objects("can", object_ids=["can-tin"])[0].extents[2] == pytest.approx(0.12, rel=1e-3), "kept"
    res = import_mesh(tmp_path / "other.stl", "can", name="tin", split="test", replace=True)
    assert res.replaced and res.asset.extents[2] == pytest.approx(0.1, rel=1e-3)
    assert assets.object_ids("can", "all", "import") == ["can-tin"]
    assert assets.load_objects("can", object_ids=["can-tin"])[0].split == "test"


def test_bad_paths_and_scales_leave_nothing(cache: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    folder = tmp_path / "meshes.obj"
    folder.mkdir()
    with pytest.raises(IladBenchError, match=r"mesh file .*meshes.obj is a directory"):
        import_mesh(folder, "can")
    with pytest.raises(IladBenchError, match=r"mesh file .*missing.obj does not exist"):
        import_mesh(tmp_path / "missing.obj", "can")
    f = _box(tmp_path / "tin.stl", [0.07, 0.07, 0.12])
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(IladBenchError, match=r"--scale must be a positive number \(metres per file unit\)"):
            import_mesh(f, "can", scale=bad)
    _nothing_written(cache)
    # a build that fails after the checks removes what it wrote
    from ilad_bench.assets import importing

    def boom(recipe: object) -> None:
        (importing.object_dir("can", "can-tin") / "visual.obj").parent.mkdir(parents=True, exist_ok=True)
        (importing.object_dir("can", "can-tin") / ".lock").write_text("")
        raise IladBenchError("CoACD crashed")

    monkeypatch.setattr(importing, "build_object", boom)
    with pytest.raises(IladBenchError, match="CoACD crashed"):
        import_mesh(f, "can")
    _nothing_written(cache)


def test_cli_import_checks(cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = _box(tmp_path / "big.stl", [0.5, 0.5, 0.5])
    with pytest.raises(IladBenchError, match=r"can-big: largest extent 0.5 m is 3.12x above .*--force"):
        assets_cli.main(["import-mesh", str(f), "--category", "can", "--scale", "1"])
    with pytest.raises(IladBenchError, match="--scale must be a positive number"):
        assets_cli.main(["import-mesh", str(f), "--category", "can", "--scale", "0"])
    _nothing_written(cache)
    assert assets_cli.main(["import-mesh", str(f), "--category", "can", "--scale", "1", "--force"]) == 0
    out = capsys.readouterr().out
    assert "imported anyway (--force)" in out and "imported can-big (train, up z)" in out
    with pytest.raises(IladBenchError, match="object can-big already exists"):
        assets_cli.main(["import-mesh", str(f), "--category", "can", "--scale", "0.3"])
    g = _box(tmp_path / "big.glb", [0.07, 0.12, 0.07])
    assert assets_cli.main(["import-mesh", str(g), "--category", "can", "--replace", "--up", "y"]) == 0
    out = capsys.readouterr().out
    assert "replaced can-big (train, up y)" in out and "warning" not in out


def test_shapenet_reimport_is_a_noop_and_changes_need_replace(cache: Path, tmp_path: Path) -> None:
    root = tmp_path / "ShapeNetCore.v2"
    _fake_shapenet(root, "02946921", 1)  # can
    ok, failures = import_shapenet(root, ["can"])
    assert not failures and len(ok) == 1
    (oid,) = ok
    ok2, failures = import_shapenet(root, ["can"])  # same models again: fine
    assert not failures and list(ok2) == [oid]
    model = next(root.rglob("model_normalized.obj"))
    trimesh.creation.cylinder(radius=0.25, height=0.9, sections=24).apply_transform(
        trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0])).export(model)
    ok3, failures = import_shapenet(root, ["can"])
    assert not ok3 and "already exists" in failures[oid] and "--replace" in failures[oid]
    assert len(list((cache / "sources").iterdir())) == 1, "no copy of the refused model kept"
    ok4, failures = import_shapenet(root, ["can"], replace=True)
    assert not failures and list(ok4) == [oid]
