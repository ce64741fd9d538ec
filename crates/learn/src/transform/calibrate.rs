//! Validation errors and the σ calibration of a trained network.

use super::*;
use crate::calibration::{
    calibration, episode_design_effect, fit_temperature, shared_image_correlation, Calibration,
    PairError,
};
use crate::LearnError;
use touchtrack_data::ContactClass;

impl TransformNet {
    /// The paper's validation metric: 0.5 × the mean of (ŝ − sin θ)² over both orders of each
    /// pair (what its loss is under its config, loss weights `[0, 0, 0, 1]`).
    pub fn validation_paper_metric(&self, val: &[PairExample]) -> Result<f64, LearnError> {
        let (all, p) = self.predict_both_orders(val)?;
        let total: f64 = p
            .iter()
            .zip(&all)
            .map(|(p, e)| (p.mean[3] - e.target[3] as f64).powi(2))
            .sum();
        Ok(0.5 * total / all.len().max(1) as f64)
    }

    /// Validation MSE: the mean over both orders of each pair and over the four components.
    pub fn validation_mse(&self, val: &[PairExample]) -> Result<f64, LearnError> {
        let (all, p) = self.predict_both_orders(val)?;
        let total: f64 = p
            .iter()
            .zip(&all)
            .map(|(p, e)| {
                (0..4)
                    .map(|k| (p.mean[k] - e.target[k] as f64).powi(2))
                    .sum::<f64>()
            })
            .sum();
        Ok(total / (4 * all.len()).max(1) as f64)
    }

    /// Errors `[tx, ty, θ]` of every pair of `val` in both orders, with the σ the model reports
    /// for it: its uncertainty head's, else its validation RMS for the pair's class (the
    /// homoscedastic σ it was calibrated with), else NaN.
    pub fn pair_errors(&self, val: &[PairExample]) -> Result<Vec<PairError>, LearnError> {
        Ok(self.pair_errors_with_pairs(val)?.0)
    }

    /// [`Self::pair_errors`] and the pairs in both orders they belong to.
    pub(super) fn pair_errors_with_pairs(
        &self,
        val: &[PairExample],
    ) -> Result<(Vec<PairError>, Vec<PairExample>), LearnError> {
        let (all, p) = self.predict_both_orders(val)?;
        let c = &self.config;
        let errors = p
            .iter()
            .zip(&all)
            .enumerate()
            .map(|(n, (p, e))| {
                let t = e.target.map(|v| v as f64);
                let angle =
                    touchtrack_geometry::wrap_angle(self.angle_of(&p.mean) - t[3].atan2(t[2]));
                let homoscedastic = c
                    .residual_sigma_by_class
                    .get(e.class.index())
                    .copied()
                    .flatten()
                    .or(c.residual_sigma);
                PairError {
                    error: [p.mean[0] - t[0], p.mean[1] - t[1], angle],
                    sigma: p.sigma.or(homoscedastic).unwrap_or([f64::NAN; 3]),
                    shared_image: e.shared_image,
                    episode: e.episode,
                    forward: n < val.len(),
                }
            })
            .collect();
        Ok((errors, all))
    }

    /// RMS errors `[tx, ty, θ]` (angle wrapped) of the network and of the mean-target `const`
    /// prediction over both orders of `val`, overall and per class; records them in the
    /// config. A network with an uncertainty head also gets its validation temperature and the
    /// correlation of pairs sharing an image.
    pub fn calibrate(&mut self, val: &[PairExample]) -> Result<([f64; 3], [f64; 3]), LearnError> {
        if val.is_empty() {
            return Err(LearnError::Invalid(
                "no validation pairs to calibrate on".into(),
            ));
        }
        let mean = self.config.mean_target.unwrap_or([0.0, 0.0, 1.0, 0.0]);
        let const_angle = mean[3].atan2(mean[2]);
        let classes = ContactClass::ALL.len();
        // Sums of squares per class (last slot: all classes).
        let mut net = vec![[0.0f64; 3]; classes + 1];
        let mut cst = vec![[0.0f64; 3]; classes + 1];
        let mut count = vec![0usize; classes + 1];
        if let Some(u) = &mut self.config.uncertainty {
            u.temperature = None;
            u.temperature_by_class = Vec::new();
        }
        let (errors, all) = self.pair_errors_with_pairs(val)?;
        for (e, err) in all.iter().zip(&errors) {
            let t = e.target.map(|v| v as f64);
            let c = [
                mean[0] - t[0],
                mean[1] - t[1],
                touchtrack_geometry::wrap_angle(const_angle - t[3].atan2(t[2])),
            ];
            for slot in [e.class.index(), classes] {
                count[slot] += 1;
                for k in 0..3 {
                    net[slot][k] += err.error[k].powi(2);
                    cst[slot][k] += c[k].powi(2);
                }
            }
        }
        let rms = |v: &[f64; 3], n: usize| v.map(|x| (x / n as f64).sqrt());
        let by_class = |sums: &[[f64; 3]]| -> Vec<Option<[f64; 3]>> {
            (0..classes)
                .map(|c| (count[c] > 0).then(|| rms(&sums[c], count[c])))
                .collect()
        };
        let (net_all, cst_all) = (
            rms(&net[classes], count[classes]),
            rms(&cst[classes], count[classes]),
        );
        self.config.residual_sigma = Some(net_all);
        self.config.const_residual_sigma = Some(cst_all);
        self.config.residual_sigma_by_class = by_class(&net);
        self.config.const_residual_sigma_by_class = by_class(&cst);
        if self.config.uncertainty.is_some() {
            self.calibrate_uncertainty(&errors, &all);
        }
        Ok((net_all, cst_all))
    }

    /// The uncertainty head's calibration on the validation pairs' errors: the temperature
    /// overall and per class (where a class has enough pairs), the design effect of the
    /// episodes' shared errors and the correlation of pairs sharing an image.
    pub(super) fn calibrate_uncertainty(&mut self, errors: &[PairError], all: &[PairExample]) {
        let temperature = fit_temperature(errors);
        let rho = shared_image_correlation(errors);
        let of_class = |c: ContactClass| -> Vec<PairError> {
            errors
                .iter()
                .zip(all)
                .filter(|(_, e)| e.class == c)
                .map(|(err, _)| *err)
                .collect()
        };
        // Fewer pairs than this say little about a class's tails.
        let enough = |e: &[PairError]| self.config.class_conditioned && e.len() >= 100;
        let mut by_class: Vec<Option<[f64; 3]>> = Vec::new();
        let mut design_by_class: Vec<Option<[f64; 3]>> = Vec::new();
        for c in ContactClass::ALL {
            let mut e = of_class(c);
            let t = enough(&e).then(|| fit_temperature(&e));
            if let Some(t) = t {
                // The design effect of the σ the tracker will use.
                for p in &mut e {
                    p.sigma = std::array::from_fn(|k| p.sigma[k] * t[k]);
                }
            }
            by_class.push(t);
            design_by_class.push(t.map(|_| episode_design_effect(&e)));
        }
        let scaled: Vec<PairError> = errors
            .iter()
            .map(|p| PairError {
                sigma: std::array::from_fn(|k| p.sigma[k] * temperature[k]),
                ..*p
            })
            .collect();
        let design = episode_design_effect(&scaled);
        if let Some(u) = &mut self.config.uncertainty {
            u.temperature = Some(temperature);
            u.temperature_by_class = by_class;
            u.design_effect_by_class = design_by_class;
            u.design_effect = Some(design);
            u.shared_image_correlation = Some(rho);
        }
    }

    /// The calibration of the σ this network reports on `pairs` (both orders).
    pub fn calibration(&self, pairs: &[PairExample]) -> Result<Option<Calibration>, LearnError> {
        Ok(calibration(&self.pair_errors(pairs)?))
    }
}
