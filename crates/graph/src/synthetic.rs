//! Seeded synthetic pose graphs: a noisy trajectory with odometry and loop closures.
//!
//! Used by the tests (incremental == batch), the benchmarks and the CLI's self-contained demo.

use crate::{BetweenFactor, FactorGraph, GraphError, Key, NoiseModel, PriorFactor, Values};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use touchtrack_geometry::{Pose2, Vector3};

/// What to generate.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseGraphSpec {
    /// Number of poses.
    pub poses: usize,
    /// Probability that a pose gets a loop closure to an earlier pose.
    pub loop_closure_probability: f64,
    /// Loop closures reach at most this many poses back (`usize::MAX`: anywhere).
    pub max_loop_span: usize,
    /// Measurement noise σ of translation (m) and rotation (rad).
    pub sigma_translation: f64,
    /// See `sigma_translation`.
    pub sigma_rotation: f64,
    /// Seed of the generator.
    pub seed: u64,
}

impl Default for PoseGraphSpec {
    fn default() -> Self {
        Self {
            poses: 500,
            loop_closure_probability: 0.2,
            max_loop_span: usize::MAX,
            sigma_translation: 0.05,
            sigma_rotation: 0.01,
            seed: 0,
        }
    }
}

/// A generated problem.
#[derive(Clone, Debug)]
pub struct SyntheticPoseGraph {
    /// Prior on pose 0, odometry `(i, i+1)` and loop closures, keys `0..poses`.
    pub graph: FactorGraph,
    /// Dead-reckoned initial guess (chained noisy odometry).
    pub initial: Values,
    /// The true poses.
    pub truth: Values,
    /// Edges `(from, to)` in graph order after the prior.
    pub edges: Vec<(u64, u64)>,
    /// The measurement of each edge.
    pub measurements: Vec<Pose2>,
    /// σ of each measurement `[x, y, θ]`.
    pub sigmas: [f64; 3],
}

impl SyntheticPoseGraph {
    /// The problem as a g2o graph (vertices at the initial guess; the prior on pose 0 is
    /// left out, as `solve` adds its own gauge prior).
    pub fn to_g2o(&self) -> crate::g2o::G2oGraph {
        let mut g = crate::g2o::G2oGraph::default();
        for (k, v) in self.initial.iter() {
            if let Some(p) = v.as_pose2() {
                g.vertices.insert(k.0, *p);
            }
        }
        let info = crate::Matrix::from_diagonal(&crate::Vector::from_iterator(
            3,
            self.sigmas.iter().map(|s| 1.0 / (s * s)),
        ));
        for (&(from, to), m) in self.edges.iter().zip(&self.measurements) {
            g.edges.push(crate::g2o::G2oEdge {
                from,
                to,
                measured: *m,
                information: info.clone(),
            });
        }
        g
    }
}

/// `n` poses of a walk of unit steps that turns by ±90° one step in ten.
fn grid_walk(n: usize, rng: &mut ChaCha8Rng) -> Vec<Pose2> {
    let mut poses = vec![Pose2::identity()];
    for _ in 1..n {
        let turn = match rng.random_range(0..10) {
            0 => std::f64::consts::FRAC_PI_2,
            1 => -std::f64::consts::FRAC_PI_2,
            _ => 0.0,
        };
        let last = *poses.last().expect("non-empty");
        poses.push(last.compose(&Pose2::new(1.0, 0.0, turn)));
    }
    poses
}

/// Generates a random walk on a grid-like path (unit steps, random turns) with noisy
/// measurements.
pub fn pose_graph(spec: &PoseGraphSpec) -> Result<SyntheticPoseGraph, GraphError> {
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let nt = Normal::new(0.0, spec.sigma_translation)
        .map_err(|e| GraphError::InvalidInput(e.to_string()))?;
    let nr = Normal::new(0.0, spec.sigma_rotation)
        .map_err(|e| GraphError::InvalidInput(e.to_string()))?;
    let noise = NoiseModel::diagonal(&[
        spec.sigma_translation,
        spec.sigma_translation,
        spec.sigma_rotation,
    ])?;
    let mut truth = Values::new();
    let mut initial = Values::new();
    let mut graph = FactorGraph::new();
    let mut edges = Vec::new();
    let mut measurements = Vec::new();
    let poses = grid_walk(spec.poses, &mut rng);
    for (i, p) in poses.iter().enumerate() {
        truth.insert(Key(i as u64), *p);
    }
    graph.add(PriorFactor::new(
        Key(0),
        poses[0],
        NoiseModel::isotropic(3, 1e-3)?,
    )?);
    let measure = |a: &Pose2, b: &Pose2, rng: &mut ChaCha8Rng| {
        let d = a.between(b);
        d.retract(&Vector3::new(
            nt.sample(rng),
            nt.sample(rng),
            nr.sample(rng),
        ))
    };
    let mut guess = poses[0];
    initial.insert(Key(0), guess);
    for i in 1..spec.poses {
        let m = measure(&poses[i - 1], &poses[i], &mut rng);
        graph.add(BetweenFactor::new(
            Key(i as u64 - 1),
            Key(i as u64),
            m,
            noise.clone(),
        )?);
        edges.push((i as u64 - 1, i as u64));
        measurements.push(m);
        guess = guess.compose(&m);
        initial.insert(Key(i as u64), guess);
        if i >= 3 && rng.random::<f64>() < spec.loop_closure_probability {
            let lo = i.saturating_sub(spec.max_loop_span).min(i - 2);
            let j = rng.random_range(lo..i - 1);
            let m = measure(&poses[j], &poses[i], &mut rng);
            graph.add(BetweenFactor::new(
                Key(j as u64),
                Key(i as u64),
                m,
                noise.clone(),
            )?);
            edges.push((j as u64, i as u64));
            measurements.push(m);
        }
    }
    Ok(SyntheticPoseGraph {
        graph,
        initial,
        truth,
        edges,
        measurements,
        sigmas: [
            spec.sigma_translation,
            spec.sigma_translation,
            spec.sigma_rotation,
        ],
    })
}

/// Step `t` of the pushing-graph proxy that `bench/gtsam_push_proxy.py` builds in GTSAM, so both
/// solvers time the same graph: per step an object pose `o_t` and a sensor pose `e_t`; a prior
/// on `e_t` (kinematics); `o_{t-1} → o_t` (standing for the quasi-static factor); in contact
/// `e_t → o_t` (the SDF factor) and 30 tactile-like betweens `(e_i, e_t)`, `(o_i, o_t)` for
/// `i ∈ [t−40, t−10)`. Contact: steps 21–149 of every 150, two windows of three. Returns the
/// step's factors, its new values and whether it is a contact step.
pub fn push_proxy_step(t: usize) -> Result<(FactorGraph, Values, bool), GraphError> {
    let (o_key, e_key) = (
        |i: usize| Key::symbol('o', i as u64),
        |i: usize| Key::symbol('e', i as u64),
    );
    let (o, e) = (
        Pose2::new(0.001 * t as f64, 0.0, 0.0),
        Pose2::new(0.001 * t as f64 - 0.1, 0.0, 0.0),
    );
    let mut values = Values::new();
    values.insert(o_key(t), o);
    values.insert(e_key(t), e);
    let mut g = FactorGraph::new();
    g.add(PriorFactor::new(
        e_key(t),
        e,
        NoiseModel::isotropic(3, 1e-3)?,
    )?);
    if t == 0 {
        g.add(PriorFactor::new(
            o_key(0),
            o,
            NoiseModel::isotropic(3, 1e-3)?,
        )?);
    } else {
        let step = Pose2::new(0.001, 0.0, 0.0);
        g.add(BetweenFactor::new(
            o_key(t - 1),
            o_key(t),
            step,
            NoiseModel::isotropic(3, 1e-2)?,
        )?);
    }
    let contact = (t / 150) % 3 != 2 && t % 150 > 20;
    if contact {
        let sdf = Pose2::new(0.1, 0.0, 0.0);
        g.add(BetweenFactor::new(
            e_key(t),
            o_key(t),
            sdf,
            NoiseModel::isotropic(3, 1e-2)?,
        )?);
        for i in t.saturating_sub(40)..t.saturating_sub(10) {
            let d = Pose2::new(0.001 * (t - i) as f64, 0.0, 0.0);
            let noise = NoiseModel::isotropic(3, 1e-1)?;
            g.add(BetweenFactor::new(e_key(i), e_key(t), d, noise.clone())?);
            g.add(BetweenFactor::new(o_key(i), o_key(t), d, noise)?);
        }
    }
    Ok((g, values, contact))
}

#[cfg(test)]
mod push_proxy_tests {
    use super::*;

    #[test]
    fn the_push_proxy_has_the_gtsam_scripts_factor_counts() {
        let (g0, v0, c0) = push_proxy_step(0).unwrap();
        assert_eq!((g0.len(), v0.len(), c0), (2, 2, false));
        let (g, _, c) = push_proxy_step(21).unwrap();
        assert!(c);
        // prior + motion + sdf + 2 × (21 − 10 − 0) tactile-like betweens.
        assert_eq!(g.len(), 3 + 2 * 11);
        let (g, _, c) = push_proxy_step(100).unwrap();
        assert_eq!((g.len(), c), (3 + 60, true));
        assert!(!push_proxy_step(300).unwrap().2);
    }

    #[test]
    fn our_isam2_solves_the_push_proxy_to_its_consistent_solution() {
        let mut isam = crate::Isam2::new(crate::Isam2Params {
            relinearize_skip: 1,
            ..Default::default()
        });
        for t in 0..200 {
            let (g, v, _) = push_proxy_step(t).unwrap();
            isam.update(&g, &v, &[]).unwrap();
        }
        // Every measurement agrees with the initial values: the solution is them.
        let o = isam.estimate(Key::symbol('o', 199)).unwrap();
        let o = o.as_pose2().unwrap();
        let p = o.translation();
        assert!((p.x - 0.199).abs() < 1e-9 && p.y.abs() < 1e-9, "{o:?}");
    }
}
