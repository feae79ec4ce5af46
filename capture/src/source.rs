//! The depth source trait: start, fill the next frame into a caller-owned buffer, stop.

/// What a source delivers.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceInfo {
    /// Camera serial.
    pub serial: String,
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// Metres per depth unit.
    pub depth_unit_m: f32,
    /// Frame rate (Hz).
    pub fps: f64,
    /// Simulated source.
    pub simulated: bool,
}

/// Per-frame metadata a source reports.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrameMeta {
    /// The device's frame counter.
    pub device_frame_counter: u64,
    /// Device timestamp (ns, device clock).
    pub device_timestamp_ns: u64,
}

/// Source errors; each names the camera.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The buffer does not match the frame size.
    #[error("camera {serial}: buffer of {got} pixels, frames are {want}")]
    Buffer {
        /// Camera.
        serial: String,
        /// Given.
        got: usize,
        /// Needed.
        want: usize,
    },
    /// Anything else from the device or file.
    #[error("camera {serial}: {message}")]
    Device {
        /// Camera.
        serial: String,
        /// What happened.
        message: String,
    },
}

/// A depth source. `next_frame` fills `out` (row-major, `width × height` values in the
/// source's depth unit, 0 = no return) for frame slot `slot` (the frame period index since
/// start, so simulated and replayed sources stay on the clock).
pub trait Source {
    /// What this source delivers.
    fn info(&self) -> SourceInfo;
    /// Opens the device. Default: nothing to do.
    fn start(&mut self) -> Result<(), SourceError> {
        Ok(())
    }
    /// Fills the frame for `slot`.
    fn next_frame(&mut self, slot: u64, out: &mut [u16]) -> Result<FrameMeta, SourceError>;
    /// Closes the device. Default: nothing to do.
    fn stop(&mut self) {}
    /// Ground truth for `slot`, for simulated sources. Default: none.
    fn truth(&self, _slot: u64) -> Option<dexrig_ipc_schema::TruthMessage> {
        None
    }
}
