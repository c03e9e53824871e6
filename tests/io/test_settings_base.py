"""rigpapr_io.settings_base: checks declared on the fields, one resolution rule, the same conventions for
the glTF and the USD writer."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from rigpapr_io import gltf, usd
from rigpapr_io.errors import InputError
from rigpapr_io.settings_base import check_options, option, resolve
from rigpapr_io.synthetic import random_asset


@dataclass(frozen=True)
class _S:
    offset: float = option(-1.5, ge=-2.0, le=2.0, unit="m")  # a negative-allowed float
    count: int | None = option(3, ge=1, integer=True, none_ok=True)
    mode: str = option("a", choices=("a", "b"))
    free: str = "anything"

    def __post_init__(self):
        check_options(self)


def test_checks_come_from_the_field_declarations():
    _S()
    _S(offset=-2.0, count=None, mode="b")
    for kw, msg in (
        (dict(offset=-2.5), r"_S\.offset: must be >= -2\.0, got -2\.5"),
        (dict(offset=float("nan")), r"_S\.offset: must be a finite number"),
        (dict(count=0), r"_S\.count: must be >= 1 or None, got 0"),
        (dict(count=2.5), r"_S\.count: must be a whole number"),
        (dict(mode="c"), r"_S\.mode: expected one of \['a', 'b'\], got 'c'"),
        (dict(count="3"), r"_S\.count: must be a finite number"),
    ):
        with pytest.raises(InputError, match=msg):
            _S(**kw)


def test_resolve_presets_instances_and_overrides():
    presets = {"default": _S(), "b": _S(mode="b")}
    assert resolve(_S, presets) is presets["default"]
    assert resolve(_S, presets, "b", {"count": 7}) == _S(mode="b", count=7)
    assert resolve(_S, presets, _S(free="x")).free == "x"
    with pytest.raises(InputError, match=r"unknown thing preset 'c'; presets: \['b', 'default'\]"):
        resolve(_S, presets, "c", kind="thing")
    with pytest.raises(InputError, match=r"unknown thing option\(s\) \['cuont'\]"):
        resolve(_S, presets, None, {"cuont": 1}, kind="thing")
    with pytest.raises(InputError, match="expected _S or a preset name, got int"):
        resolve(_S, presets, 3)
    with pytest.raises(InputError, match="_S.offset"):
        resolve(_S, presets, None, {"offset": 9.0})


def test_the_two_writers_take_the_same_options_and_raise_the_same_error(tmp_path):
    a = random_asset(n=30)
    for mod, suffix, preset, bad in (
        (gltf, ".glb", "no_proxy", "proxy_scale"),
        (usd, ".usdc", "dcc", "proxy_scale"),
    ):
        p = mod.save(a, tmp_path / f"a{suffix}", preset)  # a preset by name, positionally
        assert mod.load(p).differences(a, weight_tol=1e-6) == []
        mod.save(a, tmp_path / f"b{suffix}", settings=mod.PRESETS[preset])
        mod.save(a, tmp_path / f"c{suffix}", preset=preset)
        with pytest.raises(InputError, match="unknown .* writer option"):
            mod.save(a, tmp_path / f"d{suffix}", no_such_option=1)
        with pytest.raises(InputError, match="unknown .* writer preset 'nope'"):
            mod.save(a, tmp_path / f"d{suffix}", "nope")
        with pytest.raises(InputError, match=rf"Settings\.{bad}: must be > 0"):
            mod.save(a, tmp_path / f"d{suffix}", **{bad: -1.0})
        with pytest.raises(InputError, match="not both"):
            mod.save(a, tmp_path / f"d{suffix}", preset, preset=preset)
        assert not (tmp_path / f"d{suffix}").exists()


def test_command_line_choices_are_the_registries():
    import argparse

    from rigpapr_fit import demo
    from rigpapr_fit.fit import cli as fit_cli
    from rigpapr_fit.fit.settings import ABLATIONS, PRESETS as FIT_PRESETS
    from rigpapr_fit.pretrain import cli as pretrain_cli
    from rigpapr_fit.pretrain.settings import PRESETS as PRETRAIN_PRESETS

    def choices(module, dest):
        p = argparse.ArgumentParser()
        module.add_arguments(p)
        return next(a.choices for a in p._actions if a.dest == dest)

    assert sorted(choices(fit_cli, "preset")) == sorted(FIT_PRESETS)
    assert list(choices(fit_cli, "ablation")) == list(ABLATIONS)
    assert sorted(choices(demo, "preset")) == sorted(FIT_PRESETS)
    assert sorted(choices(pretrain_cli, "preset")) == sorted(PRETRAIN_PRESETS)
