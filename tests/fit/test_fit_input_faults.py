"""Bad fit inputs are refused before any computation, as one line naming the file, the field and what
was expected: singular or non-finite cameras, near/far out of order, garbage or pickled depth .npy,
an image renamed .mp4, more --frames than the video has, a decompression-bomb frame."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rigpapr_io import save
from rigpapr_io.errors import FormatError, InputError
from rigpapr_fit.cli import main
from rigpapr_fit.fit.inputs import load_npy, load_video_inputs

from fitkit import tiny_assets, tiny_camera, video3 as _video3, write_inputs as _write_inputs


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("fitin")
    cloud, rig = tiny_assets()
    _write_inputs(d, _video3((cloud, rig, tiny_camera())))
    save(cloud, d / "cloud.usdc")
    return d


def _fit(d, tmp_path, capsys, *extra, camera=None, depth=None, video=None):
    out = tmp_path / "out"
    args = [
        "fit",
        "--cloud",
        str(d / "cloud.usdc"),
        "--video",
        str(video or d / "frames"),
        "--camera",
        str(camera or d / "camera.json"),
        "--out",
        str(out),
        "--quiet",
        "--no-preview",
        *extra,
    ]
    if depth is not None:
        args += ["--depth", str(depth)]
    rc = main(args)
    err = capsys.readouterr().err
    assert rc == 1, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert not out.exists(), "refused after something was written"
    return lines[0]


def _camera(d, tmp_path, **change):
    js = json.loads((d / "camera.json").read_text())
    js.update(change)
    p = tmp_path / "cam.json"
    p.write_text(json.dumps(js))  # json writes NaN/Infinity literals, as a careless tool would
    return p


@pytest.mark.parametrize(
    "change,field,expected",
    [
        ({"cx": float("nan")}, "[cx]", "principal point must be finite"),
        ({"near": float("inf")}, "[near]", "finite distance >= 0"),
        ({"near": 5.0, "far": 2.0}, "[far]", "distance > near"),
        (
            {"cam_to_world": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1]]},
            "[cam_to_world]",
            "singular",
        ),
    ],
)
def test_bad_cameras(inputs, tmp_path, capsys, change, field, expected):
    cam = _camera(inputs, tmp_path, **change)
    line = _fit(inputs, tmp_path, capsys, camera=cam)
    assert f"{cam} {field}" in line and expected in line, line
    assert "project inside" not in line


def test_depth_npy_garbage_and_pickles(inputs, tmp_path, capsys):
    garbage = tmp_path / "garbage.npy"
    garbage.write_bytes(b"\x93NUMPY garbage" * 7)
    line = _fit(inputs, tmp_path, capsys, depth=garbage)
    assert str(garbage) in line and "[depth]" in line and "not a .npy array" in line

    marker = tmp_path / "pwned"

    class Planted:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    pickled = tmp_path / "pickled.npy"
    np.save(pickled, np.array([Planted()], dtype=object), allow_pickle=True)
    line = _fit(inputs, tmp_path, capsys, depth=pickled)
    assert str(pickled) in line and "Python objects" in line
    assert not marker.exists()
    np.load(pickled, allow_pickle=True)  # the control: unpickled, it runs
    assert marker.exists()

    lying = tmp_path / "lying.npy"  # a 400 GB array declared in a file of a few bytes
    with open(lying, "wb") as fh:
        np.lib.format.write_array_header_1_0(
            fh, {"descr": "<f4", "fortran_order": False, "shape": (100000, 1000, 1000)}
        )
        fh.write(b"\0" * 64)
    with pytest.raises(FormatError, match=r"declares a \[100000, 1000, 1000\] float32 array"):
        load_npy(lying, "depth")
    folder = tmp_path / "depthdir"
    folder.mkdir()
    (folder / "0000.npy").write_bytes(b"not numpy at all")
    line = _fit(inputs, tmp_path, capsys, depth=folder)
    assert "0000.npy" in line and "[depth]" in line


def test_an_image_renamed_mp4_is_not_a_video(inputs, tmp_path, capsys):
    fake = tmp_path / "clip.mp4"
    fake.write_bytes((inputs / "frames" / "0000.png").read_bytes())
    line = _fit(inputs, tmp_path, capsys, video=fake)
    assert str(fake) in line and "PNG image, not a video" in line


def test_more_frames_than_the_video_has(inputs, tmp_path, capsys):
    line = _fit(inputs, tmp_path, capsys, "--frames", "10")
    assert "has 3 frame(s), fewer than the 10 asked for" in line and str(inputs / "frames") in line


def test_a_decompression_bomb_frame_is_refused_before_decoding(inputs, tmp_path, capsys):
    from PIL import Image

    frames = tmp_path / "frames"
    frames.mkdir()
    Image.new("1", (11000, 11000)).save(frames / "0000.png")  # 121 Mpx, a few KB on disk
    assert (frames / "0000.png").stat().st_size < 200_000
    line = _fit(inputs, tmp_path, capsys, video=frames)
    assert "0000.png [size]" in line and "11000x11000" in line
    with pytest.raises(FormatError, match="11000x11000"):
        load_video_inputs(frames, inputs / "camera.json")


def test_the_camera_reader_refuses_a_fifo(inputs, tmp_path):
    import os

    os.mkfifo(tmp_path / "cam.json")
    with pytest.raises(FormatError, match="FIFO"):
        load_video_inputs(inputs / "frames", tmp_path / "cam.json")
    with pytest.raises(InputError, match="does not exist"):
        load_video_inputs(tmp_path / "none.mp4", inputs / "camera.json")
