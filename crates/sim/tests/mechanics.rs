//! Mechanics: the behaviours the quasi-static model must show.

use touchtrack_geometry::{Pose2, Shape};
use touchtrack_sim::mechanics::{motion_cone_twist, ContactMode, PhysicsParams, PushingSim};
use touchtrack_sim::{simulate_sequence, GelGeometry, SequenceConfig};

fn push(sim: &mut PushingSim, dir: (f64, f64), speed: f64, seconds: f64) -> Vec<ContactMode> {
    let dt = 1.0 / 30.0;
    let mut modes = Vec::new();
    for _ in 0..(seconds / dt) as usize {
        let s = sim.sensor;
        let t = Pose2::new(s.x + dir.0 * speed * dt, s.y + dir.1 * speed * dt, s.theta);
        modes.extend(sim.step(&t, dt, 10));
    }
    modes
}

#[test]
fn push_through_disc_centre_is_pure_translation() {
    let shape = Shape::PAPER_DISC;
    let params = PhysicsParams {
        mu: 0.4,
        c: shape.limit_surface_ratio(),
    };
    let sensor = Pose2::new(-0.088 - 0.005, 0.0, 0.0);
    let mut sim = PushingSim::new(
        shape,
        params,
        GelGeometry::default(),
        Pose2::identity(),
        sensor,
    );
    let modes = push(&mut sim, (1.0, 0.0), 0.03, 2.0);
    assert!(modes.contains(&ContactMode::Sticking));
    assert!(sim.object.x > 0.04, "object moved {}", sim.object.x);
    assert!(
        sim.object.theta.abs() < 1e-9 && sim.object.y.abs() < 1e-9,
        "{:?}",
        sim.object
    );
}

#[test]
fn off_centre_push_turns_the_rectangle_as_the_limit_surface_predicts() {
    let shape = Shape::PAPER_RECT;
    let a = 0.5 * 0.2363;
    let params = PhysicsParams {
        mu: 0.5,
        c: shape.limit_surface_ratio(),
    };
    for offset in [0.04, -0.04, 0.06] {
        // The model's prediction at the first contact: ω = (x v_y − y v_x)/c² for sticking.
        let (tw, mode) = motion_cone_twist(
            &touchtrack_geometry::Vector2::new(-a, offset),
            &touchtrack_geometry::Vector2::new(1.0, 0.0),
            &touchtrack_geometry::Vector2::new(0.03, 0.0),
            &params,
        );
        assert_eq!(mode, ContactMode::Sticking);
        let sensor = Pose2::new(-a - 0.004, offset, 0.0);
        let mut sim = PushingSim::new(
            shape,
            params,
            GelGeometry::default(),
            Pose2::identity(),
            sensor,
        );
        push(&mut sim, (1.0, 0.0), 0.03, 1.0);
        assert!(
            sim.object.theta.abs() > 1e-3,
            "offset {offset}: no rotation"
        );
        assert_eq!(
            sim.object.theta.signum(),
            tw[2].signum(),
            "offset {offset}: turned {}",
            sim.object.theta
        );
    }
}

#[test]
fn lower_friction_slides_more() {
    let shape = Shape::PAPER_RECT;
    let a = 0.5 * 0.2363;
    let frac = |mu: f64| {
        let params = PhysicsParams {
            mu,
            c: shape.limit_surface_ratio(),
        };
        let mut sim = PushingSim::new(
            shape,
            params,
            GelGeometry::default(),
            Pose2::identity(),
            Pose2::new(-a - 0.003, 0.0, 0.0),
        );
        // An oblique push: 30° off the normal.
        let modes = push(
            &mut sim,
            (30f64.to_radians().cos(), 30f64.to_radians().sin()),
            0.03,
            1.5,
        );
        let contact: Vec<_> = modes
            .iter()
            .filter(|m| matches!(m, ContactMode::Sticking | ContactMode::Sliding))
            .collect();
        contact
            .iter()
            .filter(|m| ***m == ContactMode::Sliding)
            .count() as f64
            / contact.len().max(1) as f64
    };
    let (low, high) = (frac(0.1), frac(0.9));
    assert!(low > high, "sliding fraction μ=0.1 {low} vs μ=0.9 {high}");
    assert!(low > 0.5 && high < 0.5, "{low} {high}");
}

#[test]
fn no_contact_means_no_motion() {
    let shape = Shape::PAPER_ELLIP;
    let params = PhysicsParams {
        mu: 0.4,
        c: shape.limit_surface_ratio(),
    };
    let o = Pose2::new(0.01, -0.02, 0.3);
    let mut sim = PushingSim::new(
        shape,
        params,
        GelGeometry::default(),
        o,
        Pose2::new(0.5, 0.5, 1.0),
    );
    let modes = push(&mut sim, (0.0, 1.0), 0.05, 2.0);
    assert!(modes.iter().all(|m| *m == ContactMode::None));
    assert_eq!(sim.object, o);
}

#[test]
fn penetration_stays_below_tolerance_in_whole_sequences() {
    for (i, shape) in [Shape::PAPER_DISC, Shape::PAPER_RECT, Shape::PAPER_ELLIP]
        .into_iter()
        .enumerate()
    {
        for seed in 0..3 {
            let mut c = SequenceConfig::new(shape, 100 * i as u64 + seed);
            c.render.width = 16;
            c.render.height = 16;
            let s = simulate_sequence(&c);
            assert!(
                s.max_penetration < 2e-4,
                "{shape:?} seed {seed}: penetration {}",
                s.max_penetration
            );
            let episodes = s.contact_episodes();
            assert!(
                (2..=3).contains(&episodes),
                "{shape:?} seed {seed}: {episodes} episodes"
            );
            // The object rests whenever nothing touches it.
            for w in s.frames.windows(2) {
                if !w[0].contact && !w[1].contact {
                    let d = w[0].object.local(&w[1].object);
                    assert!(d.abs().max() < 1e-4, "object moved without contact: {d:?}");
                }
            }
        }
    }
}
