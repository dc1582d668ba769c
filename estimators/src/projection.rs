//! Pixel projection with its Jacobian, shared by LM PnP and the feature EKF.

use pbvs_core::{
    PinholeIntrinsics,
    nalgebra::{Matrix2x6, Point3, Vector2},
};

/// `π(p_c)` (px) and `∂π/∂δ` for a left perturbation `p_c ← exp(δ)·p_c`, `δ = [ρ; φ]`:
///
/// ```text
/// ∂π/∂δ = ∂π/∂p_c · [ I₃  −[p_c]× ],   ∂π/∂p_c = | fx/Z   0    −fx X/Z² |
///                                               |  0    fy/Z  −fy Y/Z² |
/// ```
/// `None` when the point is not in front of the camera.
#[inline]
pub fn project_with_jacobian(
    k: &PinholeIntrinsics,
    p: &Point3<f64>,
) -> Option<(Vector2<f64>, Matrix2x6<f64>)> {
    if !(p.z > 0.0 && p.z.is_finite()) {
        return None;
    }
    let iz = 1.0 / p.z;
    let (x, y) = (p.x * iz, p.y * iz);
    let (a, b) = (k.fx * iz, k.fy * iz);
    // columns: ρ (I₃) then φ (−[p]×), multiplied by ∂π/∂p_c
    #[rustfmt::skip]
    let j = Matrix2x6::new(
        a, 0.0, -a * x, -a * x * p.y, a * (p.z + x * p.x), -a * p.y,
        0.0, b, -b * y, -b * (p.z + y * p.y), b * y * p.x, b * p.x,
    );
    Some((Vector2::new(k.fx * x + k.cx, k.fy * y + k.cy), j))
}

#[cfg(test)]
mod tests {
    use super::*;
    use pbvs_core::twist_from_vector;

    #[test]
    fn jacobian_matches_finite_differences() {
        let k = PinholeIntrinsics::default();
        let p = Point3::new(0.12, -0.07, 0.8);
        let (_, j) = project_with_jacobian(&k, &p).unwrap();
        let h = 1e-7;
        for axis in 0..6 {
            let mut d = pbvs_core::nalgebra::Vector6::zeros();
            d[axis] = h;
            let plus = project_with_jacobian(&k, &(twist_from_vector(&d).exp(1.0) * p)).unwrap().0;
            let minus = project_with_jacobian(&k, &(twist_from_vector(&-d).exp(1.0) * p)).unwrap().0;
            let fd = (plus - minus) / (2.0 * h);
            assert!((fd - j.column(axis)).norm() < 1e-5, "axis {axis}: {fd} vs {}", j.column(axis));
        }
        assert!(project_with_jacobian(&k, &Point3::new(0.0, 0.0, -1.0)).is_none());
    }
}
