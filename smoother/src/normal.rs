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
use pbvs_core::Matrix12;

use crate::prior::Vector12;

/// The normal equations, block-wise: `diag[k]` is block (k, k), `below[k]` is block (k+1, k).
pub(crate) struct Normal {
    pub cost: f64,
    pub diag: Vec<Matrix12>,
    pub below: Vec<Matrix12>,
    pub g: Vec<Vector12>,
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
