//! Host clocks (ns): the frame headers' timebase, defined once in `dexrig_ipc_schema::clock`.

pub use dexrig_ipc_schema::clock::{monotonic_ns, realtime_offset_ns, Clock, SystemClock};
