//! A faster 2-D convolution for training on CPU: implicit or explicit im2col + faer's GEMM.
//!
//! candle 0.11's CPU convolution backward goes through a direct transposed convolution and a
//! large-kernel convolution, ~5× its forward (measured). Here a convolution is one custom op,
//! `y_n = W·im2col(x_n)` per sample, whose backward is two more (`dx_n = col2im(Wᵀ·dy_n)`,
//! `dW = Σ dy_n·im2col(x_n)ᵀ`): faer GEMMs (AVX-512 where the CPU has it), samples in
//! parallel — no batch-sized column matrices. Stride-1 convolutions read their im2col rows in
//! place from a padded channels-last copy of the sample ([`implicit`]); strided ones copy them
//! into one reused per-thread buffer. Weight names match `candle_nn::conv2d` (`weight`,
//! `bias`).

use candle_core::{CpuStorage, CustomOp1, CustomOp2, CustomOp3, Layout, Module, Shape, Tensor};
use candle_nn::VarBuilder;
use rayon::prelude::*;

mod implicit;

/// Geometry of an im2col transform.
#[derive(Clone, Copy, Debug)]
struct Geometry {
    c: usize,
    h: usize,
    w: usize,
    k: usize,
    stride: usize,
    pad: usize,
}

impl Geometry {
    /// Per sample: output positions `L`, im2col rows `C·k·k`, input values `C·H·W`.
    fn sizes(&self) -> (usize, usize, usize) {
        let (ho, wo) = self.out();
        (ho * wo, self.c * self.k * self.k, self.c * self.h * self.w)
    }

    fn out(&self) -> (usize, usize) {
        (
            (self.h + 2 * self.pad - self.k) / self.stride + 1,
            (self.w + 2 * self.pad - self.k) / self.stride + 1,
        )
    }
}

/// A row-major `f32` matrix view: `rows × cols`, rows `stride` apart, or (with `transposed`)
/// the transpose of such a view stored `cols × rows`.
#[derive(Clone, Copy)]
struct View<'a> {
    data: &'a [f32],
    stride: usize,
    transposed: bool,
}

impl<'a> View<'a> {
    fn new(data: &'a [f32], stride: usize) -> Self {
        Self {
            data,
            stride,
            transposed: false,
        }
    }
    fn t(self) -> Self {
        Self {
            transposed: true,
            ..self
        }
    }
    fn mat(&self, rows: usize, cols: usize) -> faer::MatRef<'a, f32> {
        if self.transposed {
            faer::MatRef::from_row_major_slice_with_stride(self.data, cols, rows, self.stride)
                .transpose()
        } else {
            faer::MatRef::from_row_major_slice_with_stride(self.data, rows, cols, self.stride)
        }
    }
}

/// `C = A·B` (or `C += A·B`) with `A` `m×k`, `B` `k×n` and `C` `m×n` row-major with row
/// stride `ldc`, single-threaded (callers parallelise over samples).
#[allow(clippy::too_many_arguments)]
fn sgemm(
    (m, n, k): (usize, usize, usize),
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
    a: View,
    b: View,
) {
    // Built as the transpose of a column-major view: faer 0.24.4's
    // `from_row_major_slice_with_stride_mut` swaps the two strides.
    let dst = faer::MatMut::from_column_major_slice_with_stride_mut(c, n, m, ldc).transpose_mut();
    let accum = if accumulate {
        faer::Accum::Add
    } else {
        faer::Accum::Replace
    };
    faer::linalg::matmul::matmul(dst, accum, a.mat(m, k), b.mat(k, n), 1.0f32, faer::Par::Seq);
}

/// Output rows per tile: the tile's im2col columns (`kk` rows of `rows · wo`) stay within
/// ~512 KiB, so they are still in cache when the GEMM (or col2im) reads them back.
fn tile_rows(kk: usize, wo: usize, ho: usize) -> usize {
    ((128 * 1024) / (kk * wo).max(1)).clamp(1, ho)
}

/// Output columns `ox` whose input column `ox·stride + kj − pad` lies inside `[0, w)`.
fn valid_columns(g: &Geometry, kj: usize, wo: usize) -> (usize, usize) {
    let lo = g.pad.saturating_sub(kj).div_ceil(g.stride);
    // ox·stride + kj − pad ≤ w − 1  ⇔  ox ≤ (w − 1 + pad − kj) / stride
    let hi = match (g.w + g.pad).checked_sub(kj + 1) {
        Some(v) => (v / g.stride + 1).min(wo),
        None => 0,
    };
    (lo, hi.max(lo))
}

/// The im2col columns of output rows `rows` of sample `x` into `col` (`C·k·k` rows of
/// `rows.len() · wo`).
fn im2col(g: &Geometry, x: &[f32], rows: std::ops::Range<usize>, col: &mut [f32]) {
    let (_, wo) = g.out();
    let tl = rows.len() * wo;
    for c in 0..g.c {
        for ki in 0..g.k {
            for kj in 0..g.k {
                let row = (c * g.k + ki) * g.k + kj;
                let dst = &mut col[row * tl..(row + 1) * tl];
                let (lo, hi) = valid_columns(g, kj, wo);
                for (r, oy) in rows.clone().enumerate() {
                    let d = &mut dst[r * wo..(r + 1) * wo];
                    let y = (oy * g.stride + ki) as isize - g.pad as isize;
                    if y < 0 || y >= g.h as isize || lo >= hi {
                        d.fill(0.0);
                        continue;
                    }
                    d[..lo].fill(0.0);
                    d[hi..].fill(0.0);
                    let src = &x[c * g.h * g.w + y as usize * g.w..][..g.w];
                    let x0 = lo * g.stride + kj - g.pad;
                    if g.stride == 1 {
                        d[lo..hi].copy_from_slice(&src[x0..x0 + (hi - lo)]);
                    } else {
                        for (o, v) in d[lo..hi].iter_mut().zip(src[x0..].iter().step_by(g.stride)) {
                            *o = *v;
                        }
                    }
                }
            }
        }
    }
}

/// Adds the im2col columns `col` of output rows `rows` back into sample `x` (the adjoint of
/// [`im2col`]).
fn col2im(g: &Geometry, col: &[f32], rows: std::ops::Range<usize>, x: &mut [f32]) {
    let (_, wo) = g.out();
    let tl = rows.len() * wo;
    for c in 0..g.c {
        for ki in 0..g.k {
            for kj in 0..g.k {
                let row = (c * g.k + ki) * g.k + kj;
                let src = &col[row * tl..(row + 1) * tl];
                let (lo, hi) = valid_columns(g, kj, wo);
                if lo >= hi {
                    continue;
                }
                for (r, oy) in rows.clone().enumerate() {
                    let y = (oy * g.stride + ki) as isize - g.pad as isize;
                    if y < 0 || y >= g.h as isize {
                        continue;
                    }
                    let dst = &mut x[c * g.h * g.w + y as usize * g.w..][..g.w];
                    let s = &src[r * wo + lo..r * wo + hi];
                    let x0 = lo * g.stride + kj - g.pad;
                    if g.stride == 1 {
                        for (d, v) in dst[x0..x0 + (hi - lo)].iter_mut().zip(s) {
                            *d += *v;
                        }
                    } else {
                        for (d, v) in dst[x0..].iter_mut().step_by(g.stride).zip(s) {
                            *d += *v;
                        }
                    }
                }
            }
        }
    }
}

/// The output-row tiles of a convolution with `kk` im2col rows.
fn tiles(g: &Geometry, kk: usize) -> impl Iterator<Item = std::ops::Range<usize>> {
    let (ho, wo) = g.out();
    let t = tile_rows(kk, wo, ho);
    (0..ho.div_ceil(t)).map(move |i| i * t..((i + 1) * t).min(ho))
}

thread_local! {
    /// Per-thread im2col buffer, reused across samples and layers (no large allocations).
    static COLS: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
}

fn with_cols<R>(len: usize, f: impl FnOnce(&mut [f32]) -> R) -> R {
    COLS.with(|c| {
        let mut c = c.borrow_mut();
        if c.len() < len {
            c.resize(len, 0.0);
        }
        f(&mut c[..len])
    })
}

fn contiguous<'a>(s: &'a CpuStorage, l: &Layout, what: &str) -> candle_core::Result<&'a [f32]> {
    match s {
        CpuStorage::F32(v) => match l.contiguous_offsets() {
            Some((a, b)) => Ok(&v[a..b]),
            None => candle_core::bail!("{what}: input must be contiguous"),
        },
        _ => candle_core::bail!("{what}: only f32 is supported"),
    }
}

/// The convolution `y_n = act(W · im2col(x_n) + b)`: `(B, C, H, W)`, `(Cout, C·k·k)`, `(Cout)`
/// → `(B, Cout, L)`, `act` the identity or ReLU. Samples run in parallel, each through one
/// reused im2col buffer; bias and ReLU are fused so they cost no extra pass or tensor.
struct ConvForward {
    g: Geometry,
    relu: bool,
}
/// `dx_n = col2im(Wᵀ · dy_n)`: `(B, Cout, L)`, `(Cout, C·k·k)` → `(B, C, H, W)`.
struct ConvBackwardData(Geometry);
/// `dW = Σ_n dy_n · im2col(x_n)ᵀ` and `db = Σ_n dy_n · 1`: `(B, C, H, W)`, `(B, Cout, L)` →
/// `(Cout, C·k·k + 1)`, db in the last column.
struct ConvBackwardWeight(Geometry);
/// The data of two contiguous `f32` inputs of one shape.
fn same_shape<'a>(
    s1: &'a CpuStorage,
    l1: &Layout,
    s2: &'a CpuStorage,
    l2: &Layout,
    what: &str,
) -> candle_core::Result<(&'a [f32], &'a [f32])> {
    if l1.dims() != l2.dims() {
        candle_core::bail!("{what}: shapes differ");
    }
    Ok((contiguous(s1, l1, what)?, contiguous(s2, l2, what)?))
}

/// `f(a_i, b_i)` for every element of two equal-length slices, in parallel chunks.
fn zip_map(a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> f32 + Sync) -> Vec<f32> {
    let mut out = vec![0f32; a.len()];
    out.par_chunks_mut(1 << 14)
        .zip(a.par_chunks(1 << 14).zip(b.par_chunks(1 << 14)))
        .for_each(|(o, (a, b))| {
            for ((o, a), b) in o.iter_mut().zip(a).zip(b) {
                *o = f(*a, *b);
            }
        });
    out
}

/// The ReLU's backward: `dy ⊙ [y > 0]`, `(…)`, `(…)` → `(…)`.
struct ReluMask;

impl CustomOp3 for ConvForward {
    fn name(&self) -> &'static str {
        "conv-im2col"
    }
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let g = self.g;
        let x = contiguous(s1, l1, "conv")?;
        let w = contiguous(s2, l2, "conv")?;
        let bias = contiguous(s3, l3, "conv")?;
        let b = l1.dims()[0];
        let cout = l2.dims()[0];
        let (l, kk, per_x) = g.sizes();
        let wo = g.out().1;
        let mut y = vec![0f32; b * cout * l];
        if implicit::applies(&g) {
            let kernel = implicit::kernel_rows(w, cout, g.c, g.k, false);
            y.par_chunks_mut(cout * l).enumerate().for_each(|(n, yn)| {
                let xn = &x[n * per_x..(n + 1) * per_x];
                implicit::forward_sample(&g, &kernel, Some(bias), self.relu, xn, yn);
            });
            return Ok((CpuStorage::F32(y), Shape::from((b, cout, l))));
        }
        y.par_chunks_mut(cout * l).enumerate().for_each(|(n, yn)| {
            for (row, bv) in yn.chunks_mut(l).zip(bias) {
                row.fill(*bv);
            }
            let xn = &x[n * per_x..(n + 1) * per_x];
            for rows in tiles(&g, kk) {
                let tl = rows.len() * wo;
                with_cols(kk * tl, |col| {
                    im2col(&g, xn, rows.clone(), col);
                    let yt = &mut yn[rows.start * wo..];
                    let (wm, cm) = (View::new(w, kk), View::new(col, tl));
                    sgemm((cout, tl, kk), yt, l, true, wm, cm);
                });
            }
            if self.relu {
                yn.iter_mut().for_each(|v| *v = v.max(0.0));
            }
        });
        Ok((CpuStorage::F32(y), Shape::from((b, cout, l))))
    }
    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _bias: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let grad = grad.contiguous()?;
        let grad = if self.relu {
            grad.apply_op2_no_bwd(res, &ReluMask)?
        } else {
            grad
        };
        let dx = grad.apply_op2_no_bwd(w, &ConvBackwardData(self.g))?;
        // One pass gives dW and, in its last column, db.
        let dwb = x.apply_op2_no_bwd(&grad, &ConvBackwardWeight(self.g))?;
        let kk = dwb.dim(1)? - 1;
        let dw = dwb.narrow(1, 0, kk)?.contiguous()?;
        let db = dwb.narrow(1, kk, 1)?.squeeze(1)?.contiguous()?;
        Ok((Some(dx), Some(dw), Some(db)))
    }
}

impl CustomOp2 for ReluMask {
    fn name(&self) -> &'static str {
        "relu-mask"
    }
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (dy, y) = same_shape(s1, l1, s2, l2, "relu mask")?;
        let out = zip_map(dy, y, |d, y| if y > 0.0 { d } else { 0.0 });
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }
}

impl CustomOp2 for ConvBackwardData {
    fn name(&self) -> &'static str {
        "conv-backward-data"
    }
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let g = self.0;
        let dy = contiguous(s1, l1, "conv backward")?;
        let w = contiguous(s2, l2, "conv backward")?;
        let b = l1.dims()[0];
        let cout = l2.dims()[0];
        let (l, kk, per_x) = g.sizes();
        let wo = g.out().1;
        let mut dx = vec![0f32; b * per_x];
        if implicit::applies(&g) {
            // The same convolution of dy with the kernel flipped, channels swapped.
            let kernel = implicit::kernel_rows(w, cout, g.c, g.k, true);
            let gt = Geometry { c: cout, ..g };
            dx.par_chunks_mut(per_x).enumerate().for_each(|(n, dxn)| {
                let dy_n = &dy[n * cout * l..(n + 1) * cout * l];
                implicit::forward_sample(&gt, &kernel, None, false, dy_n, dxn);
            });
            return Ok((CpuStorage::F32(dx), Shape::from((b, g.c, g.h, g.w))));
        }
        dx.par_chunks_mut(per_x).enumerate().for_each(|(n, dxn)| {
            let dy_n = &dy[n * cout * l..(n + 1) * cout * l];
            for rows in tiles(&g, kk) {
                let tl = rows.len() * wo;
                with_cols(kk * tl, |col| {
                    let (wt, dyt) = (View::new(w, kk).t(), View::new(&dy_n[rows.start * wo..], l));
                    sgemm((kk, tl, cout), col, tl, false, wt, dyt);
                    col2im(&g, col, rows.clone(), dxn);
                })
            }
        });
        Ok((CpuStorage::F32(dx), Shape::from((b, g.c, g.h, g.w))))
    }
}

/// Adds one sample's `dW = dy · im2col(x)ᵀ` to `dw` (`cout × C·k·k`), tile by tile.
fn add_weight_gradient_im2col(g: &Geometry, xn: &[f32], dy_n: &[f32], dw: &mut [f32], cout: usize) {
    let (l, kk, _) = g.sizes();
    let wo = g.out().1;
    for rows in tiles(g, kk) {
        let tl = rows.len() * wo;
        with_cols(kk * tl, |col| {
            im2col(g, xn, rows.clone(), col);
            let dyt = View::new(&dy_n[rows.start * wo..], l);
            sgemm((cout, kk, tl), dw, kk, true, dyt, View::new(col, tl).t());
        });
    }
}

/// Adds one sample's bias gradient (each output channel's sum of `dy`, `l` values a channel).
fn add_bias_gradient(db: &mut [f32], dy_n: &[f32], l: usize) {
    for (b, row) in db.iter_mut().zip(dy_n.chunks(l)) {
        *b += row.iter().sum::<f32>();
    }
}

/// Samples per partial weight gradient: small enough that a batch of 32 keeps 8 threads busy,
/// large enough that the partials' reduction stays negligible.
const SAMPLES_PER_PARTIAL: usize = 4;

impl CustomOp2 for ConvBackwardWeight {
    fn name(&self) -> &'static str {
        "conv-backward-weight"
    }
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let g = self.0;
        let x = contiguous(s1, l1, "conv backward")?;
        let dy = contiguous(s2, l2, "conv backward")?;
        let b = l1.dims()[0];
        let cout = l2.dims()[1];
        let (l, kk, per_x) = g.sizes();
        // One partial sum per fixed chunk of samples, then a fixed-order reduction: the sums'
        // order depends on the batch alone, so the trained bytes do not depend on the thread
        // count.
        let partials: Vec<(Vec<f32>, Vec<f32>)> = (0..b)
            .collect::<Vec<_>>()
            .par_chunks(SAMPLES_PER_PARTIAL)
            .map(|ns| {
                let mut dw = vec![0f32; cout * kk];
                let mut db = vec![0f32; cout];
                let samples = ns.iter().map(|&n| {
                    (
                        &x[n * per_x..(n + 1) * per_x],
                        &dy[n * cout * l..(n + 1) * cout * l],
                    )
                });
                if implicit::applies(&g) {
                    let mut rows = vec![vec![0f32; cout * g.k * g.c]; g.k];
                    for (xn, dy_n) in samples {
                        implicit::add_weight_gradient(&g, xn, dy_n, &mut rows);
                        add_bias_gradient(&mut db, dy_n, l);
                    }
                    implicit::scatter_weight_gradient(&g, &rows, cout, &mut dw, kk);
                } else {
                    for (xn, dy_n) in samples {
                        add_weight_gradient_im2col(&g, xn, dy_n, &mut dw, cout);
                        add_bias_gradient(&mut db, dy_n, l);
                    }
                }
                (dw, db)
            })
            .collect();
        let mut dwb = vec![0f32; cout * (kk + 1)];
        for (pw, pb) in partials {
            for (o, (row, b)) in dwb.chunks_mut(kk + 1).zip(pw.chunks(kk).zip(pb)) {
                o[..kk].iter_mut().zip(row).for_each(|(a, v)| *a += v);
                o[kk] += b;
            }
        }
        Ok((CpuStorage::F32(dwb), Shape::from((cout, kk + 1))))
    }
}

/// `relu(a + b)` in one pass, whose backward is one masking pass shared by both inputs (the
/// residual join of a ResNet block; candle's composed add, ReLU and their backward take five
/// element-wise passes and as many temporary tensors).
struct AddRelu;

impl CustomOp2 for AddRelu {
    fn name(&self) -> &'static str {
        "add-relu"
    }
    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (a, b) = same_shape(s1, l1, s2, l2, "add-relu")?;
        let out = zip_map(a, b, |a, b| (a + b).max(0.0));
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }
    fn bwd(
        &self,
        _a: &Tensor,
        _b: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let g = grad.contiguous()?.apply_op2_no_bwd(res, &ReluMask)?;
        Ok((Some(g.clone()), Some(g)))
    }
}

/// `relu(a + b)` for tensors of one shape, fused forward and backward.
pub fn add_relu(a: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    a.contiguous()?.apply_op2(&b.contiguous()?, AddRelu)
}

/// Nearest-neighbour 2× upsampling of `(B, C, H, W)` maps, whose backward is a 2×2 sum pool
/// (candle's goes through a grouped convolution, one small convolution per channel).
struct Upsample2x;
/// The 2×2 sum pool: `(B, C, 2H, 2W)` → `(B, C, H, W)`.
struct SumPool2x;

impl CustomOp1 for Upsample2x {
    fn name(&self) -> &'static str {
        "upsample-2x"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = contiguous(s, l, "upsample")?;
        let &[b, c, h, w] = l.dims() else {
            candle_core::bail!("upsample: expected (B, C, H, W)");
        };
        let mut y = vec![0f32; b * c * 4 * h * w];
        y.par_chunks_mut(4 * h * w)
            .zip(x.par_chunks(h * w))
            .for_each(|(ym, xm)| {
                for (i, row) in xm.chunks(w).enumerate() {
                    let out = &mut ym[2 * i * 2 * w..(2 * i + 1) * 2 * w];
                    for (o, v) in out.chunks_mut(2).zip(row) {
                        o.fill(*v);
                    }
                    ym.copy_within(2 * i * 2 * w..(2 * i + 1) * 2 * w, (2 * i + 1) * 2 * w);
                }
            });
        Ok((CpuStorage::F32(y), Shape::from((b, c, 2 * h, 2 * w))))
    }
    fn bwd(
        &self,
        _x: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        Ok(Some(grad.contiguous()?.apply_op1_no_bwd(&SumPool2x)?))
    }
}

impl CustomOp1 for SumPool2x {
    fn name(&self) -> &'static str {
        "sum-pool-2x"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let g = contiguous(s, l, "sum pool")?;
        let &[b, c, h2, w2] = l.dims() else {
            candle_core::bail!("sum pool: expected (B, C, H, W)");
        };
        let (h, w) = (h2 / 2, w2 / 2);
        let mut x = vec![0f32; b * c * h * w];
        x.par_chunks_mut(h * w)
            .zip(g.par_chunks(h2 * w2))
            .for_each(|(xm, gm)| {
                for i in 0..h {
                    let (r0, r1) = (&gm[2 * i * w2..][..w2], &gm[(2 * i + 1) * w2..][..w2]);
                    for (j, o) in xm[i * w..(i + 1) * w].iter_mut().enumerate() {
                        *o = r0[2 * j] + r0[2 * j + 1] + r1[2 * j] + r1[2 * j + 1];
                    }
                }
            });
        Ok((CpuStorage::F32(x), Shape::from((b, c, h, w))))
    }
}

/// Nearest-neighbour 2× upsampling of `(B, C, H, W)`, with a fast backward.
pub fn upsample_2x(x: &Tensor) -> candle_core::Result<Tensor> {
    x.contiguous()?.apply_op1(Upsample2x)
}

/// A square-kernel convolution with "same"-style padding `k / 2`.
#[derive(Clone, Debug)]
pub struct FastConv2d {
    weight: Tensor,
    bias: Tensor,
    k: usize,
    stride: usize,
    relu: bool,
}

impl FastConv2d {
    /// The same convolution followed by a fused ReLU.
    pub fn with_relu(mut self) -> Self {
        self.relu = true;
        self
    }
}

/// Builds a [`FastConv2d`] with the variables `weight` (`cout × cin × k × k`) and `bias`.
pub fn fast_conv2d(
    cin: usize,
    cout: usize,
    k: usize,
    stride: usize,
    vb: VarBuilder,
) -> candle_core::Result<FastConv2d> {
    let weight = vb.get_with_hints(
        (cout, cin, k, k),
        "weight",
        candle_nn::init::DEFAULT_KAIMING_NORMAL,
    )?;
    let bias = vb.get_with_hints(cout, "bias", candle_nn::init::ZERO)?;
    Ok(FastConv2d {
        weight,
        bias,
        k,
        stride,
        relu: false,
    })
}

impl Module for FastConv2d {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let (b, c, h, w) = x.dims4()?;
        let g = Geometry {
            c,
            h,
            w,
            k: self.k,
            stride: self.stride,
            pad: self.k / 2,
        };
        let (ho, wo) = g.out();
        let cout = self.weight.dim(0)?;
        let wm = self.weight.reshape((cout, c * self.k * self.k))?;
        x.contiguous()?
            .apply_op3(&wm, &self.bias, ConvForward { g, relu: self.relu })? // (B, cout, L)
            .reshape((b, cout, ho, wo))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn upsample_2x_matches_candle_forward_and_backward() {
        let dev = candle_core::Device::Cpu;
        let v: Vec<f32> = (0..2 * 3 * 4 * 5)
            .map(|i| (i as f32 * 0.37).sin())
            .collect();
        let x = Var::from_vec(v, (2, 3, 4, 5), &dev).unwrap();
        let w: Vec<f32> = (0..2 * 3 * 8 * 10)
            .map(|i| (i as f32 * 0.11).cos())
            .collect();
        let w = Tensor::from_vec(w, (2, 3, 8, 10), &dev).unwrap();
        let fast = upsample_2x(x.as_tensor()).unwrap();
        let slow = x.as_tensor().upsample_nearest2d(8, 10).unwrap();
        let f: Vec<f32> = fast.flatten_all().unwrap().to_vec1().unwrap();
        let s: Vec<f32> = slow.flatten_all().unwrap().to_vec1().unwrap();
        assert_eq!(f, s);
        let gf = (fast * &w).unwrap().sum_all().unwrap().backward().unwrap();
        let gs = (slow * &w).unwrap().sum_all().unwrap().backward().unwrap();
        let a: Vec<f32> = gf
            .get(&x)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        let b: Vec<f32> = gs
            .get(&x)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        for (a, b) in a.iter().zip(&b) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    #[test]
    fn add_relu_matches_the_composed_ops_forward_and_backward() {
        let dev = candle_core::Device::Cpu;
        let a = Var::from_vec(vec![-1.0f32, 0.5, 2.0, -0.2, 0.1, -3.0], (2, 3), &dev).unwrap();
        let b = Var::from_vec(vec![0.5f32, -1.0, 1.0, 0.3, -0.05, 4.0], (2, 3), &dev).unwrap();
        let w = Tensor::from_vec(vec![1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0], (2, 3), &dev).unwrap();
        let fused = add_relu(a.as_tensor(), b.as_tensor()).unwrap();
        let composed = (a.as_tensor() + b.as_tensor()).unwrap().relu().unwrap();
        let f: Vec<f32> = fused.flatten_all().unwrap().to_vec1().unwrap();
        let c: Vec<f32> = composed.flatten_all().unwrap().to_vec1().unwrap();
        assert_eq!(f, c);
        let gf = (fused * &w).unwrap().sum_all().unwrap().backward().unwrap();
        let gc = (composed * &w)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        for v in [&a, &b] {
            let x: Vec<f32> = gf.get(v).unwrap().flatten_all().unwrap().to_vec1().unwrap();
            let y: Vec<f32> = gc.get(v).unwrap().flatten_all().unwrap().to_vec1().unwrap();
            assert_eq!(x, y);
        }
    }
    use candle_core::{DType, Device, Var};
    use candle_nn::{Conv2dConfig, VarMap};

    #[test]
    fn matches_candle_conv_forward_and_backward() {
        let dev = Device::Cpu;
        for (k, stride, h, w) in [
            (3, 1, 8, 8),
            (3, 2, 8, 8),
            (1, 2, 8, 8),
            (1, 1, 8, 8),
            (3, 2, 7, 5),
            (5, 1, 6, 9),
        ] {
            let vm = VarMap::new();
            let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
            for relu in [false, true] {
                let fast = fast_conv2d(3, 5, k, stride, vb.pp(format!("c{relu}"))).unwrap();
                let fast = if relu { fast.with_relu() } else { fast };
                let reference = candle_nn::Conv2d::new(
                    fast.weight.clone(),
                    Some(fast.bias.clone()),
                    Conv2dConfig {
                        padding: k / 2,
                        stride,
                        ..Default::default()
                    },
                );
                let x = Var::from_tensor(&Tensor::randn(0f32, 1.0, (2, 3, h, w), &dev).unwrap())
                    .unwrap();
                let a = fast.forward(x.as_tensor()).unwrap();
                let b = reference.forward(x.as_tensor()).unwrap();
                let b = if relu { b.relu().unwrap() } else { b };
                assert_eq!(a.dims(), b.dims());
                let d = (&a - &b)
                    .unwrap()
                    .abs()
                    .unwrap()
                    .max_all()
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap();
                assert!(d < 1e-4, "forward k {k} s {stride}: {d}");
                let ga = a.sqr().unwrap().sum_all().unwrap().backward().unwrap();
                let gb = b.sqr().unwrap().sum_all().unwrap().backward().unwrap();
                for t in [x.as_tensor(), &fast.weight, &fast.bias] {
                    let (u, v) = (ga.get(t).unwrap(), gb.get(t).unwrap());
                    let d = (u - v)
                        .unwrap()
                        .abs()
                        .unwrap()
                        .max_all()
                        .unwrap()
                        .to_scalar::<f32>()
                        .unwrap();
                    assert!(d < 1e-3, "backward k {k} s {stride}: {d}");
                }
            }
        }
    }

    #[test]
    fn weight_gradient_does_not_depend_on_the_thread_count() {
        let grads = |threads: usize| -> Vec<f32> {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let dev = Device::Cpu;
                let mut vm = VarMap::new();
                let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
                let conv = fast_conv2d(2, 4, 3, 1, vb).unwrap();
                // Fixed weights: candle's initialiser is not seeded.
                let w: Vec<f32> = (0..4 * 2 * 3 * 3)
                    .map(|i| (i as f32 * 0.29).cos())
                    .collect();
                vm.set_one("weight", Tensor::from_vec(w, (4, 2, 3, 3), &dev).unwrap())
                    .unwrap();
                let v: Vec<f32> = (0..11 * 2 * 6 * 6)
                    .map(|i| (i as f32 * 0.713).sin())
                    .collect();
                let x = Tensor::from_vec(v, (11, 2, 6, 6), &dev).unwrap();
                let g = conv
                    .forward(&x)
                    .unwrap()
                    .sqr()
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .backward()
                    .unwrap();
                let mut out: Vec<f32> = g
                    .get(&conv.weight)
                    .unwrap()
                    .flatten_all()
                    .unwrap()
                    .to_vec1()
                    .unwrap();
                out.extend(g.get(&conv.bias).unwrap().to_vec1::<f32>().unwrap());
                out
            })
        };
        let one = grads(1);
        assert!(one.iter().any(|v| *v != 0.0));
        for threads in [2, 3] {
            let many = grads(threads);
            let same = one
                .iter()
                .zip(&many)
                .all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "{threads} threads");
        }
    }
}
