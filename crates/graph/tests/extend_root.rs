//! The root-extension fast path (`Isam2Params::extend_root`) on windowed time series — the
//! tracker's graph shape: every step's factors reach back over a window of steps (with a gap,
//! as the tactile window's k_min leaves one), and one old variable is observed by every step.
//! The fast path must be taken, and solve the same system as the general path and as batch.

use proptest::prelude::*;
use std::sync::Arc;
use touchtrack_geometry::Pose2;
use touchtrack_graph::{
    BetweenFactor, Factor, FactorGraph, GaussNewton, GaussNewtonParams, Isam2, Isam2Params, Key,
    NoiseModel, Optimizer, PriorFactor, TopOrdering, Values,
};

/// Step `t`'s new factors and value: a between to `t−1`, betweens to `t−k` for `k` in
/// `window`, and (with `global`) a between from the global variable `G` to `x_t`.
fn step(t: u64, window: (u64, u64), global: bool, seed: u64) -> (FactorGraph, Values) {
    let x = |i: u64| Key::symbol('x', i);
    let tight = NoiseModel::diagonal(&[0.01, 0.01, 0.005]).unwrap();
    let loose = NoiseModel::diagonal(&[0.05, 0.05, 0.02]).unwrap();
    // A deterministic wiggle, so the measurements disagree a little with the initial values.
    let wiggle = |i: u64, j: u64| (((i * 31 + j * 17 + seed) % 13) as f64 - 6.0) * 1e-3;
    let truth = |i: u64| Pose2::new(0.01 * i as f64, 0.002 * i as f64, 0.001 * i as f64);
    let mut g = FactorGraph::new();
    let mut v = Values::new();
    v.insert(
        x(t),
        truth(t).compose(&Pose2::new(wiggle(t, 1), wiggle(t, 2), 0.0)),
    );
    if t == 0 {
        g.add(PriorFactor::new(x(0), truth(0), tight.clone()).unwrap());
        if global {
            v.insert(Key::symbol('g', 0), Pose2::new(0.1, 0.0, 0.0));
            g.add(
                PriorFactor::new(
                    Key::symbol('g', 0),
                    Pose2::new(0.1, 0.0, 0.0),
                    loose.clone(),
                )
                .unwrap(),
            );
        }
        return (g, v);
    }
    let between = |i: u64| {
        let z = truth(i)
            .between(&truth(t))
            .compose(&Pose2::new(wiggle(i, t), wiggle(t, i), 0.0));
        BetweenFactor::new(x(i), x(t), z, loose.clone()).unwrap()
    };
    g.add(BetweenFactor::new(x(t - 1), x(t), truth(t - 1).between(&truth(t)), tight).unwrap());
    for k in window.0..window.1 {
        if k <= t && k > 1 {
            g.add(between(t - k));
        }
    }
    if global {
        let z = Pose2::new(0.1, 0.0, 0.0).between(&truth(t));
        g.add(BetweenFactor::new(Key::symbol('g', 0), x(t), z, loose).unwrap());
    }
    (g, v)
}

fn max_diff(a: &Values, b: &Values) -> f64 {
    a.iter()
        .map(|(k, p)| {
            let (p, q) = (p.as_pose2().unwrap(), b.pose2(k).unwrap());
            p.local(&q).abs().max()
        })
        .fold(0.0, f64::max)
}

/// One batch Gauss–Newton step on `graph` from `theta`.
fn one_batch_step(graph: &FactorGraph, theta: &Values) -> Values {
    GaussNewton::new(GaussNewtonParams {
        max_iterations: 1,
        relative_tolerance: 0.0,
        absolute_tolerance: 0.0,
    })
    .optimize(graph, theta)
    .unwrap()
    .values
}

fn solver(extend_root: bool) -> Isam2 {
    solver_ordered(extend_root, TopOrdering::Insertion)
}

fn solver_ordered(extend_root: bool, ordering: TopOrdering) -> Isam2 {
    Isam2::new(Isam2Params {
        // No relinearisation and no wildfire cut-off: every update is one exact linear solve
        // at the initial values, which a batch Gauss–Newton step reproduces.
        relinearize_threshold: f64::INFINITY,
        relinearize_skip: 1,
        wildfire_threshold: 0.0,
        ordering,
        extend_root,
    })
}

/// Checks the fast path on `steps` steps of `window`; returns the updates that reused the
/// root's band.
fn check_window(window: (u64, u64), global: bool, steps: u64) -> usize {
    let (mut fast, mut general) = (solver(true), solver(false));
    let (mut extended, mut banded) = (0, 0);
    let mut all: Vec<Arc<dyn Factor>> = Vec::new();
    for t in 0..steps {
        let (g, v) = step(t, window, global, 7);
        all.extend(g.factors().iter().cloned());
        let r = fast.update(&g, &v, &[]).unwrap();
        extended += usize::from(r.profile.extended_root);
        banded += usize::from(r.profile.band_reused);
        general.update(&g, &v, &[]).unwrap();
        assert!(
            !general
                .update(&FactorGraph::new(), &Values::new(), &[])
                .unwrap()
                .profile
                .extended_root
        );
        let d = max_diff(&fast.calculate_estimate(), &general.calculate_estimate());
        assert!(d < 1e-9, "step {t}: fast and general paths differ by {d}");
    }
    // Most steps once the window is full (its root ≥ 48 dimensions) take the fast path.
    let eligible = steps - window.1 - 2;
    assert!(
        extended as u64 >= eligible * 9 / 10,
        "window {window:?}, global {global}: fast path on {extended} of {eligible} steps"
    );
    let mut graph = FactorGraph::new();
    all.into_iter().for_each(|f| graph.add_shared(f));
    let one_step = one_batch_step(&graph, &fast.linearization_point());
    let d = max_diff(&fast.calculate_estimate(), &one_step);
    assert!(d < 1e-9, "the fast path differs from batch by {d}");
    // The Bayes tree's marginals are the same system's.
    let (mf, mg) = (
        fast.marginal_covariances().unwrap(),
        general.marginal_covariances().unwrap(),
    );
    for (k, c) in &mf {
        let e = (c - &mg[k]).abs().max();
        assert!(e < 1e-9 * mg[k].abs().max(), "{k}: marginal differs by {e}");
    }
    banded
}

#[test]
fn a_contiguous_window_extends_the_root() {
    check_window((2, 24), false, 120);
}

/// The tracker's window (10, 40): steps t−2 … t−9 are not observed by step t, so the root's
/// factor leads with a band of them and most updates factor only the rest — and still solve
/// the same system as the general path and batch.
#[test]
fn the_tactile_window_reuses_the_root_band() {
    let steps = 160;
    let banded = check_window((10, 40), false, steps);
    assert!(
        banded as u64 >= (steps - 40) / 2,
        "the band reused on {banded} of {steps} steps"
    );
    assert!(check_window((10, 40), true, steps) > 0);
}

/// While a window fills (each step's factors reach back to the first step), the last group
/// — every observed variable — is one root clique, so the next step, which observes the same
/// old variables again, extends it instead of re-eliminating a chain of cliques.
#[test]
fn a_filling_window_extends_the_root() {
    let window = (10, 40);
    let (mut fast, mut general) = (solver(true), solver(false));
    let mut filling = Vec::new();
    for t in 0..window.1 {
        let (g, v) = step(t, window, false, 3);
        let r = fast.update(&g, &v, &[]).unwrap();
        general.update(&g, &v, &[]).unwrap();
        let d = max_diff(&fast.calculate_estimate(), &general.calculate_estimate());
        assert!(d < 1e-9, "step {t}: fast and general paths differ by {d}");
        // From 16 steps of 3 dimensions the root is worth keeping (48); from 20 on, extended.
        if t >= 20 {
            filling.push(r.profile.extended_root);
        }
    }
    let extended = filling.iter().filter(|&&e| e).count();
    assert!(
        extended * 10 >= filling.len() * 9,
        "fast path on {extended} of {} filling steps",
        filling.len()
    );
}

#[test]
fn a_window_with_a_gap_and_a_global_variable_extends_the_root() {
    // Steps t−1 … t−4 are not observed by step t (beyond its chain edge), and `g` — born
    // first — is observed by every step: the split is not a prefix of the root.
    check_window((5, 26), true, 120);
}

/// Random windows, gaps, a global variable or not, and several steps per update: after every
/// update the fast path's estimate equals the general path's, and at the end a batch step's.
fn random_windows(
    window: (u64, u64),
    global: bool,
    steps: u64,
    per_update: &[u64],
    seed: u64,
    ordering: TopOrdering,
) -> Result<usize, TestCaseError> {
    let (mut fast, mut general) = (
        solver_ordered(true, ordering),
        solver_ordered(false, ordering),
    );
    let (mut all, mut extended, mut t, mut u) = (Vec::new(), 0, 0, 0);
    let mut ids = Vec::new();
    while t < steps {
        let (mut g, mut v) = (FactorGraph::new(), Values::new());
        for _ in 0..per_update[u % per_update.len()].clamp(1, steps - t) {
            let (gs, vs) = step(t, window, global, seed);
            gs.factors()
                .iter()
                .for_each(|f| g.add_shared(Arc::clone(f)));
            vs.iter().for_each(|(k, x)| v.insert(k, x.clone()));
            t += 1;
        }
        u += 1;
        all.extend(g.factors().iter().cloned());
        let report = fast.update(&g, &v, &[]).unwrap();
        extended += usize::from(report.profile.extended_root);
        ids.extend(report.factor_ids);
        general.update(&g, &v, &[]).unwrap();
        let d = max_diff(&fast.calculate_estimate(), &general.calculate_estimate());
        prop_assert!(d < 1e-9, "after step {t}: paths differ by {d}");
    }
    // Removing a factor from the middle re-eliminates by the general path, from the boundaries
    // the fast path's split cliques keep: the answer must still be batch's without it.
    let middle = all.len() / 2;
    fast.update(&FactorGraph::new(), &Values::new(), &[ids[middle]])
        .unwrap();
    all.remove(middle);
    let mut graph = FactorGraph::new();
    all.into_iter()
        .for_each(|f: Arc<dyn Factor>| graph.add_shared(f));
    let one_step = one_batch_step(&graph, &fast.linearization_point());
    let d = max_diff(&fast.calculate_estimate(), &one_step);
    prop_assert!(d < 1e-9, "the fast path differs from batch by {d}");
    Ok(extended)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn the_fast_path_equals_the_general_path_and_batch(
        k_min in 2u64..8,
        span in 2u64..24,
        global in any::<bool>(),
        steps in 20u64..80,
        per_update in prop::collection::vec(1u64..4, 1..4),
        seed in 0u64..1000,
        amd in any::<bool>(),
    ) {
        // AMD orders the root without regard to time, as a general graph's would be.
        let ordering = if amd { TopOrdering::Amd } else { TopOrdering::Insertion };
        random_windows((k_min, k_min + span), global, steps, &per_update, seed, ordering)?;
    }
}

#[test]
fn a_disconnected_variable_or_tree_takes_the_general_path() {
    // A step adding only a variable of its own (a prior, as the tracker's sensor pose between
    // contacts) must not be folded into the window's root, nor a second tree beside it.
    let (mut fast, mut general) = (solver(true), solver(false));
    let noise = NoiseModel::diagonal(&[0.01, 0.01, 0.005]).unwrap();
    for t in 0..60 {
        for isam in [&mut fast, &mut general] {
            let (g, v) = step(t, (3, 20), false, 3);
            isam.update(&g, &v, &[]).unwrap();
            let (mut g, mut v) = (FactorGraph::new(), Values::new());
            let lone = Key::symbol('l', t);
            v.insert(lone, Pose2::new(1.0, 2.0, 0.1 * t as f64));
            g.add(PriorFactor::new(lone, Pose2::new(1.0, 2.0, 0.0), noise.clone()).unwrap());
            // Singletons on even steps, linked to the previous on odd ones.
            if t % 2 == 1 {
                let z = Pose2::new(0.0, 0.0, 0.1);
                let previous = Key::symbol('l', t - 1);
                g.add(BetweenFactor::new(previous, lone, z, noise.clone()).unwrap());
            }
            isam.update(&g, &v, &[]).unwrap();
        }
        let d = max_diff(&fast.calculate_estimate(), &general.calculate_estimate());
        assert!(d < 1e-9, "step {t}: paths differ by {d}");
    }
}

#[test]
fn random_windows_take_the_fast_path() {
    // One update per step over a long enough window: the property above is not vacuous.
    let extended = random_windows((3, 20), true, 80, &[1], 1, TopOrdering::Insertion).unwrap();
    assert!(extended > 40, "fast path on {extended} updates");
}
