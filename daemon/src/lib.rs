//! dexrig-fitd: the fitting daemon.
