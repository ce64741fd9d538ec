//! Quasi-static planar pushing (SPEC §3): ellipsoidal limit surface, point contact with
//! friction μ and the motion cone, with a curved gel as the pusher.

use crate::sensor::GelGeometry;
use serde::{Deserialize, Serialize};
use touchtrack_geometry::{Pose2, Shape, Vector2, Vector3};

/// Physical parameters of one sequence.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PhysicsParams {
    /// Pusher–object friction coefficient μ.
    pub mu: f64,
    /// Limit-surface ratio c = τ_max / f_max (m).
    pub c: f64,
}

/// How the contact behaved in a substep.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ContactMode {
    /// No contact: the object rests.
    None,
    /// Pusher velocity inside the motion cone: the contact sticks.
    Sticking,
    /// Outside the cone: the pusher slides along the surface.
    Sliding,
    /// Touching but moving away: no force.
    Separating,
}

/// The closest approach of the gel to the object.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactQuery {
    /// Gel coordinate of the deepest point (m, along the sensor's y axis).
    pub u: f64,
    /// Signed distance of that gel point to the object (negative: penetration).
    pub distance: f64,
    /// That gel point in the world.
    pub gel_point_world: Vector2,
    /// Object outward normal at the closest surface point (world).
    pub normal_world: Vector2,
    /// Closest object surface point (world).
    pub surface_point_world: Vector2,
}

/// Below this gap the gel and the object are in contact (m).
pub const CONTACT_TOLERANCE: f64 = 2e-4;

/// Finds the gel point closest to (or deepest inside) the object.
pub fn query_contact(
    shape: &Shape,
    object: &Pose2,
    sensor: &Pose2,
    gel: &GelGeometry,
) -> ContactQuery {
    let dist_at = |u: f64| {
        let pw = sensor.transform_from(&gel.point(u));
        shape.sdf(&object.transform_to(&pw))
    };
    let n = 41;
    let half = 0.5 * gel.width;
    let mut best_u = 0.0;
    let mut best = f64::INFINITY;
    for i in 0..n {
        let u = -half + gel.width * i as f64 / (n - 1) as f64;
        let d = dist_at(u);
        if d < best {
            best = d;
            best_u = u;
        }
    }
    // Golden-section refinement around the best sample.
    let step = gel.width / (n - 1) as f64;
    let (mut a, mut b) = ((best_u - step).max(-half), (best_u + step).min(half));
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let mut c = b - g * (b - a);
    let mut d = a + g * (b - a);
    let (mut fc, mut fd) = (dist_at(c), dist_at(d));
    for _ in 0..40 {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - g * (b - a);
            fc = dist_at(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + g * (b - a);
            fd = dist_at(d);
        }
    }
    let u = if fc < fd { c } else { d };
    let (u, distance) = if dist_at(u) < best {
        (u, dist_at(u))
    } else {
        (best_u, best)
    };
    let gel_point_world = sensor.transform_from(&gel.point(u));
    let local = object.transform_to(&gel_point_world);
    let (sd, grad) = shape.sdf_with_gradient(&local);
    let surface_local = local - sd * grad;
    let rot = object.rotation();
    ContactQuery {
        u,
        distance,
        gel_point_world,
        normal_world: rot * grad,
        surface_point_world: object.transform_from(&surface_local),
    }
}

/// Object twist (body frame: `v_x, v_y, ω`) for a pusher velocity `vp` at contact point `p`
/// with inward normal `n`, all in the object frame (SPEC §3).
pub fn motion_cone_twist(
    p: &Vector2,
    n: &Vector2,
    vp: &Vector2,
    params: &PhysicsParams,
) -> (Vector3, ContactMode) {
    let c2 = params.c * params.c;
    if vp.dot(n) <= 0.0 {
        return (Vector3::zeros(), ContactMode::Separating);
    }
    let (x, y) = (p[0], p[1]);
    // Cone edges: forces R(±atan μ)·n, object twists V = A·W·f with A ∝ diag(1, 1, 1/c²).
    let alpha = params.mu.atan();
    let rot = |a: f64, v: &Vector2| {
        Vector2::new(
            a.cos() * v[0] - a.sin() * v[1],
            a.sin() * v[0] + a.cos() * v[1],
        )
    };
    let twist_of_force = |f: &Vector2| Vector3::new(f[0], f[1], (-y * f[0] + x * f[1]) / c2);
    let contact_vel = |v: &Vector3| Vector2::new(v[0] - y * v[2], v[1] + x * v[2]);
    let fl = rot(alpha, n);
    let fr = rot(-alpha, n);
    let (vl_tw, vr_tw) = (twist_of_force(&fl), twist_of_force(&fr));
    let (vl, vr) = (contact_vel(&vl_tw), contact_vel(&vr_tw));
    let cross = |a: &Vector2, b: &Vector2| a[0] * b[1] - a[1] * b[0];
    // Inside the cone spanned by vr (clockwise edge) and vl.
    let inside = cross(&vr, vp) >= 0.0 && cross(vp, &vl) >= 0.0;
    if inside {
        let d = c2 + x * x + y * y;
        let vx = ((c2 + x * x) * vp[0] + x * y * vp[1]) / d;
        let vy = (x * y * vp[0] + (c2 + y * y) * vp[1]) / d;
        let w = (x * vy - y * vx) / c2;
        (Vector3::new(vx, vy, w), ContactMode::Sticking)
    } else {
        // Slide along the nearer edge: the one on the side of vp.
        let (vb_tw, vb) = if cross(&vr, vp) < 0.0 {
            (vr_tw, vr)
        } else {
            (vl_tw, vl)
        };
        let kappa = vp.dot(n) / vb.dot(n);
        (vb_tw * kappa, ContactMode::Sliding)
    }
}

/// Pushing simulation of one object by one gel sensor.
#[derive(Clone, Debug)]
pub struct PushingSim {
    /// Object outline.
    pub shape: Shape,
    /// Physics of this sequence.
    pub params: PhysicsParams,
    /// Gel geometry of the sensor.
    pub gel: GelGeometry,
    /// Object pose (world).
    pub object: Pose2,
    /// Sensor pose (world).
    pub sensor: Pose2,
    /// Largest penetration left after resolution so far (m).
    pub max_penetration: f64,
}

impl PushingSim {
    /// A simulation at the given poses.
    pub fn new(
        shape: Shape,
        params: PhysicsParams,
        gel: GelGeometry,
        object: Pose2,
        sensor: Pose2,
    ) -> Self {
        Self {
            shape,
            params,
            gel,
            object,
            sensor,
            max_penetration: 0.0,
        }
    }

    /// The current contact query.
    pub fn contact(&self) -> ContactQuery {
        query_contact(&self.shape, &self.object, &self.sensor, &self.gel)
    }

    /// Moves the sensor to `target` over `dt` seconds in `substeps` equal steps, moving the
    /// object quasi-statically. Returns the contact mode of each substep.
    pub fn step(&mut self, target: &Pose2, dt: f64, substeps: usize) -> Vec<ContactMode> {
        let substeps = substeps.max(1);
        let start = self.sensor;
        let delta = start.local(target);
        let h = dt / substeps as f64;
        let mut modes = Vec::with_capacity(substeps);
        for s in 1..=substeps {
            let prev = self.sensor;
            self.sensor = start.retract(&(delta * (s as f64 / substeps as f64)));
            modes.push(self.substep(&prev, h));
        }
        modes
    }

    fn substep(&mut self, prev_sensor: &Pose2, h: f64) -> ContactMode {
        let q = self.contact();
        if q.distance >= 0.0 {
            return ContactMode::None;
        }
        // Velocity of the gel material point at the contact.
        let gel_local = self.gel.point(q.u);
        let p_prev = prev_sensor.transform_from(&gel_local);
        let vp_world = (q.gel_point_world - p_prev) / h;
        let rt = self.object.rotation().transpose();
        let vp = rt * vp_world;
        let p = self.object.transform_to(&q.surface_point_world);
        let n = -(rt * q.normal_world);
        let (twist, mode) = motion_cone_twist(&p, &n, &vp, &self.params);
        if mode != ContactMode::Separating {
            self.object = self.object.retract(&(twist * h));
        }
        // Resolve what penetration is left by moving the object along the contact normal.
        for _ in 0..4 {
            let q = self.contact();
            if q.distance >= 0.0 {
                break;
            }
            let push = q.normal_world * q.distance; // away from the gel by the depth
            self.object = Pose2::new(
                self.object.x + push[0],
                self.object.y + push[1],
                self.object.theta,
            );
        }
        let left = self.contact().distance;
        if left < 0.0 {
            self.max_penetration = self.max_penetration.max(-left);
        }
        mode
    }
}
