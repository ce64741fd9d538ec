//! Where the contact sits on the gel, as an absolute factor: a curved gel meets a surface where
//! its own normal is the surface's (opposite), so the contact's place on the gel, read from the
//! image, gives the angle between the sensor and the object's surface normal at the contact —
//! an absolute measurement, where the tactile pairs are relative. On a flat face it fixes the
//! object's heading relative to the sensor; on a disc the line from the contact to the centre;
//! on an ellipse it ties the heading to where along the surface the contact is.

use crate::factors::{labels, object_key, sensor_key, SignedDistance};
use crate::probe::central_differences;
use std::sync::Arc;
use touchtrack_geometry::{facing_normal_angle, wrap_angle, Pose2, Vector2};
use touchtrack_graph::{Factor, GraphError, Key, Matrix, NoiseModel, Variable};

/// Half-span (m) along the surface over which the normal must stay within
/// [`SMOOTH_TURN_RAD`] for a reading to be used.
pub const SMOOTH_SPAN_M: f64 = 2e-3;
/// See [`SMOOTH_SPAN_M`] (rad).
pub const SMOOTH_TURN_RAD: f64 = 0.17;
/// Largest disagreement (rad) between a reading and the predicted pose's normal.
pub const GATE_RAD: f64 = 0.17;

/// Half-step (m) of the central differences of the SDF's values that give the normal: wider
/// than a stored grid's cells (1 mm), whose interpolated gradient turns in steps from cell to
/// cell, and small against any curvature a gel resolves.
pub const NORMAL_STEP_M: f64 = 1.5e-3;

/// The outward normal's angle at `q` (object frame), from central differences of the SDF's
/// values over ±[`NORMAL_STEP_M`].
pub fn normal_angle_at(sdf: &dyn SignedDistance, q: &Vector2) -> f64 {
    let d = |dx: f64, dy: f64| sdf.distance(&(q + Vector2::new(dx, dy))).0;
    let h = NORMAL_STEP_M;
    let gx = d(h, 0.0) - d(-h, 0.0);
    let gy = d(0.0, h) - d(0.0, -h);
    gy.atan2(gx)
}

/// One step's measured contact on the gel (sensor frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GelContact {
    /// The contact point `[x, y]` in the sensor frame (m).
    pub point: [f64; 2],
    /// The gel's outward normal at the contact, as an angle from the sensor's +x (rad).
    pub normal_angle: f64,
    /// σ of that angle (rad).
    pub sigma: f64,
}

impl GelContact {
    /// The exact reading of a sensor at `sensor_in_object` against `sdf` (the oracle's), at σ
    /// `sigma`; at the sensor's reference point.
    pub fn truth(sdf: &dyn SignedDistance, sensor_in_object: &Pose2, sigma: f64) -> Option<Self> {
        let n = normal_angle_at(sdf, &sensor_in_object.translation());
        let normal_angle = facing_normal_angle(&Vector2::new(n.cos(), n.sin()), sensor_in_object);
        normal_angle.is_finite().then_some(GelContact {
            point: [0.0, 0.0],
            normal_angle,
            sigma,
        })
    }
}

/// Contact-normal factor on `(o_t, e_t)`: the object's outward surface normal at the measured
/// contact point is opposite the gel's there. Residual
/// `wrap(θ_o + ∠n(q) − θ_e − α − π)`, `q = o⁻¹·(e·c)`, `c` the contact point, `α` the gel
/// normal's angle (sensor frame) and `n` the surface normal from the SDF's values
/// ([`normal_angle_at`]). Jacobians by central differences (the SDF's curvature enters through
/// the normal's change, which no [`SignedDistance`] gives in closed form).
#[derive(Clone, Debug)]
pub struct ContactNormalFactor {
    keys: [Key; 2],
    contact: GelContact,
    sdf: Arc<dyn SignedDistance>,
    noise: NoiseModel,
}

impl ContactNormalFactor {
    /// A factor at step `t` for the measured `contact`.
    pub fn new(
        t: usize,
        contact: GelContact,
        sdf: Arc<dyn SignedDistance>,
        noise: NoiseModel,
    ) -> Result<Self, GraphError> {
        let finite =
            contact.point.iter().all(|x| x.is_finite()) && contact.normal_angle.is_finite();
        if noise.dim() != 1 || !finite {
            return Err(GraphError::InvalidInput(
                "contact-normal factor: need a finite contact and 1-d noise".into(),
            ));
        }
        Ok(Self {
            keys: [object_key(t), sensor_key(t)],
            contact,
            sdf,
            noise,
        })
    }

    /// Whether the measurement can join the graph with the object predicted at `o` and the
    /// sensor at `e`: the surface's normal is well defined near the contact (a corner's is
    /// not: its reading would pull towards whichever face the estimate is nearest), and the
    /// reading is within [`GATE_RAD`] of the prediction (a rectangle's faces give four
    /// consistent headings 90° apart: far off, the reading is another face's).
    pub fn admissible(&self, o: &Pose2, e: &Pose2) -> bool {
        let q = self.contact_in_object(o, e);
        let n = normal_angle_at(self.sdf.as_ref(), &q);
        let tangent = Vector2::new(-n.sin(), n.cos()) * SMOOTH_SPAN_M;
        let a = normal_angle_at(self.sdf.as_ref(), &(q + tangent));
        let b = normal_angle_at(self.sdf.as_ref(), &(q - tangent));
        let turn = wrap_angle(a - b).abs();
        turn <= SMOOTH_TURN_RAD && self.residual(o, e).abs() <= GATE_RAD
    }

    /// The measured contact point in the object frame, `q = o⁻¹·(e·c)`.
    fn contact_in_object(&self, o: &Pose2, e: &Pose2) -> Vector2 {
        o.transform_to(&e.transform_from(&Vector2::from(self.contact.point)))
    }

    /// The residual at explicit poses.
    pub fn residual(&self, o: &Pose2, e: &Pose2) -> f64 {
        let n = normal_angle_at(self.sdf.as_ref(), &self.contact_in_object(o, e));
        let g = Vector2::new(n.cos(), n.sin());
        wrap_angle(facing_normal_angle(&g, &o.between(e)) - self.contact.normal_angle)
    }
}

impl Factor for ContactNormalFactor {
    fn label(&self) -> &'static str {
        labels::CONTACT_NORMAL
    }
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
            central_differences(
                &poses,
                js,
                |p| vec![self.residual(&p[0], &p[1])],
                wrap_angle,
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use touchtrack_geometry::Shape;

    fn disc() -> Arc<dyn SignedDistance> {
        Arc::new(Shape::Disc { radius: 0.05 })
    }

    #[test]
    fn zero_where_the_gel_touches_a_disc_along_its_normal() {
        // A disc at the origin; the sensor at (−0.05, 0.003) facing +x touches it at its own
        // contact point (0, 0) off its axis: the disc's outward normal there points back at
        // the sensor along the line to the centre.
        let o = Pose2::new(0.0, 0.0, 0.4);
        let p = Vector2::new(-0.05 * 0.8, 0.05 * 0.6);
        let normal = p.y.atan2(p.x); // outward, world
        let e = Pose2::new(p.x - 0.001, p.y + 0.002, 0.1);
        let c = e.transform_to(&p);
        let contact = GelContact {
            point: [c.x, c.y],
            normal_angle: wrap_angle(normal - std::f64::consts::PI - e.theta),
            sigma: 0.01,
        };
        let noise = NoiseModel::isotropic(1, 0.01).unwrap();
        let f = ContactNormalFactor::new(3, contact, disc(), noise).unwrap();
        // The normal from the SDF's values errs by O(h²/r²) ~ 1e-4 rad on a 50 mm disc.
        assert!(f.residual(&o, &e).abs() < 1e-3, "{}", f.residual(&o, &e));
        // Turning the sensor by δ turns the measured normal with it.
        let turned = Pose2::new(e.x, e.y, e.theta + 0.02);
        let moved_point = turned.transform_from(&c);
        let expected = wrap_angle(moved_point.y.atan2(moved_point.x) - normal - 0.02);
        assert!((f.residual(&o, &turned) - expected).abs() < 1e-3);
    }

    #[test]
    fn readings_at_a_corner_or_of_another_face_are_not_admissible() {
        let square: Arc<dyn SignedDistance> = Arc::new(Shape::Rect {
            width: 0.1,
            height: 0.1,
        });
        let noise = NoiseModel::isotropic(1, 0.01).unwrap();
        let o = Pose2::identity();
        // Facing the −x face squarely: the reading 0 agrees; one 90° off is another face's.
        let on_face = Pose2::new(-0.0505, 0.01, 0.0);
        let reading = |normal_angle: f64| GelContact {
            point: [0.0, 0.0],
            normal_angle,
            sigma: 0.01,
        };
        let f =
            |m: f64| ContactNormalFactor::new(0, reading(m), Arc::clone(&square), noise.clone());
        assert!(f(0.0).unwrap().admissible(&o, &on_face));
        assert!(!f(std::f64::consts::FRAC_PI_2)
            .unwrap()
            .admissible(&o, &on_face));
        // At the corner (−0.05, 0.05) the normal turns by 90° within a millimetre.
        let at_corner = Pose2::new(-0.0505, 0.0495, 0.0);
        assert!(!f(0.0).unwrap().admissible(&o, &at_corner));
    }

    #[test]
    fn jacobians_match_central_differences_on_an_ellipse() {
        let sdf: Arc<dyn SignedDistance> = Arc::new(Shape::Ellip {
            width: 0.16,
            height: 0.24,
        });
        let contact = GelContact {
            point: [-0.0006, 0.002],
            normal_angle: 0.07,
            sigma: 0.01,
        };
        let noise = NoiseModel::isotropic(1, 0.01).unwrap();
        let f = ContactNormalFactor::new(0, contact, sdf, noise).unwrap();
        let vars = [
            Variable::Pose2(Pose2::new(0.01, -0.02, 0.3)),
            Variable::Pose2(Pose2::new(-0.07, 0.01, 0.25)),
        ];
        let refs: Vec<&Variable> = vars.iter().collect();
        let analytic = touchtrack_graph::numerical::analytic_jacobians(&f, &refs).unwrap();
        let numeric = touchtrack_graph::numerical::numerical_jacobians(&f, &refs, 1e-5).unwrap();
        for (a, n) in analytic.iter().zip(&numeric) {
            assert!((a - n).abs().max() < 1e-5, "{a} vs {n}");
        }
    }
}
