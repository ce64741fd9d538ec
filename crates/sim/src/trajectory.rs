//! Pushing sequences: per-sequence randomised physics, a planner of 2–3 contact episodes
//! (approach, push, retreat, reposition) and the recording of every frame.

use crate::mechanics::{ContactMode, PhysicsParams, PushingSim, CONTACT_TOLERANCE};
use crate::sensor::{GelGeometry, RenderParams, TactileRenderer};
use crate::world::WorldSample;
use image::RgbImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};
pub use touchtrack_data::{ContactClass, CORNER_ZONE};
use touchtrack_geometry::{wrap_angle, Pose2, Shape, Vector2, Vector3};

/// What to simulate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SequenceConfig {
    /// Object outline.
    pub shape: Shape,
    /// Frames.
    pub steps: usize,
    /// Frame rate (Hz).
    pub rate_hz: f64,
    /// Physics substeps per frame (≥ 10).
    pub substeps: usize,
    /// Gel geometry.
    pub gel: GelGeometry,
    /// Rendering.
    pub render: RenderParams,
    /// Std of the measured end-effector position noise (m).
    pub ee_noise_xy: f64,
    /// Std of the measured end-effector heading noise (rad).
    pub ee_noise_theta: f64,
    /// Range of the friction coefficient μ.
    pub mu_range: (f64, f64),
    /// Range of the factor on the uniform-pressure limit-surface ratio (pressure distribution).
    pub c_scale_range: (f64, f64),
    /// Range of the pushing speed (m/s).
    pub speed_range: (f64, f64),
    /// No-contact frames at the start (for contact-detector statistics).
    pub idle_frames: usize,
    /// Seed of this sequence.
    pub seed: u64,
    /// How far the world departs from the estimator's model (0 ideal, 0.5 realistic, 1
    /// hard; see [`crate::world`]).
    #[serde(default)]
    pub world_level: f64,
}

impl SequenceConfig {
    /// Defaults for a shape: 450 frames at 30 Hz, 10 substeps, 64×64 images.
    pub fn new(shape: Shape, seed: u64) -> Self {
        Self {
            shape,
            steps: 450,
            rate_hz: 30.0,
            substeps: 10,
            gel: GelGeometry::default(),
            render: RenderParams::default(),
            ee_noise_xy: 2e-4,
            ee_noise_theta: 2e-3,
            mu_range: (0.2, 0.6),
            c_scale_range: (0.85, 1.1),
            speed_range: (0.015, 0.04),
            idle_frames: 60,
            seed,
            world_level: 0.0,
        }
    }
}

/// One recorded frame.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Time (s).
    pub time: f64,
    /// True object pose (world).
    pub object: Pose2,
    /// True sensor pose (world).
    pub sensor: Pose2,
    /// Measured sensor pose (truth plus mocap-like noise).
    pub sensor_measured: Pose2,
    /// Gel and object in contact at the end of the frame.
    pub contact: bool,
    /// Planned contact episode this frame belongs to (contact frames only).
    pub episode: Option<usize>,
    /// Contact point on the object surface (world), contact frames only.
    pub contact_point: Option<Vector2>,
    /// Gel coordinate of the contact (m), contact frames only.
    pub gel_u: Option<f64>,
    /// Contact class, contact frames only.
    pub class: Option<ContactClass>,
    /// Fraction of this frame's substeps that slid.
    pub sliding: f64,
    /// The tactile image.
    pub image: RgbImage,
}

/// A simulated sequence.
#[derive(Clone, Debug)]
pub struct Sequence {
    /// The configuration it was made from.
    pub config: SequenceConfig,
    /// The physics drawn for it.
    pub physics: PhysicsParams,
    /// The pushing speed drawn for it (m/s).
    pub speed: f64,
    /// Episodes planned.
    pub planned_episodes: usize,
    /// Largest penetration left after resolution (m).
    pub max_penetration: f64,
    /// The world it was pushed in (`None`: the ideal one, the estimator's model).
    pub world: Option<WorldSample>,
    /// Frames.
    pub frames: Vec<Frame>,
}

impl Sequence {
    /// Number of distinct contact episodes that made contact.
    pub fn contact_episodes(&self) -> usize {
        let mut e: Vec<usize> = self.frames.iter().filter_map(|f| f.episode).collect();
        e.dedup();
        e.sort_unstable();
        e.dedup();
        e.len()
    }
}

/// A contact target on the object (object frame).
struct Target {
    point: Vector2,
    normal: Vector2,
}

fn pick_target(shape: &Shape, rng: &mut ChaCha8Rng) -> Target {
    match *shape {
        Shape::Disc { radius } => {
            let a = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            let n = Vector2::new(a.cos(), a.sin());
            Target {
                point: n * radius,
                normal: n,
            }
        }
        Shape::Ellip { width, height } => {
            let t = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            let (a, b) = (0.5 * width, 0.5 * height);
            let p = Vector2::new(a * t.cos(), b * t.sin());
            let n = Vector2::new(p[0] / (a * a), p[1] / (b * b)).normalize();
            Target {
                point: p,
                normal: n,
            }
        }
        Shape::Rect { width, height } => {
            let (a, b) = (0.5 * width, 0.5 * height);
            let sx = if rng.random::<bool>() { 1.0 } else { -1.0 };
            let sy = if rng.random::<bool>() { 1.0 } else { -1.0 };
            if rng.random::<f64>() < 0.4 {
                // A corner, approached roughly along its diagonal.
                let n = Vector2::new(sx * a, sy * b).normalize();
                let off: f64 = rng.random_range(-0.25..0.25);
                let n = rotate(&n, off);
                Target {
                    point: Vector2::new(sx * a, sy * b),
                    normal: n,
                }
            } else if rng.random::<bool>() {
                let y = rng.random_range(-(b - 0.025)..(b - 0.025));
                Target {
                    point: Vector2::new(sx * a, y),
                    normal: Vector2::new(sx, 0.0),
                }
            } else {
                let x = rng.random_range(-(a - 0.025)..(a - 0.025));
                Target {
                    point: Vector2::new(x, sy * b),
                    normal: Vector2::new(0.0, sy),
                }
            }
        }
    }
}

fn heading(v: &Vector2) -> f64 {
    v[1].atan2(v[0])
}

fn rotate(v: &Vector2, a: f64) -> Vector2 {
    let (s, c) = a.sin_cos();
    Vector2::new(c * v[0] - s * v[1], s * v[0] + c * v[1])
}

/// Turns `from` toward `to` by at most `max_step` (rad).
fn approach_angle(from: f64, to: f64, max_step: f64) -> f64 {
    from + wrap_angle(to - from).clamp(-max_step, max_step)
}

/// Simulates one sequence (deterministic in `config.seed`).
pub fn simulate_sequence(config: &SequenceConfig) -> Sequence {
    // 1. The sequence's physics, speed, episodes, start pose and world, from its seed.
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let physics = PhysicsParams {
        mu: rng.random_range(config.mu_range.0..=config.mu_range.1),
        c: config.shape.limit_surface_ratio()
            * rng.random_range(config.c_scale_range.0..=config.c_scale_range.1),
    };
    let speed = rng.random_range(config.speed_range.0..=config.speed_range.1);
    let planned = if rng.random::<bool>() { 2 } else { 3 };
    let renderer = TactileRenderer::new(
        config.gel,
        config.render,
        config.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15),
    );
    let object0 = Pose2::new(
        rng.random_range(-0.05..0.05),
        rng.random_range(-0.05..0.05),
        rng.random_range(-3.1..3.1),
    );
    // 2. The contacts to push at, and the sensor's start before the first.
    let mut planner = Planner::new(config, speed, planned);
    let start_sensor = planner.start_sensor(&object0);
    let world = WorldSample::sample(config.world_level, &config.shape, config.seed);
    let mut sim = PushingSim::new(
        world.as_ref().map_or(config.shape.into(), |w| w.body),
        physics,
        config.gel,
        object0,
        start_sensor,
    );
    if let Some(w) = &world {
        sim.support = Some(w.support_friction());
        sim.compliance = w.gel_compliance;
    }
    // 3. Frame by frame: the planner's target, the physics, the frame rendered and recorded.
    let recorder = Recorder::new(config, &renderer);
    let substeps = config.substeps.max(10);
    let mut frames: Vec<Frame> = Vec::with_capacity(config.steps);
    for k in 0..config.steps {
        let (target, advance) = planner.target(&sim, k);
        let modes = sim.step(&target, planner.dt, substeps);
        let episode = if advance { planner.episode() } else { None };
        let delta = planner.push.delta;
        frames.push(recorder.record(&sim, k, episode, delta, &modes, &mut rng));
        if advance {
            planner.phase_frame += 1;
        }
    }
    // 4. Episode ids only on contact frames; the world's kinematics on the measured poses.
    for f in frames.iter_mut() {
        if !f.contact {
            f.episode = None;
        }
    }
    if let Some(w) = &world {
        measure_sensor(&mut frames, w, planner.dt, config.seed);
    }
    Sequence {
        config: config.clone(),
        physics,
        speed,
        planned_episodes: planned,
        max_penetration: sim.max_penetration,
        world,
        frames,
    }
}

/// The world's kinematic errors (bias, lag, drift) on top of the frames' white noise.
fn measure_sensor(frames: &mut [Frame], w: &WorldSample, dt: f64, seed: u64) {
    let truth: Vec<Pose2> = frames.iter().map(|f| f.sensor).collect();
    let white: Vec<Pose2> = frames
        .iter()
        .map(|f| {
            let (m, e) = (f.sensor_measured, f.sensor);
            Pose2::new(m.x - e.x, m.y - e.y, m.theta - e.theta)
        })
        .collect();
    for (f, m) in frames
        .iter_mut()
        .zip(w.measured_poses(&truth, &white, dt, seed))
    {
        f.sensor_measured = m;
    }
}

/// Where the pusher is in its plan.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    /// Still, far from the object, while the contact detector calibrates.
    Idle,
    /// Moving in along the target's normal until contact.
    Approach,
    /// Pushing: a slowly turning direction and a rocking sensor yaw.
    Push,
    /// Backing off along the last contact normal.
    Retreat,
    /// Around the object, outside its circumcircle, to the next standoff.
    Reposition,
    /// Every planned push done: standing still.
    Done,
}

/// One episode's push, drawn when its approach starts.
#[derive(Clone, Copy, Debug)]
struct PushDraw {
    /// Push direction offset and its drift over the push (rad).
    beta0: f64,
    beta1: f64,
    /// Sensor yaw offset, rocking amplitude, period (s) and phase.
    phi0: f64,
    phi_amp: f64,
    phi_period: f64,
    phi_phase: f64,
    /// Gel indentation (m).
    delta: f64,
}

/// The pusher's plan: contacts to push at, episode by episode, one method per phase.
struct Planner<'a> {
    config: &'a SequenceConfig,
    plan_rng: ChaCha8Rng,
    targets: Vec<Target>,
    speed: f64,
    dt: f64,
    /// Sensor yaw the gel tolerates, with margin (rad).
    usable: f64,
    /// The object's circumradius (m).
    circum: f64,
    planned: usize,
    /// Frames per episode after the idle start, the approach's most, the retreat's and the
    /// reposition's.
    budget: usize,
    approach_max: usize,
    phase: Phase,
    phase_frame: usize,
    episode: usize,
    push_frames: usize,
    last_normal: Vector2,
    push: PushDraw,
    reposition_path: Vec<Pose2>,
}

/// Distance from the surface the approach starts at (m).
const STANDOFF: f64 = 0.025;
/// Frames of a retreat and of a reposition.
const RETREAT: usize = 10;
const REPOSITION: usize = 30;

impl<'a> Planner<'a> {
    fn new(config: &'a SequenceConfig, speed: f64, planned: usize) -> Self {
        let dt = 1.0 / config.rate_hz;
        let mut plan_rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x5EED);
        let targets: Vec<Target> = (0..planned)
            .map(|_| pick_target(&config.shape, &mut plan_rng))
            .collect();
        Planner {
            config,
            plan_rng,
            targets,
            speed,
            dt,
            usable: config.gel.usable_yaw() * 0.6,
            circum: config.shape.half_extents().norm(),
            planned,
            budget: (config.steps.saturating_sub(config.idle_frames)) / planned,
            approach_max: ((STANDOFF + 0.02) / speed / dt).ceil() as usize + 10,
            phase: Phase::Idle,
            phase_frame: 0,
            episode: 0,
            push_frames: 0,
            last_normal: Vector2::new(1.0, 0.0),
            push: PushDraw {
                beta0: 0.0,
                beta1: 0.0,
                phi0: 0.0,
                phi_amp: 0.0,
                phi_period: 1.0,
                phi_phase: 0.0,
                delta: 0.001,
            },
            reposition_path: Vec::new(),
        }
    }

    /// The sensor's start: off the first target, facing it.
    fn start_sensor(&self, object0: &Pose2) -> Pose2 {
        let t = &self.targets[0];
        let p = object0.transform_from(&(t.point + t.normal * (STANDOFF + 0.02)));
        let n = object0.rotation() * t.normal;
        Pose2::new(p[0], p[1], heading(&-n))
    }

    fn to(&mut self, phase: Phase) {
        self.phase = phase;
        self.phase_frame = 0;
    }

    /// Frame `k`'s sensor target, and whether the frame counts in its phase (the frame that
    /// ends a reposition does not: the approach starts from it, and it has no episode).
    fn target(&mut self, sim: &PushingSim, k: usize) -> (Pose2, bool) {
        let target = match self.phase {
            Phase::Idle => self.idle(sim, k),
            Phase::Approach => self.approach(sim, k),
            Phase::Push => self.push_step(sim),
            Phase::Retreat => self.retreat(sim),
            Phase::Reposition => return self.reposition(),
            Phase::Done => sim.sensor,
        };
        (target, true)
    }

    /// The episode of a frame in the current phase (none between episodes).
    fn episode(&self) -> Option<usize> {
        matches!(self.phase, Phase::Push | Phase::Approach | Phase::Retreat)
            .then_some(self.episode.min(self.planned - 1))
    }

    /// Idle: drift slowly toward the standoff, far from contact.
    fn idle(&mut self, sim: &PushingSim, k: usize) -> Pose2 {
        let idle = self.config.idle_frames;
        if k + 1 >= idle {
            self.to(Phase::Approach);
        }
        let n = sim.object.rotation() * self.targets[0].normal;
        let s = sim.sensor;
        Pose2::new(
            s.x - n[0] * 0.02 / idle as f64,
            s.y - n[1] * 0.02 / idle as f64,
            s.theta,
        )
    }

    /// This episode's push and its length in frames, drawn as its approach starts.
    fn draw_push(&mut self, k: usize) {
        let (r, usable) = (&mut self.plan_rng, self.usable);
        self.push.beta0 = r.random_range(-0.2..0.2);
        self.push.beta1 = if r.random::<bool>() {
            r.random_range(-0.5..0.5)
        } else {
            0.0
        };
        self.push.phi0 = r.random_range(-0.5 * usable..0.5 * usable);
        self.push.phi_amp = r.random_range(0.2 * usable..0.5 * usable);
        self.push.phi_period = r.random_range(1.5..4.0);
        self.push.phi_phase = r.random_range(0.0..std::f64::consts::TAU);
        self.push.delta = r.random_range(0.0004..0.0009);
        let last = self.episode + 1 == self.planned;
        let remaining = self.config.steps - k;
        let own = if last {
            remaining
        } else {
            self.budget.min(remaining)
        };
        let reposition = if last { 0 } else { REPOSITION };
        self.push_frames =
            own.saturating_sub(self.approach_max.min(own / 3) + RETREAT + reposition);
    }

    /// Approach: in along the target's normal, yawing to the push's offset, until contact.
    fn approach(&mut self, sim: &PushingSim, k: usize) -> Pose2 {
        if self.phase_frame == 0 {
            self.draw_push(k);
        }
        let n = sim.object.rotation() * self.targets[self.episode].normal;
        self.last_normal = n;
        if sim.contact().distance < CONTACT_TOLERANCE || self.phase_frame >= self.approach_max {
            self.to(Phase::Push);
        }
        let s = sim.sensor;
        let yaw = approach_angle(s.theta, heading(&-n) + self.push.phi0, 0.05);
        let (v, dt) = (self.speed, self.dt);
        Pose2::new(s.x - n[0] * v * dt, s.y - n[1] * v * dt, yaw)
    }

    /// Push: along the contact normal turned by β(τ), the sensor yaw rocking about φ₀.
    fn push_step(&mut self, sim: &PushingSim) -> Pose2 {
        let q = sim.contact();
        if q.distance < 5e-3 {
            self.last_normal = q.normal_world;
        }
        let d = self.push;
        let tau = self.phase_frame as f64 / self.push_frames.max(1) as f64;
        let dir = rotate(&-self.last_normal, d.beta0 + d.beta1 * tau);
        let (frame, dt) = (self.phase_frame as f64, self.dt);
        let rock = (std::f64::consts::TAU * frame * dt / d.phi_period + d.phi_phase).sin();
        let phi = (d.phi0 + d.phi_amp * rock).clamp(-self.usable, self.usable);
        let s = sim.sensor;
        let yaw = approach_angle(s.theta, heading(&-self.last_normal) + phi, 0.03);
        if self.phase_frame + 1 >= self.push_frames {
            self.to(Phase::Retreat);
        }
        let v = self.speed;
        Pose2::new(s.x + dir[0] * v * dt, s.y + dir[1] * v * dt, yaw)
    }

    /// Retreat: back along the last normal; then the next episode's reposition, or done.
    fn retreat(&mut self, sim: &PushingSim) -> Pose2 {
        let (n, s) = (self.last_normal, sim.sensor);
        let step = 0.03 / RETREAT as f64;
        let out = Pose2::new(s.x + n[0] * step, s.y + n[1] * step, s.theta);
        if self.phase_frame + 1 >= RETREAT {
            self.episode += 1;
            if self.episode >= self.planned {
                self.to(Phase::Done);
            } else {
                self.reposition_path = self.reposition_path_from(sim, &out);
                self.to(Phase::Reposition);
            }
        }
        out
    }

    /// Around the object, outside its circumcircle, from `out` to the next standoff: out
    /// radially (a fifth), around (three fifths), in to the goal (a fifth), yawing throughout.
    fn reposition_path_from(&self, sim: &PushingSim, out: &Pose2) -> Vec<Pose2> {
        let c = sim.object.translation();
        let t = &self.targets[self.episode];
        let goal_p = sim.object.transform_from(&(t.point + t.normal * STANDOFF));
        let goal_yaw = heading(&-(sim.object.rotation() * t.normal));
        let a0 = heading(&(out.translation() - c));
        let da = wrap_angle(heading(&(goal_p - c)) - a0);
        let p0 = out.translation();
        let radius = (self.circum + 0.06).max((p0 - c).norm());
        let around = |a: f64| c + Vector2::new(a.cos(), a.sin()) * radius;
        let p_out = around(a0);
        let theta0 = sim.sensor.theta;
        (1..=REPOSITION)
            .map(|i| {
                let s = i as f64 / REPOSITION as f64;
                let p = if s < 0.2 {
                    p0 + (p_out - p0) * (s / 0.2)
                } else if s < 0.8 {
                    around(a0 + da * ((s - 0.2) / 0.6))
                } else {
                    let q = around(a0 + da);
                    q + (goal_p - q) * ((s - 0.8) / 0.2)
                };
                let yaw = theta0 + wrap_angle(goal_yaw - theta0) * s;
                Pose2::new(p[0], p[1], yaw)
            })
            .collect()
    }

    /// Reposition: the path's next pose; its last hands over to the next approach.
    fn reposition(&mut self) -> (Pose2, bool) {
        let path = &self.reposition_path;
        let p = path[self.phase_frame.min(path.len() - 1)];
        if self.phase_frame + 1 >= path.len() {
            self.to(Phase::Approach);
            return (p, false);
        }
        (p, true)
    }
}

/// Renders and records frames: the tactile image, the measured sensor pose's white noise,
/// the contact's truth.
struct Recorder<'a> {
    config: &'a SequenceConfig,
    renderer: &'a TactileRenderer,
    dt: f64,
    ee_xy: Normal<f64>,
    ee_th: Normal<f64>,
}

impl<'a> Recorder<'a> {
    fn new(config: &'a SequenceConfig, renderer: &'a TactileRenderer) -> Self {
        Recorder {
            config,
            renderer,
            dt: 1.0 / config.rate_hz,
            ee_xy: Normal::new(0.0, config.ee_noise_xy.max(1e-15)).expect("valid"),
            ee_th: Normal::new(0.0, config.ee_noise_theta.max(1e-15)).expect("valid"),
        }
    }

    /// Frame `k` as the simulation stands after its step.
    fn record(
        &self,
        sim: &PushingSim,
        k: usize,
        episode: Option<usize>,
        delta: f64,
        modes: &[ContactMode],
        rng: &mut ChaCha8Rng,
    ) -> Frame {
        let q = sim.contact();
        let contact = q.distance < CONTACT_TOLERANCE;
        // A compliant gel shows its indentation in the image.
        let indentation = if contact {
            delta + sim.indentation
        } else {
            0.0
        };
        let pen =
            self.renderer
                .penetration_map(&sim.shape, &sim.object, &sim.sensor, &q, indentation);
        let seed = self
            .config
            .seed
            .wrapping_mul(1_000_003)
            .wrapping_add(k as u64);
        let image = self.renderer.render(&pen, seed);
        let noise = Vector3::new(
            self.ee_xy.sample(rng),
            self.ee_xy.sample(rng),
            self.ee_th.sample(rng),
        );
        let sliding = modes.iter().filter(|m| **m == ContactMode::Sliding).count() as f64
            / modes.len().max(1) as f64;
        let local = sim.object.transform_to(&q.surface_point_world);
        Frame {
            time: k as f64 * self.dt,
            object: sim.object,
            sensor: sim.sensor,
            sensor_measured: Pose2::new(
                sim.sensor.x + noise[0],
                sim.sensor.y + noise[1],
                sim.sensor.theta + noise[2],
            ),
            contact,
            episode,
            contact_point: contact.then_some(q.surface_point_world),
            gel_u: contact.then_some(q.u),
            class: contact.then(|| ContactClass::of_contact(&sim.shape.shape, &local)),
            sliding,
            image,
        }
    }
}
