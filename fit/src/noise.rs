//! A deterministic random source and a RealSense D415-like depth noise model.
//!
//! Noise: `σ(z) = z²·s / (f·B)` with subpixel accuracy `s ≈ 0.08 px` and baseline
//! `B ≈ 55 mm` (about 0.6 mm at 0.5 m and 2.4 mm at 1 m for f ≈ 613 px), then quantisation to
//! 1 mm, and no return closer than the minimum range (~0.3 m).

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
}

impl Default for D415Noise {
    fn default() -> Self {
        Self {
            subpixel_px: 0.08,
            baseline_m: 0.055,
            quantum_m: 0.001,
            min_range_m: 0.3,
        }
    }
}

impl D415Noise {
    /// Standard deviation (m) at depth `z` (m) for focal length `fx` (px).
    pub fn sigma(&self, z: f64, fx: f64) -> f64 {
        z * z * self.subpixel_px / (fx * self.baseline_m)
    }

    /// Adds noise to every return of `img` in place.
    pub fn apply(&self, img: &mut DepthImage, fx: f64, rng: &mut Rng) {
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
}
