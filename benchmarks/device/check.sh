#!/usr/bin/env bash
# The checks that need a CUDA device, as ONE call of the device tool (a session has 15 min of device time,
# 10 min a command). Prepared and run on the CPU here; what it owes is in issue 5 ("the paper preset on a
# CUDA device") and the CUDA tests that CI skips.
#
#   here, once:   bash benchmarks/device/wheels.sh        # the wheels the device image lacks -> .whl/
#   device call:  run(command="bash benchmarks/device/check.sh", carry=[".whl"], timeout_s=595)
#   a next call resumes the paper fit where the last one stopped: copy the returned paper_ckpt.pt to
#                 .devrun/checkpoint.pt (ignored), then
#                 run(command="RESUME=1 bash benchmarks/device/check.sh", carry=[".whl", ".devrun"], timeout_s=595)
#
# Steps (each in the budget left, the fit last): install the wheels; nvidia-smi; the CUDA tests (renderer
# CUDA == CPU, pretrain on CUDA, the fit on CUDA incl. interrupt/resume); the renderer's per-step cost on
# the GPU; then `fit_bench.py --preset paper --configs full` on the Fox sample (FRAMES, default 16) under
# `timeout --signal=INT`, so a fit that does not end in time checkpoints cleanly and is sent back.
# Files back in $OUT (at most 8): check.log, paper.log, paper_row.json (the bench row, when the fit ended),
# paper_ckpt.pt (when it did not), paper_metrics.json, paper_settings.json.
set -uo pipefail
T0=$(date +%s)
LIMIT=${LIMIT:-590}       # seconds this command may take in all (the call's timeout_s, less a margin)
FRAMES=${FRAMES:-16}
DEVICE=${DEVICE:-cuda}    # DEVICE=cpu WHEELS=none LIMIT=150 FRAMES=2: a smoke test of this script on a CPU
WHEELS=${WHEELS:-.whl}
OUT=${OUT:-/tmp/device_out}
mkdir -p "$OUT"
export PYTHONUNBUFFERED=1 TQDM_MININTERVAL=10
log="$OUT/check.log"
left() { echo $(( LIMIT - ($(date +%s) - T0) )); }
{
  echo "== $(date -u +%FT%TZ) $(git rev-parse --short HEAD 2>/dev/null) FRAMES=$FRAMES RESUME=${RESUME:-0}"
  if ls "$WHEELS"/*.whl >/dev/null 2>&1; then
    python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site \
      "$WHEELS"/*.whl || { echo "wheel install failed"; exit 1; }
    export PYTHONPATH=/tmp/site:$PWD
  else
    export PYTHONPATH=$PWD
  fi
  nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || echo "no nvidia-smi"
  python3 -c "import torch, pxr, pygltflib, trimesh, OpenEXR, cv2, jsonschema, rigpapr_io, rigpapr_fit; \
print('torch', torch.__version__, 'cuda', torch.cuda.is_available(), torch.cuda.get_device_name() if torch.cuda.is_available() else '')" \
    || { echo "imports failed"; exit 1; }
  echo "== CUDA tests ($(left) s left)"
  timeout $(( $(left) / 3 )) python3 -m pytest -q -p no:cacheprovider -rs \
    tests/io/test_render.py::test_cuda_matches_cpu tests/fit/test_pretrain.py::test_trains_on_cuda \
    tests/fit/test_fit_e2e.py::test_fit_on_cuda_recovers_the_rotation_and_resumes 2>&1 | tail -25
  echo "== renderer per fit step on the GPU ($(left) s left)"
  timeout 60 python3 benchmarks/fit_bench.py --profile --device "$DEVICE" 2>&1 | tail -5
} > "$log" 2>&1
cat "$log"
# the paper preset's fit, time-boxed: SIGINT makes the fit checkpoint at the next iteration and stop
RUN=/tmp/paper_bench
mkdir -p "$RUN/full"
resume=()
if [ "${RESUME:-0}" = 1 ]; then
  cp .devrun/checkpoint.pt "$RUN/full/checkpoint.pt" && resume=(--resume)
fi
budget=$(( $(left) - 40 ))
if [ "$budget" -lt 30 ]; then
  echo "no time left for the fit (${budget} s)" | tee -a "$log"
  exit 3
fi
echo "== paper preset, full, $FRAMES frames on $DEVICE: ${budget} s for the fit ($(date -u +%T))" | tee -a "$log"
timeout --signal=INT "$budget" python3 benchmarks/fit_bench.py --one full --preset paper --frames "$FRAMES" \
  --out "$RUN" "${resume[@]}" --set "device=\"$DEVICE\"" --set write_preview=false > "$OUT/paper.log" 2>&1
rc=$?
grep '^RESULT ' "$OUT/paper.log" | tail -1 | cut -c8- > "$OUT/paper_row.json"
[ -s "$OUT/paper_row.json" ] || rm -f "$OUT/paper_row.json"
cp "$RUN/full/metrics.json" "$OUT/paper_metrics.json" 2>/dev/null
cp "$RUN/full/fit_settings.json" "$OUT/paper_settings.json" 2>/dev/null
if [ ! -f "$OUT/paper_row.json" ] && [ -f "$RUN/full/checkpoint.pt" ]; then
  cp "$RUN/full/checkpoint.pt" "$OUT/paper_ckpt.pt"
  echo "fit stopped (rc $rc) before the end: checkpoint sent back as paper_ckpt.pt" | tee -a "$log"
fi
grep -o 'phase [12][^|]*|[^]]*]' "$OUT/paper.log" | tail -2 | tee -a "$log"
[ -f "$OUT/paper_row.json" ] && cat "$OUT/paper_row.json"
echo "== done in $(( $(date +%s) - T0 )) s (rc $rc)" | tee -a "$log"
