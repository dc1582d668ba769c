//! The iterated EKF's update (Bell & Cathey 1993, *The iterated Kalman filter update as a
//! Gauss–Newton method*, IEEE TAC 38(2); estimator `iekf`, [`FeatureEkf::iekf`]). The
//! EKF linearises the projection once, at the prediction; under a large innovation (a latency or
//! model error, a fast start) that linearisation is far from the posterior and the update
//! overshoots. The iterated update instead minimises the update's own cost by Gauss–Newton on the
//! manifold, with the same state, motion model, noise adaptation and gate:
//!
//! ```text
//! cost(δ)  = ½ δᵀ P_pp⁻¹ δ + ½ Σ_i ‖z_i − π(exp(δ)·T⁻ P_i)‖² / r,     r = σ² + σ_m²
//! step     at δ_j: H̃_i = J_i(exp(δ_j)T⁻)·𝒥(δ_j)   (𝒥 the SE(3) left Jacobian: ∂ of exp(δ)T⁻ in δ)
//!          A = P_pp⁻¹ + Σ H̃_iᵀH̃_i / r,   δ_{j+1} = A⁻¹ Σ H̃_iᵀ (ν_i + H̃_i δ_j) / r
//! stop     when the step's length in the posterior metric (δ_{j+1} − δ_j)ᵀ A (δ_{j+1} − δ_j)
//!          is below `update_tolerance`² (default 10⁻³ of a σ), or after `max` iterations
//! velocity δw = P_vp P_pp⁻¹ δ           (the measurement sees only the pose)
//! P⁺       = P − G (P_pp − A⁻¹) Gᵀ,  G = P_·p P_pp⁻¹, then moved to the corrected pose's tangent
//!          by 𝒥(δ) on the pose rows (the error-state reset)
//! ```
//! With one iteration this is the EKF's update (the batch form; the EKF fuses points one at a
//! time, equal for one linearisation). With an uninformative prior it is the frame's own
//! maximum-likelihood pose (LM PnP's). The frame's NIS is `νᵀS⁻¹ν` of all fused points at the
//! prediction, by Woodbury: `Σ‖ν_i‖²/r − gᵀA₀⁻¹g`, `g = Σ H_iᵀν_i/r`.

use pbvs_core::{
    EstimateError, PoseEstimate,
    nalgebra::{Matrix6, Vector2, Vector6},
};

use super::{FeatureEkf, correct_pose};
use crate::{projection::project_with_jacobian, se3_cv::Se3Cv, small_linalg::Cholesky6};

/// The iterated EKF's default cap on Gauss–Newton steps per update: it stops on the step size
/// first, after two or three steps on noisy frames.
pub const IEKF_DEFAULT_MAX_ITERATIONS: usize = 10;

impl FeatureEkf {
    /// The iterated update of the predicted `state` (module docs), with the frame's predictions
    /// at `T⁻` already in `self.predictions`.
    pub(super) fn iterated_update(
        &mut self,
        mut state: Se3Cv,
        max: usize,
    ) -> Result<PoseEstimate, EstimateError> {
        let r = self.pixel_std_px * self.pixel_std_px + self.model_var;
        let p_pp: Matrix6<f64> = state.p.fixed_view::<6, 6>(0, 0).into_owned();
        let mut update = self.gate_at_prediction(&p_pp, r);
        let Some(prior) = Cholesky6::new(&p_pp) else { return Err(self.lose_track(&state)) };
        let prior_info = prior.inverse();
        let t_prior = state.c_from_o;
        // the Gauss–Newton iterate δ (prior tangent), its factor A, and the residuals there
        let mut delta = Vector6::zeros();
        // the factor of the information A at the last linearisation (none before the first)
        let mut factor: Option<Cholesky6> = None;
        let mut sum_sq = 0.0;
        loop {
            // at the prediction (δ = 0) 𝒥 = I and the linearisation is the one already made
            let first = update.iterations == 0;
            let (jl, t_j) = if first {
                (Matrix6::identity(), t_prior)
            } else {
                let xi = pbvs_core::twist_from_vector(&delta);
                (xi.left_jacobian(), xi.exp(1.0) * t_prior)
            };
            // A and Σ H̃ᵀ(ν + H̃δ)/r (at the prediction δ = 0: g = Σ Hᵀν/r, the NIS's)
            let (mut a, mut rhs) = (prior_info, Vector6::zeros());
            let mut ss = 0.0;
            let mut behind = false;
            for (i, c) in self.correspondences.iter().enumerate() {
                if !self.accepted[i] {
                    continue;
                }
                let linearised = if first {
                    Some(self.predictions[i])
                } else {
                    project_with_jacobian(&self.intrinsics, &(t_j * c.point_in_object))
                };
                let Some((uv, j)) = linearised else {
                    behind = true;
                    break;
                };
                let nu = Vector2::new(c.uv.x - uv.x, c.uv.y - uv.y);
                let h = if first { j } else { j * jl };
                let ht = h.transpose() / r;
                a += ht * h;
                rhs += ht * if first { nu } else { nu + h * delta };
                ss += nu.norm_squared();
            }
            // An iterate that puts a fused LED behind the camera is not taken: the previous one
            // (and its linearisation) stands.
            let next = if behind { None } else { Cholesky6::new(&a) };
            let Some(next_factor) = next else { break };
            if update.iterations == 0 {
                // the frame's NIS at the prediction, by Woodbury
                update.nis = ss / r - rhs.dot(&next_factor.solve(&rhs));
            }
            update.iterations += 1;
            let next_delta = next_factor.solve(&rhs);
            let step = next_delta - delta;
            (delta, factor, sum_sq) = (next_delta, Some(next_factor), ss);
            if step.dot(&(a * step)) < self.update_tolerance * self.update_tolerance
                || update.iterations >= max
            {
                break;
            }
        }
        // no linearisation taken (an information matrix that is not positive definite): the
        // prior stands
        let posterior = factor.map_or(p_pp, |f| f.inverse());
        correct_pose(&mut state, &delta, &posterior, &prior_info);
        let rms = if update.used > 0 { (sum_sq / update.used as f64).sqrt() } else { 0.0 };
        self.finish(state, update, rms)
    }
}
