//! The contact class from the image: multinomial logistic regression from one frame's features
//! to its contact class, so that tracking needs no label. The shape is known (it is the
//! object's model), so a prediction only chooses among the classes the shape has — on a
//! rectangle, edge against corner. Fitted on the training split's labelled contact frames, its
//! L2 weight chosen on the validation split, and kept only where it beats the shape's default
//! class there.

use serde::{Deserialize, Serialize};
use touchtrack_data::ContactClass;
use touchtrack_geometry::ShapeKind;

/// L2 weights tried, on standardised features.
const L2_GRID: [f64; 5] = [1e-4, 1e-3, 1e-2, 1e-1, 1.0];
/// Gradient steps of a fit (full batch, backtracking).
const ITERATIONS: usize = 300;

/// One labelled frame: its features, its shape and its true class.
#[derive(Clone, Copy, Debug)]
pub struct LabelledFrame<'a> {
    /// The frame's features.
    pub features: &'a [f64],
    /// Its object's shape.
    pub shape: ShapeKind,
    /// Its contact class (the label).
    pub class: ContactClass,
}

/// The classes a contact on a `shape` can have.
pub fn classes_of(shape: ShapeKind) -> Vec<ContactClass> {
    match shape {
        ShapeKind::Disc => vec![ContactClass::Disc],
        ShapeKind::Rect => vec![ContactClass::RectEdges, ContactClass::RectCorners],
        ShapeKind::Ellip => vec![ContactClass::Ellip],
    }
}

/// The class a shape's contacts have when nothing else says.
fn default_of(shape: ShapeKind) -> ContactClass {
    classes_of(shape)[0]
}

/// Frame features → contact class. See the module documentation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImageClassifier {
    /// Feature mean and std of the training frames.
    pub mean: Vec<f64>,
    /// See `mean`.
    pub std: Vec<f64>,
    /// Per class of [`ContactClass::ALL`]: weights over the standardised features, then bias.
    pub weights: Vec<Vec<f64>>,
    /// The L2 weight validation chose.
    pub l2: f64,
    /// Validation frames of shapes with more than one class, and the share it classified
    /// right — and the share the shape's default class gets right.
    pub validation_frames: usize,
    /// See `validation_frames`.
    pub validation_accuracy: f64,
    /// See `validation_frames`.
    pub default_accuracy: f64,
}

impl ImageClassifier {
    /// Fits on `train`, chooses the L2 weight on `validation`, and returns the classifier only
    /// when some shape has two classes in both and it beats the default class on validation.
    pub fn fit(train: &[LabelledFrame], validation: &[LabelledFrame]) -> Option<Self> {
        let ambiguous = |f: &&LabelledFrame| classes_of(f.shape).len() > 1;
        let val: Vec<&LabelledFrame> = validation.iter().filter(ambiguous).collect();
        let classes_seen = |frames: &[&LabelledFrame]| {
            let mut c: Vec<usize> = frames.iter().map(|f| f.class.index()).collect();
            c.sort_unstable();
            c.dedup();
            c.len()
        };
        let train_ambiguous: Vec<&LabelledFrame> = train.iter().filter(ambiguous).collect();
        if classes_seen(&train_ambiguous) < 2 || val.is_empty() {
            return None;
        }
        let (mean, std) = standardisation(train);
        let default_accuracy = share(&val, |f| default_of(f.shape) == f.class);
        let mut best: Option<ImageClassifier> = None;
        for l2 in L2_GRID {
            let mut c = ImageClassifier {
                mean: mean.clone(),
                std: std.clone(),
                weights: vec![vec![0.0; mean.len() + 1]; ContactClass::ALL.len()],
                l2,
                validation_frames: val.len(),
                validation_accuracy: 0.0,
                default_accuracy,
            };
            c.train(train);
            c.validation_accuracy = share(&val, |f| c.predict(f.features, f.shape) == f.class);
            if best
                .as_ref()
                .is_none_or(|b| c.validation_accuracy > b.validation_accuracy)
            {
                best = Some(c);
            }
        }
        best.filter(|b| b.validation_accuracy > b.default_accuracy)
    }

    /// The most probable class of a frame on `shape` (its only class when it has one).
    pub fn predict(&self, features: &[f64], shape: ShapeKind) -> ContactClass {
        let candidates = classes_of(shape);
        if candidates.len() == 1 || features.len() != self.mean.len() {
            return candidates[0];
        }
        let z = self.standardise(features);
        let logits = self.logits(&z);
        candidates
            .into_iter()
            .max_by(|a, b| logits[a.index()].total_cmp(&logits[b.index()]))
            .unwrap_or_else(|| default_of(shape))
    }

    fn standardise(&self, f: &[f64]) -> Vec<f64> {
        f.iter()
            .zip(self.mean.iter().zip(&self.std))
            .map(|(x, (m, s))| (x - m) / s)
            .collect()
    }

    fn logits(&self, z: &[f64]) -> Vec<f64> {
        self.weights
            .iter()
            .map(|w| w[z.len()] + w.iter().zip(z).map(|(a, b)| a * b).sum::<f64>())
            .collect()
    }

    /// Softmax cross-entropy over each frame's own shape's classes, plus `l2·‖W‖²/2`:
    /// gradient descent with a backtracking step (deterministic: starts from zero).
    fn train(&mut self, frames: &[LabelledFrame]) {
        let data: Vec<(Vec<f64>, Vec<usize>, usize)> = frames
            .iter()
            .filter(|f| f.features.len() == self.mean.len())
            .map(|f| {
                let cand = classes_of(f.shape).iter().map(|c| c.index()).collect();
                (self.standardise(f.features), cand, f.class.index())
            })
            .filter(|(_, cand, _): &(Vec<f64>, Vec<usize>, usize)| cand.len() > 1)
            .collect();
        if data.is_empty() {
            return;
        }
        let mut step = 1.0;
        let (mut loss, mut grad) = self.loss_and_gradient(&data);
        for _ in 0..ITERATIONS {
            let before = self.weights.clone();
            loop {
                for (w, g) in self.weights.iter_mut().zip(&grad) {
                    for (a, b) in w.iter_mut().zip(g) {
                        *a -= step * b;
                    }
                }
                let (l, g) = self.loss_and_gradient(&data);
                if l <= loss || step < 1e-8 {
                    (loss, grad) = (l, g);
                    step *= 1.5;
                    break;
                }
                self.weights.clone_from(&before);
                step *= 0.5;
            }
        }
    }

    fn loss_and_gradient(&self, data: &[(Vec<f64>, Vec<usize>, usize)]) -> (f64, Vec<Vec<f64>>) {
        let n = data.len() as f64;
        let d = self.mean.len();
        let mut grad: Vec<Vec<f64>> = self
            .weights
            .iter()
            .map(|w| w[..d].iter().map(|x| self.l2 * x).chain([0.0]).collect())
            .collect();
        let mut loss: f64 = self
            .weights
            .iter()
            .map(|w| 0.5 * self.l2 * w[..d].iter().map(|x| x * x).sum::<f64>())
            .sum();
        for (z, cand, truth) in data {
            let logits = self.logits(z);
            let top = cand.iter().map(|&k| logits[k]).fold(f64::MIN, f64::max);
            let norm: f64 = cand.iter().map(|&k| (logits[k] - top).exp()).sum();
            loss += (norm.ln() + top - logits[*truth]) / n;
            for &k in cand {
                let p = (logits[k] - top).exp() / norm - if k == *truth { 1.0 } else { 0.0 };
                let g = &mut grad[k];
                for (gi, zi) in g.iter_mut().zip(z) {
                    *gi += p * zi / n;
                }
                g[d] += p / n;
            }
        }
        (loss, grad)
    }
}

/// Mean and std (floored) of the frames' features.
fn standardisation(frames: &[LabelledFrame]) -> (Vec<f64>, Vec<f64>) {
    let d = frames.first().map_or(0, |f| f.features.len());
    let rows: Vec<&[f64]> = frames
        .iter()
        .map(|f| f.features)
        .filter(|f| f.len() == d)
        .collect();
    let n = rows.len().max(1) as f64;
    let mean: Vec<f64> = (0..d)
        .map(|k| rows.iter().map(|r| r[k]).sum::<f64>() / n)
        .collect();
    let std = (0..d)
        .map(|k| {
            let v = rows.iter().map(|r| (r[k] - mean[k]).powi(2)).sum::<f64>() / n;
            v.sqrt().max(1e-9)
        })
        .collect();
    (mean, std)
}

fn share(frames: &[&LabelledFrame], right: impl Fn(&LabelledFrame) -> bool) -> f64 {
    frames.iter().filter(|f| right(f)).count() as f64 / frames.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rect frames whose class shows in feature 0 (corners high), with feature 1 noise.
    fn frames(n: usize, offset: usize) -> Vec<(Vec<f64>, ContactClass)> {
        (0..n)
            .map(|i| {
                let corner = (i + offset).is_multiple_of(3);
                let noise = (((i + offset) * 7919) % 101) as f64 / 101.0 - 0.5;
                let f = vec![if corner { 1.0 } else { -1.0 } + 0.3 * noise, noise];
                let c = match corner {
                    true => ContactClass::RectCorners,
                    false => ContactClass::RectEdges,
                };
                (f, c)
            })
            .collect()
    }

    fn labelled(v: &[(Vec<f64>, ContactClass)]) -> Vec<LabelledFrame<'_>> {
        v.iter()
            .map(|(f, c)| LabelledFrame {
                features: f,
                shape: ShapeKind::Rect,
                class: *c,
            })
            .collect()
    }

    #[test]
    fn corners_and_edges_are_told_apart_from_the_features_and_beat_the_default() {
        let (train, val) = (frames(120, 0), frames(60, 1));
        let c = ImageClassifier::fit(&labelled(&train), &labelled(&val)).expect("fitted");
        assert!(c.validation_accuracy > 0.98, "{}", c.validation_accuracy);
        assert!((c.default_accuracy - 2.0 / 3.0).abs() < 0.02);
        assert_eq!(
            c.predict(&[1.2, 0.0], ShapeKind::Rect),
            ContactClass::RectCorners
        );
        assert_eq!(
            c.predict(&[-0.9, 0.0], ShapeKind::Rect),
            ContactClass::RectEdges
        );
        // A disc has one class whatever its features say.
        assert_eq!(c.predict(&[1.2, 0.0], ShapeKind::Disc), ContactClass::Disc);
    }

    #[test]
    fn features_that_say_nothing_leave_the_default_class() {
        let mk = |n: usize, o: usize| -> Vec<(Vec<f64>, ContactClass)> {
            frames(n, o)
                .into_iter()
                .enumerate()
                .map(|(i, (_, c))| (vec![((i * 31) % 17) as f64, ((i * 13) % 7) as f64], c))
                .collect()
        };
        let (train, val) = (mk(120, 0), mk(60, 1));
        assert!(ImageClassifier::fit(&labelled(&train), &labelled(&val)).is_none());
    }

    #[test]
    fn one_class_in_training_fits_nothing() {
        let train: Vec<(Vec<f64>, ContactClass)> = (0..20)
            .map(|i| (vec![i as f64, 0.0], ContactClass::RectEdges))
            .collect();
        assert!(ImageClassifier::fit(&labelled(&train), &labelled(&frames(30, 0))).is_none());
    }
}
