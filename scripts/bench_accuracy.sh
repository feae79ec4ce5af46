#!/usr/bin/env bash
# The accuracy table of BENCHMARKS.md: `dexrig bench accuracy` over hand model {default,
# webxr} x scale {0.9, 1.0, 1.1} x init {truth, none}, plus the left hand, and the goal's
# setting (webxr 1.1, init none) REPEAT times with the shape estimated and REPEAT times with
# it fixed, alternated. One JSON line per run in OUT (default bench-out/accuracy.jsonl), then
# the table on stdout: medians over the runs of each setting.
#   scripts/bench_accuracy.sh [--seconds N] [--repeat N] [--out FILE]
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=20
repeat=3
out=bench-out/accuracy.jsonl
while [ $# -gt 0 ]; do
    case "$1" in
        --seconds) seconds="$2"; shift 2 ;;
        --out) out="$2"; shift 2 ;;
        --repeat) repeat="$2"; shift 2 ;;
        *) echo "unknown argument $1" >&2; exit 2 ;;
    esac
done
mkdir -p "$(dirname "$out")"
: > "$out"
bin=target/release/dexrig
[ -x "$bin" ] || { echo "build first: cargo build --release --workspace --bins" >&2; exit 2; }
run() {
    "$bin" bench accuracy --seconds "$seconds" --json "$@" 2>/dev/null | tail -1 >> "$out"
}
for model in default webxr; do
    for scale in 0.9 1.0 1.1; do
        for init in truth none; do
            run --hand-model "$model" --hand-scale "$scale" --init "$init"
        done
    done
done
run --hand-model webxr --hand-scale 1.1 --init none --side left
for _ in $(seq 2 "$repeat"); do
    run --hand-model webxr --hand-scale 1.1 --init none
done
for _ in $(seq 1 "$repeat"); do
    run --hand-model webxr --hand-scale 1.1 --init none --shape fixed
done
python3 - "$out" <<'PY'
import json, statistics, sys
rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
groups = {}
for r in rows:
    shape = (r.get("hand_shape") or {}).get("state", "-")
    key = (r["hand_model"], r["hand_scale"], r["side"], r["init"], "fixed" if shape == "fixed" else "estimate")
    groups.setdefault(key, []).append(r)
med = lambda xs: statistics.median(xs) if xs else float("nan")
def f(xs):
    xs = [x for x in xs if x is not None]
    return "-" if not xs else f"{med(xs):.0f}"
print("| hand | scale | side | init | shape | runs | MPJPE mean / p90 (mm) | PA-MPJPE (mm) | AUC 0-50 mm | acquire sets | reacquire sets | tracked | ADD-S can / box / drill (mm) | losses obj / hand | points p50 | estimated scale x palm |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
for key, rs in groups.items():
    model, scale, side, init, shape = key
    names = ["002_master_chef_can", "003_cracker_box", "035_power_drill"]
    a = " / ".join(f'{med([r["object_add_s_mm"][k]["mean"] for r in rs if k in r["object_add_s_mm"]]):.2f}' for k in names if k in rs[0]["object_add_s_mm"])
    sh = [r["hand_shape"]["shape"] for r in rs if (r.get("hand_shape") or {}).get("state") == "estimated"]
    est = "-" if not sh else f'{med([s["scale"] * s["palm"] for s in sh]):.2f}'
    print(f'| {model} | {scale} | {side} | {init} | {shape} | {len(rs)} | {med([r["hand_mpjpe_mm"]["mean"] for r in rs]):.1f} / {med([r["hand_mpjpe_mm"]["p90"] for r in rs]):.1f} | {med([r["hand_pa_mpjpe_mm"]["mean"] for r in rs]):.1f} | {med([r["hand_auc_50mm"] for r in rs]):.2f} | {f([r["hand_acquire_sets"] for r in rs])} | {f([r["hand_reacquire_sets"] for r in rs])} | {med([r["hand_tracked_share"] for r in rs])*100:.0f} % | {a} | {f([r["object_losses"] for r in rs])} / {f([r["hand_losses"] for r in rs])} | {f([r["points_p50"] for r in rs])} | {est} |')
PY
