//! The exact limit surface of a support pressure (Goyal, Ruina and Papadopoulos 1991; Zhou
//! et al. 2017 model an unknown pressure as point supports): the wrench a pusher must apply
//! to keep an object moving at a twist is the support friction's opposite, the gradient of
//! the frictional dissipation. The ellipsoid of [`crate::QuasiStaticFactor`] approximates it
//! by its second moment alone; at a twist whose centre of rotation is near or inside the
//! footprint the two differ by tens of degrees (measured: docs/results.md, *The exact limit
//! surface*). Written by hand: no crate has planar support friction.

use serde::{Deserialize, Serialize};
use touchtrack_geometry::{ObjectOutline, Vector2, Vector3};

/// Below this speed (m per step, or m/s) a support point's velocity direction is smoothed:
/// far below any pushing motion, it keeps the wrench smooth (linear) at rest.
const SPEED_EPS: f64 = 1e-7;

/// Point supports `p_k` (object frame, m) carrying fractions `w_k` (Σ = 1) of the object's
/// support friction; their centre and mean distance are kept, as every residual uses them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Supports", into = "Supports")]
pub struct SupportLimitSurface {
    points: Vec<[f64; 2]>,
    weights: Vec<f64>,
    centre: Vector2,
    c: f64,
}

/// What is stored of a [`SupportLimitSurface`] (the rest follows from it).
#[derive(Clone, Serialize, Deserialize)]
struct Supports {
    points: Vec<[f64; 2]>,
    weights: Vec<f64>,
}

impl TryFrom<Supports> for SupportLimitSurface {
    type Error = &'static str;
    fn try_from(s: Supports) -> Result<Self, Self::Error> {
        Self::normalised(&s.points, s.weights)
            .ok_or("supports: need as many finite points as weights ≥ 0 summing to 1")
    }
}

impl From<SupportLimitSurface> for Supports {
    fn from(s: SupportLimitSurface) -> Self {
        Supports {
            points: s.points,
            weights: s.weights,
        }
    }
}

impl SupportLimitSurface {
    /// Supports at `points` with weights `weights` (normalised to sum 1); `None` when they are
    /// empty, of different lengths, not finite, or a weight is negative or all are zero.
    pub fn new(points: &[[f64; 2]], weights: &[f64]) -> Option<Self> {
        let total: f64 = weights.iter().sum();
        let normalised: Vec<f64> = weights.iter().map(|w| w / total).collect();
        Self::normalised(points, normalised)
    }

    /// [`Self::new`] for weights that already sum to 1 (kept bit for bit, as stored).
    fn normalised(points: &[[f64; 2]], weights: Vec<f64>) -> Option<Self> {
        let finite = points
            .iter()
            .flatten()
            .chain(&weights)
            .all(|x| x.is_finite());
        let total: f64 = weights.iter().sum();
        let valid = finite && weights.iter().all(|w| *w >= 0.0) && (total - 1.0).abs() < 1e-9;
        if !(valid && !points.is_empty() && points.len() == weights.len()) {
            return None;
        }
        let centre = points
            .iter()
            .zip(&weights)
            .fold(Vector2::zeros(), |a, (p, w)| a + Vector2::from(*p) * *w);
        let c = points
            .iter()
            .zip(&weights)
            .map(|(p, w)| w * (Vector2::from(*p) - centre).norm())
            .sum();
        Some(Self {
            points: points.to_vec(),
            weights,
            centre,
            c,
        })
    }

    /// A uniform pressure over `outline`: the centres of a `cells × cells` grid over its
    /// bounding box about the frame origin that lie inside it, equally weighted (`None` if
    /// none does).
    pub fn uniform(outline: &ObjectOutline, cells: usize) -> Option<Self> {
        let n = cells.max(1);
        let h = outline.half_extents();
        let mut points = Vec::with_capacity(n * n);
        for i in 0..n {
            for j in 0..n {
                let q = Vector2::new(
                    -h[0] + (i as f64 + 0.5) * 2.0 * h[0] / n as f64,
                    -h[1] + (j as f64 + 0.5) * 2.0 * h[1] / n as f64,
                );
                if outline.sdf(&q) < 0.0 {
                    points.push([q[0], q[1]]);
                }
            }
        }
        Self::new(&points, &vec![1.0; points.len()])
    }

    /// The supports' number.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether there are none (never, for a constructed value).
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The centre of friction: the weighted mean of the supports.
    pub fn centre(&self) -> Vector2 {
        self.centre
    }

    /// The ratio `c = τ_max / f_max` of the ellipsoid that approximates it: the weighted mean
    /// distance of the supports from their centre.
    pub fn c(&self) -> f64 {
        self.c
    }

    /// The wrench `[fx, fy, τ]` (about the frame's origin, unit total friction) that keeps
    /// the object moving at the twist `(v, ω)` (object frame, `v` of the origin), with the
    /// supports moved to `centre + scale·(p_k − p̄)` (`p̄` their own centre): a shifted
    /// centre of friction and a scaled `c`.
    pub fn wrench(&self, v: &Vector2, w: f64, centre: &Vector2, scale: f64) -> Vector3 {
        let own = self.centre;
        let moved = self.points.iter().zip(&self.weights);
        let supports = moved.map(|(p, m)| (centre + (Vector2::from(*p) - own) * scale, *m));
        touchtrack_geometry::support_wrench(supports, v, w, SPEED_EPS)
    }

    /// [`Self::wrench`] as the ellipsoid's rows use it: scaled to the twist's size, so that
    /// on an ellipsoidal surface of ratio `c` it is `(v, c²ω)`, linear in the twist — the
    /// wrench's direction, with the length `√(|v|² + c²ω²)` in the norm `√(|f|² + (τ/c)²)`.
    pub fn scaled_wrench(
        &self,
        v: &Vector2,
        w: f64,
        centre: &Vector2,
        scale: f64,
        c: f64,
    ) -> Vector3 {
        let f = self.wrench(v, w, centre, scale);
        let twist = (v.norm_squared() + c * c * w * w).sqrt();
        let norm = (f[0] * f[0] + f[1] * f[1] + (f[2] / c).powi(2)).sqrt();
        if norm <= 0.0 {
            return Vector3::zeros();
        }
        f * (twist / norm)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use touchtrack_geometry::{OutlineBase, Shape};

    fn square() -> ObjectOutline {
        ObjectOutline::sharp(OutlineBase::Shape(Shape::Rect {
            width: 0.1,
            height: 0.1,
        }))
    }

    #[test]
    fn uniform_grid_has_the_shape_s_c_and_centre() {
        let outline = square();
        let s = SupportLimitSurface::uniform(&outline, 24).unwrap();
        assert_eq!(s.len(), 24 * 24);
        assert!(s.centre().norm() < 1e-12);
        let c = outline.limit_surface_ratio();
        assert!((s.c() - c).abs() < 0.01 * c, "{} vs {c}", s.c());
    }

    #[test]
    fn pure_translation_needs_the_opposite_of_friction_and_no_torque_at_the_centre() {
        let s = SupportLimitSurface::uniform(&square(), 12).unwrap();
        let f = s.wrench(&Vector2::new(0.003, 0.0), 0.0, &Vector2::zeros(), 1.0);
        assert!((f[0] - 1.0).abs() < 1e-9 && f[1].abs() < 1e-9 && f[2].abs() < 1e-9);
    }

    #[test]
    fn pure_rotation_needs_only_torque_of_the_mean_distance() {
        let s = SupportLimitSurface::uniform(&square(), 12).unwrap();
        // (Rates of a second's motion: the smoothing at rest is negligible there.)
        let f = s.wrench(&Vector2::zeros(), 1.0, &Vector2::zeros(), 1.0);
        assert!(f[0].abs() < 1e-9 && f[1].abs() < 1e-9);
        assert!((f[2] - s.c()).abs() < 1e-9 * s.c());
    }

    #[test]
    fn scaled_wrench_is_the_ellipsoid_s_at_pure_motions_and_homogeneous() {
        let s = SupportLimitSurface::uniform(&square(), 12).unwrap();
        let c = s.c();
        let o = Vector2::zeros();
        let t = s.scaled_wrench(&Vector2::new(0.0, 0.002), 0.0, &o, 1.0, c);
        assert!((t - Vector3::new(0.0, 0.002, 0.0)).norm() < 1e-12);
        let r = s.scaled_wrench(&Vector2::zeros(), 0.02, &o, 1.0, c);
        assert!((r - Vector3::new(0.0, 0.0, c * c * 0.02)).norm() < 1e-12);
        // Doubling the twist doubles it (away from the smoothing at rest).
        let (v, w) = (Vector2::new(0.001, -0.002), 0.03);
        let a = s.scaled_wrench(&v, w, &o, 1.0, c);
        let b = s.scaled_wrench(&(v * 2.0), 2.0 * w, &o, 1.0, c);
        assert!((b - a * 2.0).norm() < 1e-9 * a.norm());
    }

    #[test]
    fn its_power_is_the_dissipation_and_shifting_the_supports_moves_the_centre() {
        let s = SupportLimitSurface::uniform(&square(), 10).unwrap();
        let (v, w) = (Vector2::new(0.02, 0.01), -0.4);
        let centre = Vector2::new(0.01, -0.005);
        let f = s.wrench(&v, w, &centre, 1.3);
        // Power = Σ w_k |v_k| with the moved supports.
        let own = s.centre();
        let dissipation: f64 = s
            .points
            .iter()
            .zip(&s.weights)
            .map(|(p, m)| {
                let p = centre + (Vector2::from(*p) - own) * 1.3;
                m * Vector2::new(v[0] - w * p[1], v[1] + w * p[0]).norm()
            })
            .sum();
        let power = f[0] * v[0] + f[1] * v[1] + f[2] * w;
        assert!((power - dissipation).abs() < 1e-9 * dissipation);
    }

    #[test]
    fn a_serialized_surface_reads_back_the_same_and_a_bad_one_is_refused() {
        let s = SupportLimitSurface::uniform(&square(), 6).unwrap();
        let json = serde_json::to_string(&s).unwrap();
        assert!(
            !json.contains("centre"),
            "only the supports are stored: {json}"
        );
        let back: SupportLimitSurface = serde_json::from_str(&json).unwrap();
        assert_eq!(back, s);
        let bad = r#"{"points": [[0.0, 0.0]], "weights": [0.0]}"#;
        assert!(serde_json::from_str::<SupportLimitSurface>(bad).is_err());
    }

    #[test]
    fn bad_supports_are_refused() {
        assert!(SupportLimitSurface::new(&[], &[]).is_none());
        assert!(SupportLimitSurface::new(&[[0.0, 0.0]], &[0.0]).is_none());
        assert!(SupportLimitSurface::new(&[[f64::NAN, 0.0]], &[1.0]).is_none());
        assert!(SupportLimitSurface::new(&[[0.0, 0.0]], &[1.0, 2.0]).is_none());
        assert!(SupportLimitSurface::new(&[[0.0, 0.0], [1.0, 0.0]], &[-1.0, 2.0]).is_none());
    }
}
