//! A Wilson-style EKF over image features (Wilson, Williams Hulls & Bell, IEEE TRA 1996; derived
//! in `docs/ekf.md`): 12 states, relative pose and its velocity under a
//! constant-velocity model, measured directly by the pixel coordinates of the LEDs visible in the
//! frame. It keeps estimating through frames with 3, 2, 1 or even no LED, where every per-frame
//! PnP must fail.
//!
//! ```text
//! state, model    see `se3_cv` (pose on SE(3) with a left error state, velocity w, control input U)
//! measurement     z_i = π(T⁻·P_i) + n_i,   n_i ~ N(0, σ² I₂),   H_i = [∂π/∂δ (2×6)  0 (2×6)]
//! update          all H_i and predictions at T⁻; points fused one at a time (equivalent to the
//!                 batch update for a fixed linearisation, with no 2n×12 matrices):
//!                 ν_i = z_i − π(T⁻P_i) − H_i δ̂,  S_i = H_i P H_iᵀ + σ²I,
//!                 gate: ν_iᵀ S_i⁻¹ ν_i > χ²₂(0.999) = 13.8 ⇒ the point is an outlier, skipped
//!                 K_i = P H_iᵀ S_i⁻¹,  δ̂ ← δ̂ + K_i ν_i,  P ← P − K_i S_i K_iᵀ
//!                 then T = exp(δ̂_pose)·T⁻,  w = ŵ + δ̂_vel,  P symmetrised
//! ```
//!
//! **Attitude.** Wilson's filter uses roll, pitch, yaw and their rates, with the Euler-rate map
//! `E` singular at pitch ±90° (`det E = cos α`). Here the orientation is a rotation, and the
//! filter estimates a 3-vector error `δφ` with `R = exp([δφ]×)·R̂`, folded into `R̂` after each
//! update (a multiplicative / error-state EKF): no chart, no singularity, a uniform metric.
//!
//! **Start and loss.** The first frame with 4 LEDs initialises the state from LM PnP (pose and
//! covariance). If the position uncertainty `√tr Σ_t` grows beyond `max_position_std_m` (too long
//! without enough LEDs) the estimate is [`EstimateError::TrackLost`] and the next frame with 4 LEDs
//! re-initialises.

use pbvs_core::{
    Correspondences, EstimateError, LedTarget, Observation, PinholeIntrinsics, PoseEstimate, PoseEstimator,
    ProcessNoise, Twist, collect_correspondences,
    nalgebra::{Matrix2, Matrix6, SMatrix, Vector2, Vector6},
};

use crate::{
    LmPnp,
    projection::project_with_jacobian,
    se3_cv::{Se3Cv, Vector12},
};

/// What the last update did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EkfUpdate {
    /// LEDs fused.
    pub used: usize,
    /// LEDs rejected by the Mahalanobis gate.
    pub gated: usize,
    /// Sum of the fused points' normalised innovations squared `Σ νᵀS⁻¹ν` (mean `2·used` when the
    /// filter is consistent).
    pub nis: f64,
    /// Whether this frame (re)initialised the filter.
    pub initialised: bool,
}

/// The 12-state feature EKF.
#[derive(Clone, Debug)]
pub struct FeatureEkf {
    intrinsics: PinholeIntrinsics,
    target: LedTarget,
    init: LmPnp,
    state: Option<Se3Cv>,
    process: ProcessNoise,
    pixel_std_px: f64,
    gate: f64,
    initial_velocity_std: [f64; 2],
    max_position_std_m: f64,
    use_control_input: bool,
    pending: Twist,
    correspondences: Correspondences,
    last: EkfUpdate,
}

impl FeatureEkf {
    /// The filter for a camera and a target, with the documented defaults.
    #[must_use]
    pub fn new(intrinsics: PinholeIntrinsics, target: LedTarget) -> Self {
        Self {
            init: LmPnp::new(intrinsics, target.clone()).pixel_noise_std_px(Some(0.5)),
            intrinsics,
            target,
            state: None,
            process: ProcessNoise::default(),
            pixel_std_px: 0.5,
            gate: 13.815,
            initial_velocity_std: [0.5, 0.5],
            max_position_std_m: 0.1,
            use_control_input: true,
            pending: Twist::zero(),
            correspondences: Correspondences::new(),
            last: EkfUpdate::default(),
        }
    }

    /// Pixel noise σ of the measurement model (px). Default: 0.5.
    #[must_use]
    pub fn pixel_std_px(mut self, sigma: f64) -> Self {
        self.pixel_std_px = sigma;
        self.init = self.init.pixel_noise_std_px(Some(sigma));
        self
    }

    /// Process noise. Default: [`ProcessNoise::default`].
    #[must_use]
    pub fn process_noise(mut self, q: ProcessNoise) -> Self {
        self.process = q;
        self
    }

    /// Mahalanobis gate on each point's `νᵀS⁻¹ν` (χ² with 2 dof). Default: 13.815 (99.9 %).
    #[must_use]
    pub fn gate(mut self, chi2: f64) -> Self {
        self.gate = chi2;
        self
    }

    /// Initial velocity standard deviations (m/s, rad/s). Default: 0.5 and 0.5.
    #[must_use]
    pub fn initial_velocity_std(mut self, linear: f64, angular: f64) -> Self {
        self.initial_velocity_std = [linear, angular];
        self
    }

    /// Position uncertainty at which the track counts as lost (m). Default: 0.1.
    #[must_use]
    pub fn max_position_std_m(mut self, std_m: f64) -> Self {
        self.max_position_std_m = std_m;
        self
    }

    /// Whether the commanded camera twist drives the motion model. Default: true.
    #[must_use]
    pub fn use_control_input(mut self, on: bool) -> Self {
        self.use_control_input = on;
        self
    }

    /// What the last call to `estimate` did.
    #[must_use]
    pub fn last_update(&self) -> EkfUpdate {
        self.last
    }

    /// Whether the covariance is currently symmetric positive definite (`None` before the start).
    #[must_use]
    pub fn covariance_is_spd(&self) -> Option<bool> {
        self.state.as_ref().map(|s| {
            let p = &s.p;
            (p - p.transpose()).amax() <= 1e-12 * p.amax() && p.cholesky().is_some()
        })
    }

    fn output(&self, state: &Se3Cv, rms: f64) -> PoseEstimate {
        PoseEstimate {
            covariance: Some(state.pose_covariance()),
            c_from_o_rate: Some(state.relative_rate(&self.control_input())),
            reprojection_rms_px: rms,
            iterations: 1,
            ..PoseEstimate::from_pose(state.stamp, state.c_from_o)
        }
    }

    /// The camera twist the motion model uses (zero when the control input is off).
    fn control_input(&self) -> Twist {
        if self.use_control_input { self.pending } else { Twist::zero() }
    }

    fn initialise(&mut self, observation: &Observation) -> Result<PoseEstimate, EstimateError> {
        let first = self.init.estimate(observation)?;
        let cov = first.covariance.unwrap_or_else(|| Matrix6::identity() * 1e-4);
        let state = Se3Cv::new(observation.stamp, first.c_from_o, &cov, self.initial_velocity_std);
        let out = self.output(&state, first.reprojection_rms_px);
        self.state = Some(state);
        self.last = EkfUpdate { used: self.correspondences.len(), initialised: true, ..EkfUpdate::default() };
        Ok(out)
    }
}

impl PoseEstimator for FeatureEkf {
    /// # Errors
    /// * input errors (`NonFinitePixel`, `UnknownLed`, `DuplicateLed`);
    /// * before the start, or after a loss: `TooFewPoints` (4 needed) and LM PnP's errors;
    /// * `PointBehindCamera` when the prediction puts a visible LED behind the camera;
    /// * `TrackLost` when the position uncertainty exceeds `max_position_std_m` (the filter resets).
    fn estimate(&mut self, observation: &Observation) -> Result<PoseEstimate, EstimateError> {
        let min = if self.state.is_some() { 0 } else { 4 };
        collect_correspondences(observation, &self.target, min, &mut self.correspondences)?;
        let Some(mut state) = self.state.take() else {
            return self.initialise(observation);
        };
        let u = self.control_input();
        state.predict(observation.stamp, &u, &self.process);

        let r = Matrix2::identity() * (self.pixel_std_px * self.pixel_std_px);
        let mut delta = Vector12::zeros();
        let mut update = EkfUpdate::default();
        let mut sum_sq = 0.0;
        for c in &self.correspondences {
            let p = state.c_from_o * c.point_in_object;
            let Some((uv, j)) = project_with_jacobian(&self.intrinsics, &p) else {
                self.state = Some(state);
                return Err(EstimateError::PointBehindCamera { id: c.id, depth_m: p.z });
            };
            let d_pose: Vector6<f64> = delta.fixed_rows::<6>(0).into_owned();
            let nu = Vector2::new(c.uv.x - uv.x, c.uv.y - uv.y) - j * d_pose;
            let p_pp = state.p.fixed_view::<6, 6>(0, 0);
            let s = j * p_pp * j.transpose() + r;
            let Some(s_inv) = s.try_inverse() else { continue };
            let d2 = (nu.transpose() * s_inv * nu)[(0, 0)];
            if d2.is_nan() || d2 > self.gate {
                update.gated += 1;
                continue;
            }
            // P Hᵀ = P[:, 0..6] Jᵀ  (12×2)
            let pht: SMatrix<f64, 12, 2> = state.p.fixed_view::<12, 6>(0, 0) * j.transpose();
            let gain = pht * s_inv;
            delta += gain * nu;
            state.p -= gain * s * gain.transpose();
            update.used += 1;
            update.nis += d2;
            sum_sq += nu.norm_squared();
        }
        state.correct(&delta);
        self.last = update;
        if !state.p.iter().all(|v| v.is_finite()) || state.position_std_m() > self.max_position_std_m {
            let position_std_m = state.position_std_m();
            self.state = None;
            return Err(EstimateError::TrackLost { position_std_m });
        }
        let rms = if update.used > 0 { (sum_sq / update.used as f64).sqrt() } else { 0.0 };
        let out = self.output(&state, rms);
        self.state = Some(state);
        Ok(out)
    }

    fn min_points(&self) -> usize {
        4
    }

    fn apply_camera_motion(&mut self, camera_twist: &Twist, _dt_secs: f64) {
        self.pending = *camera_twist;
    }

    fn reset(&mut self) {
        self.state = None;
        self.pending = Twist::zero();
        self.init.reset();
    }

    fn name(&self) -> &str {
        "ekf"
    }
}
