//! The outline of a pushed object in general: one of the paper's shapes or a convex polygon,
//! with its corners optionally rounded — what a pushing log describes (MIT Push's blocks,
//! triangles and ellipses) and what the round-probe estimator and simulator share.

use crate::{Polygon, Shape, Vector2};

/// The sharp outline an [`ObjectOutline`] is built on.
#[derive(Clone, Debug, PartialEq)]
pub enum OutlineBase {
    /// A disc, rectangle or ellipse (centred, axis-aligned).
    Shape(Shape),
    /// A convex polygon (vertices in the object frame).
    Polygon(Polygon),
}

impl OutlineBase {
    fn sdf_with_gradient(&self, p: &Vector2) -> (f64, Vector2) {
        match self {
            OutlineBase::Shape(s) => s.sdf_with_gradient(p),
            OutlineBase::Polygon(poly) => poly.sdf_with_gradient(p),
        }
    }
}

/// An object outline in its own frame: a sharp base shape, or (corner radius `ρ > 0`) the same
/// outline with every corner rounded to radius `ρ`, the edges staying where they are. The
/// rounded outline is the base shrunk by `ρ` and grown back by a disc of radius `ρ`, so its
/// signed distance is exact: `sdf_core(p) − ρ`.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectOutline {
    base: OutlineBase,
    corner_radius: f64,
    /// The base shrunk by `corner_radius` (the base itself when sharp).
    core: OutlineBase,
}

/// Quadrature grid size per axis for properties of rounded outlines (relative error ~1e-4).
const QUADRATURE_CELLS: usize = 800;

impl ObjectOutline {
    /// A sharp outline.
    pub fn sharp(base: OutlineBase) -> ObjectOutline {
        ObjectOutline {
            core: base.clone(),
            base,
            corner_radius: 0.0,
        }
    }

    /// `base` with its corners rounded to `corner_radius` (m, 0 = sharp). Only rectangles and
    /// polygons have corners; the radius must leave every edge a positive length.
    pub fn rounded(base: OutlineBase, corner_radius: f64) -> Result<ObjectOutline, String> {
        if !(corner_radius.is_finite() && corner_radius >= 0.0) {
            return Err(format!(
                "corner radius {corner_radius} must be finite and ≥ 0"
            ));
        }
        if corner_radius == 0.0 {
            return Ok(Self::sharp(base));
        }
        let core = match &base {
            OutlineBase::Shape(Shape::Rect { width, height }) => {
                if 2.0 * corner_radius >= width.min(*height) {
                    return Err(format!(
                        "corner radius {corner_radius} m is too large for a {width} × {height} m \
                         rectangle"
                    ));
                }
                OutlineBase::Shape(Shape::Rect {
                    width: width - 2.0 * corner_radius,
                    height: height - 2.0 * corner_radius,
                })
            }
            OutlineBase::Shape(_) => {
                return Err("only rectangles and polygons have corners to round".into())
            }
            OutlineBase::Polygon(p) => OutlineBase::Polygon(inset(p, corner_radius)?),
        };
        Ok(ObjectOutline {
            base,
            corner_radius,
            core,
        })
    }

    /// The same outline with its centroid moved to the frame origin, and the centroid it had
    /// (the quasi-static model turns the object about its centre of friction, which for a
    /// uniform pressure is the centroid). A pose `o` of the original frame is `o ∘ (c, 0)` in
    /// the new one.
    pub fn centred(&self) -> (ObjectOutline, Vector2) {
        let c = self.centroid();
        match &self.base {
            OutlineBase::Polygon(p) if c.norm() > 0.0 => {
                let shifted: Vec<Vector2> = p.vertices().iter().map(|v| v - c).collect();
                // Translating keeps a valid convex polygon and a valid rounding radius.
                match Polygon::new(&shifted).and_then(|q| {
                    ObjectOutline::rounded(OutlineBase::Polygon(q), self.corner_radius)
                }) {
                    Ok(o) => (o, c),
                    Err(_) => (self.clone(), Vector2::zeros()),
                }
            }
            _ => (self.clone(), Vector2::zeros()),
        }
    }

    /// The sharp outline it is built on.
    pub fn base(&self) -> &OutlineBase {
        &self.base
    }

    /// The corner rounding radius (m).
    pub fn corner_radius(&self) -> f64 {
        self.corner_radius
    }

    /// Signed distance (m, positive outside) and its gradient (outward unit normal of the
    /// nearest boundary point).
    pub fn sdf_with_gradient(&self, p: &Vector2) -> (f64, Vector2) {
        let (d, g) = self.core.sdf_with_gradient(p);
        (d - self.corner_radius, g)
    }

    /// Signed distance (m, positive outside).
    pub fn sdf(&self, p: &Vector2) -> f64 {
        self.sdf_with_gradient(p).0
    }

    /// The boundary point nearest `p`.
    pub fn closest_point(&self, p: &Vector2) -> Vector2 {
        let (d, g) = self.sdf_with_gradient(p);
        p - d * g
    }

    /// Half-extents of the axis-aligned bounding box about the frame origin (the larger side
    /// on each axis).
    pub fn half_extents(&self) -> Vector2 {
        let pts = self.boundary(256);
        let mut h = Vector2::zeros();
        for p in &pts {
            h[0] = h[0].max(p[0].abs());
            h[1] = h[1].max(p[1].abs());
        }
        h
    }

    /// `n` boundary points in counter-clockwise order (for plots): the outline's points nearest
    /// a far circle's, which for a convex outline covers it.
    pub fn boundary(&self, n: usize) -> Vec<Vector2> {
        // Any interior point will do as the centre: the core's centroid is one, in closed form.
        let centre = match &self.core {
            OutlineBase::Shape(_) => Vector2::zeros(),
            OutlineBase::Polygon(p) => p.centroid(),
        };
        let far = 1e3 * (1.0 + centre.norm());
        (0..n.max(3))
            .map(|k| {
                let a = std::f64::consts::TAU * k as f64 / n.max(3) as f64;
                self.closest_point(&(centre + Vector2::new(a.cos(), a.sin()) * far))
            })
            .collect()
    }

    /// Area (m²).
    pub fn area(&self) -> f64 {
        match (&self.base, self.corner_radius > 0.0) {
            (OutlineBase::Shape(Shape::Disc { radius }), _) => {
                std::f64::consts::PI * radius * radius
            }
            (OutlineBase::Shape(Shape::Ellip { width, height }), _) => {
                std::f64::consts::PI * 0.25 * width * height
            }
            (OutlineBase::Shape(Shape::Rect { width, height }), false) => width * height,
            (OutlineBase::Polygon(p), false) => p.area(),
            _ => self.quadrature(|_| 1.0),
        }
    }

    /// Centroid (object frame).
    pub fn centroid(&self) -> Vector2 {
        match &self.base {
            OutlineBase::Shape(_) => Vector2::zeros(),
            OutlineBase::Polygon(p) if self.corner_radius == 0.0 => p.centroid(),
            OutlineBase::Polygon(_) => {
                let a = self.quadrature(|_| 1.0);
                Vector2::new(self.quadrature(|q| q[0]), self.quadrature(|q| q[1])) / a
            }
        }
    }

    /// The limit-surface ratio `c = τ_max / f_max` of a uniform pressure distribution about the
    /// frame origin: the mean distance from the origin over the area. Exact for sharp outlines
    /// (closed forms; polygons by exact integration); by midpoint quadrature on an 800 × 800
    /// grid for rounded ones.
    pub fn limit_surface_ratio(&self) -> f64 {
        match (&self.base, self.corner_radius > 0.0) {
            (OutlineBase::Shape(s), false) => s.limit_surface_ratio(),
            (OutlineBase::Polygon(p), false) => p.limit_surface_ratio(),
            _ => self.quadrature(|q| q.norm()) / self.quadrature(|_| 1.0),
        }
    }

    /// `∫ f dA` over the outline by the midpoint rule on its bounding box.
    fn quadrature(&self, f: impl Fn(&Vector2) -> f64) -> f64 {
        let pts = self.boundary(512);
        let (mut lo, mut hi) = (pts[0], pts[0]);
        for p in &pts {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let n = QUADRATURE_CELLS;
        let (hx, hy) = ((hi[0] - lo[0]) / n as f64, (hi[1] - lo[1]) / n as f64);
        let mut total = 0.0;
        for i in 0..n {
            for j in 0..n {
                let q = Vector2::new(lo[0] + (i as f64 + 0.5) * hx, lo[1] + (j as f64 + 0.5) * hy);
                if self.sdf(&q) < 0.0 {
                    total += f(&q);
                }
            }
        }
        total * hx * hy
    }
}

/// The convex polygon whose edges are `p`'s moved inward by `r`.
fn inset(p: &Polygon, r: f64) -> Result<Polygon, String> {
    let v = p.vertices();
    let n = v.len();
    // Edge i from v[i] to v[i+1]: outward normal and offset line n·x = d − r.
    let lines: Vec<(Vector2, f64)> = (0..n)
        .map(|i| {
            let e = v[(i + 1) % n] - v[i];
            let normal = Vector2::new(e[1], -e[0]).normalize();
            (normal, normal.dot(&v[i]) - r)
        })
        .collect();
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let (n0, d0) = lines[(i + n - 1) % n];
        let (n1, d1) = lines[i];
        let det = n0[0] * n1[1] - n0[1] * n1[0];
        if det.abs() < 1e-12 {
            continue; // parallel neighbours: the vertex is not a corner
        }
        out.push(Vector2::new(
            (d0 * n1[1] - d1 * n0[1]) / det,
            (n0[0] * d1 - n1[0] * d0) / det,
        ));
    }
    let core = Polygon::new(&out)
        .map_err(|e| format!("corner radius {r} m is too large for this polygon ({e})"))?;
    // Too large a radius turns edges inside out while staying convex: the core must keep
    // every edge's direction.
    let ok =
        core.vertices().len() == out.len() && out.iter().all(|q| p.sdf(q) <= -r + 1e-9 * (1.0 + r));
    if !ok {
        return Err(format!("corner radius {r} m is too large for this polygon"));
    }
    Ok(core)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(side: f64) -> Polygon {
        let h = 0.5 * side;
        Polygon::new(&[
            Vector2::new(-h, -h),
            Vector2::new(h, -h),
            Vector2::new(h, h),
            Vector2::new(-h, h),
        ])
        .unwrap()
    }

    #[test]
    fn rounded_square_polygon_equals_rounded_rect() {
        let rho = 0.01;
        let poly = ObjectOutline::rounded(OutlineBase::Polygon(square(0.1)), rho).unwrap();
        let rect = ObjectOutline::rounded(
            OutlineBase::Shape(Shape::Rect {
                width: 0.1,
                height: 0.1,
            }),
            rho,
        )
        .unwrap();
        for &(x, y) in &[
            (0.2, 0.1),
            (0.05, 0.05),
            (0.0, 0.0),
            (0.049, 0.01),
            (-0.3, 0.02),
        ] {
            let p = Vector2::new(x, y);
            assert!((poly.sdf(&p) - rect.sdf(&p)).abs() < 1e-12, "{x} {y}");
        }
        // A rounded corner sits ρ(√2 − 1) inside the sharp one along the diagonal.
        let corner = Vector2::new(0.05, 0.05);
        let expected = rho * (2f64.sqrt() - 1.0);
        assert!((poly.sdf(&corner) - expected).abs() < 1e-12);
    }

    #[test]
    fn sharp_properties_match_the_shape_closed_forms() {
        let s = ObjectOutline::sharp(OutlineBase::Polygon(square(0.099)));
        let r = Shape::Rect {
            width: 0.099,
            height: 0.099,
        };
        assert!((s.limit_surface_ratio() - r.limit_surface_ratio()).abs() < 1e-12);
        assert!((s.area() - 0.099 * 0.099).abs() < 1e-15);
        let h = s.half_extents();
        assert!((h[0] - 0.0495).abs() < 1e-9 && (h[1] - 0.0495).abs() < 1e-9);
    }

    #[test]
    fn quadrature_of_a_rounded_outline_is_close_to_exact() {
        // Area of a rounded square: s² − (4 − π) ρ².
        let (side, rho) = (0.1, 0.02);
        let o = ObjectOutline::rounded(OutlineBase::Polygon(square(side)), rho).unwrap();
        let exact = side * side - (4.0 - std::f64::consts::PI) * rho * rho;
        assert!((o.area() - exact).abs() / exact < 1e-3, "{}", o.area());
        assert!(o.centroid().norm() < 1e-6);
        // Rounding removes area far from the centre: c drops a little below the sharp one's.
        let sharp = Shape::Rect {
            width: side,
            height: side,
        }
        .limit_surface_ratio();
        let c = o.limit_surface_ratio();
        assert!(c < sharp && c > 0.95 * sharp, "{c} vs {sharp}");
    }

    #[test]
    fn on_the_boundary_the_gradient_points_out() {
        let o = ObjectOutline::sharp(OutlineBase::Polygon(square(0.1)));
        for p in [Vector2::new(0.05, 0.01), Vector2::new(-0.02, -0.05)] {
            let (d, g) = o.sdf_with_gradient(&p);
            assert_eq!(d, 0.0);
            assert!(g.dot(&p) > 0.0, "{p:?}: {g:?}");
        }
    }

    #[test]
    fn bad_radii_are_refused() {
        let disc = OutlineBase::Shape(Shape::Disc { radius: 0.05 });
        assert!(ObjectOutline::rounded(disc, 0.01).is_err());
        assert!(ObjectOutline::rounded(OutlineBase::Polygon(square(0.1)), 0.06).is_err());
        assert!(ObjectOutline::rounded(OutlineBase::Polygon(square(0.1)), f64::NAN).is_err());
    }
}
