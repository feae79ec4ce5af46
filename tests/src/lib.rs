//! End-to-end tests live in `tests/tests/`. They start `dexrig-fitd` and `dexrig-capture` from
//! the workspace's target directory as real processes (`scripts/test.sh` builds them first;
//! a test fails, not skips, when they are missing), each run under its own rig id so parallel
//! tests never share services, and read the recordings back with the Python `mcap` package
//! (`$DEXRIG_PYTHON`, set up by `scripts/setup-pyreader.sh`) and the Rust `mcap` crate.
