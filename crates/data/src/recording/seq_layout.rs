//! Opening a folder in our seq layout: its manifest, sequences and splits.

use super::{relative_id, Dataset, Layout, OpenOptions, Recording};
use crate::manifest::read_seq_dataset_checked;
use crate::splits::Split;
use crate::DatasetError;
use std::collections::BTreeMap;
use std::path::Path;

pub(super) fn open_seq(dir: &Path, opts: &OpenOptions) -> Result<Dataset, DatasetError> {
    let (seqs, checksums) = read_seq_dataset_checked(dir)?;
    // Per shape, in file order: the rule's cycle, stratified by the classes each shows.
    let mut by_shape: BTreeMap<touchtrack_geometry::ShapeKind, Vec<usize>> = BTreeMap::new();
    for (i, s) in seqs.iter().enumerate() {
        by_shape.entry(s.record.shape.kind()).or_default().push(i);
    }
    let mut splits = vec![Split::Train; seqs.len()];
    for members in by_shape.values() {
        let classes: Vec<_> = members
            .iter()
            .map(|&i| crate::splits::classes_shown(&seqs[i].record.class_label))
            .collect();
        for (&i, split) in members
            .iter()
            .zip(opts.split_rule.assign_stratified(&classes))
        {
            splits[i] = split;
        }
    }
    let recordings = seqs
        .iter()
        .zip(splits)
        .map(|(s, split)| {
            let sdf = s
                .json
                .parent()
                .and_then(Path::parent)
                .map(|d| d.join("sdf.json"))
                .filter(|f| f.is_file());
            Recording::from_seq_checked(s, relative_id(dir, &s.json), split, sdf, checksums.clone())
        })
        .collect();
    Ok(Dataset {
        layout: Layout::Seq,
        split_rule: opts.split_rule,
        recordings,
        notes: vec![format!(
            "seq layout: splits by the rule {} (train:validation:test, per shape in file order, \
             stratified so every contact class two sequences show trains and validates)",
            opts.split_rule.label()
        )],
    })
}
