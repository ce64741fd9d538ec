//! Learning: a tiny end-to-end training lowers the loss, save → load gives identical outputs,
//! and bad model folders are clear errors.

use std::path::PathBuf;
use touchtrack_data::{Manifest, Split};
use touchtrack_geometry::Shape;
use touchtrack_learn::autoencoder::{AutoencoderConfig, KeypointAutoencoder};
use touchtrack_learn::data::PairOptions;
use touchtrack_learn::data::TactileDataset;
use touchtrack_learn::pipeline::{examples, features, FeatureSource};
use touchtrack_learn::transform::{
    const_baseline_mse, feature_stats, FeatureType, TransformConfig, TransformModel, TransformNet,
};
use touchtrack_sim::record::write_sequence;
use touchtrack_sim::{simulate_sequence, SequenceConfig};

fn dataset(name: &str) -> (PathBuf, TactileDataset) {
    let d = std::env::temp_dir().join(format!("tt-learn-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let mut written = Vec::new();
    for (i, shape) in [
        Shape::PAPER_RECT,
        Shape::PAPER_RECT,
        Shape::PAPER_DISC,
        Shape::PAPER_DISC,
    ]
    .into_iter()
    .enumerate()
    {
        let mut c = SequenceConfig::new(shape, 40 + i as u64);
        c.steps = 200;
        c.render.width = 16;
        c.render.height = 16;
        let root = d.join(format!("{:?}", shape.kind()).to_lowercase());
        written.push((
            write_sequence(&root, i % 2, &simulate_sequence(&c)).unwrap(),
            200,
        ));
    }
    Manifest::new(&d, &written, Default::default())
        .write(&d)
        .unwrap();
    let (_, data) = TactileDataset::open(&d, &Default::default(), 40).unwrap();
    (d, data)
}

fn tiny() -> AutoencoderConfig {
    AutoencoderConfig {
        input: 16,
        blocks: vec![1, 1],
        width: 4,
        epochs: 4,
        batch: 16,
        learning_rate: 3e-3,
        ..AutoencoderConfig::fast()
    }
}

#[test]
fn tiny_training_lowers_the_loss_and_save_load_is_exact() {
    let (dir, data) = dataset("ae");
    let train = data.split(Split::Train, None);
    assert!(train.len() > 20, "{} training images", train.len());
    let mut net = KeypointAutoencoder::new(tiny()).unwrap();
    let before = net.evaluate(&data, &train).unwrap();
    net.train(&data, &train, |_, _, _, _| {}).unwrap();
    let after = net.evaluate(&data, &train).unwrap();
    assert!(after < before, "loss {before} → {after}");
    let model = dir.join("ae");
    net.save(
        &model,
        serde_json::json!({}),
        touchtrack_io::Overwrite::Refuse,
    )
    .unwrap();
    let back = KeypointAutoencoder::load(&model).unwrap();
    let idx: Vec<usize> = train.iter().take(10).copied().collect();
    assert_eq!(
        net.keypoints(&data, &idx).unwrap(),
        back.keypoints(&data, &idx).unwrap()
    );

    // Transform network on engineered features: trains, beats nothing-learnt, round-trips.
    let feats = features(&data, &FeatureSource::Ellipse).unwrap();
    let ex = examples(&data, &train, &feats, &PairOptions::OURS, true);
    assert!(!ex.is_empty());
    let tf: Vec<Vec<f64>> = train.iter().map(|&i| feats[i].clone()).collect();
    let (m, s) = feature_stats(&tf);
    let mut cfg = TransformConfig::new(FeatureType::Ellipse, TransformModel::Linear, m, s);
    cfg.epochs = 30;
    let mut t = TransformNet::new(cfg).unwrap();
    let untrained = t.validation_mse(&ex).unwrap();
    t.train(&ex, |_, _| {}).unwrap();
    let trained = t.validation_mse(&ex).unwrap();
    assert!(trained < untrained, "{untrained} → {trained}");
    assert!(const_baseline_mse(&ex, &ex).is_finite());
    let tdir = dir.join("tf");
    t.save(&tdir, touchtrack_io::Overwrite::Refuse).unwrap();
    let back = TransformNet::load(&tdir, Some(FeatureType::Ellipse)).unwrap();
    assert_eq!(
        t.predict(&ex[0].fi, &ex[0].fj, ex[0].class).unwrap(),
        back.predict(&ex[0].fi, &ex[0].fj, ex[0].class).unwrap()
    );
    // A model for another feature type is refused.
    let e = TransformNet::load(&tdir, Some(FeatureType::Keypoint))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("config.json") && e.contains("Ellipse"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_model_folders_are_clear_errors() {
    let dir = std::env::temp_dir().join(format!("tt-learn-bad-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let net = KeypointAutoencoder::new(tiny()).unwrap();
    net.save(
        &dir,
        serde_json::json!({}),
        touchtrack_io::Overwrite::Replace,
    )
    .unwrap();
    // Config that disagrees with the tensors: a wider network.
    let cfg_path = dir.join("config.json");
    let text = std::fs::read_to_string(&cfg_path).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["architecture"]["width"] = serde_json::json!(6);
    // A hand edit is caught by the checksum …
    std::fs::write(&cfg_path, v.to_string()).unwrap();
    let e = KeypointAutoencoder::load(&dir).err().unwrap().to_string();
    assert!(e.contains("config.json was changed"), "{e}");
    // … and without one (a converted model), by the tensors.
    v.as_object_mut().unwrap().remove("checksum");
    std::fs::write(&cfg_path, v.to_string()).unwrap();
    let e = KeypointAutoencoder::load(&dir).err().unwrap().to_string();
    assert!(
        e.contains("model.safetensors") && e.contains("shape"),
        "{e}"
    );
    // Not an auto-encoder.
    v["kind"] = serde_json::json!("transform");
    std::fs::write(&cfg_path, v.to_string()).unwrap();
    assert!(KeypointAutoencoder::load(&dir)
        .err()
        .unwrap()
        .to_string()
        .contains("not a keypoint auto-encoder"));
    // Missing files.
    std::fs::write(&cfg_path, &text).unwrap();
    std::fs::remove_file(dir.join("model.safetensors")).unwrap();
    let e = KeypointAutoencoder::load(&dir).err().unwrap().to_string();
    assert!(
        e.contains("model.safetensors") && e.contains("missing"),
        "{e}"
    );
    std::fs::remove_file(&cfg_path).unwrap();
    assert!(KeypointAutoencoder::load(&dir)
        .err()
        .unwrap()
        .to_string()
        .contains("config.json"));
    // Corrupt weights.
    std::fs::write(&cfg_path, &text).unwrap();
    std::fs::write(dir.join("model.safetensors"), b"garbage").unwrap();
    assert!(KeypointAutoencoder::load(&dir)
        .err()
        .unwrap()
        .to_string()
        .contains("safetensors"));
    // An unknown format version, an input size edited by hand.
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    net.save(
        &dir,
        serde_json::json!({}),
        touchtrack_io::Overwrite::Replace,
    )
    .unwrap();
    v["format_version"] = serde_json::json!(99);
    std::fs::write(&cfg_path, v.to_string()).unwrap();
    let e = KeypointAutoencoder::load(&dir).err().unwrap().to_string();
    assert!(e.contains("format_version 99"), "{e}");
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["architecture"]["input"] = serde_json::json!(8);
    std::fs::write(&cfg_path, v.to_string()).unwrap();
    let e = KeypointAutoencoder::load(&dir).err().unwrap().to_string();
    assert!(e.contains("changed after the model was saved"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn nan_weights_and_bad_transform_configs_are_refused() {
    let dir = std::env::temp_dir().join(format!("tt-learn-nan-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let cfg = TransformConfig::new(
        FeatureType::Ellipse,
        TransformModel::Linear,
        vec![0.0; 5],
        vec![1.0; 5],
    );
    let net = TransformNet::new(cfg.clone()).unwrap();
    net.save(&dir, touchtrack_io::Overwrite::Refuse).unwrap();
    TransformNet::load(&dir, None).unwrap();
    // NaN weights, with the checksum removed so the value check itself is exercised.
    let weights = dir.join("model.safetensors");
    let tensors = candle_core::safetensors::load(&weights, &candle_core::Device::Cpu).unwrap();
    let poisoned: std::collections::HashMap<String, candle_core::Tensor> = tensors
        .into_iter()
        .map(|(k, t)| {
            let n = t.elem_count();
            let nan =
                candle_core::Tensor::from_vec(vec![f32::NAN; n], t.dims(), t.device()).unwrap();
            (k, nan)
        })
        .collect();
    candle_core::safetensors::save(&poisoned, &weights).unwrap();
    let cfg_path = dir.join("config.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&cfg_path).unwrap()).unwrap();
    let e = TransformNet::load(&dir, None).err().unwrap().to_string();
    assert!(e.contains("model.safetensors was changed"), "{e}");
    v.as_object_mut().unwrap().remove("checksum");
    std::fs::write(&cfg_path, v.to_string()).unwrap();
    let e = TransformNet::load(&dir, None).err().unwrap().to_string();
    assert!(e.contains("NaN"), "{e}");
    // Field checks, each naming the field.
    type Break = fn(&mut TransformConfig);
    let cases: [(&str, Break); 5] = [
        ("residual_sigma", |c| {
            c.residual_sigma = Some([-1.0, 1.0, 1.0])
        }),
        ("classes", |c| c.classes.truncate(1)),
        ("feature_std", |c| c.feature_std[2] = 0.0),
        ("feature_mean", |c| {
            c.feature_mean.pop().map(|_| ()).unwrap_or(())
        }),
        ("residual_sigma_by_class", |c| {
            c.residual_sigma_by_class = vec![Some([1.0, 1.0, f64::NAN]); 4]
        }),
    ];
    for (field, break_it) in cases {
        let mut c = cfg.clone();
        break_it(&mut c);
        let e = c.validate().unwrap_err();
        assert!(e.contains(field), "{field}: {e}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn contact_detection_matches_the_simulator() {
    let (dir, data) = dataset("contact");
    for (shape, p, r) in data.contact_precision_recall() {
        assert!(p > 0.95 && r > 0.9, "{shape:?}: precision {p} recall {r}");
    }
    std::fs::remove_dir_all(&dir).ok();
}
