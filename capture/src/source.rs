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
    /// Simulated source (frames carry `flags::SIMULATED`).
    pub simulated: bool,
    /// Replayed from a recording or dataset (frames carry `flags::REPLAYED`).
    pub replayed: bool,
}

/// Per-frame metadata a source reports.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrameMeta {
    /// The device's frame counter.
    pub device_frame_counter: u64,
    /// Device timestamp (ns, device clock).
    pub device_timestamp_ns: u64,
    /// When the frame was captured on this host's CLOCK_MONOTONIC (ns), where the source knows
    /// it better than the publish instant: a replayed frame's due time (its recorded capture
    /// time on the shared epoch), so a loaded machine publishing it late does not move it out
    /// of its set. `None`: stamped when published (a simulated camera: at its slot).
    pub host_capture_ns: Option<u64>,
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
    /// A recording has no more frames (not an error for the process: it stops cleanly).
    #[error("camera {serial}: end of the recording")]
    End {
        /// Camera.
        serial: String,
    },
    /// SIGINT/SIGTERM came while the source was getting ready (pre-rendering): not an error
    /// for the process, which exits 0.
    #[error("camera {serial}: stopped before it was ready")]
    Stopped {
        /// Camera.
        serial: String,
    },
    /// A source's own error type (it names the camera itself); downcast for details.
    #[error(transparent)]
    Source(Box<dyn std::error::Error + Send + Sync + 'static>),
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
/// source's depth unit, 0 = no return) for frame slot `slot`: the frame period index since
/// the shared epoch when the process was given one (`--epoch-ns`/`--epoch-file`, so every
/// camera of a rig asks for the same frame in the same slot), else since this process
/// started. Simulated and replayed sources stay on the clock through it.
pub trait Source {
    /// What this source delivers.
    fn info(&self) -> SourceInfo;
    /// Opens the device. Default: nothing to do.
    fn start(&mut self) -> Result<(), SourceError> {
        Ok(())
    }
    /// `true` for a live device that delivers frames at its own rate: `next_frame` blocks until
    /// the next one arrives, and the capture loop neither sleeps to a slot deadline nor skips
    /// slots (gaps are seen in the device frame counter instead). Default: `false` (the loop
    /// paces the source by frame slots).
    fn device_paced(&self) -> bool {
        false
    }
    /// Fills the frame for `slot`. A recording past its end returns [`SourceError::End`].
    fn next_frame(&mut self, slot: u64, out: &mut [u16]) -> Result<FrameMeta, SourceError>;
    /// Closes the device. Default: nothing to do.
    fn stop(&mut self) {}
    /// Ground truth for `slot`, for simulated sources. Default: none.
    fn truth(&self, _slot: u64) -> Option<dexrig_ipc_schema::TruthMessage> {
        None
    }
}
