//! A deterministic random source and a RealSense D415-like depth noise model.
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

use crate::render::DepthImage;

/// SplitMix64: a small, fast, seedable generator. Same seed → same sequence, on every machine.
#[derive(Debug, Clone)]
pub struct Rng {
    state: u64,
    spare: Option<f64>,
}

impl Rng {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Self {
        Self {
            state: seed ^ 0x9E37_79B9_7F4A_7C15,
            spare: None,
        }
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Standard normal (Box–Muller; each pair of uniforms gives two normals).
    pub fn gaussian(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }

    /// A random unit vector.
    pub fn unit_vector(&mut self) -> nalgebra::Vector3<f64> {
        loop {
            let v = nalgebra::Vector3::new(
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
            );
            let n = v.norm();
            if n > 1e-3 && n <= 1.0 {
                return v / n;
            }
        }
    }
}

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
    pub fn apply(&self, img: &mut DepthImage, fx: f64, rng: &mut Rng) {
        if let Some(e) = &self.edges {
            e.apply(img, fx * self.baseline_m, rng);
        }
        for d in &mut img.data {
            if *d <= 0.0 {
                continue;
            }
            let z = f64::from(*d);
            if z < self.min_range_m {
                *d = 0.0;
                continue;
            }
            let mut noisy = z + self.sigma(z, fx) * rng.gaussian();
            if self.quantum_m > 0.0 {
                noisy = (noisy / self.quantum_m).round() * self.quantum_m;
            }
            *d = noisy.max(0.0) as f32;
        }
    }
}

impl EdgeArtifacts {
    /// Applies shadows, holes and flying pixels to `img` in place. `fb` is focal length ×
    /// baseline (px·m): disparity (px) = `fb / z`. Random draws happen only at discontinuity
    /// pixels, in raster order, so the result depends only on the image and the generator.
    pub fn apply(&self, img: &mut DepthImage, fb: f64, rng: &mut Rng) {
        let w = img.width as usize;
        let h = img.height as usize;
        if w == 0 || h == 0 || img.data.len() != w * h {
            return;
        }
        let jump = self.jump_m as f32;
        let src = img.data.clone();
        let out = &mut img.data;
        for y in 0..h {
            let row = y * w;
            for x in 0..w {
                let i = row + x;
                let z = src[i];
                if z <= 0.0 {
                    continue;
                }
                // The nearest and the farthest valid 4-neighbour beyond the jump.
                let mut near = f32::INFINITY;
                let mut far = 0.0f32;
                let mut check = |j: usize| {
                    let n = src[j];
                    if n > 0.0 {
                        if n < z - jump {
                            near = near.min(n);
                        } else if n > z + jump {
                            far = far.max(n);
                        }
                    }
                };
                if x > 0 {
                    check(i - 1);
                }
                if x + 1 < w {
                    check(i + 1);
                }
                if y > 0 {
                    check(i - w);
                }
                if y + 1 < h {
                    check(i + w);
                }
                if near.is_finite() && rng.uniform() < self.hole_prob {
                    // Background next to a nearer surface.
                    out[i] = 0.0;
                } else if far > 0.0 && rng.uniform() < self.flying_prob {
                    // Foreground silhouette pixel: somewhere between the two surfaces.
                    let t = rng.range(0.05, 0.95) as f32;
                    out[i] = z + t * (far - z);
                }
                // Stereo shadow: background left of a foreground edge starting at x.
                if self.max_shadow_px > 0 && x > 0 {
                    let bg = src[i - 1];
                    if bg > z + jump {
                        let band = fb * (1.0 / f64::from(z) - 1.0 / f64::from(bg));
                        let band = (band.round().max(0.0) as usize)
                            .min(self.max_shadow_px as usize)
                            .min(x);
                        for k in 1..=band {
                            if src[i - k] > z + jump {
                                out[i - k] = 0.0;
                            }
                        }
                    }
                }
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
}
