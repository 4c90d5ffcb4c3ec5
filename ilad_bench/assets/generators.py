"""Procedural object generators, one per category.

ShapeNet (used by the paper, ILAD Sec. 5.1) cannot be redistributed, so each category has a
generator that draws its shape parameters from a seed and builds a watertight solid with
manifold3d (revolved profiles, hulls of spheres, booleans). Output is in metres, upright (+z),
base near z = 0; the processing pipeline normalises the pose exactly afterwards.
"""

from __future__ import annotations

import math
from typing import Callable

import manifold3d as m3d
import numpy as np
import trimesh

from ilad_bench.assets.categories import CategorySpec, category_spec, check_category

#: Bump when a generator changes its output: it is part of every procedural object's cache key.
GENERATOR_VERSION = 3

_SEGMENTS = 64


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _to_trimesh(man: m3d.Manifold) -> trimesh.Trimesh:
    mesh = man.to_mesh()
    verts = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    faces = np.asarray(mesh.tri_verts, dtype=np.int64)
    return trimesh.Trimesh(verts, faces, process=True)


def _revolve(profile: list[tuple[float, float]], segments: int = _SEGMENTS) -> m3d.Manifold:
    """Revolve an (r, z) polygon (counter-clockwise, starting and ending on the axis) about z."""
    cs = m3d.CrossSection([profile])
    return m3d.Manifold.revolve(cs, circular_segments=segments)


def _smooth_curve(p0: tuple[float, float], p1: tuple[float, float], n: int, ease: str = "cos") -> list[tuple[float, float]]:
    """Points from p0 to p1 (exclusive of p0), radius eased so the tangent is vertical at both ends."""
    out = []
    for i in range(1, n + 1):
        t = i / n
        s = 0.5 - 0.5 * math.cos(math.pi * t) if ease == "cos" else t
        out.append((p0[0] + (p1[0] - p0[0]) * s, p0[1] + (p1[1] - p0[1]) * t))
    return out


def _rounded_box(sx: float, sy: float, sz: float, r: float, taper: float = 1.0) -> m3d.Manifold:
    """Box [-sx/2, sx/2] x [-sy/2, sy/2] x [0, sz] with edges rounded by radius r (hull of spheres).

    `taper` scales the y-width at the +x end (1 = no taper).
    """
    r = min(r, sx / 2 * 0.99, sy / 2 * 0.99 * min(taper, 1.0), sz / 2 * 0.99)
    spheres = []
    for ix in (-1, 1):
        w = sy if ix < 0 else sy * taper
        for iy in (-1, 1):
            for z in (r, sz - r):
                c = (ix * (sx / 2 - r), iy * (w / 2 - r), z)
                spheres.append(m3d.Manifold.sphere(r, 24).translate(c))
    return m3d.Manifold.batch_hull(spheres)


# --------------------------------------------------------------------------------------------
# bottle: revolved profile; wine, water, sauce and flask styles


def bottle(rng: np.random.Generator, spec: CategorySpec) -> trimesh.Trimesh:
    """A bottle: body, shoulder, neck and lip of a wine, water, sauce or flask bottle."""
    style = ["wine", "water", "sauce", "flask"][int(rng.integers(4))]
    h_lo, h_hi = spec.size["height"]
    r_lo, r_hi = spec.size["body_radius"]
    H = _u(rng, h_lo, h_hi)
    R = _u(rng, r_lo, r_hi)
    if style == "wine":
        body_top = _u(rng, 0.5, 0.62) * H
        rn = _u(rng, 0.28, 0.36) * R
        neck_start = body_top + _u(rng, 0.12, 0.2) * H
        r_top_body = R
    elif style == "water":
        body_top = _u(rng, 0.6, 0.75) * H
        rn = _u(rng, 0.35, 0.45) * R
        neck_start = body_top + _u(rng, 0.1, 0.16) * H
        r_top_body = R * _u(rng, 0.92, 1.0)
    elif style == "sauce":
        H = _u(rng, h_lo, 0.5 * (h_lo + h_hi))
        body_top = _u(rng, 0.55, 0.7) * H
        rn = _u(rng, 0.4, 0.55) * R
        neck_start = body_top + _u(rng, 0.12, 0.2) * H
        r_top_body = R * _u(rng, 0.78, 0.9)
    else:  # flask: rounder shoulder, short neck, flattened cross-section
        body_top = _u(rng, 0.45, 0.6) * H
        rn = _u(rng, 0.25, 0.35) * R
        neck_start = body_top + _u(rng, 0.2, 0.28) * H
        r_top_body = R * _u(rng, 0.95, 1.0)
    lip_h = _u(rng, 0.01, 0.02)
    neck_end = H - lip_h
    neck_start = min(neck_start, neck_end - 0.015)
    fillet = min(0.006, 0.2 * R)
    prof: list[tuple[float, float]] = [(0.0, 0.0), (R - fillet, 0.0)]
    prof += [(R - fillet + fillet * math.sin(a), fillet * (1 - math.cos(a))) for a in np.linspace(0.3, math.pi / 2, 4)]
    # body wall, with water-bottle ridges or a sauce-bottle taper
    n_body = 24
    ridges = style == "water" and rng.random() < 0.7
    n_ridge = int(rng.integers(3, 7))
    ridge_depth = _u(rng, 0.03, 0.07) * R
    for i in range(1, n_body + 1):
        t = i / n_body
        z = fillet + (body_top - fillet) * t
        r = R + (r_top_body - R) * t
        if ridges and 0.15 < t < 0.85:
            r -= ridge_depth * max(0.0, math.sin(math.pi * n_ridge * (t - 0.15) / 0.7)) ** 2
        prof.append((r, z))
    ease = "lin" if style == "water" and rng.random() < 0.5 else "cos"
    prof += _smooth_curve((r_top_body, body_top), (rn, neck_start), 16, ease)
    prof.append((rn, neck_end))
    lip_r = rn * _u(rng, 1.08, 1.2) if style != "sauce" else rn * _u(rng, 1.15, 1.35)
    prof += [(lip_r, neck_end + 0.001), (lip_r, H - 0.001), (lip_r - 0.001, H), (0.0, H)]
    man = _revolve(prof)
    if style == "flask":
        man = man.scale((1.0, _u(rng, 0.5, 0.7), 1.0))
    return _to_trimesh(man)


# --------------------------------------------------------------------------------------------
# can: revolved profile with rims, optional neck taper and ridges


def can(rng: np.random.Generator, spec: CategorySpec) -> trimesh.Trimesh:
    """A can: straight wall with top and bottom rims, some tapered at the neck, some ridged."""
    H = _u(rng, *spec.size["height"])
    R = _u(rng, *spec.size["radius"])
    taper = rng.random() < 0.5
    ridged = rng.random() < 0.4
    r_top = R * (_u(rng, 0.78, 0.9) if taper else _u(rng, 0.97, 1.0))
    rim_h = _u(rng, 0.002, 0.004)
    recess = _u(rng, 0.002, 0.005)
    base_chamfer = _u(rng, 0.003, 0.008) if taper else 0.002
    neck_h = _u(rng, 0.08, 0.15) * H if taper else 0.003
    prof: list[tuple[float, float]] = [(0.0, 0.0)]
    # bottom: a foot ring slightly inside the wall (recessed base)
    prof += [(R - base_chamfer - 0.001, 0.0), (R - 0.0005, base_chamfer), (R, base_chamfer + 0.001)]
    wall_top = H - rim_h - neck_h
    n_ridges = int(rng.integers(5, 13))
    depth = _u(rng, 0.0005, 0.0011)
    n_wall = 10 * n_ridges + 10 if ridged else 4  # profile points: dense only where ridges need them
    for i in range(1, n_wall + 1):
        t = i / n_wall
        z = base_chamfer + 0.001 + (wall_top - base_chamfer - 0.001) * t
        r = R
        if ridged and 0.1 < t < 0.9:
            r -= depth * math.sin(math.pi * n_ridges * (t - 0.1) / 0.8) ** 2
        prof.append((r, z))
    prof += _smooth_curve((R, wall_top), (r_top, H - rim_h), 8)
    # top rim and recessed lid
    prof += [(r_top + 0.0008, H - rim_h * 0.5), (r_top, H), (r_top - 0.0015, H), (r_top - 0.0025, H - recess), (0.0, H - recess)]
    return _to_trimesh(_revolve(prof))


# --------------------------------------------------------------------------------------------
# mug: hollow revolved body with a real cavity and a handle (torus segment) of varied shape


def mug(rng: np.random.Generator, spec: CategorySpec) -> trimesh.Trimesh:
    """A mug: a hollow body with a cavity and a handle of varied ring shape, size and thickness."""
    H = _u(rng, *spec.size["height"])
    R = _u(rng, *spec.size["radius"])
    wall = _u(rng, 0.003, 0.006)
    floor = _u(rng, 0.006, 0.011)
    shape = ["straight", "tapered", "belly"][int(rng.integers(3))]
    r_bot = R * (_u(rng, 0.78, 0.9) if shape == "tapered" else _u(rng, 0.95, 1.0))
    belly = _u(rng, 0.04, 0.1) * R if shape == "belly" else 0.0
    n = 24

    def radius(z: float) -> float:
        t = z / H
        return r_bot + (R - r_bot) * t + belly * math.sin(math.pi * t)

    outer = [(0.0, 0.0), (radius(0.0) - 0.002, 0.0)]
    outer += [(radius(H * i / n), H * i / n + (0.0015 if i == 0 else 0.0)) for i in range(0, n + 1)]
    outer += [(radius(H) - wall * 0.5, H + 0.0008), (0.0, H + 0.0008)]
    body = _revolve(outer)
    inner = [(0.0, floor)]
    inner += [(max(radius(floor + (H + 0.01 - floor) * i / n) - wall, 0.004), floor + (H + 0.01 - floor) * i / n) for i in range(0, n + 1)]
    inner += [(0.0, H + 0.01)]
    cavity = _revolve(inner)
    # handle: a torus (ring radius a, tube radius b) in the x-z plane, stretched vertically
    span = _u(rng, 0.5, 0.8) * H
    a = span / 2
    b = _u(rng, 0.004, 0.008)
    out_x = _u(rng, 0.45, 1.0)
    flat = _u(rng, 0.5, 1.0)
    tube = m3d.CrossSection.circle(b, 16).scale((flat, 1.0)).translate((a, 0.0))
    ring = m3d.Manifold.revolve(tube, circular_segments=48)
    ring = ring.scale((out_x, 1.0, 1.0)).rotate((90.0, 0.0, 0.0))
    zc = _u(rng, 0.42, 0.55) * H
    x_wall = radius(zc)
    ring = ring.translate((x_wall, 0.0, zc))
    ring = ring.trim_by_plane((1.0, 0.0, 0.0), x_wall - wall * 0.5 - 0.004)
    man = (body + ring) - cavity
    return _to_trimesh(man)


# --------------------------------------------------------------------------------------------
# remote: long rounded box, button bumps, some tapered, some curved


def remote(rng: np.random.Generator, spec: CategorySpec) -> trimesh.Trimesh:
    """A remote control: a long rounded box with a button grid and a power button; some taper
    towards one end, some are bent along their length."""
    L = _u(rng, *spec.size["length"])
    W = _u(rng, *spec.size["width"])
    T = _u(rng, *spec.size["thickness"])
    taper = _u(rng, 0.7, 0.92) if rng.random() < 0.45 else 1.0
    r = _u(rng, 0.3, 0.48) * min(T, W * taper)
    body = _rounded_box(L, W, T, r, taper)
    parts = [body]
    # button grid (rows x cols of small round or square bumps) on the top face
    cols = int(rng.integers(2, 4))
    rows = int(rng.integers(3, 7))
    br = _u(rng, 0.0025, 0.0045)
    bh = _u(rng, 0.001, 0.0022)
    square = rng.random() < 0.4
    x0, x1 = -L * 0.35, L * _u(rng, 0.0, 0.2)
    w_here = W * min(1.0, taper) - 2 * r
    for i in range(rows):
        x = x0 + (x1 - x0) * (i / max(rows - 1, 1))
        for j in range(cols):
            y = (j - (cols - 1) / 2) * min(w_here / max(cols, 1), 3.2 * br)
            if square:
                btn = m3d.Manifold.cube((1.6 * br, 1.6 * br, bh + 0.001), center=True).translate((x, y, T + bh / 2 - 0.0005))
            else:
                btn = m3d.Manifold.cylinder(bh + 0.001, br, br * 0.85, 16).translate((x, y, T - 0.001))
            parts.append(btn)
    # a big round pad (d-pad) or power button near the +x end
    pad_r = _u(rng, 0.25, 0.4) * w_here
    parts.append(m3d.Manifold.cylinder(bh + 0.001, pad_r, pad_r * 0.95, 32).translate((L * _u(rng, 0.25, 0.35), 0.0, T - 0.001)))
    man = m3d.Manifold.batch_boolean(parts, m3d.OpType.Add)
    if rng.random() < 0.35:  # bent along its length
        k = _u(rng, 0.3, 1.2)  # curvature 1/m
        man = man.refine_to_length(L / 40)
        man = man.warp(lambda p: (p[0], p[1], p[2] + k * p[0] * p[0]))
    return _to_trimesh(man)


# --------------------------------------------------------------------------------------------
# camera: rounded body, lens cylinder of varied length, grip and top details


def camera(rng: np.random.Generator, spec: CategorySpec) -> trimesh.Trimesh:
    """A camera: rounded body, front lens barrel with a ring, hand grip, shutter button and a
    viewfinder hump or flash bar on top (compact, mirrorless or DSLR-like)."""
    style = ["compact", "mirrorless", "dslr"][int(rng.integers(3))]
    Wd = _u(rng, *spec.size["width"])
    Ht = _u(rng, *spec.size["height"])
    D = _u(rng, *spec.size["depth"])
    if style == "compact":
        D = _u(rng, spec.size["depth"][0], 0.5 * sum(spec.size["depth"]))
    r = _u(rng, 0.15, 0.35) * min(D, Ht)
    body = _rounded_box(Wd, D, Ht, r).translate((0.0, 0.0, 0.0))
    parts = [body]
    # lens on the front face (-y): barrel of varied length and radius, with a wider ring
    lens_r = _u(rng, 0.28, 0.42) * Ht if style != "compact" else _u(rng, 0.22, 0.32) * Ht
    lens_len = {"compact": _u(rng, 0.008, 0.02), "mirrorless": _u(rng, 0.02, 0.045), "dslr": _u(rng, 0.035, 0.07)}[style]
    lens_x = _u(rng, -0.12, 0.08) * Wd
    lens_z = _u(rng, 0.42, 0.52) * Ht
    barrel = m3d.Manifold.cylinder(lens_len + 0.002, lens_r, lens_r * _u(rng, 0.85, 1.0), 48)
    ring_w = _u(rng, 0.004, 0.01)
    ring = m3d.Manifold.cylinder(ring_w, lens_r * 1.08, lens_r * 1.08, 48).translate((0.0, 0.0, lens_len * _u(rng, 0.3, 0.7)))
    lens = (barrel + ring).rotate((90.0, 0.0, 0.0)).translate((lens_x, -D / 2 + 0.002, lens_z))
    parts.append(lens)
    # grip on the +x end of the front face
    if style != "compact" or rng.random() < 0.5:
        gw = _u(rng, 0.16, 0.24) * Wd
        gd = _u(rng, 0.008, 0.02) if style != "compact" else _u(rng, 0.003, 0.006)
        gh = _u(rng, 0.75, 0.95) * Ht
        grip = _rounded_box(gw, gd * 2 + 0.004, gh, min(gw, gd * 2, gh) * 0.45)
        parts.append(grip.translate((Wd / 2 - gw / 2 - 0.002, -D / 2, (Ht - gh) / 2)))
    # top: shutter button on the grip side, viewfinder hump (dslr/mirrorless) or flash bar
    sb_r = _u(rng, 0.004, 0.007)
    parts.append(m3d.Manifold.cylinder(_u(rng, 0.003, 0.006) + 0.002, sb_r, sb_r, 24).translate((Wd * 0.33, -D * 0.15, Ht - 0.002)))
    dial_r = _u(rng, 0.007, 0.012)
    if rng.random() < 0.7:
        parts.append(m3d.Manifold.cylinder(_u(rng, 0.003, 0.007) + 0.002, dial_r, dial_r, 32).translate((-Wd * 0.3, D * 0.05, Ht - 0.002)))
    if style in ("dslr", "mirrorless"):
        hw = _u(rng, 0.25, 0.4) * Wd
        hh = _u(rng, 0.12, 0.25) * Ht if style == "dslr" else _u(rng, 0.08, 0.15) * Ht
        hump = m3d.Manifold.batch_hull([
            m3d.Manifold.cube((hw, D * 0.8, 0.002), center=True).translate((lens_x, 0.0, Ht - 0.002)),
            m3d.Manifold.cube((hw * 0.55, D * 0.5, 0.002), center=True).translate((lens_x, D * 0.05, Ht + hh)),
        ])
        parts.append(hump)
    else:
        fw = _u(rng, 0.15, 0.3) * Wd
        parts.append(m3d.Manifold.cube((fw, D * 0.3, 0.004), center=True).translate((-Wd * 0.1, -D * 0.25, Ht + 0.001)))
    man = m3d.Manifold.batch_boolean(parts, m3d.OpType.Add)
    return _to_trimesh(man)


GENERATORS: dict[str, Callable[[np.random.Generator, CategorySpec], trimesh.Trimesh]] = {
    "bottle": bottle,
    "remote": remote,
    "mug": mug,
    "can": can,
    "camera": camera,
}


def generate(category: str, seed: int) -> trimesh.Trimesh:
    """Generate the procedural instance of `category` for `seed` (deterministic)."""
    check_category(category)
    rng = np.random.default_rng(seed)
    return GENERATORS[category](rng, category_spec(category))
