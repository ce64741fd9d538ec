//! Solving a g2o pose graph the way the command line does: the gauge prior on the first pose,
//! and the incremental replay (pose `k` arrives with every edge whose larger index is `k`).

use crate::g2o::G2oGraph;
use crate::{FactorGraph, GraphError, Isam2, Isam2Params, Key, NoiseModel, PriorFactor, Values};
use std::collections::BTreeMap;
use std::time::Instant;
use touchtrack_geometry::Pose2;

/// σ of the gauge prior on the first pose (m and rad, isotropic).
pub const GAUGE_PRIOR_SIGMA: f64 = 1e-6;

impl G2oGraph {
    /// The factor graph with a prior on the first pose (the smallest vertex id) at its
    /// initial value, σ [`GAUGE_PRIOR_SIGMA`], as a GTSAM user fixes the gauge.
    pub fn to_factor_graph_with_gauge_prior(&self) -> Result<(FactorGraph, Values), GraphError> {
        let (mut graph, values) = self.to_factor_graph()?;
        let (&first, &pose) = self
            .vertices
            .iter()
            .next()
            .ok_or_else(|| GraphError::InvalidInput("the graph has no vertices".into()))?;
        graph.add(PriorFactor::new(
            Key(first),
            pose,
            NoiseModel::isotropic(3, GAUGE_PRIOR_SIGMA)?,
        )?);
        Ok((graph, values))
    }
}

/// What an incremental replay did.
#[derive(Debug)]
pub struct Replay {
    /// The solver after the last step and the convergence updates.
    pub solver: Isam2,
    /// Wall time of each step (update and full estimate, s).
    pub step_seconds: Vec<f64>,
    /// Variables re-eliminated by each step.
    pub reeliminated: Vec<usize>,
    /// Error after the last step (½ Σ ‖r‖²_Σ).
    pub replay_error: f64,
    /// Error after the convergence updates.
    pub final_error: f64,
    /// Convergence updates run.
    pub refine_updates: usize,
    /// Their wall time (s).
    pub refine_seconds: f64,
    /// Wall time of the whole replay (s).
    pub total_seconds: f64,
}

/// Replays `g2o` step by step through the incremental solver: pose `k` arrives initialised
/// from the previous estimate composed with the odometry edge `(k−1, k)` (else the file's own
/// relative guess), with every edge whose larger index is `k`; then up to `refine` convergence
/// updates.
pub fn replay_incremental(
    g2o: &G2oGraph,
    params: Isam2Params,
    refine: usize,
) -> Result<Replay, GraphError> {
    let ids: Vec<u64> = g2o.vertices.keys().copied().collect();
    let first = *ids
        .first()
        .ok_or_else(|| GraphError::InvalidInput("the graph has no vertices".into()))?;
    let mut edges_at: BTreeMap<u64, Vec<usize>> = BTreeMap::new();
    for (i, e) in g2o.edges.iter().enumerate() {
        edges_at.entry(e.from.max(e.to)).or_default().push(i);
    }
    let mut isam = Isam2::new(params);
    let mut step_seconds = Vec::with_capacity(ids.len());
    let mut reeliminated = Vec::with_capacity(ids.len());
    let start = Instant::now();
    let mut prev: Option<(u64, Pose2)> = None;
    for &k in &ids {
        let edges = edges_at.get(&k).map(|v| v.as_slice()).unwrap_or(&[]);
        let init = initial_guess(g2o, k, prev, edges);
        let mut graph = FactorGraph::new();
        let mut values = Values::new();
        values.insert(Key(k), init);
        if k == first {
            graph.add(PriorFactor::new(
                Key(k),
                init,
                NoiseModel::isotropic(3, GAUGE_PRIOR_SIGMA)?,
            )?);
        }
        for &i in edges {
            graph.add(g2o.edges[i].factor()?);
        }
        let t = Instant::now();
        let report = isam.update(&graph, &values, &[])?;
        // The full estimate after every step: maintained by the solver where it changed.
        let pk = isam.current_estimate().pose2(Key(k)).unwrap_or(init);
        step_seconds.push(t.elapsed().as_secs_f64());
        reeliminated.push(report.reeliminated_variables);
        prev = Some((k, pk));
    }
    let replay_error = isam.error()?;
    // Convergence iterations at the end of the stream, as a user of an incremental solver does
    // before reading the final map.
    let t = Instant::now();
    let refine_updates = isam.refine(refine)?;
    let refine_seconds = t.elapsed().as_secs_f64();
    let final_error = isam.error()?;
    Ok(Replay {
        solver: isam,
        step_seconds,
        reeliminated,
        replay_error,
        final_error,
        refine_updates,
        refine_seconds,
        total_seconds: start.elapsed().as_secs_f64(),
    })
}

/// Pose `k`'s initial value: the previous estimate composed with the odometry edge when there
/// is one, else with the file's relative initial guess.
fn initial_guess(g2o: &G2oGraph, k: u64, prev: Option<(u64, Pose2)>, edges: &[usize]) -> Pose2 {
    match prev {
        None => g2o.vertices[&k],
        Some((pk, pp)) => {
            let odo = edges
                .iter()
                .map(|&i| &g2o.edges[i])
                .find(|e| e.from == pk && e.to == k)
                .map(|e| e.measured);
            pp.compose(&odo.unwrap_or_else(|| g2o.vertices[&pk].between(&g2o.vertices[&k])))
        }
    }
}
