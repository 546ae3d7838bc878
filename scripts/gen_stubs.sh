#!/usr/bin/env bash
# Regenerates python/dsr/_core.pyi from the built module (run after scripts/dev_build.sh; needs pybind11-stubgen).
set -euo pipefail
cd "$(dirname "$0")/.."
out=$(mktemp -d)
PYTHONPATH=python pybind11-stubgen dsr._core -o "$out"
mv "$out/dsr/_core.pyi" python/dsr/_core.pyi
