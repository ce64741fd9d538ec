//! Pushing with a round probe (docs/design.md §6 generalised): the contact point is the object surface
//! point nearest the probe centre, not the pusher's reference point, and the contact may be
//! sticking (the paper's model), frictionless, along a measured force, or sticking-or-sliding
//! with a friction coefficient μ (the motion cone of Mason and Lynch: a pusher motion outside
//! the cone slides along its edge), on the ellipsoidal limit surface or the exact one of point
//! supports ([`crate::SupportLimitSurface`]). A radius of 0 is the gel pusher, whose contact
//! point is the sensor's reference point. The motion cone is written here by hand (no crate
//! has it).

use crate::factors::labels;
use crate::factors::SignedDistance;
use crate::limit_surface::SupportLimitSurface;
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
    /// Coulomb friction μ at the contact on the ellipsoidal limit surface: a pusher motion
    /// inside the motion cone sticks (the paper's model), one outside it slides along the
    /// surface with the force on the friction cone's edge; the object moves as
    /// [`motion_cone_twist`] predicts. μ → ∞ is `sticking`, μ = 0 `frictionless`.
    Sliding,
}

impl ContactModel {
    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            ContactModel::Sticking => "sticking",
            ContactModel::Frictionless => "frictionless",
            ContactModel::Measured => "measured",
            ContactModel::Sliding => "sliding",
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
///   of `o_t`) in place of `n` in the first two rows;
/// - sliding: the sticking rows with `v*_c`, the contact velocity of the motion cone's
///   prediction ([`motion_cone_in_contact`] of `V_p` at friction μ), for `V_p`: equal to it
///   inside the cone, sliding along the surface outside it. For a curved gel
///   ([`Self::with_gel_radius`]) `p` is where the gel's arc meets the surface.
///
/// With an exact limit surface ([`Self::with_support`]) the ellipsoid's wrench `(v, c²ω)`
/// in those rows becomes `W̃(V)`, the wrench the supports' friction needs at the twist, scaled
/// to the twist's size ([`SupportLimitSurface::scaled_wrench`]), all about the frame's
/// origin: sticking `[v + ω×p − V_p, p × W̃_v − W̃_ω]`, frictionless and measured `[f × W̃_v,
/// (W̃_ω − (p×f)(f·W̃_v))/c, (v + ω×p − V_p)·n]`. On an ellipsoidal surface they are the rows
/// above.
///
/// The residual goes through the SDF's gradient, whose derivative (the outline's curvature) a
/// sampled grid does not have, so the Jacobians are central differences on the manifold
/// (12 evaluations of a few SDF queries), checked against the analytic sticking factor.
#[derive(Clone, Debug)]
pub struct ProbePushFactor {
    /// `(o_{t−1}, o_t, e_{t−1}, e_t)`, then the physics variable's key if estimated.
    keys: Vec<Key>,
    c_squared: f64,
    model: ContactModel,
    sdf: Arc<dyn SignedDistance>,
    noise: NoiseModel,
    /// Measured force on the object (world), for [`ContactModel::Measured`].
    force: Option<Vector2>,
    /// Pusher–object friction μ, for [`ContactModel::Sliding`].
    friction: f64,
    /// The centre of friction in the object frame (the frame's origin unless told).
    centre: Vector2,
    /// Half-angle of the pusher's own normals about its pushing axis (rad; `None`: a round
    /// probe, every normal): the contact normal is one both bodies have.
    normal_range: Option<f64>,
    /// Radius of a curved gel's arc about the pusher's axis (m; `None`: the contact is the
    /// surface point nearest the reference point, as for a round probe).
    gel_radius: Option<f64>,
    /// The exact limit surface of these supports in place of the ellipsoid (sticking,
    /// frictionless and measured contacts), moved to the centre of friction and scaled to c.
    support: Option<Arc<SupportLimitSurface>>,
    /// The step on which the pusher reaches the object ([`Self::with_first_contact`]).
    first_contact: bool,
}

/// The object's displacement `(v, ω)` (frame of the object) that a pusher displacement `vp`
/// at contact point `p` with inward normal `n` causes, on the ellipsoidal limit surface of
/// ratio² `c2` with Coulomb friction `mu` at the contact (Lynch and Mason's motion cone).
///
/// The force `f` is what it takes for the contact to stick: with `u = (−p_y, p_x)` the contact
/// moves at `M·f`, `M = I + u·uᵀ/c²`, so `f = M⁻¹·vp`. Inside the friction cone
/// (`|f·t| ≤ μ·f·n`) the object moves with `(f, u·f/c²)`; outside, the force lies on the
/// cone's edge on the side it left by, scaled so the normal velocities agree, and the contact
/// slides. A pusher moving off the surface moves nothing. Continuous in every argument; a
/// kink where the contact starts to slide.
pub fn motion_cone_twist(p: &Vector2, n: &Vector2, vp: &Vector2, c2: f64, mu: f64) -> Vector3 {
    if (p_inverse_force(p, vp, c2)).dot(n) <= 0.0 || vp.dot(n) <= 0.0 {
        return Vector3::zeros();
    }
    motion_cone_in_contact(p, n, vp, c2, mu)
}

/// The force (up to scale) that makes the contact at `p` move with `vp`: `M⁻¹·vp`.
fn p_inverse_force(p: &Vector2, vp: &Vector2, c2: f64) -> Vector2 {
    let u = Vector2::new(-p[1], p[0]);
    vp - u * (u.dot(vp) / (c2 + u.norm_squared()))
}

/// [`motion_cone_twist`] for a contact known to hold (the detector says so): a pusher
/// displacement that reads as pulling (measurement noise on a slow push) moves the object
/// as the opposite push would, backwards (`V(−vp) = −V(vp)`), as the paper's linear factor
/// does, instead of not at all — no flat region where the residual's gradient vanishes.
pub fn motion_cone_in_contact(p: &Vector2, n: &Vector2, vp: &Vector2, c2: f64, mu: f64) -> Vector3 {
    let u = Vector2::new(-p[1], p[0]);
    let twist = |f: &Vector2| Vector3::new(f[0], f[1], u.dot(f) / c2);
    let contact_velocity = |f: &Vector2| f + u * (u.dot(f) / c2);
    let stick = p_inverse_force(p, vp, c2);
    let t = Vector2::new(-n[1], n[0]);
    let (normal, tangential) = (stick.dot(n), stick.dot(&t));
    if tangential.abs() <= mu * normal.abs() {
        return twist(&stick);
    }
    let edge = n * normal.signum() + t * (mu * tangential.signum());
    let along = contact_velocity(&edge).dot(n);
    if along.abs() <= 1e-12 {
        return twist(&stick);
    }
    twist(&edge) * (vp.dot(n) / along)
}

/// `n` turned towards `axis` until it is within `half_angle` of it (both unit vectors).
fn clamp_direction(n: &Vector2, axis: &Vector2, half_angle: f64) -> Vector2 {
    let angle = (axis[0] * n[1] - axis[1] * n[0]).atan2(axis.dot(n));
    let a = angle.clamp(-half_angle, half_angle);
    if a == angle {
        return *n;
    }
    let (s, c) = a.sin_cos();
    Vector2::new(c * axis[0] - s * axis[1], s * axis[0] + c * axis[1])
}

/// Tangent step of the central differences (rad or m): the residuals are smooth at 1e-9 m.
const STEP: f64 = 1e-7;

/// Jacobians of `residual` by central differences in every tangent direction of every pose;
/// `difference` maps `r(x + h) − r(x − h)` (e.g. wraps an angle).
pub(crate) fn central_differences(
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
            keys: keys.to_vec(),
            c_squared,
            model,
            sdf,
            noise,
            force: None,
            friction: 0.0,
            centre: Vector2::zeros(),
            normal_range: None,
            gel_radius: None,
            support: None,
            first_contact: false,
        })
    }

    /// For a curved pusher whose normals span `half_angle` about its pushing axis (the gel):
    /// the contact normal is the object's normal turned into that range. On a face the
    /// sensor meets within its range the two agree; at a vertex, whose normals fan out, the
    /// contact takes the nearest normal the gel has instead of a face's the gel may not touch.
    pub fn with_normal_range(mut self, half_angle: f64) -> Self {
        self.normal_range = (half_angle.is_finite() && half_angle > 0.0).then_some(half_angle);
        self
    }

    /// With the exact limit surface of `support` in place of the ellipsoid of c (the
    /// sliding contact's motion cone stays the ellipsoid's). The supports are moved to the
    /// centre of friction and scaled so that their ellipsoid's c is the factor's.
    pub fn with_support(mut self, support: Option<Arc<SupportLimitSurface>>) -> Self {
        self.support = support;
        self
    }

    /// A curved gel of arc radius `radius` (m) about the pusher's axis: the contact is
    /// where the gel's arc meets the surface, the surface point nearest its centre of
    /// curvature `q − r·axis`. That is where the two normals are opposite, which on a flat face
    /// lies `r·sin φ` along it from the reference point's foot, φ being the sensor's tilt to the
    /// face.
    pub fn with_gel_radius(mut self, radius: f64) -> Self {
        self.gel_radius = (radius.is_finite() && radius > 0.0).then_some(radius);
        self
    }

    /// Where the pusher at `q` (object frame; `axis` its pushing axis there) touches: the
    /// point the contact is sought from, and the SDF's value and gradient there.
    fn contact_query(&self, q: &Vector2, axis: &Vector2) -> (Vector2, f64, Vector2) {
        let from = match self.gel_radius {
            Some(r) => q - axis * r,
            None => *q,
        };
        let (d, g) = self.sdf.distance(&from);
        (from, d, g)
    }

    /// As the step on which the pusher reaches the object (used by [`ContactModel::Sliding`]):
    /// the object rested until the pusher closed the gap it started the step at, so only the
    /// rest of the pusher's motion pushes ([`Self::pushing_fraction`]); a whole step's push
    /// would overstate the motion.
    pub fn with_first_contact(mut self, first: bool) -> Self {
        self.first_contact = first;
        self
    }

    /// The fraction of the pusher's motion `vp` (object frame) that pushes on the first step
    /// of contact: what is left once the pusher at `e0` has closed its gap to the object at
    /// `o0` along the inward normal `n` (1 when it started in contact, 0 when it does not reach
    /// the surface).
    fn pushing_fraction(&self, o0: &Pose2, e0: &Pose2, vp: &Vector2, n: &Vector2) -> f64 {
        let rat = o0.rotation().transpose();
        let q0 = rat * (e0.translation() - o0.translation());
        let axis0: Vector2 = (rat * e0.rotation()).column(0).into();
        let (_, d0, _) = self.contact_query(&q0, &axis0);
        let gap = (d0 - self.gel_radius.unwrap_or(0.0)).max(0.0);
        let approach = vp.dot(n);
        match (gap > 0.0, approach > 0.0) {
            (false, _) => 1.0,
            (true, false) => 0.0,
            (true, true) => (1.0 - gap / approach).clamp(0.0, 1.0),
        }
    }

    /// With pusher–object friction `mu` (≥ 0; used by [`ContactModel::Sliding`]).
    pub fn with_friction(mut self, mu: f64) -> Self {
        self.friction = if mu.is_finite() { mu.max(0.0) } else { 0.0 };
        self
    }

    /// With the physics estimated in the graph: the vector variable `key` holds
    /// `[δx, δy, s]`, the centre of friction's offset from the given one (object frame, m)
    /// and the log of c's ratio to the given c.
    pub fn with_physics(mut self, key: Key) -> Self {
        self.keys.truncate(4);
        self.keys.push(key);
        self
    }

    /// With the centre of friction at `centre` (object frame): the limit surface is about it.
    pub fn with_centre(mut self, centre: Vector2) -> Self {
        if centre.iter().all(|x| x.is_finite()) {
            self.centre = centre;
        }
        self
    }

    /// With the force measured on the object at this step (world frame; used by
    /// [`ContactModel::Measured`]).
    pub fn with_force(mut self, force: Option<Vector2>) -> Self {
        self.force = force.filter(|f| f.norm() > 0.0 && f.iter().all(|x| x.is_finite()));
        self
    }

    /// The exact surface's scaled wrench at the object poses of `poses` (as the residual
    /// computes it).
    fn exact_wrench(
        &self,
        support: &SupportLimitSurface,
        poses: &[Pose2; 4],
        physics: [f64; 3],
    ) -> Vector3 {
        let [a, b, ..] = poses;
        let centre = self.centre + Vector2::new(physics[0], physics[1]);
        let c = (self.c_squared * (2.0 * physics[2]).exp()).sqrt();
        let v0 = b.rotation().transpose() * (b.translation() - a.translation());
        let w = wrap_angle(b.theta - a.theta);
        support.scaled_wrench(&v0, w, &centre, c / support.c(), c)
    }

    /// The force's direction in the object frame (`rbt`: the object's rotation transposed):
    /// the measured one for [`ContactModel::Measured`] where there is one, else `normal`.
    fn force_direction(&self, rbt: &touchtrack_geometry::Matrix2, normal: &Vector2) -> Vector2 {
        match (self.model, self.force) {
            (ContactModel::Measured, Some(fw)) => (rbt * fw).normalize(),
            _ => *normal,
        }
    }

    /// The residual at explicit poses `(o_{t−1}, o_t, e_{t−1}, e_t)`.
    pub fn residual(&self, poses: &[Pose2; 4]) -> [f64; 3] {
        self.residual_with(poses, [0.0; 3])
    }

    /// The residual with the physics variable at `[δx, δy, s]` ([`Self::with_physics`]).
    pub fn residual_with(&self, poses: &[Pose2; 4], physics: [f64; 3]) -> [f64; 3] {
        self.residual_reusing(poses, physics, None)
    }

    /// [`Self::residual_with`], taking the exact surface's wrench from `known` when the
    /// object poses are the ones it was computed at (the Jacobians' steps of the sensor poses
    /// leave the object's twist, and so the wrench, as they were).
    fn residual_reusing(
        &self,
        poses: &[Pose2; 4],
        physics: [f64; 3],
        known: Option<&([Pose2; 2], Vector3)>,
    ) -> [f64; 3] {
        let [a, b, e0, e1] = poses;
        let centre = self.centre + Vector2::new(physics[0], physics[1]);
        let c_squared = self.c_squared * (2.0 * physics[2]).exp();
        let rbt = b.rotation().transpose();
        let v = rbt * (b.translation() - a.translation());
        let w = wrap_angle(b.theta - a.theta);
        let vp = rbt * (e1.translation() - e0.translation());
        let q = rbt * (e1.translation() - b.translation());
        let axis: Vector2 = (rbt * e1.rotation()).column(0).into();
        let (from, d, g) = self.contact_query(&q, &axis);
        // About the centre of friction: the contact point from it, the velocity of it.
        let p = from - g * d - centre;
        let v = v + Vector2::new(-w * centre[1], w * centre[0]);
        let cross = |x: &Vector2, y: &Vector2| x[0] * y[1] - x[1] * y[0];
        let contact_velocity = Vector2::new(v[0] - w * p[1], v[1] + w * p[0]);
        if let (Some(support), false) = (&self.support, self.model == ContactModel::Sliding) {
            // The same rows about the frame's origin, with the exact surface's wrench W̃ in
            // place of the ellipsoid's (v, c²ω).
            let c = c_squared.sqrt();
            let p0 = from - g * d;
            let wt = match known {
                Some((ab, wt)) if ab[0] == *a && ab[1] == *b => *wt,
                _ => self.exact_wrench(support, poses, physics),
            };
            let wv = Vector2::new(wt[0], wt[1]);
            return match self.model {
                ContactModel::Sticking => {
                    let r = contact_velocity - vp;
                    [r[0], r[1], cross(&p0, &wv) - wt[2]]
                }
                _ => {
                    let f = self.force_direction(&rbt, &(-g));
                    [
                        cross(&f, &wv),
                        (wt[2] - cross(&p0, &f) * f.dot(&wv)) / c,
                        (contact_velocity - vp).dot(&(-g)),
                    ]
                }
            };
        }
        match self.model {
            ContactModel::Sticking => {
                let r = contact_velocity - vp;
                [r[0], r[1], cross(&p, &v) - c_squared * w]
            }
            ContactModel::Sliding => {
                // The paper's rows with the contact's predicted velocity in place of the
                // pusher's: equal to it while sticking, lagging it along the surface when
                // sliding. μ → ∞ is the sticking factor.
                let n = match self.normal_range {
                    Some(half) => clamp_direction(&(-g), &axis, half),
                    None => -g,
                };
                let vp = match self.first_contact {
                    true => vp * self.pushing_fraction(a, e0, &vp, &n),
                    false => vp,
                };
                let m = motion_cone_in_contact(&p, &n, &vp, c_squared, self.friction);
                let predicted = Vector2::new(m[0] - m[2] * p[1], m[1] + m[2] * p[0]);
                let r = contact_velocity - predicted;
                [r[0], r[1], cross(&p, &v) - c_squared * w]
            }
            ContactModel::Frictionless | ContactModel::Measured => {
                let n = -g;
                let f = self.force_direction(&rbt, &n);
                let c = c_squared.sqrt();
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
    fn label(&self) -> &'static str {
        labels::PUSHING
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
        let mut poses = [Pose2::identity(); 4];
        for (k, (p, key)) in poses.iter_mut().zip(&self.keys).enumerate() {
            *p = vars[k].pose2_for(*key)?;
        }
        let physics = match self.keys.get(4) {
            Some(&key) => physics_of(vars[4], key)?,
            None => [0.0; 3],
        };
        residual.copy_from_slice(&self.residual_with(&poses, physics));
        if let Some(js) = jacobians {
            let (pose_js, physics_j) = js.split_at_mut(4);
            let known = self
                .support
                .as_ref()
                .map(|s| ([poses[0], poses[1]], self.exact_wrench(s, &poses, physics)));
            let r = |p: &[Pose2]| {
                self.residual_reusing(&[p[0], p[1], p[2], p[3]], physics, known.as_ref())
                    .to_vec()
            };
            central_differences(&poses, pose_js, r, |d| d);
            if let Some(j) = physics_j.first_mut() {
                for c in 0..3 {
                    let (mut plus, mut minus) = (physics, physics);
                    plus[c] += STEP;
                    minus[c] -= STEP;
                    let (rp, rm) = (
                        self.residual_with(&poses, plus),
                        self.residual_with(&poses, minus),
                    );
                    for r in 0..3 {
                        j[(r, c)] = (rp[r] - rm[r]) / (2.0 * STEP);
                    }
                }
            }
        }
        Ok(())
    }
}

/// A finite `N`-vector variable at `key` (`what` names it in the error).
fn vector_of<const N: usize>(var: &Variable, key: Key, what: &str) -> Result<[f64; N], GraphError> {
    var.as_vector()
        .and_then(|v| <[f64; N]>::try_from(v.as_slice()).ok())
        .filter(|v| v.iter().all(|x| x.is_finite()))
        .ok_or_else(|| GraphError::WrongVariable {
            key,
            expected: what.into(),
        })
}

/// The physics variable `[δx, δy, s]` of a pushing factor.
fn physics_of(var: &Variable, key: Key) -> Result<[f64; 3], GraphError> {
    vector_of(var, key, "the physics vector [δx, δy, s]")
}

/// Contact-force direction factor on `(o_t, e_t)`: the force measured on the object lies
/// along the inward surface normal at the contact (within the friction cone, whose half-angle
/// the noise σ stands for). Residual: `wrap(∠(R_oᵀ f) − ∠n(q))`, `q = o⁻¹·xy(e)`. It is the
/// direct evidence of the object's orientation that a force sensor gives on a flat face.
/// With Coulomb friction μ ([`Self::with_slip_friction`], on `(o_t, e_t, o_{t−1}, e_{t−1})`)
/// the force leans off the normal by `atan μ · tanh(s / ε)`, towards the probe's slip `s`
/// along the surface relative to the object over the step (`q_t − q_{t−1}` along the
/// tangent), `ε` [`SLIP_FRACTION`] of the probe's step: on the friction cone's edge while it
/// slides, along the normal while it sticks.
/// Jacobians by central differences, as for [`ProbePushFactor`].
#[derive(Clone, Debug)]
pub struct ContactForceFactor {
    /// `(o_t, e_t)`, then `(o_{t−1}, e_{t−1})` with slip friction.
    keys: Vec<Key>,
    force: Vector2,
    /// Half-angle of the friction cone inside which the residual is zero (rad).
    dead_zone: f64,
    /// Coulomb μ of the slip-signed lean (0: none).
    friction: f64,
    /// Whether a fifth key, a 1-vector `m`, scales μ by `eᵐ` (μ estimated with the poses).
    friction_variable: bool,
    sdf: Arc<dyn SignedDistance>,
    noise: NoiseModel,
}

/// The slip speed, as a fraction of the probe's own over the step, at which the contact
/// force's lean reaches tanh(1) of the friction angle: a sticking probe's slip is the
/// estimate's noise, a sliding one's a sizable part of its motion (0.05 and 0.3 measured on
/// validation pushes; 0.3 better).
pub const SLIP_FRACTION: f64 = 0.3;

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
            keys: keys.to_vec(),
            force,
            dead_zone: 0.0,
            friction: 0.0,
            friction_variable: false,
            sdf,
            noise,
        })
    }

    /// With Coulomb friction `mu` (≥ 0) at the contact, the force leaning towards the
    /// probe's slip since the step `previous` (`(o_{t−1}, e_{t−1})`), which joins the keys.
    pub fn with_slip_friction(mut self, mu: f64, previous: [Key; 2]) -> Self {
        if mu.is_finite() && mu > 0.0 {
            self.friction = mu;
            self.keys.truncate(2);
            self.keys.extend(previous);
        }
        self
    }

    /// With the slip friction's μ a variable: `key` holds `m` (a 1-vector), the factor's μ is
    /// `μ·eᵐ`, positive whatever `m` (after [`Self::with_slip_friction`]; else no change).
    pub fn with_friction_variable(mut self, key: Key) -> Self {
        if self.friction > 0.0 && self.keys.len() == 4 {
            self.friction_variable = true;
            self.keys.push(key);
        }
        self
    }

    /// With a friction cone of half-angle `dead_zone` (rad): a force anywhere inside it costs
    /// nothing (`max(|angle| − dead_zone, 0)`), as a friction of `tan(dead_zone)` allows.
    pub fn with_dead_zone(mut self, dead_zone: f64) -> Self {
        self.dead_zone = dead_zone.max(0.0);
        self
    }

    /// The residual at explicit poses `(o_t, e_t)` (no slip friction).
    pub fn residual(&self, o: &Pose2, e: &Pose2) -> f64 {
        self.residual_after(o, e, None)
    }

    /// The residual at `(o_t, e_t)`, with `(o_{t−1}, e_{t−1})` for the slip friction.
    pub fn residual_after(&self, o: &Pose2, e: &Pose2, previous: Option<(&Pose2, &Pose2)>) -> f64 {
        self.residual_with_friction(o, e, previous, self.friction)
    }

    /// [`Self::residual_after`] at Coulomb μ `mu` (the estimated one).
    pub fn residual_with_friction(
        &self,
        o: &Pose2,
        e: &Pose2,
        previous: Option<(&Pose2, &Pose2)>,
        mu: f64,
    ) -> f64 {
        let q = o.transform_to(&e.translation());
        let (_, g) = self.sdf.distance(&q);
        let f = o.rotation().transpose() * self.force;
        let mut angle = wrap_angle(f[1].atan2(f[0]) - (-g[1]).atan2(-g[0]));
        if let (Some((o0, e0)), true) = (previous, mu > 0.0) {
            let slip = (q - o0.transform_to(&e0.translation())).dot(&Vector2::new(g[1], -g[0]));
            let eps = SLIP_FRACTION * (e.translation() - e0.translation()).norm() + 1e-7;
            angle = wrap_angle(angle - mu.atan() * (slip / eps).tanh());
        }
        angle.signum() * (angle.abs() - self.dead_zone).max(0.0)
    }
}

impl Factor for ContactForceFactor {
    fn label(&self) -> &'static str {
        labels::CONTACT_FORCE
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
        let n_poses = self.keys.len() - usize::from(self.friction_variable);
        let mut poses = Vec::with_capacity(n_poses);
        for (var, key) in vars.iter().zip(&self.keys).take(n_poses) {
            poses.push(var.pose2_for(*key)?);
        }
        let m = match self.friction_variable {
            true => vector_of::<1>(
                vars[n_poses],
                self.keys[n_poses],
                "the friction's [ln(μ/μ₀)]",
            )?[0],
            false => 0.0,
        };
        let r = |p: &[Pose2], m: f64| match p {
            [o, e, o0, e0] => {
                self.residual_with_friction(o, e, Some((o0, e0)), self.friction * m.exp())
            }
            _ => self.residual(&p[0], &p[1]),
        };
        residual[0] = r(&poses, m);
        if let Some(js) = jacobians {
            central_differences(&poses, &mut js[..n_poses], |p| vec![r(p, m)], wrap_angle);
            if self.friction_variable {
                let d = wrap_angle(r(&poses, m + STEP) - r(&poses, m - STEP));
                js[n_poses][(0, 0)] = d / (2.0 * STEP);
            }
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
    fn slip_friction_leans_the_force_towards_the_slip_and_not_while_sticking() {
        let square = Shape::Rect {
            width: 0.1,
            height: 0.1,
        };
        let mu = 0.2;
        // The probe on the left face (inward normal +x, tangent (g_y, −g_x) = −y), the
        // object at rest.
        let o = Pose2::identity();
        let e0 = Pose2::new(-0.055, 0.01, 0.0);
        let lean = |angle: f64| Vector2::new(angle.cos(), angle.sin());
        let f = |force: Vector2| {
            ContactForceFactor::new(
                [object_key(1), sensor_key(1)],
                force,
                Arc::new(square),
                NoiseModel::isotropic(1, 0.1).unwrap(),
            )
            .unwrap()
            .with_slip_friction(mu, [object_key(0), sensor_key(0)])
        };
        // Pushing straight in, the probe sticks: the force along the normal costs nothing.
        let e_in = Pose2::new(-0.054, 0.01, 0.0);
        assert!(
            f(lean(0.0))
                .residual_after(&o, &e_in, Some((&o, &e0)))
                .abs()
                < 1e-9
        );
        // Sliding along −y (the tangent): the force leans atan μ towards −y.
        let e_slide = Pose2::new(-0.054, 0.008, 0.0);
        let towards = f(lean(-mu.atan()));
        let r = towards.residual_after(&o, &e_slide, Some((&o, &e0)));
        assert!(r.abs() < 0.01 * mu.atan(), "{r}");
        let normal = f(lean(0.0)).residual_after(&o, &e_slide, Some((&o, &e0)));
        assert!(
            (normal.abs() - mu.atan()).abs() < 0.01 * mu.atan(),
            "{normal}"
        );
        // Without the previous step it is the plain factor; with it, four poses and
        // derivative Jacobians.
        assert_eq!(towards.keys().len(), 4);
        let vars: Vec<Variable> = [o, e_slide, o, e0]
            .iter()
            .map(|p| Variable::Pose2(*p))
            .collect();
        let refs: Vec<&Variable> = vars.iter().collect();
        // (A small step: the lean's tanh turns over within a millimetre of slip.)
        let err = touchtrack_graph::numerical::max_jacobian_error(&towards, &refs, 1e-6).unwrap();
        assert!(err < 1e-4, "Jacobian error {err}");
        let none = ContactForceFactor::new(
            [object_key(1), sensor_key(1)],
            lean(0.0),
            Arc::new(square),
            NoiseModel::isotropic(1, 0.1).unwrap(),
        )
        .unwrap()
        .with_slip_friction(0.0, [object_key(0), sensor_key(0)]);
        assert_eq!(none.keys().len(), 2, "μ 0 is the plain factor");
        // μ a variable: m = 0 is the fixed μ, m = ln 2 doubles it; derivative Jacobians
        // for the poses and m.
        let half = ContactForceFactor::new(
            [object_key(1), sensor_key(1)],
            lean(-(2.0 * mu).atan()),
            Arc::new(square),
            NoiseModel::isotropic(1, 0.1).unwrap(),
        )
        .unwrap()
        .with_slip_friction(mu, [object_key(0), sensor_key(0)])
        .with_friction_variable(Key::symbol('u', 1));
        assert_eq!(half.keys().len(), 5);
        let at = |m: f64| {
            let mut vars = vars.clone();
            vars.push(Variable::Vector(touchtrack_graph::Vector::from_vec(vec![
                m,
            ])));
            let refs: Vec<&Variable> = vars.iter().collect();
            let mut r = [0.0];
            half.evaluate(&refs, &mut r, None).unwrap();
            let err = touchtrack_graph::numerical::max_jacobian_error(&half, &refs, 1e-6).unwrap();
            (r[0], err)
        };
        let (fixed, doubled) = (at(0.0), at(2f64.ln()));
        assert!(
            (fixed.0 + ((2.0 * mu).atan() - mu.atan())).abs() < 0.01 * mu,
            "{fixed:?}"
        );
        assert!(doubled.0.abs() < 0.01 * mu, "{doubled:?}");
        assert!(fixed.1 < 1e-4 && doubled.1 < 1e-4, "{fixed:?} {doubled:?}");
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

    fn cross(a: &Vector2, b: &Vector2) -> f64 {
        a[0] * b[1] - a[1] * b[0]
    }

    #[test]
    fn the_motion_cone_sticks_inside_slides_outside_and_spans_the_other_models() {
        let c2 = 0.03f64.powi(2);
        let (p, n) = (Vector2::new(-0.05, 0.02), Vector2::new(1.0, 0.0));
        let u = Vector2::new(-p[1], p[0]);
        let contact = |v: &Vector3| Vector2::new(v[0], v[1]) + u * v[2];
        // Head-on: sticks at any μ > 0; the contact moves with the pusher and the force acts
        // at the contact (p × v = c²ω).
        let vp = Vector2::new(1e-3, 0.0);
        let v = motion_cone_twist(&p, &n, &vp, c2, 0.3);
        assert!((contact(&v) - vp).norm() < 1e-15);
        assert!((cross(&p, &Vector2::new(v[0], v[1])) - c2 * v[2]).abs() < 1e-15);
        // Steeply oblique: slides; normal velocities still agree, the force is on the cone's
        // edge (|f_t| = μ f_n, f ∝ v) and the contact lags the pusher along the surface.
        let vp = Vector2::new(1e-3, 2e-3);
        let v = motion_cone_twist(&p, &n, &vp, c2, 0.3);
        assert!((contact(&v).dot(&n) - vp.dot(&n)).abs() < 1e-15);
        assert!((v[1] / v[0] - 0.3).abs() < 1e-12, "{v}");
        assert!(contact(&v)[1] < vp[1]);
        // μ → ∞ is the paper's sticking, μ = 0 frictionless (force along the normal).
        let stick = motion_cone_twist(&p, &n, &vp, c2, 1e9);
        assert!((contact(&stick) - vp).norm() < 1e-15);
        let free = motion_cone_twist(&p, &n, &vp, c2, 0.0);
        assert!(free[1].abs() < 1e-18 && (contact(&free)[0] - vp[0]).abs() < 1e-15);
        // Continuous where it starts to slide; nothing moves when the pusher leaves.
        let edge = 0.3 * 1e-3 * (c2 + p.norm_squared()) / c2;
        let a = motion_cone_twist(&p, &n, &Vector2::new(1e-3, edge * 0.999_999), c2, 0.3);
        let b = motion_cone_twist(&p, &n, &Vector2::new(1e-3, edge * 1.000_001), c2, 0.3);
        assert!((a - b).norm() < 1e-8, "{a} {b}");
        assert_eq!(
            motion_cone_twist(&p, &n, &Vector2::new(-1e-3, 0.0), c2, 0.3),
            Vector3::zeros()
        );
    }

    /// Poses `(o_0, o_1, e_0, e_1)` where the object moved exactly as the sliding model says
    /// for the probe's displacement (a fixed point: the contact geometry is in `o_1`'s frame).
    fn sliding_consistent(f: &ProbePushFactor, e1: Pose2, mu: f64) -> [Pose2; 4] {
        let (a, e0) = (Pose2::new(0.0, 0.0, 0.05), Pose2::new(-0.055, 0.01, 0.0));
        let mut b = a;
        for _ in 0..100 {
            let rbt = b.rotation().transpose();
            let q = rbt * (e1.translation() - b.translation());
            let (d, g) = f.sdf.distance(&q);
            let vp = rbt * (e1.translation() - e0.translation());
            let v = motion_cone_twist(&(q - g * d), &(-g), &vp, f.c_squared, mu);
            let theta = a.theta + v[2];
            let r = Pose2::new(0.0, 0.0, theta).rotation();
            let t = a.translation() + r * Vector2::new(v[0], v[1]);
            b = Pose2::new(t[0], t[1], theta);
        }
        [a, b, e0, e1]
    }

    /// The largest Jacobian error of `f` at pose-only `poses` (central differences at 1e-7
    /// against a coarser difference of 1e-5).
    fn pose_jacobian_error(f: &ProbePushFactor, poses: &[Pose2]) -> f64 {
        let vars: Vec<Variable> = poses.iter().map(|p| Variable::Pose2(*p)).collect();
        let refs: Vec<&Variable> = vars.iter().collect();
        touchtrack_graph::numerical::max_jacobian_error(f, &refs, 1e-5).unwrap()
    }

    /// The sliding factor on a 10 cm square (c 3 cm, σ 1e-3) at friction `mu`.
    fn sliding_on_square(mu: f64) -> ProbePushFactor {
        let square = Shape::Rect {
            width: 0.1,
            height: 0.1,
        };
        ProbePushFactor::new(
            keys(),
            0.03f64.powi(2),
            ContactModel::Sliding,
            Arc::new(square),
            NoiseModel::isotropic(3, 1e-3).unwrap(),
        )
        .unwrap()
        .with_friction(mu)
    }

    #[test]
    fn sliding_residual_vanishes_on_the_model_and_its_jacobians_are_derivatives() {
        let mu = 0.25;
        let f = sliding_on_square(mu);
        // Sticking (head-on) and sliding (steeply oblique) pushes.
        for e1 in [
            Pose2::new(-0.0535, 0.0102, 0.0),
            Pose2::new(-0.0540, 0.0130, 0.0),
        ] {
            let ps = sliding_consistent(&f, e1, mu);
            let r = f.residual(&ps);
            assert!(r.iter().all(|x| x.abs() < 1e-12), "{r:?}");
            // Another μ does not explain the oblique push.
            let other = f.clone().with_friction(0.05);
            if e1.y > 0.012 {
                assert!(other.residual(&ps).iter().any(|x| x.abs() > 1e-5));
            }
            // Jacobians (central differences at 1e-7) against a coarser difference.
            let err = pose_jacobian_error(&f, &ps);
            assert!(err < 1e-4, "Jacobian error {err}");
        }
    }

    #[test]
    fn the_first_step_of_contact_pushes_only_after_the_gap_closes() {
        let f = sliding_on_square(0.4).with_gel_radius(0.025);
        // The gel's tip `gap` before the face x = −0.05, pushing along +x by `approach`.
        let fraction = |gap: f64, approach: f64| {
            let e0 = Pose2::new(-0.05 - gap, 0.01, 0.0);
            let vp = Vector2::new(approach, 0.0);
            f.pushing_fraction(&Pose2::identity(), &e0, &vp, &Vector2::new(1.0, 0.0))
        };
        assert!((fraction(0.0, 4e-3) - 1.0).abs() < 1e-9);
        assert!((fraction(1e-3, 4e-3) - 0.75).abs() < 1e-9);
        assert_eq!(fraction(5e-3, 4e-3), 0.0);
        assert_eq!(fraction(1e-3, -1e-3), 0.0);
        // The residual is the plain factor's with the pusher's motion cut to that fraction,
        // and its Jacobians are derivatives.
        let first = f.clone().with_first_contact(true);
        let (a, b) = (Pose2::new(0.0, 0.0, 0.0), Pose2::new(0.001, 0.0002, 0.004));
        let (e0, e1) = (
            Pose2::new(-0.0525, 0.012, 0.03),
            Pose2::new(-0.0485, 0.0125, 0.03),
        );
        let rbt = b.rotation().transpose();
        let vp = rbt * (e1.translation() - e0.translation());
        let n = Vector2::new(1.0, 0.0);
        let k = f.pushing_fraction(&a, &e0, &vp, &n);
        assert!(k > 0.2 && k < 0.8, "fraction {k}");
        let moved = e1.translation() - (e1.translation() - e0.translation()) * k;
        let e0_at_touch = Pose2::new(moved[0], moved[1], e0.theta);
        let (r1, r0) = (
            first.residual(&[a, b, e0, e1]),
            f.residual(&[a, b, e0_at_touch, e1]),
        );
        assert!(
            r1.iter().zip(&r0).all(|(x, y)| (x - y).abs() < 1e-12),
            "{r1:?} {r0:?}"
        );
        assert!((r1[0] - f.residual(&[a, b, e0, e1])[0]).abs() > 1e-6);
        let err = pose_jacobian_error(&first, &[a, b, e0, e1]);
        assert!(err < 1e-4, "Jacobian error {err}");
    }

    #[test]
    fn a_curved_gel_touches_a_tilted_face_off_its_reference_point() {
        let f = sliding_on_square(0.3);
        let r = 0.025;
        let gel = f.clone().with_gel_radius(r);
        // The face x = −0.05 (inward normal +x); the pushing axis tilted by φ from it.
        let (q, phi) = (Vector2::new(-0.0505, 0.01), 0.2f64);
        let axis = Vector2::new(phi.cos(), phi.sin());
        let (from, d, g) = f.contact_query(&q, &axis);
        assert_eq!(from, q);
        assert!(((from - g * d) - Vector2::new(-0.05, 0.01)).norm() < 1e-12);
        // The arc's centre lies r behind the reference point; the contact is its foot on
        // the face, r·sin φ along the face from the reference point's.
        let (from, d, g) = gel.contact_query(&q, &axis);
        let contact = from - g * d;
        assert!((contact[0] + 0.05).abs() < 1e-12, "{contact}");
        assert!(
            (contact[1] - (0.01 - r * phi.sin())).abs() < 1e-12,
            "{contact}"
        );
        // Head-on the two agree; an invalid radius is none.
        let ahead = Vector2::new(1.0, 0.0);
        let (a, da, ga) = gel.contact_query(&q, &ahead);
        assert!(((a - ga * da) - Vector2::new(-0.05, 0.01)).norm() < 1e-12);
        assert_eq!(f.clone().with_gel_radius(f64::NAN).gel_radius, None);
        // Its Jacobians (the axis now turns with the sensor) are derivatives.
        let ps = sliding_consistent(&gel, Pose2::new(-0.0535, 0.0130, 0.1), 0.3);
        let err = pose_jacobian_error(&gel, &ps);
        assert!(err < 1e-4, "Jacobian error {err}");
    }

    #[test]
    fn the_gel_normal_range_leaves_a_face_alone_and_turns_a_vertex_normal() {
        let square = Arc::new(Shape::Rect {
            width: 0.1,
            height: 0.1,
        });
        let noise = NoiseModel::isotropic(3, 1e-3).unwrap();
        let f = ProbePushFactor::new(
            keys(),
            0.03f64.powi(2),
            ContactModel::Sliding,
            square,
            noise,
        )
        .unwrap()
        .with_friction(0.3);
        let gel = f.clone().with_normal_range(0.4);
        // On the face x = −0.05, pushing along +x (yaw 0.1 rad, within the range): unchanged.
        let face = sliding_consistent(&f, Pose2::new(-0.0535, 0.0130, 0.1), 0.3);
        assert_eq!(f.residual(&face), gel.residual(&face));
        // Beyond the vertex (−0.05, 0.05) pushing along +x: the object's normal there points
        // 45° off the push, outside the gel's ±0.4 rad; the clamped contact differs.
        let mut corner = face;
        corner[3] = Pose2::new(-0.0508, 0.0508, 0.0);
        corner[2] = Pose2::new(-0.0518, 0.0502, 0.0);
        let (a, b) = (f.residual(&corner), gel.residual(&corner));
        assert!(
            a.iter().zip(&b).any(|(x, y)| (x - y).abs() > 1e-6),
            "{a:?} {b:?}"
        );
        // Its Jacobians are still the residual's derivatives.
        for ps in [face, corner] {
            let err = pose_jacobian_error(&gel, &ps);
            assert!(err < 1e-4, "Jacobian error {err}");
        }
        // The clamp itself: within the range unchanged, outside on the range's edge.
        let axis = Vector2::new(1.0, 0.0);
        let n = Vector2::new(0.8f64.cos(), 0.8f64.sin());
        let c = clamp_direction(&n, &axis, 0.4);
        assert!((c[1].atan2(c[0]) - 0.4).abs() < 1e-12);
        let inside = Vector2::new(0.3f64.cos(), -(0.3f64.sin()));
        assert_eq!(clamp_direction(&inside, &axis, 0.4), inside);
    }

    #[test]
    fn the_physics_variable_moves_the_centre_and_scales_c_with_derivative_jacobians() {
        let square = Arc::new(Shape::Rect {
            width: 0.1,
            height: 0.1,
        });
        let c2 = 0.03f64.powi(2);
        let noise = NoiseModel::isotropic(3, 1e-3).unwrap();
        let ps = poses();
        let outline = touchtrack_geometry::ObjectOutline::sharp(
            touchtrack_geometry::OutlineBase::Shape(*square),
        );
        let exact = SupportLimitSurface::uniform(&outline, 8).map(Arc::new);
        for (model, support) in [
            (ContactModel::Frictionless, None),
            (ContactModel::Sticking, None),
            (ContactModel::Sliding, None),
            (ContactModel::Frictionless, exact.clone()),
            (ContactModel::Sticking, exact.clone()),
        ] {
            let f = ProbePushFactor::new(keys(), c2, model, square.clone(), noise.clone())
                .unwrap()
                .with_friction(0.2)
                .with_support(support.clone());
            let phys = [0.004, -0.003, 0.2];
            let moved = f.clone().with_centre(Vector2::new(phys[0], phys[1]));
            let scaled = ProbePushFactor::new(
                keys(),
                c2 * (2.0 * phys[2]).exp(),
                model,
                square.clone(),
                noise.clone(),
            )
            .unwrap()
            .with_friction(0.2)
            .with_centre(Vector2::new(phys[0], phys[1]))
            .with_support(support);
            let r = f.residual_with(&ps, phys);
            let expected = scaled.residual(&ps);
            for (a, b) in r.iter().zip(&expected) {
                assert!((a - b).abs() < 1e-15, "{model:?}: {r:?} vs {expected:?}");
            }
            // The centre matters: a moved centre changes the residual.
            assert!(moved
                .residual(&ps)
                .iter()
                .zip(f.residual(&ps))
                .any(|(a, b)| (a - b).abs() > 1e-6));
            let with = f.clone().with_physics(Key::symbol('p', 1));
            assert_eq!(with.keys().len(), 5);
            let mut vars: Vec<Variable> = ps.iter().map(|p| Variable::Pose2(*p)).collect();
            vars.push(Variable::Vector(touchtrack_graph::Vector::from_vec(
                phys.to_vec(),
            )));
            let refs: Vec<&Variable> = vars.iter().collect();
            let err = touchtrack_graph::numerical::max_jacobian_error(&with, &refs, 1e-5).unwrap();
            assert!(err < 1e-4, "{model:?}: Jacobian error {err}");
            let mut out = [0.0; 3];
            with.evaluate(&refs, &mut out, None).unwrap();
            assert_eq!(out, r);
            // A physics variable of the wrong size is an error, not garbage.
            let short = Variable::Vector(touchtrack_graph::Vector::from_vec(vec![0.0; 2]));
            let mut bad = refs.clone();
            bad[4] = &short;
            assert!(with.evaluate(&bad, &mut out, None).is_err());
        }
    }

    #[test]
    fn the_exact_surface_s_rows_vanish_on_its_own_motion_and_have_derivative_jacobians() {
        // A square block pushed on its −x face: pick the object's twist, take the wrench it
        // needs (the measured force and its line of action), put the contact where that line
        // meets the face and move the probe with the contact's normal velocity.
        let outline = touchtrack_geometry::ObjectOutline::sharp(
            touchtrack_geometry::OutlineBase::Shape(Shape::Rect {
                width: 0.1,
                height: 0.1,
            }),
        );
        let support = Arc::new(SupportLimitSurface::uniform(&outline, 12).unwrap());
        let c = support.c();
        let (v, w) = (Vector2::new(0.002, 0.0004), 0.03);
        let wrench = support.wrench(&v, w, &Vector2::zeros(), 1.0);
        let f = Vector2::new(wrench[0], wrench[1]);
        // On x = −0.05: p × f = −0.05·f_y − p_y·f_x = τ gives p_y.
        let py = -(wrench[2] + 0.05 * f[1]) / f[0];
        assert!(py.abs() < 0.05, "the line of action meets the face: {py}");
        let p = Vector2::new(-0.05, py);
        // The factor reads the displacement in the frame of the object's new pose.
        let o1 = Pose2::identity();
        let o0 = Pose2::new(-v[0], -v[1], -w);
        // The probe touches at p, its centre one radius out along the normal, having moved
        // with the contact point.
        let radius = 0.005;
        let e1 = Pose2::new(-0.05 - radius, py, 0.0);
        let contact_velocity = v + Vector2::new(-w * p[1], w * p[0]);
        let e0 = Pose2::new(e1.x - contact_velocity[0], e1.y - contact_velocity[1], 0.0);
        let ps = [o0, o1, e0, e1];
        let factor = |support: Option<Arc<SupportLimitSurface>>| {
            ProbePushFactor::new(
                keys(),
                c * c,
                ContactModel::Measured,
                Arc::new(outline.clone()),
                NoiseModel::isotropic(3, 1e-3).unwrap(),
            )
            .unwrap()
            .with_force(Some(o1.rotation() * f))
            .with_support(support)
        };
        let exact = factor(Some(support.clone()));
        let r = exact.residual(&ps);
        assert!(r.iter().all(|x| x.abs() < 1e-12), "{r:?}");
        let ellipsoid = factor(None).residual(&ps);
        assert!(ellipsoid.iter().any(|x| x.abs() > 2e-5), "{ellipsoid:?}");
        let vars: Vec<Variable> = ps.iter().map(|p| Variable::Pose2(*p)).collect();
        let refs: Vec<&Variable> = vars.iter().collect();
        for model in [
            ContactModel::Measured,
            ContactModel::Frictionless,
            ContactModel::Sticking,
        ] {
            let f = ProbePushFactor::new(
                keys(),
                c * c,
                model,
                Arc::new(outline.clone()),
                NoiseModel::isotropic(3, 1e-3).unwrap(),
            )
            .unwrap()
            .with_force(Some(o1.rotation() * f))
            .with_support(Some(support.clone()));
            let err = touchtrack_graph::numerical::max_jacobian_error(&f, &refs, 1e-5).unwrap();
            assert!(err < 1e-4, "{model:?}: Jacobian error {err}");
        }
    }
}
