//! Training: the symmetric loss over both orders of every pair, MSE or β-NLL, Adam.

use super::*;
use crate::checkpoint;
use crate::LearnError;
use candle_core::{Device, Tensor};
use candle_nn::Optimizer;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

impl TransformNet {
    /// Trains with the symmetric loss on `train` (each pair is used in both orders): the
    /// weighted MSE of `[tx, ty, cos θ, sin θ]`, or with an uncertainty head the β-NLL of
    /// `[tx, ty, θ]` plus the weighted MSE of `[cos θ, sin θ]` (which keeps their norm near 1).
    pub fn train(
        &mut self,
        train: &[PairExample],
        mut progress: impl FnMut(usize, f64),
    ) -> Result<Vec<f64>, LearnError> {
        if train.is_empty() {
            return Err(LearnError::Invalid("no training pairs".into()));
        }
        let w = Tensor::from_vec(
            self.config.loss_weights.map(|v| v as f32).to_vec(),
            (1, 4),
            &Device::Cpu,
        )?;
        let mut opt = checkpoint::adam(&self.varmap, self.config.learning_rate)?;
        crate::allocator::keep_freed_buffers();
        let mut rng = ChaCha8Rng::seed_from_u64(self.config.seed ^ 0x7EA1);
        let reversed: Vec<PairExample> = train.iter().map(|e| e.reversed()).collect();
        self.config.mean_target = Some(mean_target(train));
        if let Some(u) = &mut self.config.uncertainty {
            u.scale = target_scale(train);
        }
        let mut idx: Vec<usize> = (0..train.len()).collect();
        let mut losses = Vec::new();
        for epoch in 0..self.config.epochs {
            idx.shuffle(&mut rng);
            let take = self.config.pairs_per_epoch.min(idx.len());
            let mut running = 0.0;
            for (s, chunk) in idx[..take].chunks(self.config.batch).enumerate() {
                let ex: Vec<&PairExample> = chunk
                    .iter()
                    .flat_map(|&i| [&train[i], &reversed[i]])
                    .collect();
                let (x, y) = self.tensors(&ex)?;
                let out = self.forward(&x)?;
                let loss = match &self.config.uncertainty {
                    None => (out - y)?.sqr()?.broadcast_mul(&w)?.mean_all()?,
                    Some(u) => beta_nll_loss(&out, &y, u, &w)?,
                };
                opt.backward_step(&loss)?;
                let l = loss.to_scalar::<f32>()? as f64;
                running = if s == 0 { l } else { 0.9 * running + 0.1 * l };
            }
            progress(epoch, running);
            losses.push(running);
        }
        Ok(losses)
    }
}

/// Every pair of `pairs` followed by every pair reversed.
pub(super) fn both_orders(pairs: &[PairExample]) -> Vec<PairExample> {
    pairs
        .iter()
        .cloned()
        .chain(pairs.iter().map(PairExample::reversed))
        .collect()
}

/// The std of `[tx, ty, θ]` over both orders of `train` (floored): the uncertainty head's units.
pub(super) fn target_scale(train: &[PairExample]) -> [f64; 3] {
    let all: Vec<[f64; 3]> = train
        .iter()
        .flat_map(|e| [e.target, e.reversed().target])
        .map(|t| [t[0] as f64, t[1] as f64, (t[3] as f64).atan2(t[2] as f64)])
        .collect();
    let n = all.len().max(1) as f64;
    std::array::from_fn(|k| {
        let mean = all.iter().map(|t| t[k]).sum::<f64>() / n;
        let var = all.iter().map(|t| (t[k] - mean).powi(2)).sum::<f64>() / n;
        var.sqrt().max(1e-6)
    })
}

/// The β-NLL of one batch: raw outputs `out` (B × 7: translation in the head's units, ĉ, ŝ,
/// log-variances), targets `y` (B × 4), loss weights `w` (1 × 4; those of ĉ, ŝ weigh their MSE).
/// The angle residual is 2 sin((θ̂ − θ)/2), from sin and cos of θ̂ − θ.
pub(super) fn beta_nll_loss(
    out: &Tensor,
    y: &Tensor,
    u: &Uncertainty,
    w: &Tensor,
) -> candle_core::Result<Tensor> {
    let inv_scale = Tensor::from_vec(
        vec![(1.0 / u.scale[0]) as f32, (1.0 / u.scale[1]) as f32],
        (1, 2),
        &Device::Cpu,
    )?;
    let r_t = (out.narrow(1, 0, 2)? - y.narrow(1, 0, 2)?.broadcast_mul(&inv_scale)?)?;
    let (ch, sh) = (out.narrow(1, 2, 1)?, out.narrow(1, 3, 1)?);
    let (c, s) = (y.narrow(1, 2, 1)?, y.narrow(1, 3, 1)?);
    let norm = (ch.sqr()? + sh.sqr()?)?.affine(1.0, 1e-6)?.sqrt()?;
    let sin_d = (((&sh * &c)? - (&ch * &s)?)? / &norm)?;
    let cos_d = (((&ch * &c)? + (&sh * &s)?)? / &norm)?;
    // 2 sin(Δ/2) = sin Δ / cos(Δ/2): signed, with one minimum (sin Δ alone has one at Δ = π too).
    let cos_half = cos_d.affine(0.5, 0.5)?.relu()?.affine(1.0, 1e-6)?.sqrt()?;
    let r_th = (sin_d / cos_half)?.affine(1.0 / u.scale[2], 0.0)?;
    let r = Tensor::cat(&[&r_t, &r_th], 1)?;
    let (lo, hi) = LOG_VARIANCE_RANGE;
    let lv = out.narrow(1, 4, 3)?.clamp(lo, hi)?;
    let nll = ((&lv + (r.sqr()? * lv.neg()?.exp()?)?)? * 0.5)?;
    let weight = (&lv * u.beta)?.exp()?.detach();
    let cs = (out.narrow(1, 2, 2)? - y.narrow(1, 2, 2)?)?
        .sqr()?
        .broadcast_mul(&w.narrow(1, 2, 2)?)?
        .mean_all()?;
    (nll * weight)?.mean_all()? + cs
}
