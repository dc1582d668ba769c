//! # pbvs_smoother — the best trajectory the pixels allow
//!
//! A fixed-interval (batch) smoother over a whole log of LED image points: Gauss–Newton with
//! Levenberg damping over every frame's pose ᶜTₒ and velocity at once, under the same
//! constant-velocity model as the causal filters (`pbvs_estimators`' EKF and CV Kalman filter).
//! It sees the future as well as the past, so on a log without ground truth (a real robot's) it is
//! the reference the causal estimators are scored against.
//!
//! ```text
//! state     x_k = (T_k, w_k)    T_k = ᶜTₒ at frame k,  w_k = the target's own camera-frame twist
//! pixels    r_kj = (π(T_k·p_j) − u_kj) / σ                         robust: Huber at `huber_k`·σ
//! prior     e_k = | log(exp(U_k·Δ)·T_{k+1}·T_k⁻¹) − Δ·w_k |        U_k: commanded camera twist
//!                 | w_{k+1} − w_k                        |        held from frame k to k+1
//!           Q_k = q ⊗ | Δ³/3  Δ²/2 |   (white acceleration, per axis; the EKF's Q)
//!                     | Δ²/2   Δ   |
//! cost      F = Σ ρ(r_kj) + ½ Σ e_kᵀ Q_k⁻¹ e_k
//! step      T_k ← exp(δ_k)·T_k,  w_k ← w_k + δw_k    (left perturbation, δ = [ρ; φ])
//! ```
//!
//! The normal equations are block-tridiagonal (12 × 12 blocks, one block row per frame); they are
//! factorised with faer's sparse Cholesky, whose symbolic analysis is done once per log. A log of
//! N frames costs O(N) per iteration.
//!
//! Frames with fewer than 4 LEDs (occlusion) keep the points they have; frames with none are
//! bridged by the motion prior. Unusable points (a NaN pixel, an id the target lacks, a repeated
//! id) are left out and counted in [`Trajectory::skipped_points`]; unlabeled points are labelled
//! by a [`LedMatcher`] first ([`Smoother::label_prior`] seeds it).
//!
//! ```
//! use pbvs_core::{LedPoint, LedTarget, Observation, PinholeIntrinsics, Situation, Timestamp, Twist};
//! use pbvs_core::nalgebra::Vector3;
//! use pbvs_smoother::Smoother;
//!
//! let (k, target) = (PinholeIntrinsics::default(), LedTarget::tetrahedron(0.1));
//! let u = Twist::new(Vector3::new(0.0, 0.0, 0.05), Vector3::zeros()); // camera moves forward
//! let mut c_from_o = Situation::new(0.02, -0.01, 0.8, 5.0, -10.0, 20.0).to_pose();
//! let mut frames = Vec::new();
//! for i in 0..20u64 {
//!     let points = target.points_in_object().iter().enumerate().map(|(id, p)| LedPoint {
//!         id: Some(id as u32),
//!         uv: k.project(&(c_from_o * p)).unwrap(),
//!     });
//!     frames.push(Observation { stamp: Timestamp(i * 80_000_000), points: points.collect(), ..Default::default() });
//!     c_from_o = u.scaled(-1.0).exp(0.08) * c_from_o;
//! }
//! let twists = vec![u; frames.len()];
//! let trajectory = Smoother::new(k, target).smooth(&frames, Some(&twists))?;
//! let last = u.scaled(-1.0).exp(-0.08) * c_from_o; // the last frame's pose
//! assert!((trajectory.frames[19].c_from_o.translation.vector - last.translation.vector).norm() < 1e-9);
//! # Ok::<(), pbvs_smoother::SmootherError>(())
//! ```

mod error;
mod normal;
mod prior;
mod twist_fit;

pub use error::SmootherError;
pub use twist_fit::{MAX_GAIN_ERROR, MAX_GAIN_STD, MAX_PAIR_CHI2, TwistFit, TwistVerdict};

use pbvs_core::{
    LedTarget, Observation, PinholeIntrinsics, Pose, PoseEstimator, ProcessNoise, Timestamp, Twist,
    nalgebra::Vector6, twist_from_vector,
};
use pbvs_estimators::{LedMatcher, LmPnp, PixelNoiseEstimate};

use normal::{Frame, Model, State};

/// The floor of the estimated pixel noise (px).
pub const MIN_ESTIMATED_PIXEL_STD: f64 = 1e-3;

/// A point this many σ from the smoothed trajectory is an outlier (a reflection, a wrong blob).
pub const OUTLIER_SIGMAS: f64 = 6.0;
/// Outliers are dropped only while they are this rare: more means the model does not fit the
/// log (independent poses, a moving target), which the χ² per point then says, rather than a
/// few bad pixels.
pub const MAX_OUTLIER_FRACTION: f64 = 0.01;

/// Default core length of a window (frames).
pub const DEFAULT_WINDOW_FRAMES: usize = 2000;
/// Default overlap on each side of a window (frames).
pub const DEFAULT_OVERLAP_FRAMES: usize = 200;

/// One frame of the smoothed trajectory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SmoothedFrame {
    /// The frame's timestamp.
    pub stamp: Timestamp,
    /// ᶜTₒ.
    pub c_from_o: Pose,
    /// The target's own velocity, camera frame (zero for a static target when the commanded
    /// twists are given; the relative rate of ᶜTₒ is this minus the camera twist).
    pub velocity: Twist,
    /// LED points that entered the fit at this frame.
    pub points_used: usize,
    /// Reprojection RMS of those points at the solution (px); `None` with no points.
    pub reprojection_rms_px: Option<f64>,
    /// The smoother's own uncertainty at this frame: the RMS radius of its translation's
    /// Gauss–Newton covariance (m), under its pixel noise and motion prior. `None` if the frame
    /// is not observable.
    pub translation_std_m: Option<f64>,
    /// … and of its rotation (rad).
    pub rotation_std_rad: Option<f64>,
}

/// The smoother's output.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// One per input frame, in order.
    pub frames: Vec<SmoothedFrame>,
    /// Gauss–Newton iterations taken.
    pub iterations: usize,
    /// Cost `F` at the start (per-frame LM PnP poses) and at the solution.
    pub initial_cost: f64,
    /// Cost `F` at the solution.
    pub final_cost: f64,
    /// Whether the relative cost decrease fell below the tolerance within the iteration limit.
    pub converged: bool,
    /// Points left out: NaN pixels, unknown or repeated ids.
    pub skipped_points: usize,
    /// Points left out as impossible: outside the image (or, with no image size, more than
    /// 84° off the optical axis, beyond any pinhole camera's view).
    pub out_of_view_points: usize,
    /// Points left out as outliers: more than [`OUTLIER_SIGMAS`] σ from the first solution, when
    /// they are rare (at most [`MAX_OUTLIER_FRACTION`] of the points); the log is then solved
    /// again without them.
    pub outlier_points: usize,
    /// Frames whose unlabeled points the matcher could not label (their points are left out).
    pub unlabelled_frames: usize,
    /// Mean `eᵀQ⁻¹e` of the motion prior per interval at the solution. A log the model fits
    /// gives well under 12 (the fit absorbs most of it: 0.2–0.3 on the shipped servo runs);
    /// hundreds or more mean the log is not one smooth motion (independent poses, a jump, a
    /// wrong twist topic) and the trajectory is not a reference.
    pub prior_chi2_per_interval: Option<f64>,
    /// Mean `‖π(T p) − u‖² / σ²` per point at the solution: below 2 when σ is right and the
    /// motion model fits; far above when the prior pulls the poses off the pixels.
    pub pixel_chi2_per_point: Option<f64>,
    /// The pixel noise σ the fit used (px): the one set, or the estimated one.
    pub pixel_std_px: f64,
    /// Windows the log was solved in (1: the whole log at once).
    pub windows: usize,
    /// How well the commanded twists explain the motion between the per-frame poses (when the
    /// log has twists and at least two consecutive frames with a pose): a twist in another
    /// frame or with a flipped sign is caught here, before any filter predicts with it.
    pub twist_fit: Option<TwistFit>,
}

/// The batch smoother's settings.
#[derive(Clone, Debug)]
pub struct Smoother {
    intrinsics: PinholeIntrinsics,
    target: LedTarget,
    pixel_std_px: Option<f64>,
    process_noise: ProcessNoise,
    huber_k: Option<f64>,
    max_iterations: usize,
    label_prior: Option<Pose>,
    window_frames: usize,
    overlap_frames: usize,
}

/// The windows' solutions joined.
struct Solution {
    state: State,
    iterations: usize,
    converged: bool,
    stds: Vec<Option<(f64, f64)>>,
}

/// One window of a long log: the frames it is solved on, and the core it keeps.
#[derive(Clone, Debug, PartialEq, Eq)]
struct Window {
    solve: std::ops::Range<usize>,
    keep: std::ops::Range<usize>,
}

/// Cores of `window` frames tiling `0..n`, each solved with `overlap` more frames on each side
/// (clipped to the log); a log of at most `window + 2·overlap` frames is one window.
fn windows(n: usize, window: usize, overlap: usize) -> Vec<Window> {
    if n <= window + 2 * overlap {
        return vec![Window { solve: 0..n, keep: 0..n }];
    }
    (0..n)
        .step_by(window)
        .map(|s| {
            let e = (s + window).min(n);
            Window { solve: s.saturating_sub(overlap)..(e + overlap).min(n), keep: s..e }
        })
        .collect()
}

impl Smoother {
    /// Defaults: σ estimated from the log, the filters' process noise (1e-4), Huber at 3σ,
    /// 50 iterations.
    #[must_use]
    pub fn new(intrinsics: PinholeIntrinsics, target: LedTarget) -> Self {
        Self {
            intrinsics,
            target,
            pixel_std_px: None,
            process_noise: ProcessNoise::default(),
            huber_k: Some(3.0),
            max_iterations: 50,
            label_prior: None,
            window_frames: DEFAULT_WINDOW_FRAMES,
            overlap_frames: DEFAULT_OVERLAP_FRAMES,
        }
    }

    /// Long logs are solved in windows of this many frames, each with
    /// [`Smoother::overlap_frames`] more on each side whose states are discarded: the memory is
    /// that of one window, whatever the length of the log. Default: 2000 (160 s at 80 ms).
    #[must_use]
    pub fn window_frames(mut self, frames: usize) -> Self {
        self.window_frames = frames.max(1);
        self
    }

    /// Frames solved on each side of a window's core and then discarded. Default: 200 (16 s at
    /// 80 ms), where a frame's influence on the core has decayed far below round-off on the
    /// shipped servo runs (`docs/smoother.md` gives the measured accuracy).
    #[must_use]
    pub fn overlap_frames(mut self, frames: usize) -> Self {
        self.overlap_frames = frames;
        self
    }

    /// Standard deviation of the LED centroids (px), which weighs the pixels against the prior;
    /// `None` (the default) estimates it from the per-frame LM fits' residuals,
    /// `σ̂² = Σ‖r‖² / Σ(2m − 6)` over the frames with m ≥ 4 points, floored at
    /// [`MIN_ESTIMATED_PIXEL_STD`] (a noise-free log would otherwise give σ = 0).
    #[must_use]
    pub fn pixel_std_px(mut self, sigma: Option<f64>) -> Self {
        self.pixel_std_px = sigma;
        self
    }

    /// White-acceleration power spectral densities of the motion prior. With the commanded
    /// twists given, the prior is on the target's own motion (a static target: small `q`);
    /// without them it must carry the camera's accelerations too (raise it).
    #[must_use]
    pub fn process_noise(mut self, q: ProcessNoise) -> Self {
        self.process_noise = q;
        self
    }

    /// Huber threshold in units of σ (`None`: plain least squares).
    #[must_use]
    pub fn huber(mut self, k: Option<f64>) -> Self {
        self.huber_k = k;
        self
    }

    /// Iteration limit.
    #[must_use]
    pub fn max_iterations(mut self, n: usize) -> Self {
        self.max_iterations = n;
        self
    }

    /// ᶜTₒ at the first frame, to seed the matcher on logs of unlabeled LEDs (a symmetric
    /// target is ambiguous without one).
    #[must_use]
    pub fn label_prior(mut self, c_from_o: Option<Pose>) -> Self {
        self.label_prior = c_from_o;
        self
    }

    /// Smooths a whole log. `camera_twists[k]` is the camera twist commanded at frame `k` and
    /// held until frame `k + 1` (the log's `/control/twist`); `None` when the log has none, in
    /// which case the velocity states carry the camera's motion.
    ///
    /// # Errors
    /// [`SmootherError`]: empty log, stamps not increasing, twists missing or not finite, no frame
    /// with 4 usable points, or normal equations that stay singular.
    pub fn smooth(
        &self,
        observations: &[Observation],
        camera_twists: Option<&[Twist]>,
    ) -> Result<Trajectory, SmootherError> {
        self.smooth_with_progress(observations, camera_twists, &mut |_, _| {})
    }

    /// As [`Smoother::smooth`], calling `progress(frames done, frames)` after each window.
    ///
    /// # Errors
    /// As [`Smoother::smooth`].
    pub fn smooth_with_progress(
        &self,
        observations: &[Observation],
        camera_twists: Option<&[Twist]>,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Trajectory, SmootherError> {
        self.check_settings()?;
        if observations.is_empty() {
            return Err(SmootherError::Empty);
        }
        if let Some(t) = camera_twists
            && t.len() != observations.len()
        {
            return Err(SmootherError::TwistCount { frames: observations.len(), twists: t.len() });
        }
        let (mut frames, skipped_points, unlabelled_frames, out_of_view_points) =
            self.prepare(observations, camera_twists)?;
        let start = self.initial_state(&frames)?;
        let sigma = self.pixel_std_px.unwrap_or_else(|| estimated_pixel_std(&frames));
        let model = Model {
            intrinsics: &self.intrinsics,
            huber_k: self.huber_k,
            process_noise: &self.process_noise,
            sigma,
        };
        let twist_fit = camera_twists.and_then(|_| fit_twists(&frames, sigma));
        let initial_cost = model.cost(&frames, &start);
        if !initial_cost.is_finite() {
            return Err(SmootherError::UnusableStart);
        }
        let windows = windows(frames.len(), self.window_frames, self.overlap_frames);
        let mut solved = self.solve_windows(&model, &frames, &start, &windows, progress)?;
        // Rare points far from the solution are outliers: left out, and the log solved again.
        let mut outlier_points = 0;
        let total_points: usize = frames.iter().map(|f| f.points.len()).sum();
        let far = |t: &Pose, p: &pbvs_core::nalgebra::Point3<f64>, uv: &pbvs_core::nalgebra::Point2<f64>| {
            self.intrinsics.project(&(t * p)).is_none_or(|q| (q - uv).norm() > OUTLIER_SIGMAS * sigma)
        };
        let outliers: usize = frames
            .iter()
            .zip(&solved.state.poses)
            .map(|(f, t)| f.points.iter().filter(|(p, uv)| far(t, p, uv)).count())
            .sum();
        if outliers > 0 && outliers as f64 <= MAX_OUTLIER_FRACTION * total_points as f64 {
            for (f, t) in frames.iter_mut().zip(&solved.state.poses) {
                f.points.retain(|(p, uv)| !far(t, p, uv));
            }
            outlier_points = outliers;
            let again = solved.state.clone();
            solved = self.solve_windows(&model, &frames, &again, &windows, &mut |_, _| {})?;
        }
        let Solution { state, iterations, converged, stds } = solved;
        let frames_out = frames
            .iter()
            .zip(state.poses.iter().zip(&state.velocities))
            .zip(&stds)
            .map(|((f, (t, w)), std)| {
                let sq: f64 = f
                    .points
                    .iter()
                    .filter_map(|(p, uv)| self.intrinsics.project(&(t * p)).map(|q| (q - uv).norm_squared()))
                    .sum();
                SmoothedFrame {
                    stamp: f.stamp,
                    c_from_o: *t,
                    velocity: twist_from_vector(w),
                    points_used: f.points.len(),
                    reprojection_rms_px: (!f.points.is_empty()).then(|| (sq / f.points.len() as f64).sqrt()),
                    translation_std_m: std.map(|s| s.0),
                    rotation_std_rad: std.map(|s| s.1),
                }
            })
            .collect();
        let (prior, intervals, pixels, points) = model.chi2_sums(&frames, &state);
        Ok(Trajectory {
            pixel_std_px: sigma,
            prior_chi2_per_interval: (intervals > 0).then(|| prior / intervals as f64),
            pixel_chi2_per_point: (points > 0).then(|| pixels / points as f64),
            frames: frames_out,
            iterations,
            initial_cost,
            final_cost: model.cost(&frames, &state),
            converged,
            skipped_points,
            out_of_view_points,
            outlier_points,
            unlabelled_frames,
            windows: windows.len(),
            twist_fit,
        })
    }

    /// How well `camera_twists` explain the motion between the per-frame LM PnP poses
    /// ([`TwistFit`]), without smoothing: what [`Trajectory::twist_fit`] reports, at a fraction
    /// of the cost. `None` when no two consecutive frames have a pose.
    ///
    /// # Errors
    /// As [`Smoother::smooth`], for the checks made before smoothing.
    pub fn twist_fit(
        &self,
        observations: &[Observation],
        camera_twists: &[Twist],
    ) -> Result<Option<TwistFit>, SmootherError> {
        self.check_settings()?;
        if camera_twists.len() != observations.len() {
            return Err(SmootherError::TwistCount {
                frames: observations.len(),
                twists: camera_twists.len(),
            });
        }
        let (frames, ..) = self.prepare(observations, Some(camera_twists))?;
        let sigma = self.pixel_std_px.unwrap_or_else(|| estimated_pixel_std(&frames));
        Ok(fit_twists(&frames, sigma))
    }

    /// Solves every window from `start`, keeping each window's core.
    fn solve_windows(
        &self,
        model: &Model<'_>,
        frames: &[Frame],
        start: &State,
        windows: &[Window],
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Solution, SmootherError> {
        let mut state = start.clone();
        let mut stds: Vec<Option<(f64, f64)>> = vec![None; frames.len()];
        let (mut iterations, mut converged) = (0, true);
        for w in windows {
            let solved =
                model.solve(&frames[w.solve.clone()], start.slice(w.solve.clone()), self.max_iterations)?;
            let offset = w.keep.start - w.solve.start;
            let covariances = model
                .linearise(&frames[w.solve.clone()], &solved.state)
                .and_then(|normal| normal::pose_covariances(&normal));
            for (k, frame) in w.keep.clone().enumerate() {
                state.poses[frame] = solved.state.poses[offset + k];
                state.velocities[frame] = solved.state.velocities[offset + k];
                stds[frame] = covariances.as_ref().map(|c| pose_std(&c[offset + k], &state.poses[frame]));
            }
            iterations = iterations.max(solved.iterations);
            converged &= solved.converged;
            progress(w.keep.end, frames.len());
        }
        Ok(Solution { state, iterations, converged, stds })
    }

    fn check_settings(&self) -> Result<(), SmootherError> {
        let q = &self.process_noise;
        if self.pixel_std_px.is_some_and(|s| !(s > 0.0 && s.is_finite())) {
            return Err(SmootherError::InvalidSetting("pixel_std_px must be positive and finite"));
        }
        if !(q.linear_psd > 0.0
            && q.angular_psd > 0.0
            && q.linear_psd.is_finite()
            && q.angular_psd.is_finite())
        {
            return Err(SmootherError::InvalidSetting("process noise densities must be positive and finite"));
        }
        if self.huber_k.is_some_and(|k| !(k > 0.0 && k.is_finite())) {
            return Err(SmootherError::InvalidSetting("the Huber threshold must be positive and finite"));
        }
        if !self.intrinsics.is_valid() {
            return Err(SmootherError::InvalidSetting("camera intrinsics are not valid"));
        }
        Ok(())
    }

    /// Checks stamps and twists, labels unlabeled frames, pairs points with the model and runs
    /// LM PnP on each frame with 4 usable points.
    fn prepare(
        &self,
        observations: &[Observation],
        camera_twists: Option<&[Twist]>,
    ) -> Result<(Vec<Frame>, usize, usize, usize), SmootherError> {
        let mut matcher = LedMatcher::new(self.intrinsics, self.target.clone()).report_mirror(false);
        matcher.set_prior(self.label_prior);
        // At unit σ, so that its covariance is H⁻¹ (scaled by the log's σ where used).
        let mut lm = LmPnp::new(self.intrinsics, self.target.clone()).pixel_noise_std_px(Some(1.0));
        let (mut labelled, mut clean) = (Observation::default(), Observation::default());
        let (mut skipped, mut unlabelled, mut out_of_view) = (0, 0, 0);
        let mut seen = vec![0u8; self.target.len()];
        let mut frames = Vec::with_capacity(observations.len());
        for (i, obs) in observations.iter().enumerate() {
            if i > 0 && obs.stamp <= observations[i - 1].stamp {
                return Err(SmootherError::NonIncreasingStamp { frame: i });
            }
            let u = camera_twists.map_or(Twist::zero(), |t| t[i]);
            if !u.is_finite() {
                return Err(SmootherError::NonFiniteTwist { frame: i });
            }
            let source = if obs.points.iter().any(|p| p.id.is_none()) {
                match matcher.assign(obs, &mut labelled) {
                    Ok(_) => Some(&labelled),
                    Err(_) => {
                        unlabelled += 1;
                        None
                    }
                }
            } else {
                Some(obs)
            };
            let (mut points, mut initial, mut initial_covariance) =
                (Vec::with_capacity(obs.points.len()), None, None);
            if let Some(source) = source {
                clean.points.clear();
                clean.stamp = obs.stamp;
                // An id seen twice in one frame drops every copy (which one is right is unknown);
                // counted per id, so the frame costs O(points).
                for p in &source.points {
                    if let Some(n) = p.id.and_then(|id| seen.get_mut(id as usize)) {
                        *n = n.saturating_add(1);
                    }
                }
                for p in &source.points {
                    let once = p.id.and_then(|id| seen.get(id as usize)).is_some_and(|&n| n == 1);
                    match p.id.and_then(|id| self.target.point(id)) {
                        Some(m) if p.uv.x.is_finite() && p.uv.y.is_finite() && once => {
                            if self.in_view(&p.uv) {
                                points.push((*m, p.uv));
                                clean.points.push(*p);
                            } else {
                                out_of_view += 1;
                            }
                        }
                        _ => skipped += 1,
                    }
                }
                for p in &source.points {
                    if let Some(n) = p.id.and_then(|id| seen.get_mut(id as usize)) {
                        *n = 0;
                    }
                }
                if let Ok(e) = lm.estimate(&clean) {
                    matcher.set_prior(Some(e.c_from_o));
                    initial = Some((e.c_from_o, e.reprojection_rms_px));
                    initial_covariance = e.covariance.map(|c| (e.c_from_o, c));
                }
            }
            if let Some(next) = observations.get(i + 1) {
                matcher.predict(&u, next.stamp.as_secs() - obs.stamp.as_secs());
            }
            frames.push(Frame {
                stamp: obs.stamp,
                secs: obs.stamp.as_secs(),
                points,
                initial,
                initial_covariance,
                u: u.to_vector(),
            });
        }
        Ok((frames, skipped, unlabelled, out_of_view))
    }

    /// Whether a pixel can be an image point: inside the image (a 2 % margin for centroids at
    /// its border), or with no image size, within 84° of the optical axis (`|x|, |y| ≤ 10` in
    /// normalised coordinates), beyond which no pinhole camera sees.
    fn in_view(&self, uv: &pbvs_core::nalgebra::Point2<f64>) -> bool {
        let k = &self.intrinsics;
        match k.image_size {
            Some(s) => {
                let (w, h) = (f64::from(s.width), f64::from(s.height));
                let (mx, my) = (0.02 * w, 0.02 * h);
                (-mx..=w + mx).contains(&uv.x) && (-my..=h + my).contains(&uv.y)
            }
            None => ((uv.x - k.cx) / k.fx).abs() <= 10.0 && ((uv.y - k.cy) / k.fy).abs() <= 10.0,
        }
    }

    /// The per-frame LM PnP poses, gaps filled by the commanded motion, velocities by finite
    /// differences.
    fn initial_state(&self, frames: &[Frame]) -> Result<State, SmootherError> {
        let mut poses: Vec<Option<Pose>> = frames.iter().map(|f| f.initial.map(|(p, _)| p)).collect();
        let first = poses.iter().position(Option::is_some).ok_or(SmootherError::NoInitialPose)?;
        let motion = |k: usize| twist_from_vector(&frames[k].u).exp(frames[k + 1].secs - frames[k].secs);
        for k in first + 1..frames.len() {
            if poses[k].is_none() {
                poses[k] = poses[k - 1].map(|t| motion(k - 1).inverse() * t);
            }
        }
        for k in (0..first).rev() {
            poses[k] = poses[k + 1].map(|t| motion(k) * t);
        }
        let poses: Vec<Pose> = poses.into_iter().map(|p| p.unwrap_or_else(Pose::identity)).collect();
        let mut velocities: Vec<Vector6<f64>> = (0..frames.len().saturating_sub(1))
            .map(|k| {
                let dt = frames[k + 1].secs - frames[k].secs;
                Twist::log(&(motion(k) * poses[k + 1] * poses[k].inverse())).to_vector() / dt
            })
            .collect();
        velocities.push(velocities.last().copied().unwrap_or_else(Vector6::zeros));
        Ok(State { poses, velocities })
    }
}

/// [`twist_fit::fit`] over prepared frames.
fn fit_twists(frames: &[Frame], sigma: f64) -> Option<TwistFit> {
    let poses: Vec<twist_fit::FramePose<'_>> = frames
        .iter()
        .map(|f| twist_fit::FramePose { pose: f.initial_covariance.as_ref(), secs: f.secs, u: &f.u })
        .collect();
    twist_fit::fit(&poses, sigma)
}

/// RMS radii of the translation (m) and rotation (rad) under the left-perturbation covariance
/// `Σ` of `T = exp(δ)·T̂`: the translation moves by `ρ + φ × t`, i.e. `J = [I, −[t]×]`.
fn pose_std(sigma: &pbvs_core::nalgebra::Matrix6<f64>, t: &Pose) -> (f64, f64) {
    use pbvs_core::nalgebra::{Matrix3, Matrix3x6};
    let p = t.translation.vector;
    let skew = Matrix3::new(0.0, -p.z, p.y, p.z, 0.0, -p.x, -p.y, p.x, 0.0);
    let mut j = Matrix3x6::zeros();
    j.fixed_view_mut::<3, 3>(0, 0).copy_from(&Matrix3::identity());
    j.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-skew));
    let translation = (j * sigma * j.transpose()).trace().max(0.0).sqrt();
    let rotation = sigma.fixed_view::<3, 3>(3, 3).trace().max(0.0).sqrt();
    (translation, rotation)
}

/// `σ̂` over the per-frame LM fits ([`PixelNoiseEstimate`]), floored at
/// [`MIN_ESTIMATED_PIXEL_STD`]; 0.5 px when no frame has more than 3 points.
fn estimated_pixel_std(frames: &[Frame]) -> f64 {
    let mut estimate = PixelNoiseEstimate::default();
    for f in frames {
        if let Some((_, rms)) = f.initial {
            estimate.add_fit(f.points.len(), rms);
        }
    }
    estimate.std_px().map_or(0.5, |s| s.max(MIN_ESTIMATED_PIXEL_STD))
}
