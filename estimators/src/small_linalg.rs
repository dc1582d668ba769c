//! A 6×6 Cholesky factorisation unrolled for the LM normal equations (nalgebra's general one
//! costs several times more at this size; measured in `benches/estimators.rs`).

use pbvs_core::nalgebra::{Matrix6, Vector6};

/// `A = L Lᵀ` with `L` lower triangular, and the reciprocals of `L`'s diagonal (the solves then
/// multiply instead of dividing).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Cholesky6 {
    l: Matrix6<f64>,
    inv_diag: [f64; 6],
}

impl Cholesky6 {
    /// The factor of `a` (only its lower triangle is read), or `None` if `a` is not positive
    /// definite.
    #[inline]
    pub(crate) fn new(a: &Matrix6<f64>) -> Option<Self> {
        let mut l = Matrix6::zeros();
        let mut inv_diag = [0.0; 6];
        for j in 0..6 {
            let mut d = a[(j, j)];
            for k in 0..j {
                d -= l[(j, k)] * l[(j, k)];
            }
            if !(d > 0.0 && d.is_finite()) {
                return None;
            }
            let d = d.sqrt();
            l[(j, j)] = d;
            let inv = 1.0 / d;
            inv_diag[j] = inv;
            for i in (j + 1)..6 {
                let mut s = a[(i, j)];
                for k in 0..j {
                    s -= l[(i, k)] * l[(j, k)];
                }
                l[(i, j)] = s * inv;
            }
        }
        Some(Self { l, inv_diag })
    }

    /// Solves `L Lᵀ x = b`.
    #[inline]
    pub(crate) fn solve(&self, b: &Vector6<f64>) -> Vector6<f64> {
        let l = &self.l;
        let mut y = *b;
        for i in 0..6 {
            let mut s = y[i];
            for k in 0..i {
                s -= l[(i, k)] * y[k];
            }
            y[i] = s * self.inv_diag[i];
        }
        for i in (0..6).rev() {
            let mut s = y[i];
            for k in (i + 1)..6 {
                s -= l[(k, i)] * y[k];
            }
            y[i] = s * self.inv_diag[i];
        }
        y
    }

    /// `(L Lᵀ)⁻¹ = L⁻ᵀ L⁻¹`, from the triangular inverse `M = L⁻¹` (a third of the work of six
    /// solves); symmetric by construction.
    pub(crate) fn inverse(&self) -> Matrix6<f64> {
        let l = &self.l;
        // M = L⁻¹, lower triangular: M_jj = 1/L_jj, M_ij = −(Σ_{k=j}^{i−1} L_ik M_kj) / L_ii
        let mut m = Matrix6::zeros();
        for j in 0..6 {
            m[(j, j)] = self.inv_diag[j];
            for i in (j + 1)..6 {
                let mut s = 0.0;
                for k in j..i {
                    s += l[(i, k)] * m[(k, j)];
                }
                m[(i, j)] = -s * self.inv_diag[i];
            }
        }
        // (MᵀM)_ij = Σ_{k ≥ max(i, j)} M_ki M_kj
        let mut inv = Matrix6::zeros();
        for j in 0..6 {
            for i in j..6 {
                let mut s = 0.0;
                for k in i..6 {
                    s += m[(k, i)] * m[(k, j)];
                }
                inv[(i, j)] = s;
                inv[(j, i)] = s;
            }
        }
        inv
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_nalgebra() {
        let m = Matrix6::from_fn(|i, j| ((i * 7 + j * 3) % 5) as f64 * 0.3 + if i == j { 4.0 } else { 0.0 });
        let a = m * m.transpose();
        let chol = Cholesky6::new(&a).unwrap();
        assert!((chol.l * chol.l.transpose() - a).amax() < 1e-12);
        let b = Vector6::new(1.0, -2.0, 0.5, 3.0, 0.0, 1.5);
        assert!((a * chol.solve(&b) - b).amax() < 1e-12);
        let inv = chol.inverse();
        assert!((a * inv - Matrix6::identity()).amax() < 1e-12);
        assert!((inv - a.try_inverse().unwrap()).amax() < 1e-12 * inv.amax());
        assert!(Cholesky6::new(&-a).is_none());
        assert!(Cholesky6::new(&Matrix6::from_element(f64::NAN)).is_none());
    }
}
