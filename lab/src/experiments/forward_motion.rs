//! `pbvs experiment forward-motion`: is the 3-D sensor noisier when the camera moves towards the
//! target (the paper's experiment 2) than away from it (experiment 1), and which mechanism makes
//! it so?
//!
//! Both experiments run under the same sensor model over many seeds. For each run the residual of
//! the estimate against the truth at the control instant, `r_k = ẑ_k − z_k` (the target's depth
//! `Z` and each component of the orientation feature `y`), less the mean over the runs of its
//! configuration and experiment (what every run shares: the error of a lag or a filter, with its
//! onset when the motion starts), is detrended by a centred 9-sample moving average, which
//! removes what is left of slow errors, and its RMS over the fast first part of the motion
//! ([`EARLY_WINDOW`]) is that run's noise. Per
//! experiment: the mean over seeds with a 95 % interval; the ratio exp 2 / exp 1 with its
//! interval (delta method on the log). Pixel noise alone already gives a ratio above 1, because
//! experiment 2 starts far (depth noise ∝ Z², orientation ∝ Z); a mechanism reproduces the
//! *dynamic* effect the paper describes when it raises the ratio above that geometric one: the
//! excess `ratio / ratio(pixel noise alone)`. The method is written out in
//! `docs/forward-motion-method.md`.
//!
//! The result is typed ([`Study`], [`Verdict`]); the report's prose is rendered from it
//! ([`Verdict::text`]), each sentence from the numbers it states.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use pbvs_control::{Episode, StopRule};
use pbvs_core::{PbvsState, Pose};

use crate::imaging::ImageSensorConfig;
use crate::{EstimatorKind, FilterKind, Scenario, SensorConfig, SensorKind};

use super::parallel_map;
use crate::stats::mean_ci95;

/// First and last (exclusive) iteration of the window the noise is measured over.
pub const EARLY_WINDOW: (usize, usize) = (4, 29);
/// Half-width of the detrending moving average (samples).
pub const DETREND_HALF_WIDTH: usize = 4;
/// The pixel-noise floor every configuration shares (px).
pub const FLOOR_PX: f64 = 0.2;

/// An estimate with its 95 % interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    /// The estimate.
    pub value: f64,
    /// Lower bound.
    pub low: f64,
    /// Upper bound.
    pub high: f64,
}

impl Interval {
    /// Whether the whole interval is above 1.
    #[must_use]
    pub fn above_one(&self) -> bool {
        self.low > 1.0
    }

    /// Whether the whole interval is below 1.
    #[must_use]
    pub fn below_one(&self) -> bool {
        self.high < 1.0
    }

    /// Whether the interval contains 1.
    #[must_use]
    pub fn contains_one(&self) -> bool {
        self.low <= 1.0 && self.high >= 1.0
    }

    /// `value (low–high)`, two decimals: how reports print it.
    #[must_use]
    pub fn text(&self) -> String {
        format!("{:.2} ({:.2}–{:.2})", self.value, self.low, self.high)
    }
}

/// A quantity whose noise is measured.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Quantity {
    /// The target's depth `Z` (m).
    Z,
    /// `y₁`, the first component of the orientation feature.
    Y1,
    /// `y₂`.
    Y2,
    /// `y₃`.
    Y3,
}

impl Quantity {
    /// Every quantity, in report order.
    pub const ALL: [Quantity; 4] = [Quantity::Z, Quantity::Y1, Quantity::Y2, Quantity::Y3];

    /// Its name in tables and files.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Z => "Z",
            Self::Y1 => "y1",
            Self::Y2 => "y2",
            Self::Y3 => "y3",
        }
    }

    /// Whether it is a component of `y`.
    #[must_use]
    pub fn is_orientation(self) -> bool {
        self != Self::Z
    }
}

/// A configuration of the study: what is switched on beside the pixel-noise floor.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Mechanism {
    /// Pixel noise alone: the geometric reference.
    PixelNoise,
    /// + 40 ms of latency.
    Latency,
    /// + 0–20 ms of jitter.
    Jitter,
    /// + a 40 ms exposure: the barycentre of the path, no extra noise.
    PlainSmear,
    /// + smear-dependent centroid noise, κ = 0.1 over a 40 ms exposure.
    SmearNoise,
    /// + interlaced fields 20 ms apart (20 ms exposure).
    Interlace,
    /// + threshold clipping of up to 30 % of a 40 ms smear at each end.
    Clipping,
    /// LM PnP instead of POSIT.
    Lm,
    /// The feature EKF instead of POSIT.
    Ekf,
    /// The iterated EKF instead of POSIT.
    Iekf,
    /// The unscented filter instead of POSIT.
    Ukf,
    /// POSIT with the CV Kalman filter.
    CvKalman,
    /// Every sensor mechanism together.
    All,
    /// Images: the floor of the image-level study — a short exposure (1 ms), in focus, the same
    /// photon budget at every distance (the electrons of 0.85 m), nothing saturated.
    ImageFloor,
    /// Images: + the photon budget falling with the square of the distance.
    PhotonBudget,
    /// Images: + a 40 ms exposure, the same electrons (a smeared spot).
    ImageSmear,
    /// Images: + a 40 ms exposure and the photon budget falling as 1/Z²: an LED of fixed
    /// intensity seen through the paper's 40 ms exposure.
    SmearBudget,
    /// Images: + defocus (f/1.4, focused at 0.706 m, where 0.5 m and 1.2 m — the experiments'
    /// ends — are equally out of focus), the same electrons.
    Defocus,
    /// Images: + two interlaced 20 ms fields 20 ms apart, the same electrons.
    ImageInterlace,
    /// Images: + LEDs bright enough to saturate (8× the floor's electrons).
    Saturation,
    /// Images: the inverse-square budget, 20 ms interlaced fields, defocus and saturating LEDs
    /// together.
    ImageAll,
}

/// Which sensor the study simulates.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Level {
    /// LED points from the projection with the point-level noise models.
    #[default]
    Points,
    /// Rendered images and the LED detector.
    Image,
}

impl Level {
    /// The configurations of this level, the floor first.
    #[must_use]
    pub fn mechanisms(self) -> &'static [Mechanism] {
        match self {
            Self::Points => &Mechanism::ALL,
            Self::Image => &Mechanism::IMAGE,
        }
    }

    /// `points` or `image`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Points => "points",
            Self::Image => "image",
        }
    }
}

/// The image floor's electrons per LED and exposure, at the budget's 0.85 m.
const IMAGE_FLOOR_ELECTRONS: f64 = 17_000.0;

impl Mechanism {
    /// The image-level configurations, in report order.
    pub const IMAGE: [Mechanism; 8] = [
        Mechanism::ImageFloor,
        Mechanism::PhotonBudget,
        Mechanism::ImageSmear,
        Mechanism::SmearBudget,
        Mechanism::Defocus,
        Mechanism::ImageInterlace,
        Mechanism::Saturation,
        Mechanism::ImageAll,
    ];

    /// Every configuration of the point level, in report order.
    pub const ALL: [Mechanism; 13] = [
        Mechanism::PixelNoise,
        Mechanism::Latency,
        Mechanism::Jitter,
        Mechanism::PlainSmear,
        Mechanism::SmearNoise,
        Mechanism::Interlace,
        Mechanism::Clipping,
        Mechanism::Lm,
        Mechanism::Ekf,
        Mechanism::Iekf,
        Mechanism::Ukf,
        Mechanism::CvKalman,
        Mechanism::All,
    ];

    /// The index of its random streams ([`seed_of`]'s `config`): its position in its level's
    /// list as first shipped, the configurations added since (the iterated and unscented
    /// filters) after all of those, so that adding one redraws no other.
    #[must_use]
    pub fn stream(self) -> usize {
        let added = |m: &Mechanism| matches!(m, Self::Iekf | Self::Ukf);
        let list: &[Mechanism] = if Self::IMAGE.contains(&self) { &Self::IMAGE } else { &Self::ALL };
        let position = list.iter().position(|m| *m == self).unwrap_or(0);
        let shipped = list.iter().filter(|m| !added(m)).count();
        match self {
            Self::Iekf => shipped,
            Self::Ukf => shipped + 1,
            _ => position - list[..position].iter().filter(|m| added(m)).count(),
        }
    }

    /// Its label in tables.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::PixelNoise => "pixel noise 0.2 px (alone)",
            Self::Latency => "+ latency 40 ms",
            Self::Jitter => "+ jitter 0–20 ms",
            Self::PlainSmear => "+ exposure 40 ms (plain smear)",
            Self::SmearNoise => "+ smear noise κ = 0.1, 40 ms",
            Self::Interlace => "+ interlaced fields, 20 ms",
            Self::Clipping => "+ threshold clipping 30 %, 40 ms",
            Self::Lm => "estimator lm",
            Self::Ekf => "estimator ekf",
            Self::Iekf => "estimator iekf",
            Self::Ukf => "estimator ukf",
            Self::CvKalman => "posit + cv-kalman",
            Self::All => "all: latency, jitter, smear noise, interlace, clipping",
            Self::ImageFloor => "images: 1 ms, in focus, constant budget (alone)",
            Self::PhotonBudget => "+ photon budget ∝ 1/Z²",
            Self::ImageSmear => "+ exposure 40 ms (smeared spots)",
            Self::SmearBudget => "+ exposure 40 ms and photon budget ∝ 1/Z²",
            Self::Defocus => "+ defocus (f/1.4, focus 0.71 m)",
            Self::ImageInterlace => "+ interlaced fields, 20 ms",
            Self::Saturation => "+ saturating LEDs (8× the electrons)",
            Self::ImageAll => "images, all: 1/Z², 20 ms fields, defocus, saturation",
        }
    }

    /// A single sensor mechanism on top of the floor (not an estimator, a filter, or all).
    #[must_use]
    pub fn is_single_sensor_mechanism(self) -> bool {
        matches!(
            self,
            Self::Latency
                | Self::Jitter
                | Self::PlainSmear
                | Self::SmearNoise
                | Self::Interlace
                | Self::Clipping
                | Self::PhotonBudget
                | Self::ImageSmear
                | Self::Defocus
                | Self::ImageInterlace
                | Self::Saturation
        )
    }

    /// Whether it adds centroid noise that grows with motion blur.
    #[must_use]
    pub fn blurs_centroids(self) -> bool {
        matches!(
            self,
            Self::SmearNoise
                | Self::Interlace
                | Self::Clipping
                | Self::All
                | Self::ImageSmear
                | Self::SmearBudget
                | Self::ImageInterlace
                | Self::ImageAll
        )
    }

    /// The image sensor of an image-level configuration (`None` at the point level). Each keeps
    /// the floor's electrons per LED unless its mechanism is the budget or saturation.
    #[must_use]
    pub fn image_setup(self) -> Option<ImageSensorConfig> {
        let mut c = ImageSensorConfig { windows_px: Some(20.0), ..ImageSensorConfig::default() };
        let r = &mut c.render;
        r.optics.psf_sigma_px = 1.0;
        r.exposure.duration_s = 0.001;
        r.emitter.constant_budget_at_m = Some(0.85);
        // I₀ giving the floor's electrons at 0.85 m in `exposure` with the f-number `n`:
        // N = I₀·π(f/2N)²·QE·t/d².
        let intensity = |exposure: f64, n: f64, electrons: f64| {
            let area = std::f64::consts::PI * (0.008 / n).powi(2) / 4.0;
            electrons * 0.85 * 0.85 / (area * 0.5 * exposure)
        };
        r.emitter.intensity_photons_per_s_sr = intensity(0.001, 4.0, IMAGE_FLOOR_ELECTRONS);
        // Equal blur circles at 0.5 m and 1.2 m: 1/Z_f = (1/0.5 + 1/1.2)/2.
        let focus = 2.0 / (1.0 / 0.5 + 1.0 / 1.2);
        match self {
            Self::ImageFloor => {}
            Self::PhotonBudget => r.emitter.constant_budget_at_m = None,
            Self::ImageSmear | Self::SmearBudget => {
                r.exposure.duration_s = 0.04;
                r.emitter.intensity_photons_per_s_sr = intensity(0.04, 4.0, IMAGE_FLOOR_ELECTRONS);
                if self == Self::SmearBudget {
                    r.emitter.constant_budget_at_m = None;
                }
            }
            Self::Defocus => {
                r.optics.focus_distance_m = Some(focus);
                r.optics.f_number = 1.4;
                r.emitter.intensity_photons_per_s_sr = intensity(0.001, 1.4, IMAGE_FLOOR_ELECTRONS);
            }
            Self::ImageInterlace => {
                r.exposure.duration_s = 0.02;
                r.exposure.interlace_offset_s = Some(0.02);
                r.emitter.intensity_photons_per_s_sr = intensity(0.02, 4.0, IMAGE_FLOOR_ELECTRONS);
            }
            Self::Saturation => {
                r.emitter.intensity_photons_per_s_sr = intensity(0.001, 4.0, 8.0 * IMAGE_FLOOR_ELECTRONS);
            }
            Self::ImageAll => {
                r.emitter.constant_budget_at_m = None;
                r.exposure.duration_s = 0.02;
                r.exposure.interlace_offset_s = Some(0.02);
                r.optics.focus_distance_m = Some(focus);
                r.optics.f_number = 1.4;
                r.emitter.intensity_photons_per_s_sr = intensity(0.02, 1.4, 4.0 * IMAGE_FLOOR_ELECTRONS);
            }
            _ => return None,
        }
        Some(c)
    }

    /// The sensor, estimator and filter of this configuration.
    #[must_use]
    pub fn setup(self) -> (SensorConfig, EstimatorKind, FilterKind) {
        let floor = SensorConfig { noise_px: FLOOR_PX, ..SensorConfig::default() };
        let posit = |sensor| (sensor, EstimatorKind::Posit, FilterKind::None);
        match self {
            Self::PixelNoise => posit(floor),
            Self::Latency => posit(SensorConfig { latency_ms: 40.0, ..floor }),
            Self::Jitter => posit(SensorConfig { jitter_ms: 20.0, ..floor }),
            Self::PlainSmear => posit(SensorConfig { exposure_ms: 40.0, ..floor }),
            Self::SmearNoise => posit(SensorConfig { exposure_ms: 40.0, smear_noise_per_px: 0.1, ..floor }),
            Self::Interlace => posit(SensorConfig { exposure_ms: 20.0, interlaced: true, ..floor }),
            Self::Clipping => posit(SensorConfig { exposure_ms: 40.0, threshold_clip: 0.3, ..floor }),
            Self::Lm => (floor, EstimatorKind::Lm, FilterKind::None),
            // The image level's sensor is set by image_setup; its estimator is POSIT.
            Self::ImageFloor
            | Self::PhotonBudget
            | Self::ImageSmear
            | Self::SmearBudget
            | Self::Defocus
            | Self::ImageInterlace
            | Self::Saturation
            | Self::ImageAll => posit(SensorConfig::default()),
            Self::Ekf => (floor, EstimatorKind::Ekf, FilterKind::None),
            Self::Iekf => (floor, EstimatorKind::Iekf, FilterKind::None),
            Self::Ukf => (floor, EstimatorKind::Ukf, FilterKind::None),
            Self::CvKalman => (floor, EstimatorKind::Posit, FilterKind::CvKalman),
            Self::All => posit(SensorConfig {
                latency_ms: 40.0,
                jitter_ms: 10.0,
                exposure_ms: 40.0,
                smear_noise_per_px: 0.1,
                interlaced: true,
                threshold_clip: 0.2,
                ..floor
            }),
        }
    }
}

/// The study's settings.
#[derive(Clone, Debug)]
pub struct Options {
    /// Runs per experiment and configuration.
    pub seeds: usize,
    /// Base seed: run `i` of configuration `c` and experiment `e` uses a seed derived from it.
    pub base_seed: u64,
    /// Iterations per run.
    pub iterations: usize,
    /// Worker threads.
    pub threads: usize,
    /// Points or images.
    pub level: Level,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            seeds: 200,
            base_seed: 1,
            iterations: 60,
            threads: super::available_threads(),
            level: Level::Points,
        }
    }
}

/// Mean noise of one quantity in one experiment, with the half-width of its 95 % interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Noise {
    /// Mean over seeds.
    pub mean: f64,
    /// 95 % half-width.
    pub ci: f64,
}

/// One configuration × quantity.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// The configuration.
    pub mechanism: Mechanism,
    /// `Z` (m) or `y1`–`y3`.
    pub quantity: Quantity,
    /// Experiment 1 (moving away).
    pub exp1: Noise,
    /// Experiment 2 (moving towards).
    pub exp2: Noise,
    /// exp 2 / exp 1 and its 95 % interval.
    pub ratio: Interval,
}

/// What one configuration does to the ratio exp 2 / exp 1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Finding {
    /// The configuration.
    pub mechanism: Mechanism,
    /// exp 2 / exp 1 in Z.
    pub ratio_z: Interval,
    /// The geometric mean over y's components of exp 2 / exp 1.
    pub ratio_y: Interval,
    /// `ratio_z` over the pixel-noise floor's (runs are independent: log-variances add).
    pub excess_z: Interval,
    /// `ratio_y` over the floor's.
    pub excess_y: Interval,
}

impl Finding {
    /// Significantly above geometry in both Z and y.
    #[must_use]
    pub fn above_geometry(&self) -> bool {
        self.excess_z.above_one() && self.excess_y.above_one()
    }

    /// Significantly below geometry in both Z and y: experiment 1 is the noisier one.
    #[must_use]
    pub fn below_geometry(&self) -> bool {
        self.excess_z.below_one() && self.excess_y.below_one()
    }

    /// Indistinguishable from the floor in both Z and y.
    #[must_use]
    pub fn neutral(&self) -> bool {
        self.excess_z.contains_one() && self.excess_y.contains_one()
    }
}

/// The facts of the motion the verdict's explanation rests on, measured on the example runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionFacts {
    /// Peak commanded |Ω| (°/s) and its iteration, experiment 1 then 2.
    pub peak_angular: [(f64, usize); 2],
    /// The target's depth at the start (m), experiment 1 then 2.
    pub start_depth_m: [f64; 2],
    /// The LEDs' mean image speed (px/s) at the start of [`EARLY_WINDOW`] and over it, experiment
    /// 1 then 2: what a long exposure smears.
    pub image_speed_px_s: [(f64, f64); 2],
}

/// The verdict, as numbers; [`Verdict::text`] renders it.
#[derive(Clone, Debug, PartialEq)]
pub struct Verdict {
    /// The configuration that is the geometric reference (pixel noise alone, or the image floor).
    pub floor: Mechanism,
    /// exp 2 / exp 1 with the floor alone, in Z and in y: geometry.
    pub geometric: (Interval, Interval),
    /// Every other configuration.
    pub findings: Vec<Finding>,
    /// The single sensor mechanism that raises the ratio most above geometry in both Z and y,
    /// if any does significantly.
    pub reproducing: Option<Mechanism>,
    /// The motion the explanation rests on.
    pub motion: MotionFacts,
}

/// The study's result.
#[derive(Clone, Debug)]
pub struct Study {
    /// Every configuration × quantity.
    pub rows: Vec<Row>,
    /// The verdict, computed from the rows.
    pub verdict: Verdict,
    /// Settings used.
    pub options: Options,
    /// Wall-clock time (s).
    pub seconds: f64,
    /// One run of each experiment under the all-mechanisms sensor, for the overlay figure:
    /// `(experiment, Z residual per iteration, y residual norm per iteration)`.
    pub example: Vec<(u8, Vec<f64>, Vec<f64>)>,
    /// At the image level: the detector's centroid noise against distance, exposure and image
    /// speed ([`centroid_noise`]); empty at the point level.
    pub centroid: Vec<CentroidRow>,
}

/// The detector's centroid error for one LED at one distance, exposure and image speed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CentroidRow {
    /// Distance on the optical axis (m).
    pub depth_m: f64,
    /// Exposure (ms).
    pub exposure_ms: f64,
    /// Image speed of the LED, along u (px/s).
    pub speed_px_s: f64,
    /// The streak's length (px).
    pub smear_px: f64,
    /// Expected electrons of the LED in the exposure.
    pub electrons: f64,
    /// RMS error along the motion (px), against the exposure's mean image point.
    pub along_px: f64,
    /// RMS error across it (px).
    pub across_px: f64,
}

/// The centroid noise of the image-level floor's LED (the inverse-square budget on: the
/// electrons fall as 1/Z²) over `frames` images per cell of distance × exposure × image speed,
/// each at a sub-pixel position of its own, detected in full frames of 160 × 120 px. As in the
/// study's smear configuration, a longer exposure keeps the 1 ms exposure's electrons (the LED
/// dimmed in proportion), so that the streak, not saturation, is what changes.
#[must_use]
pub fn centroid_noise(frames: usize, seed: u64) -> Vec<CentroidRow> {
    use pbvs_core::{
        LedTarget, PinholeIntrinsics,
        nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion},
    };
    use rand::SeedableRng;
    let k = PinholeIntrinsics::centred(800.0, 160, 120);
    let one = LedTarget::from_points(vec![Point3::origin()]);
    let base = Mechanism::PhotonBudget.image_setup().expect("an image configuration").render;
    let mut out = Vec::new();
    for &depth in &[0.5, 0.85, 1.2] {
        for &exposure_ms in &[1.0, 10.0, 40.0] {
            for &speed in &[0.0, 100.0, 300.0] {
                let mut config = base.clone();
                config.exposure.duration_s = exposure_ms * 1e-3;
                config.emitter.intensity_photons_per_s_sr *= 1.0 / exposure_ms;
                let Ok(r) = pbvs_imaging::Renderer::new(config.clone(), k, one.clone()) else { continue };
                let gain = config.sensor.gain();
                let Ok(mut detector) = pbvs_imaging::LedDetector::new(pbvs_imaging::DetectorConfig {
                    gain_dn_per_e: Some(gain),
                    ..pbvs_imaging::DetectorConfig::default()
                }) else {
                    continue;
                };
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(mix(seed
                    ^ (depth * 1e3) as u64
                    ^ (exposure_ms as u64) << 20
                    ^ (speed as u64) << 40));
                let (mut along, mut across, mut n, mut electrons) = (0.0, 0.0, 0usize, 0.0);
                for i in 0..frames {
                    // Lateral speed giving `speed` px/s at this depth; the streak centred on a
                    // sub-pixel offset of its own.
                    let v = speed * depth / k.fx;
                    let (dx, dy) = ((i % 10) as f64 / 10.0, (i / 10 % 10) as f64 / 10.0);
                    let x0 = dx * depth / k.fx - 0.5 * v * config.exposure.duration_s;
                    let y0 = dy * depth / k.fy;
                    let at = move |t: f64| {
                        Isometry3::from_parts(
                            Translation3::new(x0 + v * t, y0, depth),
                            UnitQuaternion::identity(),
                        )
                    };
                    let rendered = r.render(&at, 0.0, &mut rng);
                    let Some(truth) = rendered.leds[0].uv_px else { continue };
                    electrons = rendered.leds[0].electrons;
                    let Ok(d) = detector.detect(&rendered.image) else { continue };
                    let Some(b) = d.blobs.first() else { continue };
                    let e = b.uv_px - truth;
                    along += e.x * e.x;
                    across += e.y * e.y;
                    n += 1;
                }
                if n > 0 {
                    out.push(CentroidRow {
                        depth_m: depth,
                        exposure_ms,
                        speed_px_s: speed,
                        smear_px: speed * exposure_ms * 1e-3,
                        electrons,
                        along_px: (along / n as f64).sqrt(),
                        across_px: (across / n as f64).sqrt(),
                    });
                }
            }
        }
    }
    out
}

/// The centroid-noise table as text.
#[must_use]
pub fn centroid_table(rows: &[CentroidRow]) -> String {
    let mut out =
        String::from("depth m  exposure ms  speed px/s  smear px   electrons  RMS along px  RMS across px\n");
    for r in rows {
        let _ = writeln!(
            out,
            "{:>7.2}  {:>11.0}  {:>10.0}  {:>8.1}  {:>10.0}  {:>12.4}  {:>13.4}",
            r.depth_m, r.exposure_ms, r.speed_px_s, r.smear_px, r.electrons, r.along_px, r.across_px
        );
    }
    out
}

/// SplitMix64's finaliser: a bijection of `u64` that scatters neighbouring inputs.
#[must_use]
pub fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of run `run` of configuration `config`, experiment `experiment`: independent streams
/// for different base seeds (the base is mixed on its own first), the same whatever the thread
/// count.
#[must_use]
pub fn seed_of(base: u64, config: usize, experiment: u8, run: usize) -> u64 {
    mix(mix(base) ^ ((config as u64) << 40 | u64::from(experiment) << 32 | run as u64))
}

fn c_from_o_of(state: &PbvsState, cd_from_o: &Pose) -> Pose {
    let cd_from_c =
        Pose::from_parts(state.x.into(), pbvs_core::nalgebra::UnitQuaternion::from_matrix(&state.rotation));
    cd_from_c.inverse() * cd_from_o
}

/// Residuals `[Z, y1, y2, y3]` per iteration (NaN where the estimate failed).
fn residuals(episode: &Episode, cd_from_o: &Pose) -> Vec<[f64; 4]> {
    episode
        .steps
        .iter()
        .map(|s| match (&s.estimate, &s.estimated_state, &s.true_state) {
            (Some(e), Some(x), Some(t)) => {
                let truth = c_from_o_of(t, cd_from_o);
                [e.c_from_o.translation.z - truth.translation.z, x.y.x - t.y.x, x.y.y - t.y.y, x.y.z - t.y.z]
            }
            _ => [f64::NAN; 4],
        })
        .collect()
}

/// RMS of the detrended residual over [`EARLY_WINDOW`], per quantity.
#[must_use]
pub fn window_noise(r: &[[f64; 4]]) -> [f64; 4] {
    let mut out = [f64::NAN; 4];
    let (a, b) = EARLY_WINDOW;
    for (q, slot) in out.iter_mut().enumerate() {
        let (mut sum, mut n) = (0.0, 0.0);
        for k in a..b.min(r.len().saturating_sub(DETREND_HALF_WIDTH)) {
            let window = &r[k - DETREND_HALF_WIDTH..=k + DETREND_HALF_WIDTH];
            let trend = window.iter().map(|v| v[q]).sum::<f64>() / window.len() as f64;
            let d = r[k][q] - trend;
            if d.is_finite() {
                sum += d * d;
                n += 1.0;
            }
        }
        if n > 0.0 {
            *slot = (sum / n).sqrt();
        }
    }
    out
}

fn scenario(experiment: u8, mechanism: Mechanism, seed: u64, iterations: usize) -> Scenario {
    let mut s = if experiment == 1 { Scenario::experiment_1() } else { Scenario::experiment_2() };
    let (sensor, estimator, filter) = mechanism.setup();
    s.sensor = SensorConfig { seed, ..sensor };
    s.estimator.kind = estimator;
    s.filter.kind = filter;
    s.iterations = iterations;
    // The paper's loop acted on each pose as it came: the study measures its sensor in its loop.
    s.latency = crate::LatencyConfig::uncompensated();
    if let Some(image) = mechanism.image_setup() {
        s.sensor = SensorConfig { seed, model: SensorKind::Image, ..SensorConfig::default() };
        s.image = image;
    }
    s
}

/// # Panics
/// A study scenario that does not validate: a bug (they are the paper's experiments).
fn episode(experiment: u8, mechanism: Mechanism, seed: u64, iterations: usize) -> (Scenario, Episode) {
    let s = scenario(experiment, mechanism, seed, iterations);
    let episode = s.build().expect("the study's scenarios are valid").run(StopRule::iterations(iterations));
    (s, episode)
}

fn one_run(experiment: u8, mechanism: Mechanism, seed: u64, iterations: usize) -> Vec<[f64; 4]> {
    let (s, episode) = episode(experiment, mechanism, seed, iterations);
    residuals(&episode, &s.desired.to_pose())
}

/// The mean over runs of the residuals per iteration and quantity (NaN where no run has one).
#[must_use]
pub fn ensemble_mean(runs: &[&[[f64; 4]]]) -> Vec<[f64; 4]> {
    let len = runs.iter().map(|r| r.len()).max().unwrap_or(0);
    (0..len)
        .map(|k| {
            let mut out = [f64::NAN; 4];
            for (q, slot) in out.iter_mut().enumerate() {
                let values = runs.iter().filter_map(|r| r.get(k).map(|v| v[q])).filter(|v| v.is_finite());
                let (sum, n) = values.fold((0.0, 0.0), |(s, n), v| (s + v, n + 1.0));
                if n > 0.0 {
                    *slot = sum / n;
                }
            }
            out
        })
        .collect()
}

/// Each run's [`window_noise`] of its random part: the residual minus the mean over the runs of
/// its configuration and experiment, which is what every run shares — the deterministic error of
/// a lag or a filter, including its onset when the motion starts, which the moving average alone
/// leaves in the window.
fn random_part_noise(jobs: &[(usize, u8, usize)], runs: &[Vec<[f64; 4]>]) -> Vec<[f64; 4]> {
    let mut noises = vec![[f64::NAN; 4]; jobs.len()];
    let mut groups: Vec<(usize, u8)> = jobs.iter().map(|&(c, e, _)| (c, e)).collect();
    groups.sort_unstable();
    groups.dedup();
    for (c, e) in groups {
        let members: Vec<usize> = (0..jobs.len()).filter(|&j| jobs[j].0 == c && jobs[j].1 == e).collect();
        let mean = ensemble_mean(&members.iter().map(|&j| runs[j].as_slice()).collect::<Vec<_>>());
        // A deviation from a mean that includes it is smaller by √((n − 1)/n) on average.
        let n = members.len() as f64;
        let unbias = if n > 1.0 { (n / (n - 1.0)).sqrt() } else { f64::NAN };
        for j in members {
            let random: Vec<[f64; 4]> = runs[j]
                .iter()
                .zip(&mean)
                .map(|(r, m)| std::array::from_fn(|q| (r[q] - m[q]) * unbias))
                .collect();
            noises[j] = window_noise(&random);
        }
    }
    noises
}

/// The true image points' speed (px/s), the mean over the LEDs, per iteration of
/// [`EARLY_WINDOW`]: the true poses one period apart.
fn early_image_speeds(episode: &Episode, s: &Scenario) -> Vec<f64> {
    let (k, target, cd_from_o) = (s.intrinsics(), s.target_model(), s.desired.to_pose());
    let image = |state: &PbvsState| -> Vec<pbvs_core::nalgebra::Point2<f64>> {
        let c_from_o = c_from_o_of(state, &cd_from_o);
        target.points_in_object().iter().filter_map(|p| k.project(&(c_from_o * p))).collect()
    };
    let states: Vec<&PbvsState> = episode.true_states().collect();
    let (a, b) = EARLY_WINDOW;
    states
        .get(a..=b.min(states.len().saturating_sub(1)))
        .unwrap_or(&[])
        .windows(2)
        .map(|pair| {
            let (p, q) = (image(pair[0]), image(pair[1]));
            let speeds: Vec<f64> = p.iter().zip(&q).map(|(p, q)| (q - p).norm() / episode.dt_secs).collect();
            speeds.iter().sum::<f64>() / speeds.len() as f64
        })
        .collect()
}

/// The fewest iterations a study accepts: the noise window plus the detrending half-width.
pub const MIN_ITERATIONS: usize = EARLY_WINDOW.1 + DETREND_HALF_WIDTH;

/// Runs the study.
///
/// # Panics
/// `options.iterations` below [`MIN_ITERATIONS`] (the CLI refuses it).
#[must_use]
pub fn run(options: &Options, progress: impl Fn(usize, usize) + Sync) -> Study {
    assert!(options.iterations >= MIN_ITERATIONS, "too few iterations for the window");
    let start = std::time::Instant::now();
    let configs = options.level.mechanisms();
    let jobs: Vec<(usize, u8, usize)> = (0..configs.len())
        .flat_map(|c| [1u8, 2].into_iter().flat_map(move |e| (0..options.seeds).map(move |i| (c, e, i))))
        .collect();
    let total = jobs.len();
    let residual_runs = parallel_map(
        &jobs,
        options.threads,
        |&(c, e, i)| {
            let stream = configs[c].stream();
            one_run(e, configs[c], seed_of(options.base_seed, stream, e, i), options.iterations)
        },
        |done| progress(done, total),
    );
    let noises = random_part_noise(&jobs, &residual_runs);
    let mut rows = Vec::new();
    for (c, &mechanism) in configs.iter().enumerate() {
        for (q, &quantity) in Quantity::ALL.iter().enumerate() {
            let pick = |e: u8| -> Vec<f64> {
                jobs.iter()
                    .zip(&noises)
                    .filter(|((jc, je, _), n)| *jc == c && *je == e && n[q].is_finite())
                    .map(|(_, n)| n[q])
                    .collect()
            };
            let (m1, h1) = mean_ci95(&pick(1));
            let (m2, h2) = mean_ci95(&pick(2));
            let ratio = m2 / m1;
            let se = ((h1 / 1.96 / m1).powi(2) + (h2 / 1.96 / m2).powi(2)).sqrt();
            rows.push(Row {
                mechanism,
                quantity,
                exp1: Noise { mean: m1, ci: h1 },
                exp2: Noise { mean: m2, ci: h2 },
                ratio: Interval {
                    value: ratio,
                    low: ratio * (-1.96 * se).exp(),
                    high: ratio * (1.96 * se).exp(),
                },
            });
        }
    }
    let all = configs.len() - 1;
    let mut example = Vec::new();
    let mut motion = MotionFacts {
        peak_angular: [(0.0, 0); 2],
        start_depth_m: [0.0; 2],
        image_speed_px_s: [(0.0, 0.0); 2],
    };
    for e in [1u8, 2] {
        let stream = configs[all].stream();
        let (s, run) = episode(e, configs[all], seed_of(options.base_seed, stream, e, 0), options.iterations);
        let r = residuals(&run, &s.desired.to_pose());
        example.push((
            e,
            r.iter().map(|v| v[0]).collect(),
            r.iter().map(|v| (v[1] * v[1] + v[2] * v[2] + v[3] * v[3]).sqrt()).collect(),
        ));
        let peak = run
            .steps
            .iter()
            .map(|st| (st.twist.angular.norm().to_degrees(), st.k))
            .fold((0.0, 0), |best, x| if x.0 > best.0 { x } else { best });
        motion.peak_angular[usize::from(e - 1)] = peak;
        motion.start_depth_m[usize::from(e - 1)] = s.initial.z_m;
        let speeds = early_image_speeds(&run, &s);
        motion.image_speed_px_s[usize::from(e - 1)] =
            (speeds.first().copied().unwrap_or(f64::NAN), speeds.iter().sum::<f64>() / speeds.len() as f64);
    }
    let verdict = verdict(&rows, configs, motion);
    let centroid =
        if options.level == Level::Image { centroid_noise(100, options.base_seed) } else { Vec::new() };
    Study {
        centroid,
        rows,
        verdict,
        options: options.clone(),
        seconds: start.elapsed().as_secs_f64(),
        example,
    }
}

/// exp 2 / exp 1 of one configuration: in Z, and the geometric mean over y's components.
fn ratios(rows: &[Row], mechanism: Mechanism) -> (Interval, Interval) {
    let nan = Interval { value: f64::NAN, low: f64::NAN, high: f64::NAN };
    let z =
        rows.iter().find(|r| r.mechanism == mechanism && r.quantity == Quantity::Z).map_or(nan, |r| r.ratio);
    let ys: Vec<&Row> =
        rows.iter().filter(|r| r.mechanism == mechanism && r.quantity.is_orientation()).collect();
    let g =
        |f: fn(&Interval) -> f64| (ys.iter().map(|r| f(&r.ratio).ln()).sum::<f64>() / ys.len() as f64).exp();
    (z, Interval { value: g(|i| i.value), low: g(|i| i.low), high: g(|i| i.high) })
}

/// `r / floor` with the interval of independent estimates (log-variances add).
fn excess(r: Interval, floor: Interval) -> Interval {
    let se = |x: Interval| (x.high / x.low).ln() / (2.0 * 1.96);
    let e = r.value / floor.value;
    let s = (se(r).powi(2) + se(floor).powi(2)).sqrt();
    Interval { value: e, low: e * (-1.96 * s).exp(), high: e * (1.96 * s).exp() }
}

/// The verdict from the rows: the geometric ratio of pixel noise alone, each configuration's
/// excess over it, and the single sensor mechanism that raises it most in both Z and y.
#[must_use]
pub fn verdict(rows: &[Row], configs: &[Mechanism], motion: MotionFacts) -> Verdict {
    let floor = configs[0];
    let geometric = ratios(rows, floor);
    let findings: Vec<Finding> = configs[1..]
        .iter()
        .map(|&mechanism| {
            let (ratio_z, ratio_y) = ratios(rows, mechanism);
            Finding {
                mechanism,
                ratio_z,
                ratio_y,
                excess_z: excess(ratio_z, geometric.0),
                excess_y: excess(ratio_y, geometric.1),
            }
        })
        .collect();
    let reproducing = findings
        .iter()
        .filter(|f| f.mechanism.is_single_sensor_mechanism() && f.above_geometry())
        .max_by(|a, b| {
            a.excess_z.value.min(a.excess_y.value).total_cmp(&b.excess_z.value.min(b.excess_y.value))
        })
        .map(|f| f.mechanism);
    Verdict { floor, geometric, findings, reproducing, motion }
}

impl Verdict {
    /// The finding of one configuration.
    #[must_use]
    pub fn finding(&self, mechanism: Mechanism) -> Option<&Finding> {
        self.findings.iter().find(|f| f.mechanism == mechanism)
    }

    /// The verdict in words: each sentence states the numbers it rests on, and is printed only
    /// when they hold.
    #[must_use]
    pub fn text(&self) -> String {
        let mut text = String::new();
        let (z0, y0) = self.geometric;
        let [d1, d2] = self.motion.start_depth_m;
        let _ = writeln!(
            text,
            "With {}, experiment 2's early noise is {}× experiment 1's in Z and {}× in y \
             (95 % intervals): {}; experiment 2 starts at {d2:.2} m and experiment 1 at {d1:.2} m, and \
             depth noise grows as Z², orientation noise as Z.",
            if self.floor == Mechanism::PixelNoise {
                "pixel noise alone".to_owned()
            } else {
                format!("the image floor alone ({})", self.floor.name())
            },
            z0.text(),
            y0.text(),
            if z0.above_one() {
                "geometry alone makes its start noisier"
            } else {
                "no significant difference"
            },
        );
        let describe = |f: &Finding| {
            format!(
                "exp 2 / exp 1 = {} in Z and {} in y, {}× and {}× the geometric ratio",
                f.ratio_z.text(),
                f.ratio_y.text(),
                f.excess_z.text(),
                f.excess_y.text()
            )
        };
        match self.reproducing.and_then(|m| self.finding(m)) {
            None => {
                let _ = writeln!(
                    text,
                    "No single sensor mechanism raises the ratio significantly above that geometric one in \
                     both Z and y: in this simulation the paper's forward-motion disturbance is not \
                     reproduced beyond geometry by any one of them."
                );
            }
            Some(best) => {
                let _ = writeln!(
                    text,
                    "Of the sensor mechanisms switched on one at a time, **{}** raises it most, significantly \
                     in both Z and y: {}.",
                    best.mechanism.name(),
                    describe(best)
                );
                let [(w1, k1), (w2, k2)] = self.motion.peak_angular;
                if best.mechanism.blurs_centroids() && k1 < EARLY_WINDOW.1 && k2 < EARLY_WINDOW.1 && d2 > d1 {
                    let _ = writeln!(
                        text,
                        "It adds centroid noise that grows with motion blur. The camera turns fastest at the \
                         start of each run (peak |Ω| {w1:.1}°/s at iteration {k1} in experiment 1, {w2:.1}°/s \
                         at {k2} in experiment 2), and only experiment 2 is far from the target then \
                         ({d2:.2} m against {d1:.2} m), where the same centroid noise costs more depth (∝ Z²) \
                         and orientation (∝ Z)."
                    );
                }
                let others: Vec<String> = self
                    .findings
                    .iter()
                    .filter(|f| {
                        f.mechanism != best.mechanism
                            && f.mechanism.is_single_sensor_mechanism()
                            && f.above_geometry()
                    })
                    .map(|f| format!("{} ({})", f.mechanism.name(), describe(f)))
                    .collect();
                if !others.is_empty() {
                    let _ = writeln!(text, "Also significant alone: {}.", others.join("; "));
                }
            }
        }
        if let Some(plain) = self.finding(Mechanism::PlainSmear)
            && plain.neutral()
        {
            let _ = writeln!(
                text,
                "A plain smear (the barycentre of the path, no extra noise) only delays the image by half an \
                 exposure: its excess, {}× in Z and {}× in y, contains 1.",
                plain.excess_z.text(),
                plain.excess_y.text()
            );
        }
        if let (Some(smear), Some(exposure)) = (
            self.finding(Mechanism::ImageSmear),
            Mechanism::ImageSmear.image_setup().map(|c| c.render.exposure.duration_s),
        ) && self.motion.image_speed_px_s.iter().all(|(a, b)| a.is_finite() && b.is_finite())
        {
            let [(a1, m1), (a2, m2)] = self.motion.image_speed_px_s;
            let ms = exposure * 1e3;
            let _ = write!(
                text,
                "A {ms:.0} ms exposure streaks each LED by its image speed: at the window's start the LEDs \
                 move {a1:.0} px/s in experiment 1 and {a2:.0} px/s in experiment 2 ({:.1} and {:.1} px \
                 per exposure), over the window {m1:.0} and {m2:.0} px/s ({:.1} and {:.1} px); the smear's \
                 excess over geometry is {}× in Z and {}× in y",
                a1 * exposure,
                a2 * exposure,
                m1 * exposure,
                m2 * exposure,
                smear.excess_z.text(),
                smear.excess_y.text()
            );
            if a1 > m1 && a2 > m2 && d2 > d1 {
                let _ = write!(
                    text,
                    ". The streaks are longest at the start, where only experiment 2 is far ({d2:.2} m \
                     against {d1:.2} m at iteration 0)"
                );
            }
            let _ = writeln!(text, ".");
        }
        let mut compound_stated = false;
        if let (Some(both), Some(smear), Some(budget)) = (
            self.finding(Mechanism::SmearBudget),
            self.finding(Mechanism::ImageSmear),
            self.finding(Mechanism::PhotonBudget),
        ) {
            let product_z = smear.excess_z.value * budget.excess_z.value;
            let product_y = smear.excess_y.value * budget.excess_y.value;
            if both.excess_z.low > product_z && both.excess_y.low > product_y {
                let _ = writeln!(
                    text,
                    "The two compound: with the 40 ms exposure and the inverse-square budget together (an \
                     LED of fixed intensity, as the paper's camera saw it), the excess is {}× in Z and {}× \
                     in y, above the product of the two alone ({product_z:.2}× and {product_y:.2}×): a \
                     streak spreads the far LED's fewer electrons over more pixels, each with its own read \
                     and background noise.",
                    both.excess_z.text(),
                    both.excess_y.text()
                );
                compound_stated = true;
            }
        }
        for f in self.findings.iter().filter(|f| {
            !f.mechanism.is_single_sensor_mechanism()
                && f.above_geometry()
                && !(compound_stated && f.mechanism == Mechanism::SmearBudget)
        }) {
            let _ = writeln!(
                text,
                "Also above geometry in both Z and y: {}: {}.",
                f.mechanism.name(),
                describe(f)
            );
        }
        let below: Vec<String> = self
            .findings
            .iter()
            .filter(|f| f.below_geometry())
            .map(|f| format!("{} ({})", f.mechanism.name(), describe(f)))
            .collect();
        if !below.is_empty() {
            let _ = writeln!(
                text,
                "Below geometry in both Z and y, that is making experiment 1 (moving away) the noisier: {}.",
                below.join("; ")
            );
        }
        let neutral: Vec<&str> =
            self.findings.iter().filter(|f| f.neutral()).map(|f| f.mechanism.name()).collect();
        if !neutral.is_empty() {
            let _ = writeln!(
                text,
                "Indistinguishable from the floor alone (the excess interval contains 1 in Z and y): {}.",
                neutral.join("; ")
            );
        }
        text
    }
}

/// The table: one line per configuration × quantity.
#[must_use]
pub fn table(study: &Study) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<54} {:<3} {:>22} {:>22} {:>22}",
        "configuration", "", "exp 1 (away) ±95 %", "exp 2 (towards) ±95 %", "exp 2 / exp 1 (95 %)"
    );
    for r in &study.rows {
        let scale = 1e3; // mm for Z, 1e-3 for y
        let unit = if r.quantity == Quantity::Z { "mm" } else { "e-3" };
        let _ = writeln!(
            out,
            "{:<54} {:<3} {:>14.3} ± {:<5.3} {:>14.3} ± {:<5.3} {:>8.2} ({:.2}–{:.2}) {unit}",
            r.mechanism.name(),
            r.quantity.name(),
            r.exp1.mean * scale,
            r.exp1.ci * scale,
            r.exp2.mean * scale,
            r.exp2.ci * scale,
            r.ratio.value,
            r.ratio.low,
            r.ratio.high
        );
    }
    out
}

/// Checks `out`, runs the study and writes its report there ([`run`], then [`write()`]).
///
/// # Errors
/// `out` is not a usable directory (checked before any run), or a file cannot be written.
pub fn study_into(
    options: &Options,
    out: &Path,
    command: &str,
    progress: impl Fn(usize, usize) + Sync,
) -> Result<(Study, Vec<PathBuf>), crate::plot::PlotError> {
    crate::output::check_dir(out).map_err(|e| crate::plot::PlotError::Backend {
        path: out.display().to_string(),
        message: e.to_string(),
    })?;
    let study = run(options, progress);
    let written = write(&study, out, command)?;
    Ok((study, written))
}

/// The files [`write()`] puts into its directory.
pub const FILES: [&str; 4] = ["overlay.png", "overlay.svg", "forward-motion.csv", "forward-motion.md"];

/// Writes `forward-motion.md`, `forward-motion.csv` and the overlay figure into `dir`, each
/// atomically.
///
/// # Errors
/// A file cannot be written.
pub fn write(study: &Study, dir: &Path, command: &str) -> Result<Vec<PathBuf>, crate::plot::PlotError> {
    use crate::plot::{Panel, PlotError, Series, draw};
    let io = |path: &Path, e: std::io::Error| PlotError::Backend {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let mut written = Vec::new();
    let series = |e: u8, values: &[f64], scale: f64| Series {
        label: if e == 1 { "exp 1 (moving away)".into() } else { "exp 2 (moving towards)".into() },
        points: values.iter().enumerate().map(|(k, v)| (k as f64, v * scale)).collect(),
    };
    let panels = vec![
        Panel {
            title: "Z: estimated − true depth (all mechanisms on)".into(),
            x_label: "iteration".into(),
            y_label: "error (mm)".into(),
            series: study.example.iter().map(|(e, z, _)| series(*e, z, 1e3)).collect(),
            equal_axes: false,
        },
        Panel {
            title: "y: ‖estimated − true‖ (all mechanisms on)".into(),
            x_label: "iteration".into(),
            y_label: "error (×1e-3)".into(),
            series: study.example.iter().map(|(e, _, y)| series(*e, y, 1e3)).collect(),
            equal_axes: false,
        },
    ];
    for ext in ["png", "svg"] {
        let path = dir.join(format!("overlay.{ext}"));
        draw(&path, "forward-motion study: experiments 1 and 2 overlaid (Figs 5, 8)", &panels)?;
        written.push(path);
    }
    let mut csv = String::from(
        "configuration,quantity,exp1_mean,exp1_ci95,exp2_mean,exp2_ci95,ratio,ratio_lo,ratio_hi\n",
    );
    for r in &study.rows {
        let _ = writeln!(
            csv,
            "{},{},{:e},{:e},{:e},{:e},{},{},{}",
            r.mechanism.name().replace(',', ";"),
            r.quantity.name(),
            r.exp1.mean,
            r.exp1.ci,
            r.exp2.mean,
            r.exp2.ci,
            r.ratio.value,
            r.ratio.low,
            r.ratio.high
        );
    }
    let path = dir.join("forward-motion.csv");
    crate::output::write(&path, csv.as_bytes()).map_err(|e| io(&path, e))?;
    written.push(path);
    let o = &study.options;
    let dt = Scenario::experiment_1().dt_secs;
    let md = format!(
        "# Forward-motion noise study\n\n`{command}` — {} runs per experiment and configuration, {} iterations, \
         base seed {}, {:.1} s on {} threads.\n\n\
         Noise: RMS over iterations {}–{} (t ≈ {:.2}–{:.2} s at T = {} ms, the fast start of the motion) of the \
         residual against the truth at the control instant, less the mean over the runs of its configuration and \
         experiment (what every run shares: a lag, a filter's bias, their onset), detrended by a centred \
         {}-sample moving average. Z in \
         mm, y in units of 1e-3. Intervals: 95 % (normal approximation over seeds; the ratio's by the delta \
         method on its logarithm).\n\n## Verdict\n\n{}\n## Table\n\n```text\n{}```\n\n{}\
         ![experiments 1 and 2 overlaid](overlay.png)\n\nThe numbers are also in `forward-motion.csv`.\n",
        o.seeds,
        o.iterations,
        o.base_seed,
        study.seconds,
        o.threads,
        EARLY_WINDOW.0,
        EARLY_WINDOW.1 - 1,
        EARLY_WINDOW.0 as f64 * dt,
        (EARLY_WINDOW.1 - 1) as f64 * dt,
        dt * 1e3,
        2 * DETREND_HALF_WIDTH + 1,
        study.verdict.text(),
        table(study),
        if study.centroid.is_empty() {
            String::new()
        } else {
            format!(
                "## The detector's centroid noise\n\nOne LED on the axis, the image floor's optics and sensor with the \
                 inverse-square budget, 100 frames per cell at sub-pixel positions of their own; the error is \
                 against the exposure's mean image point.\n\n```text\n{}```\n\n",
                centroid_table(&study.centroid)
            )
        }
    );
    let path = dir.join("forward-motion.md");
    crate::output::write(&path, md.as_bytes()).map_err(|e| io(&path, e))?;
    written.push(path);
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    /// Runs that share a deterministic error — a step when the motion starts, as the onset of a
    /// lag gives, 100σ high — plus independent white noise σ: the moving average alone counts
    /// the step as noise (it sits inside the window's first detrending spans); removing the
    /// ensemble mean first leaves the white noise, whose detrended RMS is σ·√(8/9).
    #[test]
    fn the_random_part_excludes_what_every_run_shares() {
        let sigma = 1e-4;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        // Box–Muller.
        let mut gauss = move || {
            let (u, v): (f64, f64) = (rng.random(), rng.random());
            sigma * (-2.0 * (1.0 - u).ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        };
        let jobs: Vec<(usize, u8, usize)> = (0..200).map(|i| (0, 1, i)).collect();
        let runs: Vec<Vec<[f64; 4]>> = jobs
            .iter()
            .map(|_| {
                (0..40)
                    .map(|k| {
                        let shared = if k >= 2 { -100.0 * sigma * (-0.05 * k as f64).exp() } else { 0.0 };
                        std::array::from_fn(|_| shared + gauss())
                    })
                    .collect()
            })
            .collect();
        let expected = sigma * (8.0f64 / 9.0).sqrt();
        let mean = |noises: &[[f64; 4]]| noises.iter().map(|n| n[0]).sum::<f64>() / noises.len() as f64;
        let moving_average_only: Vec<[f64; 4]> = runs.iter().map(|r| window_noise(r)).collect();
        assert!(mean(&moving_average_only) > 3.0 * expected, "{}", mean(&moving_average_only));
        let random = random_part_noise(&jobs, &runs);
        let m = mean(&random);
        assert!((m / expected - 1.0).abs() < 0.03, "{m} vs {expected}");
    }

    #[test]
    fn the_ensemble_mean_skips_failed_frames() {
        let a = [[1.0, f64::NAN, 2.0, 0.0]];
        let b = [[3.0, 5.0, f64::NAN, 0.0], [7.0, 7.0, 7.0, 7.0]];
        let m = ensemble_mean(&[&a, &b]);
        assert_eq!(m.len(), 2);
        assert_eq!(m[0], [2.0, 5.0, 2.0, 0.0]);
        assert_eq!(m[1], [7.0, 7.0, 7.0, 7.0]);
    }
}
