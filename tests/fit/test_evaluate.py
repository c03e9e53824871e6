"""Evaluation: metrics against independent computations, and `evaluate` / `rigpapr eval` on a tiny case."""

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from rigpapr_fit.evaluate import evaluate
from rigpapr_fit.evaluate.metrics import bbox_diagonal, chamfer, image_metrics
from rigpapr_io.errors import InputError


def test_chamfer_matches_brute_force_float64():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(300, 3)) * [3, 1, 2]
    y = rng.normal(size=(411, 3)) * [3, 1, 2] + 0.1
    d = np.linalg.norm(x[:, None] - y[None], axis=-1)  # brute force, float64
    s = 2.5
    c = chamfer(x, y, s)
    a = np.mean(d.min(1) ** 2) / s**2
    b = np.mean(d.min(0) ** 2) / s**2
    assert c.chamfer == pytest.approx(a + b, rel=1e-12)
    assert c.pred_to_gt == pytest.approx(a, rel=1e-12)
    assert c.mean_distance == pytest.approx(
        0.5 * (d.min(1).mean() + d.min(0).mean()) / s, rel=1e-12
    )
    assert chamfer(x, x, 1.0).chamfer == 0.0
    assert bbox_diagonal(np.array([[0, 0, 0], [3, 4, 12.0]])) == pytest.approx(13.0)
    with pytest.raises(InputError, match="pred"):
        chamfer(np.zeros((0, 3)), y, 1.0)


def test_psnr_ssim_against_skimage():
    from skimage.metrics import peak_signal_noise_ratio, structural_similarity

    rng = np.random.default_rng(1)
    a = rng.random((40, 48, 3))
    b = np.clip(a + rng.normal(size=a.shape) * 0.05, 0, 1)
    m = image_metrics(torch.as_tensor(b), torch.as_tensor(a))
    assert m.psnr == pytest.approx(peak_signal_noise_ratio(a, b, data_range=1.0), abs=1e-6)
    # skimage with the same definition: Gaussian 11x11 sigma 1.5, population covariance, valid windows
    ref = structural_similarity(
        a,
        b,
        data_range=1.0,
        channel_axis=2,
        gaussian_weights=True,
        sigma=1.5,
        use_sample_covariance=False,
    )
    assert m.ssim == pytest.approx(ref, abs=2e-3)
    assert m.lpips is None


# ----------------------------------------------------------------------------- a tiny synthetic case
def _asset():
    from rigpapr_io.asset import (
        Animation,
        PointCloud,
        RendererState,
        RiggedPointAsset,
        Skeleton,
        Skin,
    )
    from rigpapr_io.kinematics import axis_angle_to_quat
    from rigpapr_io.render.renderer import PAPRRenderer
    from rigpapr_io.render.settings import RendererSettings

    torch.manual_seed(0)
    rng = np.random.default_rng(2)
    n = 600
    pos = rng.normal(size=(n, 3)) * [0.5, 0.25, 0.25] + [0.5, 0, 0]
    skel = Skeleton.from_joint_positions(["hips", "tail"], [-1, 0], [[0, 0, 0], [0.5, 0, 0]])
    dense = np.stack(
        [1 / (1 + np.exp(8 * (pos[:, 0] - 0.5))), 1 - 1 / (1 + np.exp(8 * (pos[:, 0] - 0.5)))], 1
    )
    skin = Skin.from_dense(dense, 2)
    t = 3
    aa = np.zeros((t, 2, 3))
    aa[:, 1, 2] = np.linspace(0, 0.6, t)
    rot = axis_angle_to_quat(torch.as_tensor(aa)).numpy()
    anim = Animation.from_rotations(
        "walk", 10.0, skel, rot, np.zeros((t, 3)) + [[0.0, 0.0, 0.0]], 0
    )
    settings = replace(RendererSettings.preset("cpu"), bkg_logit=0.0, feature_dim=8, K=8)
    r = PAPRRenderer(settings)
    st, w = r.to_state()
    pc = PointCloud(
        pos.astype(np.float32),
        rng.normal(size=(n, 8)).astype(np.float32),
        (rng.random(n) * 3).astype(np.float32),
    )
    return RiggedPointAsset(pc, skel, skin, [anim], RendererState(st, w), name="tiny")


def _write_gt(root, asset, clip_asset=None, novel=1, size=16):
    """A ground-truth folder in the `rigpapr synth` layout, rendered from ``clip_asset`` (default asset)."""
    from rigpapr_fit.synth.files import save_npz, save_png
    from rigpapr_io.camera import Camera, save_camera
    from rigpapr_io.render.renderer import renderer_from_asset_state

    src = clip_asset or asset
    r = renderer_from_asset_state(src.renderer)
    t = src.clip(0).num_frames
    cams = [
        Camera.from_fov(Camera.look_at([0.5, 0.4, 3.0], [0.5, 0, 0]), size, size, 0.7, "driving")
    ]
    cams += [
        Camera.from_fov(
            Camera.look_at([2.5, 0.8, 1.5], [0.5, 0, 0]), size, size, 0.7, f"novel_{k:02d}"
        )
        for k in range(novel)
    ]
    folders = [root / "video" / "frames"] + [
        root / "gt" / "novel" / f"cam_{k:02d}" for k in range(novel)
    ]
    save_camera(cams[0], root / "video" / "camera.json")
    for k in range(novel):
        save_camera(cams[k + 1], folders[k + 1] / "camera.json")
    samples = []
    for f in range(t):
        x = src.pose(f)
        samples.append(x)
        for cam, folder in zip(cams, folders):
            with torch.no_grad():
                img = (
                    r.render_image(
                        torch.as_tensor(x),
                        torch.as_tensor(src.points.features),
                        torch.as_tensor(src.points.influence),
                        cam,
                    )
                    .rgb.clamp(0, 1)
                    .numpy()
                )
            save_png(folder / f"{f:04d}.png", img)
    save_npz(root / "gt" / "surface.npz", samples=np.stack(samples).astype(np.float32))
    a = src.clip(0)
    save_npz(
        root / "gt" / "joints.npz",
        names=np.asarray(src.skeleton.names),
        local_rotations=a.rotations,
        local_translations=a.translations,
        times=np.arange(t) / a.fps,
        world_matrices=np.stack([src.joint_world(f) for f in range(t)]),
        inverse_bind_matrices=np.linalg.inv(src.skeleton.bind_matrices),
    )
    (root / "manifest.json").write_text(
        json.dumps({"clip": {"name": a.name}, "frames": {"count": t}})
    )
    return cams


def test_evaluate_perfect_and_perturbed(tmp_path):
    from PIL import Image

    asset = _asset()
    _write_gt(tmp_path / "gt", asset)
    rep = evaluate(asset, tmp_path / "gt", out_dir=tmp_path / "out")
    assert [v.name for v in rep.views] == ["driving", "cam_00"]
    # the GT is the asset's own render quantised to 8 bits: PSNR ~ quantisation noise, SSIM ~ 1, Chamfer 0
    assert all(v.psnr.min() > 45 for v in rep.views)
    assert all(v.ssim.min() > 0.995 for v in rep.views)
    np.testing.assert_array_equal(rep.chamfer, 0.0)
    assert rep.lpips_status.startswith(("absent", "available"))
    for f in (
        "report.md",
        "metrics.csv",
        "metrics.json",
        "contact_sheet.png",
        "images/driving/0002.png",
    ):
        assert (tmp_path / "out" / f).exists(), f
    sheet = np.asarray(Image.open(tmp_path / "out" / "contact_sheet.png"))
    assert sheet.shape[1] == 3 * (16 + 2 + 16)  # 3 frames of GT | render side by side
    csv_rows = (tmp_path / "out" / "metrics.csv").read_text().strip().splitlines()
    assert len(csv_rows) == 1 + 2 * 3 + 3

    # perturb the motion: Chamfer and PSNR against independent computations
    bad = replace(
        asset,
        animations=[
            replace(
                asset.clip(0),
                translations=asset.clip(0).translations + [0.05, 0, 0],
                binding_frame=None,
            )
        ],
    )
    rep2 = evaluate(bad, tmp_path / "gt")
    gt_samples = np.load(tmp_path / "gt" / "gt" / "surface.npz")["samples"].astype(np.float64)
    d0 = np.linalg.norm(gt_samples[0].max(0) - gt_samples[0].min(0))
    for f in range(3):
        x = bad.pose(f).astype(np.float64)
        dm = np.linalg.norm(x[:, None] - gt_samples[f][None], axis=-1)
        ref = (np.mean(dm.min(1) ** 2) + np.mean(dm.min(0) ** 2)) / d0**2
        assert rep2.chamfer[f] == pytest.approx(ref, rel=1e-9)
    assert rep2.chamfer.min() > 0
    from rigpapr_io.render.renderer import renderer_from_asset_state

    r = renderer_from_asset_state(bad.renderer)
    with torch.no_grad():
        img = (
            r.render_image(
                torch.as_tensor(bad.pose(1)),
                torch.as_tensor(bad.points.features),
                torch.as_tensor(bad.points.influence),
                rep2_cam(tmp_path),
            )
            .rgb.clamp(0, 1)
            .numpy()
        )
    tgt = (
        np.asarray(Image.open(tmp_path / "gt" / "video" / "frames" / "0001.png"), np.float64) / 255
    )
    assert rep2.views[0].psnr[1] == pytest.approx(
        -10 * np.log10(np.mean((img - tgt) ** 2)), abs=1e-3
    )
    assert rep2.views[0].psnr.mean() < rep.views[0].psnr.mean() - 10


def rep2_cam(tmp_path):
    from rigpapr_io.camera import load_camera

    return load_camera(tmp_path / "gt" / "video" / "camera.json")


def test_repose_by_joint_names_and_cli(tmp_path, capsys):
    from rigpapr_fit.cli import main
    from rigpapr_io.asset import Animation
    from rigpapr_io.kinematics import axis_angle_to_quat

    asset = _asset()
    # an unseen clip on the same skeleton: the GT is rendered from it
    aa = np.zeros((2, 2, 3))
    aa[:, 1, 1] = [0.3, -0.4]
    unseen = Animation.from_rotations(
        "run",
        12.0,
        asset.skeleton,
        axis_angle_to_quat(torch.as_tensor(aa)).numpy(),
        [[0, 0.1, 0], [0, 0.2, 0]],
        None,
    )
    gt_asset = replace(asset, animations=[unseen])
    _write_gt(tmp_path / "run", asset, clip_asset=gt_asset, novel=0)
    rep = evaluate(asset, tmp_path / "run", mode="repose", lpips=False)
    assert rep.clip == "run" and rep.frames == 2
    np.testing.assert_allclose(rep.chamfer, 0.0, atol=1e-12)
    assert rep.views[0].psnr.min() > 45
    assert rep.lpips_status.startswith("absent")
    # fit mode on the same GT is wrong motion -> worse
    rep_fit = evaluate(asset, tmp_path / "run", lpips=False)
    assert rep_fit.chamfer.max() > 1e-4
    # an asset with other joint names cannot be re-posed by name
    from rigpapr_io.asset import Skeleton

    other = replace(
        asset, skeleton=Skeleton.from_joint_positions(["a", "b"], [-1, 0], [[0, 0, 0], [0.5, 0, 0]])
    )
    with pytest.raises(InputError, match="joint names"):
        evaluate(other, tmp_path / "run", mode="repose")
    # the CLI verb on a written asset
    from rigpapr_io.formats import save

    p_run = save(asset, tmp_path / "tiny_run.glb")
    assert (
        main(
            [
                "eval",
                str(p_run),
                "--gt",
                str(tmp_path / "run"),
                "--mode",
                "repose",
                "--quiet",
                "--no-lpips",
            ]
        )
        == 0
    )
    capsys.readouterr()

    p = save(asset, tmp_path / "tiny.glb")
    _write_gt(tmp_path / "walk", asset, novel=0)
    assert (
        main(
            [
                "eval",
                str(p),
                "--gt",
                str(tmp_path / "walk"),
                "--out",
                str(tmp_path / "cli"),
                "--quiet",
                "--no-lpips",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "training view" in out and "Chamfer" in out
    assert (tmp_path / "cli" / "report.md").exists()
    assert main(["eval", str(p), "--gt", str(tmp_path / "missing")]) == 1


def _rotated_frames_skeleton(skel):
    """The same bones as ``skel`` (hips at the origin, tail at +x) with other joint-local frames: the hips'
    frame turned 90 deg about z, the tail's 40 deg about x in world (as an artist's rig differs from a
    RigNet text rig, whose rest rotations are identity)."""
    from scipy.spatial.transform import Rotation

    from rigpapr_io.asset import Skeleton

    ra = Rotation.from_euler("z", 90, degrees=True)
    rc = Rotation.from_euler("x", 40, degrees=True)
    q = lambda r: np.roll(r.as_quat(), 1)  # noqa: E731  scipy xyzw -> wxyz
    t_tail = ra.inv().apply(skel.bind_matrices[1, :3, 3])
    rest_t = np.array([[0, 0, 0], t_tail])
    rest_q = np.array([q(ra), q(ra.inv() * rc)])
    bind = np.tile(np.eye(4), (2, 1, 1))
    bind[0, :3, :3] = ra.as_matrix()
    bind[1, :3, :3] = rc.as_matrix()
    bind[1, :3, 3] = skel.bind_matrices[1, :3, 3]
    return Skeleton(skel.names, skel.parents, rest_t, rest_q, np.ones((2, 3)), bind)


def test_repose_is_independent_of_the_rigs_joint_frames(tmp_path):
    """The GT skeleton has the asset's bones and names but other joint-local frames: re-posing maps the GT's
    world-space motion, so the asset reproduces the GT exactly (copying local rotations would not)."""
    from scipy.spatial.transform import Rotation

    from rigpapr_io.asset import Animation

    asset = _asset()
    sk2 = _rotated_frames_skeleton(asset.skeleton)
    np.testing.assert_allclose(
        sk2.bind_matrices[:, :3, 3], asset.skeleton.bind_matrices[:, :3, 3], atol=1e-6
    )
    # a clip on the rotated-frame skeleton: both joints turn about their own local axes
    rots = []
    for f in range(3):
        lh = Rotation.from_quat(np.roll(sk2.rest_rotations[0], -1)) * Rotation.from_rotvec(
            [0, 0.2 * f, 0]
        )
        lt = Rotation.from_quat(np.roll(sk2.rest_rotations[1], -1)) * Rotation.from_rotvec(
            [0.3 * f, 0, 0.1 * f]
        )
        rots.append([np.roll(lh.as_quat(), 1), np.roll(lt.as_quat(), 1)])
    trans = np.broadcast_to(sk2.rest_translations, (3, 2, 3)).copy()
    trans[:, 0] = [[0, 0, 0], [0.05, 0, 0], [0.1, 0.02, 0]]
    clip = Animation("turn", 10.0, np.array(rots), trans, np.ones((3, 2, 3)))
    gt_asset = replace(asset, skeleton=sk2, animations=[clip])
    _write_gt(tmp_path / "gt", asset, clip_asset=gt_asset, novel=0)
    # the GT's world motion of the points, independently: W(t) W_bind^-1 applied with the skin's weights
    w = asset.skin.dense(2)
    x0 = asset.points.positions.astype(np.float64)
    for f in range(3):
        m = [gt_asset.joint_world(f)[b] @ np.linalg.inv(sk2.bind_matrices[b]) for b in range(2)]
        ref = sum(w[:, b : b + 1] * (x0 @ m[b][:3, :3].T + m[b][:3, 3]) for b in range(2))
        np.testing.assert_allclose(gt_asset.pose(f), ref, atol=1e-5)
    rep = evaluate(asset, tmp_path / "gt", mode="repose", lpips=False)
    np.testing.assert_allclose(rep.chamfer, 0.0, atol=1e-12)
    assert rep.views[0].psnr.min() > 45
    first = evaluate(
        asset, tmp_path / "gt", mode="repose", lpips=False, max_frames=2
    )  # a fit of 2 frames
    assert first.frames == 2 and len(first.chamfer) == 2
    np.testing.assert_allclose(first.views[0].psnr, rep.views[0].psnr[:2])
    # the local rotations copied across rigs (the old behaviour) would be a different motion
    copied = replace(
        asset,
        animations=[
            Animation.from_rotations(
                "copy", 10.0, asset.skeleton, clip.rotations, trans[:, 0], None
            )
        ],
    )
    assert np.abs(copied.pose(2) - gt_asset.pose(2)).max() > 0.05
    # an asset bound in another pose is refused with the way out named; a given reference is checked
    from rigpapr_fit.evaluate import reference_from_ground_truth

    moved = replace(
        asset, skeleton=replace(asset.skeleton, bind_matrices=asset.skeleton.bind_matrices + 0.0)
    )
    moved.skeleton.bind_matrices[1, :3, 3] += [0, 0.2, 0]
    with pytest.raises(InputError, match="--reference"):
        evaluate(moved, tmp_path / "gt", mode="repose", lpips=False)
    ref = reference_from_ground_truth(tmp_path / "gt", 0)
    assert (
        evaluate(
            asset, tmp_path / "gt", mode="repose", lpips=False, reference_world=ref
        ).chamfer.max()
        < 1e-12
    )
    with pytest.raises(InputError, match="reference pose"):
        evaluate(moved, tmp_path / "gt", mode="repose", lpips=False, reference_world=ref)
