#!/usr/bin/env bash
# Developer build without pip: builds dsr_core, its gtest suite and the _core module in build/dev, runs ctest,
# and links the module into python/dsr so that `PYTHONPATH=python python -m pytest tests` uses this tree.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${DSR_DEV_BUILD:-build/dev}
mkdir -p "$BUILD"
cmake -S . -B "$BUILD" -G Ninja -DDSR_BUILD_TESTS=ON -DDSR_BUILD_PYTHON=ON \
  -Dpybind11_DIR="$(python -m pybind11 --cmakedir)" >"$BUILD/configure.log" 2>&1 || { cat "$BUILD/configure.log"; exit 1; }
cmake --build "$BUILD" -j "${DSR_JOBS:-2}"
so=$(ls "$BUILD"/_core*.so)
ln -sf "$(realpath "$so")" python/dsr/
if [ "${1:-}" != "--no-ctest" ]; then ctest --test-dir "$BUILD" --output-on-failure; fi
