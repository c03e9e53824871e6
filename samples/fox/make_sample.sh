#!/usr/bin/env bash
# Regenerate samples/fox from assets/Fox.glb: the Walk driving clip (16 frames, 128x128)
# with its ground truth, and the static cloud trained with `rigpapr pretrain --preset quick`.
#   usage (from the repository root):  bash samples/fox/make_sample.sh [--threads 1]
# Extra arguments go to `rigpapr pretrain` (e.g. --threads 1 on a CPU shared with other jobs).
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(cd "$HERE/../.." && pwd)"
FOX="${FOX_GLB:-$ROOT/assets/Fox.glb}"
WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT

# every camera (ring, driving, novel) at the same distance, so the static cloud is trained at
# the scale the driving video sees it; a mildly corrupted depth for robustness measurements
rigpapr synth "$FOX" --clip Walk --frames 16 --size 128 --camera-distance 255 --corrupt-depth mild \
    --out "$WORK/fox_walk" --quiet
rigpapr pretrain "$WORK/fox_walk/static" --out "$WORK/cloud.usdc" --preset quick --points 8000 "$@"

# keep the sample small (a few MB): the driving clip, the static training/test views, the
# novel-view / joint / track ground truth, the skinned surface with 4,000 samples per frame;
# the video rasters are left out (re-run `rigpapr synth` for them).
rm -rf "$HERE/video" "$HERE/static" "$HERE/gt"
cp -r "$WORK/fox_walk/video" "$WORK/fox_walk/static" "$HERE/"
mkdir -p "$HERE/gt"
cp -r "$WORK/fox_walk/gt/novel" "$WORK/fox_walk/gt/joints.npz" "$WORK/fox_walk/gt/tracks.npz" "$HERE/gt/"
# the skinned surface for Chamfer distance, with the first 4,000 of its 10,000 iid surface samples
python - "$WORK/fox_walk/gt/surface.npz" "$HERE/gt/surface.npz" <<'PY'
import sys, numpy as np
d = dict(np.load(sys.argv[1]))
S = 4000
d["samples"], d["sample_face"], d["sample_barycentric"] = d["samples"][:, :S], d["sample_face"][:S], d["sample_barycentric"][:S]
np.savez_compressed(sys.argv[2], **d)
PY
# record the source relative to the repository, not as this machine's absolute path
python - "$WORK/fox_walk/manifest.json" "$HERE/manifest.json" <<'PY'
import json, sys
m = json.load(open(sys.argv[1]))
m["subject"]["source"] = m["settings"]["source"] = "assets/Fox.glb"
json.dump(m, open(sys.argv[2], "w"), indent=2)
PY
cp "$WORK/cloud.usdc" "$HERE/cloud.usdc"
cp "$WORK/cloud_preview.png" "$HERE/cloud_preview.png"
cp "$WORK/cloud_curve.png" "$HERE/cloud_curve.png"
cp "$WORK/cloud_metrics.json" "$HERE/cloud_metrics.json"
echo "samples/fox regenerated ($(du -sh "$HERE" | cut -f1))"
