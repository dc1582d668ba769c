//! `pbvs evaluate`: replay recorded LED points through estimator × filter combinations.
//!
//! Each log's frames go, in order and with their own timestamps, through a fresh estimator and
//! filter; the logged commanded twists are the control input. Each combination is scored against
//! a [`Reference`]: the ground truth when the log has it, else the batch smoother's trajectory
//! (`pbvs_smoother`: every frame's pose from all the log's pixels under a constant-velocity
//! prior), reporting translation and rotation error (median, p95, max) and the estimation lag —
//! the time shift that best aligns the estimated with the reference translation. Always:
//! reprojection RMS, frames failed and why, compute time per frame (median, p99, wall clock of
//! estimate + filter). The smoother gets a row of its own, scored against the truth when there
//! is one.

use std::collections::BTreeMap;
use std::time::Instant;

use pbvs_core::{Pose, ProcessNoise, Twist, TwistHistory};
use pbvs_datasets::Episode;
use pbvs_estimators::PixelNoiseEstimate;
use pbvs_smoother::{Smoother, Trajectory, TwistFit, TwistVerdict};
use serde::Serialize;

use crate::{
    EstimatorConfig, EstimatorKind, FilterConfig, FilterKind, Kind,
    parts::{self, Labels, Sensing},
    stats::{ChiSquare, Stats},
};

/// What a log's estimates are scored against.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ReferenceKind {
    /// The log's ground truth.
    Truth,
    /// The batch smoother's trajectory.
    Smoother,
    /// Nothing: the log has no ground truth and the smoother gave no reference.
    None,
}

impl ReferenceKind {
    /// Its name in tables and files.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Truth => "truth",
            Self::Smoother => "smoother",
            Self::None => "none",
        }
    }
}

/// Where the pixel noise the estimators assume came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum NoiseSource {
    /// Given by the user.
    Given,
    /// The sensor noise of the scenario the log was recorded from (its metadata).
    Recorded,
    /// Estimated from the per-frame fits' residuals.
    Estimated,
}

/// The pixel noise (px) the estimators and filters are given for `log`, and where it came
/// from: `given`, else the recorded scenario's sensor noise, else the per-frame LM residuals
/// (`σ̂² = Σ‖r‖²/Σ(2m − 6)`, floored at the smoother's 1e-3 px), else the ideal-sensor default.
/// The factory's rule for an ideal sensor applies ([`crate::assumed_pixel_noise`]).
#[must_use]
pub fn pixel_noise_of(log: &Episode, given: Option<f64>) -> (f64, NoiseSource) {
    if let Some(sigma) = given {
        return (crate::scenario::assumed_pixel_noise(sigma), NoiseSource::Given);
    }
    let recorded = crate::record::recorded_scenario(log).map(|s| s.sensor.noise_px);
    if let Some(sigma) = recorded {
        return (crate::scenario::assumed_pixel_noise(sigma), NoiseSource::Recorded);
    }
    let estimate = match (log.intrinsics, &log.target) {
        (Some(k), Some(target)) => PixelNoiseEstimate::from_frames(&k, target, &log.observations),
        _ => PixelNoiseEstimate::default(),
    };
    // Floored as the smoother floors its own estimate: a noise-free log would give σ ≈ 0.
    let sigma = estimate.std_px().map(|s| s.max(pbvs_smoother::MIN_ESTIMATED_PIXEL_STD));
    (crate::scenario::assumed_pixel_noise(sigma.unwrap_or(0.0)), NoiseSource::Estimated)
}

/// The smoother's own uncertainty over a log's frames.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ReferenceStd {
    /// Translation (m).
    pub translation_m: Option<Stats>,
    /// Rotation (°).
    pub rotation_deg: Option<Stats>,
    /// The motion prior's density it kept ([`PRIOR_LADDER_WITH_TWISTS`]).
    pub prior_q: f64,
}

impl Reference {
    /// The smoother's uncertainty, when it ran.
    #[must_use]
    pub fn smoother_std(&self) -> Option<ReferenceStd> {
        let t = self.smoothed.as_ref()?;
        Some(ReferenceStd {
            translation_m: Stats::of(t.frames.iter().filter_map(|f| f.translation_std_m).collect()),
            rotation_deg: Stats::of(
                t.frames.iter().filter_map(|f| f.rotation_std_rad.map(f64::to_degrees)).collect(),
            ),
            prior_q: self.prior_q.unwrap_or(f64::NAN),
        })
    }
}

/// One log × estimator × filter.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EvaluationRow {
    /// The log's name.
    pub log: String,
    /// Estimator.
    pub estimator: String,
    /// Filter.
    pub filter: String,
    /// What the errors and the lag are measured against: `truth`, `smoother` or `none`.
    pub reference: ReferenceKind,
    /// The pixel noise the estimators assumed (px), and where it came from.
    pub pixel_noise_px: f64,
    /// Where `pixel_noise_px` came from.
    pub pixel_noise_source: NoiseSource,
    /// Frames in the log.
    pub frames: usize,
    /// Frames with an estimate.
    pub estimated: usize,
    /// Translation error against the reference (m).
    pub translation_error_m: Option<Stats>,
    /// Rotation error against the reference (degrees).
    pub rotation_error_deg: Option<Stats>,
    /// Reprojection RMS of the estimates (px).
    pub reprojection_rms_px: Option<Stats>,
    /// Failed frames by error kind (the estimator's `kind()`, or `filter.` and the filter's).
    pub failures: BTreeMap<String, usize>,
    /// Compute time of estimate + filter per frame (µs).
    pub time_us: Option<Stats>,
    /// Shift (ms) that best aligns the estimated translation with the reference (positive: behind).
    pub lag_ms: Option<f64>,
    /// When scored against the smoother (and in the smoother's own row): its own uncertainty per
    /// frame, the RMS radius of its translation (m) and rotation (°) covariance. Differences
    /// between rows below it are not resolved by this reference.
    pub reference_std: Option<ReferenceStd>,
    /// The filter's NIS over the log (the last stage that reports one), when it has any.
    pub nis: Option<ChiSquare>,
    /// The estimates' NEES against the ground truth, for those with a covariance.
    pub nees: Option<ChiSquare>,
    /// `(time since the first frame (s), translation error (m), rotation error (°))` of every
    /// frame with a reference pose (NaN errors where the estimate failed), for `--plot`.
    #[serde(skip)]
    pub errors_over_time: Vec<(f64, f64, f64)>,
}

/// Lag (ms) minimising the mean squared distance between estimated translations and the truth
/// shifted by −5…+5 frames, refined by a parabola through the best shift and its neighbours.
fn lag_ms(stamps_s: &[f64], estimated: &[Option<Pose>], truth: &[Option<Pose>]) -> Option<f64> {
    if stamps_s.len() < 12 {
        return None;
    }
    let period = (stamps_s[stamps_s.len() - 1] - stamps_s[0]) / (stamps_s.len() - 1) as f64;
    let cost = |shift: i64| {
        let (mut sum, mut n) = (0.0, 0);
        for (k, e) in estimated.iter().enumerate() {
            let j = k as i64 - shift;
            if let (Some(e), Some(Some(t))) = (e, usize::try_from(j).ok().and_then(|j| truth.get(j))) {
                sum += (e.translation.vector - t.translation.vector).norm_squared();
                n += 1;
            }
        }
        (n > 0).then(|| sum / f64::from(n))
    };
    let costs: Vec<(i64, f64)> = (-5..=5).filter_map(|s| cost(s).map(|c| (s, c))).collect();
    let &(best, c0) = costs.iter().min_by(|a, b| a.1.total_cmp(&b.1))?;
    let at = |s: i64| costs.iter().find(|(x, _)| *x == s).map(|(_, c)| *c);
    let offset = match (at(best - 1), at(best + 1)) {
        (Some(a), Some(b)) if a + b - 2.0 * c0 > 0.0 => 0.5 * (a - b) / (a + b - 2.0 * c0),
        _ => 0.0,
    };
    Some((best as f64 + offset) * period * 1e3)
}

/// The pose that seeds the matcher of a log of identical LEDs (a regular tetrahedron's image
/// looks the same under its 12 rotations, so the labels need a starting pose): the first
/// frame's ground truth, else the initial situation of the scenario the log was recorded from
/// (its `pbvs` metadata), else none.
#[must_use]
pub fn label_prior(log: &Episode) -> Option<Pose> {
    log.observations
        .first()
        .and_then(|o| o.ground_truth_c_from_o)
        .or_else(|| crate::record::recorded_scenario(log).map(|s| s.initial.to_pose()))
}

/// Which reference `evaluate` scores against.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ReferenceChoice {
    /// The ground truth when the log has it, else the smoother.
    #[default]
    Auto,
    /// The ground truth only (logs without it get no reference).
    Truth,
    /// The smoother even when the log has ground truth: how a log without truth is scored, on a
    /// log where that scoring can be checked.
    Smoother,
}

impl ReferenceChoice {
    /// `auto`, `truth` or `smoother`.
    #[must_use]
    pub fn from_name(name: &str) -> Option<Self> {
        Some(match name {
            "auto" => Self::Auto,
            "truth" => Self::Truth,
            "smoother" => Self::Smoother,
            _ => return None,
        })
    }
}

/// What a log's estimates are scored against, with the smoother's result.
#[derive(Clone, Debug)]
pub struct Reference {
    /// Truth, smoother or none.
    pub kind: ReferenceKind,
    /// ᶜTₒ per frame (`None` where the reference has no pose).
    pub poses: Vec<Option<Pose>>,
    /// The batch smoother's trajectory, when it ran and fits the log.
    pub smoothed: Option<Trajectory>,
    /// Wall-clock time of the smoother (µs).
    pub smoother_time_us: f64,
    /// Why the smoother gives no reference, if it does not.
    pub warning: Option<String>,
    /// The motion prior's density the smoother kept ([`PRIOR_LADDER_WITH_TWISTS`]).
    pub prior_q: Option<f64>,
    /// How well the logged twists explain the images' motion (when the log has twists and the
    /// smoother ran). When they do not fit, the reference is smoothed without them.
    pub twist_fit: Option<TwistFit>,
}

impl Reference {
    /// The warning for twists that do not fit the images, if they do not.
    #[must_use]
    pub fn twist_warning(&self) -> Option<String> {
        let fit = self.twist_fit?;
        let reference = match fit.verdict() {
            TwistVerdict::Negated => "the smoother's reference uses them negated",
            TwistVerdict::DoesNotFit => "the smoother's reference leaves them out",
            TwistVerdict::Fits | TwistVerdict::NotExcited => return None,
        };
        Some(format!("{}; the filters replay them as logged, {reference}", fit.describe()))
    }
}

/// The motion-prior densities the reference smoother tries on a log with commanded twists,
/// loosest first (the first is the causal filters' own). The stiffest the pixels accept is kept
/// (see [`MAX_PIXEL_CHI2_RISE`]): a reference must not share the filters' prior, or it forgives
/// them their own smoothing (measured on the shipped servo logs: with the filters' 1e-4 the
/// EKF's median error against the smoother is 13–47 % below its error against the truth; with
/// the stiffest accepted prior, within ±6 %, `docs/smoother.md`).
pub const PRIOR_LADDER_WITH_TWISTS: [f64; 4] = [1e-4, 1e-6, 1e-8, 1e-10];
/// Without twists the velocity states carry the camera's own motion: a looser ladder.
pub const PRIOR_LADDER_WITHOUT_TWISTS: [f64; 3] = [1e-2, 1e-4, 1e-6];
/// A stiffer prior is accepted while the pixel χ² per point rises by less than this factor over
/// the looser one's. Where the commanded motion is what happened, stiffening raises it by
/// 0.1–12 % (the rigid limit is 2 per point); a robot that did not follow its twists, or a
/// target that moved, raises it far more.
pub const MAX_PIXEL_CHI2_RISE: f64 = 1.2;

/// … and only while its prior χ² per interval ([`Trajectory::prior_chi2_per_interval`]) does
/// not rise above this factor of the looser one's.
/// Where the twists are the motion, the prior's residuals are noise the stiffer prior squeezes
/// out, and its normalised χ² drops (by 3–4× per step on the shipped servo logs); where they are
/// only approximately the motion (a robot's execution, twists differenced from poses), the
/// residuals stay and the normalised χ² rises once the prior is stiffer than the twists are
/// true. Measured on a Python-written bag whose twists are first-order differences of the poses:
/// 0.071 at q = 1e-6, 0.13 at 1e-8, 0.25 at 1e-10, whose median rotation error (0.10°) was 3×
/// the smoother's own uncertainty; 1e-6 gives 0.030°.
pub const MAX_PRIOR_CHI2_RATIO: f64 = 1.0;

/// Above this prior χ² per interval ([`Trajectory::prior_chi2_per_interval`]) the log is not one
/// smooth motion and the smoothed trajectory is not a reference. Measured on the shipped logs:
/// 0.23–0.33 on the servo runs, 107–1962 on the independent static poses.
pub const MAX_PRIOR_CHI2: f64 = 50.0;

/// Above this pixel χ² per point ([`Trajectory::pixel_chi2_per_point`], with σ estimated from
/// the per-frame fits) the prior pulls the poses off the pixels: not a reference either.
/// Measured: 1.6–1.9 on the servo runs, 2.9e3–1.1e5 on the static poses.
pub const MAX_PIXEL_CHI2: f64 = 10.0;

/// The camera's motion between each frame and the next as one constant twist (the smoother's
/// model, one twist per interval), or `None` when the log has no twist topic at all. A twist holds
/// from its stamp until the next one (`docs/log-format.md`), zero before the first, so twists need
/// not share the images' stamps: when a command lands between two exposures (latency), the
/// interval's twist is the mean of the two stretches ([`TwistHistory::mean_twist`]). The last
/// frame takes the twist held at its stamp.
#[must_use]
pub fn twists_per_frame(log: &Episode) -> Option<Vec<Twist>> {
    if log.twists.is_empty() {
        return None;
    }
    let mut history = TwistHistory::unbounded();
    let mut sorted = log.twists.clone();
    sorted.sort_by_key(|(t, _)| *t);
    for (t, u) in sorted {
        history.push(t, u);
    }
    let obs = &log.observations;
    Some(
        obs.iter()
            .enumerate()
            .map(|(i, o)| match obs.get(i + 1) {
                Some(next) if next.stamp > o.stamp => history.mean_twist(o.stamp, next.stamp),
                _ => history.twist_at(o.stamp),
            })
            .collect(),
    )
}

/// Runs the batch smoother over `log` (unless `smoother` is `None`) and picks the reference:
/// the ground truth if the log has it, else the smoothed trajectory if it fits the log.
/// The twists are first checked against the images ([`Reference::twist_fit`]); the smoother
/// then keeps the stiffest prior of [`PRIOR_LADDER_WITH_TWISTS`] its pixels accept, or of
/// [`PRIOR_LADDER_WITHOUT_TWISTS`] when the log has no twists or they do not fit.
#[must_use]
pub fn reference(log: &Episode, smoother: Option<Smoother>) -> Reference {
    reference_with_progress(log, smoother, ReferenceChoice::Auto, &mut |_, _| {})
}

/// As [`reference()`], calling `progress(frames smoothed, frames)` as the smoother's windows finish.
#[must_use]
pub fn reference_with_progress(
    log: &Episode,
    smoother: Option<Smoother>,
    choice: ReferenceChoice,
    progress: &mut dyn FnMut(usize, usize),
) -> Reference {
    let truth: Vec<Option<Pose>> = log.observations.iter().map(|o| o.ground_truth_c_from_o).collect();
    let mut out = Reference {
        kind: ReferenceKind::None,
        poses: Vec::new(),
        smoothed: None,
        smoother_time_us: 0.0,
        warning: None,
        prior_q: None,
        twist_fit: None,
    };
    if let Some(smoother) = smoother {
        let mut twists = twists_per_frame(log);
        let smoother = smoother.label_prior(label_prior(log));
        let start = Instant::now();
        // Twists that do not fit the images would bend the reference: flipped, it uses them
        // negated; in another frame, it is smoothed without them (its velocity states carrying
        // the motion, less precisely: see docs/smoother.md).
        if let Some(t) = &twists {
            out.twist_fit = smoother.twist_fit(&log.observations, t).ok().flatten();
            match out.twist_fit.map(|f| f.verdict()) {
                Some(TwistVerdict::Negated) => twists = Some(t.iter().map(|u| u.scaled(-1.0)).collect()),
                Some(TwistVerdict::DoesNotFit) => twists = None,
                _ => {}
            }
        }
        let ladder: &[f64] =
            if twists.is_some() { &PRIOR_LADDER_WITH_TWISTS } else { &PRIOR_LADDER_WITHOUT_TWISTS };
        let runs = ladder.len();
        let mut chosen: Option<(f64, Trajectory)> = None;
        for (i, &q) in ladder.iter().enumerate() {
            let result = smoother.clone().process_noise(ProcessNoise::uniform(q)).smooth_with_progress(
                &log.observations,
                twists.as_deref(),
                &mut |done, n| progress((i * n + done) / runs, n),
            );
            let t = match result {
                Ok(t) => t,
                Err(e) => {
                    if chosen.is_none() {
                        out.warning = Some(format!("no smoothed reference: {e}"));
                    }
                    break;
                }
            };
            let (prior, pixel) =
                (t.prior_chi2_per_interval.unwrap_or(0.0), t.pixel_chi2_per_point.unwrap_or(0.0));
            if prior > MAX_PRIOR_CHI2 || pixel > MAX_PIXEL_CHI2 {
                if chosen.is_none() {
                    out.warning = Some(format!(
                        "the smoother's constant-velocity model does not fit this log (χ² {prior:.3e} per \
                         interval, {pixel:.3e} per point at σ = {:.3} px): not one smooth motion, so no \
                         smoothed reference",
                        t.pixel_std_px
                    ));
                }
                break;
            }
            // A stiffer prior is kept while the pixels accept it (their χ² within
            // MAX_PIXEL_CHI2_RISE of the looser one's), the motion fits it better (the prior's
            // normalised χ² does not rise: MAX_PRIOR_CHI2_RATIO) and the solve converges.
            if let Some((_, looser)) = &chosen
                && (!t.converged
                    || pixel > looser.pixel_chi2_per_point.unwrap_or(0.0) * MAX_PIXEL_CHI2_RISE
                    || prior > looser.prior_chi2_per_interval.unwrap_or(0.0) * MAX_PRIOR_CHI2_RATIO)
            {
                break;
            }
            chosen = Some((q, t));
        }
        out.smoother_time_us = start.elapsed().as_secs_f64() * 1e6;
        progress(log.observations.len(), log.observations.len());
        if let Some((q, t)) = chosen {
            out.prior_q = Some(q);
            out.smoothed = Some(t);
        }
    }
    let use_truth = match choice {
        ReferenceChoice::Auto | ReferenceChoice::Truth => log.has_ground_truth(),
        ReferenceChoice::Smoother => false,
    };
    if use_truth {
        out.kind = ReferenceKind::Truth;
        out.poses = truth;
    } else if let (Some(t), false) = (&out.smoothed, choice == ReferenceChoice::Truth) {
        out.kind = ReferenceKind::Smoother;
        out.poses = t.frames.iter().map(|f| Some(f.c_from_o)).collect();
    } else {
        out.poses = vec![None; log.observations.len()];
    }
    out
}

/// The smoother's own row: its errors against the truth (when the log has it), reprojection RMS
/// and its time per frame. `None` when it did not run or does not fit the log.
#[must_use]
pub fn smoother_row(
    name: &str,
    log: &Episode,
    reference: &Reference,
    pixel_noise: (f64, NoiseSource),
) -> Option<EvaluationRow> {
    let t = reference.smoothed.as_ref()?;
    let poses: Vec<Option<Pose>> = t.frames.iter().map(|f| Some(f.c_from_o)).collect();
    let truth: Vec<Option<Pose>> = log.observations.iter().map(|o| o.ground_truth_c_from_o).collect();
    let stamps: Vec<f64> = log.observations.iter().map(|o| o.stamp.as_secs()).collect();
    let over_time = errors(&stamps, &poses, &truth);
    let per_frame = reference.smoother_time_us / t.frames.len() as f64;
    Some(EvaluationRow {
        log: name.to_owned(),
        estimator: SMOOTHER_ROW.0.into(),
        filter: SMOOTHER_ROW.1.into(),
        reference: if log.has_ground_truth() { ReferenceKind::Truth } else { ReferenceKind::None },
        pixel_noise_px: t.pixel_std_px,
        pixel_noise_source: if pixel_noise.1 == NoiseSource::Given {
            NoiseSource::Given
        } else {
            NoiseSource::Estimated
        },
        frames: t.frames.len(),
        estimated: t.frames.len(),
        translation_error_m: Stats::of(over_time.iter().map(|e| e.1).filter(|v| v.is_finite()).collect()),
        rotation_error_deg: Stats::of(over_time.iter().map(|e| e.2).filter(|v| v.is_finite()).collect()),
        reprojection_rms_px: Stats::of(t.frames.iter().filter_map(|f| f.reprojection_rms_px).collect()),
        failures: BTreeMap::new(),
        time_us: Stats::of(vec![per_frame]),
        lag_ms: if log.has_ground_truth() { lag_ms(&stamps, &poses, &truth) } else { None },
        reference_std: reference.smoother_std(),
        nis: None,
        nees: None,
        errors_over_time: over_time,
    })
}

/// The smoother's row is named `smoother + batch`.
pub const SMOOTHER_ROW: (&str, &str) = ("smoother", "batch");

/// `(t, translation error (m), rotation error (°))` of `poses` against `reference` wherever the
/// reference has a pose, `t` in seconds since the first stamp; NaN errors where `poses` has
/// none (a gap in the plot).
fn errors(stamps_s: &[f64], poses: &[Option<Pose>], reference: &[Option<Pose>]) -> Vec<(f64, f64, f64)> {
    let t0 = stamps_s.first().copied().unwrap_or(0.0);
    stamps_s
        .iter()
        .zip(poses.iter().zip(reference))
        .filter_map(|(t, (p, r))| {
            let r = r.as_ref()?;
            Some(p.as_ref().map_or((t - t0, f64::NAN, f64::NAN), |p| {
                let dt = (p.translation.vector - r.translation.vector).norm();
                (t - t0, dt, p.rotation.angle_to(&r.rotation).to_degrees())
            }))
        })
        .collect()
}

/// Replays one log through one combination, scored against `reference`, with the
/// estimators assuming `pixel_noise` (px, [`pixel_noise_of`]).
///
/// # Errors
/// The log has no camera calibration or no target model (both are needed to estimate).
pub fn evaluate(
    name: &str,
    log: &Episode,
    estimator_kind: EstimatorKind,
    filter_kind: FilterKind,
    reference: &Reference,
    pixel_noise: (f64, NoiseSource),
) -> Result<EvaluationRow, String> {
    let k = log.intrinsics.ok_or(
        "the log has no camera calibration (a pbvs /camera/calibration or a sensor_msgs/CameraInfo topic): \
         give one with --fx (and --fy, --cx, --cy, --width, --height)",
    )?;
    let target = log.target.clone().ok_or(
        "the log has no target model (/target/model): give one with --target-edge-m or --target-points",
    )?;
    let unlabeled = log.observations.iter().any(|o| o.points.iter().any(|p| p.id.is_none()));
    // Identical LEDs: the matcher starts from the first frame's ground truth when there is one
    // (else it must find an unambiguous assignment on its own).
    let labels = if unlabeled { Labels::Unlabeled { prior: label_prior(log) } } else { Labels::Labeled };
    let sensing = Sensing { intrinsics: k, target, pixel_noise_px: pixel_noise.0, labels };
    let mut est =
        parts::estimator(&EstimatorConfig { kind: estimator_kind, ..EstimatorConfig::default() }, &sensing);
    let mut filter = parts::filter(&FilterConfig { kind: filter_kind });
    // The logged commands, each given to the motion models at its own instant before the first
    // image exposed after it (an image older than a command is fused before that command).
    let mut commands = log.twists.iter().peekable();
    let (mut rms, mut times) = (Vec::new(), Vec::new());
    let mut failures = BTreeMap::new();
    let (mut estimated_poses, mut stamps) = (Vec::new(), Vec::new());
    let (mut nis, mut nees) = (ChiSquare::default(), ChiSquare::default());
    for (frame, obs) in log.observations.iter().enumerate() {
        while let Some((stamp, u)) = commands.next_if(|(stamp, _)| *stamp <= obs.stamp) {
            // Held until the next command (the log's twists are in time order).
            let next = commands.peek().map_or(*stamp, |(t, _)| *t);
            let dt = (next.0.saturating_sub(stamp.0)) as f64 * 1e-9;
            est.apply_camera_motion(u, *stamp, dt);
            filter.apply_camera_motion(u, *stamp, dt);
        }
        let start = Instant::now();
        let result = est
            .estimate(obs)
            .map_err(|e| e.kind().to_owned())
            .and_then(|e| filter.update(&e).map_err(|e| format!("filter.{}", e.kind())));
        times.push(start.elapsed().as_secs_f64() * 1e6);
        match &result {
            Ok(e) => {
                rms.push(e.reprojection_rms_px);
                if let Some(i) = e.innovation {
                    nis.add(i.nis, i.dof);
                }
                let truth = reference.poses.get(frame).copied().flatten();
                if let (ReferenceKind::Truth, Some(t), Some(c)) = (reference.kind, truth, e.covariance) {
                    let d = Twist::log(&(t * e.c_from_o.inverse())).to_vector();
                    if let Some(inv) = c.try_inverse() {
                        nees.add((d.transpose() * inv * d)[(0, 0)], 6);
                    }
                }
            }
            Err(kind) => *failures.entry(kind.clone()).or_insert(0) += 1,
        }
        estimated_poses.push(result.ok().map(|e| e.c_from_o));
        stamps.push(obs.stamp.as_secs());
    }
    let estimated = estimated_poses.iter().filter(|p| p.is_some()).count();
    let over_time = errors(&stamps, &estimated_poses, &reference.poses);
    let has_reference = reference.poses.iter().any(Option::is_some);
    Ok(EvaluationRow {
        log: name.to_owned(),
        estimator: estimator_kind.name().to_owned(),
        filter: filter_kind.name().to_owned(),
        reference: reference.kind,
        pixel_noise_px: pixel_noise.0,
        pixel_noise_source: pixel_noise.1,
        frames: log.observations.len(),
        estimated,
        translation_error_m: Stats::of(over_time.iter().map(|e| e.1).filter(|v| v.is_finite()).collect()),
        rotation_error_deg: Stats::of(over_time.iter().map(|e| e.2).filter(|v| v.is_finite()).collect()),
        reprojection_rms_px: Stats::of(rms),
        failures,
        time_us: Stats::of(times),
        lag_ms: if has_reference { lag_ms(&stamps, &estimated_poses, &reference.poses) } else { None },
        reference_std: if reference.kind == ReferenceKind::Smoother {
            reference.smoother_std()
        } else {
            None
        },
        nis: (nis.frames > 0).then_some(nis),
        nees: (nees.frames > 0).then_some(nees),
        errors_over_time: over_time,
    })
}

/// The `--plot` figure of one log's rows: translation and rotation error against time, one line
/// per estimator × filter.
#[must_use]
pub fn panels(rows: &[&EvaluationRow]) -> Vec<crate::plot::Panel> {
    use crate::plot::{Panel, Series};
    let reference = rows
        .iter()
        .find(|r| r.estimator != SMOOTHER_ROW.0)
        .map_or(ReferenceKind::Truth.name(), |r| r.reference.name());
    let series = |f: fn(&(f64, f64, f64)) -> f64| {
        rows.iter()
            .filter(|r| !r.errors_over_time.is_empty())
            .map(|r| Series {
                label: format!("{} + {}", r.estimator, r.filter),
                points: r.errors_over_time.iter().map(|e| (e.0, f(e))).collect(),
            })
            .collect()
    };
    vec![
        Panel {
            title: format!("translation error against the {reference}"),
            x_label: "time (s)".into(),
            y_label: "error (mm)".into(),
            series: series(|e| e.1 * 1e3),
            equal_axes: false,
        },
        Panel {
            title: format!("rotation error against the {reference}"),
            x_label: "time (s)".into(),
            y_label: "error (°)".into(),
            series: series(|e| e.2),
            equal_axes: false,
        },
    ]
}

/// The table `pbvs evaluate` prints.
#[must_use]
pub fn table(rows: &[EvaluationRow]) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    // Log names whole, however long (a name cut short may be another log's).
    let w = rows.iter().map(|r| r.log.chars().count()).max().unwrap_or(0).max(18);
    let _ = writeln!(
        out,
        "{:<w$} {:<8} {:<9} {:<8} {:>6} {:>6}  {:>22}  {:>20}  {:>7}  {:>13}  {:>7}  failures",
        "log",
        "est.",
        "filter",
        "vs",
        "frames",
        "failed",
        "t error mm (med/p95/max)",
        "r error ° (med/p95/max)",
        "rms px",
        "µs (med/p99)",
        "lag ms"
    );
    for r in rows {
        let t = r.translation_error_m.map_or("no reference".to_owned(), |s| {
            format!("{:.2}/{:.2}/{:.2}", s.median * 1e3, s.p95 * 1e3, s.max * 1e3)
        });
        let a = r
            .rotation_error_deg
            .map_or("-".to_owned(), |s| format!("{:.3}/{:.3}/{:.3}", s.median, s.p95, s.max));
        let rms = r.reprojection_rms_px.map_or("-".to_owned(), |s| format!("{:.3}", s.median));
        let time = r.time_us.map_or("-".to_owned(), |s| format!("{:.2}/{:.2}", s.median, s.p99));
        let lag = r.lag_ms.map_or("-".to_owned(), |l| format!("{l:.1}"));
        let failures = if r.failures.is_empty() {
            "none".to_owned()
        } else {
            r.failures.iter().map(|(k, n)| format!("{k}×{n}")).collect::<Vec<_>>().join(", ")
        };
        let name = &r.log;
        let _ = writeln!(
            out,
            "{name:<w$} {:<8} {:<9} {:<8} {:>6} {:>6}  {t:>22}  {a:>20}  {rms:>7}  {time:>13}  {lag:>7}  {failures}",
            r.estimator,
            r.filter,
            r.reference.name(),
            r.frames,
            r.frames - r.estimated
        );
    }
    let consistency: Vec<&EvaluationRow> =
        rows.iter().filter(|r| r.nis.is_some() || r.nees.is_some()).collect();
    if !consistency.is_empty() {
        let _ = writeln!(
            out,
            "\nconsistency: per degree of freedom, 1 when the covariances are right; the 95 % interval \
             assumes independent frames (a filter's are not)"
        );
        let line = format!(
            "{:<w$} {:<8} {:<9}  {:<34}  {}",
            "log", "est.", "filter", "NIS/dof [95 %]", "NEES/dof vs truth [95 %]"
        );
        let _ = writeln!(out, "{}", line.trim_end());
        let cell = |c: &Option<ChiSquare>| {
            c.and_then(|c| {
                let (v, (lo, hi), verdict) = (c.per_dof()?, c.interval_95()?, c.verdict()?);
                Some(format!("{v:.2} [{lo:.2}, {hi:.2}] {verdict}"))
            })
            .unwrap_or_else(|| "-".to_owned())
        };
        for r in consistency {
            let line = format!(
                "{:<w$} {:<8} {:<9}  {:<34}  {}",
                r.log,
                r.estimator,
                r.filter,
                cell(&r.nis),
                cell(&r.nees)
            );
            let _ = writeln!(out, "{}", line.trim_end());
        }
    }
    let mut noted = std::collections::BTreeSet::new();
    for r in rows {
        if let (Some(std), true) = (&r.reference_std, r.estimator == SMOOTHER_ROW.0) {
            if !noted.insert(&r.log) {
                continue;
            }
            let t = std
                .translation_m
                .map_or("-".to_owned(), |s| format!("{:.3} mm (p95 {:.3})", s.median * 1e3, s.p95 * 1e3));
            let a =
                std.rotation_deg.map_or("-".to_owned(), |s| format!("{:.4}° (p95 {:.4})", s.median, s.p95));
            let vs = rows.iter().any(|x| x.log == r.log && x.reference == ReferenceKind::Smoother);
            let _ = writeln!(
                out,
                "{}: the smoother (motion prior q = {:.0e}, the stiffest its pixels accept) is uncertain by {t}, {a}{}",
                r.log,
                std.prior_q,
                if vs { "; rows scored against it differ by less than that are not resolved" } else { "" }
            );
        }
    }
    out
}

/// The rows as CSV (one line per row, statistics flattened).
#[must_use]
pub fn csv(rows: &[EvaluationRow]) -> String {
    let mut out = String::from(
        "log,estimator,filter,reference,frames,estimated,t_err_median_m,t_err_p95_m,t_err_max_m,r_err_median_deg,r_err_p95_deg,r_err_max_deg,rms_median_px,time_median_us,time_p99_us,lag_ms,failures,nis_per_dof,nis_lo95,nis_hi95,nees_per_dof,nees_lo95,nees_hi95\n",
    );
    let f = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:e}"));
    for r in rows {
        let t = r.translation_error_m;
        let a = r.rotation_error_deg;
        let failures = r.failures.iter().map(|(k, n)| format!("{k}:{n}")).collect::<Vec<_>>().join(";");
        let chi = |c: &Option<ChiSquare>| {
            let i = c.and_then(|c| c.interval_95());
            format!("{},{},{}", f(c.and_then(|c| c.per_dof())), f(i.map(|i| i.0)), f(i.map(|i| i.1)))
        };
        out += &format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            r.log.replace(',', "_"),
            r.estimator,
            r.filter,
            r.reference.name(),
            r.frames,
            r.estimated,
            f(t.map(|s| s.median)),
            f(t.map(|s| s.p95)),
            f(t.map(|s| s.max)),
            f(a.map(|s| s.median)),
            f(a.map(|s| s.p95)),
            f(a.map(|s| s.max)),
            f(r.reprojection_rms_px.map(|s| s.median)),
            f(r.time_us.map(|s| s.median)),
            f(r.time_us.map(|s| s.p99)),
            f(r.lag_ms),
            failures,
            chi(&r.nis),
            chi(&r.nees)
        );
    }
    out
}

/// What `pbvs evaluate` does: which logs, which combinations, which outputs.
#[derive(Clone, Debug, PartialEq)]
pub struct Options {
    /// The logs.
    pub logs: Vec<std::path::PathBuf>,
    /// Estimators to replay.
    pub estimators: Vec<EstimatorKind>,
    /// Filters to replay each estimator with.
    pub filters: Vec<FilterKind>,
    /// Run the batch smoother (a row of its own, and the reference without ground truth).
    pub smoother: bool,
    /// The pixel noise the smoother assumes (px); `None`: estimated from each log.
    pub smoother_sigma_px: Option<f64>,
    /// The pixel noise the estimators assume (px); `None`: [`pixel_noise_of`] each log.
    pub pixel_noise_px: Option<f64>,
    /// Write the rows to this `.csv` or `.json` file.
    pub out: Option<std::path::PathBuf>,
    /// Draw each log's errors over time to this `.png` or `.svg` ([`plot_paths`] with several).
    pub plot: Option<std::path::PathBuf>,
    /// How the logs are read: topic map, a camera and target for logs without them.
    pub input: crate::logs::LogInput,
    /// What the rows are scored against.
    pub reference: ReferenceChoice,
    /// Whether the estimators and filters were chosen by the user: on a log of independent
    /// frames the default table then keeps the temporal ones it would otherwise leave out.
    pub parts_chosen: bool,
    /// A `[calibration]` table (`pbvs calibrate --out`'s) applied to every log before it is
    /// replayed ([`apply_calibration`]); `None`: the logs' own models.
    pub calibration: Option<crate::CalibrationConfig>,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            logs: Vec::new(),
            estimators: vec![EstimatorKind::Posit, EstimatorKind::Lm, EstimatorKind::Ekf],
            filters: vec![FilterKind::None, FilterKind::CvKalman],
            smoother: true,
            smoother_sigma_px: None,
            pixel_noise_px: None,
            out: None,
            plot: None,
            input: crate::logs::LogInput::default(),
            reference: ReferenceChoice::Auto,
            parts_chosen: false,
            calibration: None,
        }
    }
}

/// A log as calibrated models see it (a log recorded with the nominal models): the LED model
/// and intrinsics of `c` where it has them, every image's stamp moved to its exposure (`stamp −
/// τ`), the radial distortion taken out of the points (in the calibrated intrinsics'
/// coordinates; a point the model folds over is left out), and the logged twists — what the
/// robot was given — taken as the robot's, so the camera moved with `Ad(E)·U`. What
/// `pbvs run --config` does to a live loop, done to a recording.
///
/// # Errors
/// The calibration's LEDs are not the log's count, or the log has no camera or target model.
pub fn apply_calibration(log: &mut Episode, c: &crate::CalibrationConfig) -> Result<(), String> {
    let nominal = log.intrinsics.ok_or("no camera calibration to calibrate (give --fx …)")?;
    let target = log.target.as_ref().ok_or("no target model to calibrate (give --target-edge-m …)")?;
    if let Some(calibrated) = c.target() {
        if calibrated.len() != target.len() {
            return Err(format!(
                "[calibration] has {} LEDs, the log's target {}",
                calibrated.len(),
                target.len()
            ));
        }
        calibrated.validate().map_err(|e| format!("[calibration] leds_m: {e}"))?;
        log.target = Some(calibrated);
    }
    let k = c.intrinsics(nominal);
    log.intrinsics = Some(k);
    // What `pbvs run --config` wraps a live plant in, applied to the recording.
    let models = pbvs_plants::Calibrated::new((), &c.hand_eye(), c.stamp_offset_ms * 1e-3)
        .undistorting(k, c.radial_distortion);
    for o in &mut log.observations {
        models.calibrate_observation(o);
    }
    for (_, u) in &mut log.twists {
        *u = models.camera_twist(u);
    }
    Ok(())
}

/// Consecutive poses jumping by more than this fraction of their distance per frame (median), …
pub const INDEPENDENT_JUMP: f64 = 0.2;
/// … with a constant-velocity prediction of each pose no better than the previous pose (the
/// ratio of the median second difference to the median first difference; √3 for independent
/// poses, near 0 for a motion, whatever its speed): the frames are independent poses.
pub const INDEPENDENT_CV_RATIO: f64 = 1.2;

/// How a log's poses (its reference's) move from frame to frame, when they say its frames are
/// independent: `(median jump / distance, median ‖Δ²t‖ / median ‖Δt‖)`. A static target's
/// noise jumps by a few per cent of its distance, a servo at 1 m/s by 10 % at 0.8 m but
/// smoothly; independent random poses (the shipped static logs) by half their distance, and a
/// constant-velocity model predicts them worse than no motion at all. Temporal filters — a pose
/// filter's motion model, the feature filters' — do not apply to such frames.
#[must_use]
pub fn independent_frames(poses: &[Option<Pose>]) -> Option<(f64, f64)> {
    let t: Vec<_> = poses.iter().flatten().map(|p| p.translation.vector).collect();
    if t.len() < 10 {
        return None;
    }
    let median = |v: Vec<f64>| Stats::of(v).map_or(0.0, |s| s.median);
    let jumps = median(t.windows(2).map(|w| (w[1] - w[0]).norm() / w[0].norm().max(1e-9)).collect());
    let d1 = median(t.windows(2).map(|w| (w[1] - w[0]).norm()).collect());
    let d2 = median(t.windows(3).map(|w| (w[2] - 2.0 * w[1] + w[0]).norm()).collect());
    let ratio = if d1 > 0.0 { d2 / d1 } else { 0.0 };
    (jumps > INDEPENDENT_JUMP && ratio > INDEPENDENT_CV_RATIO).then_some((jumps, ratio))
}

/// Whether an estimator or filter carries state from frame to frame.
fn temporal(e: EstimatorKind, f: FilterKind) -> bool {
    matches!(e, EstimatorKind::Ekf | EstimatorKind::Iekf | EstimatorKind::Ukf) || f != FilterKind::None
}

/// Why an evaluation did not start.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvaluateError {
    /// An output path is refused.
    #[error("{0}")]
    Output(crate::output::OutputError),
    /// A setting out of its domain.
    #[error("{setting}: {message}")]
    Setting {
        /// The option.
        setting: &'static str,
        /// What is wrong.
        message: String,
    },
}

/// The figure of each log: `plot` itself for one log; with several, `STEM-<log stem>.EXT`, and
/// `STEM-<n>-<log stem>.EXT` (n counting the logs from 1) where two logs have the same stem, so
/// no figure overwrites another.
#[must_use]
pub fn plot_paths(plot: &std::path::Path, logs: &[std::path::PathBuf]) -> Vec<std::path::PathBuf> {
    if logs.len() == 1 {
        return vec![plot.to_path_buf()];
    }
    let stem_of =
        |p: &std::path::Path| p.file_stem().map_or_else(String::new, |s| s.to_string_lossy().into_owned());
    let stem = stem_of(plot);
    let ext = plot.extension().map_or_else(String::new, |e| e.to_string_lossy().into_owned());
    let stems: Vec<String> = logs.iter().map(|l| stem_of(l)).collect();
    stems
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let repeated = stems.iter().filter(|t| *t == s).count() > 1;
            let name =
                if repeated { format!("{stem}-{}-{s}.{ext}", i + 1) } else { format!("{stem}-{s}.{ext}") };
            plot.with_file_name(name)
        })
        .collect()
}

impl Options {
    /// Checks every setting and output before any log is read.
    ///
    /// # Errors
    /// The first [`EvaluateError`].
    pub fn check(&self) -> Result<(), EvaluateError> {
        let setting = |setting, message: String| Err(EvaluateError::Setting { setting, message });
        if self.logs.is_empty() {
            return setting("logs", "no log to evaluate".into());
        }
        if self.estimators.is_empty() || self.filters.is_empty() {
            return setting("--estimator/--filter", "at least one estimator and one filter".into());
        }
        for (name, v) in
            [("--smoother-sigma-px", self.smoother_sigma_px), ("--pixel-noise-px", self.pixel_noise_px)]
        {
            if let Some(v) = v
                && !(v.is_finite() && v > 0.0)
            {
                return setting(name, format!("must be a positive number of pixels, got {v}"));
            }
        }
        let mut files = Vec::new();
        if let Some(out) = &self.out {
            crate::output::check_file(out, &["csv", "json"]).map_err(EvaluateError::Output)?;
            files.push(out.clone());
        }
        if let Some(plot) = &self.plot {
            crate::output::check_file(plot, &["png", "svg"]).map_err(EvaluateError::Output)?;
            files.extend(plot_paths(plot, &self.logs));
        }
        let refs: Vec<&std::path::Path> = files.iter().map(std::path::PathBuf::as_path).collect();
        crate::output::check_distinct(&refs).map_err(EvaluateError::Output)?;
        let inputs: Vec<&std::path::Path> = self.logs.iter().map(std::path::PathBuf::as_path).collect();
        crate::output::check_not_input(&refs, &inputs).map_err(EvaluateError::Output)
    }
}

/// How far an evaluation is: in `log`, `done` of `total` work units (frames smoothed, then
/// frames replayed per combination).
#[derive(Clone, Copy, Debug)]
pub struct Progress<'a> {
    /// The log's name.
    pub log: &'a str,
    /// `smoother` or `replay`.
    pub stage: &'static str,
    /// Units done.
    pub done: usize,
    /// Units in all for this log.
    pub total: usize,
}

/// One log that could not be evaluated.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LogFailure {
    /// The log.
    pub log: String,
    /// Why.
    pub message: String,
}

/// What an evaluation produced.
#[derive(Clone, Debug, Default)]
pub struct Evaluation {
    /// Every row of every log that could be evaluated.
    pub rows: Vec<EvaluationRow>,
    /// Logs that could not be read or evaluated (the others are still in `rows`).
    pub failures: Vec<LogFailure>,
    /// Warnings (a truncated log, no reference, a smoother that does not fit).
    pub warnings: Vec<String>,
    /// Files written, each complete.
    pub written: Vec<std::path::PathBuf>,
    /// Outputs that could not be written.
    pub output_errors: Vec<String>,
}

fn log_name(path: &std::path::Path) -> String {
    path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned())
}

/// Evaluates one log: its reference, every combination, the smoother's row.
///
/// # Errors
/// The log cannot be read, parsed or replayed (no calibration, no target model).
pub fn evaluate_log(
    path: &std::path::Path,
    options: &Options,
    warnings: &mut Vec<String>,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<Vec<EvaluationRow>, String> {
    let read = options.input.read(path)?;
    let mut log = read.episode;
    if let Some(c) = &options.calibration {
        apply_calibration(&mut log, c)?;
    }
    // An image log without points: detect the LEDs first.
    if !log.images.is_empty() && log.topic_of(pbvs_datasets::Role::Leds).is_none() {
        let report = crate::detect::detect_log(&mut log, &crate::detect::DetectSettings::default())?;
        warnings.push(format!("{}: {}", path.display(), report.describe()));
    }
    for note in &read.filled_in {
        warnings.push(format!("{}: {note}", path.display()));
    }
    for w in &log.warnings {
        warnings.push(format!("{}: {w}", path.display()));
    }
    if let Some(c) = &log.calibration
        && let Err(e) = &c.model
    {
        return Err(format!("its calibration cannot be used: {e}"));
    }
    if let Some(w) = log.warnings.iter().find(|w| w.kind() == "calibration_changes") {
        return Err(format!("{w}"));
    }
    if let Some(t) = &log.truncated {
        warnings.push(format!(
            "{} is truncated at byte {} ({}); evaluating its complete frames",
            path.display(),
            t.offset,
            t.reason
        ));
    }
    let name = log_name(path);
    let smoother = match (options.smoother, log.intrinsics, &log.target) {
        (true, Some(k), Some(target)) => {
            Some(Smoother::new(k, target.clone()).pixel_std_px(options.smoother_sigma_px))
        }
        _ => None,
    };
    let frames = log.observations.len();
    let combos = options.estimators.len() * options.filters.len();
    // Work units: the smoother's frames, then each combination's frames.
    let total = frames * (combos + usize::from(smoother.is_some()));
    let name_ref = name.as_str();
    let reference = reference_with_progress(&log, smoother, options.reference, &mut |done, _| {
        progress(Progress { log: name_ref, stage: "smoother", done, total });
    });
    if let Some(w) = reference.twist_warning() {
        warnings.push(format!("{}: {w}", path.display()));
    }
    if let Some(w) = &reference.warning {
        warnings.push(format!("{}: {w}", path.display()));
    }
    if let Some(t) = &reference.smoothed
        && t.out_of_view_points + t.outlier_points > 0
    {
        warnings.push(format!(
            "{}: the smoother left out {} point(s) outside the camera's view and {} outlier(s) more than {} σ \
             from its trajectory",
            path.display(),
            t.out_of_view_points,
            t.outlier_points,
            pbvs_smoother::OUTLIER_SIGMAS
        ));
    }
    let noise = pixel_noise_of(&log, options.pixel_noise_px);
    let independent = independent_frames(&reference.poses);
    if let Some((jump, ratio)) = independent {
        warnings.push(format!(
            "{}: its frames are independent poses (they jump by {:.0} % of their distance a frame, and a \
             constant-velocity prediction is {ratio:.2}× worse than none): temporal filters (cv-kalman, ekf, \
             iekf, ukf) do not apply to them; {}",
            path.display(),
            jump * 100.0,
            if options.parts_chosen {
                "their rows are shown as asked"
            } else {
                "their rows are left out (ask for them with --estimator / --filter)"
            }
        ));
    }
    let skip = |e, f| independent.is_some() && !options.parts_chosen && temporal(e, f);
    let mut rows = Vec::new();
    let base = if options.smoother { frames } else { 0 };
    for &e in &options.estimators {
        for &f in &options.filters {
            if skip(e, f) {
                continue;
            }
            rows.push(evaluate(&name, &log, e, f, &reference, noise)?);
            progress(Progress { log: &name, stage: "replay", done: base + rows.len() * frames, total });
        }
    }
    rows.extend(smoother_row(&name, &log, &reference, noise));
    Ok(rows)
}

/// Runs the whole evaluation: checks the options, evaluates each log (a bad log is reported and
/// skipped, the others kept), draws each log's figure and writes the rows, each file atomically.
///
/// # Errors
/// An [`EvaluateError`] before any log is read.
pub fn run(options: &Options, progress: &mut dyn FnMut(Progress<'_>)) -> Result<Evaluation, EvaluateError> {
    options.check()?;
    let mut out = Evaluation::default();
    let figures = options.plot.as_ref().map(|p| plot_paths(p, &options.logs));
    for (i, path) in options.logs.iter().enumerate() {
        let rows = match evaluate_log(path, options, &mut out.warnings, progress) {
            Ok(rows) => rows,
            Err(message) => {
                out.failures.push(LogFailure { log: path.display().to_string(), message });
                continue;
            }
        };
        if let Some(files) = &figures {
            let these: Vec<&EvaluationRow> = rows.iter().collect();
            let panels = panels(&these);
            if panels.iter().all(|p| p.series.is_empty()) {
                out.warnings.push(format!("{}: no reference to plot errors against", path.display()));
            } else {
                match crate::plot::draw(&files[i], &format!("pbvs evaluate: {}", log_name(path)), &panels) {
                    Ok(()) => out.written.push(files[i].clone()),
                    Err(e) => out.output_errors.push(e.to_string()),
                }
            }
        }
        out.rows.extend(rows);
    }
    // No row (every log refused): nothing to write, and an existing file keeps what it holds.
    if let Some(path) = options.out.as_ref().filter(|_| !out.rows.is_empty()) {
        let text = match path.extension().and_then(|e| e.to_str()) {
            Some("json") => serde_json::to_string_pretty(&out.rows).map_err(|e| e.to_string()),
            _ => Ok(csv(&out.rows)),
        };
        match text.and_then(|t| crate::output::write(path, t.as_bytes()).map_err(|e| e.to_string())) {
            Ok(()) => out.written.push(path.clone()),
            Err(e) => out.output_errors.push(format!("writing {}: {e}", path.display())),
        }
    }
    Ok(out)
}
