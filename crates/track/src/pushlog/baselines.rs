//! What the estimator is measured against on a log: the same physics rolled out open loop,
//! and the object glued to the probe.

use crate::probe::ContactModel;
use touchtrack_geometry::{ObjectOutline, Pose2, Vector2, Vector3};

/// The object twist (frame of the object, per step) that quasi-static pushing predicts for a
/// probe displacement `vp` at the contact point `p` with inward normal `n`, on the
/// ellipsoidal limit surface of ratio² `c2`; zero when the probe moves away. `force` is the
/// measured force direction (object frame) for [`ContactModel::Measured`]; `friction` the μ
/// of [`ContactModel::Sliding`].
pub fn quasi_static_twist(
    p: &Vector2,
    n: &Vector2,
    vp: &Vector2,
    c2: f64,
    (model, friction): (ContactModel, f64),
    force: Option<Vector2>,
) -> Vector3 {
    if vp.dot(n) <= 0.0 {
        return Vector3::zeros();
    }
    let (x, y) = (p[0], p[1]);
    match model {
        ContactModel::Frictionless | ContactModel::Measured => {
            // V = k·(f, (p×f)/c²) with the normal velocities equal:
            // k (f·n + (p×f)(p×n)/c²) = vp·n.
            let f = match (model, force) {
                (ContactModel::Measured, Some(f)) if f.norm() > 0.0 => f.normalize(),
                _ => *n,
            };
            let cross = |a: &Vector2, b: &Vector2| a[0] * b[1] - a[1] * b[0];
            let (mf, mn) = (cross(p, &f), cross(p, n));
            let along = f.dot(n) + mf * mn / c2;
            if along <= 1e-9 {
                return Vector3::zeros();
            }
            let k = vp.dot(n) / along;
            Vector3::new(k * f[0], k * f[1], k * mf / c2)
        }
        ContactModel::Sliding => crate::probe::motion_cone_twist(p, n, vp, c2, friction),
        ContactModel::Sticking => {
            let d = c2 + x * x + y * y;
            let vx = ((c2 + x * x) * vp[0] + x * y * vp[1]) / d;
            let vy = (x * y * vp[0] + (c2 + y * y) * vp[1]) / d;
            Vector3::new(vx, vy, (x * vy - y * vx) / c2)
        }
    }
}

/// Open-loop rollout: from `initial`, each contact step moves the object by the quasi-static
/// twist of the probe's displacement at the surface point nearest the probe on the rolled-out
/// object. Nothing holds the probe to the surface (no SDF factor, no smoothing), so the
/// errors of the model add up.
pub fn open_loop(
    outline: &ObjectOutline,
    c2: f64,
    model: ContactModel,
    initial: Pose2,
    tip: &[Pose2],
    contact: &[bool],
    force: &[Option<Vector2>],
) -> Vec<Pose2> {
    let mut o = initial;
    let mut out = Vec::with_capacity(tip.len());
    for k in 0..tip.len() {
        if k > 0 && contact[k] && contact[k - 1] {
            let q = o.transform_to(&tip[k].translation());
            let (d, g) = outline.sdf_with_gradient(&q);
            let p = q - g * d;
            let vp = o.rotation().transpose() * (tip[k].translation() - tip[k - 1].translation());
            let rt = o.rotation().transpose();
            let f = force.get(k).copied().flatten().map(|f| rt * f);
            o = o.retract(&quasi_static_twist(&p, &(-g), &vp, c2, (model, 0.0), f));
        }
        out.push(o);
    }
    out
}

/// The object glued to the probe: rigidly following the tip pose from each contact's start,
/// at rest out of contact.
pub fn glued(initial: Pose2, tip: &[Pose2], contact: &[bool]) -> Vec<Pose2> {
    let mut o = initial;
    let mut grip: Option<Pose2> = None;
    tip.iter()
        .zip(contact)
        .map(|(e, &c)| {
            match (c, grip) {
                (true, None) => grip = Some(e.between(&o)),
                (true, Some(g)) => o = e.compose(&g),
                (false, _) => grip = None,
            }
            o
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn central_push_translates_and_off_centre_push_turns() {
        let n = Vector2::new(1.0, 0.0);
        let vp = Vector2::new(0.001, 0.0);
        for model in [
            (ContactModel::Frictionless, 0.0),
            (ContactModel::Sticking, 0.0),
            (ContactModel::Sliding, 0.3),
        ] {
            let v = quasi_static_twist(&Vector2::new(-0.05, 0.0), &n, &vp, 1e-3, model, None);
            assert!((v[0] - 0.001).abs() < 1e-12 && v[1].abs() < 1e-15 && v[2].abs() < 1e-15);
            // Pushing +x below the centre turns the object counter-clockwise.
            let v = quasi_static_twist(&Vector2::new(-0.05, -0.03), &n, &vp, 1e-3, model, None);
            assert!(v[2] > 0.0 && v[0] < 0.001);
            // Moving away does nothing.
            let v = quasi_static_twist(&Vector2::new(-0.05, 0.0), &n, &-vp, 1e-3, model, None);
            assert_eq!(v, Vector3::zeros());
        }
    }

    #[test]
    fn glued_follows_the_probe_only_in_contact() {
        let tip: Vec<Pose2> = (0..4)
            .map(|k| Pose2::new(0.01 * k as f64, 0.0, 0.0))
            .collect();
        let o = glued(Pose2::new(0.1, 0.0, 0.0), &tip, &[false, true, true, false]);
        assert_eq!(o[1].x, 0.1);
        assert!((o[2].x - 0.11).abs() < 1e-12 && (o[3].x - 0.11).abs() < 1e-12);
    }
}
