#!/usr/bin/env bash
# The device check on an air-gapped GPU node: installs the device bundle (scripts/device_bundle.sh) from its parts,
# then runs benchmarks/device_check.py: the device env's policy steps/s at 1024, 4096 and 8192 worlds against the
# raw physics bound, and 3 minutes of the paper profile's training on the bowl (success rate against wall-clock
# time), within 8 minutes in all; the report is OUT_DIR/device_check.json (docs/warp_backend.md, "The device check").
#
# usage: scripts/device_check.sh [--dry-run] [--bundle DIR] OUT_DIR
#   --bundle DIR  the bundle's folder, as carried (default .device_bundle): manifest.json and this call's parts
#   --dry-run     the same steps on this CPU machine: builds the bundle if DIR has none, installs it into a fresh
#                 site folder for a CPython 3.12 venv that stands in for the node's Python (torch 2.11, no mujoco;
#                 made once, $DSR_NODE_VENV), runs 8/16/32 worlds on Warp's CPU device and 20 s of training
#
# On the node the bundle's parts come over several calls (each call carries manifest.json and the parts of one
# call of manifest.json's "calls"): a call whose parts are not all staged yet copies what it carries to
# /tmp/dsr-bundle and exits with status 3 ("staged"); the call that brings the last part installs and runs.
# env: PYTHON (the node's Python, default python3), DSR_CHECK_SECONDS (the whole check's budget, default 480;
#      dry-run 900), DSR_TRAIN_SECONDS (default 180; dry-run 20),
#      DSR_CHECK_SIZES (default "1024 4096 8192"; dry-run "8 16 32")
set -uo pipefail
T0=$(date +%s)
REPO="$(cd "$(dirname "$0")/.." && pwd)"
MODE=device
BUNDLE="$REPO/.device_bundle"
OUT=""
while [ $# -gt 0 ]; do
  case "$1" in
    --dry-run) MODE=dry-run; shift ;;
    --bundle) BUNDLE="$2"; shift 2 ;;
    -h|--help) sed -n '2,19p' "$0"; exit 0 ;;
    -*) echo "device_check.sh: unknown option $1" >&2; exit 2 ;;
    *) OUT="$1"; shift ;;
  esac
done
[ -n "$OUT" ] || { echo "usage: scripts/device_check.sh [--dry-run] [--bundle DIR] OUT_DIR" >&2; exit 2; }
mkdir -p "$OUT"
OUT="$(cd "$OUT" && pwd)"
BUNDLE="$(mkdir -p "$BUNDLE" && cd "$BUNDLE" && pwd)"
exec > >(tee -a "$OUT/device_check.log") 2>&1
HELPER="$REPO/scripts/device_bundle.py"
# the whole check's budget: 8 minutes on the node; the dry-run's CPU compiles Warp's kernels cold (minutes on 2 cores)
if [ "$MODE" = dry-run ]; then BUDGET="${DSR_CHECK_SECONDS:-900}"; else BUDGET="${DSR_CHECK_SECONDS:-480}"; fi

if [ "$MODE" = dry-run ]; then
  WORK="${DSR_DRYRUN_DIR:-/tmp/dsr-dryrun}"
  NODE_VENV="${DSR_NODE_VENV:-/tmp/dsr-node-py312}"
  PY312="${DSR_PY312:-/root/.pyenv/versions/3.12.1/bin/python3.12}"
  if [ ! -f "$BUNDLE/manifest.json" ]; then
    echo "== dry-run: no bundle in $BUNDLE, building it"
    bash "$REPO/scripts/device_bundle.sh" "$BUNDLE" || exit 1
  fi
  if [ ! -x "$NODE_VENV/bin/python" ]; then
    # the node's Python as far as the check needs it: CPython 3.12, torch 2.11 and the image's other packages
    # that the project imports; no mujoco, mujoco-warp, warp-lang, rsl-rl-lib (KINDS.md's package list)
    echo "== dry-run: making the stand-in of the node's Python in $NODE_VENV (once)"
    "$PY312" -m venv "$NODE_VENV" || exit 1
    "$NODE_VENV/bin/pip" install -q torch==2.11.0 numpy pyyaml tensorboard onnx onnxscript tqdm absl-py etils \
      cloudpickle packaging typing-extensions fsspec zipp > "$NODE_VENV/install.log" 2>&1 \
      || { grep -v "is ignored" "$NODE_VENV/install.log"; rm -rf "$NODE_VENV"; exit 1; }
  fi
  PY="$NODE_VENV/bin/python"
  STAGE="$WORK/stage"; SITE="$WORK/site"
  rm -rf "$WORK"; mkdir -p "$WORK"
  SIZES="${DSR_CHECK_SIZES:-8 16 32}"; DEVICE=cpu; TRAIN_S="${DSR_TRAIN_SECONDS:-20}"
  TRAIN_ARGS=(--train-num-envs 8 --train-overrides '{"threads": 1, "torch_threads": 1}' --train-setup-s 240)
  BENCH_ARGS=(--steps 3 --warmup 1 --nvrtc-arch 90)
  export OMP_NUM_THREADS=1
else
  WORK="/tmp/dsr-check"
  PY="${PYTHON:-python3}"
  STAGE=/tmp/dsr-bundle; SITE=/tmp/site
  mkdir -p "$WORK"
  SIZES="${DSR_CHECK_SIZES:-1024 4096 8192}"; DEVICE=cuda:0; TRAIN_S="${DSR_TRAIN_SECONDS:-180}"
  TRAIN_ARGS=()
  BENCH_ARGS=()
fi
echo "== $MODE: $("$PY" -c 'import sys; print(sys.version.split()[0])'), bundle $BUNDLE, report $OUT"

# -- stage the parts a call carries, then verify (status 3 while parts are missing) ---------------------------------
mkdir -p "$STAGE"
stage_and_verify() {  # $1: the carried bundle folder
  [ -f "$1/manifest.json" ] || { echo "no $1/manifest.json: carry the bundle's manifest" >&2; return 1; }
  cp "$1/manifest.json" "$STAGE/manifest.json"
  local carried=()
  for p in "$1"/*.part[0-9]*; do
    [ -f "$p" ] && cp "$p" "$STAGE/" && carried+=("$(basename "$p")") && echo "staged $(basename "$p")"
  done
  # a staged part that this call did not bring and that does not match is another bundle's: dropped as missing
  "$PY" "$HELPER" verify --manifest "$STAGE/manifest.json" --parts-dir "$STAGE" --join "$STAGE/bundle.tar.xz" \
    --json "$STAGE/verify.json" --carried "${carried[@]}"
}
if [ "$MODE" = dry-run ]; then
  # the node's calls, one after another: each carries the manifest and its own parts
  CALLS=$("$PY" -c 'import json, sys; print(len(json.load(open(sys.argv[1]))["calls"]))' "$BUNDLE/manifest.json")
  for i in $(seq 0 $(( CALLS - 1 ))); do
    CARRY="$WORK/carry$i"; mkdir -p "$CARRY"; cp "$BUNDLE/manifest.json" "$CARRY/"
    for p in $("$PY" -c 'import json, sys; print(" ".join(json.load(open(sys.argv[1]))["calls"][int(sys.argv[2])]))' \
               "$BUNDLE/manifest.json" "$i"); do
      ln -s "$BUNDLE/$p" "$CARRY/$p"
    done
    echo "== dry-run: call $(( i + 1 )) of $CALLS"
    stage_and_verify "$CARRY"; rc=$?
    if [ $i -lt $(( CALLS - 1 )) ] && [ $rc != 3 ]; then
      echo "expected status 3 (parts missing) after call $(( i + 1 )), got $rc" >&2; exit 1
    fi
    rm -rf "$CARRY"
  done
else
  stage_and_verify "$BUNDLE"; rc=$?
fi
T_STAGE=$(date +%s)
if [ $rc = 3 ]; then
  echo "== staged: parts missing (above); run the next call (its parts) within ~30 s, while this machine is warm"
  exit 3
elif [ $rc != 0 ]; then
  echo "== the bundle does not match its manifest (above)" >&2
  exit 1
fi

# -- install --------------------------------------------------------------------------------------------------------
T_INSTALL=$(date +%s)
rm -rf "$SITE" "$STAGE/x"; mkdir -p "$SITE" "$STAGE/x"
tar -xJf "$STAGE/bundle.tar.xz" -C "$STAGE/x" || exit 1
rm -f "$STAGE/bundle.tar.xz"
"$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target "$SITE" "$STAGE"/x/wheels/*.whl \
  || exit 1
# the working tree's Python sources with the bundle's compiled module: a tree of links to python/dsr, plus _core
SRC="$WORK/src"
rm -rf "$SRC"; mkdir -p "$SRC"
cp -rs "$REPO/python/dsr" "$SRC/dsr"
cp "$SITE"/dsr/_core.*.so "$SRC/dsr/" || exit 1
export PYTHONPATH="$SRC:$SITE" PYTHONPYCACHEPREFIX="$WORK/pycache" PYTHONUNBUFFERED=1 MPLBACKEND=Agg \
  GIT_PYTHON_REFRESH=quiet DSR_WARP_CACHE="$WORK/warp-cache"
T_INSTALLED=$(date +%s)

# -- the stripped bundle's probe: Warp imports without warp-clang.so and NVRTC compiles for the GPU ------------------
"$PY" "$REPO/benchmarks/device_check.py" --probe-only --json "$WORK/probe.json" --nvrtc-arch "${DSR_NVRTC_ARCH:-0}" \
  --mode "$MODE" || echo "(the probe failed: see above)"
WARP_CLANG=absent
if [ "$MODE" = dry-run ]; then
  # Warp's CPU device needs its CPU JIT, which the bundle leaves out: added from the original wheel, dry-run only
  "$PY" - "$BUNDLE"/work/src/warp_lang-*.whl "$SITE/warp/bin" <<'EOF' || exit 1
import sys, zipfile
with zipfile.ZipFile(sys.argv[1]) as z:
    z.extract("warp/bin/warp-clang.so", sys.argv[2] + "/../..")
EOF
  WARP_CLANG="added from the original wheel for the dry-run's CPU device"
fi
"$PY" - "$WORK/install.json" "$MODE" "$STAGE/verify.json" "$WORK/probe.json" "$SITE" "$WARP_CLANG" \
  $(( T_STAGE - T0 )) $(( T_INSTALLED - T_INSTALL )) <<'EOF'
import json, os, sys
path, mode, verify, probe, site, clang, stage_s, install_s = sys.argv[1:9]
def read(p):
    try:
        return json.load(open(p))
    except (OSError, ValueError):
        return None
size = sum(os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(site) for f in fs)
json.dump({"mode": mode, "stage_s": int(stage_s), "install_s": int(install_s), "verify": read(verify),
           "site": site, "site_bytes": size, "stripped_probe": (read(probe) or {}).get("probe"),
           "warp_clang": clang}, open(path, "w"), indent=1)
EOF

# -- the check ------------------------------------------------------------------------------------------------------
LEFT=$(( BUDGET - ($(date +%s) - T0) - 15 ))
echo "== check: $LEFT s left of $BUDGET s"
"$PY" "$REPO/benchmarks/device_check.py" --mode "$MODE" --json "$OUT/device_check.json" --device "$DEVICE" \
  --sizes $SIZES --train-seconds "$TRAIN_S" --deadline-s "$LEFT" --install-json "$WORK/install.json" \
  --manifest "$STAGE/manifest.json" --train-dir "$WORK/train" "${BENCH_ARGS[@]}" "${TRAIN_ARGS[@]}"
rc=$?
echo "== $MODE check done in $(( $(date +%s) - T0 )) s (rc $rc): $OUT/device_check.json"
sleep 1  # the log's tee
exit $rc
