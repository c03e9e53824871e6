"""rigpapr_io.proxy: one octahedron builder for both writers (outward winding, the same mesh in .glb and .usd)."""

from __future__ import annotations

import numpy as np

from rigpapr_io import gltf, usd
from rigpapr_io.gltf.container import read_container
from rigpapr_io.gltf.schema import EXTRAS_KEY
from rigpapr_io.proxy import octahedron_proxy
from rigpapr_io.synthetic import random_asset


def test_octahedra_are_closed_and_wound_outward():
    rng = np.random.default_rng(0)
    p = rng.normal(size=(5, 3))
    v, f = octahedron_proxy(p, 0.25)
    assert v.shape == (30, 3) and v.dtype == np.float32 and f.shape == (40, 3)
    np.testing.assert_allclose(v.reshape(5, 6, 3).mean(1), p, atol=1e-6)
    assert np.allclose(np.linalg.norm(v.reshape(5, 6, 3) - p[:, None], axis=-1), 0.25, atol=1e-6)
    a, b, c = (v[f[:, i]].astype(np.float64) for i in range(3))
    normal = np.cross(b - a, c - a)
    centre = p[np.arange(40) // 8]
    assert np.all(
        np.einsum("ij,ij->i", normal, (a + b + c) / 3 - centre) > 0
    )  # outward, counter-clockwise
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2)  # closed: every edge shared by two triangles


def test_the_glb_and_the_usd_proxies_are_the_same_mesh(tmp_path):
    from pxr import Usd, UsdGeom

    a = random_asset(n=50, seed=3)
    g = gltf.save(a, tmp_path / "a.glb", proxy_scale=1.5)
    u = usd.save(a, tmp_path / "a.usdc", mesh_proxy=True, proxy_scale=1.5)
    c = read_container(g)
    mesh = c.doc["extras"][EXTRAS_KEY]["proxy"]["mesh"]
    prim = c.doc["meshes"][mesh]["primitives"][0]
    g_verts = c.accessor(prim["attributes"]["POSITION"], "POSITION")
    g_faces = c.accessor(prim["indices"], "indices").reshape(-1, 3).astype(np.int64)
    stage = Usd.Stage.Open(str(u))
    m = UsdGeom.Mesh(next(p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)))
    u_verts = np.asarray(m.GetPointsAttr().Get(), np.float32)
    u_faces = np.asarray(m.GetFaceVertexIndicesAttr().Get(), np.int64).reshape(-1, 3)
    np.testing.assert_allclose(g_verts, u_verts, atol=2e-7 * np.abs(u_verts).max())
    assert np.array_equal(g_faces, u_faces)
