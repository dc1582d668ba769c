//! Correspondence for identical LEDs: which image point is which LED.
//!
//! The paper's LEDs are indistinguishable and the paper picks "the best matching using a
//! spatio-temporal filter". [`LedMatcher`] does that by exhaustive search over the injective
//! assignments of the `m` image points to the `n ≤ 8` LEDs (24 for the tetrahedron):
//!
//! ```text
//! with a prior ᶜT̂ₒ (the previous pose, moved by the commanded twist):
//!     r_j = uv_j − π(ᶜT̂ₒ · P_σ(j)),  cost(σ) = (Σ_j ‖r_j‖² − ‖Σ_j r_j‖²/m)/m
//!                                  (px², temporal consistency, blind to a uniform image shift)
//!     best σ; if the runner-up is within 2× in RMS, the two are re-ranked by
//!     temporal² + POSIT reprojection² (the geometry breaks the tie; m ≥ 4)
//! without a prior (the first frame):
//!     cost(σ) = POSIT(σ) reprojection RMS²                 (needs m ≥ 4)
//!     the best and the next assignment with a *different pose*; equal ⇒ Ambiguous
//! ```
//!
//! The regular tetrahedron makes the first frame hopeless without a prior: its 12 rotational
//! symmetries are 12 even relabellings that fit exactly, and the 12 odd relabellings give the
//! depth-reversed **mirror** pose, which fits within a fraction of a pixel at 1.2 m
//! (`docs/posit.md`). So the matcher needs a prior to start (the robot knows
//! roughly where it starts), reports the best and second-best costs, and, for 4 points on a
//! 4-LED target, the mirror pose and its best (LM) reprojection error, so a user can see how close
//! the wrong answer is.

use pbvs_core::{
    EstimateError, LedPoint, LedTarget, Observation, PinholeIntrinsics, Pose, PoseEstimate, PoseEstimator,
    Timestamp, Twist, nalgebra::Point2,
};

use crate::{LmPnp, Posit};

/// The largest target searched exhaustively.
pub const MAX_EXHAUSTIVE_LEDS: usize = 8;

/// The depth-reversed alternative of a 4-point tetrahedron frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MirrorPose {
    /// Its pose (LM-refined from POSIT on the best odd relabelling).
    pub c_from_o: Pose,
    /// Its reprojection RMS (px); compare with the chosen pose's.
    pub rms_px: f64,
}

/// What the last assignment found.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct MatchReport {
    /// Whether the temporal prior decided (else the reprojection search did).
    pub used_prior: bool,
    /// Cost of the chosen assignment, as an RMS in px (temporal distance, or reprojection).
    pub best_cost_px: f64,
    /// Cost of the runner-up (px): with a prior, the next assignment; without, the best assignment
    /// giving a different pose. Its distance from `best_cost_px` is the margin of the choice.
    pub second_cost_px: f64,
    /// POSIT reprojection RMS of the chosen assignment (px); `NaN` with fewer than 4 points.
    pub reprojection_rms_px: f64,
    /// The mirror pose, for 4 points on a 4-LED target when enabled.
    pub mirror: Option<MirrorPose>,
}

/// Assigns LED ids to unlabeled image points.
#[derive(Clone, Debug)]
pub struct LedMatcher {
    intrinsics: PinholeIntrinsics,
    target: LedTarget,
    posit: Posit,
    lm: LmPnp,
    prior: Option<Pose>,
    report_mirror: bool,
    min_separation_px: f64,
    projected: Vec<Option<Point2<f64>>>,
    scratch: Observation,
    last: MatchReport,
}

/// The shift-compensated temporal cost of one assignment: `Σ‖r_j‖² − ‖Σ r_j‖²/m` with
/// `r_j = uv_j − q_σ(j)` (for `m ≥ 3`; plain `Σ‖r_j‖²` below), so a prior that is off by a uniform
/// image shift — the usual error of a pose prior, a small camera rotation — still ranks the
/// assignments by the *shape* of the point pattern.
fn temporal_cost(points: &[LedPoint], projected: &[Option<Point2<f64>>], assignment: &[usize]) -> f64 {
    let mut sum = pbvs_core::nalgebra::Vector2::zeros();
    let mut sq = 0.0;
    for (p, &i) in points.iter().zip(assignment) {
        let Some(q) = projected[i] else { return f64::INFINITY };
        let r = p.uv - q;
        sum += r;
        sq += r.norm_squared();
    }
    let m = assignment.len();
    if m >= 3 { sq - sum.norm_squared() / m as f64 } else { sq }
}

impl LedMatcher {
    /// A matcher for a camera and a target (at most [`MAX_EXHAUSTIVE_LEDS`] LEDs), with no prior.
    #[must_use]
    pub fn new(intrinsics: PinholeIntrinsics, target: LedTarget) -> Self {
        Self {
            posit: Posit::new(intrinsics, target.clone()),
            lm: LmPnp::new(intrinsics, target.clone()),
            intrinsics,
            target,
            prior: None,
            report_mirror: true,
            min_separation_px: 1.0,
            projected: Vec::new(),
            scratch: Observation::default(),
            last: MatchReport::default(),
        }
    }

    /// Starts from a known approximate pose. Default: none (the first frame then needs a
    /// non-symmetric target, or fails with `Ambiguous`).
    #[must_use]
    pub fn with_prior(mut self, c_from_o: Pose) -> Self {
        self.prior = Some(c_from_o);
        self
    }

    /// Whether to compute the mirror pose (12 POSIT + LM runs per frame). Default: true.
    #[must_use]
    pub fn report_mirror(mut self, on: bool) -> Self {
        self.report_mirror = on;
        self
    }

    /// Without a prior, the smallest margin (px, in reprojection RMS) between the best assignment
    /// and the best one with a different pose for the choice to count as unambiguous. Default: 1.
    #[must_use]
    pub fn min_separation_px(mut self, px: f64) -> Self {
        self.min_separation_px = px;
        self
    }

    /// Replaces the prior (e.g. with the latest estimate); `None` forgets it.
    pub fn set_prior(&mut self, c_from_o: Option<Pose>) {
        self.prior = c_from_o;
    }

    /// Moves the prior by the camera's commanded motion: `ᶜT̂ₒ ← exp(−U·dt)·ᶜT̂ₒ`.
    pub fn predict(&mut self, camera_twist: &Twist, dt_secs: f64) {
        if let Some(p) = &mut self.prior {
            *p = camera_twist.scaled(-1.0).exp(dt_secs) * *p;
        }
    }

    /// The report of the last assignment.
    #[must_use]
    pub fn last_report(&self) -> MatchReport {
        self.last
    }

    /// Writes into `out` the observation with every point labelled.
    ///
    /// # Errors
    /// * `NonFinitePixel`;
    /// * `TooFewPoints`: without a prior 4 points are needed; with one, at least one LED of the
    ///   prior must project in front of the camera;
    /// * `Degenerate` when the target has more than [`MAX_EXHAUSTIVE_LEDS`] LEDs, or the image has
    ///   more points than the target has LEDs;
    /// * `Ambiguous` without a prior when two assignments with different poses fit equally well.
    pub fn assign(
        &mut self,
        observation: &Observation,
        out: &mut Observation,
    ) -> Result<MatchReport, EstimateError> {
        let (m, n) = (observation.points.len(), self.target.len());
        if let Some(index) =
            observation.points.iter().position(|p| !(p.uv.x.is_finite() && p.uv.y.is_finite()))
        {
            return Err(EstimateError::NonFinitePixel { index });
        }
        if n > MAX_EXHAUSTIVE_LEDS || m > n {
            return Err(EstimateError::Degenerate {
                reason: "more image points than LEDs, or a target too large for the exhaustive matcher",
                condition: f64::INFINITY,
            });
        }
        let mut report = MatchReport { reprojection_rms_px: f64::NAN, ..MatchReport::default() };
        let assignment = if let Some(prior) = self.prior {
            self.projected.clear();
            self.projected
                .extend(self.target.points_in_object().iter().map(|p| self.intrinsics.project(&(prior * p))));
            let (projected, points) = (&self.projected, &observation.points);
            let (mut best, mut second) = ([0usize; MAX_EXHAUSTIVE_LEDS], [0usize; MAX_EXHAUSTIVE_LEDS]);
            let (mut best_cost, mut second_cost) = (f64::INFINITY, f64::INFINITY);
            let mut slots = [0usize; MAX_EXHAUSTIVE_LEDS];
            permutations(&mut slots[..m], n, 0, 0, &mut |a| {
                let c = temporal_cost(points, projected, a);
                if c < best_cost {
                    (second_cost, second) = (best_cost, best);
                    best_cost = c;
                    best[..m].copy_from_slice(a);
                } else if c < second_cost {
                    second_cost = c;
                    second[..m].copy_from_slice(a);
                }
            });
            if !best_cost.is_finite() {
                return Err(EstimateError::TooFewPoints { required: 4, actual: 0 });
            }
            report.used_prior = true;
            let per_point = |c: f64| (c.max(0.0) / m.max(1) as f64).sqrt();
            report.best_cost_px = per_point(best_cost);
            report.second_cost_px = per_point(second_cost);
            // When the prior barely separates the two leading assignments (RMS within 2×), let the
            // geometry decide: score each by temporal² + POSIT reprojection².
            if m >= 4 && second_cost.is_finite() && second_cost < 4.0 * best_cost {
                let a = self.combined_score(observation, &best[..m], per_point(best_cost));
                let b = self.combined_score(observation, &second[..m], per_point(second_cost));
                if b < a {
                    std::mem::swap(&mut best, &mut second);
                    std::mem::swap(&mut report.best_cost_px, &mut report.second_cost_px);
                }
            }
            best
        } else {
            self.search_by_reprojection(observation, &mut report)?
        };
        out.stamp = observation.stamp;
        out.ground_truth_c_from_o = observation.ground_truth_c_from_o;
        out.points.clear();
        label(&observation.points, &assignment[..m], &mut out.points);
        if m >= 4 {
            report.reprojection_rms_px = match self.posit.estimate(out) {
                Ok(e) => e.reprojection_rms_px,
                Err(EstimateError::NotConverged { rms_px, .. }) => rms_px,
                Err(_) => f64::NAN,
            };
        }
        if self.report_mirror && m == 4 && n == 4 {
            report.mirror = self.mirror(out);
        }
        self.last = report;
        Ok(report)
    }

    /// `temporal² + reprojection²` (px²) of one assignment; ∞ when POSIT fails on it.
    fn combined_score(&mut self, observation: &Observation, assignment: &[usize], temporal_px: f64) -> f64 {
        let mut scratch = std::mem::take(&mut self.scratch);
        scratch.points.clear();
        label(&observation.points, assignment, &mut scratch.points);
        let rms = self.posit.estimate(&scratch).map_or(f64::INFINITY, |e| e.reprojection_rms_px);
        self.scratch = scratch;
        temporal_px * temporal_px + rms * rms
    }

    /// Exhaustive search by POSIT reprojection (no prior).
    fn search_by_reprojection(
        &mut self,
        observation: &Observation,
        report: &mut MatchReport,
    ) -> Result<[usize; MAX_EXHAUSTIVE_LEDS], EstimateError> {
        let (m, n) = (observation.points.len(), self.target.len());
        if m < 4 {
            return Err(EstimateError::TooFewPoints { required: 4, actual: m });
        }
        let mut best: Option<([usize; MAX_EXHAUSTIVE_LEDS], f64, Pose)> = None;
        let mut second = f64::INFINITY;
        let mut assignment = [0usize; MAX_EXHAUSTIVE_LEDS];
        let mut scratch = std::mem::take(&mut self.scratch);
        let mut visit = |assignment: &[usize], posit: &mut Posit| {
            scratch.points.clear();
            label(&observation.points, assignment, &mut scratch.points);
            let Ok(e) = posit.estimate(&scratch) else { return };
            let rms = e.reprojection_rms_px;
            match &best {
                Some((_, b, pose)) if rms >= *b => {
                    if !same_pose(pose, &e.c_from_o) {
                        second = second.min(rms);
                    }
                }
                _ => {
                    if let Some((_, b, pose)) = &best
                        && !same_pose(pose, &e.c_from_o)
                    {
                        second = second.min(*b);
                    }
                    let mut a = [0usize; MAX_EXHAUSTIVE_LEDS];
                    a[..assignment.len()].copy_from_slice(assignment);
                    best = Some((a, rms, e.c_from_o));
                }
            }
        };
        permutations(&mut assignment[..m], n, 0, 0, &mut |a| visit(a, &mut self.posit));
        self.scratch = scratch;
        let (chosen, best_rms, _) = best.ok_or(EstimateError::Degenerate {
            reason: "no LED assignment gives a POSIT pose",
            condition: f64::INFINITY,
        })?;
        report.best_cost_px = best_rms;
        report.second_cost_px = second;
        if second - best_rms < self.min_separation_px {
            return Err(EstimateError::Ambiguous { best_rms_px: best_rms, second_rms_px: second });
        }
        Ok(chosen)
    }

    /// The best odd relabelling of a labelled 4-point frame, refined by LM.
    fn mirror(&mut self, labelled: &Observation) -> Option<MirrorPose> {
        const ODD: [[usize; 4]; 12] = [
            [1, 0, 2, 3],
            [2, 1, 0, 3],
            [3, 1, 2, 0],
            [0, 2, 1, 3],
            [0, 3, 2, 1],
            [0, 1, 3, 2],
            [1, 2, 3, 0],
            [1, 3, 0, 2],
            [2, 0, 3, 1],
            [2, 3, 1, 0],
            [3, 0, 1, 2],
            [3, 2, 0, 1],
        ];
        let mut best: Option<MirrorPose> = None;
        let mut scratch = std::mem::take(&mut self.scratch);
        for tau in ODD {
            scratch.stamp = labelled.stamp;
            scratch.points.clear();
            scratch.points.extend(
                labelled
                    .points
                    .iter()
                    .map(|p| LedPoint { id: p.id.map(|i| tau[i as usize] as u32), uv: p.uv }),
            );
            let Ok(e) = self.lm.estimate(&scratch) else { continue };
            if best.is_none_or(|b| e.reprojection_rms_px < b.rms_px) {
                best = Some(MirrorPose { c_from_o: e.c_from_o, rms_px: e.reprojection_rms_px });
            }
        }
        self.scratch = scratch;
        best
    }
}

/// Appends `points` to `out` with point `j` labelled LED `assignment[j]`.
fn label(points: &[LedPoint], assignment: &[usize], out: &mut Vec<LedPoint>) {
    out.extend(points.iter().zip(assignment).map(|(p, &i)| LedPoint { id: Some(i as u32), uv: p.uv }));
}

/// Two poses within 1 mm and 0.1°.
fn same_pose(a: &Pose, b: &Pose) -> bool {
    (a.translation.vector - b.translation.vector).norm() < 1e-3
        && a.rotation.angle_to(&b.rotation) < 0.1f64.to_radians()
}

/// Calls `f` with every injective map of `slots.len()` points into `0..n`.
fn permutations(slots: &mut [usize], n: usize, j: usize, used: u32, f: &mut dyn FnMut(&[usize])) {
    if j == slots.len() {
        f(slots);
        return;
    }
    for i in 0..n {
        if used & (1 << i) == 0 {
            slots[j] = i;
            permutations(slots, n, j + 1, used | (1 << i), f);
        }
    }
}

/// Any estimator fed through a [`LedMatcher`]: labels unlabeled points, then estimates, and uses
/// each estimate (moved by the commanded twist) as the next frame's prior.
#[derive(Clone, Debug)]
pub struct Matched<E> {
    matcher: LedMatcher,
    inner: E,
    labelled: Observation,
}

impl<E: PoseEstimator> Matched<E> {
    /// Wraps `inner` behind `matcher`.
    #[must_use]
    pub fn new(matcher: LedMatcher, inner: E) -> Self {
        Self { matcher, inner, labelled: Observation::default() }
    }

    /// The matcher (for its last report).
    #[must_use]
    pub fn matcher(&self) -> &LedMatcher {
        &self.matcher
    }
}

impl<E: PoseEstimator> PoseEstimator for Matched<E> {
    /// # Errors
    /// The matcher's errors ([`LedMatcher::assign`]), then the inner estimator's.
    fn estimate(&mut self, observation: &Observation) -> Result<PoseEstimate, EstimateError> {
        let result = if observation.points.iter().all(|p| p.id.is_some()) {
            self.inner.estimate(observation)
        } else {
            self.matcher.assign(observation, &mut self.labelled)?;
            self.inner.estimate(&self.labelled)
        };
        if let Ok(e) = &result {
            self.matcher.set_prior(Some(e.c_from_o));
        }
        result
    }

    fn min_points(&self) -> usize {
        self.inner.min_points()
    }

    fn apply_camera_motion(&mut self, camera_twist: &Twist, start: Timestamp, dt_secs: f64) {
        self.matcher.predict(camera_twist, dt_secs);
        self.inner.apply_camera_motion(camera_twist, start, dt_secs);
    }

    fn reset(&mut self) {
        self.inner.reset();
    }

    fn name(&self) -> &str {
        self.inner.name()
    }
}
