//! Convex polygons given by their vertices (object frame): exact signed distance and gradient,
//! area, centroid, and the uniform-pressure limit-surface ratio `c = τ_max / f_max` by exact
//! integration — the outline of real pushing objects (MIT Push's blocks and triangles).

use crate::Vector2;

/// A convex polygon, vertices counter-clockwise (object frame, metres).
#[derive(Clone, Debug, PartialEq)]
pub struct Polygon {
    vertices: Vec<Vector2>,
}

fn cross(a: &Vector2, b: &Vector2) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

/// Most vertices a [`Polygon`] may have.
pub const MAX_POLYGON_VERTICES: usize = 1024;

impl Polygon {
    /// A convex polygon from at least 3 finite vertices in either order; refuses repeated,
    /// collinear-only or non-convex vertex lists with the reason.
    pub fn new(vertices: &[Vector2]) -> Result<Polygon, String> {
        if vertices.len() < 3 {
            return Err(format!(
                "a polygon needs at least 3 vertices, got {}",
                vertices.len()
            ));
        }
        if vertices.len() > MAX_POLYGON_VERTICES {
            return Err(format!(
                "{} vertices is more than the {MAX_POLYGON_VERTICES} a polygon may have \
                 (every SDF query visits each edge)",
                vertices.len()
            ));
        }
        if let Some(i) = vertices
            .iter()
            .position(|v| !(v[0].is_finite() && v[1].is_finite()))
        {
            return Err(format!("vertex {i} is not finite"));
        }
        let n = vertices.len();
        let mut v = vertices.to_vec();
        let area2: f64 = (0..n).map(|i| cross(&v[i], &v[(i + 1) % n])).sum();
        if area2.abs() < 1e-12 {
            return Err("the vertices enclose no area".into());
        }
        if area2 < 0.0 {
            v.reverse();
        }
        for i in 0..n {
            let (a, b, c) = (v[i], v[(i + 1) % n], v[(i + 2) % n]);
            if (b - a).norm() < 1e-9 {
                return Err(format!("vertices {i} and {} coincide", (i + 1) % n));
            }
            if cross(&(b - a), &(c - b)) < -1e-12 {
                return Err(format!("not convex at vertex {}", (i + 1) % n));
            }
        }
        // Left turns everywhere still allow a star (a pentagram turns twice round): a convex
        // outline turns once.
        let turning: f64 = (0..n)
            .map(|i| {
                let (a, b, c) = (v[i], v[(i + 1) % n], v[(i + 2) % n]);
                let (e, f) = (b - a, c - b);
                cross(&e, &f).atan2(e.dot(&f))
            })
            .sum();
        let turns = turning / std::f64::consts::TAU;
        if turns > 1.0 + 1e-6 {
            return Err(format!(
                "the outline crosses itself (it winds {turns:.0} times round): not a convex polygon"
            ));
        }
        Ok(Polygon { vertices: v })
    }

    /// The vertices, counter-clockwise.
    pub fn vertices(&self) -> &[Vector2] {
        &self.vertices
    }

    fn edges(&self) -> impl Iterator<Item = (Vector2, Vector2)> + '_ {
        let n = self.vertices.len();
        (0..n).map(move |i| (self.vertices[i], self.vertices[(i + 1) % n]))
    }

    /// Area (m²).
    pub fn area(&self) -> f64 {
        0.5 * self.edges().map(|(a, b)| cross(&a, &b)).sum::<f64>()
    }

    /// Centroid (object frame).
    pub fn centroid(&self) -> Vector2 {
        let s = self.edges().fold(Vector2::zeros(), |acc, (a, b)| {
            acc + (a + b) * cross(&a, &b)
        });
        s / (6.0 * self.area())
    }

    /// Exact signed distance (m, positive outside) and its gradient (the outward direction
    /// from the nearest boundary point; at a point on the boundary, the edge normal).
    pub fn sdf_with_gradient(&self, p: &Vector2) -> (f64, Vector2) {
        let mut best = f64::INFINITY;
        let mut closest = Vector2::zeros();
        let mut normal = Vector2::zeros();
        let mut inside = true;
        for (a, b) in self.edges() {
            let e = b - a;
            let t = ((p - a).dot(&e) / e.norm_squared()).clamp(0.0, 1.0);
            let q = a + e * t;
            let d = (p - q).norm();
            if d < best {
                best = d;
                closest = q;
                normal = Vector2::new(e[1], -e[0]).normalize();
            }
            if cross(&e, &(p - a)) < 0.0 {
                inside = false;
            }
        }
        let away = p - closest;
        if best <= 1e-15 {
            // On the boundary: the edge's outward normal, from either side.
            return (0.0, normal);
        }
        let dir = away / best;
        if inside {
            (-best, -dir)
        } else {
            (best, dir)
        }
    }

    /// Exact signed distance (m, positive outside).
    pub fn sdf(&self, p: &Vector2) -> f64 {
        self.sdf_with_gradient(p).0
    }

    /// Mean distance from the frame origin over the area, `(1/A) ∫ |r| dA`: the limit-surface
    /// ratio `c = τ_max / f_max` of a uniform pressure distribution turning about the origin.
    /// Exact: the polygon is a signed fan of triangles (origin, a, b), each integrated in polar
    /// coordinates, `∫ ρ(θ)³/3 dθ` with `ρ = d / cos(θ − φ)` along the edge's line.
    pub fn limit_surface_ratio(&self) -> f64 {
        // ∫ sec³ t dt = ½ (sec t tan t + ln |sec t + tan t|).
        let sec3 = |t: f64| {
            let (s, c) = (1.0 / t.cos(), t.tan());
            0.5 * (s * c + (s + c).abs().ln())
        };
        let mut total = 0.0;
        for (a, b) in self.edges() {
            let e = b - a;
            // Foot of the perpendicular from the origin to the edge's line.
            let n = Vector2::new(e[1], -e[0]).normalize();
            let d = a.dot(&n);
            if d.abs() < 1e-15 {
                continue; // the triangle (origin, a, b) is flat
            }
            // Angles from the foot's direction lie in (−π/2, π/2); their order encodes the
            // triangle's orientation, so edges seen from outside subtract.
            let foot = n * d;
            let phi = foot[1].atan2(foot[0]);
            let angle = |v: &Vector2| crate::wrap_angle(v[1].atan2(v[0]) - phi);
            let (ta, tb) = (angle(&a), angle(&b));
            total += d.abs().powi(3) / 3.0 * (sec3(tb) - sec3(ta));
        }
        total / self.area()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Shape;

    fn rect(w: f64, h: f64) -> Polygon {
        let (a, b) = (0.5 * w, 0.5 * h);
        Polygon::new(&[
            Vector2::new(-a, -b),
            Vector2::new(a, -b),
            Vector2::new(a, b),
            Vector2::new(-a, b),
        ])
        .unwrap()
    }

    #[test]
    fn a_star_and_a_huge_vertex_list_are_refused() {
        // A pentagram: vertices of a regular pentagon visited two apart, all left turns.
        let star: Vec<Vector2> = (0..5)
            .map(|k| {
                let a = std::f64::consts::TAU * (2 * k) as f64 / 5.0;
                Vector2::new(0.05 * a.cos(), 0.05 * a.sin())
            })
            .collect();
        let e = Polygon::new(&star).unwrap_err();
        assert!(e.contains("crosses itself"), "{e}");
        let pentagon: Vec<Vector2> = (0..5)
            .map(|k| {
                let a = std::f64::consts::TAU * k as f64 / 5.0;
                Vector2::new(0.05 * a.cos(), 0.05 * a.sin())
            })
            .collect();
        Polygon::new(&pentagon).unwrap();
        let many: Vec<Vector2> = (0..MAX_POLYGON_VERTICES + 1)
            .map(|k| {
                let a = std::f64::consts::TAU * k as f64 / (MAX_POLYGON_VERTICES + 1) as f64;
                Vector2::new(a.cos(), a.sin())
            })
            .collect();
        assert!(Polygon::new(&many).unwrap_err().contains("more than"));
    }

    #[test]
    fn a_square_is_the_rect() {
        let p = rect(0.099, 0.099);
        let r = Shape::Rect {
            width: 0.099,
            height: 0.099,
        };
        assert!((p.limit_surface_ratio() - r.limit_surface_ratio()).abs() < 1e-12);
        let q = rect(0.2363, 0.1579);
        assert!((q.limit_surface_ratio() - Shape::PAPER_RECT.limit_surface_ratio()).abs() < 1e-12);
        for (x, y) in [
            (0.001, 0.0),
            (0.03, -0.01),
            (0.2, 0.3),
            (-0.06, 0.049),
            (0.05, 0.0495),
        ] {
            let pt = Vector2::new(x, y);
            let (d, g) = p.sdf_with_gradient(&pt);
            let (dr, gr) = r.sdf_with_gradient(&pt);
            assert!((d - dr).abs() < 1e-12, "{pt:?}: {d} vs {dr}");
            assert!((g - gr).norm() < 1e-9, "{pt:?}: {g:?} vs {gr:?}");
        }
    }

    #[test]
    fn golden_values_of_a_triangle() {
        // Right triangle (0,0), (3,0), (0,4): area 6, centroid (1, 4/3).
        let t = Polygon::new(&[
            Vector2::new(0.0, 0.0),
            Vector2::new(0.0, 4.0),
            Vector2::new(3.0, 0.0),
        ])
        .unwrap();
        assert!((t.area() - 6.0).abs() < 1e-12);
        assert!((t.centroid() - Vector2::new(1.0, 4.0 / 3.0)).norm() < 1e-12);
        assert!((t.sdf(&Vector2::new(-1.0, 2.0)) - 1.0).abs() < 1e-12);
        assert!((t.sdf(&Vector2::new(1.0, 1.0)) + 1.0).abs() < 1e-12);
        assert!((t.sdf(&Vector2::new(3.0, 4.0)) - 2.4).abs() < 1e-12);
        // The mean distance from the origin (a vertex), against a fine midpoint rule.
        let c = t.limit_surface_ratio();
        let q = mean_distance_by_quadrature(&t, (0.0, 0.0));
        assert!((c - q).abs() < 2e-3, "{c} vs {q}");
        // The origin outside the polygon: the far edges subtract.
        let shifted = Polygon::new(&[
            Vector2::new(1.0, 1.0),
            Vector2::new(4.0, 1.0),
            Vector2::new(1.0, 5.0),
        ])
        .unwrap();
        let c = shifted.limit_surface_ratio();
        let q = mean_distance_by_quadrature(&shifted, (1.0, 1.0));
        assert!((c - q).abs() < 2e-3, "{c} vs {q}");
    }

    /// `(1/A) ∫ |r| dA` of a right triangle with legs 3 (x) and 4 (y), right angle at `(x0, y0)`, by a
    /// 2000 × 2000 midpoint rule; grid points on the hypotenuse count half.
    fn mean_distance_by_quadrature(t: &Polygon, (x0, y0): (f64, f64)) -> f64 {
        let k = 2000;
        let mut sum = 0.0;
        for i in 0..k {
            for j in 0..k {
                let p = Vector2::new(
                    x0 + 3.0 * (i as f64 + 0.5) / k as f64,
                    y0 + 4.0 * (j as f64 + 0.5) / k as f64,
                );
                let d = t.sdf(&p);
                let inside = if d < 0.0 {
                    1.0
                } else if d == 0.0 {
                    0.5
                } else {
                    0.0
                };
                sum += inside * p.norm() * (3.0 / k as f64) * (4.0 / k as f64);
            }
        }
        sum / 6.0
    }

    #[test]
    fn gradient_matches_central_differences() {
        let p = Polygon::new(&[
            Vector2::new(0.05, 0.0),
            Vector2::new(0.0, 0.06),
            Vector2::new(-0.05, 0.02),
            Vector2::new(-0.03, -0.05),
            Vector2::new(0.04, -0.04),
        ])
        .unwrap();
        let h = 1e-7;
        for i in 0..200 {
            let a = i as f64 * 0.731;
            let r = 0.01 + 0.0005 * i as f64;
            let x = Vector2::new(r * a.cos(), r * a.sin());
            let (_, g) = p.sdf_with_gradient(&x);
            let num = Vector2::new(
                (p.sdf(&(x + Vector2::new(h, 0.0))) - p.sdf(&(x - Vector2::new(h, 0.0))))
                    / (2.0 * h),
                (p.sdf(&(x + Vector2::new(0.0, h))) - p.sdf(&(x - Vector2::new(0.0, h))))
                    / (2.0 * h),
            );
            // Away from the medial axis and corners the SDF is smooth.
            if (num.norm() - 1.0).abs() < 1e-4 {
                assert!((g - num).norm() < 1e-5, "{x:?}: {g:?} vs {num:?}");
            }
        }
    }

    #[test]
    fn bad_vertex_lists_are_refused() {
        let v = |x: f64, y: f64| Vector2::new(x, y);
        assert!(Polygon::new(&[v(0.0, 0.0), v(1.0, 0.0)]).is_err());
        assert!(Polygon::new(&[v(0.0, 0.0), v(1.0, 0.0), v(2.0, 0.0)]).is_err());
        assert!(
            Polygon::new(&[v(0.0, 0.0), v(2.0, 0.0), v(1.0, 0.3), v(1.0, 2.0)])
                .unwrap_err()
                .contains("convex")
        );
        assert!(Polygon::new(&[v(0.0, 0.0), v(f64::NAN, 0.0), v(1.0, 1.0)]).is_err());
        // Clockwise input is accepted and reordered.
        let cw = Polygon::new(&[v(0.0, 0.0), v(0.0, 1.0), v(1.0, 0.0)]).unwrap();
        assert!(cw.area() > 0.0);
    }
}
