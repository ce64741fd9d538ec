//! Planar support friction: the wrench that keeps point supports sliding at a body twist (the
//! gradient of their frictional dissipation, Goyal, Ruina and Papadopoulos 1991). The
//! simulator moves objects by it and the estimator's exact limit surface predicts with it, so
//! it lives here, below both.

use crate::{Vector2, Vector3};

/// The velocity of the body point `p` under the body twist `(v, ω)` (`v` of the frame's origin).
pub fn point_velocity(p: &Vector2, v: &Vector2, w: f64) -> Vector2 {
    Vector2::new(v[0] - w * p[1], v[1] + w * p[0])
}

/// `Σ_k m_k [u_k, p_k × u_k]`, `u_k` the unit velocity of support `p_k` under the twist
/// `(v, ω)`, regularised as `v_k / √(|v_k|² + eps²)` so it stays smooth at rest: the wrench
/// `[fx, fy, τ]` a pusher applies to keep supports `(p_k, m_k)` moving at that twist.
pub fn support_wrench(
    supports: impl IntoIterator<Item = (Vector2, f64)>,
    v: &Vector2,
    w: f64,
    eps: f64,
) -> Vector3 {
    let mut out = Vector3::zeros();
    for (p, m) in supports {
        let pv = point_velocity(&p, v, w);
        let u = pv / (pv.norm_squared() + eps * eps).sqrt();
        out += Vector3::new(u[0], u[1], p[0] * u[1] - p[1] * u[0]) * m;
    }
    out
}
