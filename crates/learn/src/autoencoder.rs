//! The keypoint auto-encoder (docs/design.md §5): a ResNet-style encoder, K keypoints by spatial
//! soft-argmax, a Gaussian-blob bottleneck and a convolutional decoder, trained with an L2
//! reconstruction loss plus a keypoint-separation loss, with Adam.

use crate::checkpoint;
use crate::conv::{add_relu, fast_conv2d, upsample_2x, FastConv2d as Conv2d};
use crate::data::TactileDataset;
use crate::LearnError;
use candle_core::{DType, Device, Module, Tensor, D};
use candle_nn::{Optimizer, VarBuilder, VarMap};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::Path;

/// Architecture and training settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AutoencoderConfig {
    /// Input side (images are square, resized if needed).
    pub input: usize,
    /// Number of keypoints K.
    pub keypoints: usize,
    /// Residual blocks per stage (one stage per entry; stages after the first halve the size).
    pub blocks: Vec<usize>,
    /// Channels.
    pub width: usize,
    /// σ of the Gaussian blobs in normalised coordinates ([−1, 1] across the map).
    pub blob_sigma: f64,
    /// Weight of the keypoint-separation loss.
    pub separation_weight: f64,
    /// Weight of the concentration (sparsity) loss: the spatial variance of each keypoint's
    /// soft-argmax distribution. Without it the maps can stay diffuse and the soft-argmax
    /// collapses towards the image centre, following the patch only weakly.
    #[serde(default)]
    pub concentration_weight: f64,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Epochs.
    pub epochs: usize,
    /// Batch size.
    pub batch: usize,
    /// Seed of the initialisation and the batch order.
    pub seed: u64,
    /// What it was trained on (the overlap check of `eval` and `track`).
    #[serde(default)]
    pub provenance: Option<touchtrack_data::Provenance>,
}

impl AutoencoderConfig {
    /// The paper's preset: K = 1, 64×64, blocks [2, 2, 2], width 24, Adam 1e-3.
    pub fn paper() -> Self {
        Self {
            input: 64,
            keypoints: 1,
            blocks: vec![2, 2, 2],
            width: 24,
            blob_sigma: 0.15,
            separation_weight: 0.0,
            concentration_weight: 0.0,
            learning_rate: 1e-3,
            epochs: 20,
            batch: 32,
            seed: 0,
            provenance: None,
        }
    }

    /// A faster preset for 2 CPU cores: 64×64, blocks [1, 1, 1], width 8.
    pub fn fast() -> Self {
        Self {
            blocks: vec![1, 1, 1],
            width: 8,
            epochs: 12,
            ..Self::paper()
        }
    }

    /// Feature-map side at the bottleneck.
    pub fn map_size(&self) -> usize {
        self.input >> (self.blocks.len().saturating_sub(1))
    }
}

fn conv(
    cin: usize,
    cout: usize,
    k: usize,
    stride: usize,
    vb: VarBuilder,
) -> candle_core::Result<Conv2d> {
    fast_conv2d(cin, cout, k, stride, vb)
}

struct ResBlock {
    c1: Conv2d,
    c2: Conv2d,
    skip: Option<Conv2d>,
}

impl ResBlock {
    fn new(cin: usize, cout: usize, stride: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        let skip = if stride != 1 || cin != cout {
            Some(conv(cin, cout, 1, stride, vb.pp("skip"))?)
        } else {
            None
        };
        Ok(Self {
            c1: conv(cin, cout, 3, stride, vb.pp("c1"))?.with_relu(),
            c2: conv(cout, cout, 3, 1, vb.pp("c2"))?,
            skip,
        })
    }
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let y = self.c2.forward(&self.c1.forward(x)?)?;
        let s = match &self.skip {
            Some(c) => c.forward(x)?,
            None => x.clone(),
        };
        add_relu(&y, &s)
    }
}

/// The network.
pub struct KeypointAutoencoder {
    /// Its configuration.
    pub config: AutoencoderConfig,
    varmap: VarMap,
    stem: Conv2d,
    encoder: Vec<ResBlock>,
    head: Conv2d,
    dec_stem: Conv2d,
    decoder: Vec<Vec<ResBlock>>,
    out: Conv2d,
    grid_x: Tensor,
    grid_y: Tensor,
}

impl KeypointAutoencoder {
    /// A network with seeded initial weights.
    pub fn new(config: AutoencoderConfig) -> Result<Self, LearnError> {
        if config.keypoints == 0
            || config.width == 0
            || config.blocks.is_empty()
            || config.input < 8
            || !config.input.is_multiple_of(1 << (config.blocks.len() - 1))
        {
            return Err(LearnError::Invalid(format!(
                "invalid auto-encoder config {config:?}"
            )));
        }
        let dev = Device::Cpu;
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
        let w = config.width;
        let stem = conv(3, w, 3, 1, vb.pp("enc.stem"))?.with_relu();
        let mut encoder = Vec::new();
        for (s, &n) in config.blocks.iter().enumerate() {
            for b in 0..n {
                let stride = if s > 0 && b == 0 { 2 } else { 1 };
                encoder.push(ResBlock::new(
                    w,
                    w,
                    stride,
                    vb.pp(format!("enc.s{s}.b{b}")),
                )?);
            }
        }
        let head = conv(w, config.keypoints, 1, 1, vb.pp("enc.head"))?;
        let dec_stem = conv(config.keypoints, w, 3, 1, vb.pp("dec.stem"))?.with_relu();
        let mut decoder = Vec::new();
        for (s, &n) in config.blocks.iter().enumerate() {
            let mut stage = Vec::new();
            for b in 0..n {
                stage.push(ResBlock::new(w, w, 1, vb.pp(format!("dec.s{s}.b{b}")))?);
            }
            decoder.push(stage);
        }
        let out = conv(w, 3, 3, 1, vb.pp("dec.out"))?;
        let m = config.map_size();
        let coords: Vec<f32> = (0..m)
            .map(|i| ((i as f32 + 0.5) / m as f32) * 2.0 - 1.0)
            .collect();
        let gx: Vec<f32> = (0..m * m).map(|p| coords[p % m]).collect();
        let gy: Vec<f32> = (0..m * m).map(|p| coords[p / m]).collect();
        let grid_x = Tensor::from_vec(gx, m * m, &dev)?;
        let grid_y = Tensor::from_vec(gy, m * m, &dev)?;
        checkpoint::seeded_init(&varmap, config.seed)?;
        Ok(Self {
            config,
            varmap,
            stem,
            encoder,
            head,
            dec_stem,
            decoder,
            out,
            grid_x,
            grid_y,
        })
    }

    /// Keypoints `(B, K, 2)` in `[−1, 1]` (x along columns, y along rows).
    pub fn encode(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        Ok(self.encode_with_spread(x, false)?.0)
    }

    /// Keypoints and, when asked for, the mean spatial variance of their soft-argmax
    /// distributions.
    fn encode_with_spread(
        &self,
        x: &Tensor,
        spread: bool,
    ) -> candle_core::Result<(Tensor, Option<Tensor>)> {
        let mut h = self.stem.forward(x)?;
        for b in &self.encoder {
            h = b.forward(&h)?;
        }
        let maps = self.head.forward(&h)?; // (B, K, m, m)
        let (bsz, k, m, _) = maps.dims4()?;
        // `softmax_last_dim` is not differentiable in candle (applied without backward): the
        // encoder would never learn. The composed softmax is.
        let p = candle_nn::ops::softmax(&maps.reshape((bsz, k, m * m))?, D::Minus1)?;
        let kx = p.broadcast_mul(&self.grid_x)?.sum(D::Minus1)?;
        let ky = p.broadcast_mul(&self.grid_y)?.sum(D::Minus1)?;
        let spread = if spread {
            // Var = E[g²] − E[g]², per axis.
            let ex2 = p.broadcast_mul(&self.grid_x.sqr()?)?.sum(D::Minus1)?;
            let ey2 = p.broadcast_mul(&self.grid_y.sqr()?)?.sum(D::Minus1)?;
            Some(((ex2 - kx.sqr()?)? + (ey2 - ky.sqr()?)?)?.mean_all()?)
        } else {
            None
        };
        Ok((Tensor::stack(&[kx, ky], 2)?, spread))
    }

    /// Reconstruction from keypoints.
    pub fn decode(&self, kp: &Tensor) -> candle_core::Result<Tensor> {
        let (bsz, k, _) = kp.dims3()?;
        let m = self.config.map_size();
        let kx = kp.narrow(2, 0, 1)?; // (B, K, 1)
        let ky = kp.narrow(2, 1, 1)?;
        let dx = self.grid_x.reshape((1, 1, m * m))?.broadcast_sub(&kx)?;
        let dy = self.grid_y.reshape((1, 1, m * m))?.broadcast_sub(&ky)?;
        let s2 = 2.0 * self.config.blob_sigma * self.config.blob_sigma;
        let blobs = ((dx.sqr()? + dy.sqr()?)? / -s2)?
            .exp()?
            .reshape((bsz, k, m, m))?;
        let mut h = self.dec_stem.forward(&blobs)?;
        let stages = self.decoder.len();
        for (s, stage) in self.decoder.iter().enumerate() {
            for b in stage {
                h = b.forward(&h)?;
            }
            if s + 1 < stages {
                h = upsample_2x(&h)?;
            }
        }
        self.out.forward(&h)
    }

    /// The training loss of a batch: L2 reconstruction + separation.
    pub fn loss(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let (kp, spread) = self.encode_with_spread(x, self.config.concentration_weight > 0.0)?;
        let rec = self.decode(&kp)?;
        let mut loss = (rec - x)?.sqr()?.mean_all()?;
        if let Some(spread) = spread {
            loss = (loss + spread.affine(self.config.concentration_weight, 0.0)?)?;
        }
        let k = self.config.keypoints;
        if k > 1 && self.config.separation_weight > 0.0 {
            let a = kp.unsqueeze(2)?; // (B, K, 1, 2)
            let b = kp.unsqueeze(1)?; // (B, 1, K, 2)
            let d2 = a.broadcast_sub(&b)?.sqr()?.sum(D::Minus1)?; // (B, K, K)
            let s2 = 2.0 * self.config.blob_sigma * self.config.blob_sigma;
            let sep = ((d2 / -s2)?.exp()?.sum_all()? - (kp.dim(0)? * k) as f64)?
                .affine(1.0 / (kp.dim(0)? * k * (k - 1)) as f64, 0.0)?;
            loss = (loss + sep.affine(self.config.separation_weight, 0.0)?)?;
        }
        Ok(loss)
    }

    /// Batch of dataset samples as an input tensor `(B, 3, S, S)`.
    pub fn batch(&self, data: &TactileDataset, idx: &[usize]) -> Result<Tensor, LearnError> {
        let images: Vec<Vec<f32>> = idx.iter().map(|&i| data.normalized_image(i)).collect();
        self.tensor_of(&images, data.size)
    }

    /// Normalised CHW images of size `(w, h)` as an input tensor `(B, 3, S, S)`
    /// (nearest-neighbour resized to the network's input).
    fn tensor_of(&self, images: &[Vec<f32>], (w, h): (u32, u32)) -> Result<Tensor, LearnError> {
        let (w, h) = (w as usize, h as usize);
        let s = self.config.input;
        let mut v = Vec::with_capacity(images.len() * 3 * s * s);
        for img in images {
            if img.len() != 3 * w * h {
                return Err(LearnError::Invalid(format!(
                    "auto-encoder input has {} values, expected 3×{w}×{h}",
                    img.len()
                )));
            }
            if (w, h) == (s, s) {
                v.extend_from_slice(img);
            } else {
                for c in 0..3 {
                    for r in 0..s {
                        for q in 0..s {
                            v.push(img[c * w * h + (r * h / s) * w + q * w / s]);
                        }
                    }
                }
            }
        }
        Ok(Tensor::from_vec(v, (images.len(), 3, s, s), &Device::Cpu)?)
    }

    /// Keypoints of samples, `K·2` values each (x, y normalised to `[0, 1]` image coordinates).
    pub fn keypoints(
        &self,
        data: &TactileDataset,
        idx: &[usize],
    ) -> Result<Vec<Vec<f64>>, LearnError> {
        let mut out = Vec::with_capacity(idx.len());
        for chunk in idx.chunks(64) {
            out.extend(self.keypoints_of_tensor(&self.batch(data, chunk)?)?);
        }
        Ok(out)
    }

    /// Keypoints of normalised images (see [`crate::data::normalize_image`]) of size `size`.
    pub fn keypoints_of(
        &self,
        images: &[Vec<f32>],
        size: (u32, u32),
    ) -> Result<Vec<Vec<f64>>, LearnError> {
        let mut out = Vec::with_capacity(images.len());
        for chunk in images.chunks(64) {
            out.extend(self.keypoints_of_tensor(&self.tensor_of(chunk, size)?)?);
        }
        Ok(out)
    }

    fn keypoints_of_tensor(&self, x: &Tensor) -> Result<Vec<Vec<f64>>, LearnError> {
        let v: Vec<Vec<Vec<f32>>> = self.encode(x)?.to_vec3()?;
        Ok(v.into_iter()
            .map(|sample| {
                sample
                    .iter()
                    .flat_map(|p| [(p[0] as f64 + 1.0) / 2.0, (p[1] as f64 + 1.0) / 2.0])
                    .collect()
            })
            .collect())
    }

    /// Trains on `train` samples; calls `progress(epoch, step, steps, running_loss)`.
    pub fn train(
        &mut self,
        data: &TactileDataset,
        train: &[usize],
        mut progress: impl FnMut(usize, usize, usize, f64),
    ) -> Result<Vec<f64>, LearnError> {
        if train.is_empty() {
            return Err(LearnError::Invalid("no training images".into()));
        }
        crate::allocator::keep_freed_buffers();
        let mut opt = checkpoint::adam(&self.varmap, self.config.learning_rate)?;
        let mut rng = ChaCha8Rng::seed_from_u64(self.config.seed ^ 0xB47C);
        let mut order = train.to_vec();
        let mut epoch_losses = Vec::new();
        let steps = order.len().div_ceil(self.config.batch);
        for epoch in 0..self.config.epochs {
            order.shuffle(&mut rng);
            let mut running = 0.0;
            for (s, chunk) in order.chunks(self.config.batch).enumerate() {
                let x = self.batch(data, chunk)?;
                let loss = self.loss(&x)?;
                opt.backward_step(&loss)?;
                let l = loss.to_scalar::<f32>()? as f64;
                if !l.is_finite() {
                    return Err(LearnError::Invalid(format!(
                        "training diverged (loss {l}) at epoch {epoch}"
                    )));
                }
                running = if s == 0 { l } else { 0.9 * running + 0.1 * l };
                progress(epoch, s + 1, steps, running);
            }
            epoch_losses.push(running);
        }
        Ok(epoch_losses)
    }

    /// Mean loss over samples (no training).
    pub fn evaluate(&self, data: &TactileDataset, idx: &[usize]) -> Result<f64, LearnError> {
        let mut total = 0.0;
        for chunk in idx.chunks(64) {
            total += self.loss(&self.batch(data, chunk)?)?.to_scalar::<f32>()? as f64
                * chunk.len() as f64;
        }
        Ok(total / idx.len().max(1) as f64)
    }

    /// Saves to a model folder, whole or not at all.
    pub fn save(
        &self,
        dir: &Path,
        extra: serde_json::Value,
        overwrite: touchtrack_io::Overwrite,
    ) -> Result<(), LearnError> {
        let config = serde_json::json!({
            "kind": "keypoint-autoencoder",
            "format_version": 1,
            "feature_type": "keypoint",
            "feature_dim": 2 * self.config.keypoints,
            "architecture": self.config,
            "normalisation": "image minus the sequence's mean contact-free image, divided by 32",
            "extra": extra,
        });
        checkpoint::save_folder(dir, overwrite, |d| {
            checkpoint::save_into(d, &config, &self.varmap)
        })
    }

    /// Every weight tensor with its name, sorted by name.
    pub fn named_tensors(&self) -> Vec<(String, Tensor)> {
        let data = self.varmap.data().lock().unwrap_or_else(|p| p.into_inner());
        let mut out: Vec<(String, Tensor)> = data
            .iter()
            .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
            .collect();
        out.sort_by(|a, b| a.0.cmp(&b.0));
        out
    }

    /// Replaces every weight by the tensor of the same name; all must be there, with the same
    /// shapes.
    pub fn set_tensors(&mut self, tensors: &HashMap<String, Tensor>) -> Result<(), String> {
        let data = self.varmap.data().lock().unwrap_or_else(|p| p.into_inner());
        for (name, var) in data.iter() {
            let t = tensors
                .get(name)
                .ok_or_else(|| format!("{name} is missing"))?;
            if t.dims() != var.dims() {
                return Err(format!(
                    "{name} is {:?}, expected {:?}",
                    t.dims(),
                    var.dims()
                ));
            }
            let t = t.to_dtype(DType::F32).map_err(|e| e.to_string())?;
            var.set(&t).map_err(|e| e.to_string())?;
        }
        if tensors.len() != data.len() {
            return Err(format!(
                "{} tensors given, the model has {}",
                tensors.len(),
                data.len()
            ));
        }
        Ok(())
    }

    /// Loads from a model folder.
    pub fn load(dir: &Path) -> Result<Self, LearnError> {
        let cfg = checkpoint::read_config(dir)?;
        let path = dir.join(checkpoint::CONFIG);
        if cfg.get("kind").and_then(|k| k.as_str()) != Some("keypoint-autoencoder") {
            return Err(LearnError::Model {
                path,
                problem: format!(
                    "not a keypoint auto-encoder (kind {})",
                    cfg.get("kind")
                        .map_or("missing".to_string(), |k| k.to_string())
                ),
            });
        }
        let config: AutoencoderConfig = serde_json::from_value(cfg["architecture"].clone())
            .map_err(|e| LearnError::Model {
                path: path.clone(),
                problem: format!("bad architecture: {e}"),
            })?;
        let bad = |problem: String| LearnError::Model {
            path: path.clone(),
            problem,
        };
        if !(1..=64).contains(&config.keypoints)
            || !(1..=1024).contains(&config.width)
            || config.blocks.is_empty()
            || config.blocks.len() > 8
            || config.blocks.iter().any(|&b| b == 0 || b > 16)
            || !(8..=1024).contains(&config.input)
            || !config.input.is_multiple_of(1 << (config.blocks.len() - 1))
            || !(config.blob_sigma.is_finite() && config.blob_sigma > 0.0)
        {
            return Err(bad(format!(
                "architecture is out of range: {}",
                serde_json::to_string(&config).unwrap_or_default()
            )));
        }
        let dim = cfg.get("feature_dim").and_then(|d| d.as_u64());
        if dim != Some(2 * config.keypoints as u64) {
            return Err(bad(format!(
                "feature_dim {} does not match {} keypoints",
                dim.map_or("missing".to_string(), |d| d.to_string()),
                config.keypoints
            )));
        }
        let net = Self::new(config)?;
        checkpoint::load_weights(dir, &net.varmap)?;
        Ok(net)
    }
}

/// Pearson correlation.
pub fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len()) as f64;
    if n < 2.0 {
        return 0.0;
    }
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma).powi(2);
        sbb += (y - mb).powi(2);
    }
    sab / (saa * sbb).sqrt().max(1e-300)
}
