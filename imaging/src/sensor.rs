//! The sensor: electrons to grey levels, with shot noise, read noise, full-well saturation and
//! quantisation.
//!
//! ```text
//! n   ~ Poisson(λ)                 λ: expected electrons (signal + background) in the exposure
//! n'  = min(n, full_well)          saturation
//! e   = n' + ε,  ε ~ N(0, σ_read²) read noise (e⁻)
//! DN  = clamp(round(dark + g·e), 0, 2^bits − 1)
//! ```
//!
//! Most of a frame is background, whose grey level has one distribution; it is sampled exactly
//! from that distribution's probability table with Walker's alias method (one random number and
//! a table look-up per pixel), and pixels with signal are sampled from the pipeline above.

use rand::{Rng, RngExt};
use rand_distr::{Distribution, Poisson, StandardNormal};

use crate::psf::normal_cdf;

/// The image sensor's settings: its quantum efficiency, noise, full well, gain, dark level and
/// bit depth (the `[image.render.sensor]` table of a scenario).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct PixelSensor {
    /// Electrons per photon (0–1). Default 0.5.
    pub quantum_efficiency: f64,
    /// Read noise (e⁻ RMS). Default 10.
    pub read_noise_e: f64,
    /// Full-well capacity (e⁻): a pixel collects no more. Default 10,000.
    pub full_well_e: f64,
    /// Grey levels per electron; `None`: the full well maps to the largest grey level above the
    /// dark level. Default `None`.
    pub gain_dn_per_e: Option<f64>,
    /// The grey level of no light (DN). Default 4.
    pub dark_level_dn: f64,
    /// Bits per pixel: 8 or 12. Default 8.
    pub bit_depth: u8,
    /// Background electrons per pixel per exposure (ambient light and dark current). Default 20.
    pub background_e: f64,
}

impl Default for PixelSensor {
    fn default() -> Self {
        Self {
            quantum_efficiency: 0.5,
            read_noise_e: 10.0,
            full_well_e: 10_000.0,
            gain_dn_per_e: None,
            dark_level_dn: 4.0,
            bit_depth: 8,
            background_e: 20.0,
        }
    }
}

impl PixelSensor {
    /// The gain in use (DN/e⁻).
    #[must_use]
    pub fn gain(&self) -> f64 {
        self.gain_dn_per_e.unwrap_or_else(|| {
            (f64::from(crate::image::max_value(self.bit_depth)) - self.dark_level_dn) / self.full_well_e
        })
    }

    /// The largest grey level.
    #[must_use]
    pub fn max_dn(&self) -> u16 {
        crate::image::max_value(self.bit_depth)
    }

    pub(crate) fn check(&self) -> Result<(), crate::RenderError> {
        let setting = |field, value: f64, expected| crate::RenderError::Setting { field, value, expected };
        let q = self.quantum_efficiency;
        if !(q > 0.0 && q <= 1.0) {
            return Err(setting("sensor.quantum_efficiency", q, "in (0, 1]"));
        }
        if !(self.read_noise_e >= 0.0 && self.read_noise_e <= 1e4) {
            return Err(setting("sensor.read_noise_e", self.read_noise_e, "0 to 1e4 e-"));
        }
        if !(self.full_well_e >= 1.0 && self.full_well_e <= 1e8) {
            return Err(setting("sensor.full_well_e", self.full_well_e, "1 to 1e8 e-"));
        }
        if let Some(g) = self.gain_dn_per_e
            && !(g > 0.0 && g <= 1e3)
        {
            return Err(setting("sensor.gain_dn_per_e", g, "positive, at most 1e3"));
        }
        if !(self.bit_depth == 8 || self.bit_depth == 12) {
            return Err(setting("sensor.bit_depth", f64::from(self.bit_depth), "8 or 12"));
        }
        let max = f64::from(self.max_dn());
        if !(self.dark_level_dn >= 0.0 && self.dark_level_dn < max) {
            return Err(setting(
                "sensor.dark_level_dn",
                self.dark_level_dn,
                "0 to below the largest grey level",
            ));
        }
        if !(self.background_e >= 0.0 && self.background_e <= self.full_well_e) {
            return Err(setting("sensor.background_e", self.background_e, "0 to the full well"));
        }
        Ok(())
    }

    /// One pixel's grey level for `lambda` expected electrons.
    pub(crate) fn sample<R: Rng + ?Sized>(&self, lambda: f64, rng: &mut R) -> u16 {
        let n = if lambda <= 0.0 {
            0.0
        } else {
            // Poisson::new only fails for a non-positive or non-finite mean.
            Poisson::new(lambda).map_or(lambda, |p| p.sample(rng))
        };
        let e = n.min(self.full_well_e) + self.read_noise_e * standard_normal(rng);
        self.grey_level(e)
    }

    /// The grey level of `e` electrons (no noise).
    pub(crate) fn grey_level(&self, e: f64) -> u16 {
        let dn = (self.dark_level_dn + self.gain() * e).round();
        dn.clamp(0.0, f64::from(self.max_dn())) as u16
    }

    /// The probability of each grey level for a pixel of `lambda` expected electrons.
    #[must_use]
    pub fn grey_level_distribution(&self, lambda: f64) -> Vec<f64> {
        let max = usize::from(self.max_dn());
        let mut p = vec![0.0; max + 1];
        let g = self.gain();
        let s = (g * self.read_noise_e).max(1e-12);
        let n_max = (lambda + 12.0 * lambda.sqrt() + 20.0).ceil() as u64;
        // Poisson probabilities by recurrence from the mode outwards would be more stable; for
        // the backgrounds used (λ ≤ full well) the log form is exact to round-off.
        let ln_fact = |n: u64| libm::lgamma(n as f64 + 1.0);
        for n in 0..=n_max {
            let pn = if lambda > 0.0 {
                (n as f64 * lambda.ln() - lambda - ln_fact(n)).exp()
            } else if n == 0 {
                1.0
            } else {
                0.0
            };
            if pn < 1e-300 {
                continue;
            }
            let m = self.dark_level_dn + g * (n as f64).min(self.full_well_e);
            for (d, slot) in p.iter_mut().enumerate() {
                let lo = if d == 0 { f64::NEG_INFINITY } else { (d as f64 - 0.5 - m) / s };
                let hi = if d == max { f64::INFINITY } else { (d as f64 + 0.5 - m) / s };
                *slot += pn * (normal_cdf(hi) - normal_cdf(lo));
            }
        }
        let total: f64 = p.iter().sum();
        p.iter_mut().for_each(|v| *v /= total);
        p
    }
}

fn standard_normal<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    StandardNormal.sample(rng)
}

/// Walker's alias table over grey levels: exact sampling of a discrete distribution in O(1).
#[derive(Clone, Debug)]
pub(crate) struct AliasTable {
    probability: Vec<f64>,
    alias: Vec<u16>,
}

impl AliasTable {
    pub(crate) fn new(p: &[f64]) -> Self {
        let n = p.len();
        let mut scaled: Vec<f64> = p.iter().map(|v| v * n as f64).collect();
        let (mut small, mut large): (Vec<usize>, Vec<usize>) = (0..n).partition(|&i| scaled[i] < 1.0);
        let mut probability = vec![1.0; n];
        let mut alias: Vec<u16> = (0..n).map(|i| i as u16).collect();
        while let (Some(s), Some(&l)) = (small.pop(), large.last()) {
            probability[s] = scaled[s];
            alias[s] = l as u16;
            scaled[l] -= 1.0 - scaled[s];
            if scaled[l] < 1.0 {
                large.pop();
                small.push(l);
            }
        }
        Self { probability, alias }
    }

    pub(crate) fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> u16 {
        let x: f64 = rng.random::<f64>() * self.probability.len() as f64;
        let i = (x as usize).min(self.probability.len() - 1);
        if x - (i as f64) < self.probability[i] { i as u16 } else { self.alias[i] }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn the_alias_table_samples_its_distribution() {
        let s = PixelSensor::default();
        let p = s.grey_level_distribution(20.0);
        let table = AliasTable::new(&p);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let n = 200_000;
        let mut counts = vec![0usize; p.len()];
        for _ in 0..n {
            counts[usize::from(table.sample(&mut rng))] += 1;
        }
        for (d, (&c, &q)) in counts.iter().zip(&p).enumerate() {
            let expected = q * n as f64;
            assert!(
                (c as f64 - expected).abs() < 5.0 * expected.sqrt() + 3.0,
                "DN {d}: {c} vs {expected:.1}"
            );
        }
        // And the table is the pipeline's distribution: compare with direct samples.
        let direct: f64 = (0..n).map(|_| f64::from(s.sample(20.0, &mut rng))).sum::<f64>() / n as f64;
        let mean: f64 = p.iter().enumerate().map(|(d, q)| d as f64 * q).sum();
        assert!((direct - mean).abs() < 0.01, "{direct} vs {mean}");
    }
}
