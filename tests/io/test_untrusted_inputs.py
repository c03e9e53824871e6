"""Only regular files of a bounded size are read: a FIFO, the zero device or a directory given as the
asset is refused at once by every verb (run as real processes: a hang fails the test by its timeout)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import rigpapr_io
from rigpapr_io.errors import FormatError
from rigpapr_io.untrusted import ReadLimits, check_regular_file

ROOT = Path(__file__).resolve().parents[2]
HANG = 120  # seconds: only reached when a reader blocks, which fails the test


def _cli(*args, cwd=None):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    try:
        return subprocess.run(
            [sys.executable, "-m", "rigpapr_fit.cli", *map(str, args)],
            capture_output=True,
            text=True,
            env=env,
            timeout=HANG,
            cwd=cwd,
            stdin=subprocess.DEVNULL,
        )
    except subprocess.TimeoutExpired:
        pytest.fail(
            f"rigpapr {' '.join(map(str, args))} blocked for {HANG} s instead of refusing the input"
        )


@pytest.fixture(scope="module")
def specials(tmp_path_factory):
    d = tmp_path_factory.mktemp("specials")
    os.mkfifo(d / "fifo.glb")
    os.mkfifo(d / "fifo.usdc")
    (d / "zero.gltf").symlink_to("/dev/zero")
    (d / "dir.glb").mkdir()
    return d


CASES = [
    ("fifo.glb", "FIFO"),
    ("fifo.usdc", "FIFO"),
    ("zero.gltf", "character device"),
    ("dir.glb", "directory"),
]


# every verb with the FIFO (the one that would block), every kind of special file with `info`
VERB_CASES = (
    [(verb, "fifo.glb", "FIFO") for verb in ("info", "validate", "convert", "render", "view")]
    + [("validate", "fifo.usdc", "FIFO")]
    + [("info", name, kind) for name, kind in CASES[1:]]
)


@pytest.mark.parametrize("verb,name,kind", VERB_CASES)
def test_every_verb_refuses_a_special_file_at_once(specials, tmp_path, verb, name, kind):
    src = specials / name
    extra = (
        {
            "convert": [tmp_path / "out.usdc"],
            "render": ["--out", tmp_path / "out.png"],
            "view": ["--no-browser", "--three", tmp_path],
        }[verb]
        if verb in ("convert", "render", "view")
        else []
    )
    r = _cli(verb, src, *extra)
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    line = r.stderr.strip().splitlines()
    assert (
        len(line) == 1 and str(src) in line[0] and kind in line[0] and "regular file" in line[0]
    ), r.stderr
    assert not (tmp_path / "out.usdc").exists()


@pytest.mark.parametrize("name,kind", CASES)
def test_load_and_validate_refuse_a_special_file(specials, name, kind):
    for fn in (rigpapr_io.load, rigpapr_io.validate):
        with pytest.raises(FormatError, match=kind):
            fn(specials / name)


def test_the_size_limit_is_checked_and_overridable(tmp_path, monkeypatch):
    f = tmp_path / "a.glb"
    f.write_bytes(b"x" * 100)
    assert check_regular_file(f) == 100
    with pytest.raises(FormatError, match="100 bytes, more than the limit of 99"):
        check_regular_file(f, limits=ReadLimits(max_file_bytes=99))
    monkeypatch.setenv("RIGPAPR_MAX_FILE_BYTES", "50")
    with pytest.raises(FormatError, match="limit of 50"):
        rigpapr_io.load(f)
    with pytest.raises(FormatError, match="does not exist"):
        check_regular_file(tmp_path / "missing.glb")
