//! Quasi-static planar pushing (docs/design.md §3): ellipsoidal limit surface, point contact with
//! friction μ and the motion cone, or support friction from a pressure distribution, with a
//! curved gel or a round probe as the pusher.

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

/// Golden-section search for the minimum of `f`, unimodal on the bracket `(a, b)`:
/// `iterations` shrinks by the golden ratio; returns the final bracket and the better of its
/// two interior points.
fn golden_section(
    f: impl Fn(f64) -> f64,
    (mut a, mut b): (f64, f64),
    iterations: usize,
) -> ((f64, f64), f64) {
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let mut c = b - g * (b - a);
    let mut d = a + g * (b - a);
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..iterations {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - g * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + g * (b - a);
            fd = f(d);
        }
    }
    ((a, b), if fc < fd { c } else { d })
}

/// Finds the gel point closest to (or deepest inside) the object.
pub fn query_contact(
    shape: &impl Outline,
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
    let bracket = ((best_u - step).max(-half), (best_u + step).min(half));
    let (_, u) = golden_section(dist_at, bracket, 40);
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
/// with inward normal `n`, all in the object frame (docs/design.md §3).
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

/// What pushes the object.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pusher {
    /// The tactile sensor's curved gel (its pose is the sensor pose).
    Gel(GelGeometry),
    /// A round probe of this radius (m) centred at the pusher pose; it translates, and its
    /// contact point is the object surface point nearest its centre.
    Probe {
        /// Radius (m).
        radius: f64,
    },
}

/// Finds the probe point closest to (or deepest inside) the object.
fn query_probe(shape: &impl Outline, object: &Pose2, probe: &Pose2, radius: f64) -> ContactQuery {
    let local = object.transform_to(&probe.translation());
    let (d, grad) = shape.sdf_with_gradient(&local);
    let rot = object.rotation();
    let normal_world = rot * grad;
    ContactQuery {
        u: 0.0,
        distance: d - radius,
        gel_point_world: probe.translation() - normal_world * radius,
        normal_world,
        surface_point_world: object.transform_from(&(local - grad * d)),
    }
}

/// Pushing simulation of one object (true outline `O`) by one pusher: a gel sensor or a round
/// probe.
#[derive(Clone, Debug)]
pub struct PushingSim<O = Body> {
    /// Object outline (the true one).
    pub shape: O,
    /// Support friction from a pressure distribution; `None`: the ellipsoidal limit surface of
    /// `params.c` (the estimator's own model).
    pub support: Option<SupportFriction>,
    /// Gel indentation at a push needing the full support friction (m); 0 = rigid gel.
    pub compliance: f64,
    /// Current indentation of the gel (m).
    pub indentation: f64,
    /// Physics of this sequence.
    pub params: PhysicsParams,
    /// What pushes.
    pub pusher: Pusher,
    /// Object pose (world).
    pub object: Pose2,
    /// Sensor (pusher) pose (world).
    pub sensor: Pose2,
    /// Largest penetration left after resolution so far (m).
    pub max_penetration: f64,
    /// Force of the last substep on the object (world, in units of the total support
    /// friction: 1 drags the object in pure translation).
    pub force: Vector2,
}

impl PushingSim<Body> {
    /// A simulation of a gel sensor pushing `shape`, at the given poses.
    pub fn new(
        shape: impl Into<Body>,
        params: PhysicsParams,
        gel: GelGeometry,
        object: Pose2,
        sensor: Pose2,
    ) -> Self {
        Self::with_pusher(shape.into(), params, Pusher::Gel(gel), object, sensor)
    }

    /// The gel (every `PushingSim<Body>` made by [`PushingSim::new`] has one).
    pub fn gel(&self) -> Option<&GelGeometry> {
        match &self.pusher {
            Pusher::Gel(g) => Some(g),
            Pusher::Probe { .. } => None,
        }
    }
}

impl<O: Outline> PushingSim<O> {
    /// A simulation of `pusher` pushing `shape`, at the given poses.
    pub fn with_pusher(
        shape: O,
        params: PhysicsParams,
        pusher: Pusher,
        object: Pose2,
        sensor: Pose2,
    ) -> Self {
        Self {
            shape,
            support: None,
            compliance: 0.0,
            indentation: 0.0,
            params,
            pusher,
            object,
            sensor,
            max_penetration: 0.0,
            force: Vector2::zeros(),
        }
    }

    /// The current contact query.
    pub fn contact(&self) -> ContactQuery {
        match &self.pusher {
            Pusher::Gel(gel) => query_contact(&self.shape, &self.object, &self.sensor, gel),
            Pusher::Probe { radius } => {
                query_probe(&self.shape, &self.object, &self.sensor, *radius)
            }
        }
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

    /// Velocity of the pusher's material point at the contact `q` (world).
    fn pusher_velocity(&self, q: &ContactQuery, prev_sensor: &Pose2, h: f64) -> Vector2 {
        match &self.pusher {
            Pusher::Gel(gel) => {
                let p_prev = prev_sensor.transform_from(&gel.point(q.u));
                (q.gel_point_world - p_prev) / h
            }
            Pusher::Probe { .. } => (self.sensor.translation() - prev_sensor.translation()) / h,
        }
    }

    fn substep(&mut self, prev_sensor: &Pose2, h: f64) -> ContactMode {
        let q = self.contact();
        self.force = Vector2::zeros();
        // A compliant gel is pressed in by `indentation`: the object rests that deep inside
        // the undeformed arc.
        if q.distance + self.indentation >= 0.0 {
            self.indentation = 0.0;
            return ContactMode::None;
        }
        let vp_world = self.pusher_velocity(&q, prev_sensor, h);
        let rt = self.object.rotation().transpose();
        let vp = rt * vp_world;
        let p = self.object.transform_to(&q.surface_point_world);
        let n = -(rt * q.normal_world);
        let (twist, mode) = match &self.support {
            None => {
                let (twist, mode) = motion_cone_twist(&p, &n, &vp, &self.params);
                // The wrench on the unit ellipsoid whose normal is the twist.
                let c2 = self.params.c * self.params.c;
                let s = (twist[0].powi(2) + twist[1].powi(2) + c2 * twist[2].powi(2)).sqrt();
                if s > 0.0 {
                    self.force = self.object.rotation() * Vector2::new(twist[0], twist[1]) / s;
                }
                (twist, mode)
            }
            Some(support) => {
                let (twist, mode, force) = support.pushing_twist(&p, &n, &vp, self.params.mu);
                // The indentation follows the normal force.
                self.indentation = self.compliance * force.dot(&n).clamp(0.0, 1.0);
                self.force = self.object.rotation() * force;
                (twist, mode)
            }
        };
        if mode != ContactMode::Separating {
            self.object = self.object.retract(&(twist * h));
        }
        // Resolve what penetration is left by moving the object along the contact normal.
        for _ in 0..4 {
            let q = self.contact();
            let depth = q.distance + self.indentation;
            if depth >= 0.0 {
                break;
            }
            let push = q.normal_world * depth; // away from the gel by the depth
            self.object = Pose2::new(
                self.object.x + push[0],
                self.object.y + push[1],
                self.object.theta,
            );
        }
        let left = self.contact().distance + self.indentation;
        if left < 0.0 {
            self.max_penetration = self.max_penetration.max(-left);
        }
        mode
    }
}

/// A planar outline the contact query and the renderer can probe.
pub trait Outline {
    /// Signed distance (m, positive outside).
    fn sdf(&self, p: &Vector2) -> f64;
    /// Signed distance and its gradient.
    fn sdf_with_gradient(&self, p: &Vector2) -> (f64, Vector2);
}

impl Outline for Shape {
    fn sdf(&self, p: &Vector2) -> f64 {
        Shape::sdf(self, p)
    }
    fn sdf_with_gradient(&self, p: &Vector2) -> (f64, Vector2) {
        Shape::sdf_with_gradient(self, p)
    }
}

impl Outline for touchtrack_geometry::ObjectOutline {
    fn sdf(&self, p: &Vector2) -> f64 {
        touchtrack_geometry::ObjectOutline::sdf(self, p)
    }
    fn sdf_with_gradient(&self, p: &Vector2) -> (f64, Vector2) {
        touchtrack_geometry::ObjectOutline::sdf_with_gradient(self, p)
    }
}

impl Outline for Body {
    fn sdf(&self, p: &Vector2) -> f64 {
        Body::sdf(self, p)
    }
    fn sdf_with_gradient(&self, p: &Vector2) -> (f64, Vector2) {
        Body::sdf_with_gradient(self, p)
    }
}

/// The object's true outline in the simulator: a shape whose corners may be rounded (a
/// rectangle's, by `corner_radius`). The estimator never sees it; it knows the nominal shape.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Body {
    /// The outline (true dimensions).
    pub shape: Shape,
    /// Corner rounding radius (m; rectangles only, 0 = sharp).
    pub corner_radius: f64,
}

impl From<Shape> for Body {
    fn from(shape: Shape) -> Body {
        Body {
            shape,
            corner_radius: 0.0,
        }
    }
}

impl Body {
    /// The rectangle the rounded one is offset from (the shape itself when sharp).
    fn core(&self) -> Option<Shape> {
        match self.shape {
            Shape::Rect { width, height } if self.corner_radius > 0.0 => Some(Shape::Rect {
                width: (width - 2.0 * self.corner_radius).max(1e-6),
                height: (height - 2.0 * self.corner_radius).max(1e-6),
            }),
            _ => None,
        }
    }

    /// Signed distance (m, positive outside).
    pub fn sdf(&self, p: &Vector2) -> f64 {
        match self.core() {
            Some(core) => core.sdf(p) - self.corner_radius,
            None => self.shape.sdf(p),
        }
    }

    /// Signed distance and its gradient.
    pub fn sdf_with_gradient(&self, p: &Vector2) -> (f64, Vector2) {
        match self.core() {
            Some(core) => {
                let (d, g) = core.sdf_with_gradient(p);
                (d - self.corner_radius, g)
            }
            None => self.shape.sdf_with_gradient(p),
        }
    }
}

/// Support friction from a pressure distribution: point supports `p_k` carrying
/// `m_k = μ_k·w_k` of the object's weight-times-friction (Σ w_k = 1), as Zhou et al. (2017)
/// model the unknown support-pressure distribution. The quasi-static motion under a pusher is
/// the exact one for that distribution (maximal dissipation): no ellipsoid is assumed.
#[derive(Clone, Debug, PartialEq)]
pub struct SupportFriction {
    points: Vec<Vector2>,
    m: Vec<f64>,
}

/// Below this speed (m/s) a support point's velocity direction is smoothed (a numerical
/// regularisation of |v| at v = 0, far below any pushing speed).
const SPEED_EPS: f64 = 1e-9;

impl SupportFriction {
    /// Supports at `points` with pressure weights `weights` (normalised to sum 1) and friction
    /// coefficients `mu`.
    pub fn new(points: &[Vector2], weights: &[f64], mu: &[f64]) -> SupportFriction {
        let total: f64 = weights.iter().sum();
        SupportFriction {
            points: points.to_vec(),
            m: weights.iter().zip(mu).map(|(w, u)| w / total * u).collect(),
        }
    }

    fn point_velocity(p: &Vector2, v: &Vector3) -> Vector2 {
        touchtrack_geometry::point_velocity(p, &Vector2::new(v[0], v[1]), v[2])
    }

    /// Frictional power dissipated by the body twist `v` (body frame `[vx, vy, ω]`), ≥ 0.
    pub fn dissipation(&self, v: &Vector3) -> f64 {
        self.points
            .iter()
            .zip(&self.m)
            .map(|(p, m)| m * Self::point_velocity(p, v).norm())
            .sum()
    }

    /// The wrench `[fx, fy, τ]` a pusher must apply to keep the body moving at `v` (the
    /// support friction's opposite); its power `w·v` equals [`Self::dissipation`].
    pub fn applied_wrench(&self, v: &Vector3) -> Vector3 {
        let supports = self.points.iter().copied().zip(self.m.iter().copied());
        touchtrack_geometry::support_wrench(supports, &Vector2::new(v[0], v[1]), v[2], SPEED_EPS)
    }

    /// Gradient and Hessian of the (regularised) dissipation at `v`.
    fn derivatives(&self, v: &Vector3) -> (Vector3, touchtrack_geometry::Matrix3) {
        let mut g = Vector3::zeros();
        let mut h = touchtrack_geometry::Matrix3::zeros();
        for (p, m) in self.points.iter().zip(&self.m) {
            let pv = Self::point_velocity(p, v);
            let s = (pv.norm_squared() + SPEED_EPS * SPEED_EPS).sqrt();
            // ∂v_k/∂V = [[1, 0, −y], [0, 1, x]].
            let j = nalgebra::Matrix2x3::new(1.0, 0.0, -p[1], 0.0, 1.0, p[0]);
            g += j.transpose() * (pv / s) * *m;
            let inner = (nalgebra::Matrix2::identity() - pv * pv.transpose() / (s * s)) / s;
            h += j.transpose() * inner * j * *m;
        }
        (g, h)
    }

    /// The body twist when the contact point `c` (body frame) moves with the pusher at `vp`
    /// (sticking): the twist of least dissipation among those with that contact velocity.
    pub fn sticking_twist(&self, c: &Vector2, vp: &Vector2) -> Vector3 {
        let at = |w: f64| Vector3::new(vp[0] + w * c[1], vp[1] - w * c[0], w);
        let spread: f64 = self
            .points
            .iter()
            .zip(&self.m)
            .map(|(p, m)| m * (p - c).norm())
            .sum::<f64>()
            .max(1e-12);
        let total: f64 = self.m.iter().sum();
        let bound = 2.0 * vp.norm() * total / spread + 1e-12;
        // P(ω) is convex along the line: golden-section search on its bracket.
        let ((a, b), _) = golden_section(|w| self.dissipation(&at(w)), (-bound, bound), 80);
        // Golden section resolves ω only to √ε of the flat minimum: polish with Newton
        // along the line.
        let dir = Vector3::new(c[1], -c[0], 1.0);
        let mut w = 0.5 * (a + b);
        for _ in 0..4 {
            let (g, h) = self.derivatives(&at(w));
            let curvature = dir.dot(&(h * dir));
            if curvature <= 0.0 {
                break;
            }
            let next = w - dir.dot(&g) / curvature;
            // Equal within rounding is the flat bottom Newton is here for.
            if self.dissipation(&at(next)) > self.dissipation(&at(w)) * (1.0 + 1e-12) {
                break;
            }
            w = next;
        }
        at(w)
    }

    /// The body twist `v` (scaled so that `w·v = 1`) a pusher wrench `w` produces: the normal
    /// of the limit surface at `w`, found as the least dissipation under `w·v = 1`.
    pub fn twist_for_wrench(&self, w: &Vector3) -> Vector3 {
        let n2 = w.norm_squared().max(1e-300);
        let v0 = w / n2;
        // An orthonormal basis of the plane w·v = 0.
        let wn = w / n2.sqrt();
        let seed = if wn[0].abs() < 0.9 {
            Vector3::new(1.0, 0.0, 0.0)
        } else {
            Vector3::new(0.0, 1.0, 0.0)
        };
        let e1 = (seed - wn * wn.dot(&seed)).normalize();
        let e2 = wn.cross(&e1);
        let basis = nalgebra::Matrix3x2::from_columns(&[e1, e2]);
        let mut z = nalgebra::Vector2::<f64>::zeros();
        let value = |z: &nalgebra::Vector2<f64>| self.dissipation(&(v0 + basis * z));
        for _ in 0..60 {
            let v = v0 + basis * z;
            let (g3, h3) = self.derivatives(&v);
            let g = basis.transpose() * g3;
            let h = basis.transpose() * h3 * basis
                + nalgebra::Matrix2::identity() * 1e-12 * (1.0 + h3.trace());
            let Some(step) = h.lu().solve(&(-g)) else {
                break;
            };
            // Backtracking keeps Newton monotone where |v_k| has kinks.
            let f0 = value(&z);
            let mut t = 1.0;
            while t > 1e-8 && value(&(z + step * t)) > f0 {
                t *= 0.5;
            }
            z += step * t;
            if (step * t).norm() < 1e-13 * (1.0 + z.norm()) {
                break;
            }
        }
        v0 + basis * z
    }

    /// Object twist (body frame) for a pusher moving at `vp` at contact point `p` with inward
    /// normal `n` and pusher friction `mu`, all in the object frame; with the applied force
    /// (normalised by the total support friction, so a pure translation needs 1).
    pub fn pushing_twist(
        &self,
        p: &Vector2,
        n: &Vector2,
        vp: &Vector2,
        mu: f64,
    ) -> (Vector3, ContactMode, Vector2) {
        if vp.dot(n) <= 0.0 {
            return (Vector3::zeros(), ContactMode::Separating, Vector2::zeros());
        }
        let total: f64 = self.m.iter().sum::<f64>().max(1e-300);
        let stick = self.sticking_twist(p, vp);
        let w = self.applied_wrench(&stick);
        let f = Vector2::new(w[0], w[1]);
        let cross = |a: &Vector2, b: &Vector2| a[0] * b[1] - a[1] * b[0];
        let alpha = mu.atan();
        if f.dot(n) >= alpha.cos() * f.norm() {
            return (stick, ContactMode::Sticking, f / total);
        }
        // Outside the friction cone: the force lies on the edge it left by, and the contact
        // slides.
        let side = if cross(n, &f) >= 0.0 { alpha } else { -alpha };
        let (s, c) = side.sin_cos();
        let edge = Vector2::new(c * n[0] - s * n[1], s * n[0] + c * n[1]);
        let wrench = Vector3::new(edge[0], edge[1], p[0] * edge[1] - p[1] * edge[0]);
        let v = self.twist_for_wrench(&wrench);
        let vc = Self::point_velocity(p, &v);
        let along = vc.dot(n);
        if along <= 0.0 {
            return (Vector3::zeros(), ContactMode::Separating, Vector2::zeros());
        }
        let scale = vp.dot(n) / along;
        // Power balance fixes the force's size: f·v_c = P(v).
        let v = v * scale;
        let force =
            edge * (self.dissipation(&v) / edge.dot(&Self::point_velocity(p, &v)).max(1e-300));
        (v, ContactMode::Sliding, force / total)
    }
}
