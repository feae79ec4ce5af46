#!/usr/bin/env bash
# The one command that passes dexrig's whole test suite on a fresh Debian machine with the Rust
# toolchain. Tests that need ../shared/data (or $DEXRIG_DATA) skip with a message when it is absent.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-deps.sh
exec cargo test --workspace --release --locked "$@"
