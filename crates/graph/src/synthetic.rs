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
