//! The simulator's paper-layout split folders and the seq layout's reader agree, and both
//! stratify by contact class.

use std::collections::BTreeSet;
use touchtrack_data::{open, ContactClass, Layout, OpenOptions, Split, SplitRule};
use touchtrack_geometry::ShapeKind;
use touchtrack_sim::{write_dataset, DatasetSpec};

#[test]
fn both_layouts_split_alike_and_every_shown_class_trains() {
    let dir = std::env::temp_dir().join(format!("tt-sim-splits-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let spec = DatasetSpec {
        kinds: vec![ShapeKind::Rect],
        sequences: 4,
        // At this seed only the validation sequence touches a corner for long: the cycle
        // alone would never train on corners.
        seed: 1,
        steps: 450,
        image_size: (40, 30),
        substeps: 10,
        split_rule: SplitRule::default(),
        world_level: 0.5,
    };
    write_dataset(&dir, &spec, &|| {}).unwrap();
    let read = |layout| {
        let opts = OpenOptions {
            layout: Some(layout),
            ..OpenOptions::default()
        };
        open(&dir, &opts).unwrap().recordings
    };
    let seq = read(Layout::Seq);
    let paper = read(Layout::Paper);
    assert_eq!(seq.len(), 4);
    // A paper episode `4·i + k` comes from sequence i.
    for ep in &paper {
        let n: usize = ep.id.rsplit('_').next().unwrap().parse().unwrap();
        assert_eq!(ep.split, seq[n / 4].split, "{} vs {}", ep.id, seq[n / 4].id);
    }
    assert!(!dir.join("rect").join("unsplit").exists());
    let classes = |split: Split| -> BTreeSet<ContactClass> {
        seq.iter()
            .filter(|r| r.split == split)
            .flat_map(|r| touchtrack_data::classes_shown(&r.class))
            .collect()
    };
    let shown: BTreeSet<ContactClass> = seq
        .iter()
        .flat_map(|r| touchtrack_data::classes_shown(&r.class))
        .collect();
    assert!(shown.contains(&ContactClass::RectCorners), "{shown:?}");
    assert_eq!(classes(Split::Train), shown);
    let _ = std::fs::remove_dir_all(&dir);
}
