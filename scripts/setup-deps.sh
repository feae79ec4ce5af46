#!/usr/bin/env bash
# Installs dexrig's system prerequisites when they are missing, then returns.
#   libclang1-14: bindgen (used by iceoryx2 and v4l) loads it at build time.
# Uses apt-get directly as root, sudo otherwise. Safe to run repeatedly.
set -euo pipefail

if ! command -v cargo >/dev/null 2>&1; then
  echo "error: cargo not found. Install the Rust toolchain (https://rustup.rs) and re-run." >&2
  exit 1
fi

have_libclang() {
  dpkg -s libclang1-14 >/dev/null 2>&1 && return 0
  ldconfig -p 2>/dev/null | grep -q 'libclang-14\.so' && return 0
  return 1
}

if ! have_libclang; then
  SUDO=""
  if [ "$(id -u)" != 0 ]; then
    if command -v sudo >/dev/null 2>&1; then SUDO="sudo"; else
      echo "error: libclang1-14 is missing and neither root nor sudo is available to install it" >&2
      exit 1
    fi
  fi
  echo "dexrig: installing libclang1-14 (needed by bindgen) ..." >&2
  $SUDO apt-get update -q
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q libclang1-14
fi
