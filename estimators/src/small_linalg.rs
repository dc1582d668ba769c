//! A 6×6 Cholesky factorisation unrolled for the LM normal equations (nalgebra's general one
//! costs several times more at this size; measured in `benches/estimators.rs`).

use pbvs_core::nalgebra::{Matrix6, Vector6};

/// Lower-triangular `L` with `A = L Lᵀ`, or `None` if `A` is not positive definite.
#[inline]
pub(crate) fn cholesky6(a: &Matrix6<f64>) -> Option<Matrix6<f64>> {
    let mut l = Matrix6::zeros();
    for j in 0..6 {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= l[(j, k)] * l[(j, k)];
        }
        if d.is_nan() || d <= 0.0 || d.is_infinite() {
            return None;
        }
        let d = d.sqrt();
        l[(j, j)] = d;
        let inv = 1.0 / d;
        for i in (j + 1)..6 {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = s * inv;
        }
    }
    Some(l)
}

/// Solves `L Lᵀ x = b`.
#[inline]
pub(crate) fn cholesky6_solve(l: &Matrix6<f64>, b: &Vector6<f64>) -> Vector6<f64> {
    let mut y = *b;
    for i in 0..6 {
        let mut s = y[i];
        for k in 0..i {
            s -= l[(i, k)] * y[k];
        }
        y[i] = s / l[(i, i)];
    }
    for i in (0..6).rev() {
        let mut s = y[i];
        for k in (i + 1)..6 {
            s -= l[(k, i)] * y[k];
        }
        y[i] = s / l[(i, i)];
    }
    y
}

/// `(L Lᵀ)⁻¹`.
pub(crate) fn cholesky6_inverse(l: &Matrix6<f64>) -> Matrix6<f64> {
    let mut inv = Matrix6::zeros();
    for c in 0..6 {
        let col = cholesky6_solve(l, &Vector6::from_fn(|i, _| if i == c { 1.0 } else { 0.0 }));
        inv.set_column(c, &col);
    }
    inv
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_nalgebra() {
        let m = Matrix6::from_fn(|i, j| ((i * 7 + j * 3) % 5) as f64 * 0.3 + if i == j { 4.0 } else { 0.0 });
        let a = m * m.transpose();
        let l = cholesky6(&a).unwrap();
        assert!((l * l.transpose() - a).amax() < 1e-12);
        let b = Vector6::new(1.0, -2.0, 0.5, 3.0, 0.0, 1.5);
        assert!((a * cholesky6_solve(&l, &b) - b).amax() < 1e-12);
        assert!((a * cholesky6_inverse(&l) - Matrix6::identity()).amax() < 1e-12);
        assert!(cholesky6(&-a).is_none());
    }
}
