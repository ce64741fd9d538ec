//! Formats: round trips of every layout and clear errors on bad files.

use std::path::PathBuf;
use touchtrack_data::{
    read_paper_split, read_png, read_seq, write_paper_episode, GraphDataset, PaperPoses,
};
use touchtrack_geometry::Shape;
use touchtrack_sim::record::{seq_record, write_sequence};
use touchtrack_sim::{simulate_sequence, SequenceConfig};

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tt-formats-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn small_sequence() -> touchtrack_sim::Sequence {
    let mut c = SequenceConfig::new(Shape::PAPER_RECT, 5);
    c.steps = 120;
    c.idle_frames = 20;
    c.render.width = 16;
    c.render.height = 16;
    simulate_sequence(&c)
}

#[test]
fn seq_layout_round_trips_and_rejects_bad_files() {
    let d = temp("seq");
    let s = small_sequence();
    let json = write_sequence(&d, 0, &s).unwrap();
    let back = read_seq(&json).unwrap();
    assert_eq!(back.record, seq_record(&s));
    assert_eq!(back.image(7).unwrap(), s.frames[7].image);

    let text = std::fs::read_to_string(&json).unwrap();
    let check = |content: &str, want: &str| {
        std::fs::write(&json, content).unwrap();
        let e = read_seq(&json).unwrap_err().to_string();
        assert!(
            e.contains("seq_0000.json") && e.contains(want),
            "want {want:?}: {e}"
        );
    };
    check(&text[..text.len() / 2], "invalid JSON");
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["contact_flag"].as_array_mut().unwrap().pop();
    check(&v.to_string(), "contact_flag has");
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["obj_poses2d__world"][3][0] = serde_json::json!(null);
    check(&v.to_string(), "field obj_poses2d__world[3][0]");
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    for k in [
        "obj_poses2d__world",
        "ee_poses2d__world",
        "ee_poses2d__world_measured",
        "contact_flag",
        "contact_episode",
        "class_label",
        "contact_point__world",
        "gel_u",
    ] {
        v[k] = serde_json::json!([]);
    }
    check(&v.to_string(), "no frames");
    std::fs::write(&json, &text).unwrap();
    std::fs::remove_file(back.image_path(11)).unwrap();
    let e = read_seq(&json).unwrap_err().to_string();
    assert!(e.contains("0011.png") && e.contains("missing"), "{e}");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn paper_layout_round_trips_and_rejects_bad_files() {
    let d = temp("paper");
    let s = small_sequence();
    let frames: Vec<_> = s.frames.iter().filter(|f| f.contact).take(10).collect();
    assert!(!frames.is_empty());
    let p3 = |p: &touchtrack_geometry::Pose2| [p.x, p.y, p.theta];
    let poses = PaperPoses {
        ee_poses2d__obj: frames
            .iter()
            .map(|f| p3(&f.object.between(&f.sensor)))
            .collect(),
        obj_poses2d__world: frames.iter().map(|f| p3(&f.object)).collect(),
        ee_poses2d__world: frames.iter().map(|f| p3(&f.sensor)).collect(),
    };
    let images: Vec<_> = frames.iter().map(|f| &f.image).collect();
    write_paper_episode(&d, "train", 3, &images, &poses).unwrap();
    let eps = read_paper_split(&d, "train").unwrap().episodes;
    assert_eq!(eps.len(), 1);
    assert_eq!(eps[0].index, 3);
    assert_eq!(eps[0].poses, poses);
    assert_eq!(read_png(&eps[0].images[2]).unwrap(), frames[2].image);
    // Key names are the paper's, and the JSON sits inside the episode folder as its writer
    // puts it.
    let pf = d.join("train/episode_0003/poses2d_episode_0003.json");
    let text = std::fs::read_to_string(&pf).unwrap();
    for k in ["ee_poses2d__obj", "obj_poses2d__world", "ee_poses2d__world"] {
        assert!(text.contains(k));
    }
    let mut bad = poses.clone();
    bad.ee_poses2d__world.pop();
    std::fs::write(&pf, serde_json::to_string(&bad).unwrap()).unwrap();
    let e = read_paper_split(&d, "train").unwrap_err().to_string();
    assert!(
        e.contains("poses2d_episode_0003.json") && e.contains("entries"),
        "{e}"
    );
    std::fs::write(&pf, &text).unwrap();
    std::fs::remove_file(d.join("train/episode_0003/0004.png")).unwrap();
    let e = read_paper_split(&d, "train").unwrap_err().to_string();
    assert!(e.contains("0004.png"), "{e}");
    std::fs::write(d.join("train/episode_0003/0004.png"), b"not a png").unwrap();
    let e = read_png(&d.join("train/episode_0003/0004.png"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("0004.png") && e.contains("PNG"), "{e}");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn graph_dataset_round_trips_and_validates() {
    let d = temp("graph");
    let f = d.join("graph.json");
    let mut params = serde_json::Map::new();
    params.insert("obj_radius".into(), serde_json::json!(0.088));
    let g = GraphDataset {
        params,
        obj_poses_2d: vec![[0.0, 0.0, 0.0], [0.01, 0.0, 0.1]],
        ee_poses_2d: vec![[-0.1, 0.0, 0.0], [-0.09, 0.0, 0.1]],
        img_feats: vec![vec![0.5, 0.5], vec![0.52, 0.49]],
        contact_flag: vec![1, 1],
        contact_episode: vec![0, 0],
    };
    g.write(&f).unwrap();
    assert_eq!(GraphDataset::read(&f).unwrap(), g);
    let text = std::fs::read_to_string(&f).unwrap();
    for k in [
        "\"params\"",
        "\"obj_radius\"",
        "\"obj_poses_2d\"",
        "\"ee_poses_2d\"",
        "\"img_feats\"",
        "\"contact_flag\"",
        "\"contact_episode\"",
    ] {
        assert!(text.contains(k), "{k}");
    }
    // Flat lists, as the paper's writer and Theseus' loader have them; the nested form of
    // another of their writers is read too.
    assert!(text.contains("\"contact_flag\":[1,1]"), "{text}");
    let nested = text.replace("\"contact_flag\":[1,1]", "\"contact_flag\":[[1],[1]]");
    std::fs::write(&f, nested).unwrap();
    assert_eq!(GraphDataset::read(&f).unwrap(), g);
    let mut bad = g.clone();
    bad.img_feats.pop();
    assert!(bad.write(&f).unwrap_err().to_string().contains("img_feats"));
    std::fs::write(&f, &text[..10]).unwrap();
    assert!(GraphDataset::read(&f)
        .unwrap_err()
        .to_string()
        .contains("graph.json"));
    std::fs::remove_dir_all(&d).ok();
}
