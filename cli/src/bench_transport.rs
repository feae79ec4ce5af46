//! `dexrig bench transport`: publish → receive latency of depth frames from N camera
//! processes, over iceoryx2 shared memory (zero-copy loans, the rig's transport) and, in the same
//! run, over a copying Unix-domain-socket transport (the baseline), with the floor of shared
//! memory measured first: the same shared-memory run with an empty payload. (`dexrig bench
//! sim-render` is [`crate::bench_sim_render`].)
//!
//! **Order.** One invocation runs the floor, then shared memory, then the socket, each for
//! `seconds` s with fresh publisher processes, so the three are measured side by side on the
//! same (noisy) machine and their ratios are read within one run.
//!
//! **Processes.** The bench spawns one publisher per camera, the hidden subcommand
//! `dexrig bench transport-publisher` of the same binary. Over its stdin each child gets its
//! pre-rendered frame (`width × height` u16, little endian), reports `ready` on stdout once its
//! transport is connected, then gets the common start time (CLOCK_MONOTONIC, ns, u64 LE) and
//! publishes one frame per slot of `1/fps` s from then on, for `seconds` s: all cameras in the
//! same slot (like hardware-synced cameras), or with `--stagger` camera i offset by i/N of a
//! period. It ends with `sent N late M` on stdout.
//!
//! **What is timed.** The publisher stamps [`FrameHeader::host_monotonic_ns`] once the frame
//! is in the transport's send memory: for shared memory after copying it into the loan (the
//! stand-in for a source filling its loan), right before `send()`; for the socket right before
//! `write_all` of header + payload from its own buffer. The receiver stamps after it can read
//! the whole frame and has checksummed 4 of its rows (against the frame it sent the child): for
//! shared memory after `receive()` of the sample, for the socket after `read_exact` of the
//! full frame into its buffer. Latency = receive stamp − send stamp (ms), both CLOCK_MONOTONIC
//! on one host.
//!
//! **Receivers.** Shared memory: one thread, a WaitSet on the cameras' event services; on any
//! wake-up it drains every subscriber. Socket: one blocking reader thread per camera (the best
//! case for sockets on 2 cores).
//!
//! **The floor** ([`Transport::ShmFloor`]) is the shared-memory run with only the payload
//! length changed: the same publisher processes (spawned the same way, given the same frame on
//! stdin, paced on the same slots, `--stagger` the same), services opened the same way
//! ([`open_depth_service`] / [`open_depth_event`], [`LIMITS`], a publisher with the same
//! `initial_max_slice_len` and static allocation, under the run's rig prefix + `-floor`), the
//! same `loan_slice_uninit` → header → `send()` → `notify()`, and the same receiver (one
//! WaitSet over the event services, every subscriber drained on each wake-up, [`check_frame`]
//! and the sequence checks). The difference: the loan is a `[u16]` of length 0 and the header
//! says `height` 0 (a valid empty frame: `stride × height` = 0 pixels), so the publisher copies
//! nothing into the loan and the receiver has no rows to checksum. Its latency is therefore the
//! cost of the loan's header write, `send()`, the event notification, the receiver's wake-up
//! from the WaitSet and `receive()` of the sample: notify → wake-up → receive, the part no
//! payload size can remove. What shared memory adds above it: the receiver touching 4 rows of
//! the frame (cache misses on memory another core wrote) and, with all cameras in one slot,
//! the other publishers copying their 600 KB frames into their loans on the same 2 cores while
//! the receiver waits for one. `shm_over_floor_p50` = `shm_ms.p50 / floor_ms.p50`.
//!
//! **Lost** = frames the children sent − frames received, per camera (sequence numbers are
//! checked to increase). A shared-memory subscriber drops its oldest sample when more than
//! [`LIMITS`]`.subscriber_max_buffer_size` are queued; the socket never drops (a slow reader
//! blocks the writer instead, which shows up as `late` slots in the child).

use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use serde::Serialize;

use dexrig_fit::render::DepthImage;
use dexrig_ipc_schema::{
    check_frame, flags, open_depth_event, open_depth_service, FrameError, FrameHeader, IpcError,
    ServiceNames, LIMITS,
};
use dexrig_sim::noise::{D415Noise, Rng};

use crate::bench::Quantiles;

/// Bytes of a [`FrameHeader`] on the socket (its `repr(C)` layout, little endian).
pub const HEADER_BYTES: usize = core::mem::size_of::<FrameHeader>();

/// Errors of the transport bench; each names the camera, service or socket.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// Bad arguments.
    #[error("{0}")]
    Args(String),
    /// Opening a service.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// Another iceoryx2 failure.
    #[error("{what}: {message}")]
    Iceoryx {
        /// What failed (names the camera and service).
        what: String,
        /// iceoryx2's message.
        message: String,
    },
    /// A publisher process could not be started or talked to.
    #[error("camera {camera}: publisher process: {message}")]
    Publisher {
        /// Camera serial.
        camera: String,
        /// What happened (with the child's stderr where there is one).
        message: String,
    },
    /// Socket failures.
    #[error("camera {camera}: socket {path}: {message}")]
    Socket {
        /// Camera serial (or "all" before a camera is known).
        camera: String,
        /// Socket path.
        path: String,
        /// What happened.
        message: String,
    },
    /// A received frame failed its checks.
    #[error(transparent)]
    Frame(#[from] FrameError),
    /// A received frame is out of order or from the wrong camera.
    #[error("camera {camera}: {message}")]
    Protocol {
        /// Camera serial.
        camera: String,
        /// What was wrong.
        message: String,
    },
    /// Rendering the frames.
    #[error("sim frames: {0}")]
    Render(dexrig_capture::sim::SceneError),
}

/// By hand instead of `#[from]`: the cause is in the message only, not also a `source()`, so
/// `{:#}` chains print it once.
impl From<dexrig_capture::sim::SceneError> for TransportError {
    fn from(e: dexrig_capture::sim::SceneError) -> Self {
        Self::Render(e)
    }
}

fn iox(what: String) -> impl FnOnce(&dyn std::fmt::Debug) -> TransportError {
    move |e| TransportError::Iceoryx {
        what,
        message: format!("{e:?}"),
    }
}

pub use dexrig_ipc_schema::clock::monotonic_ns;
use dexrig_ipc_schema::clock::realtime_offset_ns;

/// Serial of bench camera `i`.
pub fn bench_serial(i: usize) -> String {
    format!("sim{i:02}")
}

// ---------------------------------------------------------------------------------------------
// Frames: the simulated scene (the same as dexrig-capture's sim source).

pub use dexrig_capture::sim::{quantise_mm, SimScene};

/// Slot of the grasp the transport bench renders (the hand around the can).
pub const BENCH_SLOT: u64 = 150;

/// What `source` in the JSON says.
pub const SOURCE: &str = "sim: dexrig-capture's scene (ring rig camera i, scripted grasp slot 150), D415 noise with edge artefacts, seed 1 ^ camera, rendered once per camera before the run, mm";

/// One pre-rendered 640×480 frame (mm) per camera.
///
/// # Errors
/// Scene construction failures.
pub fn render_bench_frames(
    cameras: usize,
    seed: u64,
) -> Result<(u32, u32, Vec<Vec<u16>>), TransportError> {
    let scene = SimScene::new()?;
    let noise = D415Noise::with_edge_artifacts();
    let k = scene.camera(0).intrinsics;
    let mut img = DepthImage::empty(k.width, k.height);
    let mut frames = Vec::with_capacity(cameras);
    for i in 0..cameras {
        scene.render(i, BENCH_SLOT, &mut img);
        let mut rng = Rng::new(seed ^ (i as u64).wrapping_mul(0x9E37_79B9));
        noise.apply(&mut img, scene.camera(i).intrinsics.fx, &mut rng);
        let mut f = vec![0u16; img.data.len()];
        quantise_mm(&img, &mut f);
        frames.push(f);
    }
    Ok((k.width, k.height, frames))
}

/// Sum of rows 0, h/4, h/2 and 3h/4 (the payload "touch"), from any pixel accessor; 0 for an
/// empty frame (`h` or `w` 0: no rows to touch).
fn checksum_rows(w: usize, h: usize, px: impl Fn(usize) -> u16) -> u64 {
    let mut s = 0u64;
    if w == 0 || h == 0 {
        return s;
    }
    for r in [0, h / 4, h / 2, 3 * h / 4] {
        for x in 0..w {
            s = s.wrapping_mul(31).wrapping_add(u64::from(px(r * w + x)));
        }
    }
    s
}

// ---------------------------------------------------------------------------------------------
// The header on the socket.

/// Writes `h` into `out` in its `repr(C)` layout, little endian (what shared memory holds).
pub fn encode_header(h: &FrameHeader, out: &mut [u8; HEADER_BYTES]) {
    out[0..4].copy_from_slice(&h.magic.to_le_bytes());
    out[4..6].copy_from_slice(&h.version.to_le_bytes());
    out[6..8].copy_from_slice(&h.pixel_format.to_le_bytes());
    out[8..40].copy_from_slice(&h.serial);
    out[40..44].copy_from_slice(&h.camera_index.to_le_bytes());
    out[44..48].copy_from_slice(&h.width.to_le_bytes());
    out[48..52].copy_from_slice(&h.height.to_le_bytes());
    out[52..56].copy_from_slice(&h.stride_px.to_le_bytes());
    out[56..64].copy_from_slice(&h.sequence.to_le_bytes());
    out[64..72].copy_from_slice(&h.device_frame_counter.to_le_bytes());
    out[72..80].copy_from_slice(&h.device_timestamp_ns.to_le_bytes());
    out[80..88].copy_from_slice(&h.host_monotonic_ns.to_le_bytes());
    out[88..96].copy_from_slice(&h.realtime_offset_ns.to_le_bytes());
    out[96..100].copy_from_slice(&h.depth_unit_m.to_le_bytes());
    out[100..104].copy_from_slice(&h.flags.to_le_bytes());
}

/// Reads a header written by [`encode_header`].
pub fn decode_header(b: &[u8; HEADER_BYTES]) -> FrameHeader {
    let u16_at = |o: usize| u16::from_le_bytes([b[o], b[o + 1]]);
    let u32_at = |o: usize| u32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]]);
    let u64_at = |o: usize| {
        let mut a = [0u8; 8];
        a.copy_from_slice(&b[o..o + 8]);
        u64::from_le_bytes(a)
    };
    let mut serial = [0u8; dexrig_ipc_schema::SERIAL_LEN];
    serial.copy_from_slice(&b[8..40]);
    FrameHeader {
        magic: u32_at(0),
        version: u16_at(4),
        pixel_format: u16_at(6),
        serial,
        camera_index: u32_at(40),
        width: u32_at(44),
        height: u32_at(48),
        stride_px: u32_at(52),
        sequence: u64_at(56),
        device_frame_counter: u64_at(64),
        device_timestamp_ns: u64_at(72),
        host_monotonic_ns: u64_at(80),
        realtime_offset_ns: u64_at(88) as i64,
        depth_unit_m: f32::from_bits(u32_at(96)),
        flags: u32_at(100),
    }
}

// ---------------------------------------------------------------------------------------------
// The publisher (child process).

/// Which transport a publisher uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Transport {
    /// iceoryx2 shared memory, zero-copy loans.
    Shm,
    /// The floor of [`Transport::Shm`]: the same services, publisher, event and WaitSet, with
    /// an empty payload (a `[u16]` loan of length 0, header `height` 0).
    ShmFloor,
    /// A Unix-domain stream socket, header + payload copied through the kernel.
    Uds,
}

/// Settings of one publisher process.
#[derive(Debug, Clone)]
pub struct PublisherOptions {
    /// Transport.
    pub transport: Transport,
    /// Camera index in the rig.
    pub camera: usize,
    /// Rig prefix of the service names (shm).
    pub rig: String,
    /// Socket path (uds).
    pub socket: Option<PathBuf>,
    /// Frame rate (Hz).
    pub fps: f64,
    /// Publishing time (s).
    pub seconds: f64,
    /// Frame width (px).
    pub width: u32,
    /// Frame height (px).
    pub height: u32,
    /// Offset of this camera's frame slots from the common start (ns).
    pub phase_ns: u64,
}

fn child_err(serial: &str, message: impl Into<String>) -> TransportError {
    TransportError::Publisher {
        camera: serial.to_owned(),
        message: message.into(),
    }
}

/// Paces slots of `period_ns` from `start_ns` for `slots` slots, like the capture loop: a slot
/// whose deadline passed by more than a period is skipped and counted as late. Calls `publish`
/// with (slot, gap) for each slot on time; it returns whether the frame went out.
fn paced(
    start_ns: u64,
    period_ns: u64,
    slots: u64,
    mut publish: impl FnMut(u64, bool) -> Result<bool, TransportError>,
) -> Result<(u64, u64), TransportError> {
    let (mut sent, mut late, mut gap) = (0u64, 0u64, false);
    let mut slot = 0u64;
    while slot < slots {
        let due = start_ns + slot * period_ns;
        let now = monotonic_ns();
        if now > due + period_ns {
            let behind = (now - due) / period_ns;
            late += behind;
            slot += behind;
            gap = true;
            continue;
        }
        if now < due {
            std::thread::sleep(Duration::from_nanos(due - now));
        }
        if publish(slot, gap)? {
            sent += 1;
            gap = false;
        } else {
            gap = true;
        }
        slot += 1;
    }
    Ok((sent, late))
}

/// Runs one publisher process (stdin/stdout protocol in the module docs). Returns (sent, late).
///
/// # Errors
/// Failures reading the frame or start time, or setting up the transport; each names the
/// camera and service or socket.
pub fn run_publisher(o: &PublisherOptions) -> Result<(u64, u64), TransportError> {
    let serial = bench_serial(o.camera);
    // Die with the bench: a bench killed by a signal (its Drop guard never runs) leaves no
    // publisher behind.
    rustix::process::set_parent_process_death_signal(Some(rustix::process::Signal::KILL))
        .map_err(|e| child_err(&serial, format!("prctl(PR_SET_PDEATHSIG): {e}")))?;
    let n = o.width as usize * o.height as usize;
    if n == 0 || n > LIMITS.max_slice_len {
        return Err(child_err(
            &serial,
            format!(
                "frame {}x{} outside 1..={} pixels",
                o.width, o.height, LIMITS.max_slice_len
            ),
        ));
    }
    let mut stdin = std::io::stdin().lock();
    let mut bytes = vec![0u8; HEADER_BYTES + 2 * n];
    stdin
        .read_exact(&mut bytes[HEADER_BYTES..])
        .map_err(|e| child_err(&serial, format!("reading the frame from stdin: {e}")))?;
    let frame: Vec<u16> = bytes[HEADER_BYTES..]
        .chunks_exact(2)
        .map(|c| u16::from_le_bytes([c[0], c[1]]))
        .collect();
    let mut header = FrameHeader::new(&serial, o.camera as u32, o.width, o.height);
    header.flags = flags::SIMULATED;
    let period_ns = (1e9 / o.fps.max(0.1)) as u64;
    let slots = (o.seconds * o.fps).round().max(1.0) as u64;
    let ready_then_start = |stdin: &mut std::io::StdinLock<'_>| -> Result<u64, TransportError> {
        println!("ready");
        std::io::stdout()
            .flush()
            .map_err(|e| child_err(&serial, format!("stdout: {e}")))?;
        let mut b = [0u8; 8];
        stdin
            .read_exact(&mut b)
            .map_err(|e| child_err(&serial, format!("reading the start time from stdin: {e}")))?;
        Ok(u64::from_le_bytes(b))
    };
    let stamp = |h: &mut FrameHeader, slot: u64, sent: u64, gap: bool| {
        h.sequence = sent;
        h.device_frame_counter = slot;
        h.device_timestamp_ns = slot * period_ns;
        h.flags = flags::SIMULATED | if gap { flags::GAP_BEFORE } else { 0 };
        h.realtime_offset_ns = realtime_offset_ns();
        h.host_monotonic_ns = monotonic_ns();
    };
    match o.transport {
        Transport::Shm | Transport::ShmFloor => {
            // The floor loans and sends an empty slice; everything else is the same.
            let len = if o.transport == Transport::ShmFloor {
                header.height = 0;
                0
            } else {
                n
            };
            let name = ServiceNames::new(&o.rig).depth(&serial);
            let node = dexrig_ipc_schema::create_node(
                &format!("camera {serial}: create node"),
                SignalHandlingMode::Disabled,
            )?;
            let service = open_depth_service(&node, &name)?;
            let event = open_depth_event(&node, &name)?;
            let publisher = service
                .publisher_builder()
                .initial_max_slice_len(n)
                .allocation_strategy(AllocationStrategy::Static)
                .create()
                .map_err(|e| iox(format!("camera {serial}: create publisher on '{name}'"))(&e))?;
            let notifier = event
                .notifier_builder()
                .create()
                .map_err(|e| iox(format!("camera {serial}: create notifier on '{name}'"))(&e))?;
            let start = ready_then_start(&mut stdin)? + o.phase_ns;
            let mut sent_so_far = 0u64;
            paced(start, period_ns, slots, |slot, gap| {
                let Ok(sample) = publisher.loan_slice_uninit(len) else {
                    return Ok(false);
                };
                let mut sample = sample.write_from_slice(&frame[..len]);
                stamp(&mut header, slot, sent_so_far, gap);
                *sample.user_header_mut() = header;
                if sample.send().is_err() {
                    return Ok(false);
                }
                let _ = notifier.notify();
                sent_so_far += 1;
                Ok(true)
            })
        }
        Transport::Uds => {
            let path = o
                .socket
                .clone()
                .ok_or_else(|| child_err(&serial, "--socket is required for uds"))?;
            let sock_err = |message: String| TransportError::Socket {
                camera: serial.clone(),
                path: path.display().to_string(),
                message,
            };
            let mut stream =
                UnixStream::connect(&path).map_err(|e| sock_err(format!("connect: {e}")))?;
            stream
                .write_all(&(o.camera as u32).to_le_bytes())
                .map_err(|e| sock_err(format!("hello: {e}")))?;
            let start = ready_then_start(&mut stdin)? + o.phase_ns;
            let mut sent_so_far = 0u64;
            let mut hb = [0u8; HEADER_BYTES];
            paced(start, period_ns, slots, |slot, gap| {
                stamp(&mut header, slot, sent_so_far, gap);
                encode_header(&header, &mut hb);
                bytes[..HEADER_BYTES].copy_from_slice(&hb);
                stream
                    .write_all(&bytes)
                    .map_err(|e| sock_err(format!("write frame {slot}: {e}")))?;
                sent_so_far += 1;
                Ok(true)
            })
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The bench (parent process).

/// Settings of `dexrig bench transport`.
#[derive(Debug, Clone)]
pub struct TransportOptions {
    /// Camera processes.
    pub cameras: usize,
    /// Frame rate per camera (Hz).
    pub fps: f64,
    /// Publishing time per transport (s).
    pub seconds: f64,
    /// Noise seed of the pre-rendered frames.
    pub seed: u64,
    /// Spread the cameras' frame slots evenly over the frame period instead of publishing
    /// all in the same slot (hardware-synced cameras).
    pub stagger: bool,
}

/// Counts of one transport's run.
#[derive(Debug, Serialize, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counts {
    /// Frames the publishers sent.
    pub sent: u64,
    /// Frames received.
    pub received: u64,
    /// sent − received.
    pub lost: u64,
    /// Slots the publishers skipped because they were behind (late by more than a period).
    pub late: u64,
    /// Received frames whose checksummed rows differ from the frame sent.
    pub corrupt: u64,
}

/// Result of `dexrig bench transport`.
#[derive(Debug, Serialize)]
pub struct TransportBench {
    /// Shared-memory publish → receive latency (ms).
    pub shm_ms: Quantiles,
    /// Unix-socket publish → receive latency (ms).
    pub uds_ms: Quantiles,
    /// The floor: shared-memory latency of an empty payload (ms), same code path as `shm_ms`
    /// (see the module docs).
    pub floor_ms: Quantiles,
    /// `uds_ms.p50 / shm_ms.p50`.
    pub ratio_p50: f64,
    /// `uds_ms.p99 / shm_ms.p99`.
    pub ratio_p99: f64,
    /// `shm_ms.p50 / floor_ms.p50`: how far shared memory is above notify → wake-up → receive.
    pub shm_over_floor_p50: f64,
    /// Frames received, both transports (shm + uds; the floor run is counted in `floor`).
    pub frames: u64,
    /// Frames lost (sent − received), both transports (shm + uds).
    pub lost: u64,
    /// Shared-memory counts.
    pub shm: Counts,
    /// Socket counts.
    pub uds: Counts,
    /// Floor-run counts (empty payload over shared memory).
    pub floor: Counts,
    /// Camera processes.
    pub cameras: usize,
    /// Frame rate per camera (Hz).
    pub fps: f64,
    /// Publishing time per run (floor, shm, uds) (s).
    pub seconds: f64,
    /// Cameras' slots spread over the frame period (false: all in the same slot).
    pub stagger: bool,
    /// Frame size (px).
    pub width: u32,
    /// Frame size (px).
    pub height: u32,
    /// Bytes per frame on the socket (header + payload).
    pub frame_bytes: usize,
    /// Where the frames come from.
    pub source: String,
    /// How each transport is received.
    pub receivers: String,
}

/// The human-readable report: settings, one line per run (floor, shared memory, socket) with
/// its quantiles and counts, then `shm_over_floor_p50` and the socket ratios.
impl std::fmt::Display for TransportBench {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "{} cameras × {} fps × {}x{} u16 ({} bytes/frame), {} s per run (floor, shm, socket), {}",
            self.cameras,
            self.fps,
            self.width,
            self.height,
            self.frame_bytes,
            self.seconds,
            if self.stagger {
                "slots staggered"
            } else {
                "all cameras in the same slot"
            }
        )?;
        for (label, l, c) in [
            ("floor (empty)", &self.floor_ms, &self.floor),
            ("shared memory", &self.shm_ms, &self.shm),
            ("unix socket", &self.uds_ms, &self.uds),
        ] {
            writeln!(
                f,
                "  {label:13}  p50 {:7.3} ms  p99 {:7.3} ms  max {:7.3} ms  | sent {} received {} lost {} late {} corrupt {}",
                l.p50, l.p99, l.max, c.sent, c.received, c.lost, c.late, c.corrupt
            )?;
        }
        writeln!(
            f,
            "  shared memory / floor: p50 {:.2}×",
            self.shm_over_floor_p50
        )?;
        writeln!(
            f,
            "  socket / shared memory: p50 {:.1}×, p99 {:.1}×",
            self.ratio_p50, self.ratio_p99
        )
    }
}

/// One publisher child and its pipes; killed on drop unless reaped.
struct Publisher {
    serial: String,
    child: Child,
    stdin: Option<ChildStdin>,
    stdout: BufReader<ChildStdout>,
    stderr: Option<std::thread::JoinHandle<String>>,
    reaped: bool,
}

/// Kills every child still running on drop (and removes the socket file).
struct Publishers {
    list: Vec<Publisher>,
    socket: Option<PathBuf>,
}

impl Drop for Publishers {
    fn drop(&mut self) {
        for p in &mut self.list {
            if !p.reaped {
                let _ = p.child.kill();
                let _ = p.child.wait();
            }
        }
        if let Some(s) = &self.socket {
            let _ = std::fs::remove_file(s);
        }
    }
}

impl Publisher {
    fn stderr_text(&mut self) -> String {
        self.stderr
            .take()
            .and_then(|h| h.join().ok())
            .map(|s| s.trim().to_owned())
            .unwrap_or_default()
    }

    fn fail(&mut self, what: &str) -> TransportError {
        let _ = self.child.kill();
        let status = self.child.wait().map(|s| s.to_string()).unwrap_or_default();
        self.reaped = true;
        let err = self.stderr_text();
        child_err(
            &self.serial,
            format!("{what} ({status}); its stderr: {err}"),
        )
    }

    fn read_line(&mut self) -> Option<String> {
        let mut s = String::new();
        match self.stdout.read_line(&mut s) {
            Ok(n) if n > 0 => Some(s.trim().to_owned()),
            _ => None,
        }
    }

    /// Waits for the final `sent N late M` line and the exit; returns (sent, late).
    fn finish(&mut self) -> Result<(u64, u64), TransportError> {
        let line = self.read_line();
        let status = self
            .child
            .wait()
            .map_err(|e| child_err(&self.serial, format!("wait: {e}")))?;
        self.reaped = true;
        let err = self.stderr_text();
        if !status.success() {
            return Err(child_err(
                &self.serial,
                format!("exited with {status}; its stderr: {err}"),
            ));
        }
        let parse = |l: &str| -> Option<(u64, u64)> {
            let w: Vec<&str> = l.split_whitespace().collect();
            match w.as_slice() {
                ["sent", s, "late", l] => Some((s.parse().ok()?, l.parse().ok()?)),
                _ => None,
            }
        };
        line.as_deref().and_then(parse).ok_or_else(|| {
            child_err(
                &self.serial,
                format!("no 'sent N late M' line (got {line:?}); its stderr: {err}"),
            )
        })
    }
}

fn spawn_publishers(
    transport: Transport,
    o: &TransportOptions,
    rig: &str,
    socket: Option<&PathBuf>,
    size: (u32, u32),
    frames: &[Vec<u16>],
) -> Result<Publishers, TransportError> {
    let exe = std::env::current_exe()
        .map_err(|e| child_err("all", format!("cannot find the dexrig binary: {e}")))?;
    let mut pubs = Publishers {
        list: Vec::new(),
        socket: socket.cloned(),
    };
    for (i, frame) in frames.iter().enumerate() {
        let serial = bench_serial(i);
        let mut cmd = Command::new(&exe);
        cmd.args(["bench", "transport-publisher", "--transport"])
            .arg(match transport {
                Transport::Shm => "shm",
                Transport::ShmFloor => "shm-floor",
                Transport::Uds => "uds",
            })
            .args(["--camera", &i.to_string(), "--rig", rig])
            .args([
                "--fps",
                &o.fps.to_string(),
                "--seconds",
                &o.seconds.to_string(),
            ])
            .args([
                "--width",
                &size.0.to_string(),
                "--height",
                &size.1.to_string(),
            ]);
        if o.stagger {
            let phase = (1e9 / o.fps) * i as f64 / frames.len() as f64;
            cmd.args(["--phase-ns", &(phase as u64).to_string()]);
        }
        if let Some(s) = socket {
            cmd.arg("--socket").arg(s);
        }
        let mut child = cmd
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| child_err(&serial, format!("spawn {}: {e}", exe.display())))?;
        let (Some(stdin), Some(stdout), Some(mut stderr)) =
            (child.stdin.take(), child.stdout.take(), child.stderr.take())
        else {
            let _ = child.kill();
            let _ = child.wait();
            return Err(child_err(&serial, "no stdio pipes"));
        };
        let stderr = std::thread::spawn(move || {
            let mut s = String::new();
            let _ = stderr.read_to_string(&mut s);
            s
        });
        pubs.list.push(Publisher {
            serial,
            child,
            stdin: Some(stdin),
            stdout: BufReader::new(stdout),
            stderr: Some(stderr),
            reaped: false,
        });
        let p = pubs
            .list
            .last_mut()
            .ok_or_else(|| child_err("all", "no publisher"))?;
        let bytes: Vec<u8> = frame.iter().flat_map(|v| v.to_le_bytes()).collect();
        let sent = p.stdin.as_mut().map(|s| s.write_all(&bytes));
        if !matches!(sent, Some(Ok(()))) {
            return Err(p.fail("could not take its frame on stdin"));
        }
    }
    Ok(pubs)
}

/// Waits for every child's `ready`, then sends all the same start time (now + 50 ms).
fn start_all(pubs: &mut Publishers) -> Result<u64, TransportError> {
    for p in &mut pubs.list {
        if p.read_line().as_deref() != Some("ready") {
            return Err(p.fail("did not report ready"));
        }
    }
    let start = monotonic_ns() + 50_000_000;
    for p in &mut pubs.list {
        let ok = p
            .stdin
            .take()
            .map(|mut s| s.write_all(&start.to_le_bytes()));
        if !matches!(ok, Some(Ok(()))) {
            return Err(p.fail("could not take the start time"));
        }
    }
    Ok(start)
}

/// Per-camera receive bookkeeping.
#[derive(Debug, Clone)]
struct Tally {
    serial: String,
    expected_checksum: u64,
    last_sequence: Option<u64>,
    received: u64,
    corrupt: u64,
    latencies_ms: Vec<f64>,
}

impl Tally {
    fn new(serial: String, frame: &[u16], w: usize, h: usize, capacity: usize) -> Self {
        Self {
            serial,
            expected_checksum: checksum_rows(w, h, |i| frame[i]),
            last_sequence: None,
            received: 0,
            corrupt: 0,
            latencies_ms: Vec::with_capacity(capacity),
        }
    }

    fn record(
        &mut self,
        h: &FrameHeader,
        checksum: u64,
        now_ns: u64,
    ) -> Result<(), TransportError> {
        if h.serial_str() != self.serial {
            return Err(TransportError::Protocol {
                camera: self.serial.clone(),
                message: format!("got a frame of camera {}", h.serial_str()),
            });
        }
        if self.last_sequence.is_some_and(|l| h.sequence <= l) {
            return Err(TransportError::Protocol {
                camera: self.serial.clone(),
                message: format!("sequence {} after {:?}", h.sequence, self.last_sequence),
            });
        }
        self.last_sequence = Some(h.sequence);
        self.received += 1;
        if checksum != self.expected_checksum {
            self.corrupt += 1;
        }
        self.latencies_ms
            .push(now_ns.saturating_sub(h.host_monotonic_ns) as f64 / 1e6);
        Ok(())
    }
}

fn summarise(
    pubs: &mut Publishers,
    tallies: Vec<Tally>,
) -> Result<(Counts, Vec<f64>), TransportError> {
    let mut c = Counts::default();
    let mut all = Vec::new();
    for (p, t) in pubs.list.iter_mut().zip(tallies) {
        let (sent, late) = p.finish()?;
        c.sent += sent;
        c.late += late;
        c.received += t.received;
        c.lost += sent.saturating_sub(t.received);
        c.corrupt += t.corrupt;
        all.extend(t.latencies_ms);
    }
    Ok((c, all))
}

/// The shared-memory run; with `floor`, its empty-payload twin ([`Transport::ShmFloor`]):
/// the publishers send header-only frames and the tallies expect no rows.
fn run_shm(
    o: &TransportOptions,
    rig: &str,
    size: (u32, u32),
    frames: &[Vec<u16>],
    floor: bool,
) -> Result<(Counts, Vec<f64>), TransportError> {
    let (w, h) = (size.0 as usize, size.1 as usize);
    // What the receiver will find in a frame (its checksum of an empty frame is 0).
    let expect_h = if floor { 0 } else { h };
    let transport = if floor {
        Transport::ShmFloor
    } else {
        Transport::Shm
    };
    let names = ServiceNames::new(rig);
    let node = dexrig_ipc_schema::create_node("bench: create node", SignalHandlingMode::Disabled)?;
    let _ = node.try_cleanup_dead_nodes();
    let capacity = (o.seconds * o.fps) as usize + 8;
    let mut subs = Vec::new();
    let mut listeners = Vec::new();
    let mut tallies = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        let serial = bench_serial(i);
        let name = names.depth(&serial);
        let svc = open_depth_service(&node, &name)?;
        let ev = open_depth_event(&node, &name)?;
        subs.push(
            svc.subscriber_builder()
                .buffer_size(LIMITS.subscriber_max_buffer_size)
                .create()
                .map_err(|e| iox(format!("camera {serial}: create subscriber on '{name}'"))(&e))?,
        );
        listeners.push(
            ev.listener_builder()
                .create()
                .map_err(|e| iox(format!("camera {serial}: create listener on '{name}'"))(&e))?,
        );
        tallies.push(Tally::new(serial, f, w, expect_h, capacity));
    }
    let mut pubs = spawn_publishers(transport, o, rig, None, size, frames)?;
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| iox("bench: create waitset".into())(&e))?;
    let mut guards = Vec::new();
    for (l, t) in listeners.iter().zip(&tallies) {
        guards.push(
            waitset
                .attach_notification(l)
                .map_err(|e| iox(format!("camera {}: attach listener", t.serial))(&e))?,
        );
    }
    let start = start_all(&mut pubs)?;
    let end = start + (o.seconds * 1e9) as u64 + (1e9 / o.fps) as u64;
    let deadline = end + 15_000_000_000;
    let mut failure: Option<TransportError> = None;
    let drain = |tallies: &mut [Tally]| -> Result<(), TransportError> {
        for ((l, s), t) in listeners.iter().zip(&subs).zip(tallies.iter_mut()) {
            let _ = l.try_wait(|_| {});
            loop {
                let sample = s
                    .receive()
                    .map_err(|e| iox(format!("camera {}: receive", t.serial))(&e))?;
                let Some(sample) = sample else { break };
                let hd = *sample.user_header();
                let px = sample.payload();
                check_frame(&hd, px.len())?;
                let sum = checksum_rows(hd.stride_px as usize, hd.height as usize, |i| px[i]);
                t.record(&hd, sum, monotonic_ns())?;
            }
        }
        Ok(())
    };
    loop {
        let r = waitset.wait_and_process_once_with_timeout(
            |_| {
                if let Err(e) = drain(&mut tallies) {
                    failure = Some(e);
                    return CallbackProgression::Stop;
                }
                CallbackProgression::Continue
            },
            Duration::from_millis(20),
        );
        if let Some(e) = failure.take() {
            return Err(e);
        }
        r.map_err(|e| iox("bench: wait".into())(&e))?;
        let now = monotonic_ns();
        if now > end {
            let mut running = Vec::new();
            for p in &mut pubs.list {
                if matches!(p.child.try_wait(), Ok(None)) {
                    running.push(p.serial.clone());
                }
            }
            if running.is_empty() {
                break;
            }
            if now > deadline {
                return Err(child_err(
                    &running.join(", "),
                    "still running 15 s after the end",
                ));
            }
        }
    }
    drain(&mut tallies)?;
    drop(guards);
    summarise(&mut pubs, tallies)
}

fn run_uds(
    o: &TransportOptions,
    rig: &str,
    size: (u32, u32),
    frames: &[Vec<u16>],
) -> Result<(Counts, Vec<f64>), TransportError> {
    let (w, h) = (size.0 as usize, size.1 as usize);
    let path = std::env::temp_dir().join(format!("{rig}.sock"));
    let sock_err = |camera: &str, message: String| TransportError::Socket {
        camera: camera.to_owned(),
        path: path.display().to_string(),
        message,
    };
    let _ = std::fs::remove_file(&path);
    let listener = UnixListener::bind(&path).map_err(|e| sock_err("all", format!("bind: {e}")))?;
    let mut pubs = spawn_publishers(Transport::Uds, o, rig, Some(&path), size, frames)?;
    listener
        .set_nonblocking(true)
        .map_err(|e| sock_err("all", format!("nonblocking: {e}")))?;
    let mut streams: Vec<Option<UnixStream>> = (0..frames.len()).map(|_| None).collect();
    let t0 = Instant::now();
    let mut connected = 0;
    while connected < frames.len() {
        match listener.accept() {
            Ok((mut s, _)) => {
                s.set_nonblocking(false)
                    .map_err(|e| sock_err("all", format!("blocking: {e}")))?;
                s.set_read_timeout(Some(Duration::from_secs(10)))
                    .map_err(|e| sock_err("all", format!("timeout: {e}")))?;
                let mut b = [0u8; 4];
                s.read_exact(&mut b)
                    .map_err(|e| sock_err("all", format!("hello: {e}")))?;
                let i = u32::from_le_bytes(b) as usize;
                match streams.get_mut(i) {
                    Some(slot @ None) => *slot = Some(s),
                    _ => return Err(sock_err("all", format!("unexpected camera index {i}"))),
                }
                connected += 1;
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                for p in &mut pubs.list {
                    if !matches!(p.child.try_wait(), Ok(None)) {
                        return Err(p.fail("exited before connecting"));
                    }
                }
                if t0.elapsed() > Duration::from_secs(30) {
                    return Err(sock_err(
                        "all",
                        format!(
                            "only {connected} of {} publishers connected in 30 s",
                            frames.len()
                        ),
                    ));
                }
                std::thread::sleep(Duration::from_millis(2));
            }
            Err(e) => return Err(sock_err("all", format!("accept: {e}"))),
        }
    }
    let capacity = (o.seconds * o.fps) as usize + 8;
    let mut tallies: Vec<Tally> = frames
        .iter()
        .enumerate()
        .map(|(i, f)| Tally::new(bench_serial(i), f, w, h, capacity))
        .collect();
    let frame_bytes = HEADER_BYTES + 2 * w * h;
    let _start = start_all(&mut pubs)?;
    let results: Vec<Result<(), TransportError>> = std::thread::scope(|scope| {
        let handles: Vec<_> = streams
            .iter_mut()
            .zip(tallies.iter_mut())
            .map(|(s, t)| {
                let path = &path;
                scope.spawn(move || -> Result<(), TransportError> {
                    let Some(s) = s.as_mut() else {
                        return Ok(());
                    };
                    let mut buf = vec![0u8; frame_bytes];
                    loop {
                        // EOF between frames: the publisher is done.
                        match s.read(&mut buf[..1]) {
                            Ok(0) => return Ok(()),
                            Ok(_) => {}
                            Err(e) => {
                                return Err(TransportError::Socket {
                                    camera: t.serial.clone(),
                                    path: path.display().to_string(),
                                    message: format!("read: {e}"),
                                })
                            }
                        }
                        s.read_exact(&mut buf[1..])
                            .map_err(|e| TransportError::Socket {
                                camera: t.serial.clone(),
                                path: path.display().to_string(),
                                message: format!("read frame: {e}"),
                            })?;
                        let mut hb = [0u8; HEADER_BYTES];
                        hb.copy_from_slice(&buf[..HEADER_BYTES]);
                        let hd = decode_header(&hb);
                        let px = &buf[HEADER_BYTES..];
                        check_frame(&hd, px.len() / 2)?;
                        let sum = checksum_rows(hd.stride_px as usize, hd.height as usize, |i| {
                            u16::from_le_bytes([px[2 * i], px[2 * i + 1]])
                        });
                        t.record(&hd, sum, monotonic_ns())?;
                    }
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(sock_err("all", "reader thread panicked".into())))
            })
            .collect()
    });
    for r in results {
        r?;
    }
    summarise(&mut pubs, tallies)
}

/// Runs the floor (shared memory, empty payload), shared memory, then the socket, each for
/// `seconds`, with the same frames and publisher processes spawned the same way.
///
/// # Errors
/// Bad options, or any setup, process or frame failure (naming the camera).
pub fn bench_transport(o: &TransportOptions) -> Result<TransportBench, TransportError> {
    if o.cameras == 0 || o.cameras > 64 {
        return Err(TransportError::Args(format!(
            "--cameras {} outside 1..=64",
            o.cameras
        )));
    }
    let fps_ok = o.fps > 0.0 && o.fps <= 1000.0;
    let seconds_ok = o.seconds > 0.0 && o.seconds <= 3600.0;
    if !(fps_ok && seconds_ok) {
        return Err(TransportError::Args(format!(
            "--fps {} or --seconds {} out of range (0, 1000] / (0, 3600]",
            o.fps, o.seconds
        )));
    }
    let (w, h, frames) = render_bench_frames(o.cameras, o.seed)?;
    let nanos = monotonic_ns() % 1_000_000_000;
    let rig = format!("dexrig-bench-transport-{}-{nanos}", std::process::id());
    let (floor, floor_ms) = run_shm(o, &format!("{rig}-floor"), (w, h), &frames, true)?;
    let (shm, shm_ms) = run_shm(o, &rig, (w, h), &frames, false)?;
    let (uds, uds_ms) = run_uds(o, &rig, (w, h), &frames)?;
    let floor_ms = Quantiles::of(&floor_ms);
    let shm_ms = Quantiles::of(&shm_ms);
    let uds_ms = Quantiles::of(&uds_ms);
    Ok(TransportBench {
        ratio_p50: uds_ms.p50 / shm_ms.p50,
        ratio_p99: uds_ms.p99 / shm_ms.p99,
        shm_over_floor_p50: shm_ms.p50 / floor_ms.p50,
        shm_ms,
        uds_ms,
        floor_ms,
        frames: shm.received + uds.received,
        lost: shm.lost + uds.lost,
        shm,
        uds,
        floor,
        cameras: o.cameras,
        fps: o.fps,
        seconds: o.seconds,
        stagger: o.stagger,
        width: w,
        height: h,
        frame_bytes: HEADER_BYTES + 2 * w as usize * h as usize,
        source: SOURCE.into(),
        receivers: "shm and floor: one thread, WaitSet on the cameras' event services, drains every subscriber on each wake-up; uds: one blocking reader thread per camera".into(),
    })
}

/// The arguments of `dexrig bench transport`.
#[derive(clap::Args, Debug)]
pub struct TransportArgs {
    /// Camera (publisher) processes, 1–64.
    #[arg(long, default_value_t = 8, value_parser = crate::flag::publishers)]
    pub cameras: usize,
    /// Frames per second per camera (Hz, 0.1–1000).
    #[arg(long, default_value_t = 30.0, value_parser = crate::flag::fps)]
    pub fps: f64,
    /// Publishing time per transport (s, above 0, at most 3600).
    #[arg(long, default_value_t = 20.0, value_parser = crate::flag::bench_seconds)]
    pub seconds: f64,
    /// Noise seed of the pre-rendered sim frames.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Spread the cameras' frame slots over the frame period (default: all cameras
    /// publish in the same slot, like hardware-synced cameras).
    #[arg(long)]
    pub stagger: bool,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `dexrig bench transport` ([`bench_transport`]) and prints its figures.
///
/// # Errors
/// As [`bench_transport`].
pub fn command(a: TransportArgs) -> anyhow::Result<std::process::ExitCode> {
    let r = bench_transport(&TransportOptions {
        cameras: a.cameras,
        fps: a.fps,
        seconds: a.seconds,
        seed: a.seed,
        stagger: a.stagger,
    })?;
    crate::cmd::report(&r, a.json, |r| print!("{r}"))?;
    Ok(std::process::ExitCode::SUCCESS)
}

/// The arguments of `dexrig bench transport-publisher` (internal: one publisher process of
/// `bench transport`).
#[derive(clap::Args, Debug)]
pub struct PublisherArgs {
    /// Transport.
    #[arg(long)]
    pub transport: Transport,
    /// Camera index (0–63).
    #[arg(long, value_parser = crate::flag::camera_index)]
    pub camera: usize,
    /// Rig prefix of the service names.
    #[arg(long)]
    pub rig: String,
    /// Socket path (uds).
    #[arg(long)]
    pub socket: Option<PathBuf>,
    /// Frames per second (Hz, 0.1–1000).
    #[arg(long, value_parser = crate::flag::fps)]
    pub fps: f64,
    /// Publishing time (s, above 0, at most 3600).
    #[arg(long, value_parser = crate::flag::bench_seconds)]
    pub seconds: f64,
    /// Frame width (px, 1–4096).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub width: u32,
    /// Frame height (px, 1–4096).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub height: u32,
    /// Offset of this camera's slots from the common start (ns).
    #[arg(long, default_value_t = 0)]
    pub phase_ns: u64,
}

/// Runs one publisher process of `dexrig bench transport` ([`run_publisher`]); prints the
/// frames it sent and how many of them late.
///
/// # Errors
/// As [`run_publisher`].
pub fn publisher_command(a: PublisherArgs) -> anyhow::Result<std::process::ExitCode> {
    let (sent, late) = run_publisher(&PublisherOptions {
        transport: a.transport,
        camera: a.camera,
        rig: a.rig,
        socket: a.socket,
        fps: a.fps,
        seconds: a.seconds,
        width: a.width,
        height: a.height,
        phase_ns: a.phase_ns,
    })?;
    println!("sent {sent} late {late}");
    Ok(std::process::ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_round_trips_through_bytes() {
        let mut h = FrameHeader::new("sim03", 3, 640, 480);
        h.sequence = 77;
        h.device_frame_counter = 80;
        h.device_timestamp_ns = 123_456_789;
        h.host_monotonic_ns = 987_654_321_000;
        h.realtime_offset_ns = -5;
        h.flags = flags::SIMULATED | flags::GAP_BEFORE;
        let mut b = [0u8; HEADER_BYTES];
        encode_header(&h, &mut b);
        assert_eq!(decode_header(&b), h);
        assert_eq!(&b[0..4], b"DXRG");
    }

    #[test]
    fn checksum_sees_the_touched_rows() {
        let (w, h) = (8, 8);
        let a = vec![1u16; w * h];
        let mut b = a.clone();
        b[h / 2 * w + 3] = 2;
        assert_ne!(checksum_rows(w, h, |i| a[i]), checksum_rows(w, h, |i| b[i]));
    }

    #[test]
    fn floor_frame_is_a_valid_empty_frame() {
        // The floor's header (height 0) passes the receiver's checks with a 0-length payload,
        // and its checksum touches nothing.
        let mut h = FrameHeader::new("sim00", 0, 640, 480);
        h.height = 0;
        assert!(check_frame(&h, 0).is_ok());
        let empty: [u16; 0] = [];
        assert_eq!(checksum_rows(640, 0, |i| empty[i]), 0);
    }
}
