//! End-to-end tests live in `tests/tests/`; they run the workspace's binaries as real processes.
