//! The DIGIT-like tactile sensor: gel geometry and image rendering (docs/design.md §3).
//!
//! Image axes: columns run along the gel's width (the sensor's y axis, `u`), rows along its
//! vertical extent (`v`, out of the pushing plane). The object is a prism, so the surface seen
//! by the gel depends on `u` only; the gel dome curves in both.

use crate::mechanics::ContactQuery;
use image::RgbImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use touchtrack_geometry::{Pose2, Vector2};

/// Geometry of the gel in the sensor frame (+x outward along the sensor normal, +y left).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GelGeometry {
    /// Radius of the gel arc in the pushing plane (m).
    pub radius: f64,
    /// Width of the gel across the image's horizontal axis (m).
    pub width: f64,
    /// Vertical extent across the image's vertical axis (m).
    pub height: f64,
    /// Radius of the dome's curvature along the vertical axis (m).
    pub vertical_radius: f64,
}

impl Default for GelGeometry {
    fn default() -> Self {
        Self {
            radius: 0.025,
            width: 0.02,
            height: 0.03,
            vertical_radius: 0.1,
        }
    }
}

impl GelGeometry {
    /// The gel surface point at gel coordinate `u` (sensor frame); the apex is the origin.
    pub fn point(&self, u: f64) -> Vector2 {
        let u = u.clamp(-0.5 * self.width, 0.5 * self.width);
        Vector2::new(
            -(self.radius - (self.radius * self.radius - u * u).sqrt()),
            u,
        )
    }

    /// Largest sensor yaw relative to a flat surface that keeps the contact on the gel (rad).
    pub fn usable_yaw(&self) -> f64 {
        (0.5 * self.width / self.radius).asin()
    }
}

/// Rendering parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RenderParams {
    /// Stored image width (pixels).
    pub width: u32,
    /// Stored image height (pixels).
    pub height: u32,
    /// Std of the Gaussian pixel noise (0–255 scale).
    pub noise_sigma: f64,
    /// Std of the elastic blur (m).
    pub blur_sigma: f64,
    /// Shading gain.
    pub light_gain: f64,
}

impl Default for RenderParams {
    fn default() -> Self {
        Self {
            width: 64,
            height: 64,
            noise_sigma: 7.0,
            blur_sigma: 5e-4,
            light_gain: 500.0,
        }
    }
}

/// Renders tactile images for one sensor: the background is made once (seeded) and shared by
/// all frames, as a real sensor's is.
#[derive(Clone, Debug)]
pub struct TactileRenderer {
    /// Gel geometry.
    pub gel: GelGeometry,
    /// Rendering parameters.
    pub params: RenderParams,
    background: Vec<[f64; 3]>,
}

/// Azimuths of the R, G, B lights (deg) and their elevation.
const LIGHT_AZIMUTH_DEG: [f64; 3] = [30.0, 150.0, 270.0];
const LIGHT_ELEVATION_DEG: f64 = 40.0;

impl TactileRenderer {
    /// A renderer with a procedural background made from `sensor_seed`.
    pub fn new(gel: GelGeometry, params: RenderParams, sensor_seed: u64) -> Self {
        let (w, h) = (params.width.max(1) as usize, params.height.max(1) as usize);
        let mut rng = ChaCha8Rng::seed_from_u64(sensor_seed ^ 0xD1617);
        let texture = Normal::new(0.0, 3.0).expect("valid");
        let tint = [
            rng.random_range(-8.0..8.0),
            rng.random_range(-8.0..8.0),
            rng.random_range(-8.0..8.0),
        ];
        let mut background = Vec::with_capacity(w * h);
        for r in 0..h {
            for c in 0..w {
                let x = (c as f64 + 0.5) / w as f64 * 2.0 - 1.0;
                let y = (r as f64 + 0.5) / h as f64 * 2.0 - 1.0;
                let vignette = 1.0 - 0.35 * (x * x + y * y);
                // LED colour gradient: each LED brightens its side of the gel.
                let led = [0.5 + 0.25 * x, 0.5 - 0.2 * x + 0.1 * y, 0.5 - 0.25 * y];
                let base = [150.0, 140.0, 150.0];
                let mut px = [0.0; 3];
                for ch in 0..3 {
                    px[ch] = (base[ch] * vignette * (0.7 + 0.6 * led[ch])
                        + tint[ch]
                        + texture.sample(&mut rng))
                    .clamp(0.0, 255.0);
                }
                background.push(px);
            }
        }
        Self {
            gel,
            params,
            background,
        }
    }

    /// The noiseless background.
    pub fn background(&self) -> &[[f64; 3]] {
        &self.background
    }

    /// Penetration depth map (m), row-major `height × width`, for indentation `delta` at the
    /// current poses; all zeros without contact.
    pub fn penetration_map(
        &self,
        shape: &impl crate::mechanics::Outline,
        object: &Pose2,
        sensor: &Pose2,
        contact: &ContactQuery,
        delta: f64,
    ) -> Vec<f64> {
        let (w, h) = (self.params.width as usize, self.params.height as usize);
        let mut map = vec![0.0; w * h];
        if contact.distance > crate::mechanics::CONTACT_TOLERANCE || delta <= 0.0 {
            return map;
        }
        let gel = &self.gel;
        // Distance along the sensor normal from the gel surface to the object, per column.
        let axis = sensor.rotation() * Vector2::new(1.0, 0.0);
        let mut gap = vec![f64::INFINITY; w];
        for (c, g) in gap.iter_mut().enumerate() {
            let u = -0.5 * gel.width + (c as f64 + 0.5) / w as f64 * gel.width;
            let p0 = sensor.transform_from(&gel.point(u));
            // Newton on t ↦ sdf(p0 + t·axis) from t = 0.
            let mut t = 0.0;
            let mut ok = false;
            for _ in 0..8 {
                let local = object.transform_to(&(p0 + axis * t));
                let (d, grad) = shape.sdf_with_gradient(&local);
                let slope = (object.rotation() * grad).dot(&axis);
                if d.abs() < 1e-7 {
                    ok = true;
                    break;
                }
                if slope > -0.05 {
                    break; // the surface turns away from the ray (past a corner)
                }
                t -= d / slope;
                ok = true;
            }
            if ok && t.is_finite() {
                *g = t;
            }
        }
        let t_min = gap.iter().cloned().fold(f64::INFINITY, f64::min);
        if !t_min.is_finite() {
            return map;
        }
        for r in 0..h {
            let v = -0.5 * gel.height + (r as f64 + 0.5) / h as f64 * gel.height;
            let rv = gel.vertical_radius;
            let sag = rv - (rv * rv - v * v).max(0.0).sqrt();
            for c in 0..w {
                let d = delta - (gap[c] - t_min) - sag;
                if d > 0.0 {
                    map[r * w + c] = d;
                }
            }
        }
        map
    }

    /// Renders an RGB image from a penetration map (see [`TactileRenderer::penetration_map`]);
    /// `noise_seed` makes the per-frame pixel noise.
    pub fn render(&self, penetration: &[f64], noise_seed: u64) -> RgbImage {
        let (w, h) = (self.params.width as usize, self.params.height as usize);
        let px_m = self.gel.width / w as f64; // metres per pixel, horizontally
        let py_m = self.gel.height / h as f64;
        let height = blur(
            penetration,
            w,
            h,
            self.params.blur_sigma / px_m,
            self.params.blur_sigma / py_m,
        );
        let lights: Vec<[f64; 3]> = LIGHT_AZIMUTH_DEG
            .iter()
            .map(|az| {
                let (a, e) = (az.to_radians(), LIGHT_ELEVATION_DEG.to_radians());
                [e.cos() * a.cos(), e.cos() * a.sin(), e.sin()]
            })
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(noise_seed);
        let noise = Normal::new(0.0, self.params.noise_sigma.max(1e-12)).expect("valid");
        let mut img = RgbImage::new(w as u32, h as u32);
        for r in 0..h {
            for c in 0..w {
                let at = |rr: usize, cc: usize| height[rr * w + cc];
                let (cl, cr) = (c.saturating_sub(1), (c + 1).min(w - 1));
                let (ru, rd) = (r.saturating_sub(1), (r + 1).min(h - 1));
                let dx = (at(r, cr) - at(r, cl)) / (((cr - cl).max(1)) as f64 * px_m);
                let dy = (at(rd, c) - at(ru, c)) / (((rd - ru).max(1)) as f64 * py_m);
                // Surface normal of the pressed gel (height into the sensor).
                let nz = 1.0 / (1.0 + dx * dx + dy * dy).sqrt();
                let n = [-dx * nz, -dy * nz, nz];
                let bg = self.background[r * w + c];
                let pixel = image::Rgb(std::array::from_fn(|ch| {
                    let l = lights[ch];
                    let shade = n[0] * l[0] + n[1] * l[1] + n[2] * l[2] - l[2];
                    let value = bg[ch] + self.params.light_gain * shade + noise.sample(&mut rng);
                    value.round().clamp(0.0, 255.0) as u8
                }));
                img.put_pixel(c as u32, r as u32, pixel);
            }
        }
        img
    }
}

/// Separable Gaussian blur with standard deviations in pixels (clamped borders).
fn blur(src: &[f64], w: usize, h: usize, sx: f64, sy: f64) -> Vec<f64> {
    let kernel = |s: f64| -> Vec<f64> {
        if s < 0.3 {
            return vec![1.0];
        }
        let r = (3.0 * s).ceil() as i64;
        let k: Vec<f64> = (-r..=r)
            .map(|i| (-(i * i) as f64 / (2.0 * s * s)).exp())
            .collect();
        let sum: f64 = k.iter().sum();
        k.into_iter().map(|v| v / sum).collect()
    };
    let (kx, ky) = (kernel(sx), kernel(sy));
    let (rx, ry) = ((kx.len() / 2) as i64, (ky.len() / 2) as i64);
    let mut tmp = vec![0.0; w * h];
    for r in 0..h {
        for c in 0..w {
            let mut s = 0.0;
            for (i, kv) in kx.iter().enumerate() {
                let cc = (c as i64 + i as i64 - rx).clamp(0, w as i64 - 1) as usize;
                s += kv * src[r * w + cc];
            }
            tmp[r * w + c] = s;
        }
    }
    let mut out = vec![0.0; w * h];
    for r in 0..h {
        for c in 0..w {
            let mut s = 0.0;
            for (i, kv) in ky.iter().enumerate() {
                let rr = (r as i64 + i as i64 - ry).clamp(0, h as i64 - 1) as usize;
                s += kv * tmp[rr * w + c];
            }
            out[r * w + c] = s;
        }
    }
    out
}
