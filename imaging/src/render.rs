//! The LED image renderer: radiometry, optics, motion over the exposure, interlace and sensor.
//!
//! ```text
//! LED j at p_c = ᶜTₒ(t)·p_j, distance r = ‖p_c‖, emission axis a_c = R(t)·a_o
//! photon rate   Φ = I₀ · cos^m θ · A · cos α / r²      θ: off the LED's axis, α: off the optical
//!                                                        axis, A = π(f/2N)² the aperture
//! electrons     N = QE · Φ · t_exposure · cos^v α       (v: optional extra vignetting)
//! image centre  u = K · distort(x/z, y/z)               (Brown–Conrady)
//! spot          pixel-integrated Gaussian, σ² = σ_psf² + (b/4)²,
//!               b = (f/N)·f·|Z_f − z| / (z·(Z_f − f)) / pitch   defocus blur circle (px)
//! ```
//!
//! The exposure is integrated along the camera's motion: the spot is laid down at sub-sample
//! times close enough that consecutive centres are at most `max_step_px` apart, each with its
//! share of the electrons. With interlace, even rows are exposed from `t` and odd rows from
//! `t + interlace_offset_s`. The sensor then adds shot noise, read noise, saturation and
//! quantisation ([`crate::sensor`]).

use pbvs_core::{
    Distortion, LedTarget, PinholeIntrinsics, Pose,
    nalgebra::{Point2, Vector3},
};
use rand::Rng;

use crate::sensor::{AliasTable, PixelSensor};
use crate::{GrayImage, RenderError, psf};

/// How the LEDs emit.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct EmitterConfig {
    /// Radiant intensity on the LED's axis (photons per second per steradian). Default 4e12.
    pub intensity_photons_per_s_sr: f64,
    /// The emission pattern `cos^m` of the angle off the axis. Default 1 (Lambertian).
    pub pattern_exponent: f64,
    /// The LEDs' axis in the object frame (unit vector). Default `(0, 0, −1)`: towards a camera
    /// that sees the target frontally.
    pub axis_in_object: [f64; 3],
    /// A control for studies, not physics: every LED gives the electrons it would give on the
    /// optical axis, facing the camera, at this distance (m), wherever it is. Default `None`
    /// (the inverse-square law and both cosines).
    pub constant_budget_at_m: Option<f64>,
}

impl Default for EmitterConfig {
    fn default() -> Self {
        Self {
            intensity_photons_per_s_sr: 4e12,
            pattern_exponent: 1.0,
            axis_in_object: [0.0, 0.0, -1.0],
            constant_budget_at_m: None,
        }
    }
}

/// The lens.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct OpticsConfig {
    /// Focal length (m); with the intrinsics' `fx` it gives the pixel pitch. Default 8 mm.
    pub focal_length_m: f64,
    /// f-number `N`: the aperture's diameter is `f/N`. Default 4.
    pub f_number: f64,
    /// The in-focus point-spread function's standard deviation (px). Default 0.8.
    pub psf_sigma_px: f64,
    /// The distance in focus (m); `None`: everything is in focus. Default `None`.
    pub focus_distance_m: Option<f64>,
    /// Lens distortion of the image (Brown–Conrady). Default none.
    pub distortion: Distortion,
    /// Extra vignetting `cos^v α` beyond the point source's own geometry. Default 0.
    pub vignetting_exponent: f64,
}

impl Default for OpticsConfig {
    fn default() -> Self {
        Self {
            focal_length_m: 0.008,
            f_number: 4.0,
            psf_sigma_px: 0.8,
            focus_distance_m: None,
            distortion: Distortion::default(),
            vignetting_exponent: 0.0,
        }
    }
}

/// The exposure.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct ExposureConfig {
    /// Exposure time (s). Default 5 ms.
    pub duration_s: f64,
    /// Interlace: odd rows exposed this much later than even rows (s); `None`: progressive.
    pub interlace_offset_s: Option<f64>,
    /// The sub-samples of the motion are at most this far apart in the image (px). Default 0.2.
    pub max_step_px: f64,
}

impl Default for ExposureConfig {
    fn default() -> Self {
        Self { duration_s: 0.005, interlace_offset_s: None, max_step_px: 0.2 }
    }
}

/// A bright spot that is not an LED (a reflection).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Distractor {
    /// Its centre (px).
    pub uv_px: [f64; 2],
    /// Its electrons per exposure.
    pub electrons: f64,
    /// Its width (px).
    pub sigma_px: f64,
}

/// Everything the renderer needs besides the camera's intrinsics and the target.
#[derive(Clone, Debug, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct RenderConfig {
    /// The LEDs.
    pub emitter: EmitterConfig,
    /// The lens.
    pub optics: OpticsConfig,
    /// The exposure.
    pub exposure: ExposureConfig,
    /// The sensor.
    pub sensor: PixelSensor,
    /// Reflections and other bright spots.
    pub distractors: Vec<Distractor>,
}

/// What the renderer knows about one LED in one image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LedTruth {
    /// The LED's id.
    pub id: u32,
    /// The electron-weighted mean of its image centre over the exposure (distorted pixels), or
    /// `None` if it gave no light (behind the camera, facing away, outside the image).
    pub uv_px: Option<Point2<f64>>,
    /// Its expected electrons over the exposure.
    pub electrons: f64,
    /// Its spot's mean width over the exposure (px).
    pub sigma_px: f64,
    /// The expected electrons of its brightest pixel (background included).
    pub peak_e: f64,
    /// Whether that pixel reaches the full well on average.
    pub saturated: bool,
}

/// A rendered image and the truth behind it.
#[derive(Clone, Debug, PartialEq)]
pub struct Rendered {
    /// The image.
    pub image: GrayImage,
    /// One per LED of the target, by id.
    pub leds: Vec<LedTruth>,
}

/// The expected electrons of every pixel (no noise), with the truth.
#[derive(Clone, Debug, PartialEq)]
pub struct MeanImage {
    /// Width (px).
    pub width: u32,
    /// Height (px).
    pub height: u32,
    /// Expected signal electrons per pixel, row-major (background not included).
    pub signal_e: Vec<f64>,
    /// One per LED of the target, by id.
    pub leds: Vec<LedTruth>,
}

/// The renderer of one camera looking at one target.
#[derive(Clone, Debug)]
pub struct Renderer {
    config: RenderConfig,
    intrinsics: PinholeIntrinsics,
    target: LedTarget,
    width: u32,
    height: u32,
    background: AliasTable,
    background_median: u16,
    axis: Vector3<f64>,
}

/// Spots are laid down over ±this many σ (the mass beyond is below 6e-7 per axis).
const WINDOW_SIGMAS: f64 = 5.0;
/// At most this many sub-samples per field and LED.
const MAX_SUBSAMPLES: usize = 4096;

impl Renderer {
    /// A renderer for `intrinsics` (with an image size) and `target`.
    ///
    /// # Errors
    /// A setting outside its range (named), intrinsics without an image size.
    pub fn new(
        config: RenderConfig,
        intrinsics: PinholeIntrinsics,
        target: LedTarget,
    ) -> Result<Self, RenderError> {
        if !intrinsics.is_valid() {
            return Err(RenderError::Intrinsics);
        }
        let size = intrinsics.image_size.ok_or(RenderError::NoImageSize)?;
        GrayImage::new(size.width, size.height, config.sensor.bit_depth)?;
        check(&config)?;
        let a = config.emitter.axis_in_object;
        let axis = Vector3::new(a[0], a[1], a[2]).normalize();
        let p = config.sensor.grey_level_distribution(config.sensor.background_e);
        let background = AliasTable::new(&p);
        let mut acc = 0.0;
        let background_median = p
            .iter()
            .position(|&q| {
                acc += q;
                acc >= 0.5
            })
            .unwrap_or(0) as u16;
        Ok(Self {
            config,
            intrinsics,
            target,
            width: size.width,
            height: size.height,
            background,
            background_median,
            axis,
        })
    }

    /// The settings.
    #[must_use]
    pub fn config(&self) -> &RenderConfig {
        &self.config
    }

    /// The aperture's area (m²).
    #[must_use]
    pub fn aperture_area_m2(&self) -> f64 {
        let d = self.config.optics.focal_length_m / self.config.optics.f_number;
        std::f64::consts::PI * d * d / 4.0
    }

    /// The pixel pitch (m), `f / fx`.
    #[must_use]
    pub fn pixel_pitch_m(&self) -> f64 {
        self.config.optics.focal_length_m / self.intrinsics.fx
    }

    /// The electron rate (e⁻/s) of LED `id` seen from `c_from_o`, 0 when it faces away or is
    /// behind the camera.
    #[must_use]
    pub fn electron_rate(&self, c_from_o: &Pose, id: u32) -> f64 {
        let Some(p_o) = self.target.point(id) else { return 0.0 };
        let p_c = c_from_o * p_o;
        let r = p_c.coords.norm();
        if !(p_c.z > 0.0 && r > 0.0) {
            return 0.0;
        }
        let e = &self.config.emitter;
        if let Some(d) = e.constant_budget_at_m {
            return e.intensity_photons_per_s_sr * self.aperture_area_m2() / (d * d)
                * self.config.sensor.quantum_efficiency;
        }
        let towards_camera = -p_c.coords / r;
        let cos_theta = (c_from_o.rotation * self.axis).dot(&towards_camera);
        if cos_theta <= 0.0 {
            return 0.0;
        }
        let cos_alpha = p_c.z / r;
        e.intensity_photons_per_s_sr
            * cos_theta.powf(e.pattern_exponent)
            * self.aperture_area_m2()
            * cos_alpha
            * cos_alpha.powf(self.config.optics.vignetting_exponent)
            / (r * r)
            * self.config.sensor.quantum_efficiency
    }

    /// The spot's width (px) at depth `z` (m): the PSF and the defocus blur circle.
    #[must_use]
    pub fn spot_sigma_px(&self, z: f64) -> f64 {
        let o = &self.config.optics;
        let defocus = o.focus_distance_m.map_or(0.0, |zf| {
            let f = o.focal_length_m;
            (f / o.f_number) * f * (zf - z).abs() / (z * (zf - f)) / self.pixel_pitch_m()
        });
        (o.psf_sigma_px * o.psf_sigma_px + defocus * defocus / 16.0).sqrt()
    }

    /// The image point of a camera-frame point, through the distortion; `None` behind.
    fn project(&self, p_c: &Vector3<f64>) -> Option<Point2<f64>> {
        if p_c.z <= 0.0 {
            return None;
        }
        let (x, y) = (p_c.x / p_c.z, p_c.y / p_c.z);
        let d = &self.config.optics.distortion;
        let (xd, yd) = if d.is_zero() { (x, y) } else { d.apply(x, y) };
        let k = &self.intrinsics;
        Some(Point2::new(k.fx * xd + k.cx, k.fy * yd + k.cy))
    }

    /// The expected image (no noise) of the exposure starting at `t0` (s), the camera's pose
    /// at time `t` being `c_from_o_at(t)`.
    #[must_use]
    pub fn render_mean(&self, c_from_o_at: &dyn Fn(f64) -> Pose, t0: f64) -> MeanImage {
        let (w, h) = (self.width as usize, self.height as usize);
        let mut signal = vec![0.0; w * h];
        let ex = &self.config.exposure;
        let fields: Vec<(f64, Option<usize>)> = match ex.interlace_offset_s {
            None => vec![(t0, None)],
            Some(dt) => vec![(t0, Some(0)), (t0 + dt, Some(1))],
        };
        let mut leds = Vec::with_capacity(self.target.len());
        let mut gx = Vec::new();
        let mut gy = Vec::new();
        for id in 0..self.target.len() as u32 {
            let Some(&p_o) = self.target.point(id) else { continue };
            let (mut e_sum, mut u_sum, mut v_sum, mut s_sum) = (0.0, 0.0, 0.0, 0.0);
            let mut window = (usize::MAX, usize::MAX, 0usize, 0usize);
            for &(start, parity) in &fields {
                let at = |s: f64| {
                    let t = c_from_o_at(start + s * ex.duration_s);
                    (t, self.project(&(t * p_o).coords))
                };
                // Sub-samples: enough that consecutive centres are within max_step_px.
                let probes: Vec<Option<Point2<f64>>> = (0..=8).map(|k| at(f64::from(k) / 8.0).1).collect();
                let path: f64 = probes
                    .windows(2)
                    .map(|p| match (p[0], p[1]) {
                        (Some(a), Some(b)) => (b - a).norm(),
                        _ => 0.0,
                    })
                    .sum();
                let n = ((path / ex.max_step_px).ceil() as usize).clamp(1, MAX_SUBSAMPLES);
                for k in 0..n {
                    let s = (k as f64 + 0.5) / n as f64;
                    let (pose, Some(uv)) = at(s) else { continue };
                    let electrons = self.electron_rate(&pose, id) * ex.duration_s / n as f64;
                    if electrons.is_nan() || electrons <= 0.0 {
                        continue;
                    }
                    let z = (pose * p_o).z;
                    let sigma = self.spot_sigma_px(z);
                    let inside = self.lay_spot(&mut signal, uv, sigma, electrons, parity, &mut gx, &mut gy);
                    if let Some((x0, y0, x1, y1)) = inside {
                        window = (window.0.min(x0), window.1.min(y0), window.2.max(x1), window.3.max(y1));
                        e_sum += electrons;
                        u_sum += electrons * uv.x;
                        v_sum += electrons * uv.y;
                        s_sum += electrons * sigma;
                    }
                }
            }
            let background = self.config.sensor.background_e;
            let peak = if e_sum > 0.0 {
                (window.1..window.3)
                    .flat_map(|y| (window.0..window.2).map(move |x| (x, y)))
                    .map(|(x, y)| signal[y * w + x])
                    .fold(0.0, f64::max)
            } else {
                0.0
            };
            leds.push(LedTruth {
                id,
                uv_px: (e_sum > 0.0).then(|| Point2::new(u_sum / e_sum, v_sum / e_sum)),
                electrons: e_sum,
                sigma_px: if e_sum > 0.0 { s_sum / e_sum } else { 0.0 },
                peak_e: peak + background,
                saturated: peak + background >= self.config.sensor.full_well_e,
            });
        }
        for d in &self.config.distractors {
            self.lay_spot(
                &mut signal,
                Point2::new(d.uv_px[0], d.uv_px[1]),
                d.sigma_px,
                d.electrons,
                None,
                &mut gx,
                &mut gy,
            );
        }
        MeanImage { width: self.width, height: self.height, signal_e: signal, leds }
    }

    /// Adds a pixel-integrated Gaussian of `electrons` at `uv` (rows of `parity` only, if
    /// given); the pixel window it touched, if any.
    #[allow(clippy::too_many_arguments)]
    fn lay_spot(
        &self,
        signal: &mut [f64],
        uv: Point2<f64>,
        sigma: f64,
        electrons: f64,
        parity: Option<usize>,
        gx: &mut Vec<f64>,
        gy: &mut Vec<f64>,
    ) -> Option<(usize, usize, usize, usize)> {
        let (w, h) = (i64::from(self.width), i64::from(self.height));
        let reach = WINDOW_SIGMAS * sigma + 1.0;
        let x0 = ((uv.x - reach).floor() as i64).max(0);
        let x1 = ((uv.x + reach).ceil() as i64).min(w);
        let y0 = ((uv.y - reach).floor() as i64).max(0);
        let y1 = ((uv.y + reach).ceil() as i64).min(h);
        if x0 >= x1 || y0 >= y1 || !uv.x.is_finite() || !uv.y.is_finite() {
            return None;
        }
        gx.resize((x1 - x0) as usize, 0.0);
        gy.resize((y1 - y0) as usize, 0.0);
        psf::fractions(x0, uv.x, sigma, gx);
        psf::fractions(y0, uv.y, sigma, gy);
        for (j, &fy) in gy.iter().enumerate() {
            let y = y0 as usize + j;
            if parity.is_some_and(|p| y % 2 != p) {
                continue;
            }
            let row = &mut signal[y * self.width as usize + x0 as usize..][..gx.len()];
            let scale = electrons * fy;
            for (s, &fx) in row.iter_mut().zip(gx.iter()) {
                *s += scale * fx;
            }
        }
        Some((x0 as usize, y0 as usize, x1 as usize, y1 as usize))
    }

    /// As [`Renderer::render`], with noise only in windows of half-size `radius_px` around each
    /// LED's image (and each distractor); every other pixel is the background's median grey
    /// level. Inside the windows the pixels are those of [`Renderer::render`]; a detector
    /// tracking the LEDs within the windows sees the same image, at a fraction of the cost
    /// (what a study of thousands of frames needs).
    pub fn render_windows<R: Rng + ?Sized>(
        &self,
        c_from_o_at: &dyn Fn(f64) -> Pose,
        t0: f64,
        radius_px: f64,
        rng: &mut R,
    ) -> Rendered {
        let mean = self.render_mean(c_from_o_at, t0);
        let sensor = &self.config.sensor;
        let mut image = GrayImage::from_pixels(
            self.width,
            self.height,
            sensor.bit_depth,
            vec![self.background_median; self.width as usize * self.height as usize],
        )
        .unwrap_or_else(|_| unreachable!("checked in Renderer::new"));
        let centres = mean
            .leds
            .iter()
            .filter_map(|l| l.uv_px)
            .chain(self.config.distractors.iter().map(|d| Point2::new(d.uv_px[0], d.uv_px[1])));
        let w = self.width as usize;
        let clamp = |v: f64, max: u32| v.clamp(0.0, f64::from(max)) as usize;
        let windows: Vec<(usize, usize, usize, usize)> = centres
            .map(|c| {
                (
                    clamp((c.x - radius_px).floor(), self.width),
                    clamp((c.y - radius_px).floor(), self.height),
                    clamp((c.x + radius_px).ceil(), self.width),
                    clamp((c.y + radius_px).ceil(), self.height),
                )
            })
            .collect();
        let pixels = image.pixels_mut();
        for (k, &(x0, y0, x1, y1)) in windows.iter().enumerate() {
            for y in y0..y1 {
                for x in x0..x1 {
                    // A pixel an earlier window covered is drawn once.
                    if windows[..k]
                        .iter()
                        .any(|&(a0, b0, a1, b1)| (a0..a1).contains(&x) && (b0..b1).contains(&y))
                    {
                        continue;
                    }
                    let i = y * w + x;
                    pixels[i] = self.pixel(mean.signal_e[i], rng);
                }
            }
        }
        Rendered { image, leds: mean.leds }
    }

    /// One pixel's grey level for `signal_e` expected signal electrons: from the background's
    /// table when there is no signal (below 1e-6 e⁻ a pixel's signal changes its grey level with
    /// probability < 1e-6), else through the sensor's pipeline.
    fn pixel<R: Rng + ?Sized>(&self, signal_e: f64, rng: &mut R) -> u16 {
        let sensor = &self.config.sensor;
        if signal_e < 1e-6 {
            self.background.sample(rng)
        } else {
            sensor.sample(signal_e + sensor.background_e, rng)
        }
    }

    /// A noisy image of the exposure starting at `t0` (s), the camera's pose at time `t` being
    /// `c_from_o_at(t)`.
    pub fn render<R: Rng + ?Sized>(
        &self,
        c_from_o_at: &dyn Fn(f64) -> Pose,
        t0: f64,
        rng: &mut R,
    ) -> Rendered {
        let mean = self.render_mean(c_from_o_at, t0);
        let sensor = &self.config.sensor;
        let mut image = GrayImage::new(self.width, self.height, sensor.bit_depth)
            .unwrap_or_else(|_| unreachable!("checked in Renderer::new"));
        for (out, &s) in image.pixels_mut().iter_mut().zip(&mean.signal_e) {
            // Below 1e-6 e⁻ a pixel's signal changes its grey level with probability < 1e-6.
            *out = if s < 1e-6 {
                self.background.sample(rng)
            } else {
                sensor.sample(s + sensor.background_e, rng)
            };
        }
        Rendered { image, leds: mean.leds }
    }
}

fn check(c: &RenderConfig) -> Result<(), RenderError> {
    let setting = |field, value: f64, expected| RenderError::Setting { field, value, expected };
    let e = &c.emitter;
    if !(e.intensity_photons_per_s_sr >= 0.0 && e.intensity_photons_per_s_sr <= 1e22) {
        return Err(setting("emitter.intensity_photons_per_s_sr", e.intensity_photons_per_s_sr, "0 to 1e22"));
    }
    if !(e.pattern_exponent >= 0.0 && e.pattern_exponent <= 1e3) {
        return Err(setting("emitter.pattern_exponent", e.pattern_exponent, "0 to 1000"));
    }
    if let Some(d) = e.constant_budget_at_m
        && !(d > 0.0 && d <= 1e6)
    {
        return Err(setting("emitter.constant_budget_at_m", d, "above 0, at most 1e6 m"));
    }
    let axis = Vector3::new(e.axis_in_object[0], e.axis_in_object[1], e.axis_in_object[2]);
    if !(axis.iter().all(|v| v.is_finite()) && axis.norm() > 1e-9) {
        return Err(setting("emitter.axis_in_object", axis.norm(), "a finite non-zero vector"));
    }
    let o = &c.optics;
    if !(o.focal_length_m > 0.0 && o.focal_length_m <= 10.0) {
        return Err(setting("optics.focal_length_m", o.focal_length_m, "above 0, at most 10 m"));
    }
    if !(o.f_number >= 0.5 && o.f_number <= 1e3) {
        return Err(setting("optics.f_number", o.f_number, "0.5 to 1000"));
    }
    if !(o.psf_sigma_px >= 0.1 && o.psf_sigma_px <= 100.0) {
        return Err(setting("optics.psf_sigma_px", o.psf_sigma_px, "0.1 to 100 px"));
    }
    if let Some(z) = o.focus_distance_m
        && !(z > o.focal_length_m && z <= 1e6)
    {
        return Err(setting("optics.focus_distance_m", z, "beyond the focal length, at most 1e6 m"));
    }
    let d = &o.distortion;
    if !d.k.iter().chain(&d.p).chain(&d.k_den).all(|v| v.is_finite()) {
        return Err(setting("optics.distortion", f64::NAN, "finite coefficients"));
    }
    if !(o.vignetting_exponent >= 0.0 && o.vignetting_exponent <= 100.0) {
        return Err(setting("optics.vignetting_exponent", o.vignetting_exponent, "0 to 100"));
    }
    let x = &c.exposure;
    if !(x.duration_s > 0.0 && x.duration_s <= 10.0) {
        return Err(setting("exposure.duration_s", x.duration_s, "above 0, at most 10 s"));
    }
    if let Some(dt) = x.interlace_offset_s
        && (dt.is_nan() || dt.abs() > 10.0)
    {
        return Err(setting("exposure.interlace_offset_s", dt, "at most 10 s either way"));
    }
    if !(x.max_step_px >= 0.01 && x.max_step_px <= 10.0) {
        return Err(setting("exposure.max_step_px", x.max_step_px, "0.01 to 10 px"));
    }
    c.sensor.check()?;
    for d in &c.distractors {
        if !(d.uv_px.iter().all(|v| v.is_finite()) && d.electrons >= 0.0 && d.electrons <= 1e12) {
            return Err(setting("distractors.electrons", d.electrons, "0 to 1e12 at a finite position"));
        }
        if !(d.sigma_px >= 0.1 && d.sigma_px <= 100.0) {
            return Err(setting("distractors.sigma_px", d.sigma_px, "0.1 to 100 px"));
        }
    }
    Ok(())
}
