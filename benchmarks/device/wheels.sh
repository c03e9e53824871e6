#!/usr/bin/env bash
# Fetch, here, the Python 3.12 x86-64 wheels that the device machine's image lacks (it has torch, numpy,
# scipy, opencv-python-headless, numba, scikit-image, pillow, tqdm, imageio, attrs, packaging, wrapt,
# typing-inspect; it cannot reach a registry), into .whl/ at the repository root (ignored). ~34 MB.
# The device run then installs them with --no-index (benchmarks/device/check.sh).
set -euo pipefail
cd "$(dirname "$0")/../.."
mkdir -p .whl
python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_24_x86_64 \
  --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 --platform manylinux1_x86_64 -d .whl \
  usd-core==26.11 pygltflib==1.16.5 dataclasses-json==0.6.7 marshmallow==3.26.2 Deprecated==1.3.1 \
  trimesh==5.2.5 OpenEXR==3.5.3 robust-laplacian==1.1.0 \
  jsonschema==4.26.0 jsonschema-specifications==2025.9.1 referencing==0.37.0 rpds-py==0.30.0
ls -l .whl
du -sh .whl
