//! The Gauss–Newton normal equations of a whole log and their sparse Cholesky solve.
//!
//! One block row per frame, 12 unknowns (`[δρ; δφ; δv; δω]`); pixels fill the diagonal blocks'
//! pose part, the motion prior couples neighbours, so the matrix is block-tridiagonal. The
//! damped system `(H + λ·diag H) δ = −g` goes through faer's supernodal sparse Cholesky; the
//! pattern and the symbolic factorisation are built once per log (or window) and the values are
//! rewritten in place every iteration, so an iteration costs O(frames).

use faer::{
    Conj, Mat, Par, Side,
    dyn_stack::{MemBuffer, MemStack},
    linalg::cholesky::llt::factor::LltRegularization,
    sparse::{
        SparseColMatRef, SymbolicSparseColMatRef,
        linalg::{
            SupernodalThreshold,
            cholesky::{
                CholeskySymbolicParams, SymbolicCholesky, SymmetricOrdering, factorize_symbolic_cholesky,
            },
        },
    },
};
use pbvs_core::{
    Matrix12, PinholeIntrinsics, Pose, ProcessNoise, Timestamp,
    nalgebra::{Matrix6, Point2, Point3, Vector6},
    twist_from_vector,
};
use pbvs_estimators::project_with_jacobian;

use crate::SmootherError;
use crate::prior::{self, Vector12};

/// One prepared frame.
pub(crate) struct Frame {
    pub stamp: Timestamp,
    pub secs: f64,
    /// Usable points with their model points.
    pub points: Vec<(Point3<f64>, Point2<f64>)>,
    /// Per-frame LM PnP on those points (4 at least), the starting pose, and its RMS (px).
    pub initial: Option<(Pose, f64)>,
    /// That pose and its covariance at unit pixel σ (a left perturbation, camera frame).
    pub initial_covariance: Option<(Pose, Matrix6<f64>)>,
    /// Camera twist held from this frame to the next, `[v; ω]`.
    pub u: Vector6<f64>,
}

/// Every frame's pose and velocity.
#[derive(Clone)]
pub(crate) struct State {
    pub poses: Vec<Pose>,
    pub velocities: Vec<Vector6<f64>>,
}

impl State {
    /// The frames `range` of this state.
    pub fn slice(&self, range: std::ops::Range<usize>) -> Self {
        Self { poses: self.poses[range.clone()].to_vec(), velocities: self.velocities[range].to_vec() }
    }
}

/// The cost's settings: camera, robust loss, motion prior, pixel noise.
pub(crate) struct Model<'a> {
    pub intrinsics: &'a PinholeIntrinsics,
    pub huber_k: Option<f64>,
    pub process_noise: &'a ProcessNoise,
    pub sigma: f64,
}

/// What the Gauss–Newton loop reached on one set of frames.
pub(crate) struct Solved {
    pub state: State,
    pub iterations: usize,
    pub converged: bool,
}

/// The normal equations, block-wise: `diag[k]` is block (k, k), `below[k]` is block (k+1, k).
pub(crate) struct Normal {
    pub cost: f64,
    pub diag: Vec<Matrix12>,
    pub below: Vec<Matrix12>,
    pub g: Vec<Vector12>,
}

/// The pose blocks of `H⁻¹` (the Gauss–Newton covariance of each frame's `[δρ; δφ]`, the
/// left perturbation of ᶜTₒ), by block-tridiagonal selected inversion in O(frames):
///
/// ```text
/// forward    S_0 = D_0,   S_k = D_k − B_{k−1} S_{k−1}⁻¹ B_{k−1}ᵀ       B_k = H(k+1, k)
/// backward   Σ_{N−1} = S_{N−1}⁻¹,   Σ_k = S_k⁻¹ + S_k⁻¹ B_kᵀ Σ_{k+1} B_k S_k⁻¹
/// ```
///
/// `None` when a Schur complement is not positive definite (an unobservable frame).
pub(crate) fn pose_covariances(normal: &Normal) -> Option<Vec<Matrix6<f64>>> {
    let n = normal.diag.len();
    let mut s_inv: Vec<Matrix12> = Vec::with_capacity(n);
    for k in 0..n {
        let mut s = normal.diag[k];
        if k > 0 {
            let b = &normal.below[k - 1];
            s -= b * s_inv[k - 1] * b.transpose();
        }
        let s = (s + s.transpose()) * 0.5;
        s_inv.push(s.cholesky()?.inverse());
    }
    let mut sigma = vec![Matrix12::zeros(); n];
    sigma[n - 1] = s_inv[n - 1];
    for k in (0..n - 1).rev() {
        let bs = normal.below[k] * s_inv[k];
        sigma[k] = s_inv[k] + bs.transpose() * sigma[k + 1] * bs;
    }
    Some(sigma.iter().map(|m| m.fixed_view::<6, 6>(0, 0).into_owned()).collect())
}

/// The damped normal equations as a faer sparse matrix: the upper triangle in CSC form, with
/// its pattern (block-tridiagonal, already banded: no fill-reducing reordering needed) and
/// symbolic Cholesky built once per log, the values rewritten in place every iteration.
pub(crate) struct BlockTridiagonal {
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    values: Vec<f64>,
    symbolic: SymbolicCholesky<usize>,
    l_values: Vec<f64>,
    scratch: MemBuffer,
}

impl BlockTridiagonal {
    pub fn new(frames: usize) -> Option<Self> {
        let dim = 12 * frames;
        let (mut col_ptr, mut row_idx) = (Vec::with_capacity(dim + 1), Vec::new());
        col_ptr.push(0);
        for k in 0..frames {
            for c in 0..12 {
                if k > 0 {
                    row_idx.extend((0..12).map(|r| 12 * (k - 1) + r));
                }
                row_idx.extend((0..=c).map(|r| 12 * k + r));
                col_ptr.push(row_idx.len());
            }
        }
        let pattern = SymbolicSparseColMatRef::new_checked(dim, dim, &col_ptr, None, &row_idx);
        let symbolic = factorize_symbolic_cholesky(
            pattern,
            Side::Upper,
            SymmetricOrdering::Identity,
            CholeskySymbolicParams {
                // 12 × 12 blocks: dense enough that the supernodal (BLAS-3) factorisation wins.
                supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
                ..Default::default()
            },
        )
        .ok()?;
        let scratch = MemBuffer::try_new(
            symbolic
                .factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default())
                .or(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq)),
        )
        .ok()?;
        let l_values = vec![0.0; symbolic.len_val()];
        let values = vec![0.0; row_idx.len()];
        Some(Self { col_ptr, row_idx, values, symbolic, l_values, scratch })
    }

    /// Solves `(H + λ·diag H) δ = −g`; `None` when the factorisation fails.
    pub fn solve(&mut self, normal: &Normal, lambda: f64) -> Option<Vec<f64>> {
        let frames = normal.diag.len();
        let dim = 12 * frames;
        let mut i = 0;
        for (k, d) in normal.diag.iter().enumerate() {
            for c in 0..12 {
                if k > 0 {
                    // block (k−1, k) = below[k−1]ᵀ
                    let b = &normal.below[k - 1];
                    for r in 0..12 {
                        self.values[i] = b[(c, r)];
                        i += 1;
                    }
                }
                for r in 0..=c {
                    let v = d[(r, c)];
                    self.values[i] = if r == c { v + lambda * v.max(1e-9) } else { v };
                    i += 1;
                }
            }
        }
        let pattern = SymbolicSparseColMatRef::new_checked(dim, dim, &self.col_ptr, None, &self.row_idx);
        let h = SparseColMatRef::new(pattern, &self.values);
        let stack = MemStack::new(&mut self.scratch);
        let llt = self
            .symbolic
            .factorize_numeric_llt::<f64>(
                &mut self.l_values,
                h,
                Side::Upper,
                LltRegularization::default(),
                Par::Seq,
                stack,
                Default::default(),
            )
            .ok()?;
        let mut rhs = Mat::<f64>::from_fn(dim, 1, |i, _| -normal.g[i / 12][i % 12]);
        llt.solve_in_place_with_conj(Conj::No, rhs.as_mut(), Par::Seq, MemStack::new(&mut self.scratch));
        let step: Vec<f64> = (0..dim).map(|i| rhs[(i, 0)]).collect();
        step.iter().all(|v| v.is_finite()).then_some(step)
    }
}

impl Model<'_> {
    /// Cost, gradient and Gauss–Newton Hessian at `state`; `None` when an LED falls behind the
    /// camera (infinite cost).
    pub fn linearise(&self, frames: &[Frame], state: &State) -> Option<Normal> {
        let sigma = self.sigma;
        let n = frames.len();
        let mut normal = Normal {
            cost: 0.0,
            diag: vec![Matrix12::zeros(); n],
            below: vec![Matrix12::zeros(); n.saturating_sub(1)],
            g: vec![Vector12::zeros(); n],
        };
        for (k, f) in frames.iter().enumerate() {
            let t = &state.poses[k];
            let (mut h, mut g) = (Matrix6::<f64>::zeros(), Vector6::<f64>::zeros());
            for (p, uv) in &f.points {
                let (uv_hat, j) = project_with_jacobian(self.intrinsics, &(t * p))?;
                let r = (uv_hat - uv.coords) / sigma;
                let s = r.norm();
                let (rho, weight) = match self.huber_k {
                    Some(kh) if s > kh => (kh * s - 0.5 * kh * kh, kh / s),
                    _ => (0.5 * s * s, 1.0),
                };
                normal.cost += rho;
                let jw = j / sigma;
                h += jw.transpose() * jw * weight;
                g += jw.transpose() * r * weight;
            }
            let mut d = normal.diag[k].fixed_view_mut::<6, 6>(0, 0);
            d += h;
            let mut gk = normal.g[k].fixed_rows_mut::<6>(0);
            gk += g;
        }
        for k in 0..n.saturating_sub(1) {
            let dt = frames[k + 1].secs - frames[k].secs;
            let (t0, t1) = (&state.poses[k], &state.poses[k + 1]);
            let (w0, w1) = (&state.velocities[k], &state.velocities[k + 1]);
            let e = prior::residual(t0, w0, t1, w1, &frames[k].u, dt);
            let (j0, j1) = prior::jacobians(t0, t1, &frames[k].u, dt);
            let w = self.process_noise.information(dt);
            let we = w * e;
            normal.cost += 0.5 * e.dot(&we);
            let (wj0, wj1) = (w * j0, w * j1);
            normal.diag[k] += j0.transpose() * wj0;
            normal.diag[k + 1] += j1.transpose() * wj1;
            normal.below[k] += j1.transpose() * wj0;
            normal.g[k] += j0.transpose() * we;
            normal.g[k + 1] += j1.transpose() * we;
        }
        normal.cost.is_finite().then_some(normal)
    }

    /// `(prior χ² per interval, pixel χ² per point)` at `state`, and the prior's and pixels'
    /// sums with the interval and point counts (for combining windows).
    pub fn chi2_sums(&self, frames: &[Frame], state: &State) -> (f64, usize, f64, usize) {
        let (mut prior, mut pixels, mut points) = (0.0, 0.0, 0usize);
        for k in 0..frames.len().saturating_sub(1) {
            let dt = frames[k + 1].secs - frames[k].secs;
            let (t0, t1) = (&state.poses[k], &state.poses[k + 1]);
            let e = prior::residual(t0, &state.velocities[k], t1, &state.velocities[k + 1], &frames[k].u, dt);
            prior += e.dot(&(self.process_noise.information(dt) * e));
        }
        for (f, t) in frames.iter().zip(&state.poses) {
            for (p, uv) in &f.points {
                if let Some(q) = self.intrinsics.project(&(t * p)) {
                    pixels += (q - uv).norm_squared() / (self.sigma * self.sigma);
                    points += 1;
                }
            }
        }
        (prior, frames.len().saturating_sub(1), pixels, points)
    }

    /// The cost `F` at `state` (∞ when an LED is behind the camera), without the normal
    /// equations: O(1) memory.
    pub fn cost(&self, frames: &[Frame], state: &State) -> f64 {
        let mut cost = 0.0;
        for (f, t) in frames.iter().zip(&state.poses) {
            for (p, uv) in &f.points {
                let Some(q) = self.intrinsics.project(&(t * p)) else { return f64::INFINITY };
                let s = (q - uv).norm() / self.sigma;
                cost += match self.huber_k {
                    Some(kh) if s > kh => kh * s - 0.5 * kh * kh,
                    _ => 0.5 * s * s,
                };
            }
        }
        let (prior, ..) = self.chi2_sums(frames, state);
        cost + 0.5 * prior
    }

    /// Gauss–Newton with Levenberg damping from `state` on `frames`.
    ///
    /// # Errors
    /// [`SmootherError::UnusableStart`] when the start puts an LED behind the camera;
    /// [`SmootherError::Singular`] when the damped equations stay indefinite.
    pub fn solve(
        &self,
        frames: &[Frame],
        mut state: State,
        max_iterations: usize,
    ) -> Result<Solved, SmootherError> {
        let mut current = self.linearise(frames, &state).ok_or(SmootherError::UnusableStart)?;
        let mut solver =
            BlockTridiagonal::new(frames.len()).ok_or(SmootherError::Singular { iteration: 0 })?;
        let (mut lambda, mut iterations, mut converged) = (1e-6, 0, false);
        'outer: while iterations < max_iterations {
            iterations += 1;
            loop {
                let step =
                    solver.solve(&current, lambda).ok_or(SmootherError::Singular { iteration: iterations });
                let step = match step {
                    Ok(s) => s,
                    Err(e) if lambda > 1e8 => return Err(e),
                    Err(_) => {
                        lambda *= 10.0;
                        continue;
                    }
                };
                let candidate = apply(&state, &step);
                match self.linearise(frames, &candidate) {
                    Some(next) if next.cost <= current.cost => {
                        let decrease = (current.cost - next.cost) / current.cost.max(f64::MIN_POSITIVE);
                        let step_max = step.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                        state = candidate;
                        current = next;
                        lambda = (lambda * 0.1).max(1e-12);
                        if decrease < 1e-12 || step_max < 1e-12 {
                            converged = true;
                            break 'outer;
                        }
                        break;
                    }
                    _ if lambda > 1e8 => {
                        // No damped step lowers the cost: a minimum to working precision.
                        converged = true;
                        break 'outer;
                    }
                    _ => lambda *= 10.0,
                }
            }
        }
        Ok(Solved { state, iterations, converged })
    }
}

/// `T_k ← exp(δ_k)·T_k`, `w_k ← w_k + δw_k`.
fn apply(state: &State, step: &[f64]) -> State {
    let mut next = state.clone();
    for (k, (t, w)) in next.poses.iter_mut().zip(next.velocities.iter_mut()).enumerate() {
        let s = &step[12 * k..12 * k + 12];
        let d = Vector6::from_column_slice(&s[..6]);
        *t = twist_from_vector(&d).exp(1.0) * *t;
        t.rotation.renormalize();
        *w += Vector6::from_column_slice(&s[6..]);
    }
    next
}
