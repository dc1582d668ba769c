//! The sub-pixel LED detector.
//!
//! ```text
//! background   B, σ_B: median and 1.4826·MAD of a 1-in-16 sample of the pixels, each integer
//!              grey level taken as the interval of width 1 it was rounded from (integer
//!              medians and MADs make "6σ" anything from 4σ to 9σ at σ of 1–3 DN)
//! threshold    T = B + max(k·σ_B, min_contrast)            (or a fixed T)
//! blobs        8-connected components of pixels above T, found from a scan that skips runs
//!              of dark pixels 32 at a time; gated on area, elongation and peak
//! centroid     Σ(I − B)·x / Σ(I − B) over the blob's box grown by 2 px (no threshold in the
//!              weights: thresholded weights pull the centroid to the pixel grid); when the
//!              noise's negative weights put it outside the blob's box (a faint blob), the
//!              blob's own weighted mean, which cannot leave it
//! refinement   a pixel-integrated Gaussian fit, I = B + A·g_x(u, σ)·g_y(v, σ), by weighted
//!              Levenberg–Marquardt with var = σ_B² + gain·(model − B) when the gain is known;
//!              saturated pixels are left out of the fit; elongated (smeared) blobs keep the
//!              centroid, which is the exposure's time average of an unsaturated spot
//! tracking     windows around predicted points; the full frame when a blob is lost
//! ```

use pbvs_core::{
    Distortion, LedPoint, Observation, PinholeIntrinsics, Timestamp,
    nalgebra::{Matrix5, Point2, Vector5},
};

use crate::{DetectError, GrayImage, psf};

/// How the threshold is set.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case", deny_unknown_fields))]
pub enum Threshold {
    /// A fixed grey level.
    Fixed {
        /// The level (DN): pixels above it are bright.
        dn: f64,
    },
    /// The background plus `k_sigma` times its noise.
    Auto {
        /// Multiple of the background noise.
        k_sigma: f64,
    },
}

/// The detector's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct DetectorConfig {
    /// The threshold. Default: automatic, 6 σ above the background.
    pub threshold: Threshold,
    /// With an automatic threshold, at least this many grey levels above the background (the
    /// noise of a quantised dark image can be 0). Default 3.
    pub min_contrast_dn: f64,
    /// Smallest blob (pixels). Default 1.
    pub min_area_px: usize,
    /// Largest blob (pixels). Default 5000.
    pub max_area_px: usize,
    /// Largest ratio of a blob's principal widths. Default 20.
    pub max_elongation: f64,
    /// Refine round, unsaturated blobs with a Gaussian fit. Default true.
    pub refine: bool,
    /// Blobs more elongated than this keep their centroid. Default 1.3.
    pub max_fit_elongation: f64,
    /// The sensor's gain (DN per electron), for the fit's weights and its uncertainty; `None`:
    /// equal weights. Default `None`.
    pub gain_dn_per_e: Option<f64>,
    /// Half-size of the tracking windows (px). Default 12.
    pub search_radius_px: f64,
    /// Grey level of saturation; `None`: the image's largest. Default `None`.
    pub saturation_dn: Option<u16>,
    /// At most this many blobs, brightest first. Default 64.
    pub max_blobs: usize,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            threshold: Threshold::Auto { k_sigma: 6.0 },
            min_contrast_dn: 3.0,
            min_area_px: 1,
            max_area_px: 5000,
            max_elongation: 20.0,
            refine: true,
            max_fit_elongation: 1.3,
            gain_dn_per_e: None,
            search_radius_px: 12.0,
            saturation_dn: None,
            max_blobs: 64,
        }
    }
}

/// One detected blob.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Blob {
    /// Its centre in the image as taken (distorted pixels).
    pub uv_px: Point2<f64>,
    /// Pixels above the threshold.
    pub area_px: usize,
    /// Brightest pixel (DN).
    pub peak_dn: u16,
    /// Grey levels above the background, summed over its box (DN).
    pub flux_dn: f64,
    /// Whether a pixel reached saturation (its centre is then less certain).
    pub saturated: bool,
    /// Ratio of its principal widths (1 for a round spot).
    pub elongation: f64,
    /// Whether the Gaussian fit gave `uv_px` (else the centroid did).
    pub refined: bool,
    /// The fitted Gaussian's width (px), when refined.
    pub fit_sigma_px: Option<f64>,
    /// The fit's standard error per axis (px), when refined.
    pub uv_std_px: Option<f64>,
    /// Model evaluations the fit took (0 when not refined).
    pub fit_evaluations: u32,
}

/// How the blobs were found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// A full-frame search.
    Full,
    /// Windows around the predicted points, one blob per prediction, in their order.
    Tracked,
    /// Tracking lost this many blobs; the full frame was searched instead.
    FellBack {
        /// Predictions without a blob.
        lost: usize,
    },
}

/// What one image gave.
#[derive(Clone, Debug, PartialEq)]
pub struct Detection {
    /// The blobs, brightest first (tracking: in the predictions' order).
    pub blobs: Vec<Blob>,
    /// The background (DN).
    pub background_dn: f64,
    /// Its noise (DN).
    pub noise_dn: f64,
    /// The threshold used (DN).
    pub threshold_dn: f64,
    /// Blobs left out by the gates (area, elongation) or beyond `max_blobs`.
    pub rejected: usize,
    /// Full frame or tracked.
    pub mode: Mode,
}

impl Detection {
    /// The blobs as image points without ids (the matcher labels them), undistorted when the
    /// camera has a distortion; a blob whose undistortion fails is left out.
    #[must_use]
    pub fn observation(
        &self,
        stamp: Timestamp,
        k: &PinholeIntrinsics,
        distortion: Option<&Distortion>,
    ) -> Observation {
        let points = self.blobs.iter().filter_map(|b| {
            let uv = match distortion.filter(|d| !d.is_zero()) {
                None => b.uv_px,
                Some(d) => {
                    let (xd, yd) = ((b.uv_px.x - k.cx) / k.fx, (b.uv_px.y - k.cy) / k.fy);
                    let (x, y) = d.undo(xd, yd)?;
                    Point2::new(k.fx * x + k.cx, k.fy * y + k.cy)
                }
            };
            Some(LedPoint { id: None, uv })
        });
        Observation { stamp, points: points.collect(), ..Default::default() }
    }
}

/// The Gaussian fit stops when a step moves the centre by less than this (px): a hundredth of
/// the best centre's standard error at high signal (0.006 px at half the full well, σ = 1 px),
/// so further iterations change nothing the noise does not swamp.
pub const FIT_STEP_TOLERANCE_PX: f64 = 1e-3;

/// The detector, holding its buffers between images.
#[derive(Clone, Debug, Default)]
pub struct LedDetector {
    config: DetectorConfig,
    visited: Vec<bool>,
    stack: Vec<u32>,
    pixels: Vec<u32>,
    histogram: Vec<u32>,
    /// The last full frame's background and noise, for tracking windows.
    last_background: Option<(f64, f64)>,
}

/// The Gauss–Newton normal equations `(JᵀWJ, JᵀWr, rᵀWr, n)` of the pixel-integrated Gaussian
/// `θ = (u, v, flux, σ, background)` over the window, each unsaturated pixel weighted by its
/// inverse variance `var_floor + gain·signal` (Poisson photons plus a read-noise floor).
#[allow(clippy::too_many_arguments)]
fn weighted_normal_equations(
    window: &[u16],
    stride: usize,
    sat: u16,
    theta: &Vector5<f64>,
    gx: &[(f64, f64, f64)],
    gy: &[(f64, f64, f64)],
    var_floor: f64,
    gain: f64,
) -> (Matrix5<f64>, Vector5<f64>, f64, usize) {
    let (mut jtr, mut cost, mut n) = (Vector5::zeros(), 0.0, 0usize);
    let mut upper = [0.0; 15];
    let a = theta[2];
    for (j, &(fy, dyv, dys)) in gy.iter().enumerate() {
        for (&v, &(fx, dxu, dxs)) in window[j * stride..][..gx.len()].iter().zip(gx) {
            if v >= sat {
                continue;
            }
            let signal = a * fx * fy;
            let wgt = 1.0 / (var_floor + gain * signal.max(0.0));
            let res = f64::from(v) - (theta[4] + signal);
            cost += wgt * res * res;
            n += 1;
            let jrow = [a * dxu * fy, a * fx * dyv, fx * fy, a * (dxs * fy + fx * dys), 1.0];
            // The upper triangle only (15 products), mirrored below after the loop.
            let mut k = 0;
            for r in 0..5 {
                let wr = wgt * jrow[r];
                jtr[r] += wr * res;
                for &jc in &jrow[r..] {
                    upper[k] += wr * jc;
                    k += 1;
                }
            }
        }
    }
    let mut jtj = Matrix5::zeros();
    let mut k = 0;
    for r in 0..5 {
        for c in r..5 {
            jtj[(r, c)] = upper[k];
            jtj[(c, r)] = upper[k];
            k += 1;
        }
    }
    (jtj, jtr, cost, n)
}

/// The normal equations `(JᵀJ, Jᵀr, Σr², pixels used)` of the pixel-integrated Gaussian
/// `B + A·g_x·g_y` over a window with equal weights, saturated pixels (`≥ sat`) left out, from
/// sums along each axis. `window` starts at the window's top-left pixel, rows `stride` apart;
/// `gx`, `gy` hold each pixel's `(g, ∂g/∂centre, ∂g/∂σ)` along its axis at `theta = (u, v, A, σ,
/// B)`. Every Jacobian column is a sum of products `X(x)·Y(y)` of the factors `(g, ∂g/∂c, ∂g/∂σ,
/// 1)`, so `Σ colₚ·col_q` is a product of one Gram sum along x and one along y; only `Σ v·X·Y` and
/// `Σ v²` need the pixels, 5 operations each. The saturated pixels' terms are then subtracted.
fn separable_normal_equations(
    window: &[u16],
    stride: usize,
    sat: u16,
    theta: &Vector5<f64>,
    gx: &[(f64, f64, f64)],
    gy: &[(f64, f64, f64)],
) -> (Matrix5<f64>, Vector5<f64>, f64, usize) {
    // Factor indices: 0 = g, 1 = ∂g/∂centre, 2 = ∂g/∂σ, 3 = 1.
    let gram = |g: &[(f64, f64, f64)]| {
        let mut m = [[0.0; 4]; 4];
        for &(f, d, s) in g {
            let v = [f, d, s, 1.0];
            for (row, &vi) in m.iter_mut().zip(&v) {
                for (cell, &vj) in row.iter_mut().zip(&v) {
                    *cell += vi * vj;
                }
            }
        }
        m
    };
    let (mx, my) = (gram(gx), gram(gy));
    // Σ v·X_i(x)·Y_j(y) for the pairs the columns use, and Σ v².
    let (mut s, mut v2, mut saturated) = ([[0.0; 4]; 4], 0.0, false);
    for (j, &(fy, dy, sy)) in gy.iter().enumerate() {
        let row = &window[j * stride..][..gx.len()];
        let (mut r_f, mut r_d, mut r_s, mut r_1) = (0.0, 0.0, 0.0, 0.0);
        for (&v, &(fx, dx, sx)) in row.iter().zip(gx) {
            saturated |= v >= sat;
            let v = f64::from(v);
            r_f += v * fx;
            r_d += v * dx;
            r_s += v * sx;
            r_1 += v;
            v2 += v * v;
        }
        s[0][0] += r_f * fy;
        s[1][0] += r_d * fy;
        s[0][1] += r_f * dy;
        s[2][0] += r_s * fy;
        s[0][2] += r_f * sy;
        s[3][3] += r_1;
    }
    let (a, b) = (theta[2], theta[4]);
    // Column p = Σ coef·X_i ⊗ Y_j over its terms (coef, i, j).
    let columns: [&[(f64, usize, usize)]; 5] =
        [&[(a, 1, 0)], &[(a, 0, 1)], &[(1.0, 0, 0)], &[(a, 2, 0), (a, 0, 2)], &[(1.0, 3, 3)]];
    let mut jtj = Matrix5::zeros();
    for p in 0..5 {
        for q in p..5 {
            let mut sum = 0.0;
            for &(cp, ip, jp) in columns[p] {
                for &(cq, iq, jq) in columns[q] {
                    sum += cp * cq * mx[ip][iq] * my[jp][jq];
                }
            }
            jtj[(p, q)] = sum;
            jtj[(q, p)] = sum;
        }
    }
    let col_v = |p: usize| columns[p].iter().map(|&(c, i, j)| c * s[i][j]).sum::<f64>();
    // r = v − B − A·g_x·g_y: Σ colₚ·r = Σ colₚ·v − B·Σ colₚ·1 − A·Σ colₚ·(g_x g_y), and column 4
    // is the 1, column 2 the g_x g_y.
    let jtr = Vector5::from_fn(|p, _| col_v(p) - b * jtj[(p, 4)] - a * jtj[(p, 2)]);
    let model_v = b * s[3][3] + a * s[0][0];
    let model2 = b * b * jtj[(4, 4)] + 2.0 * a * b * jtj[(2, 4)] + a * a * jtj[(2, 2)];
    let (mut jtr, mut cost, mut n) = (jtr, v2 - 2.0 * model_v + model2, gx.len() * gy.len());
    if saturated {
        // A saturated pixel's value is censored: its terms leave the sums.
        for (j, &(fy, dyv, dys)) in gy.iter().enumerate() {
            for (&v, &(fx, dxu, dxs)) in window[j * stride..][..gx.len()].iter().zip(gx) {
                if v >= sat {
                    let jrow =
                        Vector5::new(a * dxu * fy, a * fx * dyv, fx * fy, a * (dxs * fy + fx * dys), 1.0);
                    let res = f64::from(v) - (b + a * fx * fy);
                    jtj -= jrow * jrow.transpose();
                    jtr -= jrow * res;
                    cost -= res * res;
                    n -= 1;
                }
            }
        }
    }
    (jtj, jtr, cost.max(0.0), n)
}

/// Blob statistics over its pixels.
struct Moments {
    area: usize,
    peak: u16,
    saturated: bool,
    box_: (u32, u32, u32, u32),
    elongation: f64,
    sigma: f64,
    /// The weighted mean of the blob's pixels (weights `I − B` above the threshold: inside the
    /// box).
    centre: Point2<f64>,
}

impl LedDetector {
    /// A detector with `config`.
    ///
    /// # Errors
    /// A setting out of its range, named.
    pub fn new(config: DetectorConfig) -> Result<Self, DetectError> {
        let setting = |field, value: f64, expected| DetectError::Setting { field, value, expected };
        match config.threshold {
            Threshold::Fixed { dn } if !(0.0..65535.0).contains(&dn) => {
                return Err(setting("detector.threshold.dn", dn, "0 to 65535"));
            }
            Threshold::Auto { k_sigma } if !(k_sigma > 0.0 && k_sigma <= 1e3) => {
                return Err(setting("detector.threshold.k_sigma", k_sigma, "above 0, at most 1000"));
            }
            _ => {}
        }
        if !(config.min_contrast_dn >= 0.0 && config.min_contrast_dn < 65535.0) {
            return Err(setting("detector.min_contrast_dn", config.min_contrast_dn, "0 to 65535"));
        }
        if config.min_area_px == 0 || config.min_area_px > config.max_area_px {
            return Err(setting(
                "detector.min_area_px",
                config.min_area_px as f64,
                "at least 1, at most max_area_px",
            ));
        }
        if !(config.max_elongation >= 1.0 && config.max_fit_elongation >= 1.0) {
            return Err(setting("detector.max_elongation", config.max_elongation, "at least 1"));
        }
        if let Some(g) = config.gain_dn_per_e
            && !(g > 0.0 && g <= 1e3)
        {
            return Err(setting("detector.gain_dn_per_e", g, "positive, at most 1e3"));
        }
        if !(config.search_radius_px >= 2.0 && config.search_radius_px <= 1000.0) {
            return Err(setting("detector.search_radius_px", config.search_radius_px, "2 to 1000 px"));
        }
        if config.max_blobs == 0 {
            return Err(setting("detector.max_blobs", 0.0, "at least 1"));
        }
        Ok(Self { config, ..Self::default() })
    }

    /// The settings.
    #[must_use]
    pub fn config(&self) -> &DetectorConfig {
        &self.config
    }

    /// Background and noise from a 1-in-16 sample: median and 1.4826·MAD, of the grey levels
    /// taken as the unit intervals they were rounded from (see [`grouped_median_and_mad`]).
    fn background(&mut self, image: &GrayImage) -> (f64, f64) {
        let levels = usize::from(image.max_value()) + 1;
        self.histogram.clear();
        self.histogram.resize(levels, 0);
        let (w, h) = (image.width() as usize, image.height() as usize);
        let step = if w * h >= 4096 { 4 } else { 1 };
        for y in (0..h).step_by(step) {
            for &v in image.pixels()[y * w..(y + 1) * w].iter().step_by(step) {
                self.histogram[usize::from(v)] += 1;
            }
        }
        let (median, mad) = grouped_median_and_mad(&self.histogram);
        (median, 1.4826 * mad)
    }

    fn threshold(&self, background: f64, noise: f64) -> f64 {
        match self.config.threshold {
            Threshold::Fixed { dn } => dn,
            Threshold::Auto { k_sigma } => background + (k_sigma * noise).max(self.config.min_contrast_dn),
        }
    }

    /// Finds every LED blob in the whole image.
    ///
    /// # Errors
    /// None today beyond an unusable image, which [`GrayImage`] cannot be; kept for the
    /// detector's contract with image decoders.
    pub fn detect(&mut self, image: &GrayImage) -> Result<Detection, DetectError> {
        let (background, noise) = self.background(image);
        self.last_background = Some((background, noise));
        let threshold = self.threshold(background, noise);
        let t = threshold.floor().clamp(0.0, 65535.0) as u16;
        let (w, h) = (image.width() as usize, image.height() as usize);
        self.ensure_buffers(w * h);
        let px = image.pixels();
        let mut found: Vec<(Blob, f64)> = Vec::new(); // (blob, its moments' width)
        let mut rejected = 0;
        for y in 0..h {
            let row = &px[y * w..(y + 1) * w];
            for (c, chunk) in row.chunks(32).enumerate() {
                if chunk.iter().copied().max().unwrap_or(0) <= t {
                    continue;
                }
                for (k, &v) in chunk.iter().enumerate() {
                    let i = y * w + c * 32 + k;
                    if v > t && !self.visited[i] {
                        match self.blob_from(image, i as u32, t, (0, 0, w as u32, h as u32), background) {
                            Some(b) => found.push(b),
                            None => rejected += 1,
                        }
                    }
                }
            }
        }
        self.clear_visited();
        // The brightest first, and only those kept are fitted (a cluttered image has hundreds of
        // candidates, and every one was fitted).
        found.sort_by(|a, b| b.0.flux_dn.total_cmp(&a.0.flux_dn));
        if found.len() > self.config.max_blobs {
            rejected += found.len() - self.config.max_blobs;
            found.truncate(self.config.max_blobs);
        }
        for (blob, sigma) in &mut found {
            self.refine(image, blob, *sigma, background, noise);
        }
        Ok(Detection {
            blobs: found.into_iter().map(|(b, _)| b).collect(),
            background_dn: background,
            noise_dn: noise,
            threshold_dn: threshold,
            rejected,
            mode: Mode::Full,
        })
    }

    /// Tracking: one blob in a window around each predicted point (distorted pixels), in the
    /// predictions' order; the full frame when any window has none.
    ///
    /// # Errors
    /// A prediction that is not finite.
    pub fn track(&mut self, image: &GrayImage, predicted: &[Point2<f64>]) -> Result<Detection, DetectError> {
        if let Some(index) = predicted.iter().position(|p| !(p.x.is_finite() && p.y.is_finite())) {
            return Err(DetectError::NonFinitePrediction { index });
        }
        let Some((background, noise)) = self.last_background else {
            let mut d = self.detect(image)?;
            d.mode = Mode::FellBack { lost: predicted.len() };
            return Ok(d);
        };
        let threshold = self.threshold(background, noise);
        let t = threshold.floor().clamp(0.0, 65535.0) as u16;
        let (w, h) = (image.width() as usize, image.height() as usize);
        self.ensure_buffers(w * h);
        let r = self.config.search_radius_px;
        let mut blobs = Vec::with_capacity(predicted.len());
        let mut lost = 0;
        for p in predicted {
            let x0 = (p.x - r).floor().clamp(0.0, w as f64) as u32;
            let x1 = (p.x + r).ceil().clamp(0.0, w as f64) as u32;
            let y0 = (p.y - r).floor().clamp(0.0, h as f64) as u32;
            let y1 = (p.y + r).ceil().clamp(0.0, h as f64) as u32;
            let mut best: Option<(u16, usize)> = None;
            for y in y0..y1 {
                for x in x0..x1 {
                    let i = y as usize * w + x as usize;
                    let v = image.pixels()[i];
                    if v > t && !self.visited[i] && best.is_none_or(|(b, _)| v > b) {
                        best = Some((v, i));
                    }
                }
            }
            // The window bounds the search for the seed, not the blob: a blob that moved to the
            // window's edge is grown whole, or its centroid would be cut.
            let whole = (0, 0, w as u32, h as u32);
            match best.and_then(|(_, i)| self.blob_from(image, i as u32, t, whole, background)) {
                Some((mut b, sigma)) => {
                    self.refine(image, &mut b, sigma, background, noise);
                    blobs.push(b);
                }
                None => lost += 1,
            }
        }
        self.clear_visited();
        if lost > 0 {
            let mut d = self.detect(image)?;
            d.mode = Mode::FellBack { lost };
            return Ok(d);
        }
        Ok(Detection {
            blobs,
            background_dn: background,
            noise_dn: noise,
            threshold_dn: threshold,
            rejected: 0,
            mode: Mode::Tracked,
        })
    }

    /// Between calls every `visited` flag is false; only a new image size reallocates.
    fn ensure_buffers(&mut self, n: usize) {
        if self.visited.len() != n {
            self.visited.clear();
            self.visited.resize(n, false);
        }
        self.pixels.clear();
    }

    fn clear_visited(&mut self) {
        // Every visited pixel was pushed to `pixels` by a flood fill; clear only those.
        for &i in &self.pixels {
            self.visited[i as usize] = false;
        }
        self.pixels.clear();
    }

    /// The 8-connected blob of pixels above `t` containing `seed`, within `bounds`
    /// `(x0, y0, x1, y1)`, not yet refined, with its moments' width; `None` when a gate rejects it.
    fn blob_from(
        &mut self,
        image: &GrayImage,
        seed: u32,
        t: u16,
        bounds: (u32, u32, u32, u32),
        background: f64,
    ) -> Option<(Blob, f64)> {
        let w = image.width();
        let px = image.pixels();
        let start = self.pixels.len();
        self.stack.clear();
        self.stack.push(seed);
        self.visited[seed as usize] = true;
        while let Some(i) = self.stack.pop() {
            self.pixels.push(i);
            let (x, y) = (i % w, i / w);
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    let (nx, ny) = (i64::from(x) + dx, i64::from(y) + dy);
                    if nx < i64::from(bounds.0)
                        || ny < i64::from(bounds.1)
                        || nx >= i64::from(bounds.2)
                        || ny >= i64::from(bounds.3)
                    {
                        continue;
                    }
                    let j = ny as usize * w as usize + nx as usize;
                    if !self.visited[j] && px[j] > t {
                        self.visited[j] = true;
                        self.stack.push(j as u32);
                    }
                }
            }
        }
        let m = self.moments(image, start, background);
        let c = &self.config;
        if m.area < c.min_area_px || m.area > c.max_area_px || m.elongation > c.max_elongation {
            return None;
        }
        let (mut uv, flux) = self.centroid(image, m.box_, background)?;
        let (bx0, by0, bx1, by1) = m.box_;
        if !(uv.x >= f64::from(bx0)
            && uv.x <= f64::from(bx1)
            && uv.y >= f64::from(by0)
            && uv.y <= f64::from(by1))
        {
            // The noise around a faint blob outweighed it: its own pixels' weighted mean.
            uv = m.centre;
        }
        let blob = Blob {
            uv_px: uv,
            area_px: m.area,
            peak_dn: m.peak,
            flux_dn: flux,
            saturated: m.saturated,
            elongation: m.elongation,
            refined: false,
            fit_sigma_px: None,
            uv_std_px: None,
            fit_evaluations: 0,
        };
        Some((blob, m.sigma))
    }

    /// The Gaussian fit of a round, unsaturated blob (see the module's table), in place.
    fn refine(&self, image: &GrayImage, blob: &mut Blob, sigma0: f64, background: f64, noise: f64) {
        let c = &self.config;
        if c.refine
            && blob.elongation <= c.max_fit_elongation
            && let Some((uv, sigma, std, evaluations)) =
                self.fit(image, blob.uv_px, sigma0, blob.flux_dn, background, noise)
        {
            blob.uv_px = uv;
            blob.refined = true;
            blob.fit_sigma_px = Some(sigma);
            blob.uv_std_px = std;
            blob.fit_evaluations = evaluations;
        }
    }

    fn saturation(&self, image: &GrayImage) -> u16 {
        self.config.saturation_dn.unwrap_or_else(|| image.max_value())
    }

    fn moments(&self, image: &GrayImage, start: usize, background: f64) -> Moments {
        let w = image.width();
        let sat = self.saturation(image);
        let (mut sw, mut sx, mut sy, mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        let mut peak = 0u16;
        let mut box_ = (u32::MAX, u32::MAX, 0, 0);
        for &i in &self.pixels[start..] {
            let v = image.pixels()[i as usize];
            peak = peak.max(v);
            let (x, y) = (i % w, i / w);
            box_ = (box_.0.min(x), box_.1.min(y), box_.2.max(x + 1), box_.3.max(y + 1));
            let wgt = (f64::from(v) - background).max(0.0);
            let (fx, fy) = (f64::from(x) + 0.5, f64::from(y) + 0.5);
            sw += wgt;
            sx += wgt * fx;
            sy += wgt * fy;
            sxx += wgt * fx * fx;
            syy += wgt * fy * fy;
            sxy += wgt * fx * fy;
        }
        let (mx, my) = (sx / sw, sy / sw);
        let (cxx, cyy, cxy) = (sxx / sw - mx * mx, syy / sw - my * my, sxy / sw - mx * my);
        let tr = cxx + cyy;
        let disc = ((cxx - cyy) * (cxx - cyy) + 4.0 * cxy * cxy).sqrt();
        let (l1, l2) = (0.5 * (tr + disc), (0.5 * (tr - disc)).max(0.0));
        let elongation = if sw > 0.0 { ((l1 + 1.0 / 12.0) / (l2 + 1.0 / 12.0)).sqrt() } else { 1.0 };
        Moments {
            area: self.pixels.len() - start,
            peak,
            saturated: peak >= sat,
            box_,
            elongation,
            sigma: (0.5 * tr).max(0.0).sqrt(),
            centre: if sw > 0.0 {
                Point2::new(mx, my)
            } else {
                Point2::new(0.5 * f64::from(box_.0 + box_.2), 0.5 * f64::from(box_.1 + box_.3))
            },
        }
    }

    /// The background-subtracted centroid over the blob's box grown by 2 px, and its flux.
    fn centroid(
        &self,
        image: &GrayImage,
        b: (u32, u32, u32, u32),
        background: f64,
    ) -> Option<(Point2<f64>, f64)> {
        let (w, h) = (image.width(), image.height());
        let (x0, y0) = (b.0.saturating_sub(2), b.1.saturating_sub(2));
        let (x1, y1) = ((b.2 + 2).min(w), (b.3 + 2).min(h));
        let (mut s, mut sx, mut sy) = (0.0, 0.0, 0.0);
        for y in y0..y1 {
            let row = &image.pixels()[(y * w) as usize..][..w as usize];
            for x in x0..x1 {
                let v = f64::from(row[x as usize]) - background;
                s += v;
                sx += v * (f64::from(x) + 0.5);
                sy += v * (f64::from(y) + 0.5);
            }
        }
        (s > 0.0).then(|| (Point2::new(sx / s, sy / s), s))
    }

    /// A pixel-integrated Gaussian fit around `start`: `(centre, σ, standard error per axis)`.
    fn fit(
        &self,
        image: &GrayImage,
        start: Point2<f64>,
        sigma0: f64,
        flux: f64,
        background: f64,
        noise: f64,
    ) -> Option<(Point2<f64>, f64, Option<f64>, u32)> {
        let (w, h) = (i64::from(image.width()), i64::from(image.height()));
        let sigma0 = sigma0.clamp(0.4, 5.0);
        let r = ((3.0 * sigma0).ceil() as i64 + 1).clamp(2, 16);
        if !(start.x >= 0.0 && start.y >= 0.0 && start.x <= w as f64 && start.y <= h as f64) {
            return None;
        }
        let (cx, cy) = (start.x.floor() as i64, start.y.floor() as i64);
        let (x0, x1) = ((cx - r).max(0), (cx + r + 1).min(w));
        let (y0, y1) = ((cy - r).max(0), (cy + r + 1).min(h));
        if x1 - x0 < 3 || y1 - y0 < 3 {
            return None;
        }
        let (nx, ny) = ((x1 - x0) as usize, (y1 - y0) as usize);
        let sat = self.saturation(image);
        let gain = self.config.gain_dn_per_e;
        let var_floor = (noise * noise).max(1.0 / 12.0);
        let mut theta = Vector5::new(start.x, start.y, flux.max(1.0), sigma0, background);
        // The window is at most 2·16 + 1 px a side: the per-axis fractions live on the stack.
        let (mut gx_store, mut gy_store) = ([(0.0, 0.0, 0.0); 33], [(0.0, 0.0, 0.0); 33]);
        let (gx, gy) = (&mut gx_store[..nx], &mut gy_store[..ny]);
        // With equal weights the normal equations separate into sums along each axis (5
        // operations a pixel instead of 25; the same numbers), saturated pixels taken out one by
        // one; with Poisson weights they are summed pixel by pixel.
        let stride = w as usize;
        let window = &image.pixels()[y0 as usize * stride + x0 as usize..];
        let eval = |theta: &Vector5<f64>, gx: &mut [(f64, f64, f64)], gy: &mut [(f64, f64, f64)]| {
            psf::fast_fractions_with_derivatives(x0, theta[0], theta[3], gx);
            psf::fast_fractions_with_derivatives(y0, theta[1], theta[3], gy);
            match gain {
                None => separable_normal_equations(window, stride, sat, theta, gx, gy),
                Some(g) => weighted_normal_equations(window, stride, sat, theta, gx, gy, var_floor, g),
            }
        };
        let (mut jtj, mut jtr, mut cost, n) = eval(&theta, gx, gy);
        if n < 6 {
            return None;
        }
        let mut lambda = 1e-6;
        let mut evaluations = 1u32;
        for _ in 0..30 {
            let mut damped = jtj;
            for k in 0..5 {
                damped[(k, k)] *= 1.0 + lambda;
            }
            let Some(step) = damped.cholesky().map(|c| c.solve(&jtr)) else {
                lambda *= 10.0;
                continue;
            };
            let next = theta + step;
            if !(next[3] > 0.2 && next[3] < 20.0 && next[2] > 0.0) {
                lambda *= 10.0;
                if lambda > 1e8 {
                    break;
                }
                continue;
            }
            // A step below the tolerance is taken without evaluating after it: near the minimum
            // Gauss–Newton converges quadratically, so what is left is far below the step.
            if step[0].abs().max(step[1].abs()) < FIT_STEP_TOLERANCE_PX && lambda < 1e-3 {
                theta = next;
                break;
            }
            let (j2, r2, c2, _) = eval(&next, gx, gy);
            evaluations += 1;
            if c2 <= cost {
                theta = next;
                (jtj, jtr, cost) = (j2, r2, c2);
                lambda = (lambda * 0.1).max(1e-9);
            } else {
                lambda *= 10.0;
                if lambda > 1e8 {
                    break;
                }
            }
        }
        let uv = Point2::new(theta[0], theta[1]);
        // The fit must stay near the centroid (within the window's core) and in the image to be
        // believed.
        let inside = uv.x >= 0.0 && uv.y >= 0.0 && uv.x <= w as f64 && uv.y <= h as f64;
        if !((uv - start).norm() < 1.5 && inside) {
            return None;
        }
        let std = jtj.try_inverse().map(|inv| {
            let scale = if gain.is_some() { 1.0 } else { cost / (n.saturating_sub(5).max(1)) as f64 };
            (0.5 * (inv[(0, 0)] + inv[(1, 1)]) * scale).max(0.0).sqrt()
        });
        Some((uv, theta[3], std, evaluations))
    }
}

/// The median and the median absolute deviation of integer grey levels, each level `k` of the
/// histogram taken as the interval `[k − ½, k + ½)` it was rounded from, spread evenly (the
/// grouped-data median). Integer medians and MADs are off by up to half a level: at a noise of
/// 1.5–2.2 DN the integer MAD is 1 whatever σ, so a threshold of 6·1.4826·MAD was 4σ at
/// 2.2 DN. With the levels spread, `1.4826·MAD` is the pixels' standard deviation including
/// the rounding's, √(σ² + 1/12) for Gaussian noise: within 4 % from σ = 1.5 DN, 7 % from 1 DN;
/// below, where the automatic threshold's `min_contrast_dn` governs, within 35 %.
#[must_use]
pub fn grouped_median_and_mad(histogram: &[u32]) -> (f64, f64) {
    let Some(first) = histogram.iter().position(|&c| c > 0) else { return (0.0, 0.0) };
    let last = histogram.iter().rposition(|&c| c > 0).expect("one level is occupied");
    // The spread levels' distribution function C(x) (the mass below x), piecewise linear, from the
    // counts below each occupied level: one pass over the occupied range, O(1) per evaluation.
    let mut below = Vec::with_capacity(last - first + 2);
    let mut acc = 0.0;
    for &c in &histogram[first..=last] {
        below.push(acc);
        acc += f64::from(c);
    }
    let n = acc;
    let cdf = |x: f64| {
        let y = x + 0.5;
        if y < first as f64 {
            return 0.0;
        }
        let k = y.floor() as usize;
        if k > last {
            return n;
        }
        below[k - first] + f64::from(histogram[k]) * (y - k as f64)
    };
    let half = n / 2.0;
    // The median: the level whose interval holds the middle count, interpolated in it.
    let k = first + below.partition_point(|&b| b < half).saturating_sub(1);
    let k = (k..=last).find(|&k| below[k - first] + f64::from(histogram[k]) >= half).unwrap_or(last);
    let median = k as f64 - 0.5 + (half - below[k - first]) / f64::from(histogram[k]).max(1.0);
    // The MAD: the d at which the mass within [median − d, median + d] reaches half, by bisection
    // on that monotone function; it is at most the distance to the farthest occupied level.
    let mass_within = |d: f64| cdf(median + d) - cdf(median - d);
    let (mut lo, mut hi) = (0.0, (median - first as f64).max(last as f64 - median) + 1.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if mass_within(mid) >= half {
            hi = mid;
        } else {
            lo = mid;
        }
        if hi - lo < 1e-6 {
            break;
        }
    }
    (median, hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Gaussian noise rounded to integers: the grouped median and MAD give the background to
    /// 0.03 DN and √(σ² + 1/12) to 4 % from σ = 1.5 DN (7 % from 1 DN) at any sub-level offset of
    /// the background, where the integer MAD was 1 from σ = 1.5 to 2.2 (a third low at 2.2).
    #[test]
    fn the_grouped_mad_measures_quantised_noise() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for &sigma in &[1.0, 1.2, 1.5, 1.8, 2.0, 2.2, 2.5, 3.0, 4.0] {
            for &mean in &[10.0, 10.3, 10.5, 37.8] {
                let normal = Normal::new(mean, sigma).unwrap();
                let mut hist = vec![0u32; 256];
                for _ in 0..200_000 {
                    let v: f64 = normal.sample(&mut rng);
                    hist[v.round().clamp(0.0, 255.0) as usize] += 1;
                }
                let (median, mad) = grouped_median_and_mad(&hist);
                let expected = (sigma * sigma + 1.0 / 12.0_f64).sqrt();
                let got = 1.4826 * mad;
                // The spread-level model is exact in the limit of wide noise; at 1–1.5 DN the
                // rounded Gaussian is not yet uniform within a level (measured: up to 6 % high).
                let tolerance = if sigma >= 1.5 { 0.04 } else { 0.07 };
                assert!(
                    (got / expected - 1.0).abs() < tolerance,
                    "σ {sigma}, mean {mean}: {got} vs {expected}"
                );
                assert!((median - mean).abs() < 0.03, "σ {sigma}: median {median} vs {mean}");
            }
        }
        assert_eq!(grouped_median_and_mad(&[0, 0, 7, 0]), (2.0, 0.25), "one level: half its interval");
        assert_eq!(grouped_median_and_mad(&[]), (0.0, 0.0));
        assert_eq!(grouped_median_and_mad(&[0; 4]), (0.0, 0.0));
    }

    /// The separable normal equations are the per-pixel sums over the unsaturated pixels.
    #[test]
    fn the_separable_normal_equations_are_the_pixel_sums() {
        let (nx, ny, stride) = (9usize, 11usize, 13usize);
        let window: Vec<u16> = (0..ny * stride).map(|i| ((i * 37 + 11) % 200) as u16).collect();
        let theta = Vector5::new(4.3, 5.6, 900.0, 1.2, 7.5);
        let (mut gx, mut gy) = (vec![(0.0, 0.0, 0.0); nx], vec![(0.0, 0.0, 0.0); ny]);
        psf::fast_fractions_with_derivatives(0, theta[0], theta[3], &mut gx);
        psf::fast_fractions_with_derivatives(0, theta[1], theta[3], &mut gy);
        // Pixels at 180 and above are saturated: they leave the sums.
        let sat = 180;
        let (jtj, jtr, cost, n) = separable_normal_equations(&window, stride, sat, &theta, &gx, &gy);
        let (mut j2, mut r2, mut c2, mut n2) = (Matrix5::<f64>::zeros(), Vector5::<f64>::zeros(), 0.0, 0);
        let a = theta[2];
        for (y, &(fy, dyv, dys)) in gy.iter().enumerate() {
            for (x, &(fx, dxu, dxs)) in gx.iter().enumerate() {
                if window[y * stride + x] >= sat {
                    continue;
                }
                n2 += 1;
                let jrow = Vector5::new(a * dxu * fy, a * fx * dyv, fx * fy, a * (dxs * fy + fx * dys), 1.0);
                let res = f64::from(window[y * stride + x]) - (theta[4] + a * fx * fy);
                j2 += jrow * jrow.transpose();
                r2 += jrow * res;
                c2 += res * res;
            }
        }
        assert!((jtj - j2).norm() <= 1e-10 * j2.norm(), "{jtj} vs {j2}");
        assert!((jtr - r2).norm() <= 1e-10 * r2.norm(), "{jtr} vs {r2}");
        assert!((cost - c2).abs() <= 1e-9 * c2, "{cost} vs {c2}");
        assert!(n == n2 && n < nx * ny, "{n} vs {n2}");
    }
}
