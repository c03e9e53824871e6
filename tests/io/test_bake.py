"""Per-point colours baked from the renderer (rigpapr_io.render.bake), checked against colours known
in closed form: a renderer whose value network ignores the ray and maps each feature vector to a
fixed colour."""

import numpy as np
import pytest

import rigpapr_io
from rigpapr_io.asset import PointCloud, RendererState, static_asset
from rigpapr_io.colorspace import linear_to_srgb, srgb_to_linear
from rigpapr_io.errors import InputError
from rigpapr_io.render.bake import (
    BakeSettings,
    bake_colors,
    fibonacci_directions,
    with_baked_colors,
)


from fitkit import chain_points, tiny_renderer

SMALL = BakeSettings(views=8, size=32)


def _value_colour(r, f: np.ndarray) -> np.ndarray:
    """The renderer's colour for feature vector f, from its weights: the value net's only non-zero
    input weights are those of the feature (tiny_renderer), one linear layer."""
    layer = r.nets.value.layers[0]
    w, b = (
        layer.weight.detach().numpy().astype(np.float64),
        layer.bias.detach().numpy().astype(np.float64),
    )
    return w[:, -len(f) :] @ f + b


def test_srgb_round_trip_and_known_values():
    x = np.linspace(0, 1, 101)
    assert np.allclose(linear_to_srgb(srgb_to_linear(x)), x, atol=1e-12)
    assert np.isclose(srgb_to_linear(0.5), 0.214041, atol=1e-6) and srgb_to_linear(1.0) == 1.0


def test_fibonacci_directions_cover_the_sphere():
    d = fibonacci_directions(200)
    assert np.allclose(np.linalg.norm(d, axis=1), 1) and np.abs(d.mean(0)).max() < 0.02


def test_one_colour_cloud_bakes_to_that_colour_linear():
    r = tiny_renderer(0)
    pts = chain_points(600)
    f0 = np.array([0.3, -0.2, 0.5, 0.1, -0.4, 0.2, 0.0, 0.3])
    c = _value_colour(r, f0)
    assert np.all((c > 0.05) & (c < 0.95)), c
    b = bake_colors(r, pts, np.tile(f0, (600, 1)), np.ones(600), SMALL)
    assert b.colors.dtype == np.float32 and b.colors.shape == (600, 3)
    np.testing.assert_allclose(b.colors, np.tile(srgb_to_linear(c), (600, 1)), atol=2e-4)
    assert b.filled < 600 // 2 and len(b.cameras) == 8


def test_two_parts_keep_their_own_colours():
    r = tiny_renderer(1)
    pts = chain_points(800, seed=2)
    left = pts[:, 0] < 1.0
    pts[~left, 0] += 3.0  # two pieces far apart (3 units > the renderer's reach)
    fa, fb = np.full(8, 0.6), np.full(8, -0.6)
    feats = np.where(left[:, None], fa, fb)
    b = bake_colors(r, pts, feats, np.ones(800), SMALL)
    np.testing.assert_allclose(
        b.colors[left], np.tile(srgb_to_linear(_value_colour(r, fa)), (left.sum(), 1)), atol=2e-3
    )
    np.testing.assert_allclose(
        b.colors[~left],
        np.tile(srgb_to_linear(_value_colour(r, fb)), ((~left).sum(), 1)),
        atol=2e-3,
    )
    # points no ray attended took their nearest attended neighbour's colour
    assert (b.weight == 0).sum() == b.filled


def test_with_baked_colors_only_when_needed(tmp_path, capsys):
    r = tiny_renderer(0)
    st, wts = r.to_state()
    pts = chain_points(300)
    pc = PointCloud(pts, np.full((300, 8), 0.2, np.float32), np.ones(300, np.float32))
    a = static_asset(pc, RendererState(st, wts))
    b = with_baked_colors(a, SMALL)
    assert (
        a.points.colors is None
        and b.points.colors is not None
        and b.points.positions is a.points.positions
    )
    assert with_baked_colors(b, SMALL) is b  # already coloured
    bare = static_asset(PointCloud(pts, np.zeros((300, 0)), np.ones(300)))
    assert with_baked_colors(bare) is bare  # no renderer: nothing to bake from
    with pytest.raises(InputError):
        BakeSettings(views=0)
    from rigpapr_fit.cli import main

    p = rigpapr_io.save(bare, tmp_path / "bare.usdc")
    assert main(["convert", str(p), str(tmp_path / "b.glb"), "--bake-colors"]) == 1
    assert "bare.usdc" in capsys.readouterr().err
