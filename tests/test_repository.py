"""The repository stands on its own: a user's clone has no folder beside it and no machine paths."""

from __future__ import annotations

import re
import subprocess

import pytest

from testkit import FOX, PAPR_OFFICIAL, ROOT, SAM, SIMPLE_SKIN

OUTSIDE = re.compile(rb"\.\./shared|shared/(assets|fixtures|docs)|/(work)/")


def _tracked() -> list[str]:
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True
        ).stdout
    except (OSError, subprocess.CalledProcessError) as e:  # a source tarball, not a clone
        pytest.skip(f"not a git checkout: {e}")
    return [p for p in out.decode().split("\0") if p]


def test_no_tracked_file_reaches_outside_the_repository():
    bad = []
    for rel in _tracked():
        path = ROOT / rel
        if path.is_symlink() or not path.is_file():
            continue
        data = path.read_bytes()
        if b"\0" in data[:8192]:  # binary
            continue
        for n, line in enumerate(data.splitlines(), 1):
            if OUTSIDE.search(line):
                bad.append(f"{rel}:{n}: {line.decode(errors='replace').strip()[:120]}")
    assert not bad, "paths outside the repository:\n" + "\n".join(bad)


def test_bundled_subjects_and_fixtures_are_in_the_repository_with_credits():
    for p in (
        FOX,
        SAM,
        SIMPLE_SKIN,
        PAPR_OFFICIAL / "model.pth",
        PAPR_OFFICIAL / "reference_renders.npz",
    ):
        assert p.is_file() and p.stat().st_size > 1000, p
    credits = (ROOT / "assets" / "CREDITS.md").read_text()
    for name in ("Fox.glb", "Sam.glb", "SimpleSkin.gltf"):
        assert f"`{name}`" in credits, name
