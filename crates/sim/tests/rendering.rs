//! Rendering: the tactile signal the estimator relies on.

use touchtrack_geometry::{Pose2, Shape, Vector2};
use touchtrack_sim::mechanics::query_contact;
use touchtrack_sim::{GelGeometry, RenderParams, TactileRenderer};

fn renderer(noise: f64) -> TactileRenderer {
    TactileRenderer::new(
        GelGeometry::default(),
        RenderParams {
            width: 64,
            height: 64,
            noise_sigma: noise,
            ..RenderParams::default()
        },
        3,
    )
}

/// Places the sensor against `shape` at the surface point in direction `normal` (object frame),
/// yawed by `phi` from facing the surface, just touching.
fn touching_sensor(shape: &Shape, point: Vector2, normal: Vector2, phi: f64) -> Pose2 {
    let gel = GelGeometry::default();
    let yaw = (-normal[1]).atan2(-normal[0]) + phi;
    let mut s = Pose2::new(
        point[0] + normal[0] * 0.01,
        point[1] + normal[1] * 0.01,
        yaw,
    );
    for _ in 0..20 {
        let q = query_contact(shape, &Pose2::identity(), &s, &gel);
        s = Pose2::new(
            s.x - normal[0] * q.distance,
            s.y - normal[1] * q.distance,
            s.theta,
        );
    }
    s
}

/// Columns of the penetration map that are pressed, and their centroid.
fn patch(shape: &Shape, sensor: &Pose2) -> (usize, f64, Vec<f64>) {
    let r = renderer(0.0);
    let q = query_contact(shape, &Pose2::identity(), sensor, &r.gel);
    let map = r.penetration_map(shape, &Pose2::identity(), sensor, &q, 6e-4);
    let w = 64;
    let cols: Vec<f64> = (0..w)
        .map(|c| (0..64).map(|row| map[row * w + c]).sum())
        .collect();
    let total: f64 = cols.iter().sum();
    let centroid = cols
        .iter()
        .enumerate()
        .map(|(c, v)| c as f64 * v)
        .sum::<f64>()
        / total;
    (cols.iter().filter(|v| **v > 0.0).count(), centroid, map)
}

#[test]
fn patch_centroid_moves_monotonically_with_relative_rotation() {
    let shape = Shape::PAPER_RECT;
    let a = 0.5 * 0.2363;
    let usable = GelGeometry::default().usable_yaw() * 0.9;
    let centroids: Vec<f64> = (0..=12)
        .map(|i| {
            let phi = -usable + 2.0 * usable * i as f64 / 12.0;
            patch(
                &shape,
                &touching_sensor(&shape, Vector2::new(a, 0.0), Vector2::new(1.0, 0.0), phi),
            )
            .1
        })
        .collect();
    assert_monotonic(&centroids, 0.5);
    // The same from rendered images (difference to the background, no noise).
    let r = renderer(0.0);
    let bg: Vec<f64> = r
        .background()
        .iter()
        .map(|p| p.iter().sum::<f64>())
        .collect();
    let mut image_centroids = Vec::new();
    for phi in [-0.2, -0.1, 0.0, 0.1, 0.2] {
        let s = touching_sensor(&shape, Vector2::new(a, 0.0), Vector2::new(1.0, 0.0), phi);
        let q = query_contact(&shape, &Pose2::identity(), &s, &r.gel);
        let img = r.render(
            &r.penetration_map(&shape, &Pose2::identity(), &s, &q, 6e-4),
            1,
        );
        let (mut sw, mut sc) = (0.0, 0.0);
        for (x, y, p) in img.enumerate_pixels() {
            let d =
                ((p.0.iter().map(|v| *v as f64).sum::<f64>()) - bg[(y * 64 + x) as usize]).abs();
            if d > 10.0 {
                sw += d;
                sc += d * x as f64;
            }
        }
        image_centroids.push(sc / sw);
    }
    assert_monotonic(&image_centroids, 0.5);
    // Both measure the same thing, so they move the same way.
    assert_eq!(
        (centroids[12] - centroids[0]).signum(),
        (image_centroids[4] - image_centroids[0]).signum()
    );
}

/// Strictly monotonic (either way) with steps of at least `min_step`.
fn assert_monotonic(v: &[f64], min_step: f64) {
    let dir = (v[1] - v[0]).signum();
    for w in v.windows(2) {
        assert!((w[1] - w[0]) * dir > min_step, "not monotonic: {v:?}");
    }
}

#[test]
fn no_contact_frames_are_background_plus_noise() {
    let r = renderer(7.0);
    let img = r.render(&vec![0.0; 64 * 64], 42);
    let bg = r.background();
    let diffs: Vec<f64> = img
        .pixels()
        .zip(bg)
        .flat_map(|(p, b)| (0..3).map(move |c| p.0[c] as f64 - b[c]))
        .collect();
    let mean = diffs.iter().sum::<f64>() / diffs.len() as f64;
    let std = (diffs.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / diffs.len() as f64).sqrt();
    assert!(
        mean.abs() < 0.5 && (std - 7.0).abs() < 0.7,
        "mean {mean} std {std}"
    );
    // And without contact the penetration map is empty.
    let shape = Shape::PAPER_DISC;
    let s = Pose2::new(0.5, 0.0, std::f64::consts::PI);
    let q = query_contact(&shape, &Pose2::identity(), &s, &r.gel);
    assert!(r
        .penetration_map(&shape, &Pose2::identity(), &s, &q, 6e-4)
        .iter()
        .all(|v| *v == 0.0));
}

#[test]
fn corner_patch_is_narrower_than_edge_patch_and_disc_differs() {
    let rect = Shape::PAPER_RECT;
    let (a, b) = (0.5 * 0.2363, 0.5 * 0.1579);
    let edge = touching_sensor(&rect, Vector2::new(a, 0.0), Vector2::new(1.0, 0.0), 0.0);
    let diag = Vector2::new(a, b).normalize();
    let corner = touching_sensor(&rect, Vector2::new(a, b), diag, 0.0);
    let (w_edge, _, m_edge) = patch(&rect, &edge);
    let (w_corner, _, _) = patch(&rect, &corner);
    assert!(
        w_corner * 2 < w_edge,
        "corner {w_corner} columns vs edge {w_edge}"
    );
    let disc = Shape::PAPER_DISC;
    let ds = touching_sensor(&disc, Vector2::new(0.088, 0.0), Vector2::new(1.0, 0.0), 0.0);
    let (w_disc, _, m_disc) = patch(&disc, &ds);
    assert!(w_disc < w_edge, "disc {w_disc} columns vs edge {w_edge}");
    let diff: f64 = m_edge.iter().zip(&m_disc).map(|(x, y)| (x - y).abs()).sum();
    assert!(diff > 1e-3, "disc and edge penetration maps are the same");
}
