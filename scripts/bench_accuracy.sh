#!/usr/bin/env bash
# The accuracy table of BENCHMARKS.md: `dexrig bench accuracy` over hand model {default,
# webxr} x scale {0.9, 1.0, 1.1} x init {truth, none}, plus the left hand, one JSON line per
# run in OUT (default bench-out/accuracy.jsonl), then the table on stdout.
#   scripts/bench_accuracy.sh [--seconds N] [--out FILE]
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=20
out=bench-out/accuracy.jsonl
while [ $# -gt 0 ]; do
    case "$1" in
        --seconds) seconds="$2"; shift 2 ;;
        --out) out="$2"; shift 2 ;;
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
python3 - "$out" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
print("| hand | scale | side | init | MPJPE mean / p90 (mm) | PA-MPJPE (mm) | AUC 0-50 mm | acquire sets | reacquire sets | tracked | ADD-S can / box / drill (mm) | losses obj / hand |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|")
for r in rows:
    o = r["object_add_s_mm"]
    a = " / ".join(f'{o[k]["mean"]:.2f}' for k in ["002_master_chef_can", "003_cracker_box", "035_power_drill"] if k in o)
    m = r["hand_mpjpe_mm"]
    f = lambda x: "-" if x is None else str(x)
    print(f'| {r["hand_model"]} | {r["hand_scale"]} | {r["side"]} | {r["init"]} | {m["mean"]:.1f} / {m["p90"]:.1f} | {r["hand_pa_mpjpe_mm"]["mean"]:.1f} | {r["hand_auc_50mm"]:.2f} | {f(r["hand_acquire_sets"])} | {f(r["hand_reacquire_sets"])} | {r["hand_tracked_share"]*100:.0f} % | {a} | {r["object_losses"]} / {r["hand_losses"]} |')
PY
