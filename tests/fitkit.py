"""A tiny subject for the fit's tests: a 3-joint capsule chain, a small random PAPR renderer and a
target video rendered with the *same* renderer under a known motion; shared by the tests under tests/fit."""

from __future__ import annotations

import numpy as np
import torch

from rigpapr_io.asset import (
    PointCloud,
    RendererState,
    RiggedPointAsset,
    Skeleton,
    Skin,
    static_asset,
)
from rigpapr_io.camera import Camera, save_camera
from rigpapr_io.render import PAPRRenderer, RendererSettings

from rigpapr_fit.fit import FitSettings, Phase1Settings, Phase2Settings, VideoInputs
from rigpapr_fit.fit.model import TorchRig
from rigpapr_fit.priors.tracking import Tracks

JOINTS = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
PARENTS = [-1, 0, 1]


def tiny_renderer(seed: int = 0) -> PAPRRenderer:
    """A real PAPRRenderer with hand-set weights that make it behave like a trained one: the attention
    score decreases with the ray-to-point distance (key = Σ_c cos(t_c) + 3, from the PE(t) terms, constant
    query), and the colour is a fixed random linear function of the point's feature. (Untrained random
    weights give attention that can *grow* with distance, which no fit can invert.)"""
    s = RendererSettings(
        K=8,
        feature_dim=8,
        pe_key=(1, 1, 1),
        pe_query=1,
        pe_value=(1, 1),
        coord_scale=10.0,
        kq_width=8,
        kq_depth=2,
        kq_out=8,
        kq_layernorm=False,
        value_width=8,
        value_depth=1,
        attn_dim=4,
        value_skip=None,
        max_ray_distance=2.0,
        bkg_logit=0.0,
    )
    r = PAPRRenderer(s)
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for prm in r.nets.parameters():
            prm.zero_()
        n = r.nets
        t_off = 2 * 3 * (2 * 1 + 1)  # after PE(p) and PE(s), each 3 coords x (2L + 1)
        for c in range(3):
            n.key.layers[0].weight[0, t_off + c * 3 + 2] = 1.0  # cos(2^0 t_c)
        n.key.layers[0].bias[0] = 3.0
        n.key.layers[1].weight[0, 0] = 1.0
        n.w_k.weight[0, 0] = 1.0
        n.w_q.bias[0] = 2.0  # logit = 2 * attn_scale(0.5) * key * tau = key * tau
        v_feat = 2 * 3 * (2 * 1 + 1)
        n.value.layers[0].weight[:, v_feat:] = 0.3 * torch.randn(3, 8, generator=g)
        n.value.layers[0].bias[:] = 0.5
    return r


def chain_points(n: int = 1200, seed: int = 0) -> np.ndarray:
    """Points on an elliptic tube (semi-axes 0.3 in y, 0.12 in z: not symmetric about its axis, so a
    twist is visible) around the segment x in [0, 3], with a bump on the tip for orientation."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-0.1, 3.1, n)
    a = rng.uniform(0, 2 * np.pi, n)
    ry = 0.3 * (1 + 0.5 * np.exp(-(((x - 2.6) / 0.2) ** 2)) * (np.cos(a) > 0))
    return np.stack([x, ry * np.cos(a), 0.12 * np.sin(a)], 1).astype(np.float32)


def chain_weights(points: np.ndarray) -> np.ndarray:
    """Dense [N, 3] weights: soft partition of x at 1 and 2."""
    x = points[:, 0].astype(np.float64)
    s1 = 1 / (1 + np.exp(-(x - 1.0) / 0.05))
    s2 = 1 / (1 + np.exp(-(x - 2.0) / 0.05))
    w = np.stack([1 - s1, s1 - s2, s2], 1)
    w = np.clip(w, 0, None)
    return (w / w.sum(1, keepdims=True)).astype(np.float32)


def tiny_assets(n: int = 1200, seed: int = 0):
    """(cloud asset with renderer, rig asset) of the chain."""
    pts = chain_points(n, seed)
    rng = np.random.default_rng(seed + 1)
    # features vary smoothly over the surface (like a real texture: colour bands, not per-point noise)
    x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
    feats = np.stack(
        [
            np.sin(2.5 * x),
            np.cos(2.5 * x),
            np.sin(6 * y),
            np.cos(4 * x + 3 * y),
            np.sign(z),
            np.sin(1.3 * x + 5 * z),
            np.cos(7 * y),
            0.1 * rng.normal(size=n),
        ],
        1,
    ).astype(np.float32)
    tau = rng.uniform(0.8, 1.2, n).astype(np.float32)
    r = tiny_renderer(seed)
    st, wts = r.to_state()
    cloud = static_asset(PointCloud(pts, feats, tau), RendererState(st, wts))
    skel = Skeleton.from_joint_positions(["root", "mid", "tip"], PARENTS, JOINTS)
    rig = RiggedPointAsset(
        cloud.points, skel, Skin.from_dense(chain_weights(pts), 3), [], cloud.renderer
    )
    return cloud, rig


def tiny_camera(size: int = 40) -> Camera:
    c2w = Camera.look_at([1.5, 0.4, 6.0], [1.5, 0.0, 0.0])
    return Camera.from_fov(c2w, size, size, np.deg2rad(36.0), name="drive")


def surface_depth(points: np.ndarray, camera, mask: np.ndarray) -> np.ndarray:
    """[H, W] z of the nearest point projecting into each pixel inside ``mask`` (0 elsewhere and in holes):
    the depth of the visible surface, which is what a depth sensor or a monocular depth model measures."""
    uv, z = camera.project(points)
    u, v = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    ok = (z > 0) & (u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height)
    out = np.full((camera.height, camera.width), np.inf)
    np.minimum.at(out, (v[ok], u[ok]), z[ok])
    out[~np.isfinite(out) | ~mask] = 0.0
    return out.astype(np.float32)


def render_video(
    cloud, rig, camera, omegas, roots, depth_scale: float | None = 2.5, depth_kind: str = "surface"
):
    """Render frames (and a depth prior of arbitrary scale) of the rig under known poses.

    omegas [T, B, 3]; roots [T, 3]. depth_kind: "surface" (:func:`surface_depth`, like a real depth prior) or
    "rendered" (the renderer's depth: a weighted mean of the attended points along each ray, so it lies
    behind the front-most points by a fraction of the subject's thickness). Returns VideoInputs (masks from
    alpha)."""
    r = PAPRRenderer.from_state(cloud.renderer.settings, cloud.renderer.weights)
    tr = TorchRig.from_skeleton(rig.skeleton)
    w = torch.as_tensor(rig.skin.dense(rig.num_joints))
    p0 = torch.as_tensor(cloud.points.positions)
    f = torch.as_tensor(cloud.points.features)
    t = torch.as_tensor(cloud.points.influence)
    frames, masks, depth = [], [], []
    with torch.no_grad():
        for om, rt in zip(omegas, roots):
            p = tr.deform(
                p0,
                w,
                torch.as_tensor(om, dtype=torch.float32),
                torch.as_tensor(rt, dtype=torch.float32),
            )
            im = r.render_image(p, f, t, camera)
            frames.append(im.rgb.numpy())
            masks.append(im.alpha.numpy() > 0.5)
            if depth_kind == "surface":
                d = surface_depth(p.numpy(), camera, masks[-1])
            elif depth_kind == "rendered":
                d = im.depth.numpy()
            else:
                raise ValueError(f"depth_kind: 'surface' or 'rendered', got {depth_kind!r}")
            depth.append(d * (depth_scale or 1.0))
    return VideoInputs(
        np.stack(frames),
        camera,
        np.stack(masks),
        np.stack(depth) if depth_scale is not None else None,
        None,
        10.0,
    )


def tiny_settings(p1_iters: int = 120, p2_iters: int = 0, **kw) -> FitSettings:
    s = FitSettings(
        phase1=Phase1Settings(
            iterations=p1_iters,
            lr_start=2e-2,
            lr_end=1e-3,
            patches=4,
            patch_size=12,
            depth_points=512,
            w_lpips=0.0,
        ),
        phase2=Phase2Settings(
            enabled=p2_iters > 0,
            iterations=p2_iters,
            patches=4,
            patch_size=12,
            depth_points=512,
            track_points=128,
            arap_points=256,
            w_lpips=0.0,
            lr_mlp=1e-3,
            lr_logits=2e-2,
        ),
        preset="test",
        device="cpu",
        checkpoint_every=10,
        write_preview=False,
        num_threads=1,
    )
    for k, v in kw.items():
        setattr(s, k, v)
    return s


def truth_points(cloud, rig, omega, root) -> np.ndarray:
    """The exact points [N, 3] of ``cloud`` under ``rig`` posed by (omega [B, 3], root [3]), in float64."""
    tr = TorchRig.from_skeleton(rig.skeleton, dtype=torch.float64)
    return tr.deform(
        torch.as_tensor(cloud.points.positions, dtype=torch.float64),
        torch.as_tensor(rig.skin.dense(3), dtype=torch.float64),
        torch.as_tensor(omega, dtype=torch.float64),
        torch.as_tensor(root, dtype=torch.float64),
    ).numpy()


def video3(subject, with_tracks=True, point_ids=True) -> VideoInputs:
    """A 3-frame video of ``subject`` (cloud, rig, camera) bending two joints, with 2D tracks of the front
    points (attached to their point ids, or not)."""
    cloud, rig, cam = subject
    om = np.zeros((3, 3, 3), np.float32)
    om[1, 1] = [0, 0, 0.12]
    om[2, 1] = [0, 0, 0.2]
    om[2, 2] = [0, 0.1, 0.1]
    roots = np.array([[0, 0, 0], [0.02, 0, 0], [0.04, 0.01, 0]], np.float32)
    video = render_video(cloud, rig, cam, om, roots, depth_scale=0.5)
    if with_tracks:
        front = np.flatnonzero(cloud.points.positions[:, 2] > 0.08)[::4]
        tr = np.stack(
            [cam.project(truth_points(cloud, rig, om[f], roots[f])[front])[0] for f in range(3)]
        )
        q = np.c_[np.zeros(len(front)), tr[0]]
        video.tracks = Tracks(
            tr.astype(np.float32),
            np.ones(tr.shape[:2], np.float32),
            q.astype(np.float32),
            front.astype(np.int64) if point_ids else None,
        )
    return video


def small_settings() -> FitSettings:
    """12 + 16 iterations, a checkpoint every 5."""
    s = tiny_settings(12, 16)
    s.checkpoint_every = 5
    return s


def write_inputs(tmp_path, video):
    """Write ``video`` as the files ``rigpapr fit`` reads (frames, masks, depth EXR, tracks) under ``tmp_path``."""
    import OpenEXR
    from PIL import Image

    from rigpapr_fit.priors.tracking import save_tracks

    (tmp_path / "frames").mkdir()
    (tmp_path / "masks").mkdir()
    (tmp_path / "depth").mkdir()
    for f in range(video.num_frames):
        Image.fromarray(np.clip(np.rint(video.frames[f] * 255), 0, 255).astype(np.uint8)).save(
            tmp_path / f"frames/{f:04d}.png"
        )
        Image.fromarray(video.masks[f].astype(np.uint8) * 255).save(tmp_path / f"masks/{f:04d}.png")
        OpenEXR.File(
            {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
            {"Z": video.depth[f].astype(np.float32)},
        ).write(str(tmp_path / f"depth/{f:04d}.exr"))
    save_camera(video.camera, tmp_path / "camera.json")
    save_tracks(tmp_path / "tracks.npz", video.tracks)
