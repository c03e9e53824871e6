"""Import a RigPAPR asset into Blender (bpy as a Python module) and report what was skinned.

Run with a Python that has ``bpy`` (PyPI ``bpy`` 5.x, Python 3.11):

    python blender_skin.py FILE.glb|FILE.usdc OUT.npz FRAME [FRAME ...]

glTF is imported with ``bpy.ops.import_scene.gltf``, USD with ``bpy.ops.wm.usd_import``. For every
mesh object the script records whether it has an Armature modifier, and its evaluated vertices
(depsgraph, modifiers applied) in world space at each requested frame, converted back from
Blender's Z-up to the asset's Y-up: (x, y, z)_asset = (x, z, -y)_blender.

Frames: an asset frame f of the primary clip. The glTF importer keys glTF time t at Blender frame
``t * scene_fps`` (it sets the scene's frame rate from the file when it can), the USD importer keys
time code f at frame f; the script converts with ``frame_of``, recorded in the output.

Output OUT.npz: ``names`` [M] object names, ``armature`` [M] bool, ``vertices_<i>`` [T, V_i, 3]
float64, ``frames`` [T] the asset frames, ``blender_frames`` [T], ``version`` Blender's version,
``meta`` a JSON string with details (scene fps, actions).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np


def main(argv: list[str]) -> int:
    import bpy

    if len(argv) < 3:
        print(__doc__, file=sys.stderr)
        return 2
    src, out, frames = Path(argv[0]).resolve(), Path(argv[1]), [int(f) for f in argv[2:]]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    suffix = src.suffix.lower()
    if suffix in (".glb", ".gltf"):
        res = bpy.ops.import_scene.gltf(filepath=str(src))
    elif suffix.startswith(".usd"):
        # the mesh proxy is written with purpose proxy; Blender's importer takes render purpose only by default
        res = bpy.ops.wm.usd_import(filepath=str(src), import_proxy=True)
    else:
        print(f"unsupported file {src}", file=sys.stderr)
        return 2
    if "FINISHED" not in res:
        print(f"import of {src} returned {res}", file=sys.stderr)
        return 3
    fps = scene.render.fps / scene.render.fps_base
    meta = {
        "scene_fps": fps,
        "frame_start": scene.frame_start,
        "frame_end": scene.frame_end,
        "actions": [a.name for a in bpy.data.actions],
        "objects": {},
    }
    ext_fps = None
    if suffix in (".glb", ".gltf"):
        ext_fps = _gltf_clip_fps(src)

    def frame_of(f: int) -> float:
        if suffix in (".glb", ".gltf"):
            return (f / ext_fps) * fps  # glTF time -> Blender frame at the scene's rate
        return float(f)  # USD: time code == frame

    meshes = [o for o in scene.objects if o.type == "MESH"]
    for o in scene.objects:
        meta["objects"][o.name] = {
            "type": o.type,
            "modifiers": [m.type for m in getattr(o, "modifiers", [])],
            "parent": o.parent.name if o.parent else None,
            "action": (
                o.animation_data.action.name
                if o.animation_data and o.animation_data.action
                else None
            ),
        }
    verts = {i: [] for i in range(len(meshes))}
    bframes = []
    for f in frames:
        bf = frame_of(f)
        whole = int(np.floor(bf + 1e-9))
        scene.frame_set(whole, subframe=float(bf - whole))
        bframes.append(bf)
        dg = bpy.context.evaluated_depsgraph_get()
        for i, o in enumerate(meshes):
            ev = o.evaluated_get(dg)
            me = ev.to_mesh()
            co = np.empty(len(me.vertices) * 3, np.float64)
            me.vertices.foreach_get("co", co)
            ev.to_mesh_clear()
            co = co.reshape(-1, 3)
            mw = np.array(ev.matrix_world, np.float64)
            w = co @ mw[:3, :3].T + mw[:3, 3]
            verts[i].append(np.stack([w[:, 0], w[:, 2], -w[:, 1]], axis=1))
    arrays = {f"vertices_{i}": np.asarray(v) for i, v in verts.items()}
    np.savez(
        out,
        names=np.array([o.name for o in meshes]),
        armature=np.array([any(m.type == "ARMATURE" for m in o.modifiers) for o in meshes]),
        frames=np.array(frames),
        blender_frames=np.array(bframes),
        version=bpy.app.version_string,
        meta=json.dumps(meta),
        **arrays,
    )
    return 0


def _gltf_clip_fps(path: Path) -> float:
    """The primary clip's frame rate from the RigPAPR extras (glTF itself has only times)."""
    import struct

    raw = path.read_bytes()
    if raw[:4] == b"glTF":
        n = struct.unpack_from("<I", raw, 12)[0]
        doc = json.loads(raw[20 : 20 + n])
    else:
        doc = json.loads(raw)
    return float(doc["extras"]["RIGPAPR_point_cloud"]["animations"][0]["fps"])


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
