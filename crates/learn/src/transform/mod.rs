//! Transform prediction networks (docs/design.md §5): normalised features of images i and j, outer product
//! with the one-hot class (or not: class-free), → `[tx, ty, cos θ, sin θ]` of `T_ij`, trained
//! with a symmetric loss over (i, j) and (j, i). With an [`Uncertainty`] head the network also
//! predicts a per-pair log-variance of `[tx, ty, θ]` and trains on a β-NLL (Seitzer et al.,
//! ICLR 2022): the Gaussian NLL weighted by the detached σ^{2β}, so the mean keeps learning
//! where the variance is large.

mod baselines;
mod calibrate;
mod config;
mod network;
mod pairs;
mod save;
mod training;

use training::both_orders;

pub use baselines::*;
pub use config::*;
pub use network::*;
pub use pairs::*;

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use touchtrack_data::ContactClass;

    /// Pairs whose tx follows the features exactly while ty is noise the features cannot see
    /// (a sensor sliding along a flat edge), θ a little noisier on one class than another.
    fn pairs(n: usize, seed: u64) -> Vec<PairExample> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|k| {
                let fi = vec![rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
                let fj = vec![rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
                let tx = 1e-3 * (fj[0] - fi[0]);
                let ty = 5e-3 * rng.random_range(-1.0f64..1.0);
                let th = 0.05 * (fj[1] - fi[1]) + 0.002 * rng.random_range(-1.0f64..1.0);
                PairExample {
                    fi,
                    fj,
                    class: ContactClass::RectEdges,
                    target: [tx as f32, ty as f32, th.cos() as f32, th.sin() as f32],
                    shared_image: k,
                    episode: k / 10,
                }
            })
            .collect()
    }

    fn net(class_conditioned: bool) -> TransformNet {
        let mut cfg = TransformConfig::new(
            FeatureType::Ellipse,
            TransformModel::Nonlinear {
                hidden: vec![32, 32],
            },
            vec![0.0; 2],
            vec![0.5; 2],
        );
        cfg.epochs = 30;
        cfg.pairs_per_epoch = 4000;
        cfg.batch = 128;
        cfg.uncertainty = Some(Uncertainty::new());
        cfg.class_conditioned = class_conditioned;
        TransformNet::new(cfg).unwrap()
    }

    #[test]
    fn the_uncertainty_head_reports_what_the_features_cannot_see() {
        let (train, val) = (pairs(4000, 1), pairs(1000, 2));
        let mut net = net(true);
        net.train(&train, |_, _| {}).unwrap();
        net.calibrate(&val).unwrap();
        let c = net.calibration(&pairs(1000, 3)).unwrap().unwrap();
        // Invisible sliding: σ along y ≥ 10× σ along x.
        assert!(
            c.median_sigma[1] > 10.0 * c.median_sigma[0],
            "median σ {:?}",
            c.median_sigma
        );
        // Fresh pairs from the same distribution: coverage near the Gaussian's at 1σ.
        for k in 0..3 {
            assert!(
                (c.within_1sigma[k] - crate::calibration::GAUSSIAN_1SIGMA).abs() < 0.08,
                "{c:?}"
            );
        }
        let u = net.config.uncertainty.as_ref().unwrap();
        assert!(u.temperature.is_some() && u.design_effect.is_some());
        assert!(net.config.validate().is_ok());
    }

    #[test]
    fn bad_uncertainty_settings_are_named() {
        let mut c = net(true).config;
        c.uncertainty.as_mut().unwrap().temperature_by_class = vec![Some([1.0, -1.0, 1.0]); 4];
        assert!(c.validate().unwrap_err().contains("temperature"));
        let mut c = net(true).config;
        c.uncertainty.as_mut().unwrap().design_effect = Some([0.5, 1.0, f64::NAN]);
        assert!(c.validate().unwrap_err().contains("design_effect"));
        let mut c = net(true).config;
        c.uncertainty.as_mut().unwrap().beta = 2.0;
        assert!(c.validate().unwrap_err().contains("beta"));
    }

    #[test]
    fn a_class_free_network_ignores_the_class() {
        let mut net = net(false);
        net.config.epochs = 2;
        let train = pairs(500, 4);
        net.train(&train, |_, _| {}).unwrap();
        let e = &train[0];
        let a = net.predict(&e.fi, &e.fj, ContactClass::Disc).unwrap();
        let b = net
            .predict(&e.fi, &e.fj, ContactClass::RectCorners)
            .unwrap();
        assert_eq!(a, b);
        assert_eq!(net.config.input_dim(), 5);
    }
}
