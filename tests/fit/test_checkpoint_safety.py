"""--resume never unpickles: a checkpoint holds tensors and plain values only and is read with
torch.load(weights_only=True); a planted pickle that would run code is refused and its code never runs."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rigpapr_io.errors import InputError
from rigpapr_fit.fit.checkpoint import CHECKPOINT_VERSION, Checkpointer
from rigpapr_fit.pretrain.pipeline import load_checkpoint
from rigpapr_fit.state_io import decode, encode, load_state, save_state


class _Planted:
    """Unpickling this calls open(marker, "w"): the file appears iff the pickle's code ran."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _plant(path, marker):
    torch.save(
        {"version": CHECKPOINT_VERSION, "fingerprint": "x", "payload": _Planted(marker)}, path
    )


def test_the_planted_file_really_runs_code_when_unpickled(tmp_path):
    # the control: the same file read the unsafe way does create the marker
    ck, marker = tmp_path / "checkpoint.pt", tmp_path / "pwned"
    _plant(ck, marker)
    torch.load(ck, weights_only=False)
    assert marker.exists()


def test_fit_resume_refuses_a_planted_pickle(tmp_path):
    ck, marker = tmp_path / "checkpoint.pt", tmp_path / "pwned"
    _plant(ck, marker)
    with pytest.raises(InputError, match=r"checkpoint\.pt: refused .*could run code"):
        Checkpointer(ck, "x").load()
    assert not marker.exists()


def test_pretrain_resume_refuses_a_planted_pickle(tmp_path):
    ck, marker = tmp_path / "cloud.pretrain.ckpt", tmp_path / "pwned"
    _plant(ck, marker)
    with pytest.raises(InputError, match="refused"):
        load_checkpoint(ck)
    assert not marker.exists()


def test_an_old_format_checkpoint_gets_a_clear_message(tmp_path):
    ck = tmp_path / "checkpoint.pt"
    torch.save(
        {"version": 1, "fingerprint": "x", "lr": np.float64(0.1)}, ck
    )  # numpy scalars pickled
    with pytest.raises(InputError, match="older version of rigpapr"):
        Checkpointer(ck, "x").load()
    save_state(
        ck, {"version": 1, "fingerprint": "x"}
    )  # readable, but a version this one does not read
    with pytest.raises(InputError, match="version 1.*reads version 2"):
        Checkpointer(ck, "x").load()


def test_garbage_and_non_files_are_refused(tmp_path):
    ck = tmp_path / "checkpoint.pt"
    ck.write_bytes(b"\x00garbage" * 10)
    with pytest.raises(InputError, match="not a readable"):
        Checkpointer(ck, "x").load()
    d = tmp_path / "dir.pt"
    d.mkdir()
    with pytest.raises(InputError, match="not a regular file"):
        load_state(d)


def test_state_round_trips_bit_for_bit(tmp_path):
    rng = np.random.default_rng(3)
    st = {
        "version": CHECKPOINT_VERSION,
        "fingerprint": "f",
        "a": rng.standard_normal((3, 4)).astype(np.float32),
        "i": np.arange(5, dtype=np.int64)[::2],
        "s": np.float32(0.1),
        "u": np.uint32(7),
        "rng": rng.bit_generator.state,
        "t": torch.randn(3),
        "nested": [(1, 2.5, None), {"k": np.array([True, False])}],
        "big": 2**127 + 1,
    }
    save_state(tmp_path / "s.pt", st)
    back = load_state(tmp_path / "s.pt")
    assert back["a"].dtype == np.float32 and np.array_equal(back["a"], st["a"])
    assert np.array_equal(back["i"], [0, 2, 4]) and back["i"].dtype == np.int64
    assert type(back["s"]) is np.float32 and back["s"] == st["s"]
    assert type(back["u"]) is np.uint32 and back["u"] == 7
    assert back["rng"] == st["rng"] and back["big"] == 2**127 + 1
    assert torch.equal(back["t"], st["t"])
    assert back["nested"][0] == (1, 2.5, None) and back["nested"][1]["k"].tolist() == [True, False]
    r2 = np.random.default_rng()
    r2.bit_generator.state = back["rng"]
    assert r2.random() == rng.random()


def test_encode_refuses_what_weights_only_could_not_read():
    with pytest.raises(TypeError, match="state.x"):
        encode({"x": object()})
    with pytest.raises(TypeError, match="object arrays"):
        encode({"x": np.array([None])})
    assert decode(encode({"a": [np.int16(3)]}))["a"][0].dtype == np.int16
