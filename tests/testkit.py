"""Helpers shared by the tests: where the repository's own subjects and fixtures are.

Every path is inside the repository, so a fresh clone has them. A test that needs one of these
files fails when it is missing (it never skips)."""
from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ASSETS = ROOT / "assets"
FOX = ASSETS / "Fox.glb"
SAM = ASSETS / "Sam.glb"
SIMPLE_SKIN = ASSETS / "SimpleSkin.gltf"
PAPR_OFFICIAL = ROOT / "tests" / "fixtures" / "papr-official"
SAMPLES = ROOT / "samples"
# procedural subjects made by this project (rigpapr_fit.synth.make_subject; CC0)
WALKER = ASSETS / "Walker.glb"
HEXAPOD = ASSETS / "Hexapod.glb"
SERPENT = ASSETS / "Serpent.glb"
