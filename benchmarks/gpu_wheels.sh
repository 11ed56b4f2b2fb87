#!/usr/bin/env bash
# Download (here, with the registry) what benchmarks/gpu_check.sh installs on an accelerator machine without
# network: gymnasium, mujoco, tensorboardX, tqdm and their dependencies, as wheels for CPython 3.12 on x86_64
# Linux, into benchmarks/.wheels-py312 (ignored by git; carry it to the device). JAX, optax and numpy are
# already there and are not downloaded.
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-python3}"
"$PY" -m pip download -q --only-binary=:all: --python-version 3.12 --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux2014_x86_64 --platform manylinux_2_17_x86_64 \
  -d benchmarks/.wheels-py312 gymnasium mujoco tensorboardX tqdm
du -sh benchmarks/.wheels-py312
