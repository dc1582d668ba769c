//! The feature filters: a Wilson-style EKF over image features (Wilson, Williams Hulls & Bell,
//! IEEE TRA 1996; derived in `docs/ekf.md`), its iterated update and its unscented variant: 12
//! states, relative pose and its velocity under a constant-velocity model, measured directly by
//! the pixel coordinates of the LEDs visible in the frame. This module holds what the three
//! share (state, gate, noise adaptation, start, loss and re-acquisition); each update is a file
//! of its own. It keeps estimating through frames with 3, 2, 1 or even no LED, where every per-frame
//! PnP must fail.
//!
//! ```text
//! state, model    see `se3_cv` (pose on SE(3) with a left error state, velocity w, control input U)
//! measurement     z_i = π(T⁻·P_i) + n_i,   n_i ~ N(0, σ² I₂),   H_i = [∂π/∂δ (2×6)  0 (2×6)]
//! gate            every LED at the prediction: ν_i⁰ᵀ (H_i P⁻ H_iᵀ + σ²I)⁻¹ ν_i⁰ > χ²₂(0.999) = 13.8,
//!                 ν_i⁰ = z_i − π(T⁻P_i) ⇒ the point is an outlier, not fused (a test against the
//!                 covariance earlier points left is tighter and, under a model error, drops good
//!                 LEDs: docs/ekf.md)
//! update          the EKF's ([`FeatureEkf::new`], `ekf.rs`), the iterated EKF's
//!                 ([`FeatureEkf::iekf`], `iterated.rs`) or the unscented filter's
//!                 ([`FeatureEkf::ukf`], `unscented.rs`): one paper each
//! ```
//!
//! **Attitude.** Wilson's filter uses roll, pitch, yaw and their rates, with the Euler-rate map
//! `E` singular at pitch ±90° (`det E = cos α`). Here the orientation is a rotation, and the
//! filter estimates a 3-vector error `δφ` with `R = exp([δφ]×)·R̂`, folded into `R̂` after each
//! update (a multiplicative / error-state EKF): no chart, no singularity, a uniform metric.
//!
//! **Model error.** A wrong LED model or camera calibration, or an image older than the loop
//! believes, gives residuals that no pose removes: systematic, not white, often several times the
//! pixel noise. With `R = σ²I` alone the gate then rejects every point of every frame, the filter
//! runs open loop and drifts (measured in `docs/ekf.md`). The filter therefore estimates the variance its model leaves
//! unexplained from its innovations (innovation-based adaptive estimation, covariance matching:
//! Mehra 1972; Mohamed & Schwarz 1999, eq. 21: `R̂ = C_ν − H P⁻ Hᵀ`), per coordinate and
//! robustly (the median over the frame's points, so one outlier LED does not inflate it),
//! smoothed over `noise_window` frames, before the frame's gate:
//!
//! ```text
//! e_i = (‖z_i − π(T⁻P_i)‖² − tr(H_i P⁻ H_iᵀ))/2,   s ← s + (median_i e_i − σ² − s)/N,   σ_m² = max(0, s)
//! R = (σ² + σ_m²) I
//! ```
//! With a correct model `s` settles below zero (the median of the points' innovations is below
//! their mean) and `σ_m²` stays at zero: `s` itself is not clipped, or it would follow the noise's
//! positive excursions. With a model error the filter trusts the pixels as much as they deserve
//! and ends where the per-frame estimators do instead of diverging. The first frame's LM residual
//! sets `σ_m²` only when the pixel noise does not explain it (above χ²(2n − 6)'s 99 % quantile). When `σ_m` passes
//! `max_model_noise_px` (3 px), the innovations are beyond any model error the filter can carry:
//! its velocity states took the systematic error for motion and it is diverging. It then restarts from the frame's LM
//! PnP pose (a frame with 4 LEDs), with `σ_m` at half the limit.
//!
//! **Start and loss.** The first frame with 4 LEDs initialises the state from LM PnP (pose and
//! covariance). If the position uncertainty `√tr Σ_t` grows beyond `max_position_std_m` (too long
//! without enough LEDs) the estimate is [`EstimateError::TrackLost`] and the next frame with 4 LEDs
//! re-initialises.
//!
//! **Re-acquisition.** With four LEDs, a prediction far from the frame's pose can fit three of
//! them to within the gate by a wrong pose (a P3P alias) and gate the fourth: the update then
//! converges to that alias with a plausible NIS. So a frame with at least 4 LEDs in which the gate
//! rejected any is checked against LM PnP's fit of the frame alone. When that fit explains every
//! LED within the filter's noise (`Σ‖r_i‖²/(σ² + σ_m²) ≤ χ²_{2n−6}(0.999)`) and contradicts the
//! filter's pose (their squared Mahalanobis distance in the summed covariance beyond χ²₆(1 − 10⁻⁸)
//! ≈ 51), the LED was not an outlier, the prediction was wrong, and the filter restarts from the
//! fit ([`EkfUpdate::reacquired`]). A real outlier leaves the fit's residual above its bound, and
//! a LED gated by noise leaves the two poses close: the gated update stands.

use pbvs_core::{
    Correspondences, EstimateError, LedTarget, Observation, PinholeIntrinsics, PoseEstimate, PoseEstimator,
    ProcessNoise, Timestamp, Twist, TwistHistory, collect_correspondences,
    nalgebra::{Matrix2, Matrix2x6, Matrix6, Vector2, Vector6},
};

use crate::{
    LmPnp,
    projection::project_with_jacobian,
    se3_cv::{Se3Cv, Vector12},
};

mod ekf;
mod iterated;
pub(crate) mod unscented;

pub use iterated::IEKF_DEFAULT_MAX_ITERATIONS;
pub use unscented::UnscentedParams;

/// The standard normal quantile of the gate's probability, 0.999 (χ²₂(0.999) = 13.8).
const GATE_Z: f64 = 3.090_232_306;
/// The standard normal quantile of 1 − 10⁻⁸: the squared Mahalanobis distance between the
/// filter's pose and a fresh fit's beyond which the two contradict each other is χ²₆ there
/// (about 51). Noise and a mis-set σ give distances up to about 41 in the tests; an alias that
/// three LEDs allow, hundreds.
const REACQUIRE_Z: f64 = 5.612;
/// The default initial velocity σ with the control input (m/s, rad/s): a static target.
const STATIC_TARGET_VELOCITY_STD: [f64; 2] = [0.01, 0.01];
/// The default initial velocity σ without it: the velocity states carry the camera's motion.
const FREE_VELOCITY_STD: [f64; 2] = [0.5, 0.5];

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
    /// Whether the (re)start was a re-acquisition: the prediction gated a LED that LM PnP's fit
    /// of the frame explains (module docs).
    pub reacquired: bool,
    /// The estimated model-error standard deviation `σ_m` added to the pixel noise (px).
    pub model_noise_px: f64,
    /// Linearisations of the update (1 for the EKF and the unscented filter; the iterated
    /// update's Gauss–Newton steps).
    pub iterations: usize,
    /// The unscented prediction's group-mean iterations (0 for the other variants).
    pub mean_iterations: usize,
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
    initial_velocity_std: Option<[f64; 2]>,
    max_position_std_m: f64,
    max_model_noise_px: f64,
    use_control_input: bool,
    noise_window: Option<f64>,
    model_var: f64,
    /// The running estimate behind `model_var`, not clipped at zero: under a correct model it
    /// averages the (negative) excess of the innovations' median, so `model_var` stays at zero
    /// instead of following the noise's positive excursions.
    model_var_raw: f64,
    residuals: Vec<f64>,
    predictions: Vec<(Vector2<f64>, Matrix2x6<f64>)>,
    accepted: Vec<bool>,
    update: UpdateKind,
    update_tolerance: f64,
    history: TwistHistory,
    correspondences: Correspondences,
    last: EkfUpdate,
}

impl FeatureEkf {
    /// The filter for a camera and a target, with the documented defaults.
    #[must_use]
    pub fn new(intrinsics: PinholeIntrinsics, target: LedTarget) -> Self {
        let leds = target.len();
        Self {
            init: LmPnp::new(intrinsics, target.clone()).pixel_noise_std_px(Some(0.5)),
            intrinsics,
            target,
            state: None,
            process: ProcessNoise::default(),
            pixel_std_px: 0.5,
            gate: 13.815,
            initial_velocity_std: None,
            max_position_std_m: 0.1,
            max_model_noise_px: 3.0,
            use_control_input: true,
            noise_window: Some(5.0),
            model_var: 0.0,
            model_var_raw: 0.0,
            residuals: Vec::with_capacity(leds),
            predictions: Vec::with_capacity(leds),
            accepted: Vec::with_capacity(leds),
            update: UpdateKind::Linear,
            update_tolerance: 1e-3,
            history: TwistHistory::default(),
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

    /// Initial standard deviations of the target's own velocity (m/s, rad/s). Default: with the
    /// control input, 0.01 and 0.01 (a static target: the camera's motion is the commands'); without
    /// it, 0.5 and 0.5 (the velocity states must carry the camera's motion). A large prior lets
    /// the velocity states take a model error's slow drift for motion and extrapolate it
    /// (`docs/ekf.md`).
    #[must_use]
    pub fn initial_velocity_std(mut self, linear: f64, angular: f64) -> Self {
        self.initial_velocity_std = Some([linear, angular]);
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

    /// The model-error σ_m (px) beyond which the filter restarts from the frame's LM PnP pose
    /// (module docs). Default: 3.
    #[must_use]
    pub fn max_model_noise_px(mut self, sigma_px: f64) -> Self {
        self.max_model_noise_px = sigma_px;
        self
    }

    /// Frames over which the model-error variance is smoothed; `None` turns the adaptation off
    /// (`R = σ²I` always). Default: 5 (0.4 s at 80 ms).
    #[must_use]
    pub fn noise_window(mut self, frames: Option<f64>) -> Self {
        self.noise_window = frames.filter(|n| n.is_finite() && *n >= 1.0);
        self
    }

    /// The iterated EKF (estimator `iekf`; Bell & Cathey 1993): the same filter, its update
    /// iterated by Gauss–Newton to the posterior mode, at most [`IEKF_DEFAULT_MAX_ITERATIONS`]
    /// steps.
    #[must_use]
    pub fn iekf(intrinsics: PinholeIntrinsics, target: LedTarget) -> Self {
        Self { update: UpdateKind::Iterated(IEKF_DEFAULT_MAX_ITERATIONS), ..Self::new(intrinsics, target) }
    }

    /// The unscented filter (estimator `ukf`; Julier & Uhlmann 1997): the same state and model,
    /// σ-points on SE(3) × ℝ⁶ for the prediction and on the pose for the update, with the
    /// default [`UnscentedParams`].
    #[must_use]
    pub fn ukf(intrinsics: PinholeIntrinsics, target: LedTarget) -> Self {
        Self { update: UpdateKind::Unscented(UnscentedParams::default()), ..Self::new(intrinsics, target) }
    }

    /// The iterated EKF's cap on Gauss–Newton steps per update (at least 1, the EKF's single
    /// linearisation in batch form). The EKF and the unscented filter linearise once: no effect
    /// on them.
    #[must_use]
    pub fn max_iterations(mut self, max_iterations: usize) -> Self {
        if let UpdateKind::Iterated(max) = &mut self.update {
            *max = max_iterations.max(1);
        }
        self
    }

    /// The unscented filter's transform parameters. No effect on the EKF and the iterated EKF.
    #[must_use]
    pub fn unscented_params(mut self, params: UnscentedParams) -> Self {
        if let UpdateKind::Unscented(p) = &mut self.update {
            *p = params;
        }
        self
    }

    /// The iterated update stops when a step is shorter than this many posterior standard
    /// deviations. Default: 1e-3.
    #[must_use]
    pub fn update_tolerance(mut self, sigmas: f64) -> Self {
        self.update_tolerance = if sigmas.is_finite() { sigmas.max(0.0) } else { 1e-3 };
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
            c_from_o_rate: Some(state.relative_rate(&self.history.twist_at(state.stamp))),
            reprojection_rms_px: rms,
            iterations: 1,
            ..PoseEstimate::from_pose(state.stamp, state.c_from_o)
        }
    }

    /// Updates the model-error variance from the frame's innovations at the prediction, before
    /// the frame is fused (module docs), so that its own gate already uses it.
    fn adapt_noise(&mut self, state: &Se3Cv) {
        let Some(window) = self.noise_window else { return };
        self.residuals.clear();
        let p_pp = state.p.fixed_view::<6, 6>(0, 0);
        for (c, (uv, j)) in self.correspondences.iter().zip(&self.predictions) {
            let innovation = Vector2::new(c.uv.x - uv.x, c.uv.y - uv.y);
            let e = 0.5 * (innovation.norm_squared() - (j * p_pp * j.transpose()).trace());
            self.residuals.push(e);
        }
        // Fewer than 3 points leave no robust median (one outlier would set it).
        if self.residuals.len() < 3 || self.residuals.iter().any(|e| !e.is_finite()) {
            return;
        }
        self.residuals.sort_unstable_by(f64::total_cmp);
        let n = self.residuals.len();
        let median = if n % 2 == 1 {
            self.residuals[n / 2]
        } else {
            0.5 * (self.residuals[n / 2 - 1] + self.residuals[n / 2])
        };
        let excess = median - self.pixel_std_px * self.pixel_std_px;
        self.model_var_raw += (excess - self.model_var_raw) / window;
        self.model_var = self.model_var_raw.max(0.0);
    }

    /// Drops the state (the next frame with 4 LEDs restarts the filter) and reports the track
    /// lost at `state`'s position uncertainty.
    fn lose_track(&mut self, state: &Se3Cv) -> EstimateError {
        self.state = None;
        EstimateError::TrackLost { position_std_m: state.position_std_m() }
    }

    /// Keeps the corrected state, or reports the track lost.
    fn finish(
        &mut self,
        state: Se3Cv,
        mut update: EkfUpdate,
        rms: f64,
    ) -> Result<PoseEstimate, EstimateError> {
        update.model_noise_px = self.model_var.sqrt();
        self.last = update;
        if !state.p.iter().all(|v| v.is_finite()) || state.position_std_m() > self.max_position_std_m {
            return Err(self.lose_track(&state));
        }
        let mut out = self.output(&state, rms);
        out.iterations = update.iterations as u32;
        out.innovation =
            (update.used > 0).then_some(pbvs_core::Innovation { nis: update.nis, dof: 2 * update.used });
        self.state = Some(state);
        Ok(out)
    }

    /// Gates every visible LED at the prediction, against its own `S_i = J_i P_pp J_iᵀ + rI`
    /// (module docs), into `self.accepted`: the update's counts of fused and gated points.
    fn gate_at_prediction(&mut self, p_pp: &Matrix6<f64>, r: f64) -> EkfUpdate {
        let mut update = EkfUpdate::default();
        self.accepted.clear();
        for (c, (uv, j)) in self.correspondences.iter().zip(&self.predictions) {
            let nu = Vector2::new(c.uv.x - uv.x, c.uv.y - uv.y);
            let s = j * p_pp * j.transpose() + Matrix2::identity() * r;
            let d2 = s.try_inverse().map_or(f64::NAN, |s_inv| (nu.transpose() * s_inv * nu)[(0, 0)]);
            let fused = d2 <= self.gate;
            update.gated += usize::from(!fused);
            update.used += usize::from(fused);
            self.accepted.push(fused);
        }
        update
    }

    fn initialise(&mut self, observation: &Observation) -> Result<PoseEstimate, EstimateError> {
        let first = self.init.estimate(observation)?;
        self.start_from(observation, first)
    }

    /// The measurement variance per coordinate the filter assumes, `σ² + σ_m²` (px²).
    fn measurement_var(&self) -> f64 {
        self.pixel_std_px * self.pixel_std_px + self.model_var
    }

    /// LM PnP's fit of the frame alone when it contradicts the filter's `estimate` (module docs,
    /// re-acquisition): the fit explains every visible LED within the filter's noise,
    /// `Σ‖r_i‖²/(σ² + σ_m²) ≤ χ²_{2n−6}(0.999)`, and lies beyond χ²₆ at [`REACQUIRE_Z`] from the
    /// estimate in their summed covariance.
    fn fit_contradicting(
        &mut self,
        estimate: &PoseEstimate,
        observation: &Observation,
    ) -> Option<PoseEstimate> {
        let fit = self.init.estimate(observation).ok()?;
        let n = self.correspondences.len();
        // reprojection_rms_px² is the mean squared residual per point: Σ‖r_i‖² / n
        let chi2 = fit.reprojection_rms_px * fit.reprojection_rms_px * n as f64 / self.measurement_var();
        if chi2 > pbvs_core::chi_square_quantile((2 * n - 6) as f64, GATE_Z) {
            return None;
        }
        // LM's covariance is at σ: at the filter's noise it is scaled as the start scales it
        let scale = self.measurement_var() / (self.pixel_std_px * self.pixel_std_px);
        let summed = estimate.covariance? + fit.covariance? * scale;
        let d = Twist::log(&(fit.c_from_o * estimate.c_from_o.inverse())).to_vector();
        let d2 = summed.try_inverse().map_or(f64::INFINITY, |inv| (d.transpose() * inv * d)[(0, 0)]);
        (d2 > pbvs_core::chi_square_quantile(6.0, REACQUIRE_Z)).then_some(fit)
    }

    /// (Re)starts the filter at LM PnP's fit `first` of `observation` (module docs).
    fn start_from(
        &mut self,
        observation: &Observation,
        first: PoseEstimate,
    ) -> Result<PoseEstimate, EstimateError> {
        // The first frame's own residual tells the model error before any innovation can: its
        // variance per coordinate over 2n − 6 degrees of freedom, beyond the pixel noise. The
        // pose covariance (LM's, at σ) is scaled to the variance the pixels then have.
        let sigma2 = self.pixel_std_px * self.pixel_std_px;
        let n = 2 * self.correspondences.len();
        if self.noise_window.is_some() && n > 6 {
            // Only a residual the pixel noise does not explain (χ²(2n − 6) above its 99 %
            // quantile): with a correct model the excess of a 2-dof residual is positive in a
            // third of the frames and would inflate the start by 37 % of σ² on average.
            let dof = (n - 6) as f64;
            // reprojection_rms_px² is the mean squared residual per point (n / 2 of them)
            let chi2 = first.reprojection_rms_px * first.reprojection_rms_px * (n / 2) as f64 / sigma2;
            if chi2 > pbvs_core::chi_square_quantile(dof, 2.326_347_874) {
                let cap = self.max_model_noise_px * self.max_model_noise_px;
                let excess = (chi2 / dof - 1.0) * sigma2;
                self.model_var = self.model_var.max(excess.clamp(0.0, 0.25 * cap));
                self.model_var_raw = self.model_var_raw.max(self.model_var);
            }
        }
        let scale = (sigma2 + self.model_var) / sigma2;
        let cov = first.covariance.map_or_else(|| Matrix6::identity() * 1e-4, |c| c * scale);
        let velocity_std = self.initial_velocity_std.unwrap_or(if self.use_control_input {
            STATIC_TARGET_VELOCITY_STD
        } else {
            FREE_VELOCITY_STD
        });
        let state = Se3Cv::new(observation.stamp, first.c_from_o, &cov, velocity_std);
        let out = self.output(&state, first.reprojection_rms_px);
        self.state = Some(state);
        self.last = EkfUpdate {
            used: self.correspondences.len(),
            initialised: true,
            model_noise_px: self.model_var.sqrt(),
            ..EkfUpdate::default()
        };
        Ok(out)
    }
}

/// Applies an update that sees only the pose: its correction `delta` (in the prior's tangent) and
/// posterior pose covariance `posterior`, with the velocity moved by the regression
/// `C = P_vp P_pp⁻¹` on the pose correction (`prior_info = P_pp⁻¹`): `P⁺ = P − G (P_pp − P⁺_pp) Gᵀ`
/// with `G = [I; C]`, block by block, then the pose rows and columns moved into the tangent at the
/// corrected pose by `𝒥(δ)` (the error-state reset).
pub(super) fn correct_pose(
    state: &mut Se3Cv,
    delta: &Vector6<f64>,
    posterior: &Matrix6<f64>,
    prior_info: &Matrix6<f64>,
) {
    let c: Matrix6<f64> = state.p.fixed_view::<6, 6>(6, 0) * prior_info;
    let shrink = state.p.fixed_view::<6, 6>(0, 0) - posterior;
    let sc = shrink * c.transpose();
    let p_pv: Matrix6<f64> = state.p.fixed_view::<6, 6>(0, 6) - sc;
    let p_vv: Matrix6<f64> = state.p.fixed_view::<6, 6>(6, 6) - c * sc;
    let jl = pbvs_core::twist_from_vector(delta).left_jacobian();
    let p_pv = jl * p_pv;
    state.p.fixed_view_mut::<6, 6>(0, 0).copy_from(&(jl * posterior * jl.transpose()));
    state.p.fixed_view_mut::<6, 6>(0, 6).copy_from(&p_pv);
    state.p.fixed_view_mut::<6, 6>(6, 0).copy_from(&p_pv.transpose());
    state.p.fixed_view_mut::<6, 6>(6, 6).copy_from(&p_vv);
    let mut correction = Vector12::zeros();
    correction.fixed_rows_mut::<6>(0).copy_from(delta);
    correction.fixed_rows_mut::<6>(6).copy_from(&(c * delta));
    state.correct(&correction);
}

/// Which update (and prediction) the filter runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum UpdateKind {
    /// The EKF: one linearisation at the prediction, points fused one at a time.
    Linear,
    /// Gauss–Newton on the update's cost, at most this many steps.
    Iterated(usize),
    /// σ-points for the prediction and the update.
    Unscented(UnscentedParams),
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
        let mut mean_iterations = 0;
        if let UpdateKind::Unscented(params) = &self.update {
            let Some(steps) =
                unscented::predict(&mut state, observation.stamp, &self.history, &self.process, params)
            else {
                return Err(self.lose_track(&state));
            };
            mean_iterations = steps;
        } else {
            state.predict(observation.stamp, &self.history, &self.process);
        }
        // Every visible LED's prediction and Jacobian at T⁻, once: the noise estimate and the
        // update both use them. A LED behind the predicted camera ends the frame (below).
        self.predictions.clear();
        let mut behind = None;
        for c in &self.correspondences {
            let p = state.c_from_o * c.point_in_object;
            match project_with_jacobian(&self.intrinsics, &p) {
                Some(prediction) => self.predictions.push(prediction),
                None => {
                    behind = Some(EstimateError::PointBehindCamera { id: c.id, depth_m: p.z });
                    break;
                }
            }
        }
        if behind.is_none() {
            self.adapt_noise(&state);
        }
        // Innovations this far beyond the pixel noise are not a model error the filter can carry:
        // it has lost the target (its velocity states took the model error for motion). It
        // restarts from this frame's LM PnP pose when the frame has four LEDs.
        if self.model_var > self.max_model_noise_px * self.max_model_noise_px
            && self.correspondences.len() >= 4
        {
            self.model_var = 0.25 * self.max_model_noise_px * self.max_model_noise_px;
            self.model_var_raw = self.model_var;
            return self.initialise(observation);
        }

        if let Some(error) = behind {
            self.state = Some(state);
            return Err(error);
        }
        let result = match self.update {
            UpdateKind::Linear => self.linear_update(state),
            UpdateKind::Iterated(max) => self.iterated_update(state, max),
            UpdateKind::Unscented(params) => self.unscented_update(state, &params, mean_iterations),
        };
        // A gated LED that a fresh fit of the frame explains was not an outlier: the prediction
        // was wrong (module docs, re-acquisition).
        if let Ok(estimate) = &result
            && self.last.gated > 0
            && self.correspondences.len() >= 4
            && let Some(fresh) = self.fit_contradicting(estimate, observation)
        {
            let out = self.start_from(observation, fresh);
            self.last.reacquired = true;
            return out;
        }
        result
    }

    fn min_points(&self) -> usize {
        4
    }

    /// Records the command in the motion model's twist history (nothing when the control input
    /// is off: the model then sees a camera at rest).
    fn apply_camera_motion(&mut self, camera_twist: &Twist, start: Timestamp, _dt_secs: f64) {
        if self.use_control_input {
            self.history.push(start, *camera_twist);
        }
    }

    fn reset(&mut self) {
        self.state = None;
        self.model_var = 0.0;
        self.model_var_raw = 0.0;
        self.history.clear();
        self.init.reset();
    }

    fn name(&self) -> &str {
        match self.update {
            UpdateKind::Linear => "ekf",
            UpdateKind::Iterated(_) => "iekf",
            UpdateKind::Unscented(_) => "ukf",
        }
    }
}
