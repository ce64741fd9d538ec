//! The keypoint auto-encoder's weights under the names of the repository's PyTorch reference
//! model (`bench/autoencoder_torch.py`), both ways, so a checkpoint moves between the two.
//!
//! The architectures are the same; only the names differ:
//!
//! | touchtrack | PyTorch |
//! |---|---|
//! | `enc.stem.*` | `stem.*` |
//! | `enc.s{s}.b{b}.{c1,c2,skip}.*` | `enc.{i}.{c1,c2,skip}.*` (`i` counts blocks over the stages) |
//! | `enc.head.*` | `head.*` |
//! | `dec.stem.*` | `dec_stem.*` |
//! | `dec.s{s}.b{b}.{c1,c2,skip}.*` | `dec.{s}.{b}.{c1,c2,skip}.*` |
//! | `dec.out.*` | `out.*` |
//!
//! Tensors keep their layout (`weight` is `(out, in, kh, kw)`, `bias` `(out)`) in f32.
//! [`export_torch`] also stores a fixed input (`check.input`) and this model's reconstruction
//! of it (`check.output`), so the other side can check it computes the same to 1e-5
//! (`bench/autoencoder_weights_check.sh` does).

use crate::autoencoder::KeypointAutoencoder;
use crate::LearnError;
use candle_core::{Device, Tensor};
use std::collections::HashMap;
use std::path::Path;

/// The block index `i` of stage `s`, block `b` in the PyTorch encoder's flat `Sequential`.
fn flat_index(blocks: &[usize], s: usize, b: usize) -> usize {
    blocks[..s].iter().sum::<usize>() + b
}

/// The PyTorch name of one of our tensors (`None`: not a tensor of this architecture).
pub fn torch_name(ours: &str, blocks: &[usize]) -> Option<String> {
    let fixed = [
        ("enc.stem.", "stem."),
        ("enc.head.", "head."),
        ("dec.stem.", "dec_stem."),
        ("dec.out.", "out."),
    ];
    for (a, b) in fixed {
        if let Some(rest) = ours.strip_prefix(a) {
            return Some(format!("{b}{rest}"));
        }
    }
    let (side, rest) = ours.split_once('.')?;
    let (stage, rest) = rest.strip_prefix('s')?.split_once('.')?;
    let (block, rest) = rest.strip_prefix('b')?.split_once('.')?;
    let (s, b): (usize, usize) = (stage.parse().ok()?, block.parse().ok()?);
    if s >= blocks.len() || b >= blocks[s] {
        return None;
    }
    match side {
        "enc" => Some(format!("enc.{}.{rest}", flat_index(blocks, s, b))),
        "dec" => Some(format!("dec.{s}.{b}.{rest}")),
        _ => None,
    }
}

/// Our name of a PyTorch tensor (`None`: not a tensor of this architecture).
pub fn touchtrack_name(torch: &str, blocks: &[usize]) -> Option<String> {
    (0..blocks.len())
        .flat_map(|s| (0..blocks[s]).map(move |b| (s, b)))
        .flat_map(|(s, b)| {
            ["c1", "c2", "skip"].into_iter().flat_map(move |c| {
                ["weight", "bias"].map(|t| {
                    [
                        format!("enc.s{s}.b{b}.{c}.{t}"),
                        format!("dec.s{s}.b{b}.{c}.{t}"),
                    ]
                })
            })
        })
        .flatten()
        .chain(
            ["enc.stem", "enc.head", "dec.stem", "dec.out"]
                .into_iter()
                .flat_map(|p| ["weight", "bias"].map(|t| format!("{p}.{t}"))),
        )
        .find(|ours| torch_name(ours, blocks).as_deref() == Some(torch))
}

/// A fixed input for the check: two images, values in about ±2.
fn check_input(size: usize) -> candle_core::Result<Tensor> {
    let n = 2 * 3 * size * size;
    let v: Vec<f32> = (0..n)
        .map(|i| ((i * 7919 % 1000) as f32 / 250.0 - 2.0) * 0.5)
        .collect();
    Tensor::from_vec(v, (2, 3, size, size), &Device::Cpu)
}

/// `net`'s weights under the PyTorch names, with the check pair, as safetensors bytes (the
/// caller writes them, atomically).
pub fn export_torch(net: &KeypointAutoencoder) -> Result<Vec<u8>, LearnError> {
    let blocks = &net.config.blocks;
    let mut out: HashMap<String, Tensor> = HashMap::new();
    for (name, var) in net.named_tensors() {
        let torch = torch_name(&name, blocks)
            .ok_or_else(|| LearnError::Invalid(format!("tensor {name} has no PyTorch name")))?;
        out.insert(torch, var);
    }
    let input = check_input(net.config.input)?;
    let output = net.decode(&net.encode(&input)?)?;
    out.insert("check.input".into(), input);
    out.insert("check.output".into(), output);
    safetensors::tensor::serialize(&out, None)
        .map_err(|e| LearnError::Invalid(format!("safetensors: {e}")))
}

/// Loads PyTorch-named weights (as [`export_torch`] writes them, or from
/// `safetensors.torch.save_file(model.state_dict(), …)`) into `net`, which must have the same
/// configuration.
pub fn import_torch(net: &mut KeypointAutoencoder, path: &Path) -> Result<(), LearnError> {
    let bad = |problem: String| LearnError::Model {
        path: path.to_path_buf(),
        problem,
    };
    let tensors =
        candle_core::safetensors::load(path, &Device::Cpu).map_err(|e| bad(e.to_string()))?;
    let blocks = net.config.blocks.clone();
    let mut ours = HashMap::new();
    for (name, t) in tensors {
        if name.starts_with("check.") || name == "gx" || name == "gy" {
            continue; // the check pair and the PyTorch model's coordinate buffers
        }
        let n = touchtrack_name(&name, &blocks)
            .ok_or_else(|| bad(format!("{name} is not a tensor of this architecture")))?;
        ours.insert(n, t);
    }
    net.set_tensors(&ours).map_err(bad)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autoencoder::AutoencoderConfig;

    #[test]
    fn names_map_both_ways() {
        let blocks = [2, 2, 2];
        assert_eq!(
            torch_name("enc.s1.b1.c2.weight", &blocks).as_deref(),
            Some("enc.3.c2.weight")
        );
        assert_eq!(
            torch_name("dec.s2.b0.skip.bias", &blocks).as_deref(),
            Some("dec.2.0.skip.bias")
        );
        assert_eq!(
            torch_name("enc.stem.bias", &blocks).as_deref(),
            Some("stem.bias")
        );
        assert_eq!(
            touchtrack_name("enc.3.c2.weight", &blocks).as_deref(),
            Some("enc.s1.b1.c2.weight")
        );
        assert_eq!(
            touchtrack_name("dec_stem.weight", &blocks).as_deref(),
            Some("dec.stem.weight")
        );
        assert_eq!(torch_name("enc.s3.b0.c1.weight", &blocks), None);
    }

    #[test]
    fn a_checkpoint_survives_the_round_trip() {
        let mut cfg = AutoencoderConfig::fast();
        cfg.input = 16;
        let a = KeypointAutoencoder::new(cfg.clone()).unwrap();
        let path = std::env::temp_dir().join(format!(
            "touchtrack-torch-{}.safetensors",
            std::process::id()
        ));
        std::fs::write(&path, export_torch(&a).unwrap()).unwrap();
        cfg.seed += 1; // different initial weights, replaced by the import
        let mut b = KeypointAutoencoder::new(cfg).unwrap();
        import_torch(&mut b, &path).unwrap();
        let x = check_input(16).unwrap();
        let (ya, yb) = (
            a.decode(&a.encode(&x).unwrap()).unwrap(),
            b.decode(&b.encode(&x).unwrap()).unwrap(),
        );
        let diff: f32 = (ya - yb)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar()
            .unwrap();
        assert_eq!(diff, 0.0);
        std::fs::remove_file(&path).ok();
    }
}
