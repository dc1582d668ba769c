//! A constant-velocity Kalman filter on SE(3) over pose estimates (derived in `docs/ekf.md`, the
//! pose filter's update).

use pbvs_core::{
    FilterError, PoseEstimate, PoseFilter, ProcessNoise, Timestamp, Twist, TwistHistory,
    nalgebra::{Matrix6, Vector6},
};

use crate::se3_cv::{Se3Cv, Vector12};

/// A constant-velocity Kalman filter on SE(3) over pose measurements: the filtering the seed
/// paper's conclusion proposes ("a filter on the pose parameters, as Wilson proposes").
///
/// ```text
/// model      see `se3_cv`: T⁻ = exp(−UΔ)·exp(ŵΔ)·T̂, F = [[A, ΔA], [0, I]], white acceleration Q
/// measure    z = log(T_meas · T⁻⁻¹) ∈ ℝ⁶ (left error, camera frame),  H = [I₆ 0]
///            R = the estimate's covariance when it has one, else diag(σ_t² I₃, σ_r² I₃)
/// update     S = H P Hᵀ + R,  K = P Hᵀ S⁻¹,  x ← x ⊕ K z,  P ← P − K S Kᵀ (symmetrised)
/// ```
/// `predict` advances the state (a dropped frame); the commanded camera twist, when the loop
/// gives it ([`PoseFilter::apply_camera_motion`]), is the model's control input.
#[derive(Clone, Debug)]
pub struct CvKalman {
    state: Option<Se3Cv>,
    process: ProcessNoise,
    default_std: [f64; 2],
    initial_velocity_std: [f64; 2],
    use_control_input: bool,
    history: TwistHistory,
}

impl Default for CvKalman {
    fn default() -> Self {
        Self::new()
    }
}

impl CvKalman {
    /// The filter with [`ProcessNoise::default`], a 2 mm / 0.2° measurement noise for estimates
    /// without covariance, and the camera twist used as control input.
    #[must_use]
    pub fn new() -> Self {
        Self {
            state: None,
            process: ProcessNoise::default(),
            default_std: [2e-3, 0.2f64.to_radians()],
            initial_velocity_std: [0.5, 0.5],
            use_control_input: true,
            history: TwistHistory::default(),
        }
    }

    /// Process noise. Default: [`ProcessNoise::default`].
    #[must_use]
    pub fn process_noise(mut self, q: ProcessNoise) -> Self {
        self.process = q;
        self
    }

    /// Measurement standard deviations (m, rad) used when an estimate carries no covariance.
    /// Default: 2 mm and 0.2°.
    #[must_use]
    pub fn measurement_std(mut self, translation_m: f64, rotation_rad: f64) -> Self {
        self.default_std = [translation_m, rotation_rad];
        self
    }

    /// Whether the commanded camera twist drives the motion model. Default: true.
    #[must_use]
    pub fn use_control_input(mut self, on: bool) -> Self {
        self.use_control_input = on;
        self
    }

    fn output(&self, state: &Se3Cv, measured: Option<&PoseEstimate>) -> PoseEstimate {
        PoseEstimate {
            covariance: Some(state.pose_covariance()),
            c_from_o_rate: Some(state.relative_rate(&self.history.twist_at(state.stamp))),
            reprojection_rms_px: measured.map_or(0.0, |m| m.reprojection_rms_px),
            iterations: measured.map_or(0, |m| m.iterations),
            condition_number: measured.and_then(|m| m.condition_number),
            ..PoseEstimate::from_pose(state.stamp, state.c_from_o)
        }
    }

    fn measurement_covariance(&self, measured: &PoseEstimate) -> Matrix6<f64> {
        measured.covariance.filter(|c| c.iter().all(|v| v.is_finite())).unwrap_or_else(|| {
            let [t, r] = self.default_std;
            Matrix6::from_diagonal(&Vector6::new(t * t, t * t, t * t, r * r, r * r, r * r))
        })
    }
}

fn pose_is_finite(p: &pbvs_core::Pose) -> bool {
    p.translation.vector.iter().chain(p.rotation.coords.iter()).all(|v| v.is_finite())
}

impl PoseFilter for CvKalman {
    /// # Errors
    /// `NonFinite` for a non-finite pose or a filter state that lost positive definiteness
    /// (the filter then resets); `OutOfOrder` for a measurement older than the state.
    fn update(&mut self, measured: &PoseEstimate) -> Result<PoseEstimate, FilterError> {
        if !pose_is_finite(&measured.c_from_o) {
            return Err(FilterError::NonFinite);
        }
        let r = self.measurement_covariance(measured);
        let Some(state) = self.state.as_mut() else {
            let state = Se3Cv::new(measured.stamp, measured.c_from_o, &r, self.initial_velocity_std);
            let out = self.output(&state, Some(measured));
            self.state = Some(state);
            return Ok(out);
        };
        if measured.stamp < state.stamp {
            return Err(FilterError::OutOfOrder { stamp: measured.stamp, state: state.stamp });
        }
        state.predict(measured.stamp, &self.history, &self.process);
        let z = Twist::log(&(measured.c_from_o * state.c_from_o.inverse())).to_vector();
        let s = state.p.fixed_view::<6, 6>(0, 0) + r;
        let Some(s_inv) = s.try_inverse() else {
            self.state = None;
            return Err(FilterError::NonFinite);
        };
        let pht = state.p.fixed_view::<12, 6>(0, 0).into_owned();
        let gain = pht * s_inv;
        let delta: Vector12 = gain * z;
        state.p -= gain * s * gain.transpose();
        state.correct(&delta);
        if !state.p.iter().all(|v| v.is_finite()) {
            self.state = None;
            return Err(FilterError::NonFinite);
        }
        let state = state.clone();
        let mut out = self.output(&state, Some(measured));
        out.innovation = Some(pbvs_core::Innovation { nis: (z.transpose() * s_inv * z)[(0, 0)], dof: 6 });
        Ok(out)
    }

    fn predict(&mut self, stamp: Timestamp) -> Option<PoseEstimate> {
        let state = self.state.as_mut()?;
        state.predict(stamp, &self.history, &self.process);
        let state = state.clone();
        Some(self.output(&state, None))
    }

    /// Records the command in the motion model's twist history (nothing when the control input
    /// is off).
    fn apply_camera_motion(&mut self, camera_twist: &Twist, start: Timestamp, _dt_secs: f64) {
        if self.use_control_input {
            self.history.push(start, *camera_twist);
        }
    }

    fn reset(&mut self) {
        self.state = None;
        self.history.clear();
    }

    fn name(&self) -> &str {
        "cv-kalman"
    }
}
