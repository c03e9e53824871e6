"""``rigpapr info FILE``: counts, joint tree, clips, sizes and provenance."""
from __future__ import annotations

import json
from pathlib import Path


def add_arguments(p):
    p.add_argument("file", help="an asset (.usdc/.usda/.usdz/.glb/.gltf)")
    p.add_argument("--json", action="store_true", help="print a machine-readable summary")


def summary(asset, path=None) -> dict:
    sk = asset.skeleton
    d = {
        "file": str(path) if path else None,
        "size_bytes": Path(path).stat().st_size if path else None,
        "name": asset.name,
        "points": asset.num_points,
        "feature_dim": asset.points.feature_dim,
        "influences_per_point": asset.skin.k,
        "joints": sk.num_joints,
        "joint_tree": [{"name": n, "parent": (sk.names[p] if p >= 0 else None)} for n, p in zip(sk.names, sk.parents)],
        "clips": [{"name": a.name, "frames": a.num_frames, "fps": a.fps, "duration_s": a.num_frames / a.fps,
                   "binding_frame": a.binding_frame} for a in asset.animations],
        "renderer": None if asset.renderer is None else {
            "parameters": int(sum(w.size for w in asset.renderer.weights.values())),
            "arrays": len(asset.renderer.weights), "settings": asset.renderer.settings},
        "cameras": [{"name": c.name, "width": c.width, "height": c.height, "fov_x_deg": round(c.fov_x * 57.29578, 3)}
                    for c in asset.cameras],
        "up_axis": asset.up_axis, "meters_per_unit": asset.meters_per_unit,
        "provenance": asset.provenance.to_dict(),
    }
    lo, hi = asset.points.positions.min(0), asset.points.positions.max(0)
    d["bbox"] = {"min": lo.tolist(), "max": hi.tolist()}
    return d


def _tree_lines(asset) -> list[str]:
    sk = asset.skeleton
    depth = [0] * sk.num_joints
    for j in range(1, sk.num_joints):
        depth[j] = depth[sk.parents[j]] + 1
    # depth-first order for display
    order, stack = [], [0]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(sk.children(j)))
    return [f"  {'  ' * depth[j]}{sk.names[j]}" for j in order]


def run(args) -> int:
    from rigpapr_io.formats import load

    asset = load(args.file)
    d = summary(asset, args.file)
    if args.json:
        print(json.dumps(d, indent=2))
        return 0
    print(f"{args.file}  ({d['size_bytes'] / 1e6:.2f} MB)  '{d['name']}'")
    print(f"points: {d['points']}  features: {d['feature_dim']}  influences/point: {d['influences_per_point']}")
    print(f"bbox: {[round(v, 4) for v in d['bbox']['min']]} .. {[round(v, 4) for v in d['bbox']['max']]}"
          f"  up: {d['up_axis']}  metersPerUnit: {d['meters_per_unit']}")
    print(f"joints: {d['joints']}")
    print("\n".join(_tree_lines(asset)))
    print(f"clips: {len(d['clips'])}")
    for c in d["clips"]:
        print(f"  {c['name']}: {c['frames']} frames @ {c['fps']:g} fps ({c['duration_s']:.3f} s), binding frame {c['binding_frame']}")
    r = d["renderer"]
    print("renderer: none" if r is None else f"renderer: {r['parameters']:,} parameters in {r['arrays']} arrays; "
          f"settings {json.dumps(r['settings'])[:200]}")
    for c in d["cameras"]:
        print(f"camera: {c['name']} {c['width']}x{c['height']} fov_x {c['fov_x_deg']} deg")
    p = d["provenance"]
    print(f"provenance: {p['tool']} {p['version']} created {p['created']}")
    for s in p["sources"]:
        print(f"  source {s.get('role')}: {s.get('path')} sha256 {str(s.get('sha256'))[:12]}")
    for k, v in p["metrics"].items():
        print(f"  metric {k}: {v}")
    for k, v in p.get("notes", {}).items():
        print(f"  note {k}: {v}")
    return 0
