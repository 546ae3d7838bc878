#!/usr/bin/env bash
# Installs what the tests need and runs the whole suite: the C++ GoogleTest suite (ctest), then pytest.
set -euo pipefail
cd "$(dirname "$0")/.."

if [ ! -f /usr/include/gtest/gtest.h ]; then
  echo "== installing Debian's libgtest-dev"
  if [ "$(id -u)" = 0 ]; then SUDO=""; else SUDO="sudo"; fi
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq libgtest-dev >/dev/null
fi

echo "== pip install torch==2.13.0, then .[test]"
# torch first, pinned: otherwise resolving the package's torch requirement may pull a multi-GB CUDA build
python -m pip install -q --disable-pip-version-check torch==2.13.0
python -m pip install -q --disable-pip-version-check ".[test,warp,deploy]"  # warp: the Warp backend parity tests (CPU); deploy: onnxruntime

echo "== C++ core: build and ctest"
python -m pip install -q --disable-pip-version-check cmeel-eigen cmake ninja
mkdir -p build && cmake -S . -B build/cpp -G Ninja -DDSR_BUILD_TESTS=ON -DDSR_BUILD_PYTHON=OFF >build/cpp-configure.log 2>&1 \
  || { cat build/cpp-configure.log; exit 1; }
cmake --build build/cpp -j "$(nproc)"
ctest --test-dir build/cpp --output-on-failure -j "$(nproc)"

echo "== pytest"
# Run from outside the source tree so the installed wheel (with its compiled _core) is what gets tested.
python -m pytest -q -p no:cacheprovider tests "$@"
