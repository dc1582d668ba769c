//! The constant-velocity motion prior between two consecutive frames: residual and Jacobians.
//!
//! ```text
//! e_k = | log(exp(U_k·Δ)·T_{k+1}·T_k⁻¹) − Δ·w_k |      weighted by Q(Δ)⁻¹ (pbvs_core::ProcessNoise)
//!       | w_{k+1} − w_k                          |
//! ```
//! With `E = exp(UΔ)`, `M = E·T₁·T₀⁻¹`, `d = log M`, left perturbations `T ← exp(δ)·T` give
//! `exp(Ad_E δ₁)·M·exp(−δ₀)`, so `∂d/∂δ₁ = 𝒥(d)⁻¹·Ad_E` and `∂d/∂δ₀ = −𝒥(d)⁻¹·Ad_M`, with 𝒥 the
//! left Jacobian of SE(3) ([`pbvs_core::Twist::left_jacobian_inverse`]). The derivation is in
//! `docs/smoother.md`.

use pbvs_core::{
    Matrix12, Pose, Twist, adjoint,
    nalgebra::{Matrix6, SVector, Vector6},
    twist_from_vector,
};

pub(crate) type Vector12 = SVector<f64, 12>;

/// The prior's residual `[log(exp(UΔ)·T₁·T₀⁻¹) − Δ·w₀; w₁ − w₀]`.
pub(crate) fn residual(
    t0: &Pose,
    w0: &Vector6<f64>,
    t1: &Pose,
    w1: &Vector6<f64>,
    u: &Vector6<f64>,
    dt: f64,
) -> Vector12 {
    let m = twist_from_vector(u).exp(dt) * t1 * t0.inverse();
    let d = Twist::log(&m).to_vector();
    let mut e = Vector12::zeros();
    e.fixed_rows_mut::<6>(0).copy_from(&(d - w0 * dt));
    e.fixed_rows_mut::<6>(6).copy_from(&(w1 - w0));
    e
}

/// `∂e/∂x₀` and `∂e/∂x₁` (12 × 12 each, columns `[δ; δw]`), see the module docs.
pub(crate) fn jacobians(t0: &Pose, t1: &Pose, u: &Vector6<f64>, dt: f64) -> (Matrix12, Matrix12) {
    let e = twist_from_vector(u).exp(dt);
    let m = e * t1 * t0.inverse();
    let jl_inv = Twist::log(&m).left_jacobian_inverse();
    let mut j0 = Matrix12::zeros();
    let mut j1 = Matrix12::zeros();
    j0.fixed_view_mut::<6, 6>(0, 0).copy_from(&(-jl_inv * adjoint(&m)));
    j0.fixed_view_mut::<6, 6>(0, 6).copy_from(&(Matrix6::identity() * -dt));
    j0.fixed_view_mut::<6, 6>(6, 6).copy_from(&-Matrix6::identity());
    j1.fixed_view_mut::<6, 6>(0, 0).copy_from(&(jl_inv * adjoint(&e)));
    j1.fixed_view_mut::<6, 6>(6, 6).copy_from(&Matrix6::identity());
    (j0, j1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use pbvs_core::Situation;

    fn perturbed(t: &Pose, w: &Vector6<f64>, axis: usize, h: f64) -> (Pose, Vector6<f64>) {
        let mut d = Vector12::zeros();
        d[axis] = h;
        let dp = Vector6::from_column_slice(&d.as_slice()[..6]);
        (twist_from_vector(&dp).exp(1.0) * t, w + Vector6::from_column_slice(&d.as_slice()[6..]))
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let t0 = Situation::new(0.1, -0.05, 0.9, 10.0, -20.0, 30.0).to_pose();
        let u = Vector6::new(0.03, -0.02, 0.1, 0.2, -0.1, 0.3);
        let w0 = Vector6::new(0.01, 0.0, -0.02, 0.05, 0.02, -0.01);
        let w1 = w0 * 1.1;
        let dt = 0.08;
        // T₁ near the model's prediction, plus a residual
        let t1 = twist_from_vector(&Vector6::new(1e-3, -2e-3, 5e-4, 2e-3, 1e-3, -3e-3)).exp(1.0)
            * twist_from_vector(&u).exp(dt).inverse()
            * twist_from_vector(&w0).exp(dt)
            * t0;
        let (j0, j1) = jacobians(&t0, &t1, &u, dt);
        let h = 1e-6;
        for axis in 0..12 {
            let (a, wa) = perturbed(&t0, &w0, axis, h);
            let (b, wb) = perturbed(&t0, &w0, axis, -h);
            let fd = (residual(&a, &wa, &t1, &w1, &u, dt) - residual(&b, &wb, &t1, &w1, &u, dt)) / (2.0 * h);
            assert!((fd - j0.column(axis)).norm() < 1e-7, "x0 axis {axis}: {fd} vs {}", j0.column(axis));
            let (a, wa) = perturbed(&t1, &w1, axis, h);
            let (b, wb) = perturbed(&t1, &w1, axis, -h);
            let fd = (residual(&t0, &w0, &a, &wa, &u, dt) - residual(&t0, &w0, &b, &wb, &u, dt)) / (2.0 * h);
            assert!((fd - j1.column(axis)).norm() < 1e-7, "x1 axis {axis}: {fd} vs {}", j1.column(axis));
        }
    }
}
