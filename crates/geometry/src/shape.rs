//! Object outlines with exact signed distance functions.

use crate::pose2::Vector2;
use serde::{Deserialize, Serialize};

/// Which of the paper's object shapes a [`Shape`] is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ShapeKind {
    /// A disc.
    Disc,
    /// An axis-aligned rectangle.
    Rect,
    /// An axis-aligned ellipse.
    Ellip,
}

impl ShapeKind {
    /// Its name in files and messages (`disc`, `rect`, `ellip`).
    pub fn name(&self) -> &'static str {
        match self {
            ShapeKind::Disc => "disc",
            ShapeKind::Rect => "rect",
            ShapeKind::Ellip => "ellip",
        }
    }
}

/// A planar object outline in its own frame (centred on the origin, axis-aligned).
///
/// Signed distances are exact, positive outside, in metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Shape {
    /// Disc of radius `radius`.
    Disc {
        /// Radius (m).
        radius: f64,
    },
    /// Rectangle with full side lengths `width` (along x) and `height` (along y).
    Rect {
        /// Full extent along x (m).
        width: f64,
        /// Full extent along y (m).
        height: f64,
    },
    /// Ellipse with full axes `width` (along x) and `height` (along y).
    Ellip {
        /// Full axis along x (m).
        width: f64,
        /// Full axis along y (m).
        height: f64,
    },
}

impl Shape {
    /// The paper's disc: radius 0.088 m.
    pub const PAPER_DISC: Shape = Shape::Disc { radius: 0.088 };
    /// The paper's rectangle: 0.2363 × 0.1579 m.
    pub const PAPER_RECT: Shape = Shape::Rect {
        width: 0.2363,
        height: 0.1579,
    };
    /// The paper's ellipse: full axes 0.1638 × 0.2428 m.
    pub const PAPER_ELLIP: Shape = Shape::Ellip {
        width: 0.1638,
        height: 0.2428,
    };

    /// The paper's shape of a given kind.
    pub fn paper(kind: ShapeKind) -> Shape {
        match kind {
            ShapeKind::Disc => Self::PAPER_DISC,
            ShapeKind::Rect => Self::PAPER_RECT,
            ShapeKind::Ellip => Self::PAPER_ELLIP,
        }
    }

    /// Which kind of shape this is.
    pub fn kind(&self) -> ShapeKind {
        match self {
            Shape::Disc { .. } => ShapeKind::Disc,
            Shape::Rect { .. } => ShapeKind::Rect,
            Shape::Ellip { .. } => ShapeKind::Ellip,
        }
    }

    /// True when every dimension is finite and positive.
    pub fn is_valid(&self) -> bool {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        match *self {
            Shape::Disc { radius } => ok(radius),
            Shape::Rect { width, height } | Shape::Ellip { width, height } => {
                ok(width) && ok(height)
            }
        }
    }

    /// Half-extents of the axis-aligned bounding box.
    pub fn half_extents(&self) -> Vector2 {
        match *self {
            Shape::Disc { radius } => Vector2::new(radius, radius),
            Shape::Rect { width, height } | Shape::Ellip { width, height } => {
                Vector2::new(0.5 * width, 0.5 * height)
            }
        }
    }

    /// Signed distance from `p` to the outline (positive outside).
    pub fn sdf(&self, p: &Vector2) -> f64 {
        self.sdf_with_gradient(p).0
    }

    /// Signed distance and its gradient (the outward unit normal of the closest boundary point).
    pub fn sdf_with_gradient(&self, p: &Vector2) -> (f64, Vector2) {
        match *self {
            Shape::Disc { radius } => {
                let n = p.norm();
                let g = if n > 0.0 {
                    p / n
                } else {
                    Vector2::new(1.0, 0.0)
                };
                (n - radius, g)
            }
            Shape::Rect { width, height } => box_sdf(p, 0.5 * width, 0.5 * height),
            Shape::Ellip { width, height } => ellipse_sdf(p, 0.5 * width, 0.5 * height),
        }
    }

    /// The closest point on the outline to `p`.
    pub fn closest_point(&self, p: &Vector2) -> Vector2 {
        let (d, g) = self.sdf_with_gradient(p);
        p - d * g
    }

    /// Limit-surface ratio `c = τ_max / f_max` for a uniform pressure distribution: the mean
    /// distance of the area from the centroid (docs/design.md §2).
    pub fn limit_surface_ratio(&self) -> f64 {
        match *self {
            Shape::Disc { radius } => 2.0 * radius / 3.0,
            Shape::Rect { width, height } => {
                let (a, b) = (0.5 * width, 0.5 * height);
                let d = (a * a + b * b).sqrt();
                (2.0 * a * b * d + a.powi(3) * ((b + d) / a).ln() + b.powi(3) * ((a + d) / b).ln())
                    / (6.0 * a * b)
            }
            Shape::Ellip { width, height } => {
                let (a, b) = (0.5 * width, 0.5 * height);
                let h = ((a - b) / (a + b)).powi(2);
                let perimeter = std::f64::consts::PI
                    * (a + b)
                    * (1.0 + 3.0 * h / (10.0 + (4.0 - 3.0 * h).sqrt()));
                perimeter / (3.0 * std::f64::consts::PI)
            }
        }
    }
}

fn box_sdf(p: &Vector2, hx: f64, hy: f64) -> (f64, Vector2) {
    let sx = if p[0] < 0.0 { -1.0 } else { 1.0 };
    let sy = if p[1] < 0.0 { -1.0 } else { 1.0 };
    let dx = p[0].abs() - hx;
    let dy = p[1].abs() - hy;
    if dx > 0.0 || dy > 0.0 {
        let ox = dx.max(0.0);
        let oy = dy.max(0.0);
        let n = (ox * ox + oy * oy).sqrt();
        (n, Vector2::new(sx * ox / n, sy * oy / n))
    } else if dx > dy {
        (dx, Vector2::new(sx, 0.0))
    } else {
        (dy, Vector2::new(0.0, sy))
    }
}

/// Exact ellipse distance by Eberly's robust bisection on the closest-point equation, in the
/// first quadrant (the ellipse is symmetric), which also handles the circle and the medial axis.
fn ellipse_sdf(p: &Vector2, a: f64, b: f64) -> (f64, Vector2) {
    let sx = if p[0] < 0.0 { -1.0 } else { 1.0 };
    let sy = if p[1] < 0.0 { -1.0 } else { 1.0 };
    let (y0, y1) = (p[0].abs(), p[1].abs());
    let inside = (y0 / a).powi(2) + (y1 / b).powi(2) < 1.0;
    // Work with e0 ≥ e1 by swapping axes if needed.
    let swap = a < b;
    let (e0, e1, z0, z1) = if swap { (b, a, y1, y0) } else { (a, b, y0, y1) };
    let (x0, x1) = closest_on_ellipse_first_quadrant(e0, e1, z0, z1);
    let (qx, qy) = if swap { (x1, x0) } else { (x0, x1) };
    let dist = ((y0 - qx).powi(2) + (y1 - qy).powi(2)).sqrt();
    // Outward normal at the closest point.
    let mut n = Vector2::new(qx / (a * a), qy / (b * b));
    let nn = n.norm();
    n = if nn > 0.0 {
        n / nn
    } else {
        Vector2::new(1.0, 0.0)
    };
    let g = Vector2::new(sx * n[0], sy * n[1]);
    (if inside { -dist } else { dist }, g)
}

fn closest_on_ellipse_first_quadrant(e0: f64, e1: f64, y0: f64, y1: f64) -> (f64, f64) {
    if y1 > 0.0 {
        if y0 > 0.0 {
            let z0 = y0 / e0;
            let z1 = y1 / e1;
            let g = z0 * z0 + z1 * z1 - 1.0;
            if g != 0.0 {
                let r0 = (e0 / e1).powi(2);
                let sbar = bisect_root(r0, z0, z1, g);
                let x0 = r0 * y0 / (sbar + r0);
                let x1 = y1 / (sbar + 1.0);
                (x0, x1)
            } else {
                (y0, y1)
            }
        } else {
            (0.0, e1)
        }
    } else {
        let numer0 = e0 * y0;
        let denom0 = e0 * e0 - e1 * e1;
        if numer0 < denom0 {
            let xde0 = numer0 / denom0;
            let x0 = e0 * xde0;
            let x1 = e1 * (1.0 - xde0 * xde0).max(0.0).sqrt();
            (x0, x1)
        } else {
            (e0, 0.0)
        }
    }
}

fn bisect_root(r0: f64, z0: f64, z1: f64, g: f64) -> f64 {
    let n0 = r0 * z0;
    let mut s0 = z1 - 1.0;
    let mut s1 = if g < 0.0 {
        0.0
    } else {
        (n0 * n0 + z1 * z1).sqrt() - 1.0
    };
    let mut s = 0.0;
    for _ in 0..200 {
        s = 0.5 * (s0 + s1);
        if s == s0 || s == s1 {
            break;
        }
        let ratio0 = n0 / (s + r0);
        let ratio1 = z1 / (s + 1.0);
        let gs = ratio0 * ratio0 + ratio1 * ratio1 - 1.0;
        if gs > 0.0 {
            s0 = s;
        } else if gs < 0.0 {
            s1 = s;
        } else {
            break;
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limit_surface_unit_square() {
        let c = Shape::Rect {
            width: 1.0,
            height: 1.0,
        }
        .limit_surface_ratio();
        assert!((c - 0.3826).abs() < 1e-4, "{c}");
        let c = Shape::Disc { radius: 0.088 }.limit_surface_ratio();
        assert!((c - 2.0 * 0.088 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn ellipse_limit_surface_matches_circle() {
        let r = 0.1;
        let c = Shape::Ellip {
            width: 2.0 * r,
            height: 2.0 * r,
        }
        .limit_surface_ratio();
        // P/(3π) for a circle is 2R/3, the disc's exact value.
        assert!((c - 2.0 * r / 3.0).abs() < 1e-12);
    }

    #[test]
    fn disc_and_circle_ellipse_agree() {
        let d = Shape::Disc { radius: 0.1 };
        let e = Shape::Ellip {
            width: 0.2,
            height: 0.2,
        };
        for &(x, y) in &[
            (0.3, 0.1),
            (0.01, -0.02),
            (-0.05, 0.2),
            (0.0, 0.0),
            (0.1, 0.0),
        ] {
            let p = Vector2::new(x, y);
            assert!((d.sdf(&p) - e.sdf(&p)).abs() < 1e-9, "{x} {y}");
        }
    }

    #[test]
    fn ellipse_distance_is_exact_against_dense_sampling() {
        let (a, b) = (0.0819, 0.1214);
        let e = Shape::Ellip {
            width: 2.0 * a,
            height: 2.0 * b,
        };
        let pts: Vec<Vector2> = (0..20000)
            .map(|i| {
                let t = i as f64 / 20000.0 * std::f64::consts::TAU;
                Vector2::new(a * t.cos(), b * t.sin())
            })
            .collect();
        for &(x, y) in &[
            (0.2, 0.05),
            (-0.01, 0.03),
            (0.05, -0.3),
            (0.0, 0.0),
            (0.08, 0.0),
            (0.0, 0.1),
        ] {
            let p = Vector2::new(x, y);
            let brute = pts
                .iter()
                .map(|q| (q - p).norm())
                .fold(f64::INFINITY, f64::min);
            let d = e.sdf(&p);
            assert!(
                (d.abs() - brute).abs() < 2e-5,
                "p=({x},{y}) exact {d} brute {brute}"
            );
        }
    }

    #[test]
    fn box_sdf_values() {
        let r = Shape::Rect {
            width: 2.0,
            height: 1.0,
        };
        assert!((r.sdf(&Vector2::new(2.0, 0.0)) - 1.0).abs() < 1e-12);
        assert!((r.sdf(&Vector2::new(0.0, 0.0)) + 0.5).abs() < 1e-12);
        assert!((r.sdf(&Vector2::new(4.0, 4.5)) - 5.0).abs() < 1e-12);
    }
}
