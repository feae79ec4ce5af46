#!/usr/bin/env bash
# The one command that runs the dexrig demo on a fresh Debian machine with the Rust toolchain.
# Extra arguments go to `dexrig demo` (try --help).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-deps.sh
exec cargo run --release --locked -q -p dexrig --bin dexrig -- demo "$@"
