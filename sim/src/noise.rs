//! A RealSense D415-like depth noise model (its random source: [`dexrig_fit::rng::Rng`]).
//!
//! Noise: `σ(z) = z²·s / (f·B)` with subpixel accuracy `s ≈ 0.08 px` and baseline
//! `B ≈ 55 mm` (about 0.6 mm at 0.5 m and 2.4 mm at 1 m for f ≈ 613 px), then quantisation to
//! 1 mm, and no return closer than the minimum range (~0.3 m).
//!
//! Optionally ([`D415Noise::edges`], on in [`D415Noise::with_edge_artifacts`]) the artefacts of
//! stereo matching at depth discontinuities, decided on the noise-free image so they depend only
//! on the scene and the seed:
//! - **stereo shadow:** background just left of a foreground edge (in image u) is seen by the
//!   left (reference) imager but hidden from the right one, so it has no return. The band is
//!   the disparity difference wide, `f·B·(1/z_fg − 1/z_bg)` px, capped at
//!   [`EdgeArtifacts::max_shadow_px`];
//! - **edge holes:** each background pixel next to a discontinuity (any of its 4 neighbours
//!   nearer by more than [`EdgeArtifacts::jump_m`]) is lost with [`EdgeArtifacts::hole_prob`];
//! - **flying pixels:** each foreground pixel on a silhouette (a 4-neighbour farther by more
//!   than the jump) takes, with [`EdgeArtifacts::flying_prob`], a depth drawn uniformly between
//!   its own and the background's (the matching window straddles the edge).
//!
//! Then σ(z) noise, quantisation and the minimum range apply to every remaining return.

use dexrig_fit::render::DepthImage;
pub use dexrig_fit::rng::Rng;

/// D415-like depth noise parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct D415Noise {
    /// Subpixel disparity accuracy (px).
    pub subpixel_px: f64,
    /// Stereo baseline (m).
    pub baseline_m: f64,
    /// Depth quantum (m); 0 disables quantisation.
    pub quantum_m: f64,
    /// No return closer than this (m).
    pub min_range_m: f64,
    /// Stereo artefacts at depth discontinuities; `None` (the default) leaves edges exact.
    pub edges: Option<EdgeArtifacts>,
}

impl Default for D415Noise {
    /// σ(z), 1 mm quantisation and the minimum range; no edge artefacts (what the fitting
    /// tests and benchmarks were tuned on).
    fn default() -> Self {
        Self {
            subpixel_px: 0.08,
            baseline_m: 0.055,
            quantum_m: 0.001,
            min_range_m: 0.3,
            edges: None,
        }
    }
}

/// Stereo matching artefacts at depth discontinuities (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EdgeArtifacts {
    /// A depth step between 4-neighbours larger than this is a discontinuity (m).
    pub jump_m: f64,
    /// Probability that a background pixel next to a discontinuity has no return.
    pub hole_prob: f64,
    /// Probability that a foreground silhouette pixel gets a depth between foreground and
    /// background.
    pub flying_prob: f64,
    /// Widest stereo shadow band (px); 0 disables shadows.
    pub max_shadow_px: u32,
}

impl Default for EdgeArtifacts {
    fn default() -> Self {
        Self {
            jump_m: 0.02,
            hole_prob: 0.5,
            flying_prob: 0.3,
            max_shadow_px: 16,
        }
    }
}

impl D415Noise {
    /// The default model plus [`EdgeArtifacts::default`]: what the simulated D415 uses.
    pub fn with_edge_artifacts() -> Self {
        Self {
            edges: Some(EdgeArtifacts::default()),
            ..Self::default()
        }
    }

    /// Standard deviation (m) at depth `z` (m) for focal length `fx` (px).
    pub fn sigma(&self, z: f64, fx: f64) -> f64 {
        z * z * self.subpixel_px / (fx * self.baseline_m)
    }

    /// Adds noise to every return of `img` in place (`fx`: focal length, px). With
    /// [`D415Noise::edges`] set, edge artefacts are applied first (on the noise-free depth).
    ///
    /// The standard normals come from [`fast_normal`]: four per 64 random bits (an
    /// inverse-CDF table), about 10× cheaper than Box–Muller, so eight simulated 640×480
    /// cameras stay live on two cores.
    pub fn apply(&self, img: &mut DepthImage, fx: f64, rng: &mut Rng) {
        if let Some(e) = &self.edges {
            e.apply(img, fx * self.baseline_m, rng);
        }
        let table = normal_table();
        // σ(z) = z² · k.
        let k = self.subpixel_px / (fx * self.baseline_m);
        let (q, inv_q) = if self.quantum_m > 0.0 {
            (self.quantum_m, 1.0 / self.quantum_m)
        } else {
            (0.0, 0.0)
        };
        let (mut bits, mut left) = (0u64, 0u32);
        for d in &mut img.data {
            if *d <= 0.0 {
                continue;
            }
            let z = f64::from(*d);
            if z < self.min_range_m {
                *d = 0.0;
                continue;
            }
            if left == 0 {
                bits = rng.next_u64();
                left = 4;
            }
            let n = f64::from(table[usize::from(bits as u16)]);
            bits >>= 16;
            left -= 1;
            let mut noisy = z + z * z * k * n;
            if q > 0.0 {
                // Round to the nearest quantum (noisy ≥ 0 here; negatives clamp to 0 below).
                noisy = ((noisy * inv_q + 0.5) as i64) as f64 * q;
            }
            *d = noisy.max(0.0) as f32;
        }
    }
}

/// Entries of the inverse-CDF table of [`fast_normal`].
const NORMAL_TABLE_LEN: usize = 1 << 16;

/// Φ⁻¹((k + ½) / 65536) for k = 0 … 65535 (Acklam's rational approximation, relative error
/// below 1.2e-9), built once.
fn normal_table() -> &'static [f32; NORMAL_TABLE_LEN] {
    static TABLE: std::sync::OnceLock<[f32; NORMAL_TABLE_LEN]> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let mut t = [0f32; NORMAL_TABLE_LEN];
        for (k, v) in t.iter_mut().enumerate() {
            *v = inverse_normal_cdf((k as f64 + 0.5) / NORMAL_TABLE_LEN as f64) as f32;
        }
        t
    })
}

/// Φ⁻¹(p) for p ∈ (0, 1) (Acklam's algorithm).
fn inverse_normal_cdf(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    const P_LOW: f64 = 0.02425;
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < P_LOW {
        tail((-2.0 * p.ln()).sqrt())
    } else if p <= 1.0 - P_LOW {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    }
}

/// A standard normal from 16 random bits: the inverse CDF at one of 65,536 equally likely
/// quantiles (so |x| ≤ 4.3; σ of the table 0.9998).
pub fn fast_normal(bits: u16) -> f64 {
    f64::from(normal_table()[usize::from(bits)])
}

impl EdgeArtifacts {
    /// Applies shadows, holes and flying pixels to `img` in place. `fb` is focal length ×
    /// baseline (px·m): disparity (px) = `fb / z`. Decisions are made on the image as given;
    /// random draws happen only at discontinuity pixels, in raster order, so the result depends
    /// only on the image and the generator.
    pub fn apply(&self, img: &mut DepthImage, fb: f64, rng: &mut Rng) {
        let w = img.width as usize;
        let h = img.height as usize;
        if w == 0 || h == 0 || img.data.len() != w * h {
            return;
        }
        let jump = self.jump_m as f32;
        let src = &img.data;
        // (pixel, new depth), applied after the scan so every decision sees the input.
        let mut changes: Vec<(usize, f32)> = Vec::new();
        // Steps beyond the jump: between x and x + 1 in this row, and between rows y − 1 / y
        // and y / y + 1 (branch-free passes; only flagged pixels are looked at closely).
        let mut step_right = vec![false; w];
        let mut step_up = vec![false; w];
        let mut step_down = vec![false; w];
        for y in 0..h {
            let row = &src[y * w..(y + 1) * w];
            let up = (y > 0).then(|| &src[(y - 1) * w..y * w]);
            let down = (y + 1 < h).then(|| &src[(y + 1) * w..(y + 2) * w]);
            std::mem::swap(&mut step_up, &mut step_down);
            if y == 0 {
                step_up.iter_mut().for_each(|s| *s = false);
            }
            match down {
                Some(d) => {
                    for ((s, a), b) in step_down.iter_mut().zip(row).zip(d) {
                        *s = (a - b).abs() > jump;
                    }
                }
                None => step_down.iter_mut().for_each(|s| *s = false),
            }
            for (s, p) in step_right.iter_mut().zip(row.windows(2)) {
                *s = (p[0] - p[1]).abs() > jump;
            }
            step_right[w - 1] = false;
            for x in 0..w {
                if !(step_right[x] || step_up[x] || step_down[x] || (x > 0 && step_right[x - 1])) {
                    continue;
                }
                let z = row[x];
                if z <= 0.0 {
                    continue;
                }
                let (lo, hi) = (z - jump, z + jump);
                let left = if x > 0 { row[x - 1] } else { z };
                let right = if x + 1 < w { row[x + 1] } else { z };
                let above = up.map_or(z, |r| r[x]);
                let below = down.map_or(z, |r| r[x]);
                let ns = [left, right, above, below];
                // Common case: every neighbour within the jump (or no return).
                if ns.iter().all(|&n| n <= 0.0 || (n >= lo && n <= hi)) {
                    continue;
                }
                let near = ns.iter().any(|&n| n > 0.0 && n < lo);
                let far = ns
                    .iter()
                    .fold(0.0f32, |m, &n| if n > hi { m.max(n) } else { m });
                let i = y * w + x;
                if near && rng.uniform() < self.hole_prob {
                    // Background next to a nearer surface.
                    changes.push((i, 0.0));
                } else if far > 0.0 && rng.uniform() < self.flying_prob {
                    // Foreground silhouette pixel: somewhere between the two surfaces.
                    let t = rng.range(0.05, 0.95) as f32;
                    changes.push((i, z + t * (far - z)));
                }
                // Stereo shadow: background left of a foreground edge starting at x.
                if self.max_shadow_px > 0 && left > hi {
                    let band = fb * (1.0 / f64::from(z) - 1.0 / f64::from(left));
                    let band = (band.round().max(0.0) as usize)
                        .min(self.max_shadow_px as usize)
                        .min(x);
                    for k in 1..=band {
                        if row[x - k] > hi {
                            changes.push((i - k, 0.0));
                        }
                    }
                }
            }
        }
        for (i, v) in changes {
            if let Some(d) = img.data.get_mut(i) {
                *d = v;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigma_matches_the_datasheet_shape() {
        let n = D415Noise::default();
        assert!((n.sigma(0.5, 613.0) - 0.00059).abs() < 0.00002);
        assert!((n.sigma(1.0, 613.0) - 0.00237).abs() < 0.00002);
    }

    #[test]
    fn same_seed_same_noise() {
        let mut a = DepthImage {
            width: 4,
            height: 1,
            data: vec![0.7; 4],
        };
        let mut b = a.clone();
        D415Noise::default().apply(&mut a, 613.0, &mut Rng::new(3));
        D415Noise::default().apply(&mut b, 613.0, &mut Rng::new(3));
        assert_eq!(a, b);
        // quantised to whole millimetres
        for d in &a.data {
            let mm = f64::from(*d) * 1000.0;
            assert!((mm - mm.round()).abs() < 1e-3);
        }
    }

    /// `w × h`, depth `left` (m) in columns `< edge` and `right` from `edge` on.
    fn step(w: u32, h: u32, edge: u32, left: f32, right: f32) -> DepthImage {
        let mut img = DepthImage::empty(w, h);
        for y in 0..h {
            for x in 0..w {
                img.data[(y * w + x) as usize] = if x < edge { left } else { right };
            }
        }
        img
    }

    /// Only the edge artefacts (no σ noise, no quantisation).
    fn edges_only() -> D415Noise {
        D415Noise {
            subpixel_px: 0.0,
            quantum_m: 0.0,
            ..D415Noise::with_edge_artifacts()
        }
    }

    #[test]
    fn noise_off_leaves_depth_unchanged() {
        let img = step(64, 16, 32, 0.8, 0.7);
        let mut a = img.clone();
        D415Noise {
            subpixel_px: 0.0,
            quantum_m: 0.0,
            ..D415Noise::default()
        }
        .apply(&mut a, 613.0, &mut Rng::new(1));
        assert_eq!(a, img);
        // Edge artefacts on a flat image (no discontinuity) change nothing either.
        let flat = step(64, 16, 32, 0.8, 0.8);
        let mut b = flat.clone();
        edges_only().apply(&mut b, 613.0, &mut Rng::new(1));
        assert_eq!(b, flat);
    }

    #[test]
    fn shadow_holes_and_flying_pixels_only_at_the_edge() {
        // Background (0.8 m) left of a foreground step (0.7 m) at column 32: the stereo shadow
        // is 613 · 0.055 · (1/0.7 − 1/0.8) ≈ 6 px wide, left of the edge.
        let (w, h, edge) = (64u32, 40u32, 32u32);
        let img = step(w, h, edge, 0.8, 0.7);
        let mut a = img.clone();
        edges_only().apply(&mut a, 613.0, &mut Rng::new(7));
        let (mut holes, mut flying) = (0, 0);
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) as usize;
                let (before, after) = (img.data[i], a.data[i]);
                if x + 6 < edge || x > edge {
                    assert_eq!(after, before, "flat region changed at ({x},{y})");
                } else if x < edge {
                    assert_eq!(after, 0.0, "shadow band not empty at ({x},{y})");
                    holes += 1;
                } else if after != before {
                    // The foreground silhouette column: flying, strictly between the surfaces.
                    assert!(after > 0.7 && after < 0.8, "({x},{y}): {after}");
                    flying += 1;
                }
            }
        }
        assert_eq!(holes, 6 * h as usize);
        // flying_prob 0.3 over 40 silhouette pixels.
        assert!(flying > 3 && flying < 30, "{flying} flying pixels");
    }

    #[test]
    fn holes_without_shadow_on_the_other_side() {
        // Foreground on the left: no shadow (it falls on the foreground's left, outside the
        // image); random holes in the background column next to the edge, flying pixels in
        // the foreground column, nothing elsewhere.
        let (w, h, edge) = (64u32, 60u32, 32u32);
        let img = step(w, h, edge, 0.6, 0.9);
        let mut a = img.clone();
        edges_only().apply(&mut a, 613.0, &mut Rng::new(3));
        let (mut holes, mut flying) = (0, 0);
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) as usize;
                let after = a.data[i];
                if x + 1 == edge {
                    if after != 0.6 {
                        assert!(after > 0.6 && after < 0.9, "({x},{y}): {after}");
                        flying += 1;
                    }
                } else if x == edge {
                    if after == 0.0 {
                        holes += 1;
                    } else {
                        assert_eq!(after, 0.9);
                    }
                } else {
                    assert_eq!(after, img.data[i], "flat region changed at ({x},{y})");
                }
            }
        }
        assert!(holes > 15 && holes < 45, "{holes} holes (p = 0.5 of 60)");
        assert!(flying > 5 && flying < 35, "{flying} flying (p = 0.3 of 60)");
    }

    #[test]
    fn edge_artifacts_are_deterministic_per_seed() {
        let img = step(64, 40, 20, 0.6, 0.95);
        let full = D415Noise::with_edge_artifacts();
        let run = |seed| {
            let mut a = img.clone();
            full.apply(&mut a, 613.0, &mut Rng::new(seed));
            a
        };
        assert_eq!(run(11), run(11));
        assert_ne!(run(11), run(12));
    }

    #[test]
    fn fast_normal_is_a_standard_normal() {
        let n = 1usize << 16;
        let xs: Vec<f64> = (0..n).map(|k| fast_normal(k as u16)).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 1e-6, "{mean}");
        assert!((var.sqrt() - 1.0).abs() < 1e-3, "{}", var.sqrt());
        // Quantiles: Φ⁻¹(0.975) = 1.959964.
        assert!((inverse_normal_cdf(0.975) - 1.959_964).abs() < 1e-5);
        assert!((inverse_normal_cdf(0.001) + 3.090_232).abs() < 1e-5);
        // Monotone.
        assert!(xs.windows(2).all(|w| w[0] < w[1]));
    }

    #[test]
    fn noise_has_the_model_sigma() {
        // Flat 0.9 m, no quantisation: the sample σ matches σ(z) within 3 %.
        let noise = D415Noise {
            quantum_m: 0.0,
            ..D415Noise::default()
        };
        let mut img = DepthImage {
            width: 200,
            height: 100,
            data: vec![0.9; 20_000],
        };
        noise.apply(&mut img, 613.0, &mut Rng::new(5));
        let n = img.data.len() as f64;
        let mean = img.data.iter().map(|d| f64::from(*d)).sum::<f64>() / n;
        let sd = (img
            .data
            .iter()
            .map(|d| (f64::from(*d) - mean).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        let want = noise.sigma(0.9, 613.0);
        assert!((mean - 0.9).abs() < 3.0 * want / n.sqrt() + 1e-6, "{mean}");
        assert!((sd / want - 1.0).abs() < 0.03, "{sd} vs {want}");
    }
}
