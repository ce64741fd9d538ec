//! Fixed-lag smoothing: bounded window, flat slot usage, estimate close to full smoothing.

use std::sync::Arc;
use touchtrack_graph::synthetic::{pose_graph, PoseGraphSpec};
use touchtrack_graph::{Factor, FactorGraph, FixedLagSmoother, Isam2, Isam2Params, Key, Values};

#[test]
fn window_and_memory_stay_bounded_and_estimate_tracks_full_smoother() {
    let n = 600;
    let lag = 40usize;
    let p = pose_graph(&PoseGraphSpec {
        poses: n,
        loop_closure_probability: 0.3,
        max_loop_span: lag - 2,
        seed: 4,
        sigma_translation: 0.001,
        sigma_rotation: 0.0001,
    })
    .unwrap();
    let mut by_pose: Vec<Vec<Arc<dyn Factor>>> = vec![Vec::new(); n];
    for f in p.graph.factors() {
        by_pose[f.keys().iter().map(|k| k.0).max().unwrap() as usize].push(Arc::clone(f));
    }
    let params = Isam2Params {
        relinearize_threshold: 0.001,
        relinearize_skip: 1,
        wildfire_threshold: 0.0,
        ..Default::default()
    };
    let mut smoother = FixedLagSmoother::new(lag as f64, params.clone()).unwrap();
    let mut full = Isam2::new(params);
    let mut capacity_at = Vec::new();
    let mut worst: f64 = 0.0;
    for (k, fs) in by_pose.iter().enumerate() {
        let mut g = FactorGraph::new();
        fs.iter().for_each(|f| g.add_shared(Arc::clone(f)));
        let mut v = Values::new();
        v.insert(Key(k as u64), p.initial.get(Key(k as u64)).unwrap().clone());
        let r = smoother
            .update(&g, &v, &[(Key(k as u64), k as f64)])
            .unwrap();
        full.update(&g, &v, &[]).unwrap();
        assert!(
            smoother.isam().num_variables() <= lag + 1,
            "window grew to {}",
            smoother.isam().num_variables()
        );
        if k > lag {
            assert_eq!(r.marginalized, vec![Key((k - lag - 1) as u64)]);
            let a = smoother.estimate(Key(k as u64)).unwrap();
            let b = full.estimate(Key(k as u64)).unwrap();
            let d = a
                .as_pose2()
                .unwrap()
                .local(b.as_pose2().unwrap())
                .abs()
                .max();
            worst = worst.max(d);
        }
        if k == 300 || k == n - 1 {
            capacity_at.push(smoother.isam().capacity());
        }
    }
    // With small noise linearisation errors vanish, so marginalisation must reproduce full
    // smoothing of the newest pose (loop closures stay inside the window).
    assert!(
        worst < 1e-4,
        "fixed-lag estimate drifted {worst} from the full smoother"
    );
    let (a, b) = (capacity_at[0], capacity_at[1]);
    assert!(
        b.0 <= a.0 + 2 && b.1 <= a.1 + 8 && b.2 <= a.2 + 8,
        "slots grew: {a:?} → {b:?}"
    );
}

#[test]
fn every_new_variable_needs_a_timestamp() {
    let mut s = FixedLagSmoother::new(10.0, Isam2Params::default()).unwrap();
    let mut v = Values::new();
    v.insert(Key(0), touchtrack_geometry::Pose2::identity());
    assert!(s.update(&FactorGraph::new(), &v, &[]).is_err());
    assert!(s
        .update(&FactorGraph::new(), &v, &[(Key(0), f64::NAN)])
        .is_err());
    assert!(FixedLagSmoother::new(-1.0, Isam2Params::default()).is_err());
}
