//! A faster 2-D convolution for training on CPU: im2col + candle's GEMM.
//!
//! candle 0.11's CPU convolution backward goes through a direct transposed convolution and a
//! large-kernel convolution, ~5× its forward (measured). Here a convolution is
//! `W·im2col(x)` (a batched GEMM) and the gradient of `im2col` is `col2im`, both written as
//! custom ops with each other as backward, so autograd runs on GEMMs only. Weight names match
//! `candle_nn::conv2d` (`weight`, `bias`).

use candle_core::{CpuStorage, CustomOp1, Layout, Module, Shape, Tensor};
use candle_nn::VarBuilder;
use rayon::prelude::*;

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
    fn out(&self) -> (usize, usize) {
        (
            (self.h + 2 * self.pad - self.k) / self.stride + 1,
            (self.w + 2 * self.pad - self.k) / self.stride + 1,
        )
    }
}

/// `(B, C, H, W) → (B, C·k·k, Ho·Wo)`.
struct Im2Col(Geometry);
/// The adjoint: `(B, C·k·k, Ho·Wo) → (B, C, H, W)`, summing overlaps.
struct Col2Im(Geometry);

fn slice<'a>(s: &'a CpuStorage, l: &Layout) -> candle_core::Result<&'a [f32]> {
    match s {
        CpuStorage::F32(v) => match l.contiguous_offsets() {
            Some((a, b)) => Ok(&v[a..b]),
            None => candle_core::bail!("im2col: input must be contiguous"),
        },
        _ => candle_core::bail!("im2col: only f32 is supported"),
    }
}

impl CustomOp1 for Im2Col {
    fn name(&self) -> &'static str {
        "im2col"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let g = self.0;
        let x = slice(s, l)?;
        let b = l.dims()[0];
        let (ho, wo) = g.out();
        let rows = g.c * g.k * g.k;
        let per = rows * ho * wo;
        let mut out = vec![0f32; b * per];
        out.par_chunks_mut(per).enumerate().for_each(|(n, o)| {
            let xi = &x[n * g.c * g.h * g.w..(n + 1) * g.c * g.h * g.w];
            for c in 0..g.c {
                for ki in 0..g.k {
                    for kj in 0..g.k {
                        let row = (c * g.k + ki) * g.k + kj;
                        let dst = &mut o[row * ho * wo..(row + 1) * ho * wo];
                        for oy in 0..ho {
                            let y = (oy * g.stride + ki) as isize - g.pad as isize;
                            if y < 0 || y >= g.h as isize {
                                continue;
                            }
                            let src = &xi[c * g.h * g.w + y as usize * g.w..];
                            for ox in 0..wo {
                                let xx = (ox * g.stride + kj) as isize - g.pad as isize;
                                if xx >= 0 && xx < g.w as isize {
                                    dst[oy * wo + ox] = src[xx as usize];
                                }
                            }
                        }
                    }
                }
            }
        });
        Ok((CpuStorage::F32(out), Shape::from((b, rows, ho * wo))))
    }
    fn bwd(
        &self,
        _arg: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        Ok(Some(grad.contiguous()?.apply_op1(Col2Im(self.0))?))
    }
}

impl CustomOp1 for Col2Im {
    fn name(&self) -> &'static str {
        "col2im"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let g = self.0;
        let cols = slice(s, l)?;
        let b = l.dims()[0];
        let (ho, wo) = g.out();
        let per_in = g.c * g.k * g.k * ho * wo;
        let per = g.c * g.h * g.w;
        let mut out = vec![0f32; b * per];
        out.par_chunks_mut(per).enumerate().for_each(|(n, o)| {
            let ci = &cols[n * per_in..(n + 1) * per_in];
            for c in 0..g.c {
                for ki in 0..g.k {
                    for kj in 0..g.k {
                        let row = (c * g.k + ki) * g.k + kj;
                        let src = &ci[row * ho * wo..(row + 1) * ho * wo];
                        for oy in 0..ho {
                            let y = (oy * g.stride + ki) as isize - g.pad as isize;
                            if y < 0 || y >= g.h as isize {
                                continue;
                            }
                            let dst = &mut o[c * g.h * g.w + y as usize * g.w..];
                            for ox in 0..wo {
                                let xx = (ox * g.stride + kj) as isize - g.pad as isize;
                                if xx >= 0 && xx < g.w as isize {
                                    dst[xx as usize] += src[oy * wo + ox];
                                }
                            }
                        }
                    }
                }
            }
        });
        Ok((CpuStorage::F32(out), Shape::from((b, g.c, g.h, g.w))))
    }
    fn bwd(
        &self,
        _arg: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        Ok(Some(grad.contiguous()?.apply_op1(Im2Col(self.0))?))
    }
}

/// A square-kernel convolution with "same"-style padding `k / 2`.
#[derive(Clone, Debug)]
pub struct FastConv2d {
    weight: Tensor,
    bias: Tensor,
    k: usize,
    stride: usize,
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
        let cols = x.contiguous()?.apply_op1(Im2Col(g))?; // (B, C·k·k, L)
        let cout = self.weight.dim(0)?;
        let wm = self.weight.reshape((cout, c * self.k * self.k))?;
        let y = wm.broadcast_matmul(&cols)?; // (B, cout, L)
        y.broadcast_add(&self.bias.reshape((1, cout, 1))?)?
            .reshape((b, cout, ho, wo))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device, Var};
    use candle_nn::{Conv2dConfig, VarMap};

    #[test]
    fn matches_candle_conv_forward_and_backward() {
        let dev = Device::Cpu;
        for (k, stride) in [(3, 1), (3, 2), (1, 2), (1, 1)] {
            let vm = VarMap::new();
            let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
            let fast = fast_conv2d(3, 5, k, stride, vb.pp("c")).unwrap();
            let reference = candle_nn::Conv2d::new(
                fast.weight.clone(),
                Some(fast.bias.clone()),
                Conv2dConfig {
                    padding: k / 2,
                    stride,
                    ..Default::default()
                },
            );
            let x =
                Var::from_tensor(&Tensor::randn(0f32, 1.0, (2, 3, 8, 8), &dev).unwrap()).unwrap();
            let a = fast.forward(x.as_tensor()).unwrap();
            let b = reference.forward(x.as_tensor()).unwrap();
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
            for t in [x.as_tensor(), &fast.weight] {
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
