//! Engineered features (docs/design.md §5): background subtraction, Otsu threshold, largest connected
//! region, its contour, and a direct least-squares ellipse fit (Halir & Flusser's numerically
//! stable form of Fitzgibbon's method) → `[cx/W, cy/H, sx/W, sy/H, cos α, sin α]` with `sx ≥ sy`
//! the full axis lengths and `α ∈ [0, π)` the major axis' angle from the image x axis.

use image::RgbImage;
use nalgebra::{Matrix3, Vector3};

/// Dimension of the engineered feature.
pub const ELLIPSE_FEATURE_DIM: usize = 6;

/// Otsu's threshold of non-negative values (256 bins over `[0, max]`).
pub fn otsu_threshold(values: &[f64]) -> f64 {
    let max = values.iter().cloned().fold(0.0, f64::max);
    if max <= 0.0 {
        return 0.0;
    }
    let bins = 256;
    let mut hist = vec![0f64; bins];
    for v in values {
        hist[((v / max) * (bins - 1) as f64).round() as usize] += 1.0;
    }
    let total: f64 = hist.iter().sum();
    let sum_all: f64 = hist.iter().enumerate().map(|(i, h)| i as f64 * h).sum();
    let (mut w0, mut sum0, mut best, mut best_t) = (0.0, 0.0, -1.0, 0usize);
    for (t, h) in hist.iter().enumerate() {
        w0 += h;
        sum0 += t as f64 * h;
        let w1 = total - w0;
        if w0 == 0.0 || w1 == 0.0 {
            continue;
        }
        let (m0, m1) = (sum0 / w0, (sum_all - sum0) / w1);
        let between = w0 * w1 * (m0 - m1).powi(2);
        if between > best {
            best = between;
            best_t = t;
        }
    }
    (best_t as f64 + 0.5) / (bins - 1) as f64 * max
}

/// The largest 4-connected region of `mask` (row-major `w × h`), as pixel indices.
pub fn largest_region(mask: &[bool], w: usize, h: usize) -> Vec<usize> {
    let mut label = vec![usize::MAX; mask.len()];
    let mut best: Vec<usize> = Vec::new();
    for start in 0..mask.len() {
        if !mask[start] || label[start] != usize::MAX {
            continue;
        }
        let mut region = vec![start];
        label[start] = start;
        let mut i = 0;
        while i < region.len() {
            let p = region[i];
            i += 1;
            let (x, y) = (p % w, p / w);
            let mut visit = |q: usize| {
                if mask[q] && label[q] == usize::MAX {
                    label[q] = start;
                    region.push(q);
                }
            };
            if x > 0 {
                visit(p - 1);
            }
            if x + 1 < w {
                visit(p + 1);
            }
            if y > 0 {
                visit(p - w);
            }
            if y + 1 < h {
                visit(p + w);
            }
        }
        if region.len() > best.len() {
            best = region;
        }
    }
    best
}

/// A fitted ellipse in pixel coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ellipse {
    /// Centre x (pixels).
    pub cx: f64,
    /// Centre y (pixels).
    pub cy: f64,
    /// Full major axis (pixels).
    pub major: f64,
    /// Full minor axis (pixels).
    pub minor: f64,
    /// Major axis angle in `[0, π)`.
    pub angle: f64,
}

/// Direct least-squares ellipse fit of points; `None` if they do not determine an ellipse.
pub fn fit_ellipse(points: &[(f64, f64)]) -> Option<Ellipse> {
    if points.len() < 6 {
        return None;
    }
    // Normalise for conditioning.
    let n = points.len() as f64;
    let (mx, my) = (
        points.iter().map(|p| p.0).sum::<f64>() / n,
        points.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let s = (points
        .iter()
        .map(|p| (p.0 - mx).powi(2) + (p.1 - my).powi(2))
        .sum::<f64>()
        / n)
        .sqrt()
        .max(1e-9);
    let mut s1 = Matrix3::zeros();
    let mut s2 = Matrix3::zeros();
    let mut s3 = Matrix3::zeros();
    for p in points {
        let (x, y) = ((p.0 - mx) / s, (p.1 - my) / s);
        let d1 = Vector3::new(x * x, x * y, y * y);
        let d2 = Vector3::new(x, y, 1.0);
        s1 += d1 * d1.transpose();
        s2 += d1 * d2.transpose();
        s3 += d2 * d2.transpose();
    }
    let t = -(s3.try_inverse()? * s2.transpose());
    let m = s1 + s2 * t;
    // C₁⁻¹·M with C₁ = [[0,0,2],[0,−1,0],[2,0,0]].
    let m = Matrix3::from_rows(&[m.row(2) / 2.0, -m.row(1), m.row(0) / 2.0]);
    let a1 = constrained_eigenvector(&m)?;
    let a2 = t * a1;
    conic_to_ellipse([a1[0], a1[1], a1[2], a2[0], a2[1], a2[2]], s, (mx, my))
}

/// The eigenvector of `m` (C₁⁻¹·M) that satisfies the ellipse constraint 4ac − b² > 0.
fn constrained_eigenvector(m: &Matrix3<f64>) -> Option<Vector3<f64>> {
    let eig = m.complex_eigenvalues();
    let mut best: Option<Vector3<f64>> = None;
    for l in eig.iter() {
        if l.im.abs() > 1e-9 * (1.0 + l.re.abs()) {
            continue;
        }
        let a = m - Matrix3::identity() * l.re;
        let svd = a.svd(false, true);
        let vt = svd.v_t?;
        let (idx, _) =
            svd.singular_values
                .iter()
                .enumerate()
                .fold(
                    (0, f64::INFINITY),
                    |acc, (i, v)| if *v < acc.1 { (i, *v) } else { acc },
                );
        let v: Vector3<f64> = vt.row(idx).transpose();
        if 4.0 * v[0] * v[2] - v[1] * v[1] > 0.0 {
            best = Some(v);
        }
    }
    best
}

/// The ellipse of the conic `a x² + b xy + c y² + d x + e y + f = 0` in coordinates scaled by
/// `s` about `(mx, my)`: centre, axes, angle; `None` when it is no real ellipse.
fn conic_to_ellipse([a, b, c, d, e, f]: [f64; 6], s: f64, (mx, my): (f64, f64)) -> Option<Ellipse> {
    // Centre, then axes from the quadratic form.
    let det = 4.0 * a * c - b * b;
    if det.abs() < 1e-15 {
        return None;
    }
    let x0 = (b * e - 2.0 * c * d) / det;
    let y0 = (b * d - 2.0 * a * e) / det;
    let f0 = a * x0 * x0 + b * x0 * y0 + c * y0 * y0 + d * x0 + e * y0 + f;
    let q = nalgebra::Matrix2::new(a, b / 2.0, b / 2.0, c);
    let se = nalgebra::SymmetricEigen::new(q);
    let (l0, l1) = (se.eigenvalues[0], se.eigenvalues[1]);
    let (r0, r1) = (-f0 / l0, -f0 / l1);
    if !(r0 > 0.0 && r1 > 0.0) {
        return None;
    }
    let (ax0, ax1) = (2.0 * r0.sqrt() * s, 2.0 * r1.sqrt() * s);
    let (major, minor, v) = if ax0 >= ax1 {
        (ax0, ax1, se.eigenvectors.column(0))
    } else {
        (ax1, ax0, se.eigenvectors.column(1))
    };
    let angle = v[1].atan2(v[0]).rem_euclid(std::f64::consts::PI);
    let out = Ellipse {
        cx: x0 * s + mx,
        cy: y0 * s + my,
        major,
        minor,
        angle,
    };
    [out.cx, out.cy, out.major, out.minor]
        .iter()
        .all(|v| v.is_finite())
        .then_some(out)
}

/// Moments of a pixel region as an ellipse (the fallback when the contour fit fails).
fn moment_ellipse(region: &[usize], w: usize) -> Option<Ellipse> {
    if region.is_empty() {
        return None;
    }
    let n = region.len() as f64;
    let pts: Vec<(f64, f64)> = region
        .iter()
        .map(|p| ((p % w) as f64 + 0.5, (p / w) as f64 + 0.5))
        .collect();
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in &pts {
        sxx += (p.0 - mx).powi(2) / n;
        sxy += (p.0 - mx) * (p.1 - my) / n;
        syy += (p.1 - my).powi(2) / n;
    }
    let se = nalgebra::SymmetricEigen::new(nalgebra::Matrix2::new(
        sxx + 1.0 / 12.0,
        sxy,
        sxy,
        syy + 1.0 / 12.0,
    ));
    let (i, j) = if se.eigenvalues[0] >= se.eigenvalues[1] {
        (0, 1)
    } else {
        (1, 0)
    };
    let v = se.eigenvectors.column(i);
    Some(Ellipse {
        cx: mx,
        cy: my,
        major: 4.0 * se.eigenvalues[i].max(0.0).sqrt(),
        minor: 4.0 * se.eigenvalues[j].max(0.0).sqrt(),
        angle: v[1].atan2(v[0]).rem_euclid(std::f64::consts::PI),
    })
}

/// The ellipse of the contact patch of `img` against the contact-free `background`
/// (row-major RGB, same size); `None` when there is no patch.
pub fn patch_ellipse(img: &RgbImage, background: &[f32]) -> Option<Ellipse> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let raw = img.as_raw();
    if background.len() != raw.len() {
        return None;
    }
    let diff: Vec<f64> = (0..w * h)
        .map(|p| {
            (0..3)
                .map(|c| (raw[3 * p + c] as f64 - background[3 * p + c] as f64).abs())
                .sum()
        })
        .collect();
    let t = otsu_threshold(&diff);
    let mask: Vec<bool> = diff.iter().map(|v| *v > t).collect();
    let region = largest_region(&mask, w, h);
    if region.len() < 4 {
        return None;
    }
    let mut inside = vec![false; w * h];
    region.iter().for_each(|&p| inside[p] = true);
    let contour: Vec<(f64, f64)> = region
        .iter()
        .filter(|&&p| {
            let (x, y) = (p % w, p / w);
            x == 0
                || y == 0
                || x + 1 == w
                || y + 1 == h
                || !inside[p - 1]
                || !inside[p + 1]
                || !inside[p - w]
                || !inside[p + w]
        })
        .map(|&p| ((p % w) as f64 + 0.5, (p / w) as f64 + 0.5))
        .collect();
    fit_ellipse(&contour)
        .filter(|e| e.major < 4.0 * (w.max(h) as f64))
        .or_else(|| moment_ellipse(&region, w))
}

/// The 6-D engineered feature of an image (zeros when there is no patch).
pub fn ellipse_features(img: &RgbImage, background: &[f32]) -> [f64; ELLIPSE_FEATURE_DIM] {
    let (w, h) = (img.width() as f64, img.height() as f64);
    match patch_ellipse(img, background) {
        Some(e) => [
            e.cx / w,
            e.cy / h,
            e.major / w,
            e.minor / h,
            e.angle.cos(),
            e.angle.sin(),
        ],
        None => [0.5, 0.5, 0.0, 0.0, 1.0, 0.0],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fits_a_known_ellipse() {
        let (cx, cy, a, b, t): (f64, f64, f64, f64, f64) = (30.0, 20.0, 12.0, 5.0, 0.6);
        let pts: Vec<(f64, f64)> = (0..60)
            .map(|i| {
                let s = i as f64 / 60.0 * std::f64::consts::TAU;
                let (x, y) = (a * s.cos(), b * s.sin());
                (
                    cx + x * t.cos() - y * t.sin(),
                    cy + x * t.sin() + y * t.cos(),
                )
            })
            .collect();
        let e = fit_ellipse(&pts).unwrap();
        assert!((e.cx - cx).abs() < 1e-6 && (e.cy - cy).abs() < 1e-6);
        assert!((e.major - 2.0 * a).abs() < 1e-6 && (e.minor - 2.0 * b).abs() < 1e-6);
        assert!((e.angle - t).abs() < 1e-6, "{}", e.angle);
    }

    #[test]
    fn otsu_separates_two_modes() {
        let mut v = vec![1.0; 100];
        v.extend(vec![10.0; 50]);
        let t = otsu_threshold(&v);
        assert!(t > 1.0 && t < 10.0, "{t}");
    }
}
