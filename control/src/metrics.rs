//! The paper's figures of merit for an episode, computed step by step (so a streamed run of any
//! length needs no stored steps).
//!
//! ```text
//! residual_k(frac):  ‖x_k‖ ≤ max(frac·‖x_0‖, 1e-9 m)  and  ‖y_k‖ ≤ max(frac·‖y_0‖, 1e-9)   (true states)
//! straightness:      max_k ‖x_k − (x_k·d) d‖,  d = x_0/‖x_0‖   (distance from the chord to the goal)
//! ```
//! The absolute floors make a start at the goal (or a pure translation, `y_0 = 0`) count as
//! reached at once instead of never: below a nanometre the residual is round-off.

use pbvs_core::{PbvsState, nalgebra::Vector3};

use crate::{Episode, StepRecord};

/// Below these, a residual counts as zero (m, and the dimensionless `y`).
const RESIDUAL_FLOOR: f64 = 1e-9;

/// x(0), y(0), convergence iterations, final error and path straightness of an episode. The
/// fields from the truth are `None` when the plant had no ground truth (a real robot).
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeSummary {
    /// x(0) as measured by the estimator (the paper's table gives the sensor's reading), m.
    pub x0_measured: Option<Vector3<f64>>,
    /// y(0) as measured.
    pub y0_measured: Option<Vector3<f64>>,
    /// True x(0) (m).
    pub x0_true: Option<Vector3<f64>>,
    /// True y(0).
    pub y0_true: Option<Vector3<f64>>,
    /// First iteration at which both residuals are ≤ 10 %.
    pub iterations_to_10_percent: Option<usize>,
    /// First iteration at which both residuals are ≤ 1 %.
    pub iterations_to_1_percent: Option<usize>,
    /// First iteration at which `‖x‖ ≤ 1 mm`.
    pub iterations_to_1_mm: Option<usize>,
    /// Final true `‖x‖` (m).
    pub final_translation_error_m: Option<f64>,
    /// Final true rotation angle θ (rad).
    pub final_rotation_error_rad: Option<f64>,
    /// Largest distance of the true camera path from the straight line to the goal (m).
    pub max_path_deviation_m: Option<f64>,
    /// Iterations run.
    pub iterations: usize,
    /// Frames on which the estimator failed.
    pub estimator_failures: usize,
}

fn theta(state: &PbvsState) -> f64 {
    state.y.norm().atan2(state.cos_theta())
}

/// Builds an [`EpisodeSummary`] one step at a time.
#[derive(Clone, Debug, Default)]
pub struct SummaryBuilder {
    x0_measured: Option<Vector3<f64>>,
    y0_measured: Option<Vector3<f64>>,
    start: Option<(Vector3<f64>, Vector3<f64>)>,
    states: usize,
    to_10: Option<usize>,
    to_1: Option<usize>,
    to_1_mm: Option<usize>,
    deviation: f64,
    iterations: usize,
    failures: usize,
}

impl SummaryBuilder {
    /// No step yet.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    fn true_state(&mut self, s: &PbvsState) {
        let (x0, y0) = *self.start.get_or_insert((s.x, s.y));
        let k = self.states;
        self.states += 1;
        let reached = |frac: f64| {
            s.x.norm() <= (frac * x0.norm()).max(RESIDUAL_FLOOR)
                && s.y.norm() <= (frac * y0.norm()).max(RESIDUAL_FLOOR)
        };
        let finite = x0.iter().chain(y0.iter()).all(|v| v.is_finite());
        if finite && self.to_10.is_none() && reached(0.1) {
            self.to_10 = Some(k);
        }
        if finite && self.to_1.is_none() && reached(0.01) {
            self.to_1 = Some(k);
        }
        if self.to_1_mm.is_none() && s.x.norm() <= 1e-3 {
            self.to_1_mm = Some(k);
        }
        let off_line = x0.try_normalize(1e-15).map_or(s.x.norm(), |d| (s.x - d * s.x.dot(&d)).norm());
        self.deviation = self.deviation.max(off_line);
    }

    /// Adds one step.
    pub fn push(&mut self, step: &StepRecord) {
        if self.iterations == 0 {
            self.x0_measured = step.estimated_state.map(|e| e.x);
            self.y0_measured = step.estimated_state.map(|e| e.y);
        }
        self.iterations += 1;
        self.failures += usize::from(step.estimator_error.is_some());
        if let Some(s) = &step.true_state {
            self.true_state(s);
        }
    }

    /// The summary, given the true state after the last step (`None` without ground truth).
    #[must_use]
    pub fn finish(mut self, final_true_state: Option<&PbvsState>) -> EpisodeSummary {
        if let Some(s) = final_true_state {
            self.true_state(s);
        }
        let truth = self.start.is_some();
        EpisodeSummary {
            x0_measured: self.x0_measured,
            y0_measured: self.y0_measured,
            x0_true: self.start.map(|s| s.0),
            y0_true: self.start.map(|s| s.1),
            iterations_to_10_percent: self.to_10,
            iterations_to_1_percent: self.to_1,
            iterations_to_1_mm: self.to_1_mm,
            final_translation_error_m: final_true_state.map(|s| s.x.norm()),
            final_rotation_error_rad: final_true_state.map(theta),
            max_path_deviation_m: truth.then_some(self.deviation),
            iterations: self.iterations,
            estimator_failures: self.failures,
        }
    }
}

impl EpisodeSummary {
    /// Summarises an episode.
    #[must_use]
    pub fn of(episode: &Episode) -> Self {
        let mut b = SummaryBuilder::new();
        for s in &episode.steps {
            b.push(s);
        }
        b.finish(episode.final_true_state.as_ref())
    }
}
