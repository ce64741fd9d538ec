//! The factors of tracking by touch (docs/design.md §6).

use serde::{Deserialize, Serialize};
use std::sync::Arc;
use touchtrack_geometry::{wrap_angle, Matrix2, Pose2, SdfGrid, Shape, Vector2};
use touchtrack_graph::{Factor, GraphError, Key, Matrix, NoiseModel, Variable};

/// The [`Factor::label`]s of the tracker's factors (what `fit` groups noise scales by).
pub mod labels {
    /// [`super::TactileRelativeFactor`].
    pub const TACTILE: &str = "tactile";
    /// [`super::QuasiStaticFactor`].
    pub const QUASI_STATIC: &str = "quasi-static";
    /// [`super::SdfFactor`].
    pub const SDF: &str = "sdf";
    /// [`crate::probe::ProbePushFactor`] (the probe's and the sliding gel's pushing factor).
    pub const PUSHING: &str = "pushing";
    /// [`crate::probe::ContactForceFactor`].
    pub const CONTACT_FORCE: &str = "contact-force";
    /// [`crate::ContactNormalFactor`].
    pub const CONTACT_NORMAL: &str = "contact-normal";
}

/// Key of the object pose at step `t`.
pub fn object_key(t: usize) -> Key {
    Key::symbol('o', t as u64)
}

/// Key of the sensor pose at step `t`.
pub fn sensor_key(t: usize) -> Key {
    Key::symbol('e', t as u64)
}

/// Noise σ of every factor; defaults are the paper's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FactorSigmas {
    /// Tactile relative factor, `[x, y, θ]` (the paper constrains rotation only: translation σ 1).
    pub tactile: [f64; 3],
    /// Quasi-static factor (all three components), per step.
    pub quasi_static: f64,
    /// When set, the quasi-static σ of a step is this × the step's duration (m/s): the
    /// residual is a displacement per step, so at 250 Hz a fixed per-step σ would be 8× looser
    /// than at the paper's 30 Hz. The paper's 1e-3 per 30 Hz step is 0.03 m/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quasi_static_per_second: Option<f64>,
    /// SDF intersection factor (m).
    pub sdf: f64,
    /// End-effector prior every step, `[x, y, θ]` (m, m, rad): the stated noise of the
    /// measured sensor poses (the paper's 1e-5 by default; never tighter than the data's).
    pub ee_prior: [f64; 3],
    /// First-pose priors on `o_0`, `e_0`.
    pub first_pose: f64,
    /// "Object at rest" link between contact episodes. The paper uses 1e-9; with Cholesky
    /// elimination next to 1e-5 priors that is 1e18 information and loses positive
    /// definiteness to rounding, so the default is 1e-5 (as tight as the other priors).
    pub at_rest: f64,
    /// Per-row multipliers of the quasi-static σ `[along x, along y, rotation]` (fitted by
    /// `touchtrack fit`; 1 by default).
    #[serde(default = "unit3", skip_serializing_if = "is_unit3")]
    pub quasi_static_axes: [f64; 3],
    /// Temperature of the tactile σ: multiplies whatever σ the tactile source gives (the
    /// model's own, its per-class σ or `tactile`); 1 by default.
    #[serde(default = "unit", skip_serializing_if = "is_unit")]
    pub tactile_scale: f64,
    /// Multiplier of the gel-contact reading's σ (the readout's validated σ); 1 by default.
    #[serde(default = "unit", skip_serializing_if = "is_unit")]
    pub gel_contact_scale: f64,
}

fn unit3() -> [f64; 3] {
    [1.0; 3]
}
fn is_unit3(v: &[f64; 3]) -> bool {
    *v == [1.0; 3]
}
fn unit() -> f64 {
    1.0
}
fn is_unit(v: &f64) -> bool {
    *v == 1.0
}

impl Default for FactorSigmas {
    fn default() -> Self {
        Self {
            tactile: [1.0, 1.0, 1e-5],
            quasi_static: 1e-3,
            quasi_static_per_second: None,
            sdf: 1e-2,
            ee_prior: [1e-5; 3],
            first_pose: 1e-5,
            at_rest: 1e-5,
            quasi_static_axes: [1.0; 3],
            tactile_scale: 1.0,
            gel_contact_scale: 1.0,
        }
    }
}

fn set3(j: &mut Matrix, m: &touchtrack_geometry::Matrix3, rows: usize) {
    for r in 0..rows {
        for c in 0..3 {
            j[(r, c)] = m[(r, c)];
        }
    }
}

/// The four poses of a factor on `(o_i, e_i, o_j, e_j)`-shaped keys, without allocating.
fn four_poses(vars: &[&Variable], keys: &[Key; 4]) -> Result<[Pose2; 4], GraphError> {
    Ok([
        vars[0].pose2_for(keys[0])?,
        vars[1].pose2_for(keys[1])?,
        vars[2].pose2_for(keys[2])?,
        vars[3].pose2_for(keys[3])?,
    ])
}

/// What a tactile factor measures: `T_ij`, the relative sensor pose in the object frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TactileMeasurement {
    /// Rotation only (the paper's default): residual `wrap(θ_meas − θ̂)`, 1-dimensional.
    Rotation(f64),
    /// Full SE(2): residual `local(T̂_ij, T_meas)`, 3-dimensional.
    Full(Pose2),
}

/// Tactile relative factor on `(o_i, e_i, o_j, e_j)`: the predicted relative sensor pose in the
/// object frame `T̂_ij = E_i⁻¹·E_j` (with `E = o⁻¹·e`) against a measured one.
#[derive(Clone, Debug)]
pub struct TactileRelativeFactor {
    keys: [Key; 4],
    steps: (usize, usize),
    measured: TactileMeasurement,
    noise: NoiseModel,
    /// The measurement's own σ `[x, y, θ]`, before any down-weighting.
    sigma: [f64; 3],
}

impl TactileRelativeFactor {
    /// A factor between steps `i` and `j`. `noise` must be 1-dimensional for a rotation-only
    /// measurement and 3-dimensional for a full one.
    pub fn new(
        i: usize,
        j: usize,
        measured: TactileMeasurement,
        noise: NoiseModel,
    ) -> Result<Self, GraphError> {
        let want = match measured {
            TactileMeasurement::Rotation(t) => {
                if !t.is_finite() {
                    return Err(GraphError::NonFinite {
                        what: format!("tactile measurement {i}→{j}"),
                    });
                }
                1
            }
            TactileMeasurement::Full(p) => {
                if !p.is_finite() {
                    return Err(GraphError::NonFinite {
                        what: format!("tactile measurement {i}→{j}"),
                    });
                }
                3
            }
        };
        if noise.dim() != want {
            return Err(GraphError::InvalidNoise(format!(
                "tactile factor needs a {want}-dimensional noise model, got {}",
                noise.dim()
            )));
        }
        Ok(Self {
            keys: [object_key(i), sensor_key(i), object_key(j), sensor_key(j)],
            steps: (i, j),
            measured,
            noise,
            sigma: [f64::NAN; 3],
        })
    }

    /// Records the measurement's own σ (before any down-weighting of its noise model).
    pub fn with_sigma(mut self, sigma: [f64; 3]) -> Self {
        self.sigma = sigma;
        self
    }

    /// The measurement's own σ, as recorded by [`Self::with_sigma`] (NaN when not).
    pub fn sigma(&self) -> [f64; 3] {
        self.sigma
    }

    /// The steps `(i, j)` it links.
    pub fn steps(&self) -> (usize, usize) {
        self.steps
    }

    /// The measurement.
    pub fn measured(&self) -> TactileMeasurement {
        self.measured
    }

    /// `T̂_ij` at the given poses.
    pub fn predict(oi: &Pose2, ei: &Pose2, oj: &Pose2, ej: &Pose2) -> Pose2 {
        oi.between(ei).between(&oj.between(ej))
    }
}

impl Factor for TactileRelativeFactor {
    fn label(&self) -> &'static str {
        labels::TACTILE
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
        let p = four_poses(vars, &self.keys)?;
        let (oi, ei, oj, ej) = (p[0], p[1], p[2], p[3]);
        match self.measured {
            TactileMeasurement::Rotation(theta) => {
                let pred = (ej.theta - oj.theta) - (ei.theta - oi.theta);
                residual[0] = wrap_angle(theta - pred);
                if let Some(j) = jacobians {
                    for (m, s) in j.iter_mut().zip([-1.0, 1.0, 1.0, -1.0]) {
                        m.fill(0.0);
                        m[(0, 2)] = s;
                    }
                }
            }
            TactileMeasurement::Full(meas) => {
                let (e_i, j_oi, j_ei) = oi.between_with_jacobians(&ei);
                let (e_j, j_oj, j_ej) = oj.between_with_jacobians(&ej);
                let (t, j_ti, j_tj) = e_i.between_with_jacobians(&e_j);
                let (xi, j_t, _) = t.local_with_jacobians(&meas);
                residual.copy_from_slice(xi.as_slice());
                if let Some(j) = jacobians {
                    let a = j_t * j_ti;
                    let b = j_t * j_tj;
                    set3(&mut j[0], &(a * j_oi), 3);
                    set3(&mut j[1], &(a * j_ei), 3);
                    set3(&mut j[2], &(b * j_oj), 3);
                    set3(&mut j[3], &(b * j_ej), 3);
                }
            }
        }
        Ok(())
    }
}

/// Quasi-static pushing factor on `(o_{t−1}, o_t, e_{t−1}, e_t)`: `D·V − V_p` (docs/design.md §6) with
/// the contact point at the sensor reference point `xy(e_t)`.
#[derive(Clone, Debug)]
pub struct QuasiStaticFactor {
    keys: [Key; 4],
    c_squared: f64,
    noise: NoiseModel,
}

impl QuasiStaticFactor {
    /// A factor between steps `t−1` and `t` with limit-surface ratio squared `c²`.
    pub fn new(t: usize, c_squared: f64, noise: NoiseModel) -> Result<Self, GraphError> {
        if t == 0 || !(c_squared.is_finite() && c_squared > 0.0) || noise.dim() != 3 {
            return Err(GraphError::InvalidInput(format!(
                "quasi-static factor at step {t}: need t ≥ 1, c² > 0 and 3-d noise"
            )));
        }
        Ok(Self {
            keys: [
                object_key(t - 1),
                object_key(t),
                sensor_key(t - 1),
                sensor_key(t),
            ],
            c_squared,
            noise,
        })
    }

    /// Same factor on explicit keys `(o_{t−1}, o_t, e_{t−1}, e_t)`.
    pub fn with_keys(
        keys: [Key; 4],
        c_squared: f64,
        noise: NoiseModel,
    ) -> Result<Self, GraphError> {
        if !(c_squared.is_finite() && c_squared > 0.0) || noise.dim() != 3 {
            return Err(GraphError::InvalidInput(
                "quasi-static factor: need c² > 0 and 3-d noise".into(),
            ));
        }
        Ok(Self {
            keys,
            c_squared,
            noise,
        })
    }

    /// The residual and its Jacobians at explicit poses.
    pub fn error(
        &self,
        a: &Pose2,
        b: &Pose2,
        e0: &Pose2,
        e1: &Pose2,
    ) -> ([f64; 3], [[[f64; 3]; 3]; 4]) {
        let c2 = self.c_squared;
        let rbt = b.rotation().transpose();
        let v = rbt * (b.translation() - a.translation());
        let vt = wrap_angle(b.theta - a.theta);
        let vp = rbt * (e1.translation() - e0.translation());
        let p = rbt * (e1.translation() - b.translation());
        let r = [
            v[0] - p[1] * vt - vp[0],
            v[1] + p[0] * vt - vp[1],
            -p[1] * v[0] + p[0] * v[1] - c2 * vt,
        ];
        // ∂r/∂V (= D), ∂r/∂p, ∂r/∂Vp = −I.
        let d = nalgebra::Matrix3::new(1.0, 0.0, -p[1], 0.0, 1.0, p[0], -p[1], p[0], -c2);
        let drp = nalgebra::Matrix3x2::new(0.0, -vt, vt, 0.0, v[1], -v[0]);
        let jrot = |x: &Vector2| Vector2::new(x[1], -x[0]); // −J·x, the derivative of Rᵀx in θ
        let mut out = [[[0.0; 3]; 3]; 4];
        // o_{t−1}: V_xy ← −R_bᵀR_a δxy, V_θ ← −δθ.
        let ra = rbt * a.rotation();
        let mut dv_a = nalgebra::Matrix3::zeros();
        dv_a.fixed_view_mut::<2, 2>(0, 0).copy_from(&(-ra));
        dv_a[(2, 2)] = -1.0;
        let ja = d * dv_a;
        // o_t.
        let mut dv_b = nalgebra::Matrix3::zeros();
        dv_b.fixed_view_mut::<2, 2>(0, 0)
            .copy_from(&Matrix2::identity());
        let jv = jrot(&v);
        dv_b[(0, 2)] = jv[0];
        dv_b[(1, 2)] = jv[1];
        dv_b[(2, 2)] = 1.0;
        let mut dp_b = nalgebra::Matrix2x3::zeros();
        dp_b.fixed_view_mut::<2, 2>(0, 0)
            .copy_from(&(-Matrix2::identity()));
        let jp = jrot(&p);
        dp_b[(0, 2)] = jp[0];
        dp_b[(1, 2)] = jp[1];
        let mut dvp_b = nalgebra::Matrix2x3::zeros();
        let jvp = jrot(&vp);
        dvp_b[(0, 2)] = jvp[0];
        dvp_b[(1, 2)] = jvp[1];
        let neg_i = nalgebra::Matrix3x2::new(-1.0, 0.0, 0.0, -1.0, 0.0, 0.0);
        let jb = d * dv_b + drp * dp_b + neg_i * dvp_b;
        // e_{t−1}: V_p ← −R_bᵀR_{e0} δxy.
        let mut dvp_e0 = nalgebra::Matrix2x3::zeros();
        dvp_e0
            .fixed_view_mut::<2, 2>(0, 0)
            .copy_from(&(-(rbt * e0.rotation())));
        let je0 = neg_i * dvp_e0;
        // e_t: V_p and p ← R_bᵀR_{e1} δxy.
        let mut de1 = nalgebra::Matrix2x3::zeros();
        de1.fixed_view_mut::<2, 2>(0, 0)
            .copy_from(&(rbt * e1.rotation()));
        let je1 = neg_i * de1 + drp * de1;
        for (k, m) in [ja, jb, je0, je1].iter().enumerate() {
            for r in 0..3 {
                for c in 0..3 {
                    out[k][r][c] = m[(r, c)];
                }
            }
        }
        (r, out)
    }
}

impl Factor for QuasiStaticFactor {
    fn label(&self) -> &'static str {
        labels::QUASI_STATIC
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
        let p = four_poses(vars, &self.keys)?;
        let (r, j) = self.error(&p[0], &p[1], &p[2], &p[3]);
        residual.copy_from_slice(&r);
        if let Some(js) = jacobians {
            for (m, jk) in js.iter_mut().zip(&j) {
                for rr in 0..3 {
                    for c in 0..3 {
                        m[(rr, c)] = jk[rr][c];
                    }
                }
            }
        }
        Ok(())
    }
}

/// A signed distance field with gradient, in the object frame (positive outside).
pub trait SignedDistance: Send + Sync + std::fmt::Debug {
    /// Distance and gradient at `p`.
    fn distance(&self, p: &Vector2) -> (f64, Vector2);
}

impl SignedDistance for Shape {
    fn distance(&self, p: &Vector2) -> (f64, Vector2) {
        self.sdf_with_gradient(p)
    }
}

impl SignedDistance for touchtrack_geometry::ObjectOutline {
    fn distance(&self, p: &Vector2) -> (f64, Vector2) {
        self.sdf_with_gradient(p)
    }
}

impl SignedDistance for SdfGrid {
    fn distance(&self, p: &Vector2) -> (f64, Vector2) {
        let s = self.sample(p);
        (s.value, s.gradient)
    }
}

/// Geometric factor on `(o_t, e_t)`: the sensor's contact reference point lies on the object
/// surface, `sdf(o_t⁻¹·xy(e_t)) − r` (two-sided), `r` being the reference point's offset.
#[derive(Clone, Debug)]
pub struct SdfFactor {
    keys: [Key; 2],
    sdf: Arc<dyn SignedDistance>,
    offset: f64,
    noise: NoiseModel,
}

impl SdfFactor {
    /// A factor at step `t`.
    pub fn new(
        t: usize,
        sdf: Arc<dyn SignedDistance>,
        offset: f64,
        noise: NoiseModel,
    ) -> Result<Self, GraphError> {
        if noise.dim() != 1 || !offset.is_finite() {
            return Err(GraphError::InvalidNoise(
                "SDF factor needs a 1-d noise model and a finite offset".into(),
            ));
        }
        Ok(Self {
            keys: [object_key(t), sensor_key(t)],
            sdf,
            offset,
            noise,
        })
    }
}

impl Factor for SdfFactor {
    fn label(&self) -> &'static str {
        labels::SDF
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
        let o = vars[0].pose2_for(self.keys[0])?;
        let e = vars[1].pose2_for(self.keys[1])?;
        let (q, jq_o, jq_p) = o.transform_to_with_jacobians(&e.translation());
        let (d, g) = self.sdf.distance(&q);
        residual[0] = d - self.offset;
        if let Some(j) = jacobians {
            let jo = g.transpose() * jq_o;
            let jp = g.transpose() * jq_p * e.rotation(); // p = xy(e) moves by R_e δxy
            for c in 0..3 {
                j[0][(0, c)] = jo[c];
            }
            j[1][(0, 0)] = jp[0];
            j[1][(0, 1)] = jp[1];
            j[1][(0, 2)] = 0.0;
        }
        Ok(())
    }
}
