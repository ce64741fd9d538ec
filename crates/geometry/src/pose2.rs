//! SE(2): rigid motions of the plane.

use serde::{Deserialize, Serialize};

/// 2-vector of `f64`.
pub type Vector2 = nalgebra::Vector2<f64>;
/// 3-vector of `f64` (an SE(2) tangent vector, order `x, y, θ`).
pub type Vector3 = nalgebra::Vector3<f64>;
/// 2×2 matrix of `f64`.
pub type Matrix2 = nalgebra::Matrix2<f64>;
/// 3×3 matrix of `f64` (Jacobians and adjoints of SE(2)).
pub type Matrix3 = nalgebra::Matrix3<f64>;

/// Below this |θ| the Exp/Log maps and their Jacobians switch to Taylor series.
const SMALL_ANGLE: f64 = 1e-4;

/// Wraps an angle to `(−π, π]`.
pub fn wrap_angle(a: f64) -> f64 {
    if a > -std::f64::consts::PI && a <= std::f64::consts::PI {
        return a;
    }
    let two_pi = 2.0 * std::f64::consts::PI;
    let mut w = a.rem_euclid(two_pi); // [0, 2π)
    if w > std::f64::consts::PI {
        w -= two_pi;
    }
    w
}

/// A rigid planar pose `(x, y, θ)`; `θ` is kept wrapped to `(−π, π]`.
///
/// Group operations follow GTSAM's `Pose2`: `compose(a, b) = a·b`, `between(a, b) = a⁻¹·b`,
/// right perturbation `retract(x, δ) = x·Exp(δ)` and `local(x, y) = Log(x⁻¹·y)`.
/// Jacobians are with respect to those right perturbations.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose2 {
    /// Translation x (m).
    pub x: f64,
    /// Translation y (m).
    pub y: f64,
    /// Heading (rad), wrapped to `(−π, π]`.
    pub theta: f64,
}

impl Default for Pose2 {
    fn default() -> Self {
        Self::identity()
    }
}

/// `1 − cos w` without the cancellation of the direct formula.
fn one_minus_cos(w: f64) -> f64 {
    let s = (0.5 * w).sin();
    2.0 * s * s
}

/// `sin(w)/w` and `(1 − cos w)/w`, with Taylor series near zero.
fn sinc_terms(w: f64) -> (f64, f64) {
    if w.abs() < SMALL_ANGLE {
        let w2 = w * w;
        (1.0 - w2 / 6.0 + w2 * w2 / 120.0, w / 2.0 - w * w2 / 24.0)
    } else {
        (w.sin() / w, one_minus_cos(w) / w)
    }
}

impl Pose2 {
    /// A pose from translation and heading (the heading is wrapped).
    pub fn new(x: f64, y: f64, theta: f64) -> Self {
        Self {
            x,
            y,
            theta: wrap_angle(theta),
        }
    }

    /// The identity pose.
    pub const fn identity() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            theta: 0.0,
        }
    }

    /// Translation as a vector.
    pub fn translation(&self) -> Vector2 {
        Vector2::new(self.x, self.y)
    }

    /// Rotation matrix `R(θ)`.
    pub fn rotation(&self) -> Matrix2 {
        let (s, c) = self.theta.sin_cos();
        Matrix2::new(c, -s, s, c)
    }

    /// `(x, y, θ)` as a vector (not the tangent vector; see [`Pose2::log`]).
    pub fn to_vector(&self) -> Vector3 {
        Vector3::new(self.x, self.y, self.theta)
    }

    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.theta.is_finite()
    }

    /// Group composition `self · other`.
    pub fn compose(&self, other: &Pose2) -> Pose2 {
        let (s, c) = self.theta.sin_cos();
        Pose2::new(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            self.theta + other.theta,
        )
    }

    /// Composition with Jacobians `(a·b, ∂/∂a, ∂/∂b)`.
    pub fn compose_with_jacobians(&self, other: &Pose2) -> (Pose2, Matrix3, Matrix3) {
        let out = self.compose(other);
        (out, other.inverse().adjoint(), Matrix3::identity())
    }

    /// Group inverse.
    pub fn inverse(&self) -> Pose2 {
        let (s, c) = self.theta.sin_cos();
        Pose2::new(
            -(c * self.x + s * self.y),
            s * self.x - c * self.y,
            -self.theta,
        )
    }

    /// Inverse with its Jacobian `−Ad(self)`.
    pub fn inverse_with_jacobian(&self) -> (Pose2, Matrix3) {
        (self.inverse(), -self.adjoint())
    }

    /// `self⁻¹ · other`.
    pub fn between(&self, other: &Pose2) -> Pose2 {
        let (s, c) = self.theta.sin_cos();
        let dx = other.x - self.x;
        let dy = other.y - self.y;
        Pose2::new(c * dx + s * dy, -s * dx + c * dy, other.theta - self.theta)
    }

    /// `between` with Jacobians `(a⁻¹·b, ∂/∂a, ∂/∂b)`.
    pub fn between_with_jacobians(&self, other: &Pose2) -> (Pose2, Matrix3, Matrix3) {
        let d = self.between(other);
        (d, -d.inverse().adjoint(), Matrix3::identity())
    }

    /// The adjoint map `Ad(T)`, so that `T·Exp(ξ) = Exp(Ad(T) ξ)·T`.
    pub fn adjoint(&self) -> Matrix3 {
        let (s, c) = self.theta.sin_cos();
        Matrix3::new(c, -s, self.y, s, c, -self.x, 0.0, 0.0, 1.0)
    }

    /// Exact exponential map of a tangent vector `(vx, vy, ω)`.
    pub fn exp(xi: &Vector3) -> Pose2 {
        let w = xi[2];
        let (a, b) = sinc_terms(w);
        // t = V·v with V = [[a, −b], [b, a]].
        Pose2::new(a * xi[0] - b * xi[1], b * xi[0] + a * xi[1], w)
    }

    /// Exact logarithm map: the tangent vector `ξ` with `Exp(ξ) = self`.
    pub fn log(&self) -> Vector3 {
        let w = self.theta;
        let half = 0.5 * w;
        // V⁻¹ = [[h·cot h, h], [−h, h·cot h]] with h = w/2.
        let hcot = if w.abs() < SMALL_ANGLE {
            1.0 - w * w / 12.0
        } else {
            half * half.cos() / half.sin()
        };
        Vector3::new(
            hcot * self.x + half * self.y,
            -half * self.x + hcot * self.y,
            w,
        )
    }

    /// Right Jacobian of Exp at `ξ`: `Exp(ξ + δ) ≈ Exp(ξ)·Exp(Jr(ξ) δ)`.
    pub fn exp_jacobian(xi: &Vector3) -> Matrix3 {
        let (vx, vy, w) = (xi[0], xi[1], xi[2]);
        if w.abs() < SMALL_ANGLE {
            // Series of the closed form below.
            let w2 = w * w;
            let a = 1.0 - w2 / 6.0;
            let b = w / 2.0 - w * w2 / 24.0;
            let p = w / 6.0 - w * w2 / 120.0; // (w − sin w)/w²
            let q = 0.5 - w2 / 24.0; // (1 − cos w)/w²
            Matrix3::new(a, b, p * vx - q * vy, -b, a, q * vx + p * vy, 0.0, 0.0, 1.0)
        } else {
            let s = w.sin();
            let omc = one_minus_cos(w);
            let w2 = w * w;
            let p = (w - s) / w2;
            let q = omc / w2;
            Matrix3::new(
                s / w,
                omc / w,
                p * vx - q * vy,
                -omc / w,
                s / w,
                q * vx + p * vy,
                0.0,
                0.0,
                1.0,
            )
        }
    }

    /// Inverse right Jacobian of Exp at `ξ` (the Jacobian of Log): `Log(Exp(ξ)·Exp(δ)) ≈ ξ + Jr⁻¹(ξ) δ`.
    pub fn log_jacobian(xi: &Vector3) -> Matrix3 {
        // Jr has block form [[A, b], [0, 1]]; its inverse is [[A⁻¹, −A⁻¹b], [0, 1]].
        let j = Self::exp_jacobian(xi);
        let a = j.fixed_view::<2, 2>(0, 0).into_owned();
        let det = a[(0, 0)] * a[(1, 1)] - a[(0, 1)] * a[(1, 0)];
        let ainv = Matrix2::new(a[(1, 1)], -a[(0, 1)], -a[(1, 0)], a[(0, 0)]) / det;
        let b = Vector2::new(j[(0, 2)], j[(1, 2)]);
        let t = -ainv * b;
        Matrix3::new(
            ainv[(0, 0)],
            ainv[(0, 1)],
            t[0],
            ainv[(1, 0)],
            ainv[(1, 1)],
            t[1],
            0.0,
            0.0,
            1.0,
        )
    }

    /// `self · Exp(δ)`.
    pub fn retract(&self, delta: &Vector3) -> Pose2 {
        self.compose(&Pose2::exp(delta))
    }

    /// `Log(self⁻¹ · other)`.
    pub fn local(&self, other: &Pose2) -> Vector3 {
        self.between(other).log()
    }

    /// `local` with Jacobians `(ξ, ∂ξ/∂self, ∂ξ/∂other)`.
    pub fn local_with_jacobians(&self, other: &Pose2) -> (Vector3, Matrix3, Matrix3) {
        let d = self.between(other);
        let xi = d.log();
        let jl = Self::log_jacobian(&xi);
        (xi, -jl * d.inverse().adjoint(), jl)
    }

    /// Acts on a point: `R p + t`.
    pub fn transform_from(&self, p: &Vector2) -> Vector2 {
        self.rotation() * p + self.translation()
    }

    /// `transform_from` with Jacobians `(q, ∂q/∂pose (2×3), ∂q/∂p (2×2))`.
    pub fn transform_from_with_jacobians(
        &self,
        p: &Vector2,
    ) -> (Vector2, nalgebra::Matrix2x3<f64>, Matrix2) {
        let r = self.rotation();
        let q = r * p + self.translation();
        let rp = r * Vector2::new(-p[1], p[0]);
        let jpose =
            nalgebra::Matrix2x3::new(r[(0, 0)], r[(0, 1)], rp[0], r[(1, 0)], r[(1, 1)], rp[1]);
        (q, jpose, r)
    }

    /// Inverse action on a point: `Rᵀ (p − t)` (a world point expressed in this frame).
    pub fn transform_to(&self, p: &Vector2) -> Vector2 {
        self.rotation().transpose() * (p - self.translation())
    }

    /// `transform_to` with Jacobians `(q, ∂q/∂pose (2×3), ∂q/∂p (2×2))`.
    pub fn transform_to_with_jacobians(
        &self,
        p: &Vector2,
    ) -> (Vector2, nalgebra::Matrix2x3<f64>, Matrix2) {
        let rt = self.rotation().transpose();
        let q = rt * (p - self.translation());
        let jpose = nalgebra::Matrix2x3::new(-1.0, 0.0, q[1], 0.0, -1.0, -q[0]);
        (q, jpose, rt)
    }
}

impl std::ops::Mul for Pose2 {
    type Output = Pose2;
    fn mul(self, rhs: Pose2) -> Pose2 {
        self.compose(&rhs)
    }
}

impl std::fmt::Display for Pose2 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "({:.6}, {:.6}, {:.6})", self.x, self.y, self.theta)
    }
}
