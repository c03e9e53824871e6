"""The ray caster (rigpapr_fit.synth.raycast): Embree vs the brute-force twin, depth vs geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from rigpapr_io.camera import Camera
from rigpapr_fit.synth import (
    RenderSettings,
    cast_rays,
    cast_rays_reference,
    face_lod,
    pose_gltf,
    render_mesh,
)
from rigpapr_fit.synth.pipeline import frame_subject, orbit_camera

from testkit import FOX


@pytest.fixture(scope="module")
def scene():
    p = pose_gltf(FOX)
    v = p.skinned_vertices("Walk", 0.31)
    target, d = frame_subject(v, v.mean(0), 45.0, 20.0, 48, 40.0, 0.05)
    cam = orbit_camera(target, 45.0, 20.0, d, 48, 40.0, "t")
    return p, v, cam


def _dist_to_mesh(points, v, faces):
    """Brute-force float64 distance of points [P, 3] to a triangle mesh (Ericson's closest point on a triangle)."""
    a, b, c = (v[faces[:, k]][None] for k in range(3))  # [1, F, 3]
    p = np.asarray(points, dtype=np.float64)[:, None]  # [P, 1, 3]
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.sum(ab * ap, -1), np.sum(ac * ap, -1)
    bp, cp = p - b, p - c
    d3, d4 = np.sum(ab * bp, -1), np.sum(ac * bp, -1)
    d5, d6 = np.sum(ab * cp, -1), np.sum(ac * cp, -1)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    den = np.where(va + vb + vc == 0, 1e-300, va + vb + vc)
    vv, ww = vb / den, vc / den
    q = a + ab * vv[..., None] + ac * ww[..., None]  # interior
    with np.errstate(divide="ignore", invalid="ignore"):
        cand = [q]
        for s, e in ((a, b), (a, c), (b, c)):  # clamp onto each edge
            t = np.clip(
                np.sum((p - s) * (e - s), -1) / np.maximum(np.sum((e - s) ** 2, -1), 1e-300), 0, 1
            )
            cand.append(s + (e - s) * t[..., None])
    inside = (va >= 0) & (vb >= 0) & (vc >= 0)
    dists = [np.where(inside, np.linalg.norm(p - cand[0], axis=-1), np.inf)]
    dists += [np.linalg.norm(p - x, axis=-1) for x in cand[1:]]
    return np.min(np.stack(dists), axis=0).min(axis=1)


def test_embree_matches_brute_force(scene):
    p, v, cam = scene
    o, d = cam.rays(dtype=torch.float64)
    o, d = o.numpy(), d.numpy()
    a = cast_rays(v, p.faces, o, d, backend="embree")
    b = cast_rays_reference(v, p.faces, o, d)
    n = len(d)
    assert b.hit.sum() > 0.2 * n  # the subject fills the view
    assert (a.hit != b.hit).sum() <= 0.005 * n
    same = a.hit & b.hit & (a.face_index == b.face_index)
    assert same.sum() >= 0.99 * b.hit.sum()
    np.testing.assert_allclose(a.t[same], b.t[same], rtol=1e-12)
    np.testing.assert_allclose(a.barycentric[same], b.barycentric[same], atol=1e-9)
    # where they picked different faces (shared edges), the distances still agree
    diff = a.hit & b.hit & (a.face_index != b.face_index)
    size = np.ptp(v, axis=0).max()
    assert np.all(np.abs(a.t[diff] - b.t[diff]) < 1e-4 * size)
    # hit points are the barycentric combination of the face's vertices
    pts = np.einsum("rk,rkc->rc", a.barycentric[a.hit], v[p.faces[a.face_index[a.hit]]])
    np.testing.assert_allclose(pts, o[a.hit] + a.t[a.hit, None] * d[a.hit], atol=1e-6 * size)


def test_depth_lies_on_the_skinned_surface(scene):
    """Unproject every hit pixel's z-depth: the 3D point is on the mesh (trimesh closest point)."""
    p, v, cam = scene
    r = render_mesh(v, p.faces, cam, p.albedo, RenderSettings(supersample=2))
    assert r.mask.sum() > 100 and np.all(r.depth[~r.mask] == 0) and np.all(r.depth[r.mask] > 0)
    vv, uu = np.nonzero(r.mask)
    z = r.depth[vv, uu].astype(np.float64)
    x_c = (uu + 0.5 - cam.cx) / cam.fx * z
    y_c = -(vv + 0.5 - cam.cy) / cam.fy * z
    pc = np.stack([x_c, y_c, -z, np.ones_like(z)], axis=1)
    pw = (pc @ cam.cam_to_world.T)[:, :3]
    dist = _dist_to_mesh(pw, v, p.faces)
    size = np.ptp(v, axis=0).max()
    assert dist.max() < 2e-6 * size  # float32 depth storage is the only error
    # the distance oracle is not vacuous: points pushed off the surface along the rays are found off it
    off = pw + 1e-3 * size * (pw - cam.position) / np.linalg.norm(
        pw - cam.position, axis=1, keepdims=True
    )
    assert np.median(_dist_to_mesh(off, v, p.faces)) > 1e-4 * size
    # nothing else is nearer along the pixel rays: depth equals the brute-force first hit
    o, d = cam.rays(np.stack([uu + 0.5, vv + 0.5], 1), dtype=torch.float64)
    ref = cast_rays_reference(v, p.faces, o.numpy(), d.numpy())
    zref = ref.t * (d.numpy() @ -cam.cam_to_world[:3, 2])
    np.testing.assert_allclose(z, zref, rtol=1e-6)


def test_supersampling_alpha_and_compositing(scene):
    p, v, cam = scene
    bg = (0.2, 0.4, 1.0)
    r = render_mesh(v, p.faces, cam, p.albedo, RenderSettings(supersample=2, background=bg))
    a = r.rgba[..., 3]
    assert set(np.unique(np.round(a * 4))) <= {0, 1, 2, 3, 4}  # 2x2 coverage
    frac = (a > 0) & (a < 1)
    assert frac.sum() > 0
    # fractional alpha only next to the silhouette of the centre-ray mask
    m = r.mask
    edge = np.zeros_like(m)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            edge |= np.roll(np.roll(m, dy, 0), dx, 1) != m
    assert np.all(edge[frac])
    # rgb = straight colour * alpha + background * (1 - alpha)
    comp = r.rgba[..., :3] * a[..., None] + np.asarray(bg) * (1 - a[..., None])
    np.testing.assert_allclose(r.rgb, comp, atol=1e-6)
    assert np.all(r.rgba[..., :3][a == 0] == 0)
    # supersample 1: colour of every hit pixel is the albedo at its centre hit
    r1 = render_mesh(
        v, p.faces, cam, p.albedo, RenderSettings(supersample=1, texture_filter="bilinear")
    )
    hm = r1.mask
    ref = p.albedo(r1.face_index[hm].astype(np.int64), r1.barycentric[hm].astype(np.float64))
    np.testing.assert_allclose(r1.rgb[hm], ref, atol=2e-6)
    np.testing.assert_array_equal(r1.mask, r.mask)  # centre rays are the same rays
    np.testing.assert_array_equal(r1.depth, r.depth)


def test_odd_supersampling_reuses_centre(scene):
    p, v, cam = scene
    r3 = render_mesh(v, p.faces, cam, p.albedo, RenderSettings(supersample=3))
    r1 = render_mesh(v, p.faces, cam, p.albedo, RenderSettings(supersample=1))
    np.testing.assert_array_equal(r3.mask, r1.mask)
    np.testing.assert_array_equal(r3.face_index, r1.face_index)


def test_face_lod_by_hand():
    """A triangle facing the camera covering A pixels, with T texels: lod = 0.5 log2(T / (A s^2))."""
    cam = Camera.from_fov(Camera.look_at([0, 0, 10], [0, 0, 0]), 100, 100, math.radians(60))
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    uv_px = cam.project(v)[0]
    e1, e2 = uv_px[1] - uv_px[0], uv_px[2] - uv_px[0]
    area_px = 0.5 * abs(e1[0] * e2[1] - e1[1] * e2[0])
    texels = 64.0 * area_px
    lod = face_lod(v, np.array([[0, 1, 2]]), cam, np.array([texels]), supersample=2)
    np.testing.assert_allclose(lod, [0.5 * math.log2(64.0 / 4.0)], atol=1e-12)
    assert (
        face_lod(v, np.array([[0, 1, 2]]), cam, np.array([0.1 * area_px]), 1)[0] == 0.0
    )  # magnified: level 0


def test_ray_input_checks():
    v = np.zeros((3, 3))
    with pytest.raises(ValueError, match="faces"):
        cast_rays(v, np.array([[0, 1, 5]]), np.zeros((1, 3)), np.ones((1, 3)))
    with pytest.raises(ValueError, match=r"\[R, 3\]"):
        cast_rays(v, np.array([[0, 1, 2]]), np.zeros((2, 3)), np.ones((1, 3)))
    with pytest.raises(ValueError, match="supersample"):
        RenderSettings(supersample=0)


def test_pixel_rays_match_camera_rays(scene):
    from rigpapr_fit.synth.raycast import pixel_rays

    _, _, cam = scene
    pix = np.random.default_rng(0).uniform(0, 48, size=(200, 2))
    o, d = pixel_rays(cam, pix)
    o_ref, d_ref = cam.rays(pix, dtype=torch.float64)
    np.testing.assert_allclose(o, o_ref.numpy(), atol=1e-12)
    np.testing.assert_allclose(d, d_ref.numpy(), atol=1e-12)
