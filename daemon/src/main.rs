//! `dexrig-fitd`: the fitting daemon.
fn main() {}
