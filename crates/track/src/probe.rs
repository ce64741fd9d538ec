//! Pushing with a round probe (SPEC §6 generalised): the contact point is the object surface
//! point nearest the probe centre, not the pusher's reference point, and the contact may be
//! sticking (the paper's model) or frictionless (the default for logs, where the pusher–object
//! friction is unknown).

use crate::factors::SignedDistance;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use touchtrack_geometry::{wrap_angle, Pose2, Vector2, Vector3};
use touchtrack_graph::{Factor, GraphError, Key, Matrix, NoiseModel, Variable};

/// How the pusher's force meets the object at the contact.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ContactModel {
    /// The contact point moves with the pusher (infinite friction; the paper's factor).
    Sticking,
    /// The force is along the surface normal and the contact slides freely along the
    /// surface (no friction known): only the normal velocities must agree.
    #[default]
    Frictionless,
    /// The force is the one measured at the probe (a force/torque sensor), whatever the
    /// friction: the object moves along the limit surface's normal at that wrench, and the
    /// normal velocities agree. Steps without a usable force are frictionless.
    Measured,
}

impl ContactModel {
    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            ContactModel::Sticking => "sticking",
            ContactModel::Frictionless => "frictionless",
            ContactModel::Measured => "measured",
        }
    }
}

/// Quasi-static pushing factor on `(o_{t−1}, o_t, e_{t−1}, e_t)` for a round probe of radius
/// `r` centred at `xy(e)`. In the frame of `o_t`, with the object displacement `V = (v, ω)`,
/// the probe displacement `V_p`, the probe centre `q` and the nearest surface point
/// `p = q − sdf(q)·∇sdf(q)` with inward normal `n = −∇sdf(q)`:
/// - sticking: `[v − ω×p … − V_p, p × v − c²ω]` (the paper's residual with `p` for the probe
///   centre; at `r = 0` it is [`crate::QuasiStaticFactor`]);
/// - frictionless: the force is `λn`, so on the ellipsoidal limit surface `V ∝ (n, (p×n)/c²)`
///   and only the normal velocity is transmitted: `[n × v, cω − (p×n)(n·v)/c,
///   (v + ω×p − V_p)·n]`, every row a length;
/// - measured: the same with the measured force direction `f̂` (world, turned into the frame
///   of `o_t`) in place of `n` in the first two rows.
///
/// The residual goes through the SDF's gradient, whose derivative (the outline's curvature) a
/// sampled grid does not have, so the Jacobians are central differences on the manifold
/// (12 evaluations of a few SDF queries), checked against the analytic sticking factor.
#[derive(Clone, Debug)]
pub struct ProbePushFactor {
    keys: [Key; 4],
    c_squared: f64,
    model: ContactModel,
    sdf: Arc<dyn SignedDistance>,
    noise: NoiseModel,
    /// Measured force on the object (world), for [`ContactModel::Measured`].
    force: Option<Vector2>,
}

/// Tangent step of the central differences (rad or m): the residuals are smooth at 1e-9 m.
const STEP: f64 = 1e-7;

/// Jacobians of `residual` by central differences in every tangent direction of every pose;
/// `difference` maps `r(x + h) − r(x − h)` (e.g. wraps an angle).
fn central_differences(
    poses: &[Pose2],
    jacobians: &mut [Matrix],
    residual: impl Fn(&[Pose2]) -> Vec<f64>,
    difference: impl Fn(f64) -> f64,
) {
    let mut moved = poses.to_vec();
    for (k, j) in jacobians.iter_mut().enumerate() {
        for c in 0..3 {
            let mut delta = Vector3::zeros();
            delta[c] = STEP;
            moved[k] = poses[k].retract(&delta);
            let rp = residual(&moved);
            moved[k] = poses[k].retract(&(-delta));
            let rm = residual(&moved);
            moved[k] = poses[k];
            for (r, (p, m)) in rp.iter().zip(&rm).enumerate() {
                j[(r, c)] = difference(p - m) / (2.0 * STEP);
            }
        }
    }
}

impl ProbePushFactor {
    /// A factor on explicit keys `(o_{t−1}, o_t, e_{t−1}, e_t)`.
    pub fn new(
        keys: [Key; 4],
        c_squared: f64,
        model: ContactModel,
        sdf: Arc<dyn SignedDistance>,
        noise: NoiseModel,
    ) -> Result<Self, GraphError> {
        if !(c_squared.is_finite() && c_squared > 0.0) || noise.dim() != 3 {
            return Err(GraphError::InvalidInput(
                "probe pushing factor: need c² > 0 and 3-d noise".into(),
            ));
        }
        Ok(Self {
            keys,
            c_squared,
            model,
            sdf,
            noise,
            force: None,
        })
    }

    /// With the force measured on the object at this step (world frame; used by
    /// [`ContactModel::Measured`]).
    pub fn with_force(mut self, force: Option<Vector2>) -> Self {
        self.force = force.filter(|f| f.norm() > 0.0 && f.iter().all(|x| x.is_finite()));
        self
    }

    /// The residual at explicit poses `(o_{t−1}, o_t, e_{t−1}, e_t)`.
    pub fn residual(&self, poses: &[Pose2; 4]) -> [f64; 3] {
        let [a, b, e0, e1] = poses;
        let rbt = b.rotation().transpose();
        let v = rbt * (b.translation() - a.translation());
        let w = wrap_angle(b.theta - a.theta);
        let vp = rbt * (e1.translation() - e0.translation());
        let q = rbt * (e1.translation() - b.translation());
        let (d, g) = self.sdf.distance(&q);
        let p = q - g * d;
        let cross = |x: &Vector2, y: &Vector2| x[0] * y[1] - x[1] * y[0];
        let contact_velocity = Vector2::new(v[0] - w * p[1], v[1] + w * p[0]);
        match self.model {
            ContactModel::Sticking => {
                let r = contact_velocity - vp;
                [r[0], r[1], cross(&p, &v) - self.c_squared * w]
            }
            ContactModel::Frictionless | ContactModel::Measured => {
                let n = -g;
                let f = match (self.model, self.force) {
                    (ContactModel::Measured, Some(fw)) => (rbt * fw).normalize(),
                    _ => n,
                };
                let c = self.c_squared.sqrt();
                [
                    cross(&f, &v),
                    c * w - cross(&p, &f) * f.dot(&v) / c,
                    (contact_velocity - vp).dot(&n),
                ]
            }
        }
    }
}

impl Factor for ProbePushFactor {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn noise(&self) -> &NoiseModel {
        &self.noise
    }
    fn evaluate(
        &self,
        vars: &[&Variable],
        residual: &mut [f64],
        jacobians: Option<&mut [Matrix]>,
    ) -> Result<(), GraphError> {
        let mut poses = [Pose2::identity(); 4];
        for (k, (p, key)) in poses.iter_mut().zip(&self.keys).enumerate() {
            *p = vars[k].pose2_for(*key)?;
        }
        residual.copy_from_slice(&self.residual(&poses));
        if let Some(js) = jacobians {
            let r = |p: &[Pose2]| self.residual(&[p[0], p[1], p[2], p[3]]).to_vec();
            central_differences(&poses, js, r, |d| d);
        }
        Ok(())
    }
}

/// Contact-force direction factor on `(o_t, e_t)`: the force measured on the object lies
/// along the inward surface normal at the contact (within the friction cone, whose half-angle
/// the noise σ stands for). Residual: `wrap(∠(R_oᵀ f) − ∠n(q))`, `q = o⁻¹·xy(e)`. It is the
/// direct evidence of the object's orientation that a force sensor gives on a flat face.
/// Jacobians by central differences, as for [`ProbePushFactor`].
#[derive(Clone, Debug)]
pub struct ContactForceFactor {
    keys: [Key; 2],
    force: Vector2,
    /// Half-angle of the friction cone inside which the residual is zero (rad).
    dead_zone: f64,
    sdf: Arc<dyn SignedDistance>,
    noise: NoiseModel,
}

impl ContactForceFactor {
    /// A factor on `(o_t, e_t)` for the measured force `force` (world, non-zero).
    pub fn new(
        keys: [Key; 2],
        force: Vector2,
        sdf: Arc<dyn SignedDistance>,
        noise: NoiseModel,
    ) -> Result<Self, GraphError> {
        if !(force.iter().all(|x| x.is_finite()) && force.norm() > 0.0) || noise.dim() != 1 {
            return Err(GraphError::InvalidInput(
                "contact force factor: need a finite non-zero force and 1-d noise".into(),
            ));
        }
        Ok(Self {
            keys,
            force,
            dead_zone: 0.0,
            sdf,
            noise,
        })
    }

    /// With a friction cone of half-angle `dead_zone` (rad): a force anywhere inside it costs
    /// nothing (`max(|angle| − dead_zone, 0)`), as a friction of `tan(dead_zone)` allows.
    pub fn with_dead_zone(mut self, dead_zone: f64) -> Self {
        self.dead_zone = dead_zone.max(0.0);
        self
    }

    /// The residual at explicit poses `(o_t, e_t)`.
    pub fn residual(&self, o: &Pose2, e: &Pose2) -> f64 {
        let q = o.transform_to(&e.translation());
        let (_, g) = self.sdf.distance(&q);
        let f = o.rotation().transpose() * self.force;
        let angle = wrap_angle(f[1].atan2(f[0]) - (-g[1]).atan2(-g[0]));
        angle.signum() * (angle.abs() - self.dead_zone).max(0.0)
    }
}

impl Factor for ContactForceFactor {
    fn keys(&self) -> &[Key] {
        &self.keys
    }
    fn noise(&self) -> &NoiseModel {
        &self.noise
    }
    fn evaluate(
        &self,
        vars: &[&Variable],
        residual: &mut [f64],
        jacobians: Option<&mut [Matrix]>,
    ) -> Result<(), GraphError> {
        let poses = [
            vars[0].pose2_for(self.keys[0])?,
            vars[1].pose2_for(self.keys[1])?,
        ];
        residual[0] = self.residual(&poses[0], &poses[1]);
        if let Some(js) = jacobians {
            let r = |p: &[Pose2]| vec![self.residual(&p[0], &p[1])];
            central_differences(&poses, js, r, wrap_angle);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::factors::{object_key, sensor_key};
    use crate::QuasiStaticFactor;
    use touchtrack_geometry::Shape;

    fn keys() -> [Key; 4] {
        [object_key(0), object_key(1), sensor_key(0), sensor_key(1)]
    }

    fn poses() -> [Pose2; 4] {
        [
            Pose2::new(0.01, 0.02, 0.1),
            Pose2::new(0.012, 0.021, 0.13),
            Pose2::new(-0.06, 0.015, 0.0),
            Pose2::new(-0.058, 0.016, 0.0),
        ]
    }

    #[test]
    fn sticking_at_zero_radius_is_the_paper_factor() {
        // With the probe centre on the surface, p = q: the paper's residual and Jacobians.
        let shape = Shape::Rect {
            width: 0.1,
            height: 0.1,
        };
        let noise = NoiseModel::isotropic(3, 1e-3).unwrap();
        let c2 = 0.04f64.powi(2);
        let probe = ProbePushFactor::new(
            keys(),
            c2,
            ContactModel::Sticking,
            Arc::new(shape),
            noise.clone(),
        )
        .unwrap();
        let paper = QuasiStaticFactor::with_keys(keys(), c2, noise).unwrap();
        let mut ps = poses();
        // Put e_1 exactly on the left face of o_1.
        let on_face = ps[1].transform_from(&Vector2::new(-0.05, 0.01));
        ps[3] = Pose2::new(on_face[0], on_face[1], 0.0);
        let vars: Vec<Variable> = ps.iter().map(|p| Variable::Pose2(*p)).collect();
        let refs: Vec<&Variable> = vars.iter().collect();
        let a = touchtrack_graph::numerical::analytic_jacobians(&probe, &refs).unwrap();
        let b = touchtrack_graph::numerical::analytic_jacobians(&paper, &refs).unwrap();
        let (r1, _) = paper.error(&ps[0], &ps[1], &ps[2], &ps[3]);
        let r0 = probe.residual(&ps);
        for k in 0..3 {
            assert!((r0[k] - r1[k]).abs() < 1e-12);
        }
        // o_t and e_1 move q, and p follows q only along the face: compare o_{t−1} and e_0.
        for k in [0, 2] {
            assert!(
                (&a[k] - &b[k]).abs().max() < 1e-6,
                "var {k}: {} vs {}",
                a[k],
                b[k]
            );
        }
    }

    #[test]
    fn contact_force_along_the_normal_costs_nothing_and_turning_the_object_does() {
        let square = Shape::Rect {
            width: 0.1,
            height: 0.1,
        };
        let f = ContactForceFactor::new(
            [object_key(0), sensor_key(0)],
            Vector2::new(1.0, 0.0),
            Arc::new(square),
            NoiseModel::isotropic(1, 0.1).unwrap(),
        )
        .unwrap();
        // The probe on the left face, pushing +x: the force is along the inward normal.
        let probe = Pose2::new(-0.055, 0.01, 0.0);
        assert!(f.residual(&Pose2::identity(), &probe).abs() < 1e-12);
        // The object turned by 0.05 rad: the force is 0.05 rad off the normal.
        let turned = Pose2::new(0.0, 0.0, 0.05);
        assert!((f.residual(&turned, &probe) + 0.05).abs() < 1e-9);
        // Inside a 0.1 rad friction cone that costs nothing.
        let cone = f.clone().with_dead_zone(0.1);
        assert_eq!(cone.residual(&turned, &probe), 0.0);
        let vars = [Variable::Pose2(turned), Variable::Pose2(probe)];
        let refs: Vec<&Variable> = vars.iter().collect();
        let j = touchtrack_graph::numerical::analytic_jacobians(&f, &refs).unwrap();
        // d(residual)/dθ_o = −1 on a flat face.
        assert!((j[0][(0, 2)] + 1.0).abs() < 1e-6, "{}", j[0]);
    }

    #[test]
    fn frictionless_residual_vanishes_for_a_consistent_push() {
        // A disc pushed head-on through its centre translates along the push.
        let disc = Shape::Disc { radius: 0.05 };
        let f = ProbePushFactor::new(
            keys(),
            0.03f64.powi(2),
            ContactModel::Frictionless,
            Arc::new(disc),
            NoiseModel::isotropic(3, 1e-3).unwrap(),
        )
        .unwrap();
        let ps = [
            Pose2::new(0.0, 0.0, 0.0),
            Pose2::new(0.002, 0.0, 0.0),
            Pose2::new(-0.055, 0.0, 0.0),
            Pose2::new(-0.053, 0.0, 0.0),
        ];
        let r = f.residual(&ps);
        assert!(r.iter().all(|x| x.abs() < 1e-12), "{r:?}");
        // Sliding sideways along the surface costs nothing; pushing less far does.
        let mut slide = ps;
        slide[3] = Pose2::new(-0.053, 0.0005, 0.0);
        assert!(f.residual(&slide)[2].abs() < 1e-4 * 0.05);
        let mut short = ps;
        short[3] = Pose2::new(-0.054, 0.0, 0.0);
        assert!((f.residual(&short)[2] - 0.001).abs() < 1e-9);
    }
}
