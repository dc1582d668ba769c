//! `pbvs evaluate`: replay recorded LED points through estimator × filter combinations.
//!
//! Each log's frames go, in order and with their own timestamps, through a fresh estimator and
//! filter; the logged commanded twists are the control input. Against ground truth (when the log
//! has it): translation and rotation error (median, p95, max); always: reprojection RMS, frames
//! failed and why, compute time per frame (median, p99, wall clock of estimate + filter), and the
//! estimation lag — the time shift that best aligns the estimated with the true translation.

use std::collections::BTreeMap;
use std::time::Instant;

use pbvs_core::{EstimateError, LedTarget, PinholeIntrinsics, Pose, PoseEstimator, PoseFilter, Twist};
use pbvs_datasets::Episode;
use pbvs_estimators::{CvKalman, FeatureEkf, LedMatcher, LmPnp, Matched, Passthrough, Posit, TruthEstimator};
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
    /// Frames in the log.
    pub frames: usize,
    /// Frames with an estimate.
    pub estimated: usize,
    /// Translation error against ground truth (m).
    pub translation_error_m: Option<Stats>,
    /// Rotation error against ground truth (degrees).
    pub rotation_error_deg: Option<Stats>,
    /// Reprojection RMS of the estimates (px).
    pub reprojection_rms_px: Option<Stats>,
    /// Failed frames by error kind.
    pub failures: BTreeMap<String, usize>,
    /// Compute time of estimate + filter per frame (µs).
    pub time_us: Option<Stats>,
    /// Shift (ms) that best aligns the estimated translation with the truth (positive: behind).
    pub lag_ms: Option<f64>,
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

/// Replays one log through one combination.
///
/// # Errors
/// The log has no camera calibration or no target model (both are needed to estimate).
pub fn evaluate(
    name: &str,
    log: &Episode,
    estimator_kind: EstimatorKind,
    filter_kind: FilterKind,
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
    let (mut t_err, mut r_err, mut rms, mut times) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut failures = BTreeMap::new();
    let (mut estimated_poses, mut true_poses, mut stamps) = (Vec::new(), Vec::new(), Vec::new());
    for (i, obs) in log.observations.iter().enumerate() {
        let start = Instant::now();
        let result = est
            .estimate(obs)
            .map_err(|e| error_kind(&e))
            .and_then(|e| filter.update(&e).map_err(|e| format!("Filter{e:?}")));
        times.push(start.elapsed().as_secs_f64() * 1e6);
        match &result {
            Ok(e) => {
                rms.push(e.reprojection_rms_px);
                if let Some(t) = &obs.ground_truth_c_from_o {
                    t_err.push((e.c_from_o.translation.vector - t.translation.vector).norm());
                    r_err.push(e.c_from_o.rotation.angle_to(&t.rotation).to_degrees());
                }
            }
            Err(kind) => *failures.entry(kind.clone()).or_insert(0) += 1,
        }
        estimated_poses.push(result.ok().map(|e| e.c_from_o));
        true_poses.push(obs.ground_truth_c_from_o);
        stamps.push(obs.stamp.as_secs());
        if let Some(next) = log.observations.get(i + 1) {
            let u = twists.get(&obs.stamp.0).copied().unwrap_or_default();
            let dt = next.stamp.as_secs() - obs.stamp.as_secs();
            est.apply_camera_motion(&u, dt);
            filter.apply_camera_motion(&u, dt);
        }
    }
    let estimated = estimated_poses.iter().filter(|p| p.is_some()).count();
    Ok(EvaluationRow {
        log: name.to_owned(),
        estimator: value_name(estimator_kind),
        filter: value_name(filter_kind),
        frames: log.observations.len(),
        estimated,
        translation_error_m: Stats::of(t_err),
        rotation_error_deg: Stats::of(r_err),
        reprojection_rms_px: Stats::of(rms),
        failures,
        time_us: Stats::of(times),
        lag_ms: if log.has_ground_truth() { lag_ms(&stamps, &estimated_poses, &true_poses) } else { None },
    })
}

/// The table `pbvs evaluate` prints.
#[must_use]
pub fn table(rows: &[EvaluationRow]) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<18} {:<6} {:<9} {:>6} {:>6}  {:>22}  {:>20}  {:>7}  {:>13}  {:>7}  failures",
        "log",
        "est.",
        "filter",
        "frames",
        "failed",
        "t error mm (med/p95/max)",
        "r error ° (med/p95/max)",
        "rms px",
        "µs (med/p99)",
        "lag ms"
    );
    for r in rows {
        let t = r.translation_error_m.map_or("no ground truth".to_owned(), |s| {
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
            "{name:<18} {:<6} {:<9} {:>6} {:>6}  {t:>22}  {a:>20}  {rms:>7}  {time:>13}  {lag:>7}  {failures}",
            r.estimator,
            r.filter,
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
        "log,estimator,filter,frames,estimated,t_err_median_m,t_err_p95_m,t_err_max_m,r_err_median_deg,r_err_p95_deg,r_err_max_deg,rms_median_px,time_median_us,time_p99_us,lag_ms,failures\n",
    );
    let f = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:e}"));
    for r in rows {
        let t = r.translation_error_m;
        let a = r.rotation_error_deg;
        let failures = r.failures.iter().map(|(k, n)| format!("{k}:{n}")).collect::<Vec<_>>().join(";");
        out += &format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            r.log.replace(',', "_"),
            r.estimator,
            r.filter,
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
