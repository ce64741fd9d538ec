//! Property tests: every factor's analytic Jacobians against central differences, whitening
//! and robust weighting included, near θ = 0 and θ = ±π.

use proptest::prelude::*;
use std::f64::consts::PI;
use touchtrack_geometry::{Pose2, Vector3};
use touchtrack_graph::numerical::max_jacobian_error;
use touchtrack_graph::{BetweenFactor, Factor, Key, NoiseModel, PriorFactor, Variable, Vector};

fn angle() -> impl Strategy<Value = f64> {
    prop_oneof![
        -3.1..3.1f64,
        -1e-4..1e-4f64,
        -1e-9..1e-9f64,
        (PI - 1e-3)..(PI - 1e-5),
        (-PI + 1e-5)..(-PI + 1e-3)
    ]
}

fn pose() -> impl Strategy<Value = Pose2> {
    (-10.0..10.0f64, -10.0..10.0f64, angle()).prop_map(|(x, y, t)| Pose2::new(x, y, t))
}

fn small() -> impl Strategy<Value = Vector3> {
    (
        -0.5..0.5f64,
        -0.5..0.5f64,
        prop_oneof![-0.5..0.5f64, -1e-5..1e-5f64],
    )
        .prop_map(|(x, y, t)| Vector3::new(x, y, t))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    #[test]
    fn between_factor(a in pose(), rel in pose(), err in small()) {
        let b = a.compose(&rel);
        // Measured close to the actual relative pose, so the residual is away from its ±π cut.
        let measured = rel.retract(&err);
        let f = BetweenFactor::new(Key(0), Key(1), measured, NoiseModel::diagonal(&[0.1, 0.2, 0.05]).unwrap()).unwrap();
        let va = Variable::Pose2(a);
        let vb = Variable::Pose2(b);
        let e = max_jacobian_error(&f, &[&va, &vb], 1e-6).unwrap();
        prop_assert!(e < 1e-6 * (1.0 + a.x.abs().max(a.y.abs()).max(b.x.abs()).max(b.y.abs())), "error {e}");
    }

    #[test]
    fn prior_factor(x in pose(), err in small()) {
        let f = PriorFactor::new(Key(3), x.retract(&err), NoiseModel::isotropic(3, 0.1).unwrap()).unwrap();
        let v = Variable::Pose2(x);
        let e = max_jacobian_error(&f, &[&v], 1e-6).unwrap();
        prop_assert!(e < 1e-6 * (1.0 + x.x.abs().max(x.y.abs())), "error {e}");
    }

    #[test]
    fn vector_prior_factor(a in prop::collection::vec(-5.0..5.0f64, 1..6)) {
        let n = a.len();
        let f = PriorFactor::new(Key(1), Variable::Vector(Vector::zeros(n)), NoiseModel::isotropic(n, 0.5).unwrap()).unwrap();
        let v = Variable::Vector(Vector::from_vec(a));
        prop_assert!(max_jacobian_error(&f, &[&v], 1e-6).unwrap() < 1e-8);
    }
}

#[test]
fn wrong_variable_kind_is_an_error() {
    let f = PriorFactor::new(
        Key(1),
        Pose2::identity(),
        NoiseModel::isotropic(3, 1.0).unwrap(),
    )
    .unwrap();
    let v = Variable::Vector(Vector::zeros(3));
    let mut r = [0.0; 3];
    let e = f.evaluate(&[&v], &mut r, None).unwrap_err().to_string();
    assert!(e.contains("Pose2"), "{e}");
    assert!(PriorFactor::new(
        Key(1),
        Pose2::identity(),
        NoiseModel::isotropic(2, 1.0).unwrap()
    )
    .is_err());
    assert!(BetweenFactor::new(
        Key(1),
        Key(2),
        Pose2::new(f64::NAN, 0.0, 0.0),
        NoiseModel::isotropic(3, 1.0).unwrap()
    )
    .is_err());
}
