//! Stride-1 "same" convolutions without an im2col buffer. With the input padded and stored
//! channels-last, the im2col rows of one kernel row `ki` — every `kj` and channel, in the
//! order `kj · C + c` — are a single strided view of it (row stride 1, column stride `C`), so
//! each kernel row is one GEMM that reads the input in place. The output is computed at the
//! padded width (the pad columns then dropped); the data gradient is the same convolution of
//! the output gradient with the kernel flipped and its channels swapped; the weight gradient
//! is one GEMM per kernel row against the same views. On the auto-encoder's 64×64 maps of 8
//! channels, copying im2col columns cost as much as the GEMMs that read them. (One GEMM per
//! tap on channel-planar input, which needs no transposition, was measured slower: GEMMs with
//! an inner dimension of 8 spend their time in the output's load and store.)

use super::Geometry;
use faer::{Accum, MatMut, MatRef, Par};

/// Whether `g` takes this path: stride 1, an odd kernel, padding `k / 2`. (Under stride 2 a
/// single column stride through the output positions needs them at the input's padded
/// width, more than twice the output's: im2col is cheaper there.)
pub(super) fn applies(g: &Geometry) -> bool {
    g.stride == 1 && g.k % 2 == 1 && g.pad == g.k / 2
}

/// Padded width, and the output length at that width (`h · wp`).
fn padded(g: &Geometry) -> (usize, usize) {
    let wp = g.w + 2 * g.pad;
    (wp, g.h * wp)
}

/// `buf` holding at least `len` elements, its first `len` returned (contents unspecified: the
/// callers write every element they read).
fn at_least(buf: &mut Vec<f32>, len: usize) -> &mut [f32] {
    if buf.len() < len {
        buf.resize(len, 0.0);
    }
    &mut buf[..len]
}

/// `out[i·C + c] = rows[c][i]`: one pixel row of `C` channel rows, channels-last (a fixed `C`
/// lets the compiler keep each pixel's channels in a register).
fn interleave<const C: usize>(rows: [&[f32]; C], out: &mut [f32]) {
    let n = out.len() / C;
    let rows = rows.map(|r| &r[..n]);
    for (i, px) in out.chunks_exact_mut(C).enumerate() {
        for c in 0..C {
            px[c] = rows[c][i];
        }
    }
}

/// Row `y` of every channel of `x` (`C × H × W`) channels-last into `out` (`W · C`).
fn channels_last_row(g: &Geometry, x: &[f32], y: usize, out: &mut [f32]) {
    let plane = g.h * g.w;
    let row = |c: usize| &x[c * plane + y * g.w..][..g.w];
    match g.c {
        1 => out.copy_from_slice(row(0)),
        3 => interleave::<3>(std::array::from_fn(row), out),
        8 => interleave::<8>(std::array::from_fn(row), out),
        16 => interleave::<16>(std::array::from_fn(row), out),
        24 => interleave::<24>(std::array::from_fn(row), out),
        _ => {
            for c in 0..g.c {
                for (i, v) in row(c).iter().enumerate() {
                    out[i * g.c + c] = *v;
                }
            }
        }
    }
}

/// Sample `x` (`C × H × W`) channels-last into `xp`, padded by `pad` on every side and one
/// spare row (the views of the last kernel row reach `k − 1` elements past the padding).
/// Only the padding is zeroed, the rest written once.
fn pad_channels_last<'a>(g: &Geometry, x: &[f32], xp: &'a mut Vec<f32>) -> &'a [f32] {
    let (wp, _) = padded(g);
    let row_len = wp * g.c;
    let xp = at_least(xp, (g.h + 2 * g.pad + 1) * row_len);
    xp[..g.pad * row_len].fill(0.0);
    xp[(g.pad + g.h) * row_len..].fill(0.0);
    for y in 0..g.h {
        let row = &mut xp[(y + g.pad) * row_len..][..row_len];
        row[..g.pad * g.c].fill(0.0);
        row[(g.pad + g.w) * g.c..].fill(0.0);
        channels_last_row(g, x, y, &mut row[g.pad * g.c..(g.pad + g.w) * g.c]);
    }
    xp
}

/// The im2col rows of kernel row `ki` over every padded output position: `k·C × h·wp`.
fn rows_of<'a>(g: &Geometry, xp: &'a [f32], ki: usize) -> MatRef<'a, f32> {
    let (wp, n) = padded(g);
    MatRef::from_column_major_slice_with_stride(&xp[ki * wp * g.c..], g.k * g.c, n, g.c)
}

/// Per kernel row `ki`, the weights `(cout, C, k, k)` as a row-major `cout × k·C` matrix in
/// the views' row order; `flip` gives the data gradient's kernel (`(C, cout, k, k)`,
/// flipped in both axes) instead.
pub(super) fn kernel_rows(
    w: &[f32],
    cout: usize,
    cin: usize,
    k: usize,
    flip: bool,
) -> Vec<Vec<f32>> {
    let at = |o: usize, c: usize, ki: usize, kj: usize| w[((o * cin + c) * k + ki) * k + kj];
    (0..k)
        .map(|ki| {
            if flip {
                // Output channels are the forward's inputs, inputs its outputs.
                let mut m = vec![0f32; cin * k * cout];
                for c in 0..cin {
                    for kj in 0..k {
                        for o in 0..cout {
                            m[c * k * cout + kj * cout + o] = at(o, c, k - 1 - ki, k - 1 - kj);
                        }
                    }
                }
                m
            } else {
                let mut m = vec![0f32; cout * k * cin];
                for o in 0..cout {
                    for kj in 0..k {
                        for c in 0..cin {
                            m[o * k * cin + kj * cin + c] = at(o, c, ki, kj);
                        }
                    }
                }
                m
            }
        })
        .collect()
}

thread_local! {
    /// Per-thread padded input and padded-width output, reused across samples and layers.
    static BUFFERS: std::cell::RefCell<(Vec<f32>, Vec<f32>)> =
        const { std::cell::RefCell::new((Vec::new(), Vec::new())) };
}

/// `dst (m × n, row-major, row stride ld) (+)= a · b`, single-threaded.
fn gemm(
    dst: &mut [f32],
    (m, n, ld): (usize, usize, usize),
    accum: Accum,
    a: MatRef<f32>,
    b: MatRef<f32>,
) {
    let dst = MatMut::from_column_major_slice_with_stride_mut(dst, n, m, ld).transpose_mut();
    faer::linalg::matmul::matmul(dst, accum, a, b, 1.0f32, Par::Seq);
}

/// One sample's convolution `y = act(conv(x) + bias)`: `x` is `C × H × W` (`g.c = C`),
/// `y` is `cout × H × W`, `kernel` from [`kernel_rows`].
pub(super) fn forward_sample(
    g: &Geometry,
    kernel: &[Vec<f32>],
    bias: Option<&[f32]>,
    relu: bool,
    x: &[f32],
    y: &mut [f32],
) {
    let (wq, n) = padded(g);
    let (ho, wo) = g.out();
    let cout = y.len() / (ho * wo);
    BUFFERS.with(|b| {
        let (xbuf, ybuf) = &mut *b.borrow_mut();
        let xp = pad_channels_last(g, x, xbuf);
        // The first kernel row's GEMM overwrites every element.
        let yp = at_least(ybuf, cout * n);
        for (ki, wk) in kernel.iter().enumerate() {
            let a = MatRef::from_row_major_slice(wk, cout, g.k * g.c);
            let accum = if ki == 0 { Accum::Replace } else { Accum::Add };
            gemm(yp, (cout, n, n), accum, a, rows_of(g, xp, ki));
        }
        for o in 0..cout {
            let b = bias.map_or(0.0, |b| b[o]);
            for r in 0..ho {
                let src = &yp[o * n + r * wq..][..wo];
                let dst = &mut y[(o * ho + r) * wo..][..wo];
                for (d, s) in dst.iter_mut().zip(src) {
                    let v = s + b;
                    *d = if relu { v.max(0.0) } else { v };
                }
            }
        }
    });
}

/// Adds one sample's weight gradient to `dw` (per kernel row, `cout × k·C` in
/// [`kernel_rows`]' order): `x` is `C × H × W`, `dy` is `cout × H × W`.
pub(super) fn add_weight_gradient(g: &Geometry, x: &[f32], dy: &[f32], dw: &mut [Vec<f32>]) {
    let (wq, n) = padded(g);
    let (ho, wo) = g.out();
    let cout = dy.len() / (ho * wo);
    BUFFERS.with(|b| {
        let (xbuf, dybuf) = &mut *b.borrow_mut();
        let xp = pad_channels_last(g, x, xbuf);
        // The output gradient at the padded width, zero in the pad columns so that the
        // views' positions there add nothing.
        let dyp = at_least(dybuf, cout * n);
        for o in 0..cout {
            for r in 0..ho {
                let row = &mut dyp[o * n + r * wq..][..wq];
                row[..wo].copy_from_slice(&dy[(o * ho + r) * wo..][..wo]);
                row[wo..].fill(0.0);
            }
        }
        let a = MatRef::from_row_major_slice(&*dyp, cout, n);
        let kc = g.k * g.c;
        for (ki, d) in dw.iter_mut().enumerate() {
            gemm(
                d,
                (cout, kc, kc),
                Accum::Add,
                a,
                rows_of(g, xp, ki).transpose(),
            );
        }
    });
}

/// The weight gradient per kernel row back in the weights' layout `(cout, C·k·k)`, added to
/// `out` (row stride `ld`, so that a bias column may follow).
pub(super) fn scatter_weight_gradient(
    g: &Geometry,
    dw: &[Vec<f32>],
    cout: usize,
    out: &mut [f32],
    ld: usize,
) {
    let k = g.k;
    for (ki, d) in dw.iter().enumerate() {
        for o in 0..cout {
            for kj in 0..k {
                for c in 0..g.c {
                    out[o * ld + (c * k + ki) * k + kj] += d[o * k * g.c + kj * g.c + c];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::{col2im, im2col};
    use super::*;

    /// A deterministic pseudo-random vector.
    fn values(n: usize, seed: f32) -> Vec<f32> {
        (0..n).map(|i| (i as f32 * seed).sin()).collect()
    }

    /// Reference by im2col: `y = W · cols`, `dx = col2im(Wᵀ · dy)`, `dW = dy · colsᵀ`.
    fn reference(g: &Geometry, cout: usize, w: &[f32], x: &[f32], dy: &[f32]) -> [Vec<f32>; 3] {
        let (ho, wo) = g.out();
        let l = ho * wo;
        let kk = g.c * g.k * g.k;
        let mut cols = vec![0f32; kk * l];
        im2col(g, x, 0..ho, &mut cols);
        let mut y = vec![0f32; cout * l];
        let mut dw = vec![0f32; cout * kk];
        let mut dcols = vec![0f32; kk * l];
        for o in 0..cout {
            for r in 0..kk {
                for j in 0..l {
                    y[o * l + j] += w[o * kk + r] * cols[r * l + j];
                    dw[o * kk + r] += dy[o * l + j] * cols[r * l + j];
                    dcols[r * l + j] += w[o * kk + r] * dy[o * l + j];
                }
            }
        }
        let mut dx = vec![0f32; g.c * g.h * g.w];
        col2im(g, &dcols, 0..ho, &mut dx);
        [y, dx, dw]
    }

    fn assert_close(name: &str, a: &[f32], b: &[f32], case: &str) {
        assert_eq!(a.len(), b.len(), "{name} {case}");
        let scale = b.iter().fold(1f32, |m, v| m.max(v.abs()));
        for (i, (a, b)) in a.iter().zip(b).enumerate() {
            assert!(
                (a - b).abs() <= 1e-5 * scale,
                "{name}[{i}] {a} vs {b} ({case})"
            );
        }
    }

    #[test]
    fn equals_im2col_forward_data_and_weight_gradients() {
        for (c, cout, k, stride, h, w) in [
            (3, 5, 3, 1, 8, 8),
            (2, 4, 3, 1, 5, 7),
            (8, 8, 3, 1, 16, 16),
            (2, 3, 5, 1, 6, 9),
            (1, 2, 3, 1, 1, 4),
            (16, 4, 3, 1, 5, 6),
            (24, 5, 3, 1, 6, 7),
            (8, 1, 1, 1, 4, 4),
        ] {
            let g = Geometry {
                c,
                h,
                w,
                k,
                stride,
                pad: k / 2,
            };
            assert!(applies(&g));
            let case = format!("{c} → {cout}, k {k}, stride {stride}, {h}×{w}");
            let (ho, wo) = g.out();
            let kk = c * k * k;
            let wt = values(cout * kk, 0.37);
            let x = values(c * h * w, 0.713);
            let dy = values(cout * ho * wo, 0.291);
            let [y_ref, dx_ref, dw_ref] = reference(&g, cout, &wt, &x, &dy);

            let mut y = vec![0f32; cout * ho * wo];
            let kernel = kernel_rows(&wt, cout, c, k, false);
            forward_sample(&g, &kernel, None, false, &x, &mut y);
            assert_close("y", &y, &y_ref, &case);
            let mut rows = vec![vec![0f32; cout * k * c]; k];
            add_weight_gradient(&g, &x, &dy, &mut rows);
            let mut dw = vec![0f32; cout * kk];
            scatter_weight_gradient(&g, &rows, cout, &mut dw, kk);
            assert_close("dw", &dw, &dw_ref, &case);
            let mut dx = vec![0f32; c * h * w];
            let gt = Geometry { c: cout, ..g };
            let flipped = kernel_rows(&wt, cout, c, k, true);
            forward_sample(&gt, &flipped, None, false, &dy, &mut dx);
            assert_close("dx", &dx, &dx_ref, &case);
        }
        // Strides above 1 and even kernels are left to im2col.
        let g = |k, stride| Geometry {
            c: 1,
            h: 6,
            w: 6,
            k,
            stride,
            pad: 1,
        };
        assert!(!applies(&g(3, 2)) && !applies(&g(2, 1)));
    }

    #[test]
    fn bias_and_relu_are_applied_after_the_sum() {
        let g = Geometry {
            c: 2,
            h: 4,
            w: 3,
            k: 3,
            stride: 1,
            pad: 1,
        };
        let wt = values(3 * 18, 0.5);
        let x = values(24, 0.9);
        let kernel = kernel_rows(&wt, 3, 2, 3, false);
        let mut plain = vec![0f32; 36];
        forward_sample(&g, &kernel, None, false, &x, &mut plain);
        let mut out = vec![0f32; 36];
        forward_sample(&g, &kernel, Some(&[0.25, -0.5, 1.0]), true, &x, &mut out);
        for (i, (p, o)) in plain.iter().zip(&out).enumerate() {
            let b = [0.25, -0.5, 1.0][i / 12];
            assert_eq!(*o, (p + b).max(0.0));
        }
        assert!(out.contains(&0.0) && out.iter().any(|v| *v > 0.0));
    }
}
