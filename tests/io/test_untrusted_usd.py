"""USD files read as untrusted: a numFrames of 1e9 and renderer weight shapes that are negative or
overflow int64 are refused naming the attribute, before anything is sized by them."""

from __future__ import annotations

import pytest

import rigpapr_io
from rigpapr_io.errors import FormatError
from rigpapr_io.synthetic import random_asset
from rigpapr_io.untrusted import ReaderBug


@pytest.fixture(scope="module")
def usda(tmp_path_factory):
    d = tmp_path_factory.mktemp("usdseed")
    rigpapr_io.save(random_asset(n=20, k=2, b=3, frames=3, clips=1, d=4, seed=5), d / "a.usda")
    return (d / "a.usda").read_text()


def _load_with(tmp_path, text, old, new):
    assert old in text
    p = tmp_path / "m.usda"
    p.write_text(text.replace(old, new, 1))
    with pytest.raises(FormatError) as e:
        rigpapr_io.load(p)
    assert not isinstance(e.value, ReaderBug), str(e.value)
    return str(e.value)


@pytest.mark.parametrize("value", ["1000000000", "-1", "0", "4"])
def test_num_frames_must_match_the_samples(usda, tmp_path, value):
    msg = _load_with(
        tmp_path, usda, "int rigpapr:numFrames = 3", f"int rigpapr:numFrames = {value}"
    )
    assert (
        "rigpapr:numFrames" in msg
        and f"numFrames {value}" in msg
        and "3 authored time samples" in msg
    )


@pytest.mark.parametrize(
    "shape", ["[-16, -8]", "[9223372036854775807, 9223372036854775807]", "[16, 8, 0]"]
)
def test_renderer_shapes(usda, tmp_path, shape):
    msg = _load_with(
        tmp_path,
        usda,
        "rigpapr:renderer:w0000:shape = [16, 8]",
        f"rigpapr:renderer:w0000:shape = {shape}",
    )
    assert "w0000" in msg and ("negative dimension" in msg or "values for shape" in msg), msg
