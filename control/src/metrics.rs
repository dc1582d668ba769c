//! The paper's figures of merit for an episode.
//!
//! ```text
//! residual_k(frac):  ‖x_k‖ ≤ frac·‖x_0‖  and  ‖y_k‖ ≤ frac·‖y_0‖        (true states)
//! straightness:      max_k ‖x_k − (x_k·d) d‖,  d = x_0/‖x_0‖   (distance from the chord to the goal)
//! ```

use pbvs_core::{PbvsState, nalgebra::Vector3};

use crate::Episode;

/// x(0), y(0), convergence iterations, final error and path straightness of an episode.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeSummary {
    /// x(0) as measured by the estimator (the paper's table gives the sensor's reading), m.
    pub x0_measured: Option<Vector3<f64>>,
    /// y(0) as measured.
    pub y0_measured: Option<Vector3<f64>>,
    /// True x(0) (m).
    pub x0_true: Vector3<f64>,
    /// True y(0).
    pub y0_true: Vector3<f64>,
    /// First iteration at which both residuals are ≤ 10 %.
    pub iterations_to_10_percent: Option<usize>,
    /// First iteration at which both residuals are ≤ 1 %.
    pub iterations_to_1_percent: Option<usize>,
    /// First iteration at which `‖x‖ ≤ 1 mm`.
    pub iterations_to_1_mm: Option<usize>,
    /// Final true `‖x‖` (m).
    pub final_translation_error_m: f64,
    /// Final true rotation angle θ (rad).
    pub final_rotation_error_rad: f64,
    /// Largest distance of the true camera path from the straight line to the goal (m).
    pub max_path_deviation_m: f64,
    /// Iterations run.
    pub iterations: usize,
    /// Frames on which the estimator failed.
    pub estimator_failures: usize,
}

fn theta(state: &PbvsState) -> f64 {
    state.y.norm().atan2(state.cos_theta())
}

impl EpisodeSummary {
    /// Summarises an episode.
    #[must_use]
    pub fn of(episode: &Episode) -> Self {
        let first = episode.steps.first();
        let x0 = first.map_or(episode.final_true_state.x, |s| s.true_state.x);
        let y0 = first.map_or(episode.final_true_state.y, |s| s.true_state.y);
        let reach = |frac: f64| {
            episode
                .true_states()
                .position(|s| s.x.norm() <= frac * x0.norm() && s.y.norm() <= frac * y0.norm())
        };
        let direction = x0.try_normalize(1e-15);
        let max_path_deviation_m = episode
            .true_states()
            .map(|s| direction.map_or(s.x.norm(), |d| (s.x - d * s.x.dot(&d)).norm()))
            .fold(0.0, f64::max);
        Self {
            x0_measured: first.and_then(|s| s.estimated_state.map(|e| e.x)),
            y0_measured: first.and_then(|s| s.estimated_state.map(|e| e.y)),
            x0_true: x0,
            y0_true: y0,
            iterations_to_10_percent: reach(0.1),
            iterations_to_1_percent: reach(0.01),
            iterations_to_1_mm: episode.true_states().position(|s| s.x.norm() <= 1e-3),
            final_translation_error_m: episode.final_true_state.x.norm(),
            final_rotation_error_rad: theta(&episode.final_true_state),
            max_path_deviation_m,
            iterations: episode.steps.len(),
            estimator_failures: episode.steps.iter().filter(|s| s.estimator_error.is_some()).count(),
        }
    }
}
