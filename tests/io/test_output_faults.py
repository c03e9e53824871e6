"""Writes that fail cleanly: a target under a file or onto a folder, a full disk (a real tmpfs, and
RLIMIT_FSIZE in a subprocess), a broken stdout pipe, and a writer killed with SIGKILL mid-write."""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import rigpapr_io
from rigpapr_io.atomic import PARTIAL, atomic_path
from rigpapr_io.errors import FormatError
from rigpapr_io.synthetic import random_asset
from rigpapr_fit.state_io import save_state, load_state

from testkit import FOX

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}


def _cli(*args, preexec_fn=None, timeout=300):
    return subprocess.run(
        [sys.executable, "-m", "rigpapr_fit.cli", *map(str, args)],
        capture_output=True,
        text=True,
        env=ENV,
        timeout=timeout,
        preexec_fn=preexec_fn,
        stdin=subprocess.DEVNULL,
    )


def _one_error_line(r, *needles):
    assert r.returncode == 1, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    for n in needles:
        assert str(n) in lines[0], (n, lines[0])


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if PARTIAL in p.name)


def test_convert_to_a_path_under_a_file_or_onto_a_folder(tmp_path):
    (tmp_path / "file.txt").write_text("x")
    _one_error_line(
        _cli("convert", FOX, tmp_path / "file.txt" / "out.usdc"),
        "file.txt/out.usdc",
        "is a file, not a folder",
    )
    (tmp_path / "dir.glb").mkdir()
    _one_error_line(_cli("convert", FOX, tmp_path / "dir.glb"), "dir.glb", "is a directory")
    assert _leftovers(tmp_path) == [] and (tmp_path / "dir.glb").is_dir()


def test_validate_json_into_a_missing_folder_is_written(tmp_path):
    out = tmp_path / "missing" / "deeper" / "report.json"
    r = _cli("validate", FOX, "--json", out)
    assert r.returncode in (0, 1) and "Traceback" not in r.stderr, r.stderr
    import json

    assert json.loads(out.read_text())["path"].endswith("Fox.glb")


def test_info_into_a_closed_pipe_is_quiet(tmp_path):
    p = subprocess.run(
        f"{sys.executable} -m rigpapr_fit.cli info {FOX} | head -1",
        shell=True,
        capture_output=True,
        text=True,
        env=ENV,
        timeout=300,
    )
    assert p.stdout.count("\n") == 1 and "Fox" in p.stdout
    assert "Traceback" not in p.stderr and "BrokenPipe" not in p.stderr, p.stderr


@pytest.fixture
def full_disk(tmp_path):
    """A 4 MiB tmpfs (a real ENOSPC); skipped where this process may not mount."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mnt)], capture_output=True, text=True
    )
    if r.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {r.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(
            ["umount", "-l", str(mnt)], capture_output=True
        )  # lazy: USD may still map a file


def _fill(mnt: Path, leave: int) -> None:
    st = os.statvfs(mnt)
    free = st.f_bavail * st.f_frsize
    with open(mnt / "filler", "wb") as f:
        f.write(b"\0" * max(0, free - leave))


@pytest.mark.parametrize("suffix", [".glb", ".gltf", ".usdc"])
def test_a_full_disk_is_a_project_error_and_the_old_file_survives(full_disk, suffix):
    small, big = (
        random_asset(n=50, k=2, b=4, frames=2, seed=1),
        random_asset(n=60000, k=4, b=8, frames=4, seed=2),
    )
    target = full_disk / f"asset{suffix}"
    rigpapr_io.save(small, target)
    before = sorted(p.name for p in full_disk.iterdir())
    old_bytes = {p.name: p.read_bytes() for p in full_disk.iterdir()}
    _fill(full_disk, 64 << 10)
    with pytest.raises(
        FormatError, match=r"small/asset\.[^:]*: .*write the file: .*No space left on device"
    ):
        rigpapr_io.save(big, target)
    (full_disk / "filler").unlink()
    assert sorted(p.name for p in full_disk.iterdir()) == before  # no temp file, no new sidecar
    assert {p.name: p.read_bytes() for p in full_disk.iterdir()} == old_bytes
    assert rigpapr_io.load(target).differences(small, weight_tol=1e-6) == []


def test_a_full_disk_while_checkpointing(full_disk):
    ck = full_disk / "checkpoint.pt"
    save_state(ck, {"version": 2, "x": np.zeros(10)})
    _fill(full_disk, 32 << 10)
    with pytest.raises(FormatError, match="checkpoint.pt.*No space left"):
        save_state(ck, {"version": 2, "x": np.zeros(1 << 20)})
    (full_disk / "filler").unlink()
    assert _leftovers(full_disk) == [] and load_state(ck)["x"].shape == (10,)


def _limit_file_size():
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit then fails with EFBIG
    resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))


@pytest.mark.parametrize("suffix", [".glb", ".gltf", ".usdc"])
def test_convert_past_the_file_size_limit_exits_1(tmp_path, suffix):
    src = tmp_path / "big.glb"
    rigpapr_io.save(random_asset(n=20000, k=4, b=8, frames=4, seed=2), src)
    target = tmp_path / f"out{suffix}"
    target.write_bytes(b"old")
    before = sorted(p.name for p in tmp_path.iterdir())
    r = _cli("convert", src, target, preexec_fn=_limit_file_size)
    _one_error_line(r, tmp_path / "out.", "too large")
    assert sorted(p.name for p in tmp_path.iterdir()) == before and target.read_bytes() == b"old"


WRITER = """
import sys
from rigpapr_io.atomic import atomic_path
with atomic_path(sys.argv[1]) as tmp, open(tmp, "wb") as f:
    f.write(b"half" * 100000)
    f.flush()
    print("writing", flush=True)
    sys.stdin.read()  # killed here
"""


def test_kill_9_mid_write_leaves_a_named_partial_that_the_next_write_removes(tmp_path):
    target = tmp_path / "asset.glb"
    rigpapr_io.save(random_asset(n=50, k=2, b=4, frames=2, seed=1), target)
    procs = []
    for _ in range(2):
        p = subprocess.Popen(
            [sys.executable, "-c", WRITER, str(target)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=ENV,
            text=True,
        )
        assert p.stdout.readline().strip() == "writing"
        procs.append(p)
    procs[0].kill()
    procs[0].wait(60)
    parts = _leftovers(tmp_path)
    assert len(parts) == 2 and all(n.startswith(".asset.glb." + PARTIAL) for n in parts), parts
    # the next write removes the dead writer's file and leaves the live one's alone
    other = tmp_path / "other.glb"  # a write to another target removes nothing of this one
    rigpapr_io.save(random_asset(n=50, k=2, b=4, frames=2, seed=1), other)
    assert len(_leftovers(tmp_path)) == 2
    rigpapr_io.save(random_asset(n=60, k=2, b=4, frames=2, seed=3), target)
    assert _leftovers(tmp_path) == [p for p in parts if f".{procs[1].pid}." in p]
    procs[1].kill()
    procs[1].wait(60)
    rigpapr_io.save(random_asset(n=60, k=2, b=4, frames=2, seed=3), target)
    assert _leftovers(tmp_path) == []
    assert rigpapr_io.load(target).num_points == 60


def test_atomic_path_error_names_the_target(tmp_path):
    (tmp_path / "x.bin").write_bytes(b"")
    with pytest.raises(FormatError, match="x.bin/y.*is a file, not a folder"):
        with atomic_path(tmp_path / "x.bin" / "y"):
            pass
