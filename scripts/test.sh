#!/usr/bin/env bash
# The one command that passes dexrig's whole test suite on a fresh Debian machine with the Rust
# toolchain. Tests that need ../shared/data (or $DEXRIG_DATA) skip with a message when it is
# absent (under CI=true its absence is a failure).
# The end-to-end tests run the workspace's binaries as real processes and read the recordings
# back with the Python `mcap` package (installed into target/py-mcap).
#
#   scripts/test.sh                    the suite
#   scripts/test.sh --under-load [N]   the suite with N busy loops (default 2) running beside
#                                      it for its whole length: no test may depend on speed
#   scripts/test.sh ARGS…              other arguments go to `cargo test` (e.g. a test name)
set -euo pipefail
cd "$(dirname "$0")/.."
load=0
if [[ "${1:-}" == "--under-load" ]]; then
    shift
    load=2
    if [[ "${1:-}" =~ ^[0-9]+$ ]]; then
        load=$1
        shift
    fi
fi
bash scripts/setup-deps.sh
bash scripts/setup-pyreader.sh
export DEXRIG_PYTHON="$PWD/target/py-mcap/bin/python"
# The daemon links no device, capture or simulator code: no v4l, no dexrig-capture, no
# dexrig-sim among its normal dependencies; the fitting core links no simulator.
fitd_deps=$(cargo tree -p dexrig-fitd -e normal --locked --prefix none)
if grep -E '^(v4l|dexrig-capture|dexrig-sim) ' <<<"$fitd_deps"; then
    echo "test.sh: dexrig-fitd depends on the crates above; it must not (README, Layout)" >&2
    exit 1
fi
fit_deps=$(cargo tree -p dexrig-fit -e normal --locked --prefix none)
if grep -E '^dexrig-sim ' <<<"$fit_deps"; then
    echo "test.sh: dexrig-fit depends on dexrig-sim; the fitting core must not (README, Layout)" >&2
    exit 1
fi
# The tracker links no device, capture or simulator code either.
track_deps=$(cargo tree -p dexrig-track -e normal --locked --prefix none)
if grep -E '^(v4l|dexrig-capture|dexrig-sim|dexrig-fitd) ' <<<"$track_deps"; then
    echo "test.sh: dexrig-track depends on the crates above; it must not (README, Layout)" >&2
    exit 1
fi
# Neither the rig's calibration crate, the simulator nor the tracker links iceoryx2: they take
# the contract's constants from dexrig-contract, whose iceoryx2 feature only the IPC glue turns
# on.
for crate in dexrig-rig dexrig-sim dexrig-track; do
    if cargo tree -p "$crate" -e normal --locked --prefix none | grep -E '^iceoryx2 '; then
        echo "test.sh: $crate links iceoryx2; it must not (README, Layout)" >&2
        exit 1
    fi
done
# The house rules of the tree (scripts/arch-check.py): no new import circle, no new function
# over 150 lines, no new file spelling the /fit/poses field names; those that remain are
# listed in scripts/arch-baseline.json, which only shrinks.
python3 scripts/arch-check.py
# The README, BENCHMARKS.md and the manual (docs/): links, includes, the chapter list, and every
# repository path they name.
python3 scripts/check-docs.py
# The manual builds (mdBook, from crates.io into target/tools the first time).
MDBOOK=$(command -v mdbook || echo target/tools/bin/mdbook)
if [ ! -x "$MDBOOK" ]; then
    cargo install mdbook --version 0.5.4 --no-default-features --locked --root target/tools
fi
"$MDBOOK" build docs --dest-dir "$PWD/target/book" 2>&1 | tee target/book.log
if grep -q ERROR target/book.log; then
    echo "test.sh: the manual (docs/) does not build: see the ERROR lines above" >&2
    exit 1
fi
# The end-to-end tests start dexrig-capture and dexrig-fitd from target/release.
cargo build --workspace --release --locked --bins
busy=()
stop_load() {
    if ((${#busy[@]})); then
        kill "${busy[@]}" 2>/dev/null || true
        wait "${busy[@]}" 2>/dev/null || true
    fi
}
trap stop_load EXIT
if ((load > 0)); then
    # Build the tests first, so the loops run beside the tests and not the compiler.
    cargo test --workspace --release --locked --no-run "$@"
    for _ in $(seq "$load"); do
        bash -c 'while :; do :; done' &
        busy+=("$!")
    done
    echo "test.sh: ${load} busy loops running beside the suite (pids ${busy[*]})"
fi
cargo test --workspace --release --locked "$@"
