//! The one percentile definition every dexrig report uses (the daemon's summary, the
//! benchmarks' JSON, BENCHMARKS.md): **nearest rank** — the `p`-th percentile of `n` values is
//! the smallest value with at least `⌈p·n/100⌉` values at or below it. The median is its 50th
//! percentile (for an even `n`, the lower of the two middle values). An empty sample has no
//! percentiles: [`percentile`] gives NaN, and [`Quantiles`] all zeros with `n = 0` (JSON has
//! no NaN).

/// Size, mean, p50/p90/p99 (nearest rank) and maximum of a sample (ms, points, …).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Quantiles {
    /// Values in the sample (0: every other field is 0).
    #[serde(default)]
    pub n: usize,
    /// Mean.
    #[serde(default)]
    pub mean: f64,
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Maximum.
    pub max: f64,
}

impl Quantiles {
    /// The sample's quantiles (NaNs are left out).
    pub fn of(xs: &[f64]) -> Self {
        let mut v: Vec<f64> = xs.iter().copied().filter(|x| !x.is_nan()).collect();
        if v.is_empty() {
            return Self::default();
        }
        v.sort_by(f64::total_cmp);
        Self {
            n: v.len(),
            mean: v.iter().sum::<f64>() / v.len() as f64,
            p50: nearest_rank(&v, 50.0),
            p90: nearest_rank(&v, 90.0),
            p99: nearest_rank(&v, 99.0),
            max: v[v.len() - 1],
        }
    }
}

/// The `p`-th percentile (`p` in 0–100, nearest rank) of `xs`; NaN for an empty sample (NaNs
/// are left out).
pub fn percentile(xs: &[f64], p: f64) -> f64 {
    let mut v: Vec<f64> = xs.iter().copied().filter(|x| !x.is_nan()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    nearest_rank(&v, p)
}

/// The median: [`percentile`] 50.
pub fn median(xs: &[f64]) -> f64 {
    percentile(xs, 50.0)
}

/// `sorted` is sorted and not empty.
fn nearest_rank(sorted: &[f64], p: f64) -> f64 {
    let n = sorted.len();
    let rank = ((p.clamp(0.0, 100.0) / 100.0) * n as f64).ceil() as usize;
    sorted[rank.clamp(1, n) - 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_nearest_rank() {
        let xs: Vec<f64> = (1..=100).map(f64::from).rev().collect();
        let q = Quantiles::of(&xs);
        assert_eq!((q.p50, q.p90, q.p99, q.max), (50.0, 90.0, 99.0, 100.0));
        assert_eq!((q.n, q.mean), (100, 50.5));
        // Even n: the lower middle value, not the mean of the two.
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 2.0);
        assert_eq!(median(&[5.0, 1.0, 3.0]), 3.0);
        // Ten values: p99 is the largest, p90 the ninth.
        let ten: Vec<f64> = (1..=10).map(f64::from).collect();
        assert_eq!(
            (percentile(&ten, 99.0), percentile(&ten, 90.0)),
            (10.0, 9.0)
        );
        assert_eq!(percentile(&ten, 0.0), 1.0);
    }

    #[test]
    fn an_empty_sample_has_no_percentiles() {
        assert!(percentile(&[], 50.0).is_nan());
        assert!(median(&[f64::NAN]).is_nan());
        assert_eq!(Quantiles::of(&[]), Quantiles::default());
        assert_eq!(Quantiles::of(&[]).n, 0);
    }
}
