//! Where the contact sits on the gel, read from one image's features: the angle between the
//! sensor and the object's surface normal, an absolute measurement beside the network's
//! relative poses.
//!
//! A curved gel meets a surface where their normals are opposite, so the contact's place on
//! the gel (the keypoint follows it) says how the sensor is turned against the surface. The
//! target is defined from the poses alone, so any recording with object and sensor poses and
//! the object's shape trains it: `m = ∠∇sdf(E.xy) − π − E.θ`, `E = o⁻¹·e` the sensor in the
//! object frame (the gradient at the sensor's reference point is the outward normal of the
//! surface point nearest it). The readout is linear in the standardised features, one per
//! contact class, fitted by ridge least squares on the train split; its σ is the validation
//! RMS and its design effect how much of that error one contact episode shares (consecutive
//! frames of a contact err alike), both per class.

use serde::{Deserialize, Serialize};
use touchtrack_data::ContactClass;
use touchtrack_geometry::{facing_normal_angle, wrap_angle, Pose2, Shape};

/// The target of the readout for the sensor at `sensor_in_object` against `shape`.
pub fn normal_angle_target(shape: &Shape, sensor_in_object: &Pose2) -> Option<f64> {
    let (_, g) = shape.sdf_with_gradient(&sensor_in_object.translation());
    let m = facing_normal_angle(&g, sensor_in_object);
    (g.norm() > 0.5 && m.is_finite()).then_some(m)
}

/// One class's linear readout.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClassReadout {
    /// Weights of the standardised features, then the intercept.
    pub weights: Vec<f64>,
    /// Validation RMS of the readout (rad).
    pub sigma: f64,
    /// Validated episode design effect of its error (≥ 1).
    pub design_effect: f64,
    /// Validation frames behind σ.
    pub validation_frames: usize,
}

/// The per-class readouts of one feature extractor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GelContactReadout {
    /// Feature mean (train).
    pub feature_mean: Vec<f64>,
    /// Feature std (train, floored).
    pub feature_std: Vec<f64>,
    /// Per class index ([`ContactClass::index`]); `None`: not fitted.
    pub classes: Vec<Option<ClassReadout>>,
}

/// One frame for the fit: features, class, target, episode id.
#[derive(Clone, Debug)]
pub struct ReadoutFrame {
    /// Its features.
    pub features: Vec<f64>,
    /// Its contact class.
    pub class: ContactClass,
    /// [`normal_angle_target`].
    pub target: f64,
    /// Its contact episode (unique across recordings).
    pub episode: usize,
}

/// Fewest train frames a class needs for a readout, and validation frames for its σ.
const MIN_FRAMES: usize = 30;
/// Ridge penalty (standardised features).
const RIDGE: f64 = 1e-3;

impl GelContactReadout {
    /// Fits on `train`, calibrates on `validation`; `None` when no class has enough of both.
    pub fn fit(train: &[ReadoutFrame], validation: &[ReadoutFrame]) -> Option<Self> {
        let dim = train.first()?.features.len();
        let (feature_mean, feature_std) = standardisation(train, dim);
        let mut out = GelContactReadout {
            feature_mean,
            feature_std,
            classes: vec![None; ContactClass::ALL.len()],
        };
        for class in ContactClass::ALL {
            let tr: Vec<&ReadoutFrame> = train.iter().filter(|f| f.class == class).collect();
            let va: Vec<&ReadoutFrame> = validation.iter().filter(|f| f.class == class).collect();
            if tr.len() < MIN_FRAMES || va.len() < MIN_FRAMES {
                continue;
            }
            let rows: Vec<Vec<f64>> = tr.iter().map(|f| out.design_row(&f.features)).collect();
            let targets: Vec<f64> = tr.iter().map(|f| f.target).collect();
            let Some(weights) = ridge(&rows, &targets) else {
                continue;
            };
            let errors: Vec<(usize, f64)> = va
                .iter()
                .map(|f| {
                    (
                        f.episode,
                        wrap_angle(dot(&weights, &out.design_row(&f.features)) - f.target),
                    )
                })
                .collect();
            let sigma =
                (errors.iter().map(|(_, e)| e * e).sum::<f64>() / errors.len() as f64).sqrt();
            out.classes[class.index()] = Some(ClassReadout {
                weights,
                sigma: sigma.max(1e-4),
                design_effect: design_effect(&errors),
                validation_frames: errors.len(),
            });
        }
        out.classes.iter().any(Option::is_some).then_some(out)
    }

    /// The readout of one frame: `(angle, σ, design effect)`, `None` for a class without one or
    /// features of the wrong size.
    pub fn read(&self, features: &[f64], class: ContactClass) -> Option<(f64, f64, f64)> {
        let c = self.classes.get(class.index())?.as_ref()?;
        if features.len() != self.feature_mean.len() || !features.iter().all(|x| x.is_finite()) {
            return None;
        }
        let m = wrap_angle(dot(&c.weights, &self.design_row(features)));
        Some((m, c.sigma, c.design_effect))
    }

    fn design_row(&self, features: &[f64]) -> Vec<f64> {
        features
            .iter()
            .zip(&self.feature_mean)
            .zip(&self.feature_std)
            .map(|((x, m), s)| (x - m) / s)
            .chain(std::iter::once(1.0))
            .collect()
    }
}

fn standardisation(frames: &[ReadoutFrame], dim: usize) -> (Vec<f64>, Vec<f64>) {
    let n = frames.len().max(1) as f64;
    let mean: Vec<f64> = (0..dim)
        .map(|k| frames.iter().map(|f| f.features[k]).sum::<f64>() / n)
        .collect();
    let std = (0..dim)
        .map(|k| {
            let v = frames
                .iter()
                .map(|f| (f.features[k] - mean[k]).powi(2))
                .sum::<f64>()
                / n;
            v.sqrt().max(1e-9)
        })
        .collect();
    (mean, std)
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Ridge least squares `(AᵀA + λI) w = Aᵀy` (the intercept, last, unpenalised).
fn ridge(rows: &[Vec<f64>], y: &[f64]) -> Option<Vec<f64>> {
    let p = rows.first()?.len();
    let mut ata = nalgebra::DMatrix::<f64>::zeros(p, p);
    let mut aty = nalgebra::DVector::<f64>::zeros(p);
    for (r, &t) in rows.iter().zip(y) {
        for i in 0..p {
            aty[i] += r[i] * t;
            for j in 0..p {
                ata[(i, j)] += r[i] * r[j];
            }
        }
    }
    let n = rows.len() as f64;
    for i in 0..p - 1 {
        ata[(i, i)] += RIDGE * n;
    }
    let w = ata.cholesky()?.solve(&aty);
    w.iter()
        .all(|x| x.is_finite())
        .then(|| w.iter().copied().collect())
}

/// `n̄ · var(episode means) / var(errors)` (≥ 1): how many frames of one episode count as
/// one independent error.
fn design_effect(errors: &[(usize, f64)]) -> f64 {
    let mut by_episode: std::collections::BTreeMap<usize, Vec<f64>> = Default::default();
    for &(ep, e) in errors {
        by_episode.entry(ep).or_default().push(e);
    }
    let n = errors.len() as f64;
    let mean = errors.iter().map(|(_, e)| e).sum::<f64>() / n;
    let var = errors.iter().map(|(_, e)| (e - mean).powi(2)).sum::<f64>() / n;
    if by_episode.len() < 2 || var <= 0.0 {
        return 1.0;
    }
    // Σ n_k (ē_k − ē)² / var: the between-episode share, frame-weighted (the ICC's design effect).
    let between: f64 = by_episode
        .values()
        .map(|v| {
            let m = v.iter().sum::<f64>() / v.len() as f64;
            v.len() as f64 * (m - mean).powi(2)
        })
        .sum::<f64>()
        / n;
    let n_bar = n / by_episode.len() as f64;
    (1.0 + (n_bar - 1.0) * (between / var)).max(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn target_of_a_sensor_square_on_a_face_is_its_turn() {
        // A sensor facing +x, pressed on the −x face of a square, turned by 0.1 rad.
        let shape = Shape::Rect {
            width: 0.1,
            height: 0.1,
        };
        let e = Pose2::new(-0.0505, 0.01, 0.1);
        let m = normal_angle_target(&shape, &e).unwrap();
        // Outward normal −x (angle π): m = π − π − 0.1.
        assert!((m + 0.1).abs() < 1e-9, "{m}");
    }

    #[test]
    fn recovers_a_linear_map_and_its_noise() {
        let frame = |k: usize, noise: f64| {
            let x = (k as f64 * 0.37).sin();
            ReadoutFrame {
                features: vec![x, (k as f64 * 0.11).cos()],
                class: ContactClass::Disc,
                target: 0.2 * x - 0.05 + noise,
                episode: k / 20,
            }
        };
        let train: Vec<_> = (0..200).map(|k| frame(k, 0.0)).collect();
        let val: Vec<_> = (0..100)
            .map(|k| frame(k + 500, if k % 2 == 0 { 0.01 } else { -0.01 }))
            .collect();
        let r = GelContactReadout::fit(&train, &val).unwrap();
        let c = r.classes[ContactClass::Disc.index()].as_ref().unwrap();
        assert!((c.sigma - 0.01).abs() < 2e-3, "{}", c.sigma);
        let (m, _, _) = r.read(&[0.5, 0.0], ContactClass::Disc).unwrap();
        assert!((m - (0.2 * 0.5 - 0.05)).abs() < 2e-3, "{m}");
        assert!(r.read(&[0.5, 0.0], ContactClass::Ellip).is_none());
    }
}
