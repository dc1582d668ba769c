//! A Cholesky factorisation for small fixed sizes (the 6 × 6 LM normal equations, the unscented
//! filter's 12 × 12 covariance and 13 × 13 σ-point system): nalgebra's general one costs several
//! times more at these sizes (measured in `benches/estimators.rs`).

use pbvs_core::nalgebra::{SMatrix, SVector};

/// `A = L Lᵀ` with `L` lower triangular, and the reciprocals of `L`'s diagonal (the solves then
/// multiply instead of dividing).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Cholesky<const N: usize> {
    l: SMatrix<f64, N, N>,
    inv_diag: [f64; N],
}

/// The 6 × 6 factor of the pose problems.
pub(crate) type Cholesky6 = Cholesky<6>;

impl<const N: usize> Cholesky<N> {
    /// The factor of `a` (only its lower triangle is read), or `None` if `a` is not positive
    /// definite.
    #[inline]
    pub(crate) fn new(a: &SMatrix<f64, N, N>) -> Option<Self> {
        let mut l = SMatrix::<f64, N, N>::zeros();
        let mut inv_diag = [0.0; N];
        for j in 0..N {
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
            for i in (j + 1)..N {
                let mut s = a[(i, j)];
                for k in 0..j {
                    s -= l[(i, k)] * l[(j, k)];
                }
                l[(i, j)] = s * inv;
            }
        }
        Some(Self { l, inv_diag })
    }

    /// The lower-triangular factor `L`.
    pub(crate) fn l(&self) -> &SMatrix<f64, N, N> {
        &self.l
    }

    /// `L⁻¹ B` for the columns of `B` (forward substitution).
    #[inline]
    pub(crate) fn solve_lower<const C: usize>(&self, b: &SMatrix<f64, N, C>) -> SMatrix<f64, N, C> {
        let l = &self.l;
        let mut y = *b;
        for c in 0..C {
            for i in 0..N {
                let mut s = y[(i, c)];
                for k in 0..i {
                    s -= l[(i, k)] * y[(k, c)];
                }
                y[(i, c)] = s * self.inv_diag[i];
            }
        }
        y
    }

    /// Solves `L Lᵀ x = b`.
    #[inline]
    pub(crate) fn solve(&self, b: &SVector<f64, N>) -> SVector<f64, N> {
        let l = &self.l;
        let mut y = self.solve_lower(b);
        for i in (0..N).rev() {
            let mut s = y[i];
            for k in (i + 1)..N {
                s -= l[(k, i)] * y[k];
            }
            y[i] = s * self.inv_diag[i];
        }
        y
    }

    /// `(L Lᵀ)⁻¹ = L⁻ᵀ L⁻¹`, from the triangular inverse `M = L⁻¹` (a third of the work of N
    /// solves); symmetric by construction.
    pub(crate) fn inverse(&self) -> SMatrix<f64, N, N> {
        let l = &self.l;
        // M = L⁻¹, lower triangular: M_jj = 1/L_jj, M_ij = −(Σ_{k=j}^{i−1} L_ik M_kj) / L_ii
        let mut m = SMatrix::<f64, N, N>::zeros();
        for j in 0..N {
            m[(j, j)] = self.inv_diag[j];
            for i in (j + 1)..N {
                let mut s = 0.0;
                for k in j..i {
                    s += l[(i, k)] * m[(k, j)];
                }
                m[(i, j)] = -s * self.inv_diag[i];
            }
        }
        // (MᵀM)_ij = Σ_{k ≥ max(i, j)} M_ki M_kj
        let mut inv = SMatrix::<f64, N, N>::zeros();
        for j in 0..N {
            for i in j..N {
                let mut s = 0.0;
                for k in i..N {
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
    use pbvs_core::nalgebra::{Matrix6, Vector6};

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
        // the other sizes, and the triangular solve
        let m = SMatrix::<f64, 13, 13>::from_fn(|i, j| {
            ((i * 5 + j * 11) % 7) as f64 * 0.2 + if i == j { 3.0 } else { 0.0 }
        });
        let a = m * m.transpose();
        let chol = Cholesky::new(&a).unwrap();
        let x = SMatrix::<f64, 13, 3>::from_fn(|i, j| (i as f64 - 2.0 * j as f64) * 0.1);
        let y = chol.solve_lower(&x);
        assert!((chol.l() * y - x).amax() < 1e-12);
        assert!((a * chol.inverse() - SMatrix::<f64, 13, 13>::identity()).amax() < 1e-11);
    }
}
