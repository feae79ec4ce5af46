#!/usr/bin/env bash
# Side-by-side peer benchmark of 6D object detection from depth alone, on the real YCB-Video frame
# ../shared/data/real/ycbv-000629 (3 objects): `dexrig detect` vs OpenCV contrib's
# cv2.ppf_match_3d.PPF3DDetector (Drost 2010), run interleaved on the same machine, both scored by the
# same ADD-S scorer (scripts/peer_ppf.py). Raw JSON: bench-out/detect_peer.json.
#
#   scripts/bench_detect.sh            # RUNS=3 by default
#   RUNS=5 PEER_REL_SAMPLING=0.05 scripts/bench_detect.sh
#
# Peer parameters: PPF3DDetector(PEER_REL_SAMPLING, 0.05, 30), match(scene, 1/8 and 1/5, 0.05), ICP on
# the top PEER_ICP_TOP poses. PEER_REL_SAMPLING defaults to 0.1, not OpenCV's sample value 0.05:
# trainModel at 0.05 takes minutes per model here (its hash-table insertion grows super-linearly).
set -euo pipefail
cd "$(dirname "$0")/.."

DATA=../shared/data
SCENE=$DATA/real/ycbv-000629
MODELS=$DATA/ycb
RUNS=${RUNS:-3}
PEER_REL_SAMPLING=${PEER_REL_SAMPLING:-0.1}
PEER_ICP_TOP=${PEER_ICP_TOP:-1}
PEER_STEPS=${PEER_STEPS:-1/8,1/5}
OUT=bench-out
VENV=${PEER_VENV:-$OUT/peer-venv}
BIN=target/release/dexrig

if [[ ! -f $SCENE/depth/000629.png || ! -f $SCENE/scene_gt.json || ! -d $MODELS ]]; then
    echo "bench_detect: SKIP: data folder absent ($SCENE or $MODELS missing)"
    exit 0
fi
if [[ ! -x $BIN ]]; then
    echo "bench_detect: $BIN missing; build it: cargo build --release --locked -p dexrig --bin dexrig" >&2
    exit 1
fi
mkdir -p "$OUT"
if [[ ! -x $VENV/bin/python ]] || ! "$VENV/bin/python" -c 'import cv2, numpy; cv2.ppf_match_3d' 2>/dev/null; then
    echo "bench_detect: creating the peer venv at $VENV (opencv-contrib-python-headless, numpy, scipy)"
    python3 -m venv "$VENV"
    "$VENV/bin/pip" install -q opencv-contrib-python-headless numpy scipy
fi
PY=$VENV/bin/python
COMMON=(--scene-dir "$SCENE" --models "$MODELS" --model-units m)
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT

echo "machine: $(lscpu | sed -n 's/^Model name: *//p' | head -1), nproc $(nproc)"
echo "date:    $(date -u +%Y-%m-%dT%H:%M:%SZ)"
echo "commit:  $(git rev-parse --short HEAD)"
echo "peer:    opencv-contrib $("$PY" -c 'import cv2; print(cv2.__version__)'), PPF3DDetector($PEER_REL_SAMPLING, 0.05, 30), scene steps $PEER_STEPS, relativeSceneDistance 0.05, ICP top $PEER_ICP_TOP"
echo "runs:    $RUNS each, interleaved (dexrig, peer, dexrig, peer, ...)"

for i in $(seq 1 "$RUNS"); do
    "$BIN" detect "${COMMON[@]}" --out "$TMP/dexrig_$i.csv" --json --force > "$TMP/dexrig_$i.summary.json"
    "$PY" scripts/peer_ppf.py "${COMMON[@]}" --score-csv "$TMP/dexrig_$i.csv" > "$TMP/dexrig_$i.score.json"
    echo "  run $i: dexrig image_s $("$PY" -c 'import json,sys; print(round(json.load(open(sys.argv[1]))["image_s"]["p50"],4))' "$TMP/dexrig_$i.summary.json")"
    "$PY" scripts/peer_ppf.py "${COMMON[@]}" --rel-sampling "$PEER_REL_SAMPLING" --scene-steps "$PEER_STEPS" \
        --icp-top "$PEER_ICP_TOP" > "$TMP/peer_$i.json"
    echo "  run $i: peer done"
done

"$PY" - "$TMP" "$RUNS" "$OUT/detect_peer.json" <<'EOF'
import json, statistics, sys
tmp, runs, out = sys.argv[1], int(sys.argv[2]), sys.argv[3]
ld = lambda p: json.load(open(p))
dx = [dict(summary=ld(f"{tmp}/dexrig_{i}.summary.json"), score=ld(f"{tmp}/dexrig_{i}.score.json"))
      for i in range(1, runs + 1)]
peer = [ld(f"{tmp}/peer_{i}.json") for i in range(1, runs + 1)]
med = statistics.median
fmt = lambda a: "none" if a is None else f"{a:.2f}"
dx_t = med(r["summary"]["image_s"]["p50"] for r in dx)
print(f"\ndexrig detect: median image_s {dx_t:.4f} s (model build {med(r['summary']['model_build_s'] for r in dx):.3f} s, apart)")
for oid, o in dx[0]["score"]["objects"].items():
    adds = [r["score"]["objects"][oid]["add_s_mm"] for r in dx]
    found = [r["score"]["objects"][oid]["found"] for r in dx]
    print(f"  obj {oid:>2} {o['obj_name']:<20} ADD-S mm {' '.join(fmt(a) for a in adds)}  "
          f"found(<10% diam {o['diameter_mm']:.0f} mm) {sum(found)}/{runs}")
summary = dict(dexrig_image_s_median=dx_t, peer={})
for step in peer[0]["images"]["629"]:
    rs = [p["images"]["629"][step] for p in peer]
    t = med(r["image_s"] for r in rs)
    tm = med(r["match_s_total"] for r in rs)
    print(f"\npeer PPF3DDetector, relativeSceneSampleStep {float(step):.3f}: median image_s {t:.4f} s "
          f"(scene cloud+normals {med(r['scene_s'] for r in rs):.3f}, match {tm:.4f}, "
          f"ICP {med(r['icp_s_total'] for r in rs):.3f}; {rs[0]['scene_points']} scene points)")
    print(f"  train_s per model (apart): " + ", ".join(
        f"{k}: {med(p['train_s'][k] for p in peer):.3f}" for k in peer[0]["train_s"]))
    for oid, o in rs[0]["objects"].items():
        adds = [r["objects"][oid]["add_s_mm"] for r in rs]
        raw = [r["objects"][oid]["add_s_mm_no_icp"] for r in rs]
        found = [r["objects"][oid]["found"] for r in rs]
        found_raw = [r["objects"][oid]["found_no_icp"] for r in rs]
        print(f"  obj {oid:>2} {o['obj_name']:<20} ADD-S mm {' '.join(fmt(a) for a in adds)} "
              f"(no ICP: {' '.join(fmt(a) for a in raw)})  found {sum(found)}/{runs} (no ICP {sum(found_raw)}/{runs})"
              f"  top votes {o['top_votes']}")
    print(f"  ratio of medians, peer image_s / dexrig image_s: {t / dx_t:.3f}"
          f"  (peer match alone / dexrig: {tm / dx_t:.4f})")
    summary["peer"][step] = dict(image_s_median=t, match_s_total_median=tm, ratio_image_s=t / dx_t)
json.dump(dict(summary=summary, dexrig=dx, peer=peer), open(out, "w"), indent=1)
print(f"\nraw JSON: {out}")
EOF
