"""``rigpapr info`` on assets the project writes: a pretrained cloud, a rigged cloud, a fitted asset."""

import json
import re

import numpy as np

import rigpapr_io
from rigpapr_fit.cli import main
from rigpapr_io.commands.info import WIDTH

from testkit import SAMPLES

CLOUD = SAMPLES / "fox" / "cloud.usdc"


def _info(capsys, path, *extra) -> str:
    assert main(["info", str(path), *extra]) == 0
    return capsys.readouterr().out


def _check_layout(out: str, asset):
    """Lines fit WIDTH unless they are one unbreakable word; every renderer setting appears whole."""
    for line in out.splitlines():
        assert len(line) <= WIDTH or " " not in line.strip(), line
    if asset.renderer is not None:
        words = set(" ".join(out.split()).split())
        for k in asset.renderer.settings:
            assert any(w.startswith(f"{k}=") for w in words), k


def test_pretrained_cloud_header_cameras_summarized_and_no_proxy(capsys):
    asset = rigpapr_io.load(CLOUD)
    out = _info(capsys, CLOUD)
    first = out.splitlines()[0]
    assert "a pretrained PAPR cloud" in first and "rigged" not in first.replace("not rigged", "")
    cam_lines = [ln for ln in out.splitlines() if re.match(r"\s+r_\d+", ln)]
    assert len(asset.cameras) == 64 and len(cam_lines) == 1, cam_lines
    # the distance range, computed here from the cameras' poses and the cloud's bounding box
    pos = asset.points.positions.astype(np.float64)
    centre = 0.5 * (pos.min(0) + pos.max(0))
    dist = [np.linalg.norm(c.cam_to_world[:3, 3] - centre) for c in asset.cameras]
    assert (
        f"({len(asset.cameras)}): 128x128, fov_x 40.0 deg, {min(dist):.4g}-{max(dist):.4g} units"
        in out
    )
    assert "cameras: 64 (perspective)" in out
    assert "proxy: none; only the skinned Points prim" in out
    _check_layout(out, asset)


def test_rigged_cloud_header_and_glb_proxy_described(tmp_path, capsys):
    from rigpapr_fit.rig import preset, rig_asset

    rigged = rig_asset(rigpapr_io.load(CLOUD), preset("quick").replace(grid=64))
    full = rigpapr_io.save(rigged, tmp_path / "rigged.glb")
    out = _info(capsys, full)
    assert "a rigged cloud" in out.splitlines()[0] and "history: pretrained -> rigged" in out
    n, k = rigged.num_points, rigged.skin.k
    assert f"covers all {n:,} points; 6 vertices per point; 4 influences per vertex" in " ".join(
        out.split()
    )
    _check_layout(out, rigged)
    sub = rigpapr_io.save(rigged, tmp_path / "subset.glb", proxy_max_points=1000)
    out = " ".join(_info(capsys, sub).split())
    assert f"covers 1,000 of the {n:,} points: a subset" in out
    d = json.loads(_info(capsys, sub, "--json"))
    assert d["proxy"]["points"] == 1000 and d["proxy"]["subset"] and d["proxy"]["of"] == n
    assert d["history"] == ["pretrained", "rigged"]
    # a USD with the mesh proxy: every point, all K influences unless told otherwise
    usd = rigpapr_io.save(rigged, tmp_path / "rigged.usdc", mesh_proxy=True, proxy_influences=2)
    out = " ".join(_info(capsys, usd).split())
    assert f"covers all {n:,} points" in out
    if k > 2:
        assert f"2 influences per vertex (the top 2 of the points' {k}, renormalized)" in out


def test_fitted_asset_header(tmp_path, capsys):
    from fitkit import render_video, tiny_assets, tiny_camera, tiny_settings
    from rigpapr_fit.fit import fit

    cloud, rig = tiny_assets(n=400)
    om = np.zeros((2, 3, 3), np.float32)
    om[1, 1] = [0, 0, 0.1]
    video = render_video(
        cloud, rig, tiny_camera(24), om, np.zeros((2, 3), np.float32), depth_scale=0.5
    )
    fit(cloud, rig, video, tiny_settings(3, 0), tmp_path / "fit", progress=False)
    for name in ("asset.usdc", "asset.glb"):
        asset = rigpapr_io.load(tmp_path / "fit" / name)
        out = _info(capsys, tmp_path / "fit" / name)
        assert "a fitted asset" in out.splitlines()[0] and "history: fitted" in out
        assert "drive (1): 24x24, fov_x 36.0 deg" in out
        _check_layout(out, asset)
