"""Phase 2 variants from one Phase 1: a research probe for issue 5 (Phase 2 only, ~6 min a variant instead of
a whole ~17 min fit on 2 CPU cores).

    python benchmarks/fit_bench.py --configs phase1_only --threads 1 --out runs/p1 [--set seed=1]
    (or --configs builtin_tracks --set phase2.enabled=false, for --config builtin_tracks)
    python benchmarks/phase2_probe.py --phase1 runs/p1/phase1_only/checkpoint.pt --out runs/p2/lr05 \\
        [--set seed=1] [--set phase2.lr_logits=0.05 ...] [--config builtin_tracks] [--resweep]

The checkpoint's Phase 1 (trajectories and the tracks it bound) is loaded in place of ``OUT/CONFIG``'s
checkpoint and fit_bench's configuration ``--config`` (any but ``phase1_only``: ``full``, ground-truth depth
and tracks, the default; ``builtin_tracks``, the built-in tracker's; ``corrupt_depth``, ``no_priors``, ...; the
quick preset plus the given ``--set``, then the configuration's ablation) is resumed from it: Phase
1 is taken as it is, Phase 2 runs with the settings given here,
and the result is scored as fit_bench scores it (training and novel-view PSNR, Chamfer). Phase 1 does not
read any Phase 2 setting, so the Phase 1 of ``phase1_only`` is the Phase 1 that ``full`` would have run
with the same seed and Phase 1 settings (that the two agree is checked: every setting the fit's checkpoint
fingerprint covers, Phase 2's apart, must be the same as the checkpoint's, or the probe refuses).
This bypasses the fit's own guard against
resuming under other settings, which is why it is a benchmark script and not a CLI option.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))


def main(argv=None) -> int:
    import fit_bench

    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--phase1", required=True, help="checkpoint.pt of a fit whose Phase 1 is done")
    ap.add_argument("--out", required=True)
    ap.add_argument("--sample", default=str(ROOT / "samples/fox"))
    ap.add_argument("--frames", type=int, default=16)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument(
        "--config",
        default="full",
        choices=[c for c in fit_bench.CONFIGS if c != "phase1_only"],
        help="fit_bench configuration to resume (its Phase 1 must be the checkpoint's)",
    )
    ap.add_argument("--set", action="append", default=[], metavar="KEY=JSON")
    ap.add_argument(
        "--resweep",
        action="store_true",
        help="drop the checkpoint's second Phase 1 pass (if any) and run the one the settings ask for: "
        "the first pass reads no sweep setting, so a checkpoint made without the sweep (or with "
        "another) is finished as a fit with these settings would be",
    )
    a = ap.parse_args(argv)

    import rigpapr_fit.fit as fitpkg
    from rigpapr_fit.fit import FitSettings
    from rigpapr_fit.fit.api import _settings_for_fingerprint
    from rigpapr_fit.fit.checkpoint import Checkpointer

    src = torch.load(a.phase1, map_location="cpu", weights_only=False)
    if not src.get("phase1", {}).get("done"):
        raise SystemExit(f"{a.phase1}: Phase 1 is not finished in this checkpoint")
    settings_src = Path(a.phase1).parent / "fit_settings.json"
    if not settings_src.exists():
        raise SystemExit(f"{settings_src}: missing (the probe compares Phase 1 settings with it)")
    old = FitSettings.from_json(settings_src.read_text())
    new = fit_bench.config_settings(
        a.config, a.frames, a.threads, a.set
    )  # what fit_bench.run_one will fit

    def before_phase2(s):  # what the checkpoint's fingerprint covers, Phase 2's settings left out
        d = json.loads(_settings_for_fingerprint(s))
        d.pop("phase2")
        if a.resweep:
            d["phase1"].pop("sweep_back_iterations", None)
            d["phase1"].pop("sweep_score_samples", None)
        return d

    if before_phase2(old) != before_phase2(new):
        raise SystemExit(
            "the settings given here differ from the checkpoint's outside Phase 2 (Phase 1, seed, "
            "priors or frames)"
        )
    out = Path(a.out)
    (out / a.config).mkdir(parents=True, exist_ok=True)
    state = {k: v for k, v in src.items() if k != "phase2"}
    if a.resweep:
        state["phase1"] = {k: v for k, v in state["phase1"].items() if k != "swept"}

    real_load = Checkpointer.load

    def load(
        self,
    ):  # take Phase 1 (and its bound tracks) from the source, under this fit's fingerprint
        state["fingerprint"] = self.fingerprint
        self.state = dict(state)
        return True

    real_fit = fitpkg.fit

    def fit(*args, **kw):
        kw["resume"] = True
        return real_fit(*args, **kw)

    Checkpointer.load = load
    fitpkg.fit = fit
    try:
        row = fit_bench.run_one(
            Path(a.sample), a.config, a.frames, out / a.config, a.threads, None, a.set
        )
    finally:
        Checkpointer.load = real_load
        fitpkg.fit = real_fit
    row["probe"] = {"phase1_from": str(a.phase1), "set": a.set, "resweep": a.resweep}
    print("RESULT " + json.dumps(row))
    (out / "row.json").write_text(json.dumps(row, indent=2))
    return 0


if __name__ == "__main__":
    from rigpapr_io.process import tune_process

    tune_process()  # the process-wide tuning the command line applies
    raise SystemExit(main())
