//! A source wrapper that renders a looping source's frames once, before publishing, and then
//! serves them from memory at the frame rate. Rendering eight live simulated cameras takes
//! about all of a 2-core machine; pre-rendered, the capture processes cost next to nothing, so
//! latency benchmarks measure the pipeline and not the renderer. Frames and truth are the ones
//! the inner source gives for the same slot (slot mod the loop length).

use std::sync::atomic::{AtomicBool, Ordering};

use crate::source::{FrameMeta, Source, SourceError, SourceInfo};

/// Frames of `inner` for slots `0..frames`, served for every slot modulo `frames`.
pub struct Prerendered<S: Source> {
    inner: S,
    frames: Vec<Vec<u16>>,
    metas: Vec<FrameMeta>,
}

impl<S: Source> Prerendered<S> {
    /// Renders `frames` slots of `inner` now (this takes a while; it is logged).
    ///
    /// # Errors
    /// The inner source's errors.
    pub fn new(inner: S, frames: usize) -> Result<Self, SourceError> {
        Self::new_unless_stopped(inner, frames, &AtomicBool::new(false))
    }

    /// [`Prerendered::new`], looking at `stop` (the SIGINT/SIGTERM flag) before every frame:
    /// once it is set, rendering ends with [`SourceError::Stopped`] (within one frame's
    /// render time).
    ///
    /// # Errors
    /// The inner source's errors, or [`SourceError::Stopped`].
    pub fn new_unless_stopped(
        mut inner: S,
        frames: usize,
        stop: &AtomicBool,
    ) -> Result<Self, SourceError> {
        let info = inner.info();
        let n = info.width as usize * info.height as usize;
        let frames = frames.max(1);
        let t = std::time::Instant::now();
        inner.start()?;
        let mut out = Vec::with_capacity(frames);
        let mut metas = Vec::with_capacity(frames);
        for slot in 0..frames {
            if stop.load(Ordering::Relaxed) {
                inner.stop();
                return Err(SourceError::Stopped {
                    serial: info.serial,
                });
            }
            let mut buf = vec![0u16; n];
            metas.push(inner.next_frame(slot as u64, &mut buf)?);
            out.push(buf);
        }
        tracing::info!(
            "camera {}: pre-rendered {frames} frames in {:.1} s",
            info.serial,
            t.elapsed().as_secs_f64()
        );
        Ok(Self {
            inner,
            frames: out,
            metas,
        })
    }
}

impl<S: Source> Source for Prerendered<S> {
    fn info(&self) -> SourceInfo {
        self.inner.info()
    }

    fn next_frame(&mut self, slot: u64, out: &mut [u16]) -> Result<FrameMeta, SourceError> {
        let k = (slot % self.frames.len() as u64) as usize;
        let f = &self.frames[k];
        if out.len() != f.len() {
            return Err(SourceError::Buffer {
                serial: self.inner.info().serial,
                got: out.len(),
                want: f.len(),
            });
        }
        out.copy_from_slice(f);
        let period_ns = (1e9 / self.inner.info().fps.max(0.1)) as u64;
        let mut m = self.metas[k];
        m.device_frame_counter = slot;
        m.device_timestamp_ns = slot * period_ns;
        Ok(m)
    }

    fn stop(&mut self) {
        self.inner.stop();
    }

    fn truth(&self, slot: u64) -> Option<dexrig_ipc_schema::TruthMessage> {
        self.inner.truth(slot)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Counter;
    impl Source for Counter {
        fn info(&self) -> SourceInfo {
            SourceInfo {
                serial: "C0".into(),
                width: 2,
                height: 1,
                depth_unit_m: 0.001,
                fps: 30.0,
                simulated: true,
                replayed: false,
            }
        }
        fn next_frame(&mut self, slot: u64, out: &mut [u16]) -> Result<FrameMeta, SourceError> {
            out.fill(slot as u16 + 1);
            Ok(FrameMeta::default())
        }
    }

    #[test]
    fn serves_the_inner_frames_modulo_the_loop() {
        let mut p = Prerendered::new(Counter, 3).unwrap();
        let mut out = [0u16; 2];
        for slot in [0u64, 1, 2, 3, 7] {
            let m = p.next_frame(slot, &mut out).unwrap();
            assert_eq!(out, [(slot % 3) as u16 + 1; 2]);
            assert_eq!(m.device_frame_counter, slot);
        }
        let mut wrong = [0u16; 3];
        assert!(p.next_frame(0, &mut wrong).is_err());
    }

    #[test]
    fn rendering_ends_when_stopped() {
        let stop = AtomicBool::new(true);
        assert!(matches!(
            Prerendered::new_unless_stopped(Counter, 1_000_000, &stop),
            Err(SourceError::Stopped { .. })
        ));
    }
}
