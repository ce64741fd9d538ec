//! Batch optimisers: correctness on synthetic graphs, bad input, and the public benchmark
//! graphs against GTSAM 4.3.0's Levenberg-Marquardt errors (shipped in `tests/data`).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use touchtrack_geometry::Pose2;
use touchtrack_graph::g2o::G2oGraph;
use touchtrack_graph::synthetic::{pose_graph, PoseGraphSpec};
use touchtrack_graph::{
    BetweenFactor, Factor, FactorGraph, GaussNewton, GraphError, Key, LevenbergMarquardt, Matrix,
    NoiseModel, Optimizer, PriorFactor, RobustKernel, Values, Variable,
};

#[test]
fn gauss_newton_and_lm_agree_and_beat_dead_reckoning() {
    for seed in 0..5 {
        let p = pose_graph(&PoseGraphSpec {
            poses: 300,
            seed,
            ..Default::default()
        })
        .unwrap();
        let gn = GaussNewton::default()
            .optimize(&p.graph, &p.initial)
            .unwrap();
        let lm = LevenbergMarquardt::default()
            .optimize(&p.graph, &p.initial)
            .unwrap();
        assert!(gn.final_error < gn.initial_error);
        assert!(
            (gn.final_error - lm.final_error).abs() <= 1e-3 * gn.final_error.max(1.0),
            "seed {seed}: {} vs {}",
            gn.final_error,
            lm.final_error
        );
        // At the optimum the error is about half the number of residual dimensions minus unknowns.
        let dof = (p.graph.len() * 3) as f64 - (300 * 3) as f64;
        assert!(lm.final_error < dof, "seed {seed}: {}", lm.final_error);
        assert!(
            (p.graph.error(&lm.values).unwrap() - lm.final_error).abs() < 1e-9 * lm.final_error
        );
    }
}

#[test]
fn solves_exactly_consistent_graph() {
    // Measurements consistent with a known answer → zero error at the answer.
    let truth = [
        Pose2::new(0.0, 0.0, 0.0),
        Pose2::new(1.0, 0.5, 0.3),
        Pose2::new(2.0, -0.4, 3.0),
        Pose2::new(0.5, 1.5, -3.1),
    ];
    let mut g = FactorGraph::new();
    let n = NoiseModel::isotropic(3, 0.1).unwrap();
    g.add(PriorFactor::new(Key(0), truth[0], n.clone()).unwrap());
    for i in 0..4 {
        for j in (i + 1)..4 {
            g.add(
                BetweenFactor::new(
                    Key(i as u64),
                    Key(j as u64),
                    truth[i].between(&truth[j]),
                    n.clone(),
                )
                .unwrap(),
            );
        }
    }
    let mut init = Values::new();
    for (i, t) in truth.iter().enumerate() {
        init.insert(
            Key(i as u64),
            t.retract(&touchtrack_geometry::Vector3::new(0.2, -0.1, 0.3)),
        );
    }
    let r = GaussNewton::default().optimize(&g, &init).unwrap();
    assert!(r.final_error < 1e-12, "{}", r.final_error);
    for (i, t) in truth.iter().enumerate() {
        assert!(t.local(&r.values.pose2(Key(i as u64)).unwrap()).abs().max() < 1e-6);
    }
}

#[test]
fn robust_kernel_rejects_an_outlier() {
    let p = pose_graph(&PoseGraphSpec {
        poses: 100,
        loop_closure_probability: 0.0,
        seed: 3,
        ..Default::default()
    })
    .unwrap();
    let mut g = p.graph.clone();
    let noise = NoiseModel::diagonal(&[0.05, 0.05, 0.01])
        .unwrap()
        .with_robust(RobustKernel::Cauchy(1.0));
    // A wrong loop closure between 10 and 60.
    g.add(BetweenFactor::new(Key(10), Key(60), Pose2::new(0.0, 0.0, 0.0), noise).unwrap());
    let r = LevenbergMarquardt::default()
        .optimize(&g, &p.initial)
        .unwrap();
    let plain = LevenbergMarquardt::default()
        .optimize(&p.graph, &p.initial)
        .unwrap();
    let d = r
        .values
        .pose2(Key(60))
        .unwrap()
        .local(&plain.values.pose2(Key(60)).unwrap());
    assert!(d.norm() < 0.5, "outlier pulled pose 60 by {d:?}");
}

#[test]
fn free_gauge_is_a_clear_error() {
    let p = pose_graph(&PoseGraphSpec {
        poses: 20,
        seed: 1,
        ..Default::default()
    })
    .unwrap();
    let mut g = FactorGraph::new();
    for f in p.graph.factors().iter().skip(1) {
        g.add_shared(Arc::clone(f));
    }
    for opt in [
        &GaussNewton::default() as &dyn Optimizer,
        &LevenbergMarquardt::default(),
    ] {
        let e = opt.optimize(&g, &p.initial).unwrap_err();
        assert!(matches!(e, GraphError::FreeGauge { .. }), "{e}");
        assert!(e.to_string().contains("prior"), "{e}");
    }
}

/// A factor that claims to anchor the gauge but constrains only x: the system is singular.
#[derive(Debug)]
struct XOnly {
    keys: [Key; 1],
    noise: NoiseModel,
}
impl Factor for XOnly {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn noise(&self) -> &NoiseModel {
        &self.noise
    }
    fn evaluate(
        &self,
        vars: &[&Variable],
        r: &mut [f64],
        j: Option<&mut [Matrix]>,
    ) -> Result<(), GraphError> {
        r[0] = vars[0].as_pose2().unwrap().x;
        if let Some(j) = j {
            j[0].fill(0.0);
            j[0][(0, 0)] = 1.0;
        }
        Ok(())
    }
}

#[test]
fn indeterminate_system_names_a_variable() {
    let mut g = FactorGraph::new();
    g.add(XOnly {
        keys: [Key(7)],
        noise: NoiseModel::isotropic(1, 1.0).unwrap(),
    });
    let mut v = Values::new();
    v.insert(Key(7), Pose2::new(1.0, 2.0, 0.3));
    let e = GaussNewton::default().optimize(&g, &v).unwrap_err();
    assert!(
        matches!(e, GraphError::IndeterminateSystem { key: Key(7) }),
        "{e}"
    );
}

#[test]
fn bad_values_are_clear_errors() {
    let p = pose_graph(&PoseGraphSpec {
        poses: 10,
        seed: 1,
        ..Default::default()
    })
    .unwrap();
    let mut v = p.initial.clone();
    v.insert(
        Key(4),
        Pose2 {
            x: f64::NAN,
            y: 0.0,
            theta: 0.0,
        },
    );
    let e = LevenbergMarquardt::default()
        .optimize(&p.graph, &v)
        .unwrap_err()
        .to_string();
    assert!(e.contains("non-finite") && e.contains('4'), "{e}");
    let mut v = p.initial.clone();
    v.remove(Key(9));
    let e = LevenbergMarquardt::default()
        .optimize(&p.graph, &v)
        .unwrap_err();
    assert!(
        matches!(e, GraphError::MissingVariable { key: Key(9), .. }),
        "{e}"
    );
    let mut v = p.initial.clone();
    v.insert(Key(99), Pose2::identity());
    let e = LevenbergMarquardt::default()
        .optimize(&p.graph, &v)
        .unwrap_err();
    assert!(
        matches!(e, GraphError::UnconstrainedVariable { key: Key(99) }),
        "{e}"
    );
    let e = LevenbergMarquardt::default()
        .optimize(&FactorGraph::new(), &v)
        .unwrap_err();
    assert!(matches!(e, GraphError::EmptyGraph));
}

/// A public graph shipped with the tests (`tests/data`, copied from the benchmark set).
fn public_g2o(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// GTSAM 4.3.0 LM final errors from the files' initial values with a σ = 1e-6 prior on pose 0.
const GTSAM_LM: &[(&str, f64)] = &[
    ("intel.g2o", 22.502117),
    ("CSAIL.g2o", 20.275442),
    ("MIT.g2o", 385.119492),
    ("city10000.g2o", 255.993725),
    ("manhattan.g2o", 1774.520535),
];

#[test]
fn public_graphs_match_gtsam_lm() {
    for &(name, reference) in GTSAM_LM {
        let path = public_g2o(name);
        let g2o = G2oGraph::read(&path).unwrap();
        let (mut graph, values) = g2o.to_factor_graph().unwrap();
        let (&first, &pose) = g2o.vertices.iter().next().unwrap();
        graph.add(
            PriorFactor::new(Key(first), pose, NoiseModel::isotropic(3, 1e-6).unwrap()).unwrap(),
        );
        let r = LevenbergMarquardt::default()
            .optimize(&graph, &values)
            .unwrap();
        assert!(
            r.final_error <= reference * 1.001,
            "{name}: {} vs GTSAM {reference}",
            r.final_error
        );
        assert!(
            r.final_error >= reference * 0.99,
            "{name}: suspiciously low {}",
            r.final_error
        );
    }
}
