"""`rigpapr view`: the three.js page, its server, and its pixels against an independent render.

The browser tests open the page in headless Chromium (playwright-core from tools/node, the
system's Chromium) and compare screenshots of the skinned proxy with a brute-force numpy
rasterization of the proxy read from the file and skinned in float64 (tests/interop_ref.py).
A deliberately broken export (proxy JOINTS_0 rotated by one joint) must fail the same comparison.
Set RIGPAPR_TEST_DUMP=DIR to keep the side-by-side images (page | reference) for a person.
"""

from __future__ import annotations

import json
import os
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

import interop_ref as R

from rigpapr_io import save  # noqa: E402
from rigpapr_io.camera import Camera, save_camera  # noqa: E402
from rigpapr_io.colorspace import linear_to_srgb  # noqa: E402
from rigpapr_io.cli import main as cli_main  # noqa: E402
from rigpapr_io.commands import view  # noqa: E402
from rigpapr_io.errors import FormatError, InputError  # noqa: E402
from rigpapr_io.synthetic import random_asset  # noqa: E402

from testkit import SAMPLES  # noqa: E402

MIN_IOU, MAX_COLOR = 0.97, 0.02
SAMPLE_CLOUD = SAMPLES / "fox" / "cloud.usdc"


def _dump(name: str, shot, ref) -> None:
    d = os.environ.get("RIGPAPR_TEST_DUMP")
    if d:
        Path(d).mkdir(parents=True, exist_ok=True)
        R.save_side_by_side(Path(d) / name, shot, ref)


def _asset():
    a = random_asset(n=80, k=4, b=8, frames=4, clips=2, d=8, seed=3)
    rng = np.random.default_rng(7)
    a.points.colors = rng.uniform(0.05, 0.75, size=(a.num_points, 3)).astype(
        np.float32
    )  # none near the white background
    return a


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    d = tmp_path_factory.mktemp("view")
    asset = _asset()
    glb = d / "asset.glb"
    save(asset, glb)
    bad = d / "broken.glb"
    R.corrupt_proxy_joints(glb, bad)
    center = asset.points.positions.mean(0)
    cam = Camera.from_fov(
        Camera.look_at(center + [1.0, 1.5, 12.0], center), 160, 120, 0.8, name="test"
    )
    save_camera(cam, d / "cam.json")
    return {
        "dir": d,
        "asset": asset,
        "glb": glb,
        "bad": bad,
        "camera": cam,
        "proxy": R.read_proxy(glb),
    }


def _reference(case, frame, clip=0):
    px = case["proxy"]  # COLOR_0 is linear; the page shows it sRGB-encoded
    return R.rasterize(
        R.proxy_at(case["asset"], px, frame, clip),
        px.faces,
        linear_to_srgb(px.colors),
        case["camera"],
    )


# ----------------------------------------------------------------------------- no browser
def _fake_three(root: Path) -> Path:
    for f in view._THREE_FILES:
        (root / f).parent.mkdir(parents=True, exist_ok=True)
        (root / f).write_text("// stub file for the resolver test\n")
    return root


def test_three_dir_precedence(tmp_path, monkeypatch):
    a, b = _fake_three(tmp_path / "a" / "three"), _fake_three(tmp_path / "b" / "three")
    monkeypatch.setenv("RIGPAPR_THREE_DIR", str(b))
    assert view.resolve_three_dir(a) == a.resolve()  # --three wins over the environment
    assert view.resolve_three_dir(None) == b.resolve()
    assert (
        view.resolve_three_dir(tmp_path / "a") == a.resolve()
    )  # a node_modules-like parent is accepted
    with pytest.raises(InputError, match="three.module.js"):
        view.resolve_three_dir(tmp_path / "nothing")
    monkeypatch.delenv("RIGPAPR_THREE_DIR")
    cache = tmp_path / "cache"
    _fake_three(cache / "node_modules" / "three")
    assert (
        view.resolve_three_dir(None, cache_dir=cache, search_source=False)
        == cache / "node_modules" / "three"
    )


def test_three_missing_without_npm_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.delenv("RIGPAPR_THREE_DIR", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))  # no npm on PATH
    with pytest.raises(InputError, match="'npm' is not on PATH"):
        view.resolve_three_dir(None, cache_dir=tmp_path / "cache", search_source=False)
    with pytest.raises(InputError, match="three.js not found"):
        view.resolve_three_dir(
            None, cache_dir=tmp_path / "cache", search_source=False, install=False
        )


def test_camera_param_is_row_major_cam_to_world(case):
    cam = case["camera"]
    p = view.camera_param(cam)
    assert np.array_equal(np.array(p["m"]).reshape(4, 4), cam.cam_to_world)
    assert (p["w"], p["h"], p["fx"], p["cy"]) == (cam.width, cam.height, cam.fx, cam.cy)
    q = dict(x.split("=", 1) for x in view.page_query(camera=cam, frame=2, exact=True).split("&"))
    assert q["frame"] == "2" and q["exact"] == "1"


def _get(url):
    try:
        with urllib.request.urlopen(url, timeout=10) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, b""


def test_server_routes_and_confinement(case, tmp_path):
    three = _fake_three(tmp_path / "three")
    (tmp_path / "secret.js").write_text("secret")
    with view.ViewerServer(case["glb"], three, camera=case["camera"]) as srv:
        assert srv.httpd.server_address[0] == "127.0.0.1"
        base = srv.base_url
        code, body = _get(base)
        assert (
            code == 200 and b'type="importmap"' in body and b"/three/build/three.module.js" in body
        )
        assert _get(base + "viewer.js")[0] == 200
        assert _get(base + "asset.glb") == (200, case["glb"].read_bytes())
        code, body = _get(base + "camera.json")
        assert json.loads(body) == view.camera_param(case["camera"])
        assert _get(base + "three/build/three.module.js")[0] == 200
        for evil in (
            "three/../secret.js",
            "three/%2e%2e/secret.js",
            "three/..%2fsecret.js",
            "etc/passwd",
            "three/build/../../secret.js",
        ):
            assert _get(base + evil)[0] == 404, evil


def test_cli_refuses_bad_input_before_launching_anything(case, tmp_path, capsys):
    assert cli_main(["view", str(tmp_path / "missing.glb"), "--no-browser"]) == 1
    assert "does not exist" in capsys.readouterr().err
    junk = tmp_path / "junk.glb"
    junk.write_bytes(b"not a glb at all")
    assert cli_main(["view", str(junk), "--frame-png", str(tmp_path / "x.png")]) == 1
    assert "junk.glb" in capsys.readouterr().err
    assert (
        cli_main(["view", str(case["glb"]), "--frame-png", str(tmp_path / "x.png"), "--frame", "9"])
        == 1
    )
    err = capsys.readouterr().err
    assert "--frame 9" in err and "0..3" in err
    assert (
        cli_main(["view", str(case["glb"]), "--frame-png", str(tmp_path / "x.png"), "--clip", "5"])
        == 1
    )
    assert "--clip 5" in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists()
    with pytest.raises(FormatError):
        view.check_glb(junk)


def test_check_glb_summary(case):
    s = view.check_glb(case["glb"])
    assert s["skinned_proxy"] and s["clips"] == ["clip0", "clip1"] and s["frames"] == [4, 4]
    assert Camera.from_json(s["camera"]).width == case["asset"].cameras[0].width


# ----------------------------------------------------------------------------- in Chromium
def _browser_skip():
    why = R.node_available("playwright-core", "three")
    if why:
        return why
    if R.chromium_path() is None:
        return "no Chromium on PATH (Debian: apt-get install chromium)"
    return None


needs_browser = pytest.mark.skipif(_browser_skip() is not None, reason=str(_browser_skip()))


@pytest.fixture(scope="module")
def shots(case):
    """One Chromium session: the good asset at two frames of clip 0 and one of clip 1, the broken
    asset at the same frames, and the interactive page driven through its controls."""
    d = case["dir"]
    three = view.resolve_three_dir()
    with (
        view.ViewerServer(case["glb"], three) as good,
        view.ViewerServer(case["bad"], three) as bad,
    ):
        opts = dict(camera=case["camera"], exact=True, skeleton=False)
        job = {
            "chromium": R.chromium_path(),
            "pages": [
                {"url": good.url(**opts), "frames": [1, 3], "out": str(d / "good")},
                {
                    "url": good.url(**opts, clip=1),
                    "clip": 1,
                    "frames": [2],
                    "out": str(d / "good_clip1"),
                },
                {"url": bad.url(**opts), "frames": [1, 3], "out": str(d / "bad")},
                {
                    "url": good.url(frame=0),
                    "frames": [],
                    "out": str(d / "ui"),
                    "ui": True,
                    "width": 900,
                    "height": 700,
                },
            ],
        }
        (d / "job.json").write_text(json.dumps(job))
        out = R.run_node("view_shot.mjs", d / "job.json")
    for p in out["pages"]:
        assert p["error"] is None, (p["error"], p["logs"])
    return out


@needs_browser
def test_page_matches_independent_render(case, shots):
    page = shots["pages"][0]
    assert page["info"]["threeRevision"] == view.THREE_VERSION.split(".")[1]
    assert page["info"]["canvas"] == [case["camera"].width, case["camera"].height]
    refs = {}
    for f, png in zip((1, 3), page["shots"]):
        shot = R.load_png(png)
        assert shot.shape == (120, 160, 3)
        refs[f] = _reference(case, f)
        c = R.compare(shot, *refs[f])
        _dump(f"view_good_f{f}.png", shot, refs[f][0])
        assert c.ref_pixels > 1500  # the subject covers a good part of the image
        assert c.iou >= MIN_IOU and c.color_mae <= MAX_COLOR, c
    # the comparison discriminates: frame 3's image is not frame 1's reference
    cross = R.compare(R.load_png(page["shots"][1]), *refs[1])
    assert cross.iou < 0.85, cross


@needs_browser
def test_page_second_clip(case, shots):
    page = shots["pages"][1]
    shot = R.load_png(page["shots"][0])
    ref = _reference(case, 2, clip=1)
    c = R.compare(shot, *ref)
    _dump("view_good_clip1_f2.png", shot, ref[0])
    assert c.iou >= MIN_IOU and c.color_mae <= MAX_COLOR, c


@needs_browser
def test_broken_export_fails_the_comparison(case, shots):
    for f, png in zip((1, 3), shots["pages"][2]["shots"]):
        shot = R.load_png(png)
        ref = _reference(case, f)
        c = R.compare(shot, *ref)
        _dump(f"view_broken_f{f}.png", shot, ref[0])
        assert not c.ok(MIN_IOU, MAX_COLOR), c
        assert c.iou < 0.85, c


@needs_browser
def test_page_controls(case, shots):
    ui = shots["pages"][3]["ui"]
    nb = case["asset"].num_joints
    before = ui["before"]
    assert before["skinnedMeshes"] == 1 and before["points"] == 1
    assert (
        before["bones"] == nb and before["skeletonHelperBones"] == nb and before["skeletonVisible"]
    )
    assert before["playing"] is False and before["frame"] == 0
    assert [c["name"] for c in before["clips"]] == ["clip0", "clip1"] and before["clipOptions"] == 2
    assert before["slider"]["max"] == 3
    assert ui["afterPlayClick"]["playing"] is True
    assert ui["afterPauseClick"]["playing"] is False
    assert ui["afterSlider"]["frame"] == 3 and ui["afterSlider"]["playing"] is False
    assert ui["afterClipSelect"]["clip"] == 1 and ui["afterClipSelect"]["frame"] == 0
    assert ui["clipSelectorVisible"]


@needs_browser
def test_frame_png_command(case, tmp_path):
    out = tmp_path / "frame2.png"
    code = cli_main(
        [
            "view",
            str(case["glb"]),
            "--frame-png",
            str(out),
            "--frame",
            "2",
            "--camera",
            str(case["dir"] / "cam.json"),
        ]
    )
    assert code == 0 and out.is_file()
    shot = R.load_png(out)
    assert shot.shape == (120, 160, 3)
    ref = _reference(case, 2)
    c = R.compare(shot, *ref)
    _dump("view_frame_png_f2.png", shot, ref[0])
    assert c.iou >= MIN_IOU and c.color_mae <= MAX_COLOR, c


@needs_browser
def test_frame_png_from_usd_converts(case, tmp_path):
    usd = tmp_path / "asset.usdc"
    save(case["asset"], usd)
    out = tmp_path / "usd_frame1.png"
    assert (
        cli_main(
            [
                "view",
                str(usd),
                "--frame-png",
                str(out),
                "--frame",
                "1",
                "--camera",
                str(case["dir"] / "cam.json"),
            ]
        )
        == 0
    )
    c = R.compare(R.load_png(out), *_reference(case, 1))
    assert c.iou >= MIN_IOU, c


# ----------------------------------------------------------------------------- a real subject
def _fox_view(camera_index: int, scale: int = 2):
    from rigpapr_io import load

    cloud = load(SAMPLE_CLOUD)
    c = cloud.cameras[camera_index]
    return cloud, Camera(
        c.cam_to_world,
        c.fx * scale,
        c.fy * scale,
        c.cx * scale,
        c.cy * scale,
        c.width * scale,
        c.height * scale,
        f"view{camera_index}",
    )


def _papr_render(cloud, cam) -> np.ndarray:
    import torch

    from rigpapr_io.render import renderer_from_asset_state

    r = renderer_from_asset_state(cloud.renderer)
    with torch.no_grad():
        im = r.render_image(
            *(
                torch.as_tensor(x)
                for x in (cloud.points.positions, cloud.points.features, cloud.points.influence)
            ),
            cam,
        )
    return im.rgb.double().numpy()


@needs_browser
def test_pretrained_cloud_with_baked_colours_shows_the_subject(tmp_path):
    """`convert --bake-colors` of the sample's pretrained cloud, shown by `view --frame-png`, against the
    project's own PAPR render of the same camera (three of the cloud's training cameras, 256x256):
    the silhouettes (pixels off the white background) overlap and the mean colours over them agree;
    without colours the page is blank (white on white), and a flat grey proxy fails the colour check."""
    from rigpapr_io import load

    glb, plain, grey = tmp_path / "fox.glb", tmp_path / "plain.glb", tmp_path / "grey.glb"
    assert cli_main(["convert", str(SAMPLE_CLOUD), str(glb), "--bake-colors"]) == 0
    baked = load(glb)
    assert baked.points.colors is not None
    save(load(SAMPLE_CLOUD), plain)
    baked.points.colors = np.full_like(baked.points.colors, 0.6)
    save(baked, grey)
    ious, maes, mean_ds = [], [], []
    for ci in (0, 21, 42):
        cloud, cam = _fox_view(ci)
        save_camera(cam, tmp_path / "cam.json")
        ref = _papr_render(cloud, cam)
        got = {}
        for name, path in (
            (("baked", glb), ("plain", plain), ("grey", grey)) if ci == 42 else (("baked", glb),)
        ):
            out = tmp_path / f"{name}{ci}.png"
            assert (
                cli_main(
                    [
                        "view",
                        str(path),
                        "--frame-png",
                        str(out),
                        "--camera",
                        str(tmp_path / "cam.json"),
                    ]
                )
                == 0
            )
            got[name] = R.load_png(out)
        _dump(f"view_fox_baked_cam{ci}.png", got["baked"], ref)
        mr, ms = R.image_mask(ref), R.image_mask(got["baked"])
        assert mr.sum() > 2000  # the subject covers a good part of the view
        ious.append(R.iou(ms, mr))
        both = ms & mr
        maes.append(float(np.abs(got["baked"][both] - ref[both]).mean()))
        mean_ds.append(float(np.abs(got["baked"][both].mean(0) - ref[both].mean(0)).max()))
        if ci == 42:
            assert (
                R.image_mask(got["plain"]).sum() < 0.02 * mr.sum()
            )  # the blank page of a cloud without colours
            mg = R.image_mask(got["grey"]) & mr
            assert np.abs(got["grey"][mg].mean(0) - ref[mg].mean(0)).max() > 0.25
    assert min(ious) >= 0.6 and np.mean(ious) >= 0.75, ious
    assert max(mean_ds) <= 0.15, mean_ds
    assert max(maes) <= 0.2, maes
