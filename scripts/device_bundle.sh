#!/usr/bin/env bash
# Builds the device bundle: every wheel an air-gapped GPU node lacks for the device check (mujoco, mujoco-core,
# mujoco-warp, warp-lang, rsl-rl-lib and its tensordict/pyvers/GitPython/gitdb/smmap, and the project's compiled
# module), for CPython 3.12, stripped of what the node does not need, packed into one xz archive and cut into parts
# that each fit one call beside the working tree, with manifest.json (docs/warp_backend.md, "Getting onto an
# air-gapped GPU node"). Needs network (pip download) and a C++ compiler; run it from the project's environment.
#
# usage: scripts/device_bundle.sh [--margin-mib M] [--part-bytes N] [--resplit] [OUT_DIR]   (default .device_bundle)
#   --margin-mib M   room left in each call beside the working tree and the part (default 2)
#   --part-bytes N   the parts' size (default: 64 MiB - the working tree - the margin)
#   --resplit        only cut OUT_DIR/work's archive again for the working tree as it is now (seconds; after the
#                    tree grew: `python scripts/device_bundle.py calls --manifest OUT_DIR/manifest.json --repo .`)
# env: DSR_PY312 (a CPython 3.12 to build the project's wheel; default /root/.pyenv/versions/3.12.1/bin/python3.12),
#      PYTHON (the project's environment, whose installed versions pin the unpinned wheels; default python3),
#      XZ_OPTS (default "--x86 --lzma2=preset=9e,dict=256MiB": the x86 filter takes warp.so from 77 to 61 MB)
set -euo pipefail
REPO="$(cd "$(dirname "$0")/.." && pwd)"
MARGIN_MIB=2
PART_BYTES=""
RESPLIT=0
OUT=""
while [ $# -gt 0 ]; do
  case "$1" in
    --margin-mib) MARGIN_MIB="$2"; shift 2 ;;
    --part-bytes) PART_BYTES="$2"; shift 2 ;;
    --resplit) RESPLIT=1; shift ;;
    -h|--help) sed -n '2,17p' "$0"; exit 0 ;;
    -*) echo "device_bundle.sh: unknown option $1" >&2; exit 2 ;;
    *) OUT="$1"; shift ;;
  esac
done
OUT="${OUT:-$REPO/.device_bundle}"
mkdir -p "$OUT"
OUT="$(cd "$OUT" && pwd)"
PY="${PYTHON:-python3}"
PY312="${DSR_PY312:-/root/.pyenv/versions/3.12.1/bin/python3.12}"
HELPER="$REPO/scripts/device_bundle.py"
WORK="$OUT/work"
ARCHIVE_NAME="dsr-device.tar.xz"
# the project's build requirements (pyproject.toml [build-system] gives lower bounds; these are the tested ones)
BUILD_PINS=(scikit-build-core==1.2.1 pybind11==3.1.0 cmeel-eigen==3.4.1 cmeel==0.62.0)
PLATFORMS=(--platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64
           --platform manylinux2014_x86_64 --platform manylinux1_x86_64)
T0=$(date +%s)
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}" CMAKE_BUILD_PARALLEL_LEVEL="${CMAKE_BUILD_PARALLEL_LEVEL:-1}"

if [ "$RESPLIT" = 1 ]; then
  [ -f "$WORK/$ARCHIVE_NAME" ] && [ -f "$WORK/extra.json" ] || { echo "no $WORK/$ARCHIVE_NAME to re-split" >&2; exit 1; }
  XZ_OPTS="$("$PY" -c 'import json, sys; print(json.load(open(sys.argv[1]))["xz"])' "$WORK/extra.json")"
else
echo "== pins (pyproject.toml's, else the installed versions of $PY)"
"$PY" "$HELPER" pins --pyproject "$REPO/pyproject.toml" > "$OUT/pins.txt"
cat "$OUT/pins.txt"

echo "== downloading the cp312 wheels"
rm -rf "$WORK/src" "$WORK/wheels"
mkdir -p "$WORK/src" "$WORK/wheels"
"$PY" -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp "${PLATFORMS[@]}" \
  -d "$WORK/src" -r "$OUT/pins.txt" 2>&1 | grep -v "is ignored" || true
n_want=$(grep -c "==" "$OUT/pins.txt")
n_got=$(ls "$WORK/src"/*.whl | wc -l)
[ "$n_got" = "$n_want" ] || { echo "expected $n_want wheels, got $n_got" >&2; exit 1; }

echo "== building the project's cp312 wheel (one compile job)"
if [ ! -x "$WORK/build-venv/bin/python" ]; then
  "$PY312" -m venv "$WORK/build-venv"
fi
"$WORK/build-venv/bin/pip" install -q "${BUILD_PINS[@]}" 2>&1 | grep -v "is ignored" || true
"$WORK/build-venv/bin/pip" wheel -q --no-build-isolation --no-deps -C build-dir="$WORK/build312" \
  -w "$WORK/src" "$REPO" 2>&1 | grep -v "is ignored" || true
ls "$WORK/src"/dexsynrefine-*-cp312-*.whl >/dev/null
# the git state and the C++ sources the compiled module is built from (kept through a re-split)
"$PY" - "$WORK/build.json" "$REPO" <<'EOF'
import json, sys
sys.path.insert(0, sys.argv[2] + "/scripts")
from device_bundle import git_state, sources_sha256
json.dump({"git": git_state(sys.argv[2]), "core_sources_sha256": sources_sha256(sys.argv[2])}, open(sys.argv[1], "w"))
EOF

echo "== stripping and repacking (stored, so that xz compresses across the wheels)"
for w in "$WORK/src"/*.whl; do
  case "$(basename "$w")" in
    # warp-clang.so is Warp's CPU JIT (the CPU device); the CUDA path compiles with NVRTC inside warp.so.
    # tests/ and examples/ are not imported by warp, mujoco_warp or dsr.
    warp_lang-*) "$PY" "$HELPER" strip "$w" --out "$WORK/wheels" \
                   --drop 'warp/bin/warp-clang.so' 'warp/tests/*' 'warp/examples/*' ;;
    # test_data: the test suite's models (only mujoco_warp's cli imports from it, for an SDF plugin option)
    mujoco_warp-*) "$PY" "$HELPER" strip "$w" --out "$WORK/wheels" --drop 'mujoco_warp/test_data/*' ;;
    # the compiled module only: the working tree that travels with every call holds the Python sources, the
    # configs and the shipped checkpoints (device_check.sh runs them with this module)
    dexsynrefine-*) "$PY" "$HELPER" strip "$w" --out "$WORK/wheels" --keep 'dsr/_core.*.so' ;;
    *) "$PY" "$HELPER" strip "$w" --out "$WORK/wheels" ;;
  esac
done
cp "$OUT/pins.txt" "$WORK/wheels/pins.txt"

XZ_OPTS="${XZ_OPTS:---x86 --lzma2=preset=9e,dict=256MiB}"
echo "== packing (xz $XZ_OPTS, one thread: ~15 min)"
rm -f "$WORK/$ARCHIVE_NAME"
# shellcheck disable=SC2086
tar -C "$WORK" --sort=name --owner=0 --group=0 --numeric-owner --mtime=@0 -cf - wheels \
  | nice xz -T1 $XZ_OPTS -c > "$WORK/$ARCHIVE_NAME"
fi

TREE=$("$PY" "$HELPER" tree-bytes --repo "$REPO")
BUDGET=$(( 64 * 1024 * 1024 - TREE - MARGIN_MIB * 1024 * 1024 ))
PART_BYTES="${PART_BYTES:-$BUDGET}"
[ "$PART_BYTES" -gt 0 ] || { echo "the working tree ($TREE bytes) leaves no room for a part" >&2; exit 1; }
echo "== splitting: working tree $TREE bytes, parts of at most $PART_BYTES bytes"
rm -f "$OUT/$ARCHIVE_NAME".part*
"$PY" "$HELPER" split "$WORK/$ARCHIVE_NAME" --part-bytes "$PART_BYTES" --out "$OUT" >/dev/null
if [ "$RESPLIT" = 0 ]; then
  # the build's record, kept in the manifest through a re-split (which rebuilds nothing): the packing, the pins, the
  # git state and the C++ sources of the compiled module
  "$PY" - "$WORK/extra.json" "$WORK/build.json" "$XZ_OPTS" $(( MARGIN_MIB * 1024 * 1024 )) $(( $(date +%s) - T0 )) \
    "$OUT/pins.txt" <<'EOF'
import json, sys
out, build, xz, margin, built, pins = sys.argv[1:7]
json.dump({"xz": xz, "margin_bytes": int(margin), "built_s": int(built), "pins": open(pins).read().split(),
           **json.load(open(build))}, open(out, "w"), indent=1)
EOF
fi
"$PY" "$HELPER" manifest "$WORK/$ARCHIVE_NAME" --wheels "$WORK/wheels" --parts-dir "$OUT" \
  --budget-bytes "$PART_BYTES" --tree-bytes "$TREE" --out "$OUT/manifest.json" --repo "$REPO" --extra "$WORK/extra.json"

REL="${OUT#"$REPO"/}"
echo "== the calls (carry these, one call each, back to back: the node keeps /tmp only ~30 s after a call)"
"$PY" - "$OUT/manifest.json" "$REL" <<'EOF'
import json, sys
m, rel = json.load(open(sys.argv[1])), sys.argv[2]
for i, parts in enumerate(m["calls"]):
    print(f"call {i + 1}: carry {json.dumps([f'{rel}/manifest.json'] + [f'{rel}/{p}' for p in parts])}")
print(f"archive {m['archive']['bytes']} bytes, sha256 {m['archive']['sha256']}")
EOF
echo "== done in $(( $(date +%s) - T0 )) s: $OUT"
