//! The streaming API (`TouchTracker`: images in, estimates out) gives the same estimates as the
//! evaluation path (batch perception, then the tracker), and every mode runs on a sequence read
//! from disk.

use std::sync::Arc;
use touchtrack_data::{read_seq, Manifest, Recording, Split};
use touchtrack_geometry::{Pose2, Shape};
use touchtrack_learn::data::PairOptions;
use touchtrack_learn::data::TactileDataset;
use touchtrack_learn::model::TactileModel;
use touchtrack_learn::pipeline::{examples, features, FeatureSource};
use touchtrack_learn::transform::{
    feature_stats, FeatureType, TransformConfig, TransformModel, TransformNet,
};
use touchtrack_sim::record::write_sequence;
use touchtrack_sim::{simulate_sequence, SequenceConfig};
use touchtrack_track::eval::{perceive, run_sequence, ClassSource, Mode, TactileSigma};
use touchtrack_track::{TouchFrame, TouchTracker, TrackerConfig};

#[test]
fn streaming_tracker_matches_the_evaluation_path() {
    let dir = std::env::temp_dir().join(format!("touchtrack-streaming-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let root = dir.join("rect");
    let mut written = Vec::new();
    for i in 0..2 {
        let mut c = SequenceConfig::new(Shape::PAPER_RECT, 40 + i as u64);
        c.steps = 260;
        c.render.width = 24;
        c.render.height = 24;
        written.push((
            write_sequence(&root, i, &simulate_sequence(&c)).unwrap(),
            260,
        ));
    }
    Manifest::new(&dir, &written, Default::default())
        .write(&dir)
        .unwrap();
    // A small ellipse-feature model trained on both sequences.
    let (_, data) = TactileDataset::open(&dir, &Default::default(), 0).unwrap();
    let feats = features(&data, &FeatureSource::Ellipse).unwrap();
    let all: Vec<usize> = (0..data.samples.len()).collect();
    let ex = examples(&data, &all, &feats, &PairOptions::OURS, true);
    let (mean, std) = feature_stats(&feats);
    let mut cfg = TransformConfig::new(FeatureType::Ellipse, TransformModel::Linear, mean, std);
    cfg.epochs = 30;
    let mut net = TransformNet::new(cfg).unwrap();
    net.train(&ex, |_, _| {}).unwrap();
    net.calibrate(&ex).unwrap();
    let model_dir = dir.join("model");
    TactileModel::save_bundle(&net, None, &model_dir, touchtrack_io::Overwrite::Refuse).unwrap();
    let model = Arc::new(TactileModel::load(&model_dir, Some(FeatureType::Ellipse)).unwrap());
    // A keypoint model was not asked for: a clear error.
    let e = TactileModel::load(&model_dir, Some(FeatureType::Keypoint))
        .err()
        .unwrap();
    assert!(e.to_string().contains("Ellipse features"), "{e}");

    let on_disk = read_seq(&root.join("seq/seq_0001.json")).unwrap();
    let seq = Recording::from_seq(&on_disk, "rect/seq/seq_0001".into(), Split::Test, None);
    let perceived = perceive(&seq, Some(&model), ClassSource::Image).unwrap();
    assert!(perceived.contact.iter().any(|c| *c), "no contact detected");
    let batch = run_sequence(
        &seq,
        &perceived,
        Mode::Learnt,
        Some(&model),
        TactileSigma::default(),
        &|_, _| {},
    )
    .unwrap();
    assert!(batch.tactile_factors > 0);

    let r = &on_disk.record;
    let pose = |p: &[f64; 3]| Pose2::new(p[0], p[1], p[2]);
    let mut stream = TouchTracker::new(
        TrackerConfig::new(r.shape.limit_surface_ratio()).with_sensor_noise(r.ee_noise),
        r.shape,
        Arc::clone(&model),
        pose(&r.obj_poses2d__world[0]),
    )
    .unwrap();
    for t in 0..r.len() {
        let img = seq.image(t).unwrap();
        let est = stream
            .step(&TouchFrame {
                image: &img,
                sensor: pose(&r.ee_poses2d__world_measured[t]),
                time: t as f64 / r.rate_hz,
                class: None,
            })
            .unwrap();
        let b = batch.causal[t];
        assert!(
            (est.object.x - b.x).abs() < 1e-9
                && (est.object.y - b.y).abs() < 1e-9
                && (est.object.theta - b.theta).abs() < 1e-9,
            "step {t}: streaming {:?} vs batch {b:?}",
            est.object
        );
    }

    // Every mode runs; exact tactile measurements beat none in rotation.
    let run = |m| {
        run_sequence(
            &seq,
            &perceived,
            m,
            Some(&model),
            TactileSigma::Model(1.0),
            &|_, _| {},
        )
        .unwrap()
        .final_smoothed()
    };
    let (oracle, none) = (run(Mode::Oracle), run(Mode::NoTactile));
    let constant = run(Mode::Const);
    assert!(
        oracle.rot <= none.rot + 1e-4,
        "oracle {oracle:?} none {none:?}"
    );
    // The constant model runs to the end and gives a finite track.
    assert!(
        constant.trans_euclidean.is_finite() && constant.rot.is_finite(),
        "const {constant:?}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
