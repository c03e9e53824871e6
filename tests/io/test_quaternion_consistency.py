"""Quaternions accepted slightly off unit length (up to 1e-3) are normalized by the asset model, so
.usdc and .glb store the same unit rotations and pose identically (UsdSkel would otherwise apply a
non-unit quaternion as a rotation times a scale)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import rigpapr_io
from rigpapr_io.asset import Animation
from rigpapr_io.errors import AssetError
from rigpapr_io.synthetic import random_asset


def _off_unit(q, rng, rel=8e-4):
    return (q * (1 + rng.uniform(-rel, rel, q.shape[:-1] + (1,)))).astype(np.float32)


@pytest.fixture(scope="module")
def assets():
    ref = random_asset(n=300, k=4, b=8, frames=5, seed=11)
    rng = np.random.default_rng(0)
    sk = dataclasses.replace(
        ref.skeleton, rest_rotations=_off_unit(ref.skeleton.rest_rotations, rng)
    )
    clips = [dataclasses.replace(a, rotations=_off_unit(a.rotations, rng)) for a in ref.animations]
    off = dataclasses.replace(ref, skeleton=sk, animations=clips)
    return ref, off


def test_the_model_normalizes(assets):
    ref, off = assets
    for q, q_ref in [(off.skeleton.rest_rotations, ref.skeleton.rest_rotations)] + [
        (a.rotations, b.rotations) for a, b in zip(off.animations, ref.animations)
    ]:
        n = np.linalg.norm(q.astype(np.float64), axis=-1)
        assert np.abs(n - 1).max() < 1e-6
        np.testing.assert_allclose(q, q_ref, atol=2e-7)  # the same rotation
    a = ref.animations[0]
    with pytest.raises(AssetError, match="unit length"):
        Animation(a.name, a.fps, a.rotations * 1.01, a.translations, a.scales)
    with pytest.raises(AssetError, match="non-finite"):
        Animation(a.name, a.fps, np.full_like(a.rotations, np.nan), a.translations, a.scales)
    unit = a.rotations.copy()
    assert (
        Animation(a.name, a.fps, unit, a.translations, a.scales).rotations.tobytes()
        == unit.tobytes()
    )


def test_usd_and_gltf_pose_the_same(assets, tmp_path):
    ref, off = assets
    usd, glb = tmp_path / "a.usdc", tmp_path / "a.glb"
    rigpapr_io.save(off, usd)
    rigpapr_io.save(off, glb)
    a_usd, a_glb = rigpapr_io.load(usd), rigpapr_io.load(glb)
    for f in range(ref.clip(0).num_frames):
        p_ref = ref.pose(f).astype(np.float64)
        scale = np.abs(p_ref).max()
        for got in (a_usd.pose(f), a_glb.pose(f)):
            assert np.abs(got - p_ref).max() <= 1e-5 * scale, f
        assert np.abs(a_usd.pose(f) - a_glb.pose(f)).max() <= 1e-5 * scale
    assert rigpapr_io.validate(usd).ok, rigpapr_io.validate(usd).problems
