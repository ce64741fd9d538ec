//! Property tests: SE(2) Exp/Log and every Jacobian against central differences, including the
//! small-angle branches (|θ| < 1e-4) and headings near ±π.

use proptest::prelude::*;
use std::f64::consts::PI;
use touchtrack_geometry::{wrap_angle, Matrix3, Pose2, Vector2, Vector3};

const H: f64 = 1e-6;

fn angle() -> impl Strategy<Value = f64> {
    prop_oneof![
        -3.1..3.1f64,
        -1e-4..1e-4f64,
        -1e-8..1e-8f64,
        (PI - 1e-3)..PI,
        -PI..(-PI + 1e-3),
        Just(0.0),
        Just(PI),
    ]
}

fn pose() -> impl Strategy<Value = Pose2> {
    (-5.0..5.0f64, -5.0..5.0f64, angle()).prop_map(|(x, y, t)| Pose2::new(x, y, t))
}

fn tangent() -> impl Strategy<Value = Vector3> {
    (-2.0..2.0f64, -2.0..2.0f64, angle()).prop_map(|(x, y, t)| Vector3::new(x, y, t))
}

fn unit(k: usize) -> Vector3 {
    let mut v = Vector3::zeros();
    v[k] = 1.0;
    v
}

/// Numerical Jacobian of a pose-valued function of a pose (right perturbations on both sides).
fn num_pose_jacobian(f: impl Fn(&Pose2) -> Pose2, x: &Pose2) -> Matrix3 {
    let fx = f(x);
    let mut j = Matrix3::zeros();
    for k in 0..3 {
        let p = fx.local(&f(&x.retract(&(unit(k) * H))));
        let m = fx.local(&f(&x.retract(&(unit(k) * -H))));
        j.set_column(k, &((p - m) / (2.0 * H)));
    }
    j
}

fn close(a: &Matrix3, b: &Matrix3, tol: f64) -> bool {
    (a - b).abs().max() <= tol * (1.0 + b.abs().max())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn exp_log_round_trip(xi in tangent()) {
        prop_assume!(xi[2].abs() < PI);
        let back = Pose2::exp(&xi).log();
        prop_assert!((back - xi).abs().max() < 1e-9, "{xi:?} → {back:?}");
    }

    #[test]
    fn log_exp_round_trip(p in pose()) {
        let back = Pose2::exp(&p.log());
        prop_assert!(p.local(&back).abs().max() < 1e-9);
        prop_assert!((wrap_angle(back.theta - p.theta)).abs() < 1e-12);
    }

    #[test]
    fn group_axioms(a in pose(), b in pose()) {
        let id = a.compose(&a.inverse());
        prop_assert!(id.to_vector().abs().max() < 1e-9);
        let d = a.between(&b);
        prop_assert!(a.compose(&d).local(&b).abs().max() < 1e-9);
    }

    #[test]
    fn compose_jacobians(a in pose(), b in pose()) {
        let (_, ja, jb) = a.compose_with_jacobians(&b);
        prop_assert!(close(&ja, &num_pose_jacobian(|x| x.compose(&b), &a), 1e-6));
        prop_assert!(close(&jb, &num_pose_jacobian(|x| a.compose(x), &b), 1e-6));
    }

    #[test]
    fn between_jacobians(a in pose(), b in pose()) {
        let (_, ja, jb) = a.between_with_jacobians(&b);
        prop_assert!(close(&ja, &num_pose_jacobian(|x| x.between(&b), &a), 1e-6));
        prop_assert!(close(&jb, &num_pose_jacobian(|x| a.between(x), &b), 1e-6));
    }

    #[test]
    fn inverse_jacobian(a in pose()) {
        let (_, j) = a.inverse_with_jacobian();
        prop_assert!(close(&j, &num_pose_jacobian(|x| x.inverse(), &a), 1e-6));
    }

    #[test]
    fn exp_jacobian(xi in tangent()) {
        let j = Pose2::exp_jacobian(&xi);
        let e = Pose2::exp(&xi);
        let mut num = Matrix3::zeros();
        for k in 0..3 {
            let p = e.local(&Pose2::exp(&(xi + unit(k) * H)));
            let m = e.local(&Pose2::exp(&(xi - unit(k) * H)));
            num.set_column(k, &((p - m) / (2.0 * H)));
        }
        prop_assert!(close(&j, &num, 1e-6), "xi {xi:?}\n{j}\n{num}");
    }

    #[test]
    fn log_jacobian(p in pose()) {
        // Keep the perturbed heading on the same side of the ±π cut.
        prop_assume!(p.theta.abs() < PI - 1e-5);
        let xi = p.log();
        let j = Pose2::log_jacobian(&xi);
        let mut num = Matrix3::zeros();
        for k in 0..3 {
            let a = p.retract(&(unit(k) * H)).log();
            let b = p.retract(&(unit(k) * -H)).log();
            num.set_column(k, &((a - b) / (2.0 * H)));
        }
        prop_assert!(close(&j, &num, 1e-6), "p {p:?}\n{j}\n{num}");
    }

    #[test]
    fn local_jacobians(a in pose(), b in pose()) {
        let (xi, ja, jb) = a.local_with_jacobians(&b);
        prop_assume!(xi[2].abs() < PI - 1e-5);
        let mut na = Matrix3::zeros();
        let mut nb = Matrix3::zeros();
        for k in 0..3 {
            let d = unit(k) * H;
            na.set_column(k, &((a.retract(&d).local(&b) - a.retract(&-d).local(&b)) / (2.0 * H)));
            nb.set_column(k, &((a.local(&b.retract(&d)) - a.local(&b.retract(&-d))) / (2.0 * H)));
        }
        prop_assert!(close(&ja, &na, 1e-6), "\n{ja}\n{na}");
        prop_assert!(close(&jb, &nb, 1e-6), "\n{jb}\n{nb}");
    }

    #[test]
    fn point_action_jacobians(a in pose(), px in -3.0..3.0f64, py in -3.0..3.0f64) {
        let p = Vector2::new(px, py);
        for inverse in [false, true] {
            let f = |x: &Pose2, q: &Vector2| if inverse { x.transform_to(q) } else { x.transform_from(q) };
            let (_, jx, jp) = if inverse { a.transform_to_with_jacobians(&p) } else { a.transform_from_with_jacobians(&p) };
            for k in 0..3 {
                let d = unit(k) * H;
                let num = (f(&a.retract(&d), &p) - f(&a.retract(&-d), &p)) / (2.0 * H);
                prop_assert!((jx.column(k) - num).abs().max() < 1e-6 * (1.0 + num.abs().max()));
            }
            for k in 0..2 {
                let mut d = Vector2::zeros();
                d[k] = H;
                let num = (f(&a, &(p + d)) - f(&a, &(p - d))) / (2.0 * H);
                prop_assert!((jp.column(k) - num).abs().max() < 1e-6 * (1.0 + num.abs().max()));
            }
        }
    }

    #[test]
    fn wrap_is_in_range(a in -100.0..100.0f64) {
        let w = wrap_angle(a);
        prop_assert!(w > -PI && w <= PI);
        prop_assert!(((a - w) / (2.0 * PI)).fract().abs() < 1e-9 || ((a - w) / (2.0 * PI)).fract().abs() > 1.0 - 1e-9);
    }
}

#[test]
fn small_angle_branch_is_continuous() {
    // Just inside and just outside the series threshold give the same values.
    for &t in &[1e-4 * (1.0 - 1e-9), 1e-4 * (1.0 + 1e-9)] {
        let xi = Vector3::new(0.7, -0.3, t);
        let a = Pose2::exp(&xi);
        let b = Pose2::exp(&Vector3::new(0.7, -0.3, 1e-4));
        assert!(a.local(&b).abs().max() < 1e-12);
        let ja = Pose2::exp_jacobian(&xi);
        let jb = Pose2::exp_jacobian(&Vector3::new(0.7, -0.3, 1e-4));
        assert!((ja - jb).abs().max() < 1e-9);
    }
    assert_eq!(wrap_angle(-PI), PI);
    assert_eq!(Pose2::new(0.0, 0.0, 3.0 * PI).theta, PI);
}
