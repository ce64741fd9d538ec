//! Simulated pushing logs: a round probe pushes an object along a straight line, as in the
//! MIT Push dataset (Yu et al. 2016), and the log records what a lab would — the tip pose,
//! motion capture of the object and the force at the probe, each on its own clock and rate.
//!
//! The world departs from the estimator's model as a real one does (scaled by the world
//! level, as in [`crate::world`]): support friction from a sampled pressure distribution
//! instead of the uniform one behind the nominal `c`, pusher–object friction (the estimator
//! assumes none), motion-capture noise and dropouts, and a biased, noisy force sensor. At
//! level 0 the world is the estimator's own: uniform pressure, frictionless probe, exact
//! motion capture.

use crate::mechanics::{PhysicsParams, Pusher, PushingSim, SupportFriction};
use crate::world::{sample_support, WorldRanges};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
use touchtrack_data::{ObjectDescription, PushLog, PushLogFormat};
use touchtrack_geometry::{ObjectOutline, OutlineBase, Pose2, Shape, Vector2};

/// What to simulate: the object, the probe, the push and the recording rates.
#[derive(Clone, Debug, PartialEq)]
pub struct PushSpec {
    /// The object's outline (nominal and true: the world departs in its physics, not its shape).
    pub outline: ObjectOutline,
    /// Probe radius (m).
    pub probe_radius: f64,
    /// Probe speed range (m/s).
    pub speed: (f64, f64),
    /// Push length range after first contact (m).
    pub distance: (f64, f64),
    /// Largest angle between the push line and the face normal (rad).
    pub max_angle: f64,
    /// Tip-pose rate (Hz).
    pub tip_rate_hz: f64,
    /// Motion-capture rate (Hz).
    pub mocap_rate_hz: f64,
    /// Force/torque rate (Hz).
    pub ft_rate_hz: f64,
    /// World level (0 ideal, 0.5 realistic, 1 hard).
    pub level: f64,
    /// The F/T sensor: noise σ (N) and the largest drift of its bias (N/s per axis, drawn
    /// uniformly in ±it per push). `None`: the simulator's sensor, 0.05 N and no drift. A
    /// real rig's is about [`REAL_FT_NOISE_N`] and [`REAL_FT_DRIFT_N_PER_S`].
    pub ft_sensor: Option<[f64; 2]>,
}

/// Noise σ of a real 6-axis F/T sensor on a pushing rig (N).
pub const REAL_FT_NOISE_N: f64 = 0.25;
/// Bias drift of a real F/T sensor over a push (N/s per axis, at most).
pub const REAL_FT_DRIFT_N_PER_S: f64 = 0.15;

impl PushSpec {
    /// Pushes like MIT Push's: 0.1–0.2 m/s for 20–40 cm, within 20° of the face normal, tip
    /// and force at 250 Hz, motion capture at 100 Hz, in the `realistic` world.
    pub fn mit_push_like(outline: ObjectOutline, probe_radius: f64) -> PushSpec {
        PushSpec {
            outline,
            probe_radius,
            speed: (0.1, 0.2),
            distance: (0.2, 0.4),
            max_angle: 20f64.to_radians(),
            tip_rate_hz: 250.0,
            mocap_rate_hz: 100.0,
            ft_rate_hz: 250.0,
            level: 0.5,
            ft_sensor: None,
        }
    }
}

/// What the world was, for one simulated push (never read by the estimator).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PushWorld {
    /// World level.
    pub level: f64,
    /// Pusher–object friction coefficient.
    pub probe_mu: f64,
    /// Support points `[x, y, weight, μ]` (object frame).
    pub support: Vec<[f64; 4]>,
    /// Total support friction force (N): the force that drags the object in translation.
    pub friction_force_n: f64,
    /// Motion-capture noise σ `[xy (m), θ (rad)]`.
    pub mocap_noise: [f64; 2],
    /// Force noise σ (N).
    pub ft_noise_n: f64,
    /// Force bias at the log's start `[fx, fy]` (N).
    pub ft_bias_n: [f64; 2],
    /// Slow drift of that bias `[fx, fy]` (N/s).
    #[serde(default)]
    pub ft_drift_n_per_s: [f64; 2],
    /// Motion-capture dropouts `[start, end)` (s from the tip clock's origin).
    pub dropouts: Vec<[f64; 2]>,
    /// Push speed (m/s), length (m) and angle to the normal (rad).
    pub push: [f64; 3],
}

/// A simulated push: the log, the true object poses at the tip times, and the world.
#[derive(Clone, Debug)]
pub struct SimulatedPush {
    /// The log, as a lab would record it.
    pub log: PushLog,
    /// The true object pose at each tip-pose row.
    pub truth: Vec<Pose2>,
    /// Whether the probe touched the object at each tip-pose row.
    pub touching: Vec<bool>,
    /// The world.
    pub world: PushWorld,
}

/// Seconds the probe rests before moving (the force sensor's bias is taken there).
const REST_BEFORE: f64 = 0.3;
/// Seconds it rests after the push.
const REST_AFTER: f64 = 0.2;
/// Gap between probe and object before the push (m).
const APPROACH_GAP: f64 = 0.01;
/// Simulation substeps per tip-pose period.
const SUBSTEPS: usize = 8;
/// The unix time the simulated logs start at (2016, as MIT Push's).
const CLOCK_ORIGIN: f64 = 1_466_000_000.0;

/// Simulates one push with `seed`.
pub fn simulate_push(spec: &PushSpec, seed: u64) -> SimulatedPush {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0050_5553);
    let level = spec.level.max(0.0);
    let uniform = |rng: &mut ChaCha8Rng, (a, b): (f64, f64)| a + (b - a) * rng.random::<f64>();
    let speed = uniform(&mut rng, spec.speed);
    let distance = uniform(&mut rng, spec.distance);
    let angle = spec.max_angle * rng.random_range(-1.0..=1.0);
    let target = aim_point(&spec.outline, &mut rng);
    let (_, normal) = spec.outline.sdf_with_gradient(&target);
    let dir = {
        let inward = -normal;
        let (s, c) = angle.sin_cos();
        Vector2::new(c * inward[0] - s * inward[1], s * inward[0] + c * inward[1])
    };
    let start = target - dir * (APPROACH_GAP + spec.probe_radius) / dir.dot(&-normal).max(0.3);
    let mut world = sample_push_world(spec, level, &mut rng, [speed, distance, angle]);
    // Its own stream, so the drift leaves every other draw (and the motion) as it was.
    let mut drift_rng = ChaCha8Rng::seed_from_u64(seed ^ 0x00D2_1F70);
    let drift = spec.ft_sensor.map_or(0.0, |s| s[1]);
    world.ft_drift_n_per_s = [0; 2].map(|_| drift * drift_rng.random_range(-1.0..=1.0));
    let support = SupportFriction::new(
        &world
            .support
            .iter()
            .map(|s| Vector2::new(s[0], s[1]))
            .collect::<Vec<_>>(),
        &world.support.iter().map(|s| s[2]).collect::<Vec<_>>(),
        &world.support.iter().map(|s| s[3]).collect::<Vec<_>>(),
    );
    let params = PhysicsParams {
        mu: world.probe_mu,
        c: spec.outline.limit_surface_ratio(),
    };
    let object0 = Pose2::new(0.0, 0.0, rng.random_range(-1.0..=1.0) * 0.3);
    let to_world = |p: Vector2| object0.transform_from(&p);
    let dir_w = object0.rotation() * dir;
    let start_w = to_world(start);
    let mut sim = PushingSim::with_pusher(
        spec.outline.clone(),
        params,
        Pusher::Probe {
            radius: spec.probe_radius,
        },
        object0,
        Pose2::new(start_w[0], start_w[1], 0.0),
    );
    // Level 0 is the estimator's own model: the ellipsoidal limit surface of the nominal c.
    sim.support = (level > 0.0).then_some(support);
    let dt = 1.0 / spec.tip_rate_hz;
    let travel = APPROACH_GAP + distance;
    let moving = travel / speed;
    let steps = ((REST_BEFORE + moving + REST_AFTER) / dt).ceil() as usize;
    let (mut tip, mut truth, mut touching, mut force) = (vec![], vec![], vec![], vec![]);
    for k in 0..steps {
        let t = k as f64 * dt;
        let s = ((t - REST_BEFORE) * speed).clamp(0.0, travel);
        let p = start_w + dir_w * s;
        if k > 0 {
            sim.step(&Pose2::new(p[0], p[1], 0.0), dt, SUBSTEPS);
        }
        tip.push((t, sim.sensor));
        truth.push(sim.object);
        // In contact: at the surface, or pushing during the step (sliding round a vertex,
        // the penetration resolution can leave the probe a hair off the surface).
        touching.push(sim.contact().distance < 1e-4 || sim.force.norm() > 0.0);
        force.push(sim.force * world.friction_force_n);
    }
    let log = record_streams(spec, &world, &tip, &truth, &force, seed);
    SimulatedPush {
        log,
        truth,
        touching,
        world,
    }
}

/// Where the push line meets the outline: a point in the middle 60% of a random face (faces
/// drawn by length) of a polygon or rectangle, a random boundary point of a curved outline —
/// MIT Push's contact positions.
fn aim_point(outline: &ObjectOutline, rng: &mut ChaCha8Rng) -> Vector2 {
    let corners: Vec<Vector2> = match outline.base() {
        OutlineBase::Polygon(p) => p.vertices().to_vec(),
        OutlineBase::Shape(Shape::Rect { width, height }) => {
            let (a, b) = (0.5 * width, 0.5 * height);
            [(-a, -b), (a, -b), (a, b), (-a, b)]
                .map(|(x, y)| Vector2::new(x, y))
                .to_vec()
        }
        OutlineBase::Shape(_) => {
            let pts = outline.boundary(720);
            return pts[rng.random_range(0..pts.len())];
        }
    };
    let n = corners.len();
    let lengths: Vec<f64> = (0..n)
        .map(|i| (corners[(i + 1) % n] - corners[i]).norm())
        .collect();
    let mut pick = rng.random::<f64>() * lengths.iter().sum::<f64>();
    let mut face = n - 1;
    for (i, l) in lengths.iter().enumerate() {
        if pick < *l {
            face = i;
            break;
        }
        pick -= l;
    }
    let u = rng.random_range(0.2..0.8);
    let (a, b) = (corners[face], corners[(face + 1) % n]);
    // The face of a rounded outline lies where the sharp one's does.
    outline.closest_point(&(a + (b - a) * u))
}

fn sample_push_world(
    spec: &PushSpec,
    level: f64,
    rng: &mut ChaCha8Rng,
    push: [f64; 3],
) -> PushWorld {
    let r = WorldRanges::HARD;
    let support = sample_support(&spec.outline, spec.outline.half_extents(), &r, level, rng);
    let duration = REST_BEFORE + (APPROACH_GAP + push[1]) / push[0];
    let dropouts = (0..(3.0 * level).round() as usize)
        .map(|_| {
            let a = rng.random_range(REST_BEFORE..duration.max(REST_BEFORE + 0.1));
            [a, a + rng.random_range(0.02..0.1)]
        })
        .collect();
    PushWorld {
        level,
        // Steel on plastic is 0.1–0.3; the estimator assumes 0.
        probe_mu: 0.4 * level * rng.random::<f64>(),
        support,
        friction_force_n: 2.0 * (1.0 + level * rng.random_range(-0.5..=0.5)),
        mocap_noise: [1e-3 * level, 1f64.to_radians() * level],
        ft_noise_n: spec.ft_sensor.map_or(0.05, |s| s[0]),
        ft_bias_n: [
            rng.random_range(-0.5..=0.5) * level,
            rng.random_range(-0.5..=0.5) * level,
        ],
        dropouts,
        push,
        ft_drift_n_per_s: [0.0; 2],
    }
}

/// The three streams at their own rates and clocks, with the world's sensor errors.
fn record_streams(
    spec: &PushSpec,
    world: &PushWorld,
    tip: &[(f64, Pose2)],
    truth: &[Pose2],
    force: &[Vector2],
    seed: u64,
) -> PushLog {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0010_6000);
    let end = tip.last().map_or(0.0, |(t, _)| *t);
    let dt = 1.0 / spec.tip_rate_hz;
    // The true pose at time t, between the simulated tip rows (SE(2) geodesic).
    let at = |t: f64| {
        let x = (t / dt).clamp(0.0, (truth.len() - 1) as f64);
        let (k, f) = (x.floor() as usize, x.fract());
        let b = truth[(k + 1).min(truth.len() - 1)];
        truth[k].compose(&Pose2::exp(&(truth[k].between(&b).log() * f)))
    };
    let mocap_xy = Normal::new(0.0, world.mocap_noise[0].max(1e-300)).expect("finite");
    let mocap_th = Normal::new(0.0, world.mocap_noise[1].max(1e-300)).expect("finite");
    let phase = rng.random::<f64>() / spec.mocap_rate_hz;
    let mut object_pose = Vec::new();
    let mut t = phase;
    while t <= end {
        let dropped = world.dropouts.iter().any(|d| t >= d[0] && t < d[1]);
        if !dropped {
            let p = at(t);
            let noisy = if world.level > 0.0 {
                Pose2::new(
                    p.x + mocap_xy.sample(&mut rng),
                    p.y + mocap_xy.sample(&mut rng),
                    p.theta + mocap_th.sample(&mut rng),
                )
            } else {
                p
            };
            object_pose.push((CLOCK_ORIGIN + t, noisy));
        }
        t += 1.0 / spec.mocap_rate_hz;
    }
    let ft = Normal::new(0.0, world.ft_noise_n).expect("finite");
    let ft_phase = rng.random::<f64>() / spec.ft_rate_hz;
    let mut wrench = Vec::new();
    let mut t = ft_phase;
    while t <= end {
        let f = force[((t / dt).round() as usize).min(force.len() - 1)];
        let [dx, dy] = world.ft_drift_n_per_s.map(|d| d * t);
        let fx = f[0] + world.ft_bias_n[0] + dx + ft.sample(&mut rng);
        let fy = f[1] + world.ft_bias_n[1] + dy + ft.sample(&mut rng);
        wrench.push((CLOCK_ORIGIN + t, [fx, fy, 1e-3 * ft.sample(&mut rng)]));
        t += 1.0 / spec.ft_rate_hz;
    }
    PushLog {
        path: std::path::PathBuf::new(),
        format: PushLogFormat::PushLog,
        object: Some(ObjectDescription::of_outline(&spec.outline)),
        probe_radius: Some(spec.probe_radius),
        tip: tip.iter().map(|(t, p)| (CLOCK_ORIGIN + t, *p)).collect(),
        object_pose,
        wrench,
        contact: None,
    }
}

/// The largest rotation of the object during the push (rad), for reports.
pub fn total_rotation(truth: &[Pose2]) -> f64 {
    truth
        .iter()
        .map(|p| touchtrack_geometry::wrap_angle(p.theta - truth[0].theta).abs())
        .fold(0.0, f64::max)
}

/// The object's travel (m).
pub fn travel(truth: &[Pose2]) -> f64 {
    match (truth.first(), truth.last()) {
        (Some(a), Some(b)) => (b.translation() - a.translation()).norm(),
        _ => 0.0,
    }
}

/// MIT Push's `rect1`-like block: a 99 mm square polygon (the object of the simulated logs by
/// default).
pub fn mit_push_block() -> ObjectOutline {
    let h = 0.0495;
    let v = [(-h, -h), (h, -h), (h, h), (-h, h)].map(|(x, y)| Vector2::new(x, y));
    ObjectOutline::sharp(OutlineBase::Polygon(
        touchtrack_geometry::Polygon::new(&v).expect("a square is a convex polygon"),
    ))
}
