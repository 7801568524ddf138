#!/usr/bin/env bash
# `pip install .` (not editable) into a fresh venv outside the checkout, then use
# the installed package from an empty directory: the shipped gain files are
# listed and pass `quadpilot gains --check`, and `--gains attitude-2int` finds
# one by name in `simulate` and in `fly` against a lockstep SITL started from
# that venv.  About two minutes (most of it pip); out of the test suite for that.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
work="$(mktemp -d)"
sitl_pid=""
cleanup() {
  if [ -n "$sitl_pid" ]; then kill "$sitl_pid" 2>/dev/null || true; fi
  rm -rf "$work"
}
trap cleanup EXIT
export MPLBACKEND=Agg OPENBLAS_NUM_THREADS=1
"${PYTHON:-python3}" -m venv "$work/venv"
"$work/venv/bin/pip" install --quiet "$root"
cd "$work"
qp="$work/venv/bin/quadpilot"
"$qp" gains --list
"$qp" gains --check
"$qp" simulate --gains attitude-2int --interface attitude --duration 2 --json
"$work/venv/bin/python" -m sitl --clock lockstep --start hover --start-ned 0,0,-2 \
  --rate ATTITUDE=100 --rate VISION_POSITION_ESTIMATE=100 \
  --connect udpin:127.0.0.1:0 --ready-file ready.json >sitl.log 2>&1 &
sitl_pid=$!
for _ in $(seq 240); do [ -f ready.json ] && break; sleep 0.5; done
port="$("$work/venv/bin/python" -c "import json; print(json.load(open('ready.json'))['address'][1])")"
"$qp" fly --connect "udpout:127.0.0.1:$port" --interface attitude --gains attitude-2int \
  --trajectory hold --duration 3 --preflight-window 0 --json
echo "check_install: the installed package ships its gain files and flies one by name"
