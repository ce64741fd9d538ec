//! The network and its predictions: input encoding, forward pass, `[tx, ty, cos θ, sin θ]`
//! and σ per pair.

use super::*;
use crate::checkpoint;
use crate::LearnError;
use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{Linear, VarBuilder, VarMap};
use touchtrack_data::ContactClass;

/// A network's prediction for one pair.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prediction {
    /// `[tx, ty, cos θ, sin θ]` of `T_ij` (m, m, –, –).
    pub mean: [f64; 4],
    /// σ of `[tx, ty, θ]` (m, m, rad), with the validation temperature, when the network has an
    /// uncertainty head.
    pub sigma: Option<[f64; 3]>,
}

/// The network.
pub struct TransformNet {
    /// Its configuration.
    pub config: TransformConfig,
    pub(super) varmap: VarMap,
    pub(super) layers: Vec<Linear>,
}

impl TransformNet {
    /// A network with seeded initial weights.
    pub fn new(config: TransformConfig) -> Result<Self, LearnError> {
        if config.feature_dim == 0
            || config.feature_std.len() != config.feature_dim
            || config
                .feature_std
                .iter()
                .any(|s| !(s.is_finite() && *s > 0.0))
        {
            return Err(LearnError::Invalid(
                "transform network: bad feature normalisation".into(),
            ));
        }
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let mut dims = vec![config.input_dim()];
        if let TransformModel::Nonlinear { hidden } = &config.model {
            dims.extend(hidden);
        }
        dims.push(config.output_dim());
        let layers = dims
            .windows(2)
            .enumerate()
            .map(|(i, w)| candle_nn::linear(w[0], w[1], vb.pp(format!("fc{i}"))))
            .collect::<candle_core::Result<Vec<_>>>()?;
        checkpoint::seeded_init(&varmap, config.seed)?;
        Ok(Self {
            config,
            varmap,
            layers,
        })
    }

    /// The input vector: `concat(z_i, z_j, 1) ⊗ onehot(class)`.
    pub fn input(&self, fi: &[f64], fj: &[f64], class: ContactClass) -> Vec<f32> {
        let c = &self.config;
        let z: Vec<f64> = fi
            .iter()
            .chain(fj)
            .enumerate()
            .map(|(k, v)| {
                (v - c.feature_mean[k % c.feature_dim]) / c.feature_std[k % c.feature_dim]
            })
            .chain(std::iter::once(1.0))
            .collect();
        let width = c.one_hot_width();
        let ci = if c.class_conditioned {
            class.index()
        } else {
            0
        };
        let mut x = vec![0f32; c.input_dim()];
        for (k, v) in z.iter().enumerate() {
            x[k * width + ci] = *v as f32;
        }
        x
    }

    pub(super) fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let mut h = x.clone();
        for (i, l) in self.layers.iter().enumerate() {
            h = l.forward(&h)?;
            if i + 1 < self.layers.len() {
                h = h.relu()?;
            }
        }
        Ok(h)
    }

    pub(super) fn tensors(&self, ex: &[&PairExample]) -> candle_core::Result<(Tensor, Tensor)> {
        let x: Vec<f32> = ex
            .iter()
            .flat_map(|e| self.input(&e.fi, &e.fj, e.class))
            .collect();
        let y: Vec<f32> = ex.iter().flat_map(|e| e.target).collect();
        Ok((
            Tensor::from_vec(x, (ex.len(), self.config.input_dim()), &Device::Cpu)?,
            Tensor::from_vec(y, (ex.len(), 4), &Device::Cpu)?,
        ))
    }

    /// Predictions `[tx, ty, cos θ, sin θ]`.
    pub fn predict(
        &self,
        fi: &[f64],
        fj: &[f64],
        class: ContactClass,
    ) -> Result<[f64; 4], LearnError> {
        Ok(self.predict_with_sigma(fi, fj, class)?.mean)
    }

    /// The prediction with its σ, when the network has an uncertainty head.
    pub fn predict_with_sigma(
        &self,
        fi: &[f64],
        fj: &[f64],
        class: ContactClass,
    ) -> Result<Prediction, LearnError> {
        let x = Tensor::from_vec(
            self.input(fi, fj, class),
            (1, self.config.input_dim()),
            &Device::Cpu,
        )?;
        let y: Vec<Vec<f32>> = self.forward(&x)?.to_vec2()?;
        Ok(self.prediction_of(&y[0], class))
    }

    /// Predictions for a batch of pairs (in chunks).
    pub fn predict_batch(&self, ex: &[&PairExample]) -> Result<Vec<Prediction>, LearnError> {
        let mut out = Vec::with_capacity(ex.len());
        for chunk in ex.chunks(1024) {
            let (x, _) = self.tensors(chunk)?;
            let y: Vec<Vec<f32>> = self.forward(&x)?.to_vec2()?;
            out.extend(
                y.iter()
                    .zip(chunk)
                    .map(|(row, e)| self.prediction_of(row, e.class)),
            );
        }
        Ok(out)
    }

    /// Every pair of `pairs` in both orders (see [`both_orders`]) with its prediction.
    pub(super) fn predict_both_orders(
        &self,
        pairs: &[PairExample],
    ) -> Result<(Vec<PairExample>, Vec<Prediction>), LearnError> {
        let all = both_orders(pairs);
        let refs: Vec<&PairExample> = all.iter().collect();
        let p = self.predict_batch(&refs)?;
        Ok((all, p))
    }

    /// A prediction from one row of raw network outputs.
    pub(super) fn prediction_of(&self, row: &[f32], class: ContactClass) -> Prediction {
        let r = |k: usize| row[k] as f64;
        match &self.config.uncertainty {
            None => Prediction {
                mean: [r(0), r(1), r(2), r(3)],
                sigma: None,
            },
            Some(u) => {
                let by_class = self
                    .config
                    .class_conditioned
                    .then(|| u.temperature_by_class.get(class.index()).copied().flatten())
                    .flatten();
                let t = by_class.or(u.temperature).unwrap_or([1.0; 3]);
                let (lo, hi) = LOG_VARIANCE_RANGE;
                let sigma = std::array::from_fn(|k| {
                    u.scale[k] * (0.5 * r(4 + k).clamp(lo as f64, hi as f64)).exp() * t[k]
                });
                Prediction {
                    mean: [r(0) * u.scale[0], r(1) * u.scale[1], r(2), r(3)],
                    sigma: Some(sigma),
                }
            }
        }
    }

    /// The predicted relative rotation: θ = atan2(ŝ, ĉ), or asin(ŝ) for a model whose config
    /// says [`TransformConfig::angle_from_sin`].
    pub fn predict_angle(
        &self,
        fi: &[f64],
        fj: &[f64],
        class: ContactClass,
    ) -> Result<f64, LearnError> {
        let p = self.predict(fi, fj, class)?;
        Ok(self.angle_of(&p))
    }

    /// The rotation this model reads from a prediction `[tx, ty, ĉ, ŝ]`.
    pub fn angle_of(&self, p: &[f64; 4]) -> f64 {
        if self.config.angle_from_sin {
            p[3].clamp(-1.0, 1.0).asin()
        } else {
            p[3].atan2(p[2])
        }
    }
}
