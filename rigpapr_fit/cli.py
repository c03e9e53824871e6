"""The installed ``rigpapr`` console script: the reading verbs of ``rigpapr_io``
plus the verbs that make assets."""

from __future__ import annotations

from rigpapr_io.cli import IO_VERBS, Verb, main as _main

FIT_VERBS: dict[str, Verb] = {
    "synth": Verb(
        "rigpapr_fit.synth.cli", "render a skinned glTF into training data with exact ground truth"
    ),
    "pretrain": Verb(
        "rigpapr_fit.pretrain.cli", "train a static PAPR cloud from NeRF-synthetic data"
    ),
    "rig": Verb("rigpapr_fit.rig.cli", "auto-rig a cloud: skeleton and skinning weights"),
    "fit": Verb(
        "rigpapr_fit.fit.cli", "fit the rig's motion to a fixed-viewpoint video (Phase 1 + Phase 2)"
    ),
    "eval": Verb("rigpapr_fit.evaluate.cli", "score a fitted asset against synthetic ground truth"),
    "batch": Verb(
        "rigpapr_fit.batch.cli",
        "run many subjects through their stages, locally or on a Ray cluster",
    ),
    "demo": Verb("rigpapr_fit.demo", "run the whole pipeline on the bundled samples/fox"),
}

VERBS: dict[str, Verb] = {**FIT_VERBS, **IO_VERBS}


def main(argv: list[str] | None = None) -> int:
    return _main(argv, VERBS)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
