//! Dense kernels of one front: assembling symmetric blocks into its lower triangle, and the
//! partial Cholesky that leaves the conditional on the frontal variables and the boundary
//! factor (Schur complement) on the separator. On `faer`'s dense Cholesky and triangular solves.

use super::Isam2;
use crate::GraphError;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{
    cholesky_in_place, cholesky_in_place_scratch, LltError, LltParams,
};
use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::reborrow::*;
use faer::{Accum, Mat, MatMut, Par};

/// The result of partially eliminating a front: the conditional `L₁₁ᵀ δ_F + L₂₁ᵀ δ_S = d` and
/// the boundary factor `(H, b)` on the separator.
pub(super) struct EliminatedFront {
    pub(super) nf: usize,
    /// The factored front: `L₁₁` (lower triangle of the top-left block), `L₂₁` (bottom-left) and
    /// the boundary `H` (bottom-right); the top-right block is scratch.
    pub(super) front: Mat<f64>,
    /// `d` (first `nf` entries) and the boundary `b` (the rest).
    pub(super) b: Vec<f64>,
}

impl EliminatedFront {
    pub(super) fn ns(&self) -> usize {
        self.front.nrows() - self.nf
    }
    pub(super) fn l11(&self) -> faer::MatRef<'_, f64> {
        self.front.as_ref().submatrix(0, 0, self.nf, self.nf)
    }
    pub(super) fn l21(&self) -> faer::MatRef<'_, f64> {
        self.front
            .as_ref()
            .submatrix(self.nf, 0, self.ns(), self.nf)
    }
    pub(super) fn boundary_h(&self) -> faer::MatRef<'_, f64> {
        self.front
            .as_ref()
            .submatrix(self.nf, self.nf, self.ns(), self.ns())
    }
    pub(super) fn d(&self) -> &[f64] {
        &self.b[..self.nf]
    }
    pub(super) fn boundary_b(&self) -> &[f64] {
        &self.b[self.nf..]
    }
}

/// Most spare fronts kept: one update re-eliminates a few large fronts.
const SPARE_FRONTS: usize = 8;
/// Smallest front worth keeping: below it (32 KB) a new front is cheap, and glibc serves it
/// from memory its heap has already touched.
const SPARE_MIN_DIM: usize = 64;

impl Isam2 {
    /// A `dim × dim` zero front: in a dropped clique's memory when one of about that size is
    /// spare (the smallest that holds it, at most a quarter larger, so the front stays
    /// compact), else new.
    pub(super) fn zeroed_front(&mut self, dim: usize) -> Mat<f64> {
        let Some(mut front) = self.take_spare_front(dim) else {
            return Mat::zeros(dim, dim);
        };
        // Fronts are read through their lower triangle only: the rest may keep old values.
        for j in 0..dim {
            front.col_as_slice_mut(j)[j..].fill(0.0);
        }
        front
    }

    /// A `dim × dim` front whose entries are whatever its memory held (the caller writes its
    /// whole lower triangle): a spare one as [`Self::zeroed_front`] picks, else new.
    pub(super) fn unzeroed_front(&mut self, dim: usize) -> Mat<f64> {
        self.take_spare_front(dim)
            .unwrap_or_else(|| Mat::zeros(dim, dim))
    }

    /// The smallest spare front that holds `dim` with at most a quarter to spare, cut to size.
    fn take_spare_front(&mut self, dim: usize) -> Option<Mat<f64>> {
        let fits = |n: usize| dim >= SPARE_MIN_DIM && n >= dim && n <= dim + dim / 4 + 8;
        let best = (0..self.spare_fronts.len())
            .filter(|&i| fits(self.spare_fronts[i].nrows()))
            .min_by_key(|&i| self.spare_fronts[i].nrows())?;
        let mut front = self.spare_fronts.swap_remove(best);
        front.truncate(dim, dim);
        Some(front)
    }

    /// Keeps a dropped clique's front for reuse (the largest [`SPARE_FRONTS`]).
    pub(super) fn keep_spare_front(&mut self, front: Mat<f64>) {
        if front.nrows() < SPARE_MIN_DIM {
            return;
        }
        self.spare_fronts.push(front);
        if self.spare_fronts.len() > SPARE_FRONTS {
            let smallest = (0..self.spare_fronts.len())
                .min_by_key(|&i| self.spare_fronts[i].nrows())
                .unwrap_or(0);
            self.spare_fronts.swap_remove(smallest);
        }
    }

    pub(super) fn reserve_mem(&mut self, dim: usize) {
        let req = cholesky_in_place_scratch::<f64>(dim, Par::Seq, Default::default());
        if self.mem.len() < req.unaligned_bytes_required() + 256 {
            self.mem = MemBuffer::new(req.or(faer::dyn_stack::StackReq::new::<u8>(1 << 16)));
        }
    }

    /// Cholesky of a front's diagonal block in place, and `d = L⁻¹ rhs` over it: the block
    /// starts `offset` dimensions into `frontals` (a non-positive pivot names its variable).
    pub(super) fn factor_diagonal_block(
        &mut self,
        mut block: MatMut<'_, f64>,
        rhs: &mut [f64],
        frontals: &[usize],
        offset: usize,
    ) -> Result<(), GraphError> {
        let n = block.nrows();
        self.reserve_mem(n);
        if let Err(LltError::NonPositivePivot { index }) = cholesky_in_place(
            block.rb_mut(),
            Default::default(),
            Par::Seq,
            MemStack::new(&mut self.mem),
            llt_params(),
        ) {
            let mut acc = 0;
            let mut key = self.var(frontals[0]).key;
            for &v in frontals {
                if offset + index < acc + self.var(v).dim {
                    key = self.var(v).key;
                    break;
                }
                acc += self.var(v).dim;
            }
            return Err(GraphError::IndeterminateSystem { key });
        }
        solve_lower_triangular_in_place(
            block.rb(),
            MatMut::from_column_major_slice_mut(rhs, n, 1),
            Par::Seq,
        );
        Ok(())
    }

    /// An error unless every entry of an eliminated right-hand side is finite.
    pub(super) fn check_finite(&self, b: &[f64], frontals: &[usize]) -> Result<(), GraphError> {
        if b.iter().any(|v| !v.is_finite()) {
            return Err(GraphError::NonFinite {
                what: format!("elimination of variable {}", self.var(frontals[0]).key),
            });
        }
        Ok(())
    }

    /// Partial Cholesky of a front: returns `L₁₁`, `L₂₁`, `d = L₁₁⁻¹b₁`, and the boundary
    /// `(A₂₂ − L₂₁L₂₁ᵀ, b₂ − L₂₁d)`.
    pub(super) fn partial_cholesky(
        &mut self,
        mut front: Mat<f64>,
        mut b: Vec<f64>,
        nf: usize,
        frontals: &[usize],
    ) -> Result<EliminatedFront, GraphError> {
        let n = front.nrows();
        let ns = n - nf;
        {
            let (top, rest) = front.as_mut().split_at_row_mut(nf);
            let (mut l11, _) = top.split_at_col_mut(nf);
            let (b1, b2) = b.split_at_mut(nf);
            self.factor_diagonal_block(l11.rb_mut(), b1, frontals, 0)?;
            if ns > 0 {
                let (mut l21, mut a22) = rest.split_at_col_mut(nf);
                solve_lower_triangular_in_place(l11.rb(), l21.rb_mut().transpose_mut(), Par::Seq);
                // Only the lower triangle of the Schur complement is used.
                faer::linalg::matmul::triangular::matmul(
                    a22.rb_mut(),
                    faer::linalg::matmul::triangular::BlockStructure::TriangularLower,
                    Accum::Add,
                    l21.rb(),
                    faer::linalg::matmul::triangular::BlockStructure::Rectangular,
                    l21.rb().transpose(),
                    faer::linalg::matmul::triangular::BlockStructure::Rectangular,
                    -1.0,
                    Par::Seq,
                );
                matmul(
                    MatMut::from_column_major_slice_mut(b2, ns, 1),
                    Accum::Add,
                    l21.rb(),
                    faer::MatRef::from_column_major_slice(b1, nf, 1),
                    -1.0,
                    Par::Seq,
                );
            }
        }
        self.check_finite(&b, frontals)?;
        Ok(EliminatedFront { nf, front, b })
    }
}

/// faer's blocking for the fronts' Cholesky: recursion below 32 columns in blocks of 64, where its
/// default (64, 128) is tuned for larger matrices. Measured alone on one thread: a 126-dimension
/// front 54 → 39 µs, a 252-dimension one 200 → 192 µs (median of 400).
fn llt_params() -> faer::Spec<LltParams, f64> {
    let mut params: LltParams = faer::Auto::<f64>::auto();
    params.recursion_threshold = 32;
    params.block_size = 64;
    faer::Spec::new(params)
}

pub(super) fn add_boundary(
    front: &mut Mat<f64>,
    b: &mut [f64],
    vars: &[usize],
    h: faer::MatRef<'_, f64>,
    hb: &[f64],
    offset: &[usize],
    dim: impl Fn(usize) -> usize,
) {
    let map = rows_in_front(vars, offset, dim);
    // A boundary is a front's bottom-right block: its columns are contiguous.
    let h = h
        .try_as_col_major()
        .expect("a front's columns are contiguous");
    // New cliques' separators are sorted by position, as their parent's front is: then the
    // lower triangle lands in the lower triangle, column by column.
    let monotonic = map.windows(2).all(|w| w[0] < w[1]);
    // A child's separator is often one block of its parent's front: whole columns then add
    // as slices (vectorised), without the row map.
    let contiguous = map.windows(2).all(|w| w[1] == w[0] + 1);
    for (c, &fc) in map.iter().enumerate() {
        // Boundaries keep only their lower triangle: rows c.. of column c.
        let column = &h.col(c).as_slice()[c..];
        if contiguous {
            let dst = &mut front.col_as_slice_mut(fc)[fc..fc + column.len()];
            dst.iter_mut().zip(column).for_each(|(d, &v)| *d += v);
        } else {
            add_column(front, fc, &map[c..], column, monotonic);
        }
        b[fc] += hb[c];
    }
}

/// Adds a factor's information `(H, b)` over `vars` (`H` symmetric, its lower triangle packed
/// column by column) into the lower triangle of `front` at the variables' offsets. Fronts are used
/// through their lower triangle only, so half the entries are never written.
pub(super) fn add_symmetric_lower(
    front: &mut Mat<f64>,
    b: &mut [f64],
    vars: &[usize],
    hess: &[f64],
    hb: &[f64],
    offset: &[usize],
    dim: impl Fn(usize) -> usize,
) {
    // Factors touch a few variables: their row map lives on the stack.
    let mut rows = [0usize; 24];
    let heap;
    let map: &[usize] = if hb.len() <= rows.len() {
        let mut n = 0;
        for &v in vars {
            for r in 0..dim(v) {
                rows[n] = offset[v] + r;
                n += 1;
            }
        }
        &rows[..n]
    } else {
        heap = rows_in_front(vars, offset, dim);
        &heap
    };
    let m = map.len();
    let monotonic = map.windows(2).all(|w| w[0] < w[1]);
    let mut start = 0;
    for (c, &fc) in map.iter().enumerate() {
        let column = &hess[start..start + m - c];
        add_column(front, fc, &map[c..], column, monotonic);
        b[fc] += hb[c];
        start += m - c;
    }
}

/// The front's row of each local row of a block over `vars`.
fn rows_in_front(vars: &[usize], offset: &[usize], dim: impl Fn(usize) -> usize) -> Vec<usize> {
    let mut map = Vec::with_capacity(vars.len() * 3);
    for &v in vars {
        let o = offset[v];
        map.extend(o..o + dim(v));
    }
    map
}

/// Adds `values` (a local column's entries from its diagonal down) at the front's rows `rows`
/// of column `fc`, mirrored into the lower triangle where a row lies above the diagonal
/// (only when the local order is not the front's: `monotonic` says it is).
fn add_column(front: &mut Mat<f64>, fc: usize, rows: &[usize], values: &[f64], monotonic: bool) {
    if monotonic {
        let col = front.col_as_slice_mut(fc);
        for (&r, &v) in rows.iter().zip(values) {
            col[r] += v;
        }
        return;
    }
    for (&r, &v) in rows.iter().zip(values) {
        if r >= fc {
            front[(r, fc)] += v;
        } else {
            front[(fc, r)] += v;
        }
    }
}

impl Isam2 {
    /// Median wall time (s) of partially eliminating one dense front of `nf` frontal and `ns`
    /// separator dimensions with the update's own kernel, warm, over `repeats` runs: the dense
    /// throughput at that size, for the contact step's floor.
    pub fn dense_front_seconds(nf: usize, ns: usize, repeats: usize) -> f64 {
        let n = nf + ns;
        if nf == 0 {
            return 0.0;
        }
        // A well-conditioned symmetric positive definite front (diagonally dominant).
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let mut a = Mat::<f64>::zeros(n, n);
        for j in 0..n {
            for i in j..n {
                let v = if i == j { n as f64 } else { next() };
                a[(i, j)] = v;
                a[(j, i)] = v;
            }
        }
        let b: Vec<f64> = (0..n).map(|_| next()).collect();
        let mut isam = Isam2::default();
        let mut times: Vec<f64> = (0..repeats.max(1))
            .map(|_| {
                let (front, rhs) = (a.clone(), b.clone());
                let start = std::time::Instant::now();
                let e = isam.partial_cholesky(front, rhs, nf, &[]);
                let s = start.elapsed().as_secs_f64();
                std::hint::black_box(e.is_ok());
                s
            })
            .collect();
        times.sort_by(f64::total_cmp);
        times[times.len() / 2]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Isam2Params;

    #[test]
    fn add_symmetric_lower_writes_the_lower_triangle_at_the_offsets() {
        // Two 1-d variables at offsets 1 and 0 of a 2 × 2 front.
        let mut front = Mat::<f64>::zeros(2, 2);
        let mut b = vec![0.0; 2];
        let h = [4.0, 1.0, 3.0]; // packed lower triangle over (v0, v1)
        add_symmetric_lower(&mut front, &mut b, &[0, 1], &h, &[1.0, 2.0], &[1, 0], |_| 1);
        assert_eq!(
            (front[(1, 1)], front[(0, 0)], front[(1, 0)]),
            (4.0, 3.0, 1.0)
        );
        assert_eq!(front[(0, 1)], 0.0, "the upper triangle is never written");
        assert_eq!(b, vec![2.0, 1.0]);
    }

    #[test]
    fn a_boundary_in_another_order_than_its_front_lands_mirrored_in_the_lower_triangle() {
        // A 2-variable boundary (1-d each) whose first variable sits at the front's row 2 and
        // second at row 0: its (1, 0) entry belongs at (2, 0) of the front.
        let h = Mat::from_fn(2, 2, |r, c| [[5.0, 0.0], [7.0, 6.0]][r][c]);
        for (offsets, expect) in [
            ([2, 0], [(2, 2, 5.0), (0, 0, 6.0), (2, 0, 7.0)]),
            ([0, 2], [(0, 0, 5.0), (2, 2, 6.0), (2, 0, 7.0)]),
        ] {
            let mut front = Mat::<f64>::zeros(3, 3);
            let mut b = vec![0.0; 3];
            add_boundary(
                &mut front,
                &mut b,
                &[0, 1],
                h.as_ref(),
                &[1.0, 2.0],
                &offsets,
                |_| 1,
            );
            for (r, c, v) in expect {
                assert_eq!(front[(r, c)], v, "({r}, {c}) with offsets {offsets:?}");
            }
            assert_eq!((front[(0, 2)], front[(1, 1)]), (0.0, 0.0));
            assert_eq!((b[offsets[0]], b[offsets[1]]), (1.0, 2.0));
        }
    }

    #[test]
    fn a_spare_front_comes_back_zeroed_at_the_size_asked_and_only_when_it_fits() {
        let mut isam = Isam2::new(Isam2Params::default());
        isam.keep_spare_front(Mat::from_fn(100, 100, |_, _| 7.0));
        isam.keep_spare_front(Mat::from_fn(10, 10, |_, _| 7.0)); // too small to keep
        assert_eq!(isam.spare_fronts.len(), 1);
        // Too large for it, and too small to use it compactly: new fronts.
        for dim in [101, 70] {
            let f = isam.zeroed_front(dim);
            assert_eq!((f.nrows(), f.ncols()), (dim, dim));
            assert_eq!(isam.spare_fronts.len(), 1, "dim {dim}");
        }
        let f = isam.zeroed_front(90);
        assert!(isam.spare_fronts.is_empty(), "the spare was used");
        assert_eq!((f.nrows(), f.ncols()), (90, 90));
        for j in 0..90 {
            assert!(
                f.col_as_slice(j)[j..].iter().all(|&v| v == 0.0),
                "column {j}"
            );
        }
    }

    #[test]
    fn partial_cholesky_leaves_the_schur_complement() {
        // [[4, 2], [2, 3]], b = [2, 1]: eliminating the first leaves 3 − 2²/4 = 2 and
        // 1 − (2/2)·(2/2) = 0.
        let mut isam = Isam2::new(Isam2Params::default());
        let front = Mat::from_fn(2, 2, |r, c| [[4.0, 2.0], [2.0, 3.0]][r][c]);
        let e = isam
            .partial_cholesky(front, vec![2.0, 1.0], 1, &[])
            .unwrap();
        assert!((e.l11()[(0, 0)] - 2.0).abs() < 1e-15 && (e.l21()[(0, 0)] - 1.0).abs() < 1e-15);
        assert!((e.boundary_h()[(0, 0)] - 2.0).abs() < 1e-15);
        assert!((e.d()[0] - 1.0).abs() < 1e-15 && e.boundary_b()[0].abs() < 1e-15);
    }
}
