"""NeRF-synthetic loading (compositing, masks, downscale, errors) and the visual-hull initialization."""

import json
import shutil

import numpy as np
import pytest
from PIL import Image

from rigpapr_fit.data import load_views, read_rgba
from rigpapr_fit.data.toy import TOY_SPHERES, write_toy_dataset
from rigpapr_fit.pretrain.init import (
    VoxelHull,
    carve_visual_hull,
    initial_cloud,
    scene_box,
    surface_voxels,
)
from rigpapr_fit.pretrain.trainer import grow_candidates
from rigpapr_io.errors import FormatError, InputError


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return write_toy_dataset(tmp_path_factory.mktemp("toy_data"), size=32, n_train=12, n_test=2)


def _copy(toy, tmp_path):
    dst = tmp_path / "data"
    shutil.copytree(toy, dst)
    return dst


def _sdf(p):
    return np.min([np.linalg.norm(p - c, axis=1) - r for c, r in TOY_SPHERES], axis=0)


def test_load_composites_on_background_and_masks_from_alpha(toy):
    bkg = (0.2, 0.5, 1.0)
    d = load_views(toy, "train", background=bkg)
    assert d.images.shape == (12, 32, 32, 3) and d.masks.shape == (12, 32, 32)
    assert len(d.cameras) == 12 and d.cameras[0].width == 32
    raw = np.asarray(Image.open(d.paths[3]).convert("RGBA"), np.float64) / 255.0
    want = raw[..., :3] * raw[..., 3:] + np.asarray(bkg) * (1 - raw[..., 3:])
    assert np.abs(d.images[3] - want).max() < 1e-6
    assert np.array_equal(d.masks[3], raw[..., 3] >= 0.5)
    assert 0.05 < d.masks.mean() < 0.6  # the subject is there, and so is background


def test_downscale_is_a_box_filter_on_premultiplied_colour(toy):
    full = read_rgba(toy / "train" / "r_0.png").astype(np.float64)
    d = load_views(toy, "train", downscale=2, max_views=12)
    pm = full[..., :3] * full[..., 3:]
    a = full[..., 3].reshape(16, 2, 16, 2).mean(axis=(1, 3))
    pm = pm.reshape(16, 2, 16, 2, 3).mean(axis=(1, 3))
    want = pm + (1 - a[..., None]) * 1.0  # composited on white
    assert np.abs(d.images[0] - want).max() < 1e-5
    c0 = load_views(toy, "train").cameras[0]
    assert d.cameras[0].width == 16 and d.cameras[0].fx == pytest.approx(c0.fx / 2)


def test_missing_folder_and_schema_errors(toy, tmp_path):
    with pytest.raises(InputError, match="transforms_train.json"):
        load_views(tmp_path / "nowhere")
    data = _copy(toy, tmp_path)
    d = json.loads((data / "transforms_train.json").read_text())
    del d["camera_angle_x"]
    (data / "transforms_train.json").write_text(json.dumps(d))
    with pytest.raises(FormatError, match="camera_angle_x"):
        load_views(data)
    d["camera_angle_x"] = 0.7
    d["frames"][1]["transform_matrix"] = [[1, 0, 0], [0, 1, 0]]
    (data / "transforms_train.json").write_text(json.dumps(d))
    with pytest.raises(FormatError, match="frames/1/transform_matrix"):
        load_views(data)


def test_missing_image_and_size_errors(toy, tmp_path):
    data = _copy(toy, tmp_path)
    (data / "train" / "r_4.png").unlink()
    with pytest.raises(InputError, match=r"frames/4/file_path.*r_4.png"):
        load_views(data)
    shutil.copy(toy / "train" / "r_4.png", data / "train" / "r_4.png")
    Image.open(data / "train" / "r_5.png").resize((30, 32)).save(data / "train" / "r_5.png")
    with pytest.raises(InputError, match=r"r_5.png: image is 30x32 .* says 32x32"):
        load_views(data)


def test_rgb_without_alpha_and_empty_mask_errors(toy, tmp_path):
    data = _copy(toy, tmp_path)
    Image.open(data / "train" / "r_2.png").convert("RGB").save(data / "train" / "r_2.png")
    with pytest.raises(InputError, match="r_2.png: image mode RGB has no alpha"):
        load_views(data)
    Image.new("RGBA", (32, 32), (255, 255, 255, 0)).save(data / "train" / "r_2.png")
    with pytest.raises(InputError, match=r"no foreground.*r_2.png"):
        load_views(data)


def test_visual_hull_contains_the_subject_and_hugs_its_surface(toy):
    d = load_views(toy, "train")
    rng = np.random.default_rng(0)
    pts, hull = initial_cloud(d.cameras, d.masks, 2000, rng, resolution=48)
    assert pts.shape == (2000, 3)
    # points lie near the true surface: within a few voxels (the hull of 12 views is larger than the object)
    sd = _sdf(pts)
    assert np.median(np.abs(sd)) < 2 * hull.voxel and np.percentile(sd, 95) < 5 * hull.voxel
    # every voxel deep inside the true object survived the carving
    ijk = np.argwhere(np.ones(hull.occupied.shape, bool))
    c = hull.centres(ijk)
    deep = _sdf(c) < -2 * hull.voxel
    assert deep.sum() > 100
    assert hull.occupied.reshape(-1)[deep].all()
    # and everything far outside was carved away
    far = _sdf(c) > 0.5
    assert not hull.occupied.reshape(-1)[far].any()


def test_scene_box_centres_on_the_optical_axes(toy):
    d = load_views(toy, "train")
    centre, half = scene_box(d.cameras)
    assert np.allclose(centre, [0.15, 0.1, 0.0], atol=1e-6)  # the toy cameras look at this target
    assert half > 1.0


def test_carving_rejects_mismatched_masks(toy):
    d = load_views(toy, "train")
    with pytest.raises(ValueError, match="masks"):
        carve_visual_hull(d.cameras, d.masks[:3], [-1, -1, -1], [1, 1, 1], 8)


def test_surface_voxels_against_bruteforce():
    rng = np.random.default_rng(1)
    occ = rng.random((7, 6, 5)) < 0.6
    got = {tuple(x) for x in surface_voxels(VoxelHull(occ, np.zeros(3), 1.0))}
    want = set()
    for i, j, k in np.argwhere(occ):
        for di, dj, dk in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)):
            a, b, c = i + di, j + dj, k + dk
            inside = 0 <= a < 7 and 0 <= b < 6 and 0 <= c < 5
            if not inside or not occ[a, b, c]:
                want.add((i, j, k))
                break
    assert got == want


def test_grow_candidates_against_bruteforce():
    rng = np.random.default_rng(2)
    p = rng.random((60, 3)) * np.array([1.0, 2.0, 0.5])
    src, nb, w = grow_candidates(p, 7, 10, np.random.default_rng(3))
    dist = np.linalg.norm(p[:, None] - p[None], axis=-1)
    order = np.argsort(dist, axis=1, kind="stable")
    knn_d = np.take_along_axis(dist, order, 1)[:, 1:11]
    spread = knn_d.std(1)
    assert set(src) == set(np.argsort(-spread)[:7])
    for s, n in zip(src, nb):
        assert n[0] == s and set(n) == set(order[s, :3])
    assert np.allclose(w.sum(1), 1) and (w >= 0).all()
