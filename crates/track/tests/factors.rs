//! Every tracking factor: golden values and analytic Jacobians against central differences,
//! near θ = 0 and θ = ±π.

use proptest::prelude::*;
use std::f64::consts::PI;
use std::sync::Arc;
use touchtrack_geometry::{Pose2, SdfGrid, Shape, Vector3};
use touchtrack_graph::numerical::max_jacobian_error;
use touchtrack_graph::{Factor, NoiseModel, Variable};
use touchtrack_track::{QuasiStaticFactor, SdfFactor, TactileMeasurement, TactileRelativeFactor};

#[test]
fn quasi_static_golden_value() {
    // docs/design.md §6: c² = 1, contact point = sensor origin.
    let f = QuasiStaticFactor::new(1, 1.0, NoiseModel::isotropic(3, 1.0).unwrap()).unwrap();
    let (r, _) = f.error(
        &Pose2::new(1.0, 1.0, PI / 2.0),
        &Pose2::new(0.0, 0.0, 0.0),
        &Pose2::new(2.0, 2.0, PI / 4.0),
        &Pose2::new(3.0, 3.0, PI / 2.0),
    );
    // The spec's printed golden value (its last component is π/2 to 6 digits).
    #[allow(clippy::approx_constant)]
    let want = [2.712389, -6.712389, 1.570796];
    for k in 0..3 {
        assert!(
            (r[k] - want[k]).abs() < 1e-6,
            "component {k}: {} vs {}",
            r[k],
            want[k]
        );
    }
}

fn angle() -> impl Strategy<Value = f64> {
    prop_oneof![
        -3.1..3.1f64,
        -1e-4..1e-4f64,
        (PI - 1e-3)..(PI - 1e-5),
        (-PI + 1e-5)..(-PI + 1e-3)
    ]
}

fn pose(scale: f64) -> impl Strategy<Value = Pose2> {
    (-scale..scale, -scale..scale, angle()).prop_map(|(x, y, t)| Pose2::new(x, y, t))
}

fn vars(p: &[Pose2]) -> Vec<Variable> {
    p.iter().map(|x| Variable::Pose2(*x)).collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn quasi_static_jacobians(a in pose(0.3), step in (-0.02..0.02f64, -0.02..0.02f64, -0.05..0.05f64), e0 in pose(0.3), de in (-0.02..0.02f64, -0.02..0.02f64, -0.05..0.05f64), c2 in 0.001..0.05f64) {
        let b = a.retract(&Vector3::new(step.0, step.1, step.2));
        let e1 = e0.retract(&Vector3::new(de.0, de.1, de.2));
        let f = QuasiStaticFactor::new(3, c2, NoiseModel::isotropic(3, 1e-3).unwrap()).unwrap();
        let v = vars(&[a, b, e0, e1]);
        let refs: Vec<&Variable> = v.iter().collect();
        let e = max_jacobian_error(&f, &refs, 1e-7).unwrap();
        prop_assert!(e < 1e-6, "QS Jacobian error {e}");
    }

    #[test]
    fn tactile_rotation_jacobians(p in prop::collection::vec(pose(1.0), 4), meas in -0.5..0.5f64) {
        let pred = TactileRelativeFactor::predict(&p[0], &p[1], &p[2], &p[3]);
        let f = TactileRelativeFactor::new(2, 30, TactileMeasurement::Rotation(pred.theta + meas), NoiseModel::isotropic(1, 1e-2).unwrap()).unwrap();
        let v = vars(&p);
        let refs: Vec<&Variable> = v.iter().collect();
        prop_assert!(max_jacobian_error(&f, &refs, 1e-7).unwrap() < 1e-6);
    }

    #[test]
    fn tactile_full_jacobians(p in prop::collection::vec(pose(1.0), 4), d in (-0.1..0.1f64, -0.1..0.1f64, -0.3..0.3f64)) {
        let pred = TactileRelativeFactor::predict(&p[0], &p[1], &p[2], &p[3]);
        let f = TactileRelativeFactor::new(0, 12, TactileMeasurement::Full(pred.retract(&Vector3::new(d.0, d.1, d.2))), NoiseModel::diagonal(&[1.0, 1.0, 1e-2]).unwrap()).unwrap();
        let v = vars(&p);
        let refs: Vec<&Variable> = v.iter().collect();
        let e = max_jacobian_error(&f, &refs, 1e-7).unwrap();
        prop_assert!(e < 1e-5, "tactile full Jacobian error {e}");
    }

    #[test]
    fn sdf_jacobians(o in pose(0.2), dist in 0.03..0.2f64, ang in -3.1..3.1f64, yaw in angle(), which in 0usize..3) {
        let shape = [Shape::PAPER_DISC, Shape::PAPER_RECT, Shape::PAPER_ELLIP][which];
        // A sensor near the surface, away from the rectangle's medial axis kinks.
        let p = o.transform_from(&touchtrack_geometry::Vector2::new(dist * ang.cos(), dist * ang.sin()));
        let e = Pose2::new(p[0], p[1], yaw);
        let f = SdfFactor::new(4, Arc::new(shape), 0.0, NoiseModel::isotropic(1, 1e-2).unwrap()).unwrap();
        let v = vars(&[o, e]);
        let refs: Vec<&Variable> = v.iter().collect();
        let local = o.transform_to(&p);
        let h = shape.half_extents();
        prop_assume!((local[0].abs() - h[0]).abs() > 1e-4 && (local[1].abs() - h[1]).abs() > 1e-4);
        prop_assume!(!(matches!(shape, Shape::Rect { .. }) && (local[0].abs() - h[0] - (local[1].abs() - h[1])).abs() < 1e-4));
        prop_assert!(max_jacobian_error(&f, &refs, 1e-7).unwrap() < 1e-5);
    }
}

#[test]
fn sdf_factor_on_a_grid_matches_the_exact_shape() {
    let shape = Shape::PAPER_ELLIP;
    let grid = SdfGrid::from_shape(&shape, 0.001, 0.03).unwrap();
    let o = Pose2::new(0.1, -0.05, 0.7);
    let p = o.transform_from(&touchtrack_geometry::Vector2::new(0.1, 0.03));
    let e = Pose2::new(p[0], p[1], 2.0);
    let n = NoiseModel::isotropic(1, 1e-2).unwrap();
    let exact = SdfFactor::new(0, Arc::new(shape), 0.002, n.clone()).unwrap();
    let sampled = SdfFactor::new(0, Arc::new(grid), 0.002, n).unwrap();
    let v = vars(&[o, e]);
    let refs: Vec<&Variable> = v.iter().collect();
    let (mut r1, mut r2) = ([0.0], [0.0]);
    exact.evaluate(&refs, &mut r1, None).unwrap();
    sampled.evaluate(&refs, &mut r2, None).unwrap();
    assert!((r1[0] - r2[0]).abs() < 5e-4, "{} vs {}", r1[0], r2[0]);
    assert!(max_jacobian_error(&sampled, &refs, 1e-7).unwrap() < 1e-4);
}

#[test]
fn factors_reject_bad_construction() {
    let n3 = NoiseModel::isotropic(3, 1.0).unwrap();
    let n1 = NoiseModel::isotropic(1, 1.0).unwrap();
    assert!(QuasiStaticFactor::new(0, 1.0, n3.clone()).is_err());
    assert!(QuasiStaticFactor::new(1, -1.0, n3.clone()).is_err());
    assert!(
        TactileRelativeFactor::new(0, 1, TactileMeasurement::Rotation(f64::NAN), n1.clone())
            .is_err()
    );
    assert!(TactileRelativeFactor::new(0, 1, TactileMeasurement::Rotation(0.1), n3).is_err());
    assert!(SdfFactor::new(0, Arc::new(Shape::PAPER_DISC), f64::INFINITY, n1).is_err());
}
