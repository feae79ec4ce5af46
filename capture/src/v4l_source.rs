//! The live RealSense D4xx source through V4L2 (uvcvideo): depth as `'Z16 '` (16-bit little
//! endian, millimetres by default), mmap streaming, 640×480 @ 30 fps unless configured
//! otherwise. The camera is found by serial ([`crate::discover`]); the metadata node of the
//! same interface, when present, gives the device frame counter and sensor timestamp
//! ([`crate::d4xx`]); without it the kernel's buffer sequence and timestamp are used.
//!
//! The pure parts (format check, size negotiation, row copy with a stride, metadata pairing)
//! are functions tested here without a device; the `v4l::Device` calls only run on a rig
//! (`capture/tests/v4l_hardware.rs`, `#[ignore]`d).
//!
//! Known upstream behaviour: `v4l::io::mmap::Stream` panics on drop if `VIDIOC_STREAMOFF`
//! fails with anything but `ENODEV` (an unplugged camera is `ENODEV`, so it is ignored).

use std::path::{Path, PathBuf};
use std::time::Duration;

use v4l::buffer::{Flags as BufFlags, Type};
use v4l::io::mmap::Stream as MmapStream;
use v4l::io::traits::CaptureStream;
use v4l::video::capture::Parameters;
use v4l::video::Capture;
use v4l::{Device, Format, FourCC};

use crate::d4xx::{parse_metadata, FrameMetadata, Unwrap32};
use crate::discover::{camera_at, find_camera, DiscoverError, DiscoveryRoots};
use crate::source::{FrameMeta, Source, SourceError, SourceInfo};

/// The V4L2 depth pixel format, `V4L2_PIX_FMT_Z16`.
pub const Z16: [u8; 4] = *b"Z16 ";

/// Live source settings.
#[derive(Debug, Clone, PartialEq)]
pub struct V4lConfig {
    /// Camera serial (USB serial number).
    pub serial: String,
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// Frame rate (Hz, integer: D4xx modes are 6, 15, 30, 60, 90).
    pub fps: u32,
    /// sysfs and /dev roots for discovery.
    pub roots: DiscoveryRoots,
    /// The depth node to open, given outright (e.g. the udev rule's
    /// `/dev/dexrig/<serial>-depth`; symlinks are followed). `None`: found by serial
    /// ([`find_camera`]: the udev link if present, else sysfs, else `/dev/v4l/by-id`).
    pub device: Option<PathBuf>,
    /// Read the metadata node for frame counter and sensor timestamp (when there is one).
    pub metadata: bool,
    /// Longest wait for a frame before the source fails.
    pub frame_timeout: Duration,
    /// mmap buffers requested from the driver.
    pub buffers: u32,
}

impl V4lConfig {
    /// Defaults: 640×480 @ 30 fps, real roots, found by serial, metadata on, 2 s frame
    /// timeout, 4 buffers.
    pub fn new(serial: &str) -> Self {
        Self {
            serial: serial.to_owned(),
            width: 640,
            height: 480,
            fps: 30,
            roots: DiscoveryRoots::default(),
            device: None,
            metadata: true,
            frame_timeout: Duration::from_secs(2),
            buffers: 4,
        }
    }
}

/// Live-source errors; each names the camera.
#[derive(Debug, thiserror::Error)]
pub enum V4lError {
    /// Discovery failed.
    #[error(transparent)]
    Discover(#[from] DiscoverError),
    /// A device call failed.
    #[error("camera {serial}: {path}: {what}: {source}")]
    Io {
        /// Camera.
        serial: String,
        /// Device node.
        path: String,
        /// What was being done.
        what: String,
        /// Cause.
        #[source]
        source: std::io::Error,
    },
    /// No node of the camera offers Z16.
    #[error("camera {serial}: no video node offers 'Z16 ' depth; formats offered: {offered}")]
    Format {
        /// Camera.
        serial: String,
        /// Per node: `path: [fourcc, …]`.
        offered: String,
    },
    /// The driver chose another frame size.
    #[error("camera {serial}: asked for {want_w}x{want_h} Z16, the driver set {got_w}x{got_h} {got_fourcc}; Z16 sizes offered: {sizes}")]
    Size {
        /// Camera.
        serial: String,
        /// Asked width (px).
        want_w: u32,
        /// Asked height (px).
        want_h: u32,
        /// Driver's width (px).
        got_w: u32,
        /// Driver's height (px).
        got_h: u32,
        /// Driver's format.
        got_fourcc: String,
        /// Sizes the driver lists for Z16.
        sizes: String,
    },
    /// A row stride shorter than a row.
    #[error("camera {serial}: bytesperline {stride} is less than width {width} × 2 bytes")]
    Stride {
        /// Camera.
        serial: String,
        /// Bytes per line.
        stride: u32,
        /// Width (px).
        width: u32,
    },
    /// A frame with fewer bytes than its size needs.
    #[error("camera {serial}: frame of {got} bytes, but {width}x{height}x2 with bytesperline {stride} needs {need}")]
    FrameBytes {
        /// Camera.
        serial: String,
        /// Bytes delivered.
        got: usize,
        /// Bytes needed.
        need: usize,
        /// Width (px).
        width: u32,
        /// Height (px).
        height: u32,
        /// Bytes per line.
        stride: u32,
    },
    /// No frame within the timeout.
    #[error("camera {serial}: {path}: no frame within {ms} ms (unplugged, or stalled by USB bandwidth?)")]
    Timeout {
        /// Camera.
        serial: String,
        /// Device node.
        path: String,
        /// Timeout (ms).
        ms: u128,
    },
    /// `next_frame` before `start`.
    #[error("camera {serial}: not started")]
    NotStarted {
        /// Camera.
        serial: String,
    },
}

impl From<V4lError> for SourceError {
    fn from(e: V4lError) -> Self {
        SourceError::Source(Box::new(e))
    }
}

/// A fourcc as text (`'Z16 '`), or hex when not printable.
pub fn fourcc_name(f: [u8; 4]) -> String {
    if f.iter().all(|b| b.is_ascii_graphic() || *b == b' ') {
        String::from_utf8_lossy(&f).into_owned()
    } else {
        format!("{:#010x}", u32::from_le_bytes(f))
    }
}

/// `Ok` if `offered` contains Z16; else the error lists every node's formats.
///
/// # Errors
/// [`V4lError::Format`] when no node offers Z16.
pub fn pick_z16_node(serial: &str, offered: &[(PathBuf, Vec<[u8; 4]>)]) -> Result<usize, V4lError> {
    offered
        .iter()
        .position(|(_, f)| f.contains(&Z16))
        .ok_or_else(|| V4lError::Format {
            serial: serial.to_owned(),
            offered: offered
                .iter()
                .map(|(p, f)| {
                    let names: Vec<String> = f.iter().map(|x| fourcc_name(*x)).collect();
                    format!("{}: [{}]", p.display(), names.join(", "))
                })
                .collect::<Vec<_>>()
                .join("; "),
        })
}

/// The negotiated frame: size and row stride.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameLayout {
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// Bytes per row (≥ width × 2).
    pub stride: u32,
}

impl FrameLayout {
    /// Checks the format the driver set (`VIDIOC_S_FMT`'s answer) against the one asked for.
    /// A `stride` of 0 means packed rows.
    ///
    /// # Errors
    /// Another size or format ([`V4lError::Size`], listing `sizes`), or a stride below a row.
    pub fn negotiate(
        serial: &str,
        want: (u32, u32),
        got: (u32, u32, [u8; 4]),
        stride: u32,
        sizes: &str,
    ) -> Result<Self, V4lError> {
        let (gw, gh, gf) = got;
        if (gw, gh) != want || gf != Z16 {
            return Err(V4lError::Size {
                serial: serial.to_owned(),
                want_w: want.0,
                want_h: want.1,
                got_w: gw,
                got_h: gh,
                got_fourcc: fourcc_name(gf),
                sizes: sizes.to_owned(),
            });
        }
        let row = u64::from(gw) * 2;
        let stride = if stride == 0 {
            u32::try_from(row).unwrap_or(u32::MAX)
        } else {
            stride
        };
        if u64::from(stride) < row {
            return Err(V4lError::Stride {
                serial: serial.to_owned(),
                stride,
                width: gw,
            });
        }
        Ok(Self {
            width: gw,
            height: gh,
            stride,
        })
    }

    /// Bytes a frame needs: every row but the last at the stride, the last one packed.
    pub fn bytes_needed(&self) -> usize {
        if self.height == 0 {
            return 0;
        }
        (self.height as usize - 1) * self.stride as usize + self.width as usize * 2
    }
}

/// Copies a Z16 frame (`bytes`, rows `layout.stride` apart, little endian) into `out`
/// (`width × height` values, packed rows, mm).
///
/// # Errors
/// `out` of the wrong length, or `bytes` shorter than [`FrameLayout::bytes_needed`].
pub fn copy_z16(
    serial: &str,
    layout: &FrameLayout,
    bytes: &[u8],
    out: &mut [u16],
) -> Result<(), SourceError> {
    let w = layout.width as usize;
    let n = w * layout.height as usize;
    if out.len() != n {
        return Err(SourceError::Buffer {
            serial: serial.to_owned(),
            got: out.len(),
            want: n,
        });
    }
    let need = layout.bytes_needed();
    if bytes.len() < need {
        return Err(V4lError::FrameBytes {
            serial: serial.to_owned(),
            got: bytes.len(),
            need,
            width: layout.width,
            height: layout.height,
            stride: layout.stride,
        }
        .into());
    }
    if w == 0 {
        return Ok(());
    }
    for (row, dst) in out.chunks_exact_mut(w).enumerate() {
        let start = row * layout.stride as usize;
        let src = bytes
            .get(start..start + 2 * w)
            .ok_or_else(|| SourceError::Device {
                serial: serial.to_owned(),
                message: format!("row {row} outside the frame"),
            })?;
        for (d, s) in dst.iter_mut().zip(src.chunks_exact(2)) {
            *d = u16::from_le_bytes([s[0], s[1]]);
        }
    }
    Ok(())
}

/// How a metadata buffer's sequence number relates to the video frame's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pairing {
    /// Same frame.
    Match,
    /// An earlier frame's metadata: drop it, read the next.
    Older,
    /// A later frame's: keep it for the next video frame.
    Newer,
}

/// Compares V4L2 buffer sequence numbers (uvcvideo copies the video buffer's sequence into
/// its metadata buffer), with 32-bit wrap-around.
pub fn pair(meta_seq: u32, video_seq: u32) -> Pairing {
    match meta_seq.wrapping_sub(video_seq) as i32 {
        0 => Pairing::Match,
        d if d < 0 => Pairing::Older,
        _ => Pairing::Newer,
    }
}

/// Consecutive metadata misses after which the metadata node is given up.
const META_MISSES_MAX: u32 = 30;
/// Frames dropped at start while waiting for the first metadata buffer, so the published
/// counter never switches from the kernel's to the device's (which would look like lost
/// frames).
const META_WARMUP_MAX: u32 = 30;

/// Maps each frame's kernel sequence and host time, plus its metadata when there is any, to
/// one published frame counter and one timestamp clock. Once metadata has been seen, a frame
/// without it is extrapolated from the last frame with it (by the kernel sequence, and by
/// host time), so the counter and the clock never switch source.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameClock {
    seq: Unwrap32,
    counter: Unwrap32,
    stamp: Unwrap32,
    /// (published counter, kernel sequence) of the last frame with a device counter.
    counter_base: Option<(u64, u64)>,
    /// (published ns, host ns) of the last frame with a device timestamp.
    stamp_base: Option<(u64, u64)>,
}

impl FrameClock {
    /// Whether any frame has had a device counter.
    pub fn has_metadata(&self) -> bool {
        self.counter_base.is_some()
    }

    /// The published counter and timestamp (ns) of a frame with kernel sequence `seq`, host
    /// time `host_ns` (CLOCK_MONOTONIC) and metadata `md`.
    pub fn map(&mut self, seq: u32, host_ns: u64, md: Option<&FrameMetadata>) -> FrameMeta {
        let seq = self.seq.extend(seq);
        let device_frame_counter = match (md.and_then(|m| m.frame_counter), self.counter_base) {
            (Some(c), _) => {
                let c = self.counter.extend(c);
                self.counter_base = Some((c, seq));
                c
            }
            (None, Some((c, s))) => c + seq.saturating_sub(s),
            (None, None) => seq,
        };
        let device_timestamp_ns = match (md.and_then(|m| m.device_timestamp_us()), self.stamp_base)
        {
            (Some(us), _) => {
                let t = self.stamp.extend(us).saturating_mul(1000);
                self.stamp_base = Some((t, host_ns));
                t
            }
            (None, Some((t, h))) => t + host_ns.saturating_sub(h),
            (None, None) => host_ns,
        };
        FrameMeta {
            device_frame_counter,
            device_timestamp_ns,
            host_capture_ns: None,
        }
    }
}

struct MetaNode {
    path: PathBuf,
    stream: MmapStream<'static>,
    pending: Option<(u32, FrameMetadata)>,
    misses: u32,
    bad: u64,
}

impl MetaNode {
    /// The metadata of video frame `seq`, reading the node until it is found, passed, or
    /// the node has nothing within its timeout.
    fn take(&mut self, seq: u32, serial: &str) -> Option<FrameMetadata> {
        for _ in 0..16 {
            if let Some((s, m)) = self.pending {
                match pair(s, seq) {
                    Pairing::Match => {
                        self.pending = None;
                        self.misses = 0;
                        return Some(m);
                    }
                    Pairing::Newer => return None,
                    Pairing::Older => self.pending = None,
                }
            }
            match CaptureStream::next(&mut self.stream) {
                Ok((buf, m)) => {
                    let used = (m.bytesused as usize).min(buf.len());
                    match parse_metadata(&buf[..used]) {
                        Ok(md) => self.pending = Some((m.sequence, md)),
                        Err(e) => {
                            self.bad += 1;
                            if self.bad.is_power_of_two() {
                                tracing::warn!(camera = %serial, node = %self.path.display(), error = %e, count = self.bad, "unreadable metadata buffer");
                            }
                        }
                    }
                }
                Err(_) => {
                    self.misses += 1;
                    return None;
                }
            }
        }
        None
    }
}

struct Open {
    path: PathBuf,
    stream: MmapStream<'static>,
    layout: FrameLayout,
    meta: Option<MetaNode>,
}

/// The live source. [`Source::start`] finds and opens the camera; frames come at the
/// device's rate ([`Source::device_paced`]).
pub struct V4lSource {
    cfg: V4lConfig,
    open: Option<Open>,
    clock: FrameClock,
    corrupt: u64,
    warmup: u32,
    paired: bool,
}

impl V4lSource {
    /// A source for `cfg` (nothing is opened until `start`).
    pub fn new(cfg: V4lConfig) -> Self {
        Self {
            cfg,
            open: None,
            clock: FrameClock::default(),
            corrupt: 0,
            warmup: 0,
            paired: false,
        }
    }

    fn io(&self, path: &Path, what: &str) -> impl FnOnce(std::io::Error) -> V4lError {
        let serial = self.cfg.serial.clone();
        let path = path.display().to_string();
        let what = what.to_owned();
        move |source| V4lError::Io {
            serial,
            path,
            what,
            source,
        }
    }

    fn open_meta(&self, path: &Path) -> Result<MetaNode, V4lError> {
        let dev = Device::with_path(path).map_err(self.io(path, "open metadata node"))?;
        let mut stream = MmapStream::with_buffers(&dev, Type::MetaCapture, self.cfg.buffers)
            .map_err(self.io(path, "metadata VIDIOC_REQBUFS/mmap"))?;
        // Metadata completes together with its video frame: a short wait is enough.
        stream.set_timeout(Duration::from_millis(10));
        Ok(MetaNode {
            path: path.to_owned(),
            stream,
            pending: None,
            misses: 0,
            bad: 0,
        })
    }

    fn open(&self) -> Result<Open, V4lError> {
        let serial = self.cfg.serial.as_str();
        let cam = match &self.cfg.device {
            Some(path) => camera_at(&self.cfg.roots, path, serial)?,
            None => find_camera(&self.cfg.roots, serial)?,
        };
        let mut offered = Vec::new();
        let mut devices = Vec::new();
        for p in &cam.pairs {
            let dev = Device::with_path(&p.video).map_err(self.io(&p.video, "open"))?;
            let formats = dev
                .enum_formats()
                .map_err(self.io(&p.video, "VIDIOC_ENUM_FMT"))?;
            offered.push((
                p.video.clone(),
                formats.iter().map(|f| f.fourcc.repr).collect::<Vec<_>>(),
            ));
            devices.push(dev);
        }
        let k = pick_z16_node(serial, &offered)?;
        let (Some(pair), Some(dev)) = (cam.pairs.get(k), devices.get(k)) else {
            return Err(V4lError::Format {
                serial: serial.to_owned(),
                offered: "none".into(),
            });
        };
        let path = &pair.video;
        let z16 = FourCC::new(&Z16);
        let got = dev
            .set_format(&Format::new(self.cfg.width, self.cfg.height, z16))
            .map_err(self.io(path, "VIDIOC_S_FMT"))?;
        let sizes = dev
            .enum_framesizes(z16)
            .map(|v| {
                v.iter()
                    .map(|s| s.size.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            })
            .unwrap_or_else(|e| format!("(unknown: {e})"));
        let layout = FrameLayout::negotiate(
            serial,
            (self.cfg.width, self.cfg.height),
            (got.width, got.height, got.fourcc.repr),
            got.stride,
            &sizes,
        )?;
        let params = dev
            .set_params(&Parameters::with_fps(self.cfg.fps))
            .map_err(self.io(path, "VIDIOC_S_PARM"))?;
        let iv = params.interval;
        if u64::from(iv.numerator) * u64::from(self.cfg.fps) != u64::from(iv.denominator) {
            tracing::warn!(camera = %serial, node = %path.display(), asked_fps = self.cfg.fps, interval = %format!("{}/{}", iv.numerator, iv.denominator), "the driver set another frame interval");
        }
        let mut stream = MmapStream::with_buffers(dev, Type::VideoCapture, self.cfg.buffers)
            .map_err(self.io(path, "VIDIOC_REQBUFS/mmap"))?;
        stream.set_timeout(self.cfg.frame_timeout);
        let meta = match (&pair.metadata, self.cfg.metadata) {
            (Some(m), true) => match self.open_meta(m) {
                Ok(n) => Some(n),
                Err(e) => {
                    tracing::warn!(camera = %serial, error = %e, "no metadata node; using kernel sequence and host timestamps");
                    None
                }
            },
            (None, true) => {
                tracing::warn!(camera = %serial, "no metadata node next to the depth node; using kernel sequence and host timestamps");
                None
            }
            _ => None,
        };
        tracing::info!(camera = %serial, node = %path.display(), metadata = ?meta.as_ref().map(|m| m.path.display().to_string()), width = layout.width, height = layout.height, stride = layout.stride, by_id = cam.from_by_id, via = ?cam.via.as_ref().map(|p| p.display().to_string()), "opened");
        Ok(Open {
            path: path.clone(),
            stream,
            layout,
            meta,
        })
    }
}

impl Source for V4lSource {
    fn info(&self) -> SourceInfo {
        SourceInfo {
            serial: self.cfg.serial.clone(),
            width: self.cfg.width,
            height: self.cfg.height,
            depth_unit_m: 0.001,
            fps: f64::from(self.cfg.fps),
            simulated: false,
            replayed: false,
        }
    }

    fn device_paced(&self) -> bool {
        true
    }

    fn start(&mut self) -> Result<(), SourceError> {
        self.open = Some(self.open()?);
        Ok(())
    }

    /// Fills `out` with the next frame (mm), blocking until the camera delivers it (at most
    /// `frame_timeout`). Frame counter: the D4xx metadata's, and timestamp: the sensor
    /// timestamp (device clock, ns). A frame whose metadata is missing gets values
    /// extrapolated from the last frame that had it ([`FrameClock`]). A camera with no
    /// metadata at all gets the kernel buffer sequence and timestamp (CLOCK_MONOTONIC, ns).
    fn next_frame(&mut self, _slot: u64, out: &mut [u16]) -> Result<FrameMeta, SourceError> {
        let serial = self.cfg.serial.clone();
        let timeout_ms = self.cfg.frame_timeout.as_millis();
        let Some(open) = self.open.as_mut() else {
            return Err(V4lError::NotStarted { serial }.into());
        };
        loop {
            let mut bad = 0;
            let (seq, host_ns) = loop {
                let (buf, m) = CaptureStream::next(&mut open.stream).map_err(|e| {
                    if e.kind() == std::io::ErrorKind::TimedOut {
                        V4lError::Timeout {
                            serial: serial.clone(),
                            path: open.path.display().to_string(),
                            ms: timeout_ms,
                        }
                    } else {
                        V4lError::Io {
                            serial: serial.clone(),
                            path: open.path.display().to_string(),
                            what: "VIDIOC_DQBUF".into(),
                            source: e,
                        }
                    }
                })?;
                let used = (m.bytesused as usize).min(buf.len());
                let flagged = m.flags.contains(BufFlags::ERROR);
                let host_ns = i128::from(m.timestamp.sec) * 1_000_000_000
                    + i128::from(m.timestamp.usec) * 1_000;
                match copy_z16(&serial, &open.layout, &buf[..used], out) {
                    Ok(()) if !flagged => break (m.sequence, u64::try_from(host_ns).unwrap_or(0)),
                    r => {
                        bad += 1;
                        self.corrupt += 1;
                        tracing::warn!(camera = %serial, sequence = m.sequence, bytes = used, flagged, total = self.corrupt, "corrupt frame skipped");
                        if bad >= 3 {
                            return Err(r.err().unwrap_or_else(|| SourceError::Device {
                                serial: serial.clone(),
                                message: "3 frames in a row flagged corrupt by the driver".into(),
                            }));
                        }
                    }
                }
            };
            let md = open.meta.as_mut().and_then(|n| n.take(seq, &serial));
            if open
                .meta
                .as_ref()
                .is_some_and(|n| n.misses >= META_MISSES_MAX)
            {
                tracing::warn!(camera = %serial, "no metadata for {META_MISSES_MAX} frames; extrapolating counter and timestamps from the kernel's from now on");
                open.meta = None;
            }
            self.paired |= md.is_some();
            if open.meta.is_some() && !self.paired && self.warmup < META_WARMUP_MAX {
                // Not yet paired with metadata: skip, so the counter starts on the device's.
                self.warmup += 1;
                continue;
            }
            return Ok(self.clock.map(seq, host_ns, md.as_ref()));
        }
    }

    fn stop(&mut self) {
        if let Some(mut o) = self.open.take() {
            use v4l::io::traits::Stream as _;
            if let Err(e) = o.stream.stop() {
                tracing::warn!(camera = %self.cfg.serial, error = %e, "VIDIOC_STREAMOFF");
            }
            if let Some(m) = o.meta.as_mut() {
                let _ = m.stream.stop();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn z16_node_is_picked_or_formats_are_listed() {
        let offered = vec![
            (PathBuf::from("/dev/video2"), vec![*b"YUYV", *b"RGB3"]),
            (PathBuf::from("/dev/video0"), vec![*b"GREY", Z16]),
        ];
        assert_eq!(pick_z16_node("836212060125", &offered).unwrap(), 1);
        let e = pick_z16_node("836212060125", &offered[..1])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("camera 836212060125")
                && e.contains("/dev/video2: [YUYV, RGB3]")
                && e.contains("Z16"),
            "{e}"
        );
        assert_eq!(fourcc_name([0, 1, 2, 3]), "0x03020100");
        assert_eq!(
            FourCC::new(&Z16).repr,
            0x2036_315a_u32.to_le_bytes(),
            "V4L2_PIX_FMT_Z16"
        );
    }

    #[test]
    fn negotiation_rejects_other_sizes_and_short_strides() {
        let l = FrameLayout::negotiate("c1", (640, 480), (640, 480, Z16), 0, "").unwrap();
        assert_eq!(l.stride, 1280, "0 = packed");
        let e = FrameLayout::negotiate("c1", (640, 480), (1280, 720, Z16), 2560, "1280x720")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("c1") && e.contains("640x480") && e.contains("1280x720"),
            "{e}"
        );
        let e = FrameLayout::negotiate("c1", (640, 480), (640, 480, *b"YUYV"), 0, "")
            .unwrap_err()
            .to_string();
        assert!(e.contains("YUYV"), "{e}");
        let e = FrameLayout::negotiate("c1", (640, 480), (640, 480, Z16), 1000, "")
            .unwrap_err()
            .to_string();
        assert!(e.contains("bytesperline 1000"), "{e}");
    }

    /// A `w × h` Z16 frame with rows `stride` bytes apart (padding bytes 0xAB), pixel value
    /// `f(x, y)`.
    fn frame(w: usize, h: usize, stride: usize, f: impl Fn(usize, usize) -> u16) -> Vec<u8> {
        let mut b = vec![0xAB; stride * h];
        for y in 0..h {
            for x in 0..w {
                b[y * stride + 2 * x..y * stride + 2 * x + 2]
                    .copy_from_slice(&f(x, y).to_le_bytes());
            }
        }
        b
    }

    #[test]
    fn rows_are_copied_across_padded_strides() {
        let f = |x: usize, y: usize| (1000 + 10 * y + x) as u16;
        for stride in [8usize, 12, 64] {
            let l = FrameLayout::negotiate("c", (4, 3), (4, 3, Z16), stride as u32, "").unwrap();
            let bytes = frame(4, 3, stride, f);
            let mut out = vec![0u16; 12];
            copy_z16("c", &l, &bytes, &mut out).unwrap();
            for y in 0..3 {
                for x in 0..4 {
                    assert_eq!(out[y * 4 + x], f(x, y), "stride {stride} at ({x},{y})");
                }
            }
            // The last row need not be padded.
            let trimmed = &bytes[..l.bytes_needed()];
            let mut out2 = vec![0u16; 12];
            copy_z16("c", &l, trimmed, &mut out2).unwrap();
            assert_eq!(out, out2);
        }
    }

    #[test]
    fn short_frames_and_wrong_buffers_are_errors() {
        let l = FrameLayout::negotiate("cam7", (640, 480), (640, 480, Z16), 0, "").unwrap();
        let mut out = vec![0u16; 640 * 480];
        let e = copy_z16("cam7", &l, &vec![0; 640 * 480], &mut out)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("cam7")
                && e.contains("frame of 307200 bytes")
                && e.contains("640x480x2")
                && e.contains("614400"),
            "{e}"
        );
        let e = copy_z16("cam7", &l, &vec![0; 640 * 480 * 2], &mut out[..10])
            .unwrap_err()
            .to_string();
        assert!(e.contains("cam7") && e.contains("10 pixels"), "{e}");
    }

    fn md(counter: u32, us: u32) -> FrameMetadata {
        FrameMetadata {
            frame_counter: Some(counter),
            sensor_timestamp_us: Some(us),
            ..FrameMetadata::default()
        }
    }

    #[test]
    fn frame_clock_without_metadata_is_the_kernels() {
        let mut c = FrameClock::default();
        let a = c.map(7, 1_000, None);
        let b = c.map(9, 67_000, None);
        assert_eq!((a.device_frame_counter, a.device_timestamp_ns), (7, 1_000));
        assert_eq!((b.device_frame_counter, b.device_timestamp_ns), (9, 67_000));
        assert!(!c.has_metadata());
    }

    #[test]
    fn frame_clock_keeps_the_device_clock_when_metadata_drops_out() {
        let mut c = FrameClock::default();
        let a = c.map(0, 5_000_000, Some(&md(4242, 1_000_000)));
        assert_eq!(
            (a.device_frame_counter, a.device_timestamp_ns),
            (4242, 1_000_000_000)
        );
        assert!(c.has_metadata());
        // Two frames later (kernel sequence 2), 66.7 ms later on the host, no metadata.
        let b = c.map(2, 71_700_000, None);
        assert_eq!(
            b.device_frame_counter, 4244,
            "extrapolated by the kernel sequence"
        );
        assert_eq!(
            b.device_timestamp_ns, 1_066_700_000,
            "extrapolated by host time"
        );
        // Metadata again: the device's values.
        let d = c.map(3, 105_000_000, Some(&md(4245, 1_100_000)));
        assert_eq!(
            (d.device_frame_counter, d.device_timestamp_ns),
            (4245, 1_100_000_000)
        );
        // The µs timestamp wraps after 2^32 µs (71.6 min); the published clock does not.
        let mut c = FrameClock::default();
        c.map(0, 0, Some(&md(1, u32::MAX - 10)));
        let e = c.map(1, 33_000_000, Some(&md(2, 5)));
        assert_eq!(e.device_timestamp_ns, ((1u64 << 32) + 5) * 1000);
    }

    #[test]
    fn metadata_pairs_by_sequence_with_wrap() {
        assert_eq!(pair(10, 10), Pairing::Match);
        assert_eq!(pair(9, 10), Pairing::Older);
        assert_eq!(pair(11, 10), Pairing::Newer);
        assert_eq!(pair(u32::MAX, 0), Pairing::Older, "wrap");
        assert_eq!(pair(0, u32::MAX), Pairing::Newer, "wrap");
    }

    #[test]
    fn a_device_path_that_is_not_there_fails_start_naming_it() {
        let d = std::env::temp_dir().join(format!("dexrig-v4l-dev-{}", std::process::id()));
        std::fs::create_dir_all(d.join("dev/dexrig")).unwrap();
        let link = d.join("dev/dexrig/836212060125-depth");
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink("../video0", &link).unwrap();
        let mut cfg = V4lConfig::new("836212060125");
        cfg.roots = DiscoveryRoots {
            sysfs: d.join("sys"),
            dev: d.join("dev"),
        };
        cfg.device = Some(link.clone());
        let mut s = V4lSource::new(cfg.clone());
        let e = s.start().unwrap_err().to_string();
        assert!(
            e.contains("836212060125") && e.contains(&link.display().to_string()),
            "{e}"
        );
        // Found by serial, the udev link is tried first and named the same way.
        cfg.device = None;
        let e = V4lSource::new(cfg).start().unwrap_err().to_string();
        assert!(e.contains(&link.display().to_string()), "{e}");
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn a_camera_that_is_not_there_fails_start_with_its_serial() {
        let d = std::env::temp_dir().join(format!("dexrig-v4l-none-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let mut cfg = V4lConfig::new("836212060125");
        cfg.roots = DiscoveryRoots {
            sysfs: d.join("sys"),
            dev: d.join("dev"),
        };
        let mut s = V4lSource::new(cfg);
        assert!(s.device_paced());
        let e = s.start().unwrap_err().to_string();
        assert!(
            e.contains("836212060125") && e.contains("no V4L2 video devices"),
            "{e}"
        );
        let mut out = vec![0u16; 640 * 480];
        let e = s.next_frame(0, &mut out).unwrap_err().to_string();
        assert!(e.contains("not started"), "{e}");
        std::fs::remove_dir_all(&d).ok();
    }
}
