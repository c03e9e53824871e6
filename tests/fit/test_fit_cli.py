"""`rigpapr fit` end to end from files (frame folder, camera JSON, depth EXR, masks, tracks .npz)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rigpapr_io.errors import InputError
from rigpapr_fit.fit.inputs import load_video_inputs

from fitkit import small_settings as _small_settings, tiny_assets, tiny_camera, video3 as _video3
from fitkit import write_inputs as _write_inputs


def test_load_video_inputs_reads_every_prior(tmp_path):
    cloud, rig = tiny_assets()
    video = _video3((cloud, rig, tiny_camera()))
    _write_inputs(tmp_path, video)
    v = load_video_inputs(
        tmp_path / "frames",
        tmp_path / "camera.json",
        masks=tmp_path / "masks",
        depth=tmp_path / "depth",
        tracks=tmp_path / "tracks.npz",
        fps=12,
    )
    assert v.frames.shape == video.frames.shape and v.fps == 12
    np.testing.assert_array_equal(v.masks, video.masks)
    np.testing.assert_array_equal(v.depth, video.depth.astype(np.float32))  # EXR float32 is exact
    assert np.abs(v.frames - np.clip(video.frames, 0, 1)).max() <= 0.5 / 255 + 1e-6
    np.testing.assert_array_equal(v.tracks.point_ids, video.tracks.point_ids)
    assert [r for r, _ in v.sources] == ["video", "camera", "masks", "depth", "tracks"]
    with pytest.raises(InputError, match="does not exist"):
        load_video_inputs(tmp_path / "nope", tmp_path / "camera.json")
    (tmp_path / "odd").mkdir()
    from PIL import Image

    Image.new("RGB", (40, 40)).save(tmp_path / "odd/0000.png")
    Image.new("RGB", (30, 40)).save(tmp_path / "odd/0001.png")
    with pytest.raises(InputError, match="all frames must have one size"):
        load_video_inputs(tmp_path / "odd", tmp_path / "camera.json")


def test_cli_fit_writes_outputs(tmp_path, capsys):
    from rigpapr_io import load, save
    from rigpapr_fit.cli import main

    cloud, rig = tiny_assets()
    video = _video3((cloud, rig, tiny_camera()))
    _write_inputs(tmp_path, video)
    save(cloud, tmp_path / "cloud.usdc")
    save(rig, tmp_path / "rig.usdc")
    s = _small_settings()
    (tmp_path / "fit.json").write_text(s.to_json())
    out = tmp_path / "out"
    rc = main(
        [
            "fit",
            "--cloud",
            str(tmp_path / "cloud.usdc"),
            "--rig",
            str(tmp_path / "rig.usdc"),
            "--video",
            str(tmp_path / "frames"),
            "--camera",
            str(tmp_path / "camera.json"),
            "--masks",
            str(tmp_path / "masks"),
            "--depth",
            str(tmp_path / "depth"),
            "--tracks",
            str(tmp_path / "tracks.npz"),
            "--settings",
            str(tmp_path / "fit.json"),
            "--out",
            str(out),
            "--quiet",
            "--no-preview",
            "--seed",
            "3",
            "--set",
            'track_balance="joint"',
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "final" in text and "PSNR" in text
    a = load(out / "asset.glb")
    assert a.clip(0).num_frames == 3 and a.num_joints == 3
    roles = {src["role"]: src for src in a.provenance.sources}
    assert set(roles) >= {"video", "camera", "masks", "depth", "tracks", "cloud", "rig"}
    assert len(roles["camera"]["sha256"]) == 64
    written = json.loads((out / "fit_settings.json").read_text())
    assert (
        written["seed"] == 3 and written["track_balance"] == "joint"
    )  # --set applies on top of --settings
    # a bad input is an error message and exit code 1, not a traceback
    rc = main(
        [
            "fit",
            "--cloud",
            str(tmp_path / "cloud.usdc"),
            "--video",
            str(tmp_path / "frames"),
            "--camera",
            str(tmp_path / "camera.json"),
            "--masks",
            str(tmp_path / "masks"),
            "--depth",
            str(tmp_path / "depth"),
            "--binding-frame",
            "7",
            "--out",
            str(tmp_path / "o2"),
            "--quiet",
        ]
    )
    assert rc == 1
    assert "binding_frame: 7 is outside" in capsys.readouterr().err
    rc = main(
        [
            "fit",
            "--cloud",
            str(tmp_path / "cloud.usdc"),
            "--video",
            str(tmp_path / "frames"),
            "--camera",
            str(tmp_path / "camera.json"),
            "--set",
            "phase1.w_dpth=1",
            "--out",
            str(tmp_path / "o3"),
            "--quiet",
        ]
    )
    assert rc == 1 and "unknown setting phase1.w_dpth" in capsys.readouterr().err
    assert not (tmp_path / "o3").exists()  # refused before anything is written


def test_demo_checks_its_setting_overrides_before_anything(tmp_path, capsys):
    from rigpapr_fit.cli import main

    out = tmp_path / "demo"
    rc = main(["demo", "--out", str(out), "--set", "phase1.track_boost=-1"])
    assert rc == 1 and "phase1.track_boost" in capsys.readouterr().err
    assert not out.exists()  # refused before the auto-rig or any output
