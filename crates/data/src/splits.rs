//! Three disjoint splits — train (fit the networks), validation (early stopping, σ
//! calibration, every choice made from data) and test (reported figures only) — and the
//! provenance a model records so that no report scores data the model has seen.

use crate::ContactClass;
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;

/// Which part of a dataset a recording belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// Fits the networks.
    Train,
    /// Early stopping, σ calibration, class decisions.
    Validation,
    /// Reported figures only.
    Test,
}

impl Split {
    /// Its name in files and messages.
    pub fn name(&self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Validation => "validation",
            Split::Test => "test",
        }
    }
}

/// The documented default assignment of recorded sequences to splits: per shape, in file
/// order, a repeating cycle of `train` sequences to train, `validation` to validation and
/// `test` to test (default 2:1:1 — positions 0, 1 train, 2 validation, 3 test, 4 train …).
/// The paper layout's own `train`/`val`/`test` folders take precedence over it; a paper
/// dataset without a validation folder gives every `validation_every`-th training episode to
/// validation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SplitRule {
    /// Sequences per cycle that train.
    pub train: usize,
    /// Sequences per cycle that validate.
    pub validation: usize,
    /// Sequences per cycle that test.
    pub test: usize,
}

impl Default for SplitRule {
    fn default() -> Self {
        SplitRule {
            train: 2,
            validation: 1,
            test: 1,
        }
    }
}

impl SplitRule {
    /// Parses `TRAIN:VALIDATION:TEST`, e.g. `2:1:1` (each ≥ 1).
    pub fn parse(s: &str) -> Result<SplitRule, String> {
        let parts: Vec<usize> = s
            .split(':')
            .map(|p| p.trim().parse::<usize>())
            .collect::<Result<_, _>>()
            .map_err(|_| format!("{s:?}: expected TRAIN:VALIDATION:TEST, e.g. 2:1:1"))?;
        match parts.as_slice() {
            [t, v, e] if *t >= 1 && *v >= 1 && *e >= 1 && t + v + e <= 1000 => Ok(SplitRule {
                train: *t,
                validation: *v,
                test: *e,
            }),
            _ => Err(format!(
                "{s:?}: expected three counts ≥ 1 as TRAIN:VALIDATION:TEST, e.g. 2:1:1"
            )),
        }
    }

    /// The split of the sequence at `position` (per shape, file order).
    pub fn assign(&self, position: usize) -> Split {
        let p = position % (self.train + self.validation + self.test);
        if p < self.train {
            Split::Train
        } else if p < self.train + self.validation {
            Split::Validation
        } else {
            Split::Test
        }
    }

    /// The splits of one shape's sequences (file order) that show the contact classes
    /// `classes[i]`: the rule's cycle, then swaps so that every class that two or more
    /// sequences show is in train and in validation — at 16 sequences a rectangle's corner
    /// contacts can otherwise all land in validation and test, and the network never trains
    /// on them. A class one sequence alone shows goes to train. Each swap exchanges a
    /// sequence that has the class with one of the needed split that lacks it, so the split
    /// sizes stay the rule's, and only where no class loses a place it had; where no such
    /// pair exists the class stays uncovered. Deterministic.
    pub fn assign_stratified(&self, classes: &[BTreeSet<ContactClass>]) -> Vec<Split> {
        let mut splits: Vec<Split> = (0..classes.len()).map(|i| self.assign(i)).collect();
        let all: BTreeSet<ContactClass> = classes.iter().flatten().copied().collect();
        for c in all {
            let holders = classes.iter().filter(|s| s.contains(&c)).count();
            let needed: &[Split] = if holders >= 2 {
                &[Split::Train, Split::Validation]
            } else {
                &[Split::Train]
            };
            for &target in needed {
                if (0..classes.len()).any(|i| splits[i] == target && classes[i].contains(&c)) {
                    continue;
                }
                if let Some((d, j)) = stratifying_swap(classes, &splits, c, target) {
                    splits.swap(d, j);
                }
            }
        }
        splits
    }

    /// `TRAIN:VALIDATION:TEST`.
    pub fn label(&self) -> String {
        format!("{}:{}:{}", self.train, self.validation, self.test)
    }
}

/// The contact classes a sequence shows, from its per-frame labels: those with at least
/// [`MIN_CLASS_FRAMES`] contact frames (a corner touched for three frames in passing trains
/// nothing).
pub fn classes_shown(labels: &[Option<ContactClass>]) -> BTreeSet<ContactClass> {
    let mut count: std::collections::BTreeMap<ContactClass, usize> = Default::default();
    for c in labels.iter().flatten() {
        *count.entry(*c).or_default() += 1;
    }
    count
        .into_iter()
        .filter(|(_, n)| *n >= MIN_CLASS_FRAMES)
        .map(|(c, _)| c)
        .collect()
}

/// Contact frames a sequence needs of a class to show it (a third of a second at 30 Hz).
pub const MIN_CLASS_FRAMES: usize = 10;

/// A swap `(donor, partner)` that brings class `c` into split `target`: the donor shows `c`
/// from another split, the partner is in `target` without it, and after the exchange every
/// class is still in each split it must be in (train, and validation where two sequences show
/// it) that it was in before. The last such pair in file order.
fn stratifying_swap(
    classes: &[BTreeSet<ContactClass>],
    splits: &[Split],
    c: ContactClass,
    target: Split,
) -> Option<(usize, usize)> {
    let n = classes.len();
    let count = |k: &ContactClass, split: Split| {
        (0..n)
            .filter(|&i| splits[i] == split && classes[i].contains(k))
            .count()
    };
    let guarded = |k: &ContactClass, split: Split| {
        let holders = classes.iter().filter(|s| s.contains(k)).count();
        split == Split::Train || (split == Split::Validation && holders >= 2)
    };
    let keeps_coverage = |d: usize, j: usize| {
        let (from, to) = (splits[d], splits[j]);
        classes[d].union(&classes[j]).all(|k| {
            let (dk, jk) = (
                classes[d].contains(k) as usize,
                classes[j].contains(k) as usize,
            );
            let (before_from, before_to) = (count(k, from), count(k, to));
            let after_from = before_from - dk + jk;
            let after_to = before_to - jk + dk;
            let loses = |split: Split, before: usize, after: usize| {
                guarded(k, split) && before > 0 && after == 0
            };
            !loses(from, before_from, after_from) && !loses(to, before_to, after_to)
        })
    };
    (0..n)
        .rev()
        .filter(|&d| splits[d] != target && classes[d].contains(&c))
        .find_map(|d| {
            (0..n)
                .rev()
                .find(|&j| splits[j] == target && !classes[j].contains(&c) && keeps_coverage(d, j))
                .map(|j| (d, j))
        })
}

/// A paper dataset without a validation folder gives every this-many-th training episode
/// (positions 3, 7, 11 …) to validation.
pub const VALIDATION_EVERY: usize = 4;

/// FNV-1a over the bit patterns of an episode's object poses: the same recorded episode has the
/// same fingerprint in either layout, wherever the files live.
pub fn fingerprint(object_poses: &[[f64; 3]]) -> u64 {
    fnv1a(
        object_poses
            .iter()
            .flatten()
            .flat_map(|v| v.to_bits().to_le_bytes()),
    )
}

fn fnv1a(bytes: impl Iterator<Item = u8>) -> u64 {
    bytes.fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// What a model was fitted on, recorded in its config: the recordings (ids, for people) and
/// the fingerprints of their contact episodes (for the overlap check), per role.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// The split rule the data was divided with.
    pub split_rule: String,
    /// Recordings the weights were fitted on.
    pub trained_on: Vec<String>,
    /// Recordings σ, the const target or any other choice were calibrated on.
    pub calibrated_on: Vec<String>,
    /// Episode fingerprints (hex) of both.
    pub episode_fingerprints: Vec<String>,
    /// One hash over the sorted fingerprints (hex).
    pub hash: String,
}

impl Provenance {
    /// The provenance of a model fitted on `trained` and calibrated on `calibrated`.
    pub fn new(
        rule: &SplitRule,
        trained: &[&crate::Recording],
        calibrated: &[&crate::Recording],
    ) -> Provenance {
        let mut prints: Vec<u64> = trained
            .iter()
            .chain(calibrated)
            .flat_map(|r| r.episode_fingerprints.iter().copied())
            .collect();
        prints.sort_unstable();
        prints.dedup();
        let sorted_ids = |rs: &[&crate::Recording]| {
            let mut v: Vec<String> = rs.iter().map(|r| r.id.clone()).collect();
            v.sort();
            v.dedup();
            v
        };
        Provenance {
            split_rule: rule.label(),
            trained_on: sorted_ids(trained),
            calibrated_on: sorted_ids(calibrated),
            episode_fingerprints: prints.iter().map(|p| format!("{p:016x}")).collect(),
            hash: format!(
                "{:016x}",
                fnv1a(prints.iter().flat_map(|p| p.to_le_bytes()))
            ),
        }
    }

    /// Merges another model part's provenance (e.g. the auto-encoder inside a tactile model).
    pub fn merge(&mut self, other: &Provenance) {
        for (mine, theirs) in [
            (&mut self.trained_on, &other.trained_on),
            (&mut self.calibrated_on, &other.calibrated_on),
            (&mut self.episode_fingerprints, &other.episode_fingerprints),
        ] {
            mine.extend(theirs.iter().cloned());
            mine.sort();
            mine.dedup();
        }
    }

    /// The recordings among `recordings` that share an episode with what the model saw.
    pub fn overlap<'a>(&self, recordings: &[&'a crate::Recording]) -> Vec<&'a crate::Recording> {
        let seen: std::collections::HashSet<&str> = self
            .episode_fingerprints
            .iter()
            .map(String::as_str)
            .collect();
        recordings
            .iter()
            .filter(|r| {
                r.episode_fingerprints
                    .iter()
                    .any(|p| seen.contains(format!("{p:016x}").as_str()))
            })
            .copied()
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A recording of the test record under `id`, its object shifted by `dx` (0: the same
    /// episode, wherever the file lives).
    fn recording(id: &str, dx: f64) -> crate::Recording {
        let mut record = crate::seq::tests::record();
        for p in record.obj_poses2d__world.iter_mut() {
            p[0] += dx;
        }
        let s = crate::seq::SeqOnDisk {
            json: std::path::PathBuf::from(format!("{id}.json")),
            frames_dir: std::path::PathBuf::from(id),
            record,
            checksum: String::new(),
        };
        crate::Recording::from_seq(&s, id.into(), Split::Test, None)
    }

    #[test]
    fn the_overlap_guard_finds_a_seen_episode_under_any_name_and_only_it() {
        let trained = recording("train/seq_0000", 0.0);
        let rule = SplitRule::default();
        let p = Provenance::new(&rule, &[&trained], &[]);
        assert_eq!(p.trained_on, vec!["train/seq_0000".to_string()]);
        assert_eq!(p.episode_fingerprints.len(), 1);
        let renamed = recording("elsewhere/copy", 0.0);
        let other = recording("test/seq_0003", 0.01);
        let found: Vec<&str> = p
            .overlap(&[&renamed, &other])
            .iter()
            .map(|r| r.id.as_str())
            .collect();
        assert_eq!(found, vec!["elsewhere/copy"]);
        // What another part of the model saw is guarded too.
        let mut whole = Provenance::new(&rule, &[], &[]);
        assert!(whole.overlap(&[&renamed]).is_empty());
        whole.merge(&p);
        assert_eq!(whole.overlap(&[&renamed, &other]).len(), 1);
        // The hash changes with what was seen.
        assert_ne!(p.hash, Provenance::new(&rule, &[&other], &[]).hash);
    }
    use ContactClass::{RectCorners as Corners, RectEdges as Edges};

    fn sets(v: &[&[ContactClass]]) -> Vec<BTreeSet<ContactClass>> {
        v.iter().map(|s| s.iter().copied().collect()).collect()
    }

    #[test]
    fn the_cycle_is_kept_when_every_class_is_covered() {
        let c = sets(&[
            &[Edges, Corners],
            &[Edges, Corners],
            &[Edges, Corners],
            &[Edges],
        ]);
        let s = SplitRule::default().assign_stratified(&c);
        assert_eq!(
            s,
            (0..4)
                .map(|i| SplitRule::default().assign(i))
                .collect::<Vec<_>>()
        );
    }

    #[test]
    fn a_class_only_validation_and_test_show_is_brought_into_train() {
        // Corners at positions 2 (validation) and 3 (test) only.
        let c = sets(&[
            &[Edges],
            &[Edges],
            &[Edges, Corners],
            &[Edges, Corners],
            &[Edges],
        ]);
        let s = SplitRule::default().assign_stratified(&c);
        let has = |split: Split| (0..c.len()).any(|i| s[i] == split && c[i].contains(&Corners));
        assert!(has(Split::Train) && has(Split::Validation), "{s:?}");
        // Sizes are the rule's: 3 train, 1 validation, 1 test.
        let count = |split: Split| s.iter().filter(|x| **x == split).count();
        assert_eq!(
            (
                count(Split::Train),
                count(Split::Validation),
                count(Split::Test)
            ),
            (3, 1, 1)
        );
    }

    #[test]
    fn a_class_one_sequence_shows_goes_to_train() {
        let c = sets(&[&[Edges], &[Edges], &[Edges], &[Edges, Corners]]);
        let s = SplitRule::default().assign_stratified(&c);
        assert_eq!(s[3], Split::Train, "{s:?}");
        assert!(s.contains(&Split::Validation) && s.contains(&Split::Test));
    }

    #[test]
    fn a_swap_never_takes_a_class_out_of_a_split_it_needs() {
        // One validation slot, and no sequence shows both classes: validation can hold only
        // one of them, and the edges it holds stay (no swap is made for the corners).
        let c = sets(&[&[Corners], &[Edges], &[Edges], &[Corners]]);
        let s = SplitRule::default().assign_stratified(&c);
        assert_eq!(
            s,
            vec![Split::Train, Split::Train, Split::Validation, Split::Test]
        );
        // With a second validation slot the corners come in too.
        let rule = SplitRule::parse("2:2:1").unwrap();
        let c = sets(&[&[Corners], &[Edges], &[Edges], &[Edges], &[Corners]]);
        let s = rule.assign_stratified(&c);
        for class in [Edges, Corners] {
            for split in [Split::Train, Split::Validation] {
                assert!(
                    (0..c.len()).any(|i| s[i] == split && c[i].contains(&class)),
                    "{class:?} not in {split:?}: {s:?}"
                );
            }
        }
    }

    #[test]
    fn a_lone_class_in_validation_trades_places_with_a_training_sequence() {
        let c = sets(&[&[Edges], &[Edges], &[Edges, Corners], &[Edges]]);
        let s = SplitRule::default().assign_stratified(&c);
        assert_eq!(
            s,
            vec![Split::Train, Split::Validation, Split::Train, Split::Test]
        );
    }
}
