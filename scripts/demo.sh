#!/usr/bin/env bash
# The one command that runs the dexrig demo on a fresh Debian machine with the Rust toolchain:
# 8 simulated dexrig-capture processes and dexrig-fitd, as real processes over shared memory,
# writing demo.mcap. Extra arguments go to `dexrig demo` (try --help; --offline runs the older
# single-process rigid demo).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-deps.sh
# dexrig demo starts dexrig-capture and dexrig-fitd from the same folder as itself.
cargo build --release --locked -q --workspace --bins
exec target/release/dexrig demo "$@"
