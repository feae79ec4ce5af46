#!/usr/bin/env bash
# Coverage-guided fuzzing of dexrig's readers of outside bytes with cargo-fuzz (libFuzzer),
# beside the deterministic proptest fuzz tests that CI runs (`*/tests/fuzz_*.rs`).
#
#   scripts/fuzz.sh                  every target, 600 s each, two at a time
#   scripts/fuzz.sh TARGET [SECONDS] one target (mcap obj ply gltf mano_json dexycb bop
#                                    rig_toml daemon_config models_info)
#   scripts/fuzz.sh all SECONDS      every target, SECONDS each
#   scripts/fuzz.sh gltf,mcap 300    a comma-separated list
#
# Environment: FUZZ_JOBS (targets at once, default 2), FUZZ_NICE (default 19, so other work
# keeps the CPU), FUZZ_RSS_MB (default 1024: anything over 1 GiB is a crash, the README's
# promise), FUZZ_TIMEOUT (seconds per input, default 10), FUZZ_NO_BUILD=1 (run the targets
# already built).
#
# cargo-fuzz needs nightly flags; on the stable toolchain they are unlocked with
# RUSTC_BOOTSTRAP=1. The build has debug assertions (so overflow checks) on and no sanitizer
# (the workspace forbids unsafe code; panics, hangs and memory are what is looked for).
# The working corpus (fuzz/corpus/), artifacts (fuzz/artifacts/) and logs (fuzz/logs/) are
# not committed. Every crash, timeout or OOM input is copied to fuzz/regressions/<target>/,
# which is committed and replayed by `cargo test --release -p dexrig-e2e --test
# fuzz_regressions` (no libFuzzer needed).
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
all=(mcap obj ply gltf mano_json dexycb bop rig_toml daemon_config models_info)
target=${1:-all}
seconds=${2:-600}
jobs=${FUZZ_JOBS:-2}
nice_level=${FUZZ_NICE:-19}
rss_mb=${FUZZ_RSS_MB:-1024}
per_input=${FUZZ_TIMEOUT:-10}
if [[ "$target" == all ]]; then
    targets=("${all[@]}")
else
    IFS=, read -ra targets <<<"$target"
    for t in "${targets[@]}"; do
        [[ " ${all[*]} " == *" $t "* ]] || { echo "fuzz.sh: unknown target $t (one of: ${all[*]})" >&2; exit 2; }
    done
fi
export RUSTC_BOOTSTRAP=1
if ! cargo fuzz --version >/dev/null 2>&1; then
    echo "fuzz.sh: installing cargo-fuzz" >&2
    cargo install cargo-fuzz --locked
fi
# cargo fuzz build takes one target or none (all); build all when several are asked for.
if [[ "${FUZZ_NO_BUILD:-}" == 1 ]]; then
    :
elif (( ${#targets[@]} > 1 )); then
    nice -n "$nice_level" cargo fuzz build -O -a -s none
else
    nice -n "$nice_level" cargo fuzz build -O -a -s none "${targets[0]}"
fi
bin_dir=$root/fuzz/target/x86_64-unknown-linux-gnu/release

# seed DIR [SELECTOR]: copies DIR's files into the target's corpus (prefixed with the
# selector byte, for the targets that hold several readers).
seed() {
    local out=$1 dir=$2 sel=${3:-} f
    for f in "$dir"/*; do
        [[ -f "$f" ]] || continue
        local name
        name=$(basename "$f")
        if [[ -n "$sel" ]]; then
            { printf "\\x$(printf %02x "$sel")"; cat "$f"; } >"$out/seed-$sel-$name"
        else
            cp "$f" "$out/seed-$name"
        fi
    done
}

corpus() {
    local t=$1 out=$root/fuzz/corpus/$1
    mkdir -p "$out"
    case $t in
        mcap) seed "$out" capture/tests/corpus/replay ;;
        obj | ply | gltf) seed "$out" "fit/tests/corpus/$t" ;;
        mano_json) seed "$out" fit/tests/corpus/mano ;;
        dexycb)
            seed "$out" capture/tests/corpus/meta 0
            seed "$out" capture/tests/corpus/depth_png 1
            seed "$out" capture/tests/corpus/npz 2
            seed "$out" capture/tests/corpus/npz 3
            seed "$out" rig/tests/corpus/intrinsics 4
            seed "$out" rig/tests/corpus/extrinsics 5
            ;;
        bop)
            seed "$out" cli/tests/corpus/results_csv 0
            seed "$out" cli/tests/corpus/scene_camera 1
            seed "$out" cli/tests/corpus/depth_png 2
            ;;
        rig_toml) seed "$out" rig/tests/corpus/rig ;;
        daemon_config)
            seed "$out" track/tests/corpus
            cp systemd/fitd.example.toml "$out/seed-fitd.example.toml"
            ;;
        models_info) seed "$out" fuzz/seeds/models_info ;;
    esac
    if [[ -d fuzz/regressions/$t ]]; then
        seed "$out" "fuzz/regressions/$t"
    fi
}

commit=$(git rev-parse --short HEAD)
git diff --quiet HEAD -- . 2>/dev/null || commit="$commit+dirty"
mkdir -p fuzz/logs

run_one() {
    local t=$1 log=$root/fuzz/logs/$1.log art=$root/fuzz/artifacts/$1/
    corpus "$t"
    mkdir -p "$art"
    local before
    before=$(ls "$art")
    set +e
    nice -n "$nice_level" "$bin_dir/$t" "$root/fuzz/corpus/$t" \
        -max_total_time="$seconds" -rss_limit_mb="$rss_mb" -timeout="$per_input" \
        -print_final_stats=1 -artifact_prefix="$art" -close_fd_mask=1 >"$log" 2>&1
    local rc=$?
    set -e
    local execs eps found=0 f kept
    execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
    eps=$(grep -o 'stat::average_exec_per_sec: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
    mkdir -p "$root/fuzz/regressions/$t"
    # This run's new artifacts go into the regression corpus, unless the same bytes are
    # already there (under a descriptive name, say).
    kept=$(cd "$root/fuzz/regressions/$t" && sha1sum -- * 2>/dev/null | cut -d' ' -f1)
    for f in "$art"*; do
        [[ -f "$f" ]] || continue
        grep -qxF "$(basename "$f")" <<<"$before" && continue
        found=$((found + 1))
        grep -qxF "$(sha1sum <"$f" | cut -d' ' -f1)" <<<"$kept" && continue
        cp "$f" "$root/fuzz/regressions/$t/"
        echo "fuzz.sh: $t: $(basename "$f") kept in fuzz/regressions/$t/ (give it a descriptive name and commit it)" >&2
    done
    printf '| %s | %s | %s | %s s | %s | %s | %s | exit %s |\n' "$(date -u +%F)" "$commit" "$t" \
        "$seconds" "${execs:-?}" "${eps:-?}" "$found" "$rc" | tee -a "$root/fuzz/logs/campaign.md"
}

echo "| date | commit | target | time | executions | exec/s | new crash/timeout/oom inputs | libFuzzer |"
echo "|---|---|---|---|---|---|---|---|"
running=0
for t in "${targets[@]}"; do
    run_one "$t" &
    running=$((running + 1))
    if (( running >= jobs )); then
        wait -n || true
        running=$((running - 1))
    fi
done
wait
