//! Leaf marginalisation (`Isam2::marginalize_leaves`) on windowed time series, the fixed lag's
//! graph shape: each step's factors reach back over a window. On a linear system it is exact —
//! the kept variables' estimates equal the full graph's batch solution, drops or not — and it
//! re-eliminates nothing.

use touchtrack_graph::{
    FactorGraph, GaussNewton, GaussNewtonParams, Isam2, Isam2Params, Key, NoiseModel, Optimizer,
    PriorFactor, TopOrdering, Values, Variable, Vector, VectorBetweenFactor,
};

/// Step `t`'s factors and value (2-vectors): a weak absolute prior, a between to `t − 1` and
/// betweens to `t − k` for `k` in 3..7 (a window with a gap, as the tactile one).
fn step(t: u64) -> (FactorGraph, Values) {
    let x = |i: u64| Key::symbol('x', i);
    let v2 = |a: f64, b: f64| Vector::from_vec(vec![a, b]);
    let truth = |i: u64| v2(0.1 * i as f64, (0.05 * i as f64).sin());
    let wiggle = |i: u64, j: u64| (((i * 31 + j * 17) % 13) as f64 - 6.0) * 1e-2;
    let mut g = FactorGraph::new();
    let mut v = Values::new();
    v.insert(x(t), Variable::Vector(truth(t) + v2(0.3, -0.2)));
    let prior = truth(t) + v2(wiggle(t, 0), wiggle(0, t));
    let weak = NoiseModel::diagonal(&[0.5, 0.8]).unwrap();
    g.add(PriorFactor::new(x(t), Variable::Vector(prior), weak).unwrap());
    let reach = |k: u64| {
        let z = truth(t) - truth(t - k) + v2(wiggle(t, k), wiggle(k, t));
        let noise = NoiseModel::diagonal(&[0.02 * k as f64, 0.03]).unwrap();
        VectorBetweenFactor::new(x(t - k), x(t), z.as_slice().to_vec(), noise).unwrap()
    };
    for k in [1, 3, 4, 5, 6] {
        if k <= t {
            g.add(reach(k));
        }
    }
    (g, v)
}

fn batch(graph: &FactorGraph, initial: &Values) -> Values {
    GaussNewton::new(GaussNewtonParams {
        max_iterations: 3,
        relative_tolerance: 0.0,
        absolute_tolerance: 0.0,
    })
    .optimize(graph, initial)
    .unwrap()
    .values
}

fn run(extend_root: bool) {
    let params = Isam2Params {
        wildfire_threshold: 0.0,
        ordering: TopOrdering::Insertion,
        extend_root,
        ..Default::default()
    };
    let mut isam = Isam2::new(params);
    let (mut all, mut initial) = (FactorGraph::new(), Values::new());
    let (lag, block) = (20u64, 5u64);
    let mut asked: Vec<Key> = Vec::new();
    let mut next = 0u64;
    let mut dropped = 0;
    for t in 0..120u64 {
        let (mut g, v) = step(t);
        // Now and then a factor back to an old kept variable: re-eliminations then reach
        // below the newest cliques, where the removed subtrees' boundaries hang.
        let far = t.saturating_sub(14 + t % 9);
        if t % 3 == 0 && t > 25 && isam.contains(Key::symbol('x', far)) {
            let noise = NoiseModel::diagonal(&[0.1, 0.1]).unwrap();
            let z = vec![0.1 * (t - far) as f64, 0.0];
            g.add(
                VectorBetweenFactor::new(Key::symbol('x', far), Key::symbol('x', t), z, noise)
                    .unwrap(),
            );
        }
        for f in g.factors() {
            all.add_shared(f.clone());
        }
        for (k, x) in v.iter() {
            initial.insert(k, x.clone());
        }
        isam.update(&g, &v, &[]).unwrap();
        if t >= next + lag + block {
            asked.extend((next..next + block).map(|i| Key::symbol('x', i)));
            next += block;
            let before = isam.calculate_estimate();
            let gone = isam.marginalize_leaves(&asked).unwrap();
            asked.retain(|k| !gone.contains(k));
            dropped += gone.len();
            // Nothing kept moves, and nothing is re-eliminated to get there.
            let after = isam.calculate_estimate();
            assert_eq!(after.len(), before.len() - gone.len());
            for (k, x) in after.iter() {
                assert_eq!(Some(x), before.get(k), "{k} moved");
            }
            assert!(
                asked.len() <= 2 * block as usize,
                "{} keys wait",
                asked.len()
            );
        }
        // Exact: the kept variables as the whole graph's solution has them.
        let full = batch(&all, &initial);
        for (k, x) in isam.calculate_estimate().iter() {
            let (a, b) = (
                x.as_vector().unwrap(),
                full.get(k).unwrap().as_vector().unwrap(),
            );
            assert!((a - b).abs().max() < 1e-8, "step {t}, {k}: {a} against {b}");
        }
        // The containers evaluate as the tree holds them: batch on what the solver keeps.
        if t % 5 == 4 {
            let kept = batch(&isam.factor_graph(), &isam.calculate_estimate());
            for (k, x) in kept.iter() {
                let a = isam.estimate(k).unwrap();
                let d = (x.as_vector().unwrap() - a.as_vector().unwrap())
                    .abs()
                    .max();
                assert!(d < 1e-8, "step {t}, {k}: {d}");
            }
        }
    }
    assert!(dropped >= 80, "dropped {dropped}");
    assert!(
        isam.num_variables() <= (lag + 3 * block) as usize,
        "{} variables, {} waiting",
        isam.num_variables(),
        asked.len()
    );
    // The factors on dropped variables are gone.
    for (_, f) in isam.factors() {
        assert!(f.keys().iter().all(|&k| isam.contains(k)));
    }
}

#[test]
fn dropping_leaves_is_exact_on_the_general_path() {
    run(false);
}

#[test]
fn dropping_leaves_is_exact_with_the_fast_path() {
    run(true);
}

#[test]
fn an_unknown_key_is_refused_and_a_non_leaf_stays() {
    let mut isam = Isam2::new(Isam2Params {
        ordering: TopOrdering::Insertion,
        ..Default::default()
    });
    for t in 0..12 {
        let (g, v) = step(t);
        isam.update(&g, &v, &[]).unwrap();
    }
    let before = isam.calculate_estimate();
    // An unknown key: an error, and nothing dropped.
    assert!(isam
        .marginalize_leaves(&[Key::symbol('x', 0), Key::symbol('y', 3)])
        .is_err());
    assert_eq!(isam.calculate_estimate(), before);
    // The newest variable sits in the root with older ones: asked alone, it stays.
    let newest = Key::symbol('x', 11);
    assert!(isam.marginalize_leaves(&[newest]).unwrap().is_empty());
    assert!(isam.contains(newest));
    assert_eq!(isam.calculate_estimate(), before);
}
