//! The EKF's measurement update (Wilson, Williams Hulls & Bell, IEEE TRA 1996; derived in
//! `docs/ekf.md`): one linearisation of the projection at the prediction, the points fused one at
//! a time.
//!
//! ```text
//! linearise  every visible LED's prediction and Jacobian H_i at T⁻, gated at the prediction
//! fuse       the accepted LEDs one at a time (equal to the batch update for a fixed
//!            linearisation, with no 2n × 12 matrices), r = σ² + σ_m²:
//!            ν_i = z_i − π(T⁻P_i) − H_i δ̂,  S_i = H_i P H_iᵀ + rI,
//!            K_i = P H_iᵀ S_i⁻¹,  δ̂ ← δ̂ + K_i ν_i,  P ← P − K_i S_i K_iᵀ
//! correct    T = exp(δ̂_pose)·T⁻,  w = ŵ + δ̂_vel,  P symmetrised
//! ```

use pbvs_core::{
    EstimateError, PoseEstimate,
    nalgebra::{Matrix2, Matrix6, SMatrix, Vector2, Vector6},
};

use super::{EkfUpdate, FeatureEkf};
use crate::se3_cv::{Se3Cv, Vector12};

impl FeatureEkf {
    /// The EKF's update of the predicted `state` (module docs): every LED linearised at `T⁻`,
    /// the accepted ones fused one at a time.
    pub(super) fn linear_update(&mut self, mut state: Se3Cv) -> Result<PoseEstimate, EstimateError> {
        let r_var = self.pixel_std_px * self.pixel_std_px + self.model_var;
        let r = Matrix2::identity() * r_var;
        let p_prior: Matrix6<f64> = state.p.fixed_view::<6, 6>(0, 0).into_owned();
        let mut update = EkfUpdate { iterations: 1, ..self.gate_at_prediction(&p_prior, r_var) };
        let mut delta = Vector12::zeros();
        let mut sum_sq = 0.0;
        for (i, (c, (uv, j))) in self.correspondences.iter().zip(&self.predictions).enumerate() {
            if !self.accepted[i] {
                continue;
            }
            let d_pose: Vector6<f64> = delta.fixed_rows::<6>(0).into_owned();
            let nu = Vector2::new(c.uv.x - uv.x, c.uv.y - uv.y) - j * d_pose;
            let p_pp = state.p.fixed_view::<6, 6>(0, 0);
            let s = j * p_pp * j.transpose() + r;
            // S ≥ rI (P stays positive semi-definite): invertible
            let Some(s_inv) = s.try_inverse() else { continue };
            // P Hᵀ = P[:, 0..6] Jᵀ  (12×2)
            let pht: SMatrix<f64, 12, 2> = state.p.fixed_view::<12, 6>(0, 0) * j.transpose();
            let gain = pht * s_inv;
            delta += gain * nu;
            state.p -= gain * s * gain.transpose();
            // the sequential NIS: its sum over the points is the batch NIS at the prediction
            update.nis += (nu.transpose() * s_inv * nu)[(0, 0)];
            sum_sq += nu.norm_squared();
        }
        state.correct(&delta);
        let rms = if update.used > 0 { (sum_sq / update.used as f64).sqrt() } else { 0.0 };
        self.finish(state, update, rms)
    }
}
