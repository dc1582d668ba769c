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

use pbvs_core::{EstimateError, LedTarget, PinholeIntrinsics, Pose, PoseEstimator, PoseFilter, Twist};
use pbvs_datasets::Episode;
use pbvs_estimators::{
    CvKalman, FeatureEkf, LedMatcher, LmPnp, Matched, Passthrough, Posit, ProcessNoise, TruthEstimator,
};
use pbvs_smoother::{Smoother, Trajectory};
use serde::Serialize;

use crate::{EstimatorKind, FilterKind, report::value_name};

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
    fn of(mut values: Vec<f64>) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        values.sort_by(f64::total_cmp);
        let q = |p: f64| values[((values.len() - 1) as f64 * p).round() as usize];
        Some(Self { median: q(0.5), p95: q(0.95), p99: q(0.99), max: values[values.len() - 1] })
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
    pub reference: String,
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
    /// Failed frames by error kind.
    pub failures: BTreeMap<String, usize>,
    /// Compute time of estimate + filter per frame (µs).
    pub time_us: Option<Stats>,
    /// Shift (ms) that best aligns the estimated translation with the reference (positive: behind).
    pub lag_ms: Option<f64>,
    /// `(time since the first frame (s), translation error (m), rotation error (°))` of every
    /// frame with a reference pose (NaN errors where the estimate failed), for `--plot`.
    #[serde(skip)]
    pub errors_over_time: Vec<(f64, f64, f64)>,
}

fn error_kind(e: &EstimateError) -> String {
    let s = format!("{e:?}");
    s.split([' ', '{', '(']).next().unwrap_or("Error").to_owned()
}

fn estimator(kind: EstimatorKind, k: PinholeIntrinsics, target: &LedTarget) -> Box<dyn PoseEstimator> {
    match kind {
        EstimatorKind::Posit => Box::new(Posit::new(k, target.clone())),
        EstimatorKind::Lm => Box::new(LmPnp::new(k, target.clone())),
        EstimatorKind::Ekf => Box::new(FeatureEkf::new(k, target.clone())),
        EstimatorKind::Truth => Box::new(TruthEstimator),
    }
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

/// What a log's estimates are scored against.
#[derive(Clone, Debug)]
pub struct Reference {
    /// `truth`, `smoother` or `none`.
    pub kind: &'static str,
    /// ᶜTₒ per frame (`None` where the reference has no pose).
    pub poses: Vec<Option<Pose>>,
    /// The batch smoother's trajectory, when it ran and fits the log.
    pub smoothed: Option<Trajectory>,
    /// Wall-clock time of the smoother (µs).
    pub smoother_time_us: f64,
    /// Why the smoother gives no reference, if it does not.
    pub warning: Option<String>,
}

/// Above this prior χ² per interval ([`Trajectory::prior_chi2_per_interval`]) the log is not one
/// smooth motion and the smoothed trajectory is not a reference. Measured on the shipped logs:
/// 0.23–0.33 on the servo runs, 107–1962 on the independent static poses.
pub const MAX_PRIOR_CHI2: f64 = 50.0;

/// Above this pixel χ² per point ([`Trajectory::pixel_chi2_per_point`], with σ estimated from
/// the per-frame fits) the prior pulls the poses off the pixels: not a reference either.
/// Measured: 1.6–1.9 on the servo runs, 2.9e3–1.1e5 on the static poses.
pub const MAX_PIXEL_CHI2: f64 = 10.0;

/// The commanded twist held after each frame (zero where the log has none), or `None` when the
/// log has no twist topic at all.
#[must_use]
pub fn twists_per_frame(log: &Episode) -> Option<Vec<Twist>> {
    if log.twists.is_empty() {
        return None;
    }
    let by_stamp: BTreeMap<u64, Twist> = log.twists.iter().map(|(t, w)| (t.0, *w)).collect();
    Some(log.observations.iter().map(|o| by_stamp.get(&o.stamp.0).copied().unwrap_or_default()).collect())
}

/// Runs the batch smoother over `log` (unless `smoother` is `None`) and picks the reference:
/// the ground truth if the log has it, else the smoothed trajectory if it fits the log.
/// With the twist topic the smoother's prior is the filters' (1e-4: the twists are executed);
/// without it the velocity states must follow the camera, and the prior is looser (1e-2).
#[must_use]
pub fn reference(log: &Episode, smoother: Option<Smoother>) -> Reference {
    let truth: Vec<Option<Pose>> = log.observations.iter().map(|o| o.ground_truth_c_from_o).collect();
    let mut out =
        Reference { kind: "none", poses: Vec::new(), smoothed: None, smoother_time_us: 0.0, warning: None };
    if let Some(smoother) = smoother {
        let twists = twists_per_frame(log);
        let q = if twists.is_some() { 1e-4 } else { 1e-2 };
        let smoother = smoother
            .process_noise(ProcessNoise { linear_psd: q, angular_psd: q })
            .label_prior(log.observations.first().and_then(|o| o.ground_truth_c_from_o));
        let start = Instant::now();
        let result = smoother.smooth(&log.observations, twists.as_deref());
        out.smoother_time_us = start.elapsed().as_secs_f64() * 1e6;
        match result {
            Ok(t)
                if t.prior_chi2_per_interval.unwrap_or(0.0) > MAX_PRIOR_CHI2
                    || t.pixel_chi2_per_point.unwrap_or(0.0) > MAX_PIXEL_CHI2 =>
            {
                out.warning = Some(format!(
                    "the smoother's constant-velocity model does not fit this log (χ² {:.3e} per \
                     interval, {:.3e} per point at σ = {:.3} px): not one smooth motion, so no \
                     smoothed reference",
                    t.prior_chi2_per_interval.unwrap_or(0.0),
                    t.pixel_chi2_per_point.unwrap_or(0.0),
                    t.pixel_std_px
                ));
            }
            Ok(t) => out.smoothed = Some(t),
            Err(e) => out.warning = Some(format!("no smoothed reference: {e}")),
        }
    }
    if log.has_ground_truth() {
        out.kind = "truth";
        out.poses = truth;
    } else if let Some(t) = &out.smoothed {
        out.kind = "smoother";
        out.poses = t.frames.iter().map(|f| Some(f.c_from_o)).collect();
    } else {
        out.poses = vec![None; log.observations.len()];
    }
    out
}

/// The smoother's own row: its errors against the truth (when the log has it), reprojection RMS
/// and its time per frame. `None` when it did not run or does not fit the log.
#[must_use]
pub fn smoother_row(name: &str, log: &Episode, reference: &Reference) -> Option<EvaluationRow> {
    let t = reference.smoothed.as_ref()?;
    let poses: Vec<Option<Pose>> = t.frames.iter().map(|f| Some(f.c_from_o)).collect();
    let truth: Vec<Option<Pose>> = log.observations.iter().map(|o| o.ground_truth_c_from_o).collect();
    let stamps: Vec<f64> = log.observations.iter().map(|o| o.stamp.as_secs()).collect();
    let over_time = errors(&stamps, &poses, &truth);
    let per_frame = reference.smoother_time_us / t.frames.len() as f64;
    Some(EvaluationRow {
        log: name.to_owned(),
        estimator: "smoother".into(),
        filter: "batch".into(),
        reference: if log.has_ground_truth() { "truth" } else { "none" }.into(),
        frames: t.frames.len(),
        estimated: t.frames.len(),
        translation_error_m: Stats::of(over_time.iter().map(|e| e.1).filter(|v| v.is_finite()).collect()),
        rotation_error_deg: Stats::of(over_time.iter().map(|e| e.2).filter(|v| v.is_finite()).collect()),
        reprojection_rms_px: Stats::of(t.frames.iter().filter_map(|f| f.reprojection_rms_px).collect()),
        failures: BTreeMap::new(),
        time_us: Stats::of(vec![per_frame]),
        lag_ms: if log.has_ground_truth() { lag_ms(&stamps, &poses, &truth) } else { None },
        errors_over_time: over_time,
    })
}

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

/// Replays one log through one combination, scored against `reference`.
///
/// # Errors
/// The log has no camera calibration or no target model (both are needed to estimate).
pub fn evaluate(
    name: &str,
    log: &Episode,
    estimator_kind: EstimatorKind,
    filter_kind: FilterKind,
    reference: &Reference,
) -> Result<EvaluationRow, String> {
    let k = log.intrinsics.ok_or("the log has no /camera/calibration")?;
    let target = log.target.clone().ok_or("the log has no /target/model")?;
    let mut est = estimator(estimator_kind, k, &target);
    if estimator_kind != EstimatorKind::Truth
        && log.observations.iter().any(|o| o.points.iter().any(|p| p.id.is_none()))
    {
        // Identical LEDs: the matcher starts from the first frame's ground truth when there is
        // one (else it must find an unambiguous assignment on its own).
        let mut matcher = LedMatcher::new(k, target.clone()).report_mirror(false);
        if let Some(t) = log.observations.first().and_then(|o| o.ground_truth_c_from_o) {
            matcher = matcher.with_prior(t);
        }
        est = Box::new(Matched::new(matcher, est));
    }
    let mut filter: Box<dyn PoseFilter> = match filter_kind {
        FilterKind::None => Box::new(Passthrough::default()),
        FilterKind::CvKalman => Box::new(CvKalman::new()),
    };
    let twists: BTreeMap<u64, Twist> = log.twists.iter().map(|(t, w)| (t.0, *w)).collect();
    let (mut rms, mut times) = (Vec::new(), Vec::new());
    let mut failures = BTreeMap::new();
    let (mut estimated_poses, mut stamps) = (Vec::new(), Vec::new());
    for (i, obs) in log.observations.iter().enumerate() {
        let start = Instant::now();
        let result = est
            .estimate(obs)
            .map_err(|e| error_kind(&e))
            .and_then(|e| filter.update(&e).map_err(|e| format!("Filter{e:?}")));
        times.push(start.elapsed().as_secs_f64() * 1e6);
        match &result {
            Ok(e) => rms.push(e.reprojection_rms_px),
            Err(kind) => *failures.entry(kind.clone()).or_insert(0) += 1,
        }
        estimated_poses.push(result.ok().map(|e| e.c_from_o));
        stamps.push(obs.stamp.as_secs());
        if let Some(next) = log.observations.get(i + 1) {
            let u = twists.get(&obs.stamp.0).copied().unwrap_or_default();
            let dt = next.stamp.as_secs() - obs.stamp.as_secs();
            est.apply_camera_motion(&u, dt);
            filter.apply_camera_motion(&u, dt);
        }
    }
    let estimated = estimated_poses.iter().filter(|p| p.is_some()).count();
    let over_time = errors(&stamps, &estimated_poses, &reference.poses);
    let has_reference = reference.poses.iter().any(Option::is_some);
    Ok(EvaluationRow {
        log: name.to_owned(),
        estimator: value_name(estimator_kind),
        filter: value_name(filter_kind),
        reference: reference.kind.into(),
        frames: log.observations.len(),
        estimated,
        translation_error_m: Stats::of(over_time.iter().map(|e| e.1).filter(|v| v.is_finite()).collect()),
        rotation_error_deg: Stats::of(over_time.iter().map(|e| e.2).filter(|v| v.is_finite()).collect()),
        reprojection_rms_px: Stats::of(rms),
        failures,
        time_us: Stats::of(times),
        lag_ms: if has_reference { lag_ms(&stamps, &estimated_poses, &reference.poses) } else { None },
        errors_over_time: over_time,
    })
}

/// The `--plot` figure of one log's rows: translation and rotation error against time, one line
/// per estimator × filter.
#[must_use]
pub fn panels(rows: &[&EvaluationRow]) -> Vec<crate::plot::Panel> {
    use crate::plot::{Panel, Series};
    let reference = rows.iter().find(|r| r.estimator != "smoother").map_or("truth", |r| r.reference.as_str());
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
    let _ = writeln!(
        out,
        "{:<18} {:<8} {:<9} {:<8} {:>6} {:>6}  {:>22}  {:>20}  {:>7}  {:>13}  {:>7}  failures",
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
        let name: String = r.log.chars().rev().take(18).collect::<Vec<_>>().into_iter().rev().collect();
        let _ = writeln!(
            out,
            "{name:<18} {:<8} {:<9} {:<8} {:>6} {:>6}  {t:>22}  {a:>20}  {rms:>7}  {time:>13}  {lag:>7}  {failures}",
            r.estimator,
            r.filter,
            r.reference,
            r.frames,
            r.frames - r.estimated
        );
    }
    out
}

/// The rows as CSV (one line per row, statistics flattened).
#[must_use]
pub fn csv(rows: &[EvaluationRow]) -> String {
    let mut out = String::from(
        "log,estimator,filter,reference,frames,estimated,t_err_median_m,t_err_p95_m,t_err_max_m,r_err_median_deg,r_err_p95_deg,r_err_max_deg,rms_median_px,time_median_us,time_p99_us,lag_ms,failures\n",
    );
    let f = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:e}"));
    for r in rows {
        let t = r.translation_error_m;
        let a = r.rotation_error_deg;
        let failures = r.failures.iter().map(|(k, n)| format!("{k}:{n}")).collect::<Vec<_>>().join(";");
        out += &format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            r.log.replace(',', "_"),
            r.estimator,
            r.filter,
            r.reference,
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
            failures
        );
    }
    out
}
