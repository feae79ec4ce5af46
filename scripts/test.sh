#!/usr/bin/env bash
# The one command that passes dexrig's whole test suite on a fresh Debian machine with the Rust
# toolchain. Tests that need ../shared/data (or $DEXRIG_DATA) skip with a message when it is absent.
# The end-to-end tests run the workspace's binaries as real processes and read the recordings
# back with the Python `mcap` package (installed into target/py-mcap).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-deps.sh
bash scripts/setup-pyreader.sh
export DEXRIG_PYTHON="$PWD/target/py-mcap/bin/python"
# The end-to-end tests start dexrig-capture and dexrig-fitd from target/release.
cargo build --workspace --release --locked --bins
exec cargo test --workspace --release --locked "$@"
