#!/usr/bin/env bash
# docs/demo.png: a short demo recording drawn by `dexrig render`.
#
# Runs `dexrig demo --seconds 3` (8 sim cameras and dexrig-fitd as real processes, the demo's
# default rendered hand, the daemon started from the sim's truth so the hand and the objects
# are fitted from the first set) into a temporary recording, then draws one set of it, 2.5 s in,
# from the orbit view: the fused cloud, the fitted meshes coloured by their residual (green
# 0 mm to red 10 mm and more, grey where no point is near) and the truth as a cyan wireframe
# (640 × 480 PNG). The recording is removed afterwards.
#
#   scripts/render-demo.sh             # refuses when docs/demo.png exists
#   scripts/render-demo.sh --force     # replaces it
#
# Environment: DEXRIG_RENDER_AT (s, default 2.5), DEXRIG_RENDER_ORBIT (°, default 300),
# DEXRIG_RENDER_OUT (default docs/demo.png); DEXRIG=PATH runs that dexrig binary (with
# dexrig-capture and dexrig-fitd beside it) instead of building target/release.
set -euo pipefail
cd "$(dirname "$0")/.."
force=()
case "${1:-}" in
  --force) force=(--force) ;;
  "") ;;
  *) echo "usage: scripts/render-demo.sh [--force]" >&2; exit 2 ;;
esac
out=${DEXRIG_RENDER_OUT:-docs/demo.png}
if [[ -e $out && ${#force[@]} -eq 0 ]]; then
  echo "render-demo.sh: $out exists; give --force to replace it" >&2
  exit 2
fi
dexrig=${DEXRIG:-}
if [[ -z $dexrig ]]; then
  bash scripts/setup-deps.sh
  # dexrig demo starts dexrig-capture and dexrig-fitd from the same folder as itself.
  cargo build --release --locked -q --workspace --bins
  dexrig=target/release/dexrig
fi
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"$dexrig" demo --seconds 3 --init truth --out "$tmp/demo.mcap"
"$dexrig" render "$tmp/demo.mcap" --at "${DEXRIG_RENDER_AT:-2.5}" \
  --orbit "${DEXRIG_RENDER_ORBIT:-300}" --out "$out" "${force[@]}"
ls -l "$out"
