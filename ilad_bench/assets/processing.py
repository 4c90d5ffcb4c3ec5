"""Mesh processing for every object, procedural or imported: watertight repair (or a voxel
remesh when repair fails), upright pose with the base at z = 0 and centred in x-y, mass
properties from the mesh, CoACD convex decomposition, surface samples with normals, thumbnail;
and reading a mesh file (`load_mesh_file`, for imports and the rebuild of imported objects).

Each function here is a pure step (mesh in, result out); caching lives in `ilad_bench.assets.store`.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from ilad_bench.errors import IladBenchError


@dataclass(frozen=True)
class MassProperties:
    """Mass, centre of mass and inertia (about the centre of mass, object frame)."""

    mass_kg: float
    center_of_mass: tuple[float, float, float]
    inertia: tuple[tuple[float, float, float], ...]
    volume_m3: float
    extents: tuple[float, float, float]


# --------------------------------------------------------------------------------------------
# watertight


def _check_nonempty(mesh: trimesh.Trimesh, what: str) -> None:
    if mesh is None or len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise IladBenchError(f"{what}: the mesh is empty (no faces); check the file exports geometry")
    ext = mesh.extents
    if not np.all(np.isfinite(mesh.vertices)):
        raise IladBenchError(f"{what}: the mesh has non-finite vertex coordinates")
    if np.sort(ext)[0] <= 1e-9 * max(float(ext.max()), 1e-12) or float(ext.max()) <= 0:
        raise IladBenchError(f"{what}: the mesh has zero volume (it is flat, extents {np.round(ext, 6).tolist()}); a solid object is needed")


def _is_solid(mesh: trimesh.Trimesh) -> bool:
    return bool(mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0)


def _union_solids(parts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    """Boolean union of watertight parts with manifold3d."""
    import manifold3d as m3d

    mans = []
    for p in parts:
        mm = m3d.Mesh(vert_properties=np.asarray(p.vertices, np.float32), tri_verts=np.asarray(p.faces, np.uint32))
        man = m3d.Manifold(mm)
        if man.status() != m3d.Error.NoError:
            raise ValueError(f"part not manifold: {man.status()}")
        mans.append(man)
    out = m3d.Manifold.batch_boolean(mans, m3d.OpType.Add).to_mesh()
    return trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts), process=True)


def voxel_remesh(mesh: trimesh.Trimesh, resolution: int) -> trimesh.Trimesh:
    """A watertight remesh: voxelise the surface, close small holes morphologically, fill the
    inside and extract the boundary with marching cubes."""
    from scipy import ndimage
    from skimage import measure

    pitch = float(mesh.extents.max()) / resolution
    vox = mesh.voxelized(pitch)
    grid = np.pad(vox.matrix, 4)
    # dilate (closing holes up to ~4 voxels), fill the enclosed inside, erode back
    closed = ndimage.binary_dilation(grid, iterations=2)
    filled = ndimage.binary_fill_holes(closed)
    if filled.sum() <= closed.sum():
        raise IladBenchError("cannot be made watertight: the surface encloses no volume even after closing holes (an open sheet or a very broken mesh); repair it in a mesh editor")
    filled = ndimage.binary_erosion(filled, iterations=2) | (grid & filled)
    smooth = ndimage.gaussian_filter(filled.astype(np.float32), 0.8)
    verts, faces, _, _ = measure.marching_cubes(smooth, 0.5)
    origin = np.asarray(vox.transform[:3, 3]) - 4 * pitch
    verts = verts * pitch + origin
    out = trimesh.Trimesh(verts, faces[:, ::-1], process=True)
    if out.volume < 0:
        out.invert()
    bodies = out.split(only_watertight=True)
    if len(bodies) == 0:
        raise IladBenchError("cannot be made watertight: the voxel remesh produced no closed surface")
    out = max(bodies, key=lambda b: b.volume) if len(bodies) > 1 else bodies[0]
    return out


def make_watertight(mesh: trimesh.Trimesh, resolution: int = 96, what: str = "mesh") -> tuple[trimesh.Trimesh, str]:
    """Return a watertight solid version of `mesh` and how it was obtained
    ("as-is", "repaired", "union", "remeshed"). Raises IladBenchError when impossible."""
    _check_nonempty(mesh, what)
    mesh = mesh.copy()
    mesh.merge_vertices()
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    _check_nonempty(mesh, what)
    bodies = mesh.split(only_watertight=False)
    if len(bodies) == 1 and _is_solid(mesh):
        return mesh, "as-is"
    fixed = []
    for b in bodies:
        trimesh.repair.fix_normals(b)
        if not b.is_watertight:
            trimesh.repair.fill_holes(b)
        if not b.is_watertight:
            b = cap_boundary_loops(b)
        trimesh.repair.fix_normals(b)
        fixed.append(b)
    if all(_is_solid(b) for b in fixed):
        if len(fixed) == 1:
            return fixed[0], "repaired"
        try:
            out = _union_solids(fixed)
            if _is_solid(out):
                return out, "union"
        except (ValueError, RuntimeError):
            pass
    out = voxel_remesh(mesh, resolution)
    if not _is_solid(out):
        raise IladBenchError(f"{what}: cannot be made watertight (the voxel remesh is not closed either)")
    return out, "remeshed"


def cap_boundary_loops(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Close every boundary loop (a missing lid or bottom, a large hole) with a fan of triangles
    around the loop's centroid, oriented like the faces around it."""
    faces = np.asarray(mesh.faces)
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    present = {(int(a), int(b)) for a, b in directed}
    nxt: dict[int, int] = {}
    for a, b in directed:
        if (int(b), int(a)) not in present:
            if int(a) in nxt:  # a non-manifold boundary vertex: leave it to the remesh
                return mesh
            nxt[int(a)] = int(b)
    verts = [np.asarray(mesh.vertices)]
    new_faces = [faces]
    n = len(mesh.vertices)
    seen: set[int] = set()
    for start in list(nxt):
        if start in seen:
            continue
        loop = [start]
        seen.add(start)
        while nxt.get(loop[-1]) is not None and nxt[loop[-1]] != start:
            v = nxt[loop[-1]]
            if v in seen:
                return mesh
            loop.append(v)
            seen.add(v)
        if nxt.get(loop[-1]) != start or len(loop) < 3:
            return mesh
        centre = mesh.vertices[loop].mean(axis=0)
        verts.append(centre[None])
        ring = np.array(loop)
        new_faces.append(np.c_[np.roll(ring, -1), ring, np.full(len(ring), n)])
        n += 1
    out = trimesh.Trimesh(np.concatenate(verts), np.concatenate(new_faces), process=True)
    return out


def normalize_pose(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Translate so the base is at z = 0 and the x-y bounding box is centred on the origin."""
    lo, hi = mesh.bounds
    offset = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    out = mesh.copy()
    out.apply_translation(offset)
    return out


def up_rotation(up: str) -> np.ndarray:
    """4x4 transform taking the given up axis ("z", "y", "-y", "x", ...) to +z."""
    vecs = {"x": [1, 0, 0], "y": [0, 1, 0], "z": [0, 0, 1], "-x": [-1, 0, 0], "-y": [0, -1, 0], "-z": [0, 0, -1]}
    if up not in vecs:
        raise IladBenchError(f"unknown up axis {up!r}; use one of {', '.join(vecs)}")
    return trimesh.geometry.align_vectors(np.array(vecs[up], float), np.array([0.0, 0.0, 1.0]))


#: mesh file formats `load_mesh_file` reads (imports and the rebuild of imported objects)
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".glb", ".gltf", ".off")


def load_mesh_file(path: Path, scale: float = 1.0, up: str = "z") -> trimesh.Trimesh:
    """Load a mesh file as one mesh (scene parts merged, their transforms applied), rotate its up
    axis to +z and scale it to metres."""
    path = Path(path)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise IladBenchError(f"{path}: unsupported mesh format {path.suffix!r}; use one of {', '.join(MESH_SUFFIXES)}")
    try:
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # noqa: BLE001 - the loaders raise many kinds
        raise IladBenchError(f"{path}: could not read the mesh ({type(e).__name__}: {e})") from e
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise IladBenchError(f"{path}: the mesh is empty (no faces); check the file exports geometry")
    mesh = loaded.copy()
    mesh.apply_transform(up_rotation(up))
    if not (scale > 0 and math.isfinite(scale)):
        raise IladBenchError(f"--scale must be a positive number, got {scale}")
    mesh.apply_scale(scale)
    return mesh


# --------------------------------------------------------------------------------------------
# physics, decomposition, samples


def mass_properties(mesh: trimesh.Trimesh, density: float) -> MassProperties:
    """Mass, centre of mass and inertia (about the COM) of a watertight mesh of uniform density."""
    mp = trimesh.triangles.mass_properties(mesh.triangles, density=density)
    inertia = np.asarray(mp["inertia"])  # about the centre of mass, mesh axes
    return MassProperties(
        mass_kg=float(mp["mass"]),
        center_of_mass=tuple(float(v) for v in mp["center_mass"]),  # type: ignore[arg-type]
        inertia=tuple(tuple(float(v) for v in row) for row in inertia),
        volume_m3=float(mp["volume"]),
        extents=tuple(float(v) for v in mesh.extents),  # type: ignore[arg-type]
    )


def convex_decomposition(mesh: trimesh.Trimesh, params: dict[str, Any]) -> list[trimesh.Trimesh]:
    """CoACD (Wei et al. 2022) convex decomposition, called directly."""
    import coacd

    coacd.set_log_level("error")
    cm = coacd.Mesh(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int32))
    parts = coacd.run_coacd(
        cm,
        threshold=float(params["threshold"]),
        max_convex_hull=int(params["max_convex_hull"]),
        preprocess_mode=str(params["preprocess_mode"]),
        resolution=int(params["resolution"]),
        mcts_nodes=int(params["mcts_nodes"]),
        mcts_iterations=int(params["mcts_iterations"]),
        mcts_max_depth=int(params["mcts_depth"]),
        decimate=bool(params["decimate"]),
        max_ch_vertex=int(params["max_ch_vertex"]),
        seed=int(params["seed"]),
    )
    hulls = []
    for verts, faces in parts:
        h = trimesh.Trimesh(np.asarray(verts), np.asarray(faces), process=True)
        if len(h.faces) >= 4 and h.volume != 0:
            hulls.append(h.convex_hull)
    if not hulls:
        raise IladBenchError("CoACD produced no convex hull; the mesh may be degenerate")
    return hulls


def surface_samples(mesh: trimesh.Trimesh, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """`n` area-uniform surface points and their outward face normals (float32)."""
    pts, fidx = trimesh.sample.sample_surface(mesh, n, seed=seed)
    normals = mesh.face_normals[fidx]
    return pts.astype(np.float32), normals.astype(np.float32)


# --------------------------------------------------------------------------------------------
# thumbnail


_PALETTE = np.array([
    [0.90, 0.30, 0.25], [0.25, 0.55, 0.90], [0.30, 0.75, 0.35], [0.95, 0.70, 0.20],
    [0.60, 0.35, 0.80], [0.20, 0.75, 0.75], [0.90, 0.45, 0.70], [0.55, 0.55, 0.25],
])


def draw_mesh(ax: Any, meshes: list[trimesh.Trimesh], colors: list[Any], view: tuple[float, float] = (20.0, -60.0)) -> None:
    """Draw meshes into a matplotlib 3D axis with simple Lambert shading, equal aspect."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    light = np.array([0.4, -0.5, 0.8])
    light /= np.linalg.norm(light)
    allv = np.concatenate([m.vertices for m in meshes])
    for mesh, col in zip(meshes, colors):
        tri = mesh.vertices[mesh.faces]
        shade = 0.35 + 0.65 * np.abs(mesh.face_normals @ light)
        fc = np.clip(np.asarray(col)[None, :3] * shade[:, None], 0, 1)
        ax.add_collection3d(Poly3DCollection(tri, facecolors=fc, edgecolors="none", linewidths=0))
    lo, hi = allv.min(0), allv.max(0)
    c, r = (lo + hi) / 2, float((hi - lo).max()) / 2
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(*view)
    ax.set_axis_off()


#: Bump when the thumbnail drawing changes (part of the thumbnail stage key).
THUMBNAIL_VERSION = 2


def thumbnail_png(visual: trimesh.Trimesh, hulls: list[trimesh.Trimesh], title: str, size_px: int = 200) -> bytes:
    """A two-panel PNG: the visual mesh (grey) and its convex parts (coloured)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(2 * size_px / 100, size_px / 100 + 0.2), dpi=100)
    ax1 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2, projection="3d")
    vis = _decimated(visual, 4000)
    draw_mesh(ax1, [vis], [np.array([0.75, 0.75, 0.78])])
    per_hull = max(60, 2500 // max(len(hulls), 1))
    draw_mesh(ax2, [_decimated(h, per_hull) for h in hulls], [_PALETTE[i % len(_PALETTE)] for i in range(len(hulls))])
    fig.suptitle(title, fontsize=8)
    fig.subplots_adjust(0, 0, 1, 0.92, 0, 0)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _decimated(mesh: trimesh.Trimesh, faces: int) -> trimesh.Trimesh:
    """A lighter copy for drawing only (quadric decimation)."""
    if len(mesh.faces) <= faces:
        return mesh
    return mesh.simplify_quadric_decimation(face_count=faces)
