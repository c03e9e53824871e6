"""The skinned mesh proxy both writers store: one octahedron per point (6 vertices, 8 triangles).

Vertex ``6 i + v`` belongs to point ``i`` (at ``positions[i] + half_size * OCTA_OFFSETS[v]``); the
triangles wind counter-clockwise seen from outside (outward normals, as glTF and USD's rightHanded
orientation expect). One builder, so the .glb and the .usd proxies of an asset are the same mesh.
"""

from __future__ import annotations

import numpy as np

__all__ = ["OCTA_OFFSETS", "OCTA_FACES", "VERTICES_PER_POINT", "octahedron_proxy"]

OCTA_OFFSETS = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float32
)
"""The 6 vertex directions: +x, -x, +y, -y, +z, -z (also the vertex normals)."""
OCTA_FACES = np.array(
    [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]],
    np.int64,
)
"""The 8 outward, counter-clockwise triangles (indices into OCTA_OFFSETS)."""
VERTICES_PER_POINT = 6


def octahedron_proxy(positions: np.ndarray, half_size: float) -> tuple[np.ndarray, np.ndarray]:
    """(vertices [6 M, 3] float32, triangles [8 M, 3] int64) for points ``positions`` [M, 3]; each
    vertex is computed in float64 and rounded once to float32. ``half_size``: centre-to-vertex distance
    in scene units."""
    p = np.asarray(positions, np.float64)
    verts = (
        (p[:, None, :] + float(half_size) * OCTA_OFFSETS.astype(np.float64)[None])
        .reshape(-1, 3)
        .astype(np.float32)
    )
    faces = (
        np.arange(len(p), dtype=np.int64)[:, None, None] * VERTICES_PER_POINT + OCTA_FACES[None]
    ).reshape(-1, 3)
    return verts, faces
