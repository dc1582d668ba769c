//! Iterative PnP: Levenberg–Marquardt on SE(3) minimising the pixel reprojection error
//! (`docs/lm-pnp.md`).
//!
//! ```text
//! p_c,i = T · P_i,          T = c_from_o
//! r_i   = π(p_c,i) − uv_i                                              [px]
//! J_i   = ∂π/∂p_c · [ I₃  −[p_c,i]× ]      left perturbation T ← exp(δ)·T, δ = [ρ; φ] (camera frame)
//! ∂π/∂p_c = | fx/Z   0    −fx X/Z² |
//!           |  0    fy/Z  −fy Y/Z² |
//! (H + λ·diag(H)) δ = −g,   H = Σ J_iᵀJ_i,  g = Σ J_iᵀ r_i                (Marquardt scaling)
//! λ = 0 first (a Gauss–Newton step); accept if the cost Σ‖r_i‖² drops (λ ← λ/10, 0 below 1e-9),
//! else λ ← 10λ (1e-6 from 0, also when H is singular)
//! Σ_δ = σ² H⁻¹,   σ² = known pixel variance, or Σ‖r_i‖²/(2n − 6)
//! ```
//!
//! It needs only 4 points (OpenCV's `SOLVEPNP_ITERATIVE` needs 6 non-planar points for its DLT
//! start): the cold start is POSIT. A warm start is an explicit input,
//! [`LmPnp::estimate_from`], or the [`LmInit::Previous`] policy of [`PoseEstimator::estimate`].
//! The condition number reported is the Frobenius-norm condition `‖S‖_F‖S⁻¹‖_F` of the
//! Marquardt-scaled information `S = D^{-1/2} H D^{-1/2}`, `D = diag(H)`, so metres and radians do
//! not skew it (it lies between the 2-norm condition κ₂ and 6κ₂). Stops: an accepted step with
//! `‖δ‖ <` the step tolerance, a predicted or actual relative cost decrease below 1e-10, or a cost
//! flat to round-off.

use pbvs_core::{
    Correspondences, EstimateError, LedTarget, Observation, PinholeIntrinsics, Pose, PoseEstimate,
    PoseEstimator, collect_correspondences,
    nalgebra::{ArrayStorage, Matrix6, Vector2, Vector6},
    twist_from_vector,
};

use crate::{Posit, projection::project_with_jacobian, small_linalg::Cholesky6};

/// Relative cost change below which LM counts as converged.
const COST_TOLERANCE: f64 = 1e-10;

/// Where [`PoseEstimator::estimate`] starts the iteration.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum LmInit {
    /// From POSIT on the same frame (cold start).
    #[default]
    Posit,
    /// From the previous frame's solution; from POSIT on the first frame and after a failure.
    Previous,
}

/// Levenberg–Marquardt PnP on SE(3).
#[derive(Clone, Debug)]
pub struct LmPnp {
    intrinsics: PinholeIntrinsics,
    target: LedTarget,
    posit: Posit,
    init: LmInit,
    max_iterations: u32,
    step_tolerance: f64,
    noise_fraction: f64,
    pixel_noise_std_px: Option<f64>,
    previous: Option<Pose>,
    correspondences: Correspondences,
}

#[derive(Clone, Copy)]
struct Linearisation {
    h: Matrix6<f64>,
    g: Vector6<f64>,
    cost: f64,
}

impl Linearisation {
    const ZERO: Self = Self {
        h: Matrix6::from_array_storage(ArrayStorage([[0.0; 6]; 6])),
        g: Vector6::from_array_storage(ArrayStorage([[0.0; 6]; 1])),
        cost: 0.0,
    };
}

/// The damping after a rejected step (or a singular system): 1e-6 from a Gauss–Newton step.
fn raise(lambda: f64) -> f64 {
    if lambda == 0.0 { 1e-6 } else { lambda * 10.0 }
}

impl LmPnp {
    /// LM PnP for a camera and a target: POSIT start, 50 iterations at most, step tolerance 1e-10,
    /// covariance from the residual.
    #[must_use]
    pub fn new(intrinsics: PinholeIntrinsics, target: LedTarget) -> Self {
        Self {
            intrinsics,
            // LM polishes the pose: a POSIT start to 1e-3 in ε, or to a tenth of the data's
            // inconsistency, is far inside its basin; measured on 4000 noisy frames, a tighter
            // start changes neither LM's steps nor its result (`docs/lm-pnp.md`).
            posit: Posit::new(intrinsics, target.clone())
                .tolerance(1e-3)
                .max_iterations(100)
                .noise_fraction(0.1),
            target,
            init: LmInit::Posit,
            max_iterations: 50,
            step_tolerance: 1e-10,
            noise_fraction: 0.2,
            pixel_noise_std_px: None,
            previous: None,
            correspondences: Correspondences::new(),
        }
    }

    /// Start policy of [`PoseEstimator::estimate`]. Default: [`LmInit::Posit`].
    #[must_use]
    pub fn init(mut self, init: LmInit) -> Self {
        self.init = init;
        self
    }

    /// Iteration cap. Default: 50.
    #[must_use]
    pub fn max_iterations(mut self, n: u32) -> Self {
        self.max_iterations = n.max(1);
        self
    }

    /// Converged when an accepted step has `‖δ‖ <` this (m and rad). Default: 1e-10.
    #[must_use]
    pub fn step_tolerance(mut self, tolerance: f64) -> Self {
        self.step_tolerance = tolerance;
        self
    }

    /// Also converged when a step is shorter than this fraction of the estimate's own standard
    /// deviation along it: `δᵀHδ < f²·σ²`, with `σ²` the residual's `Σ‖rᵢ‖²/(2n − 6)` (or the
    /// known pixel variance if smaller), so `δᵀHδ/σ²` is the step's squared length in the metric
    /// of the covariance `σ²H⁻¹`. Further steps would move the pose by less than `f` of its noise;
    /// noise-free points (σ² → 0) still run to the step and cost tolerances. 0 turns it off.
    /// Default: 1e-2.
    #[must_use]
    pub fn noise_fraction(mut self, fraction: f64) -> Self {
        self.noise_fraction = fraction.max(0.0);
        self
    }

    /// Known pixel noise σ (px) for the covariance `σ² H⁻¹`. Default: `None`, estimate σ² from the
    /// residual over `2n − 6` degrees of freedom (no covariance then at `n = 3`).
    #[must_use]
    pub fn pixel_noise_std_px(mut self, sigma: Option<f64>) -> Self {
        self.pixel_noise_std_px = sigma;
        self
    }

    /// The pixel variance `σ²` (px²) the noise stop compares a step with: the residual's over
    /// `2n − 6` degrees of freedom, or the known one if smaller (0 without either), so that
    /// points that fit better than the stated noise — noise-free ones — still run to the tight
    /// stops.
    fn noise_variance(&self, cost: f64) -> f64 {
        let n = self.correspondences.len();
        let residual = if 2 * n > 6 { cost / (2 * n - 6) as f64 } else { 0.0 };
        match self.pixel_noise_std_px {
            Some(s) => residual.min(s * s),
            None => residual,
        }
    }

    /// `H`, `g` and the cost at `c_from_o` into `out`; `Err(id, depth)` if a point is not in
    /// front.
    fn linearise(&self, c_from_o: &Pose, out: &mut Linearisation) -> Result<(), (u32, f64)> {
        let k = &self.intrinsics;
        let rotation = c_from_o.rotation.to_rotation_matrix();
        let t = c_from_o.translation.vector;
        let (h, g) = (&mut out.h, &mut out.g);
        *h = Matrix6::zeros();
        *g = Vector6::zeros();
        let mut cost = 0.0;
        for c in &self.correspondences {
            let p = pbvs_core::nalgebra::Point3::from(rotation * c.point_in_object.coords + t);
            let (uv, j) = project_with_jacobian(k, &p).ok_or((c.id, p.z))?;
            let r = Vector2::new(uv.x - c.uv.x, uv.y - c.uv.y);
            cost += r.norm_squared();
            // H += JᵀJ, upper triangle only (mirrored below); g += Jᵀr. The u row of J is zero
            // in ρ_y and the v row in ρ_x, so H₀₁ = 0 and row 0 (1) takes one product per entry.
            let (j00, j11) = (j[(0, 0)], j[(1, 1)]);
            h[(0, 0)] += j00 * j00;
            h[(1, 1)] += j11 * j11;
            g[0] += j00 * r.x;
            g[1] += j11 * r.y;
            for a in 2..6 {
                let (j0a, j1a) = (j[(0, a)], j[(1, a)]);
                h[(0, a)] += j00 * j0a;
                h[(1, a)] += j11 * j1a;
                g[a] += j0a * r.x + j1a * r.y;
                for b in a..6 {
                    h[(a, b)] += j0a * j[(0, b)] + j1a * j[(1, b)];
                }
            }
        }
        for a in 0..6 {
            for b in 0..a {
                h[(a, b)] = h[(b, a)];
            }
        }
        out.cost = cost;
        Ok(())
    }

    /// Runs LM from `c_from_o_guess` (a warm start) on this observation.
    ///
    /// # Errors
    /// * the input errors of [`pbvs_core::collect_correspondences`] (4 points at least);
    /// * `PointBehindCamera` when the guess puts an LED behind the camera;
    /// * `NotConverged` with the best pose after `max_iterations`.
    pub fn estimate_from(
        &mut self,
        observation: &Observation,
        c_from_o_guess: &Pose,
    ) -> Result<PoseEstimate, EstimateError> {
        collect_correspondences(observation, &self.target, 4, &mut self.correspondences)?;
        let result = self.solve(observation, *c_from_o_guess);
        self.previous = result.as_ref().ok().map(|e| e.c_from_o);
        result
    }

    fn solve(&self, observation: &Observation, mut pose: Pose) -> Result<PoseEstimate, EstimateError> {
        let behind = |(id, depth_m)| EstimateError::PointBehindCamera { id, depth_m };
        let mut lin = Linearisation::ZERO;
        self.linearise(&pose, &mut lin).map_err(behind)?;
        let mut next = Linearisation::ZERO;
        // From a POSIT start the Gauss–Newton step (λ = 0) is nearly always good.
        let mut lambda = 0.0;
        let mut cost = lin.cost;
        // The factor of `lin.h` itself, when a Gauss–Newton step computed it: the covariance's.
        let mut factor_of_h = None;
        // δᵀHδ of the last accepted step, if it was a Gauss–Newton-like one (λ < 1e-3).
        let mut previous_quadratic: Option<f64> = None;
        let mut converged = false;
        let mut iterations = 0;
        while iterations < self.max_iterations {
            iterations += 1;
            let factor = if lambda == 0.0 {
                Cholesky6::new(&lin.h)
            } else {
                let mut a = lin.h;
                for i in 0..6 {
                    a[(i, i)] += lambda * lin.h[(i, i)].max(1e-12);
                }
                Cholesky6::new(&a)
            };
            let Some(factor) = factor else {
                lambda = raise(lambda);
                continue;
            };
            if lambda == 0.0 {
                factor_of_h = Some(factor);
            }
            let delta = -factor.solve(&lin.g);
            let candidate = twist_from_vector(&delta).exp(1.0) * pose;
            // The model's predicted decrease, −(2gᵀδ + δᵀHδ): when it is negligible, take the step
            // and stop without paying for another linearisation (H, g stay those of the last
            // iterate, which differs by a step below round-off).
            let quadratic = (delta.transpose() * lin.h * delta)[(0, 0)];
            let predicted = -(2.0 * lin.g.dot(&delta) + quadratic);
            // What is left to the minimum after this step, in units of the estimate's standard
            // deviation (δᵀHδ / σ²): after an accepted step, the iteration's contraction
            // ρ = ‖δₖ‖/‖δₖ₋₁‖ bounds it by ρ/(1 − ρ)·‖δₖ‖ (the a-posteriori bound of a linearly
            // converging iteration; Gauss–Newton near a small residual converges faster); on the
            // first step, without a rate, by the step itself.
            let sigma2 = self.noise_variance(lin.cost);
            let remaining = match previous_quadratic {
                // Only near the minimum, where the rate is the asymptotic one: steps below σ.
                Some(q) if quadratic < q && quadratic < sigma2 => {
                    let rho = (quadratic / q).sqrt();
                    quadratic * (rho / (1.0 - rho)).powi(2)
                }
                _ => quadratic,
            };
            let within_noise = lambda < 1e-3 && remaining < self.noise_fraction.powi(2) * sigma2;
            if delta.norm() < self.step_tolerance
                || predicted.abs() <= COST_TOLERANCE * lin.cost
                || within_noise
            {
                pose = candidate;
                // The cost at the step's end by the model, exact to third order in δ (the σ² and
                // RMS reported belong to the pose returned, not to the one before the step).
                cost = (lin.cost - predicted).max(0.0);
                converged = true;
                break;
            }
            match self.linearise(&candidate, &mut next) {
                Ok(()) if next.cost <= lin.cost => {
                    let decrease = lin.cost - next.cost;
                    pose = candidate;
                    let previous_cost = lin.cost;
                    std::mem::swap(&mut lin, &mut next);
                    factor_of_h = None;
                    previous_quadratic = (lambda < 1e-3).then_some(quadratic);
                    cost = lin.cost;
                    lambda = if lambda <= 1e-9 { 0.0 } else { lambda * 0.1 };
                    // Converged: a negligible step, or a negligible relative cost decrease
                    // (at the quadratic-convergence stage the pose is then within ~1e-8 m).
                    if delta.norm() < self.step_tolerance || decrease <= COST_TOLERANCE * previous_cost {
                        converged = true;
                        break;
                    }
                }
                Ok(()) if next.cost - lin.cost <= COST_TOLERANCE * lin.cost => {
                    // Rejected only by round-off: the cost is flat at the minimum.
                    converged = true;
                    break;
                }
                _ => {
                    previous_quadratic = None;
                    lambda = raise(lambda);
                    // No step of any length lowers the cost: we are at the minimum to machine precision.
                    if lambda > 1e12 {
                        converged = true;
                        break;
                    }
                }
            }
        }
        let n = self.correspondences.len();
        let rms = (cost / n as f64).sqrt();
        let sigma2 = match self.pixel_noise_std_px {
            Some(s) => Some(s * s),
            None if 2 * n > 6 => Some(cost / (2 * n - 6) as f64),
            None => None,
        };
        let h_inv = factor_of_h.or_else(|| Cholesky6::new(&lin.h)).map(|f| f.inverse());
        let covariance = sigma2.and_then(|s2| h_inv.map(|inv| inv * s2));
        // κ_F(S) = ‖S‖_F ‖S⁻¹‖_F of S = D^{-1/2} H D^{-1/2}, D = diag(H): between κ₂ and 6κ₂,
        // and cheap (S⁻¹ = D^{1/2} H⁻¹ D^{1/2} from the inverse we need anyway).
        let condition_number = Some(h_inv.map_or(f64::INFINITY, |inv| {
            let d: Vector6<f64> = lin.h.diagonal().map(|v| v.max(1e-300));
            let r = d.map(|v| 1.0 / v);
            let (mut s2, mut s_inv2) = (0.0, 0.0);
            for j in 0..6 {
                for i in 0..6 {
                    s2 += lin.h[(i, j)] * lin.h[(i, j)] * (r[i] * r[j]);
                    s_inv2 += inv[(i, j)] * inv[(i, j)] * (d[i] * d[j]);
                }
            }
            (s2 * s_inv2).sqrt()
        }));
        let estimate = PoseEstimate {
            covariance,
            condition_number,
            reprojection_rms_px: rms,
            iterations,
            ..PoseEstimate::from_pose(observation.stamp, pose)
        };
        if converged {
            Ok(estimate)
        } else {
            Err(EstimateError::NotConverged { iterations, rms_px: rms, best: Box::new(estimate) })
        }
    }
}

impl PoseEstimator for LmPnp {
    /// # Errors
    /// As [`LmPnp::estimate_from`], plus POSIT's errors on a cold start (`Degenerate`, …).
    fn estimate(&mut self, observation: &Observation) -> Result<PoseEstimate, EstimateError> {
        let guess = match (self.init, self.previous) {
            (LmInit::Previous, Some(previous)) => previous,
            _ => match self.posit.estimate(observation) {
                Ok(e) => e.c_from_o,
                Err(EstimateError::NotConverged { best, .. }) => best.c_from_o,
                Err(e) => {
                    self.previous = None;
                    return Err(e);
                }
            },
        };
        self.estimate_from(observation, &guess)
    }

    fn min_points(&self) -> usize {
        4
    }

    fn reset(&mut self) {
        self.previous = None;
        self.posit.reset();
    }

    fn name(&self) -> &str {
        "lm"
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pbvs_core::{Situation, Twist, nalgebra::Vector3};

    fn observe(c_from_o: &Pose) -> Observation {
        pbvs_core::testing::observe(&PinholeIntrinsics::default(), &LedTarget::default(), c_from_o)
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let mut lm = LmPnp::new(PinholeIntrinsics::default(), LedTarget::default());
        let truth = Situation::new(0.03, -0.02, 0.7, 10.0, 20.0, -15.0).to_pose();
        let obs = observe(&truth);
        collect_correspondences(&obs, &lm.target, 4, &mut lm.correspondences).unwrap();
        let at = Situation::new(0.05, -0.01, 0.75, 12.0, 18.0, -10.0).to_pose();
        // g = Jᵀr; check ∂cost/∂δ = 2g by central differences of the cost along each δ axis.
        let cost_at = |pose: &Pose| {
            let mut lin = Linearisation::ZERO;
            lm.linearise(pose, &mut lin).unwrap();
            lin
        };
        let lin = cost_at(&at);
        for axis in 0..6 {
            let h = 1e-6;
            let mut d = Vector6::zeros();
            d[axis] = h;
            let plus = cost_at(&(twist_from_vector(&d).exp(1.0) * at)).cost;
            let minus = cost_at(&(twist_from_vector(&-d).exp(1.0) * at)).cost;
            let fd = (plus - minus) / (2.0 * h);
            assert!(
                (fd - 2.0 * lin.g[axis]).abs() < 1e-5 * (1.0 + fd.abs()),
                "axis {axis}: {fd} vs {}",
                2.0 * lin.g[axis]
            );
        }
    }

    /// The noise stop's promise: every frame ends within `f` standard deviations of the minimum
    /// `noise_fraction(0)` iterates to (`ΔᵀΣ⁻¹Δ < f²`, `Σ` that minimum's covariance at the known
    /// σ), from a POSIT start and from a warm start at the previous — unrelated — pose, in fewer
    /// steps, with the RMS error against the truth unchanged; noise-free points still reach the
    /// minimum exactly.
    #[test]
    fn noisy_frames_stop_where_the_noise_dominates() {
        use rand::SeedableRng;
        let (k, target) = (PinholeIntrinsics::default(), LedTarget::default());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let f = 0.2;
        let known = Some(0.5);
        let mut cold = LmPnp::new(k, target.clone()).noise_fraction(f).pixel_noise_std_px(known);
        let mut warm = cold.clone().init(LmInit::Previous);
        let mut exact = LmPnp::new(k, target.clone()).noise_fraction(0.0).pixel_noise_std_px(known);
        let mut exact_warm = exact.clone().init(LmInit::Previous);
        let (mut steps_early, mut steps_exact) = (0, 0);
        let (mut worst, mut err_early, mut err_exact) = (0.0f64, 0.0, 0.0);
        let poses = pbvs_core::testing::random_poses(200, &mut rng);
        for truth in &poses {
            let clean = pbvs_core::testing::observe(&k, &target, truth);
            let exact_clean = cold.estimate(&clean).unwrap();
            assert!((exact_clean.c_from_o.translation.vector - truth.translation.vector).norm() < 1e-9);
            let frame = pbvs_core::testing::with_noise(&clean, 0.5, &mut rng);
            let b = exact.estimate(&frame).unwrap();
            let information = b.covariance.unwrap().try_inverse().unwrap();
            let b_warm = exact_warm.estimate(&frame).unwrap();
            assert!((b_warm.c_from_o.translation.vector - b.c_from_o.translation.vector).norm() < 1e-9);
            steps_exact += b.iterations + b_warm.iterations;
            for a in [cold.estimate(&frame).unwrap(), warm.estimate(&frame).unwrap()] {
                steps_early += a.iterations;
                let d = Twist::log(&(a.c_from_o * b.c_from_o.inverse())).to_vector();
                worst = worst.max((d.transpose() * information * d)[(0, 0)].sqrt());
                err_early += (a.c_from_o.translation.vector - truth.translation.vector).norm_squared();
                err_exact += (b.c_from_o.translation.vector - truth.translation.vector).norm_squared();
            }
        }
        assert!(worst < f, "a frame ended {worst} σ from the minimum");
        let ratio = (err_early / err_exact).sqrt();
        assert!((ratio - 1.0).abs() < 1e-3, "RMS error {ratio} × the minimum's");
        assert!(f64::from(steps_early) < 0.8 * f64::from(steps_exact), "{steps_early} vs {steps_exact}");
    }

    #[test]
    fn warm_start_is_an_explicit_input() {
        let truth = Situation::new(0.0, 0.0, 1.0, 5.0, -10.0, 20.0).to_pose();
        let obs = observe(&truth);
        let mut lm = LmPnp::new(PinholeIntrinsics::default(), LedTarget::default());
        let guess =
            Twist::new(Vector3::new(0.01, -0.02, 0.05), Vector3::new(0.05, 0.0, -0.05)).exp(1.0) * truth;
        let est = lm.estimate_from(&obs, &guess).unwrap();
        assert!((est.c_from_o.translation.vector - truth.translation.vector).norm() < 1e-9);
        // A guess with the target behind the camera is refused, not silently replaced.
        let behind = Pose::translation(0.0, 0.0, -1.0);
        assert!(matches!(lm.estimate_from(&obs, &behind), Err(EstimateError::PointBehindCamera { .. })));
    }
}
