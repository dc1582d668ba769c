//! Summary statistics of the lab's tables: percentiles, medians, a mean's confidence interval
//! and sums of χ² terms (NIS, NEES).

use serde::Serialize;

/// Median, 95th percentile, 99th percentile and maximum of a sample.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Stats {
    /// Median.
    pub median: f64,
    /// 95th percentile.
    pub p95: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Maximum.
    pub max: f64,
}

impl Stats {
    /// Nearest-rank statistics of `values` (`sorted[round((n − 1)·p)]`); `None` when empty.
    #[must_use]
    pub fn of(mut values: Vec<f64>) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        values.sort_by(f64::total_cmp);
        let q = |p: f64| values[((values.len() - 1) as f64 * p).round() as usize];
        Some(Self { median: q(0.5), p95: q(0.95), p99: q(0.99), max: values[values.len() - 1] })
    }
}

/// A sum of χ²-distributed terms over a log: a filter's NIS per frame, or an estimate's NEES
/// against the truth (`δᵀΣ⁻¹δ`, `δ = log(T_true·T̂⁻¹)`, 6 dof).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ChiSquare {
    /// The sum of the terms.
    pub sum: f64,
    /// Their degrees of freedom, summed.
    pub dof: usize,
    /// The number of terms (frames).
    pub frames: usize,
}

/// The standard normal's 97.5 % quantile.
const Z_975: f64 = 1.959_963_984_540_054;

impl ChiSquare {
    /// Adds one term with its degrees of freedom.
    pub fn add(&mut self, value: f64, dof: usize) {
        if value.is_finite() && dof > 0 {
            self.sum += value;
            self.dof += dof;
            self.frames += 1;
        }
    }

    /// The sum per degree of freedom (1 for a consistent filter or covariance).
    #[must_use]
    pub fn per_dof(&self) -> Option<f64> {
        (self.dof > 0).then(|| self.sum / self.dof as f64)
    }

    /// The central 95 % interval of `χ²(dof)/dof` (Wilson & Hilferty 1931:
    /// `χ²_p(k) ≈ k (1 − 2/(9k) + z_p √(2/(9k)))³`, within 0.5 % for k ≥ 10). It assumes
    /// independent terms: a filter's errors are correlated in time, so its NEES over one log is a
    /// guide, not a test (the Monte Carlo tests use independent runs).
    #[must_use]
    pub fn interval_95(&self) -> Option<(f64, f64)> {
        if self.dof == 0 {
            return None;
        }
        let k = self.dof as f64;
        let q = |z: f64| pbvs_core::chi_square_quantile(k, z) / k;
        Some((q(-Z_975), q(Z_975)))
    }

    /// `consistent` inside the interval; `over-confident` above it (errors larger than the
    /// covariance says); `under-confident` below.
    #[must_use]
    pub fn verdict(&self) -> Option<&'static str> {
        let (v, (lo, hi)) = (self.per_dof()?, self.interval_95()?);
        Some(if v > hi {
            "over-confident"
        } else if v < lo {
            "under-confident"
        } else {
            "consistent"
        })
    }
}

/// Mean and the half-width of its 95 % confidence interval (normal approximation).
#[must_use]
pub fn mean_ci95(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    if values.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mean = values.iter().sum::<f64>() / n;
    if values.len() < 2 {
        return (mean, f64::NAN);
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, 1.96 * (var / n).sqrt())
}

/// The median of the values that are not NaN (the mean of the middle two for an even count);
/// `None` when none is left.
#[must_use]
pub fn median(mut v: Vec<f64>) -> Option<f64> {
    v.retain(|x| !x.is_nan());
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ci_of_a_known_sample() {
        let (m, h) = mean_ci95(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(m, 2.5);
        assert!((h - 1.96 * (1.666_666_666_666_666_7f64 / 4.0).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn medians_and_percentiles() {
        assert_eq!(median(vec![3.0, f64::NAN, 1.0, 2.0, 4.0]), Some(2.5));
        assert_eq!(median(vec![f64::NAN]), None);
        let s = Stats::of((1..=100).map(f64::from).collect()).unwrap();
        assert_eq!((s.median, s.p95, s.p99, s.max), (51.0, 95.0, 99.0, 100.0));
    }
}
