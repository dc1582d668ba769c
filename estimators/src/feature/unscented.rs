//! The unscented filter (estimator `ukf`, [`FeatureEkf::ukf`]; Julier & Uhlmann 1997, the
//! scaled transform of Julier 2002). The same state, model, noise adaptation, gate, start and
//! loss; the prediction moves 25 σ-points of `P` (12 states, retracted by `exp` on the pose)
//! through the motion model and takes their mean on the group by iterated averaging; the update
//! draws 13 σ-points on the pose, projects every LED through each, and fuses the points in one
//! batch whose `2m × 2m` innovation covariance is inverted through a 13 × 13 matrix (the matrix
//! inversion lemma; parameters and derivation in [`UnscentedParams`] and `docs/ekf.md`):
//!
//! ```text
//! Yᵢ = [√Wc_k (π(T_k Pᵢ) − ẑᵢ)],  M = rI + Σ YᵢᵀYᵢ,  δ = Ξ' M⁻¹ Σ Yᵢᵀνᵢ,  P⁺_pp = r Ξ' M⁻¹ Ξ'ᵀ
//! ```
//! with `Ξ' = [√Wc_k δ_k]` the weighted pose deviations; the velocity by the iterated update's
//! regression and reset.
//!
//! The transform on SE(3) × ℝ⁶ (derivation in `docs/ekf.md`):
//!
//! ```text
//! σ-points      x_0 = x̂,  x_{±j} = x̂ ⊞ (±√(n+λ)·L_j),  P = L Lᵀ,  λ = α²(n+κ) − n
//!               (T, w) ⊞ δ = (exp(δ_pose)·T, w + δ_vel)                  (retraction by exp)
//! weights       W_m0 = λ/(n+λ),  W_c0 = W_m0 + 1 − α² + β,  W_mj = W_cj = 1/(2(n+λ))
//! group mean    T̄ ← exp(Σ W_m log(T_i T̄⁻¹))·T̄, from the centre point, until the step is below
//!               `MEAN_TOLERANCE` (iterated averaging; its fixed point is the mean whose weighted
//!               tangent deviations sum to zero)
//! covariance    Σ W_c ξ_i ξ_iᵀ,  ξ_i = [log(T_i T̄⁻¹); w_i − w̄]
//! ```
//! The prediction moves the 2·12 + 1 points through the motion model; the update draws 2·6 + 1
//! points on the pose alone (the pixels do not see the velocity) and moves the velocity by the
//! same regression as the iterated update.

use pbvs_core::{
    EstimateError, Pose, PoseEstimate, ProcessNoise, Timestamp, Twist, TwistHistory,
    nalgebra::{Matrix2, Matrix6, SMatrix, SVector, Vector2, Vector6},
    twist_from_vector,
};

use super::{EkfUpdate, FeatureEkf, correct_pose};
use crate::{
    se3_cv::{Matrix12, Se3Cv},
    small_linalg::{Cholesky, Cholesky6},
};

/// The points of the 12-state prediction.
pub(crate) const PREDICTION_POINTS: usize = 25;
/// The points of the 6-state (pose) update.
pub(crate) const UPDATE_POINTS: usize = 13;
/// The group mean's iterations stop when a step is below this (m, rad).
pub(crate) const MEAN_TOLERANCE: f64 = 1e-12;
/// At most this many averaging steps (the spread is a few σ of a well-tracked pose: 2 to 4).
pub(crate) const MEAN_MAX_ITERATIONS: usize = 20;

/// The scaled unscented transform's parameters (Julier 2002; Wan & van der Merwe 2000, eq. 15):
/// the spread `α`, the prior-distribution term `β` (2 is optimal for a Gaussian) and the
/// secondary scaling `κ`. Default: `α = 1, β = 2, κ = 0` (points at `√n` σ, the centre with no
/// weight in the mean).
///
/// Every covariance weight must be non-negative, for both the 12-state prediction and the
/// 6-state update: the innovation covariance `Σ W_c ZZᵀ + R` is then positive definite by
/// construction, and its inverse reduces to 13 × 13 whatever the number of LEDs (docs/ekf.md).
/// That excludes the small-`α` settings whose centre weight is large and negative.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnscentedParams {
    alpha: f64,
    beta: f64,
    kappa: f64,
}

impl Default for UnscentedParams {
    fn default() -> Self {
        Self { alpha: 1.0, beta: 2.0, kappa: 0.0 }
    }
}

/// The weights of one σ-point set.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Weights {
    /// `√(n + λ)`: the points sit this many σ from the mean.
    pub spread: f64,
    pub mean0: f64,
    pub cov0: f64,
    /// The weight of each of the 2n outer points (mean and covariance).
    pub outer: f64,
}

impl UnscentedParams {
    /// The parameters, or `None` when they are not finite, `α ≤ 0`, or a covariance weight of the
    /// 6- or 12-state set is negative.
    #[must_use]
    pub fn new(alpha: f64, beta: f64, kappa: f64) -> Option<Self> {
        let p = Self { alpha, beta, kappa };
        let finite = alpha.is_finite() && beta.is_finite() && kappa.is_finite();
        (finite && alpha > 0.0 && [6, 12].iter().all(|&n| p.try_weights(n).is_some())).then_some(p)
    }

    /// `α`.
    #[must_use]
    pub fn alpha(&self) -> f64 {
        self.alpha
    }

    /// `β`.
    #[must_use]
    pub fn beta(&self) -> f64 {
        self.beta
    }

    /// `κ`.
    #[must_use]
    pub fn kappa(&self) -> f64 {
        self.kappa
    }

    fn try_weights(&self, n: usize) -> Option<Weights> {
        let n = n as f64;
        let a2 = self.alpha * self.alpha;
        let scale = a2 * (n + self.kappa); // n + λ
        if !(scale > 0.0 && scale.is_finite()) {
            return None;
        }
        let mean0 = 1.0 - n / scale; // λ/(n + λ)
        let cov0 = mean0 + 1.0 - a2 + self.beta;
        (cov0 >= 0.0).then_some(Weights { spread: scale.sqrt(), mean0, cov0, outer: 0.5 / scale })
    }

    /// The weights for an `n`-state set (valid by construction).
    pub(crate) fn weights(&self, n: usize) -> Weights {
        self.try_weights(n).expect("UnscentedParams are validated in new()")
    }
}

impl Weights {
    pub(crate) fn mean(&self, k: usize) -> f64 {
        if k == 0 { self.mean0 } else { self.outer }
    }

    pub(crate) fn cov(&self, k: usize) -> f64 {
        if k == 0 { self.cov0 } else { self.outer }
    }
}

/// `Σ W_m,k log(T_k T̄⁻¹)` iterated from `T̄ = T_0` until the step is below [`MEAN_TOLERANCE`]:
/// the mean and each point's tangent deviation from it, and the steps taken.
pub(crate) fn group_mean<const N: usize>(poses: &[Pose; N], w: &Weights) -> (Pose, [Vector6<f64>; N], usize) {
    let mut mean = poses[0];
    let mut deviations = [Vector6::zeros(); N];
    let mut steps = 0;
    loop {
        let inverse = mean.inverse();
        let mut step = Vector6::zeros();
        for (k, (pose, d)) in poses.iter().zip(deviations.iter_mut()).enumerate() {
            *d = Twist::log(&(pose * inverse)).to_vector();
            step += *d * w.mean(k);
        }
        steps += 1;
        mean = twist_from_vector(&step).exp(1.0) * mean;
        mean.rotation.renormalize();
        if step.amax() < MEAN_TOLERANCE || steps >= MEAN_MAX_ITERATIONS {
            // the deviations from the moved mean, to first order in a step below the tolerance
            for d in &mut deviations {
                *d -= step;
            }
            return (mean, deviations, steps);
        }
    }
}

/// The unscented prediction of `state` to `stamp` along the commanded twists of `history`: the
/// 25 points moved through the constant-velocity model one stretch of constant twist at a time,
/// their group mean and covariance, plus `Q(Δ)` over the whole interval. Returns the group mean's
/// iterations (0 when `stamp` is not after the state's), or `None` when `P` is not positive
/// definite (no σ-points exist).
pub(crate) fn predict(
    state: &mut Se3Cv,
    stamp: Timestamp,
    history: &TwistHistory,
    q: &ProcessNoise,
    params: &UnscentedParams,
) -> Option<usize> {
    if stamp <= state.stamp {
        return Some(0);
    }
    let w = params.weights(12);
    let factor = Cholesky::new(&state.p)?;
    let l = factor.l();
    let mut poses = [state.c_from_o; PREDICTION_POINTS];
    let mut velocities = [state.velocity; PREDICTION_POINTS];
    for j in 0..12 {
        let column: SVector<f64, 12> = l.column(j) * w.spread;
        for (k, sign) in [(1 + j, 1.0), (13 + j, -1.0)] {
            let d = column * sign;
            // L is lower triangular: the velocity columns (j ≥ 6) leave the pose at T̂
            if j < 6 {
                poses[k] = twist_from_vector(&d.fixed_rows::<6>(0).into_owned()).exp(1.0) * state.c_from_o;
            }
            velocities[k] += d.fixed_rows::<6>(6);
        }
    }
    let mut elapsed = 0.0;
    history.for_each_piece(state.stamp, stamp, |u, dt| {
        if dt <= 0.0 {
            return;
        }
        let camera = u.scaled(-1.0).exp(dt);
        for (pose, v) in poses.iter_mut().zip(&velocities) {
            *pose = camera * twist_from_vector(v).exp(dt) * *pose;
        }
        elapsed += dt;
    });
    let (mean, deviations, steps) = group_mean(&poses, &w);
    let mean_velocity: Vector6<f64> = velocities.iter().enumerate().map(|(k, v)| v * w.mean(k)).sum();
    // P⁻ = Ξ Ξᵀ + Q(Δ), the columns of Ξ the deviations weighted by √W_c
    let mut xi = SMatrix::<f64, 12, PREDICTION_POINTS>::zeros();
    for (k, (d, v)) in deviations.iter().zip(&velocities).enumerate() {
        let weight = w.cov(k).sqrt();
        xi.fixed_view_mut::<6, 1>(0, k).copy_from(&(d * weight));
        xi.fixed_view_mut::<6, 1>(6, k).copy_from(&((v - mean_velocity) * weight));
    }
    let mut p: Matrix12 = xi * xi.transpose();
    q.add_covariance(elapsed, &mut p);
    state.c_from_o = mean;
    state.velocity = mean_velocity;
    state.p = (p + p.transpose()) * 0.5;
    state.stamp = stamp;
    Some(steps)
}

/// A 13 × 13 matrix over the update's σ-points.
pub(crate) type Matrix13 = SMatrix<f64, UPDATE_POINTS, UPDATE_POINTS>;
/// A 13-vector over the update's σ-points.
pub(crate) type Vector13 = SVector<f64, UPDATE_POINTS>;

impl FeatureEkf {
    /// The unscented update of the predicted `state` (module docs): 13 σ-points on the pose, each
    /// visible LED projected through all of them, gated at its own unscented `S_i`, then fused in
    /// one batch whose `2m × 2m` innovation covariance is inverted through a 13 × 13 matrix.
    pub(super) fn unscented_update(
        &mut self,
        mut state: Se3Cv,
        params: &UnscentedParams,
        mean_iterations: usize,
    ) -> Result<PoseEstimate, EstimateError> {
        let r = self.pixel_std_px * self.pixel_std_px + self.model_var;
        let p_pp: Matrix6<f64> = state.p.fixed_view::<6, 6>(0, 0).into_owned();
        let Some(prior) = Cholesky6::new(&p_pp) else { return Err(self.lose_track(&state)) };
        let w = params.weights(6);
        let sqrt_cov: [f64; UPDATE_POINTS] = std::array::from_fn(|k| w.cov(k).sqrt());
        // the points T_k = exp(δ_k)·T⁻ and the weighted deviations Ξ' = [√W_c,k δ_k] (the centre's
        // δ is zero)
        let mut poses = [state.c_from_o; UPDATE_POINTS];
        let mut xi = SMatrix::<f64, 6, UPDATE_POINTS>::zeros();
        for j in 0..6 {
            let column: Vector6<f64> = prior.l().column(j) * w.spread;
            for (k, sign) in [(1 + j, 1.0), (7 + j, -1.0)] {
                let d = column * sign;
                poses[k] = pbvs_core::twist_from_vector(&d).exp(1.0) * state.c_from_o;
                xi.set_column(k, &(d * sqrt_cov[k]));
            }
        }
        // G = Σ_i Y_iᵀY_i and b = Σ_i Y_iᵀν_i over the fused LEDs, Y_i = [√W_c,k (z_ik − ẑ_i)]
        let (mut g, mut b) = (Matrix13::zeros(), Vector13::zeros());
        let mut update = EkfUpdate { iterations: 1, mean_iterations, ..EkfUpdate::default() };
        let mut sum_sq = 0.0;
        'points: for c in &self.correspondences {
            let mut z = [Vector2::zeros(); UPDATE_POINTS];
            for (zk, pose) in z.iter_mut().zip(&poses) {
                // a σ-point that puts the LED behind the camera leaves it out of this frame
                let Some(uv) = self.intrinsics.project(&(pose * c.point_in_object)) else {
                    update.gated += 1;
                    continue 'points;
                };
                *zk = uv.coords;
            }
            let z_hat: Vector2<f64> = z.iter().enumerate().map(|(k, zk)| zk * w.mean(k)).sum();
            let y =
                SMatrix::<f64, 2, UPDATE_POINTS>::from_fn(|row, k| sqrt_cov[k] * (z[k][row] - z_hat[row]));
            let nu = c.uv.coords - z_hat;
            let s = y * y.transpose() + Matrix2::identity() * r;
            let d2 = s.try_inverse().map_or(f64::NAN, |s_inv| (nu.transpose() * s_inv * nu)[(0, 0)]);
            if d2.is_nan() || d2 > self.gate {
                update.gated += 1;
                continue;
            }
            let yt = y.transpose();
            g += yt * y;
            b += yt * nu;
            sum_sq += nu.norm_squared();
            update.used += 1;
        }
        // S = YYᵀ + rI  ⇒  with M = rI + G:  S⁻¹ν = (ν − Y M⁻¹ b)/r,  P_pz S⁻¹ν = Ξ' M⁻¹ b,
        // P_pz S⁻¹ P_zp = Ξ'(I − r M⁻¹)Ξ'ᵀ = P_pp − r Ξ' M⁻¹ Ξ'ᵀ
        // M ≥ rI is positive definite unless a pixel or the noise is not finite: then, as for a
        // prior with no σ-points, the track is lost and the next frame with 4 LEDs restarts it
        let Some(m) = Cholesky::new(&(g + Matrix13::identity() * r)) else {
            return Err(self.lose_track(&state));
        };
        let m_inv_b = m.solve(&b);
        update.nis = (sum_sq - b.dot(&m_inv_b)) / r;
        let delta = xi * m_inv_b;
        // r Ξ' M⁻¹ Ξ'ᵀ = r XᵀX with X = L⁻¹Ξ'ᵀ (M = LLᵀ): symmetric positive semi-definite
        let x = m.solve_lower(&xi.transpose());
        let posterior = x.transpose() * x * r;
        correct_pose(&mut state, &delta, &posterior, &prior.inverse());
        let rms = if update.used > 0 { (sum_sq / update.used as f64).sqrt() } else { 0.0 };
        self.finish(state, update, rms)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pbvs_core::{Situation, nalgebra::Vector3};

    #[test]
    fn parameters_with_a_negative_covariance_weight_are_refused() {
        assert_eq!(UnscentedParams::new(1.0, 2.0, 0.0), Some(UnscentedParams::default()));
        // Julier's n + κ = 3 for the 6-state set: W_c0 = −1 + 2 and, for 12 states, −1/3 + 2
        assert!(UnscentedParams::new(1.0, 2.0, -3.0).is_some());
        // … and for the 12-state set: no 6-state set (n + κ < 0)
        assert!(UnscentedParams::new(1.0, 2.0, -9.0).is_none());
        // β = 0 with a negative centre weight
        assert!(UnscentedParams::new(1.0, 0.0, -3.0).is_none());
        // the common small α: W_c0 ≈ −10⁶
        assert!(UnscentedParams::new(1e-3, 2.0, 0.0).is_none());
        assert!(UnscentedParams::new(0.0, 2.0, 0.0).is_none());
        assert!(UnscentedParams::new(f64::NAN, 2.0, 0.0).is_none());
        let w = UnscentedParams::new(0.8, 2.0, 1.0).unwrap().weights(6);
        let total = w.mean0 + 12.0 * w.outer;
        assert!((total - 1.0).abs() < 1e-14, "mean weights sum to {total}");
        // the outer points reproduce the covariance: 2 W (n + λ) = 1
        assert!((2.0 * w.outer * w.spread * w.spread - 1.0).abs() < 1e-14);
    }

    /// The mean is a fixed point: the weighted deviations from it sum to zero, and a common left
    /// motion of all points moves it alike (left invariance).
    #[test]
    fn the_group_mean_is_the_fixed_point_of_the_averaging() {
        let w = UnscentedParams::default().weights(12);
        let centre = Situation::new(0.1, -0.05, 0.9, 20.0, -10.0, 35.0).to_pose();
        let mut poses = [centre; PREDICTION_POINTS];
        // a lopsided set (large rotations, unequal ±): the mean is not the centre
        for (k, pose) in poses.iter_mut().enumerate().skip(1) {
            let s = if k < 13 { 1.0 } else { -0.4 };
            let axis = (k - 1) % 12;
            let d = Vector6::from_fn(|i, _| if i == axis % 6 { s * (0.2 + 0.05 * axis as f64) } else { 0.0 });
            *pose = twist_from_vector(&d).exp(1.0) * centre;
        }
        let (mean, deviations, steps) = group_mean(&poses, &w);
        assert!(steps > 2 && steps < MEAN_MAX_ITERATIONS, "{steps} steps");
        let residual: Vector6<f64> = poses
            .iter()
            .enumerate()
            .map(|(k, p)| Twist::log(&(p * mean.inverse())).to_vector() * w.mean(k))
            .sum();
        assert!(residual.amax() < 1e-11, "Σ W log(T T̄⁻¹) = {residual}");
        for (p, d) in poses.iter().zip(&deviations) {
            assert!((Twist::log(&(p * mean.inverse())).to_vector() - d).amax() < 1e-11);
        }
        let motion = Twist::new(Vector3::new(0.3, -0.1, 0.2), Vector3::new(0.5, 0.2, -0.7)).exp(1.0);
        let moved = poses.map(|p| motion * p);
        let (moved_mean, _, _) = group_mean(&moved, &w);
        let gap = Twist::log(&(moved_mean * (motion * mean).inverse())).to_vector().amax();
        assert!(gap < 1e-11, "left invariance: {gap}");
    }

    /// The unscented prediction against Monte Carlo of the same motion model, with a wide and
    /// strongly correlated prior (2–5 cm, 3–6°, velocities of 0.3 m/s and 1 rad/s held for
    /// 0.4 s) and a camera motion: its mean and
    /// covariance are the samples' to within their own sampling error, where the EKF's
    /// linearised prediction misses the mean the model's curvature moves.
    #[test]
    fn the_unscented_prediction_matches_monte_carlo_of_the_motion_model() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, StandardNormal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let t_hat = Situation::new(0.05, -0.03, 0.8, 10.0, -5.0, 20.0).to_pose();
        let w_hat = Vector6::new(0.05, 0.0, -0.1, 0.2, -0.1, 0.3);
        let std = [0.02, 0.03, 0.05, 0.05, 0.08, 0.1, 0.3, 0.3, 0.3, 1.0, 1.0, 1.0];
        // a strongly correlated prior (a tracking filter's pose and velocity errors are): the
        // correlation of a fixed random factor A, P = D·corr(AAᵀ)·D
        let a = Matrix12::from_fn(|_, _| StandardNormal.sample(&mut rng)) + Matrix12::identity();
        let aat = a * a.transpose();
        let corr = Matrix12::from_fn(|i, j| aat[(i, j)] / (aat[(i, i)] * aat[(j, j)]).sqrt());
        let d = Matrix12::from_diagonal(&SVector::<f64, 12>::from_column_slice(&std));
        let p = d * corr * d;
        assert!(p.cholesky().is_some());
        let q = ProcessNoise::uniform(1e-12);
        let mut history = TwistHistory::default();
        let u = Twist::new(Vector3::new(0.1, -0.05, 0.2), Vector3::new(0.1, 0.3, -0.2));
        history.push(Timestamp(0), u);
        let dt = 0.4;
        let to = Timestamp::from_secs(dt);
        let start = Se3Cv { c_from_o: t_hat, velocity: w_hat, p, stamp: Timestamp(0) };
        let mut ukf = start.clone();
        predict(&mut ukf, to, &history, &q, &UnscentedParams::default()).unwrap();
        let mut ekf = start.clone();
        ekf.predict(to, &history, &q);

        // Monte Carlo: samples of the prior through the same model, their group mean by the
        // same iteration (equal weights), their covariance about it
        let n = 50_000;
        let l = p.cholesky().unwrap().unpack();
        let camera = u.scaled(-1.0).exp(dt);
        let samples: Vec<(Pose, Vector6<f64>)> = (0..n)
            .map(|_| {
                let z = SVector::<f64, 12>::from_fn(|_, _| StandardNormal.sample(&mut rng));
                let e = l * z;
                let pose = twist_from_vector(&e.fixed_rows::<6>(0).into_owned()).exp(1.0) * t_hat;
                let v = w_hat + e.fixed_rows::<6>(6);
                (camera * twist_from_vector(&v).exp(dt) * pose, v)
            })
            .collect();
        let mut mean = ekf.c_from_o;
        for _ in 0..10 {
            let inv = mean.inverse();
            let step: Vector6<f64> =
                samples.iter().map(|(t, _)| Twist::log(&(t * inv)).to_vector()).sum::<Vector6<f64>>()
                    / n as f64;
            mean = twist_from_vector(&step).exp(1.0) * mean;
        }
        let inv = mean.inverse();
        let cov: pbvs_core::nalgebra::Matrix6<f64> = samples
            .iter()
            .map(|(t, _)| {
                let e = Twist::log(&(t * inv)).to_vector();
                e * e.transpose()
            })
            .sum::<pbvs_core::nalgebra::Matrix6<f64>>()
            / n as f64;
        let info = cov.try_inverse().unwrap();
        // the squared Mahalanobis distance of each prediction's mean from the samples' (whose own
        // sampling error is about 6/n = 3e-4)
        let distance = |t: &Pose| {
            let e = Twist::log(&(t * inv)).to_vector();
            (e.transpose() * info * e)[(0, 0)]
        };
        let (d_ukf, d_ekf) = (distance(&ukf.c_from_o), distance(&ekf.c_from_o));
        let rel = |a: &Matrix12| {
            let a = a.fixed_view::<6, 6>(0, 0);
            (a - cov).norm() / cov.norm()
        };
        let (c_ukf, c_ekf) = (rel(&ukf.p), rel(&ekf.p));
        // n·d² of an unbiased mean is about χ²(6): its 99.9 % quantile is 22.46 (measured: the
        // UKF's 6.9, the EKF's 216)
        let chi2 = 22.46;
        assert!(d_ukf * (n as f64) < chi2, "the UKF's mean: n·d² = {}", d_ukf * n as f64);
        assert!(d_ekf * n as f64 > chi2, "the EKF's mean: n·d² = {}", d_ekf * n as f64);
        // the samples' covariance is itself uncertain by about 1 % (measured: the UKF's 1.2 %,
        // the EKF's 4.7 %)
        assert!(c_ukf < 0.02 && c_ekf > 2.0 * c_ukf, "covariance error: UKF {c_ukf}, EKF {c_ekf}");
    }
}
