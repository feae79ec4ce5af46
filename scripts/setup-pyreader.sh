#!/usr/bin/env bash
# Creates the virtualenv with the Python `mcap` reader that the end-to-end tests use as an
# independent check of dexrig's recordings, and numpy for the independent metric reference
# (tests/py/eval_reference.py), and jsonschema for the schema check of recordings
# (tests/py/validate_schemas.py) (target/py-mcap; safe to run repeatedly).
# Needs python3 with venv (Debian: python3-venv, installed when missing) and PyPI.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=target/py-mcap
if [ -x "$VENV/bin/python" ] && "$VENV/bin/python" -c "import mcap, mcap_protobuf, numpy, jsonschema" 2>/dev/null; then
  exit 0
fi
if ! python3 -c "import venv, ensurepip" 2>/dev/null; then
  SUDO=""; [ "$(id -u)" != 0 ] && SUDO="sudo"
  echo "dexrig: installing python3-venv ..." >&2
  $SUDO apt-get update -q && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q python3-venv
fi
mkdir -p target
python3 -m venv "$VENV"
"$VENV/bin/pip" install -q --disable-pip-version-check mcap==1.6.0 mcap-protobuf-support==0.6.0 numpy==2.2.6 jsonschema==4.23.0
"$VENV/bin/python" -c "import mcap, mcap_protobuf, numpy, jsonschema"
