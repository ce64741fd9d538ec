//! Pushing logs through the library: simulated pushes by a round probe, written as MIT Push JSON
//! and as our push log, read back and tracked against their motion capture; the filtered force
//! contact detector at a real F/T sensor's noise.

use touchtrack_data::{read_push_log, write_push_log, PushLogFormat};
use touchtrack_geometry::{ObjectOutline, OutlineBase, Polygon, Vector2};
use touchtrack_sim::{simulate_push, PushSpec};
use touchtrack_track::pushlog::{
    summarise, track_log, LimitSurfaceShape, LogMethod, LogRun, LogTrackOptions,
};

const PROBE: f64 = 0.00475;

/// A fresh folder for one test, removed when it ends (passing or not).
fn temp_dir(group: &str, name: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("touchtrack-{group}-{name}-"))
        .tempdir()
        .unwrap()
}

fn square_block() -> ObjectOutline {
    let h = 0.0495;
    let v = [(-h, -h), (h, -h), (h, h), (-h, h)].map(|(x, y)| Vector2::new(x, y));
    ObjectOutline::sharp(OutlineBase::Polygon(Polygon::new(&v).unwrap()))
}

/// Tracks `pushes` simulated pushes at `level` through both formats; the runs of the MIT Push
/// files (object and probe given by the caller) and of the push logs (object inside).
fn round_trip(level: f64, seeds: std::ops::Range<u64>, name: &str) -> (Vec<LogRun>, Vec<LogRun>) {
    round_trip_with(level, seeds, name, |o| o)
}

/// [`round_trip`] with the options changed by `adjust`.
fn round_trip_with(
    level: f64,
    seeds: std::ops::Range<u64>,
    name: &str,
    adjust: impl Fn(LogTrackOptions) -> LogTrackOptions,
) -> (Vec<LogRun>, Vec<LogRun>) {
    let dir = temp_dir("pushing-logs", name);
    let mut spec = PushSpec::mit_push_like(square_block(), PROBE);
    spec.level = level;
    let (mut mit, mut ours) = (Vec::new(), Vec::new());
    for seed in seeds {
        let sim = simulate_push(&spec, seed);
        for (format, runs) in [
            (PushLogFormat::MitPush, &mut mit),
            (PushLogFormat::PushLog, &mut ours),
        ] {
            let path = dir.path().join(format!("{}-{seed}.json", format.name()));
            write_push_log(&path, &sim.log, format).unwrap();
            let log = read_push_log(&path).unwrap();
            assert_eq!(log.format, format);
            let (outline, radius) = match (&log.object, log.probe_radius) {
                (Some(o), Some(r)) => (o.outline().unwrap(), r),
                _ => (square_block(), PROBE),
            };
            let opts = adjust(LogTrackOptions::new(outline, radius));
            runs.push(track_log(&log, &opts).unwrap());
        }
    }
    (mit, ours)
}

fn median_of(runs: &[LogRun], method: LogMethod) -> (f64, f64, f64) {
    let s = summarise(runs);
    let m = s.iter().find(|m| m.method == method).unwrap();
    (
        m.median_trans_rmse_mm,
        m.median_rot_rmse_deg,
        m.median_final_trans_mm,
    )
}

#[test]
fn simulated_pushes_track_through_both_formats_and_beat_both_baselines() {
    let (mit, ours) = round_trip(0.5, 1000..1008, "realistic");
    // The two formats carry the same streams: the same estimates to the digit.
    for (a, b) in mit.iter().zip(&ours) {
        assert_eq!(a.metrics, b.metrics);
    }
    let (t, r, f) = median_of(&ours, LogMethod::Smoothed);
    assert!(
        t < 10.0 && r < 10.0 && f < 15.0,
        "estimator {t:.2} mm {r:.2}° final {f:.2} mm"
    );
    for baseline in [LogMethod::OpenLoop, LogMethod::Glued] {
        let (bt, br, _) = median_of(&ours, baseline);
        assert!(
            t < bt && r < br,
            "{}: {bt:.2} mm {br:.2}° vs {t:.2} mm {r:.2}°",
            baseline.name()
        );
    }
    let (ct, _, _) = median_of(&ours, LogMethod::Causal);
    assert!(ct < 10.0, "causal {ct:.2} mm");
}

#[test]
fn in_the_estimators_own_world_the_push_is_tracked_to_a_millimetre() {
    // The ideal world moves the object on the ellipsoidal limit surface with a frictionless
    // probe: with that model, fixed, the estimator's own.
    let ellipsoid = |mut o: LogTrackOptions| {
        o.limit_surface_shape = LimitSurfaceShape::Ellipsoid;
        o.estimate_limit_surface = false;
        o.force_friction = 0.0;
        o
    };
    let (_, runs) = round_trip_with(0.0, 2000..2004, "ideal", ellipsoid);
    for run in &runs {
        let m = run.metrics[1];
        assert!(m.trans_rmse_mm < 1.0 && m.rot_rmse_deg < 1.0, "{m:?}");
    }
    // The default is the wrong model there — the exact surface of a uniform pressure, and a
    // probe friction of 0.1 leaning the force towards the slip of a probe that has none —
    // by 2–3.5 mm and 2.5–4°.
    let (_, runs) = round_trip(0.0, 2000..2004, "ideal-default");
    for run in &runs {
        let m = run.metrics[1];
        assert!(m.trans_rmse_mm < 4.5 && m.rot_rmse_deg < 5.0, "{m:?}");
    }
}

#[test]
fn dropouts_are_skipped_in_scoring_and_every_contact_source_works() {
    let mut spec = PushSpec::mit_push_like(square_block(), PROBE);
    spec.level = 1.0; // three motion-capture dropouts
    let sim = simulate_push(&spec, 3000);
    assert!(!sim.world.dropouts.is_empty());
    let mut log = sim.log.clone();
    let base = LogTrackOptions::new(square_block(), PROBE);
    let run = track_log(&log, &base).unwrap();
    assert!(
        run.scored_steps < run.contact.len(),
        "dropouts leave steps unscored"
    );
    assert!(
        run.contact_source.contains("ft_wrench"),
        "{}",
        run.contact_source
    );
    assert!(
        run.physics.contains("σ 0.20 rad, μ 0.10"),
        "{}",
        run.physics
    );
    // The description gives the σ and μ the factors use: θ's multipliers applied.
    let mut fitted = base.clone();
    fitted.params.force_direction = 1.5;
    fitted.params.friction = 2.0;
    let fitted_run = track_log(&log, &fitted).unwrap();
    assert!(
        fitted_run.physics.contains("σ 0.30 rad, μ 0.20"),
        "{}",
        fitted_run.physics
    );
    // The recorded contact stream wins when there is one …
    let t = &log.tip;
    log.contact = Some(
        sim.touching
            .iter()
            .zip(t)
            .map(|(c, (t, _))| (*t, *c))
            .collect(),
    );
    let run = track_log(&log, &base).unwrap();
    assert!(run.contact_source.contains("\"contact\" stream"));
    // … and without force or contact, geometry decides.
    log.contact = None;
    log.wrench.clear();
    let run = track_log(&log, &base).unwrap();
    assert!(
        run.contact_source.contains("geometry"),
        "{}",
        run.contact_source
    );
    assert!(run.physics.contains("no force direction"));
}

#[test]
fn filtered_force_contact_finds_light_pushes_at_a_real_sensors_noise() {
    use touchtrack_track::pushlog::{contact_counts, ContactCounts, ContactSignal};
    let disc = ObjectOutline::sharp(OutlineBase::Shape(touchtrack_geometry::Shape::Disc {
        radius: 0.05,
    }));
    let (mut today, mut filtered) = (ContactCounts::default(), ContactCounts::default());
    for outline in [square_block(), disc] {
        let mut spec = PushSpec::mit_push_like(outline.clone(), PROBE);
        spec.ft_rate_hz = 100.0;
        spec.ft_sensor = Some([
            touchtrack_sim::push::REAL_FT_NOISE_N,
            touchtrack_sim::push::REAL_FT_DRIFT_N_PER_S,
        ]);
        for seed in 6000..6004 {
            let sim = simulate_push(&spec, seed);
            for (signal, counts) in [
                (ContactSignal::Force, &mut today),
                (ContactSignal::FilteredForce, &mut filtered),
            ] {
                let mut opts = LogTrackOptions::new(outline.clone(), PROBE);
                opts.contact = signal;
                let Ok(run) = track_log(&sim.log, &opts) else {
                    // Today's detector may find no contact at all at this noise.
                    assert_eq!(signal, ContactSignal::Force);
                    continue;
                };
                let first = sim
                    .log
                    .tip
                    .iter()
                    .position(|(t, _)| *t >= run.timeline.times[0])
                    .unwrap();
                let truth = &sim.touching[first..first + run.contact.len()];
                *counts = *counts + contact_counts(&run.timeline.times, &run.contact, truth, 0.025);
            }
        }
    }
    assert!(
        filtered.precision() >= 0.95 && filtered.recall() >= 0.95,
        "filtered: precision {:.3} recall {:.3}",
        filtered.precision(),
        filtered.recall()
    );
    assert!(
        filtered.recall() > today.recall(),
        "{filtered:?} vs {today:?}"
    );
}

#[test]
fn the_fit_loss_scores_rotation_only_where_it_is_observable() {
    use touchtrack_geometry::Shape;
    let disc = ObjectOutline::sharp(OutlineBase::Shape(Shape::Disc { radius: 0.05 }));
    let k = LogMethod::ALL
        .iter()
        .position(|m| *m == LogMethod::Smoothed)
        .unwrap();
    for (outline, observable) in [(disc, false), (square_block(), true)] {
        let sim = simulate_push(&PushSpec::mit_push_like(outline.clone(), PROBE), 4100);
        let run = track_log(&sim.log, &LogTrackOptions::new(outline, PROBE)).unwrap();
        assert_eq!(run.rotation_observable, observable);
        let m = run.metrics[k];
        let scored = m.trans_rmse_mm + if observable { m.rot_rmse_deg } else { 0.0 };
        let loss = touchtrack_track::params::log_loss(std::slice::from_ref(&run));
        assert!(
            (loss - scored.ln()).abs() < 1e-12,
            "{loss} vs {}",
            scored.ln()
        );
        assert!(m.rot_rmse_deg > 0.0);
    }
}
