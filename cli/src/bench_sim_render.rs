//! `dexrig bench sim-render`: the simulated D415's render, noise and quantisation time per
//! frame per camera (one thread), now and with the code it replaced.

use std::time::Instant;

use serde::Serialize;

use dexrig_capture::sim::{quantise_mm, SimScene};
use dexrig_fit::render::DepthImage;
use dexrig_sim::grasp::GRASP_FRAMES;
use dexrig_sim::noise::{D415Noise, Rng};

use crate::bench::Quantiles;

/// Why the bench did not run.
#[derive(Debug, thiserror::Error)]
pub enum SimRenderError {
    /// The sim scene did not build.
    #[error("sim scene: {0}")]
    Scene(dexrig_capture::sim::SceneError),
}

/// By hand instead of `#[from]`: the cause is in the message only, not also a `source()`, so
/// `{:#}` chains print it once.
impl From<dexrig_capture::sim::SceneError> for SimRenderError {
    fn from(e: dexrig_capture::sim::SceneError) -> Self {
        Self::Scene(e)
    }
}

/// Result of `dexrig bench sim-render`: per frame per camera, one thread.
#[derive(Debug, Serialize)]
pub struct SimRenderBench {
    /// Hand pose + skinning + z-buffer render (ms).
    pub render_ms: Quantiles,
    /// The noise code as it was before edge artefacts (Box–Muller normals, libm rounding),
    /// σ(z) + quantisation + minimum range (ms).
    pub noise_old_ms: Quantiles,
    /// σ(z) + quantisation + minimum range with the table normals, no edge artefacts (ms).
    pub noise_basic_ms: Quantiles,
    /// With stereo shadows, edge holes and flying pixels (the sim source's model) (ms).
    pub noise_edges_ms: Quantiles,
    /// Metres → u16 mm (ms).
    pub quantise_ms: Quantiles,
    /// Before: render + the old noise code + the old quantisation, per frame (ms).
    pub frame_before_ms: Quantiles,
    /// Now: render + noise with edge artefacts + quantise, per frame (ms).
    pub frame_ms: Quantiles,
    /// Cores busy for `cameras` cameras at `fps` at the p50 frame time (now).
    pub cores_needed: f64,
    /// Share of pixels the edge artefacts turned into holes (mean over frames).
    pub edge_hole_fraction: f64,
    /// Share of pixels that became flying pixels (changed by more than 2 cm, still valid).
    pub flying_fraction: f64,
    /// Cameras.
    pub cameras: usize,
    /// Frames per camera timed.
    pub frames: usize,
    /// Frame rate used for `cores_needed` (Hz).
    pub fps: f64,
    /// Frame size (px).
    pub width: u32,
    /// Frame size (px).
    pub height: u32,
}

/// The noise code before edge artefacts and table normals (kept here for the before/after
/// figure): Box–Muller normals and libm rounding.
fn old_noise(n: &D415Noise, img: &mut DepthImage, fx: f64, rng: &mut Rng) {
    for d in &mut img.data {
        if *d <= 0.0 {
            continue;
        }
        let z = f64::from(*d);
        if z < n.min_range_m {
            *d = 0.0;
            continue;
        }
        let mut noisy = z + n.sigma(z, fx) * rng.gaussian();
        if n.quantum_m > 0.0 {
            noisy = (noisy / n.quantum_m).round() * n.quantum_m;
        }
        *d = noisy.max(0.0) as f32;
    }
}

/// The quantisation before (libm round + clamp).
fn old_quantise_mm(img: &DepthImage, out: &mut [u16]) {
    for (o, d) in out.iter_mut().zip(&img.data) {
        *o = (f64::from(*d) * 1000.0).round().clamp(0.0, 65535.0) as u16;
    }
}

/// Times the sim source's per-frame work for `cameras` cameras over `frames` grasp slots spread
/// over the script, on one thread.
///
/// # Errors
/// Scene construction failures.
pub fn bench_sim_render(
    cameras: usize,
    frames: usize,
    fps: f64,
    seed: u64,
) -> Result<SimRenderBench, SimRenderError> {
    let scene = SimScene::new()?;
    let k = scene.camera(0).intrinsics;
    let basic = D415Noise::default();
    let edges = D415Noise::with_edge_artifacts();
    let mut img = DepthImage::empty(k.width, k.height);
    let mut mm = vec![0u16; img.data.len()];
    let (mut render, mut no, mut nb, mut ne, mut q, mut before, mut now) =
        (vec![], vec![], vec![], vec![], vec![], vec![], vec![]);
    let (mut holes, mut flying) = (0.0, 0.0);
    let cameras = cameras.max(1);
    let frames = frames.max(1);
    for f in 0..frames {
        let slot = (f * GRASP_FRAMES / frames) as u64;
        for i in 0..cameras {
            let fx = scene.camera(i).intrinsics.fx;
            let t = Instant::now();
            scene.render(i, slot, &mut img);
            let r = t.elapsed().as_secs_f64() * 1e3;
            let clean = img.clone();
            let mut a = img.clone();
            let mut rng = Rng::new(seed ^ (i as u64).wrapping_mul(0x9E37_79B9) ^ slot);
            let t = Instant::now();
            basic.apply(&mut a, fx, &mut rng);
            let b = t.elapsed().as_secs_f64() * 1e3;
            let mut old = clean.clone();
            let mut rng = Rng::new(seed ^ (i as u64).wrapping_mul(0x9E37_79B9) ^ slot);
            let t = Instant::now();
            old_noise(&basic, &mut old, fx, &mut rng);
            let o = t.elapsed().as_secs_f64() * 1e3;
            let t = Instant::now();
            old_quantise_mm(&old, &mut mm);
            let oq = t.elapsed().as_secs_f64() * 1e3;
            let mut rng = Rng::new(seed ^ (i as u64).wrapping_mul(0x9E37_79B9) ^ slot);
            let t = Instant::now();
            edges.apply(&mut img, fx, &mut rng);
            let e = t.elapsed().as_secs_f64() * 1e3;
            let t = Instant::now();
            quantise_mm(&img, &mut mm);
            let qq = t.elapsed().as_secs_f64() * 1e3;
            std::hint::black_box((&a, &mm));
            let n = clean.data.len() as f64;
            holes += clean
                .data
                .iter()
                .zip(&img.data)
                .filter(|(c, d)| **c >= basic.min_range_m as f32 && **d == 0.0)
                .count() as f64
                / n;
            flying += clean
                .data
                .iter()
                .zip(&img.data)
                .filter(|(c, d)| **c > 0.0 && **d > 0.0 && (**c - **d).abs() > 0.02)
                .count() as f64
                / n;
            render.push(r);
            nb.push(b);
            ne.push(e);
            q.push(qq);
            no.push(o);
            before.push(r + o + oq);
            now.push(r + e + qq);
        }
    }
    let count = (frames * cameras) as f64;
    let frame_ms = Quantiles::of(&now);
    Ok(SimRenderBench {
        render_ms: Quantiles::of(&render),
        noise_old_ms: Quantiles::of(&no),
        noise_basic_ms: Quantiles::of(&nb),
        noise_edges_ms: Quantiles::of(&ne),
        quantise_ms: Quantiles::of(&q),
        frame_before_ms: Quantiles::of(&before),
        cores_needed: cameras as f64 * fps * frame_ms.p50 / 1e3,
        frame_ms,
        edge_hole_fraction: holes / count,
        flying_fraction: flying / count,
        cameras,
        frames,
        fps,
        width: k.width,
        height: k.height,
    })
}

/// The arguments of `dexrig bench sim-render`.
#[derive(clap::Args, Debug)]
pub struct SimRenderArgs {
    /// Cameras of the sim rig (1–8).
    #[arg(long, default_value_t = 8, value_parser = crate::flag::sim_cameras)]
    pub cameras: usize,
    /// Grasp slots per camera, spread over the script, 1–10000.
    #[arg(long, default_value_t = 30, value_parser = crate::flag::bench_frames)]
    pub frames: usize,
    /// Frame rate for the cores-needed figure (Hz, 0.1–1000).
    #[arg(long, default_value_t = 30.0, value_parser = crate::flag::fps)]
    pub fps: f64,
    /// Noise seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `dexrig bench sim-render` ([`bench_sim_render`]) and prints its figures.
///
/// # Errors
/// As [`bench_sim_render`].
pub fn command(a: SimRenderArgs) -> anyhow::Result<std::process::ExitCode> {
    let r = bench_sim_render(a.cameras, a.frames, a.fps, a.seed)?;
    crate::cmd::report(&r, a.json, |r| {
        println!(
            "sim {}x{}, {} cameras × {} frames, one thread, per frame per camera (p50 / p99 ms):",
            r.width, r.height, r.cameras, r.frames
        );
        for (label, m) in [
            ("render (pose+skin+raster)", r.render_ms),
            ("noise before (Box–Muller)", r.noise_old_ms),
            ("noise σ(z), table normals", r.noise_basic_ms),
            ("noise with edge artefacts", r.noise_edges_ms),
            ("quantise to mm", r.quantise_ms),
            ("frame before (old noise)", r.frame_before_ms),
            ("frame now", r.frame_ms),
        ] {
            println!("  {label:26} {:7.2} / {:7.2}", m.p50, m.p99);
        }
        println!(
            "  {} cameras at {} fps need {:.2} cores; holes {:.2}% flying {:.3}% of pixels",
            r.cameras,
            r.fps,
            r.cores_needed,
            100.0 * r.edge_hole_fraction,
            100.0 * r.flying_fraction
        );
    })?;
    Ok(std::process::ExitCode::SUCCESS)
}
