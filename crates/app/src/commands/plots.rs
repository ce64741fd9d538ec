//! The plots of the reports: plotters on an in-memory bitmap, text in a bundled DejaVu Sans so
//! no system fonts are needed — trajectories, errors over time, final errors, update times, the
//! robustness sweep and a pushing log's overlay — each a PNG in memory.

use anyhow::{anyhow, Context, Result};
use plotters::prelude::*;
use std::sync::Once;
use touchtrack_geometry::{Shape, Vector2};
use touchtrack_track::eval::{quantile, shape_name, Mode, SequenceRun};

/// The outline of `shape` in its own frame (closed polyline).
pub(crate) fn outline(shape: &Shape) -> Vec<Vector2> {
    let h = shape.half_extents();
    match shape {
        Shape::Rect { .. } => vec![
            Vector2::new(h[0], h[1]),
            Vector2::new(-h[0], h[1]),
            Vector2::new(-h[0], -h[1]),
            Vector2::new(h[0], -h[1]),
            Vector2::new(h[0], h[1]),
        ],
        _ => (0..=48)
            .map(|i| {
                let a = i as f64 / 48.0 * std::f64::consts::TAU;
                Vector2::new(h[0] * a.cos(), h[1] * a.sin())
            })
            .collect(),
    }
}

static FONT: Once = Once::new();

fn register_font() {
    FONT.call_once(|| {
        // Only fails on a malformed font, and the bundled one is fixed at build time.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            include_bytes!("../../assets/DejaVuSans.ttf"),
        );
    });
}

fn pe<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("plot: {e}")
}

fn mode_color(m: Mode) -> RGBColor {
    match m {
        Mode::NoTactile => RGBColor(214, 39, 40),
        Mode::Const => RGBColor(255, 127, 14),
        Mode::Learnt => RGBColor(31, 119, 180),
        Mode::Oracle => RGBColor(44, 160, 44),
    }
}

/// A chart of the square `side` × `side` (m) centred on `centre`, with metre axes.
fn square_xy_chart<'a, 'b>(
    area: &'a DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>,
    caption: &str,
    (cx, cy): (f64, f64),
    side: f64,
) -> Result<
    ChartContext<
        'a,
        BitMapBackend<'b>,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
> {
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(28)
        .y_label_area_size(40)
        .build_cartesian_2d(
            (cx - side / 2.0)..(cx + side / 2.0),
            (cy - side / 2.0)..(cy + side / 2.0),
        )
        .map_err(pe)?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .light_line_style(WHITE)
        .draw()
        .map_err(pe)?;
    Ok(chart)
}

/// `[x min, x max, y min, y max]` of `poses`' positions grown by `reach`.
fn extent<'a>(poses: impl Iterator<Item = &'a touchtrack_geometry::Pose2>, reach: f64) -> [f64; 4] {
    let mut b = [f64::MAX, f64::MIN, f64::MAX, f64::MIN];
    for p in poses {
        b = [
            b[0].min(p.x - reach),
            b[1].max(p.x + reach),
            b[2].min(p.y - reach),
            b[3].max(p.y + reach),
        ];
    }
    b
}

/// Renders with plotters into an RGB buffer and encodes it as PNG.
fn render(
    (w, h): (u32, u32),
    draw: impl FnOnce(DrawingArea<BitMapBackend, plotters::coord::Shift>) -> Result<()>,
) -> Result<Vec<u8>> {
    register_font();
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(pe)?;
        draw(root.clone())?;
        root.present().map_err(pe)?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).context("plot buffer size")?;
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .context("encoding a plot")?;
    Ok(png)
}

fn shapes_of(runs: &[SequenceRun]) -> Vec<touchtrack_geometry::ShapeKind> {
    let mut v: Vec<_> = runs.iter().map(|r| r.shape).collect();
    v.sort();
    v.dedup();
    v
}

fn modes_of(runs: &[SequenceRun]) -> Vec<Mode> {
    Mode::ALL
        .into_iter()
        .filter(|m| runs.iter().any(|r| r.mode == *m))
        .collect()
}

/// One panel per shape (its first sequence): the true outline every 50 steps (black), each
/// mode's smoothed estimate (coloured), the measured sensor path (grey).
pub(crate) fn trajectory_plot(runs: &[SequenceRun]) -> Result<Vec<u8>> {
    let shapes = shapes_of(runs);
    let modes = modes_of(runs);
    let panel = 420u32;
    render((panel * shapes.len() as u32, panel + 40), |root| {
        let areas = root.split_evenly((1, shapes.len()));
        for (area, k) in areas.iter().zip(&shapes) {
            let first = runs.iter().find(|r| r.shape == *k).map(|r| r.name.clone());
            let seq: Vec<&SequenceRun> = runs
                .iter()
                .filter(|r| r.shape == *k && Some(&r.name) == first.as_ref())
                .collect();
            let Some(any) = seq.first() else { continue };
            let [x0, x1, y0, y1] = extent(any.truth.iter().chain(&any.sensor), 0.0);
            let side = (x1 - x0).max(y1 - y0) + 2.0 * 0.12;
            let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
            let mut chart = square_xy_chart(
                area,
                &format!("{} — {}", shape_name(*k), any.name),
                (cx, cy),
                side,
            )?;
            let shape_outline = outline(&any.geometry);
            let draw_outline = |p: &touchtrack_geometry::Pose2| -> Vec<(f64, f64)> {
                shape_outline
                    .iter()
                    .map(|v| {
                        let w = p.transform_from(v);
                        (w[0], w[1])
                    })
                    .collect()
            };
            chart
                .draw_series(LineSeries::new(
                    any.sensor.iter().map(|p| (p.x, p.y)),
                    RGBColor(150, 150, 150),
                ))
                .map_err(pe)?
                .label("sensor")
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], RGBColor(150, 150, 150))
                });
            let n = any.truth.len();
            let every: Vec<usize> = (0..n).step_by(50).chain(std::iter::once(n - 1)).collect();
            for &t in &every {
                chart
                    .draw_series(LineSeries::new(
                        draw_outline(&any.truth[t]),
                        BLACK.stroke_width(2),
                    ))
                    .map_err(pe)?;
            }
            chart
                .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
                .map_err(pe)?
                .label("truth")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK));
            for m in &modes {
                let Some(r) = seq.iter().find(|r| r.mode == *m) else {
                    continue;
                };
                let c = mode_color(*m);
                for &t in &every {
                    chart
                        .draw_series(LineSeries::new(draw_outline(&r.estimate[t]), c))
                        .map_err(pe)?;
                }
                chart
                    .draw_series(LineSeries::new(r.estimate.iter().map(|p| (p.x, p.y)), c))
                    .map_err(pe)?
                    .label(m.name())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c));
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 12))
                .draw()
                .map_err(pe)?;
        }
        Ok(())
    })
}

/// The two columns of a shape grid: what and its axis label.
const COLUMNS: [(&str, &str); 2] = [("translation", "RMSE (mm)"), ("rotation", "RMSE (deg)")];

/// An error in the unit of grid column `col`: translation in mm, rotation in degrees.
fn column_value(e: &touchtrack_track::TrajectoryError, col: usize) -> f64 {
    if col == 0 {
        e.trans_euclidean * 1e3
    } else {
        e.rot.to_degrees()
    }
}

/// A grid of charts, one row per shape, two columns (translation, rotation).
fn shape_grid(
    shapes: &[touchtrack_geometry::ShapeKind],
    mut draw: impl FnMut(
        &DrawingArea<BitMapBackend, plotters::coord::Shift>,
        &touchtrack_geometry::ShapeKind,
        usize,
    ) -> Result<()>,
) -> Result<Vec<u8>> {
    render((1000, 300 * shapes.len() as u32), |root| {
        let rows = root.split_evenly((shapes.len(), 2));
        for (si, k) in shapes.iter().enumerate() {
            for col in 0..2 {
                draw(&rows[si * 2 + col], k, col)?;
            }
        }
        Ok(())
    })
}

/// Mean ± std over sequences of the smoothed error after each step, per shape and mode.
pub(crate) fn error_over_time_plot(runs: &[SequenceRun]) -> Result<Vec<u8>> {
    let shapes = shapes_of(runs);
    let modes = modes_of(runs);
    shape_grid(&shapes, |area, k, col| {
        let mut curves = Vec::new();
        let mut ymax: f64 = 1e-9;
        let mut steps = 0;
        for m in &modes {
            let rs: Vec<&SequenceRun> = runs
                .iter()
                .filter(|r| r.shape == *k && r.mode == *m)
                .collect();
            let n = rs.iter().map(|r| r.smoothed_error.len()).min().unwrap_or(0);
            steps = steps.max(n);
            let mut mean = Vec::with_capacity(n);
            let mut std = Vec::with_capacity(n);
            for t in 0..n {
                let v: Vec<f64> = rs
                    .iter()
                    .map(|r| column_value(&r.smoothed_error[t], col))
                    .collect();
                let mu = v.iter().sum::<f64>() / v.len() as f64;
                let sd = (v.iter().map(|x| (x - mu).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
                ymax = ymax.max(mu + sd);
                mean.push(mu);
                std.push(sd);
            }
            curves.push((*m, mean, std));
        }
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!("{} — smoothed {} error", shape_name(*k), COLUMNS[col].0),
                ("sans-serif", 15),
            )
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(48)
            .build_cartesian_2d(0f64..steps.max(1) as f64, 0f64..ymax * 1.05)
            .map_err(pe)?;
        chart
            .configure_mesh()
            .x_desc("step")
            .y_desc(COLUMNS[col].1)
            .draw()
            .map_err(pe)?;
        for (m, mean, std) in &curves {
            let c = mode_color(*m);
            let band: Vec<(f64, f64)> = (0..mean.len())
                .map(|t| (t as f64, mean[t] + std[t]))
                .chain(
                    (0..mean.len())
                        .rev()
                        .map(|t| (t as f64, (mean[t] - std[t]).max(0.0))),
                )
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(band, c.mix(0.15))))
                .map_err(pe)?;
            chart
                .draw_series(LineSeries::new(
                    mean.iter().enumerate().map(|(t, v)| (t as f64, *v)),
                    c.stroke_width(2),
                ))
                .map_err(pe)?
                .label(m.name())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 12))
            .draw()
            .map_err(pe)?;
        Ok(())
    })
}

/// Box plots (whiskers min–max, box IQR, median line) of final smoothed errors, all sequences.
pub(crate) fn final_error_plot(runs: &[SequenceRun]) -> Result<Vec<u8>> {
    let shapes = shapes_of(runs);
    let modes = modes_of(runs);
    shape_grid(&shapes, |area, k, col| {
        let data: Vec<(Mode, Vec<f64>)> = modes
            .iter()
            .map(|m| {
                let v = runs
                    .iter()
                    .filter(|r| r.shape == *k && r.mode == *m)
                    .map(|r| column_value(&r.final_smoothed(), col))
                    .collect();
                (*m, v)
            })
            .collect();
        let ymax = data
            .iter()
            .flat_map(|(_, v)| v.iter().copied())
            .fold(1e-9, f64::max);
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!(
                    "{} — final smoothed {} (all sequences)",
                    shape_name(*k),
                    COLUMNS[col].0
                ),
                ("sans-serif", 15),
            )
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(48)
            .build_cartesian_2d(-0.5f64..modes.len() as f64 - 0.5, 0f64..ymax * 1.08)
            .map_err(pe)?;
        let names: Vec<&str> = modes.iter().map(|m| m.name()).collect();
        chart
            .configure_mesh()
            .x_labels(modes.len())
            .x_label_formatter(&|x| {
                let i = x.round();
                if (x - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < names.len() {
                    names[i as usize].to_string()
                } else {
                    String::new()
                }
            })
            .y_desc(COLUMNS[col].1)
            .disable_x_mesh()
            .draw()
            .map_err(pe)?;
        for (i, (m, v)) in data.iter().enumerate() {
            if v.is_empty() {
                continue;
            }
            let c = mode_color(*m);
            let x = i as f64;
            let (lo, q1, med, q3, hi) = (
                quantile(v, 0.0),
                quantile(v, 0.25),
                quantile(v, 0.5),
                quantile(v, 0.75),
                quantile(v, 1.0),
            );
            chart
                .draw_series([
                    Rectangle::new([(x - 0.25, q1), (x + 0.25, q3)], c.mix(0.3).filled()),
                    Rectangle::new([(x - 0.25, q1), (x + 0.25, q3)], c.stroke_width(2)),
                ])
                .map_err(pe)?;
            chart
                .draw_series([
                    PathElement::new(
                        vec![(x - 0.25, med), (x + 0.25, med)],
                        BLACK.stroke_width(2),
                    ),
                    PathElement::new(vec![(x, q3), (x, hi)], c.stroke_width(1)),
                    PathElement::new(vec![(x, q1), (x, lo)], c.stroke_width(1)),
                    PathElement::new(vec![(x - 0.1, hi), (x + 0.1, hi)], c.stroke_width(1)),
                    PathElement::new(vec![(x - 0.1, lo), (x + 0.1, lo)], c.stroke_width(1)),
                ])
                .map_err(pe)?;
            chart
                .draw_series(v.iter().map(|y| Circle::new((x + 0.32, *y), 2, c.filled())))
                .map_err(pe)?;
        }
        Ok(())
    })
}

/// Update time per step: median and maximum over runs (log scale).
pub(crate) fn runtime_plot(runs: &[SequenceRun]) -> Result<Vec<u8>> {
    let n = runs.iter().map(|r| r.update_ms.len()).max().unwrap_or(0);
    let mut med = Vec::with_capacity(n);
    let mut max = Vec::with_capacity(n);
    for t in 0..n {
        let v: Vec<f64> = runs
            .iter()
            .filter_map(|r| r.update_ms.get(t).copied())
            .collect();
        med.push(quantile(&v, 0.5).max(1e-4));
        max.push(v.iter().copied().fold(1e-4, f64::max));
    }
    let ymax = max.iter().copied().fold(1e-3, f64::max) * 1.5;
    let ymin = med.iter().copied().fold(f64::MAX, f64::min).max(1e-4) * 0.7;
    render((1000, 320), |root| {
        let mut chart = ChartBuilder::on(&root)
            .caption("update time per step (all runs)", ("sans-serif", 15))
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(56)
            .build_cartesian_2d(0f64..n.max(1) as f64, (ymin..ymax).log_scale())
            .map_err(pe)?;
        chart
            .configure_mesh()
            .x_desc("step")
            .y_desc("ms")
            .draw()
            .map_err(pe)?;
        let blue = RGBColor(31, 119, 180);
        let red = RGBColor(214, 39, 40);
        chart
            .draw_series(LineSeries::new(
                med.iter().enumerate().map(|(t, v)| (t as f64, *v)),
                blue.stroke_width(2),
            ))
            .map_err(pe)?
            .label("median over runs")
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], blue));
        chart
            .draw_series(LineSeries::new(
                max.iter().enumerate().map(|(t, v)| (t as f64, *v)),
                red,
            ))
            .map_err(pe)?
            .label("max over runs")
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], red));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 12))
            .draw()
            .map_err(pe)?;
        Ok(())
    })
}

/// The robustness sweep's plot: final smoothed translation error (median, IQR bars) against
/// the world level, per mode; one panel per shape, one row per horizon (log scale).
pub fn robustness_plot(table: &[crate::commands::robustness::RobustnessPoint]) -> Result<Vec<u8>> {
    let mut horizons: Vec<(String, usize)> = Vec::new();
    let mut shapes: Vec<String> = Vec::new();
    for p in table {
        if !horizons.iter().any(|h| h.0 == p.horizon) {
            horizons.push((p.horizon.clone(), p.steps));
        }
        if !shapes.contains(&p.shape) {
            shapes.push(p.shape.clone());
        }
    }
    let (rows, cols) = (horizons.len().max(1), shapes.len().max(1));
    render((420 * cols as u32, 330 * rows as u32), |root| {
        let areas = root.split_evenly((rows, cols));
        for (r, (horizon, steps)) in horizons.iter().enumerate() {
            for (c, shape) in shapes.iter().enumerate() {
                let pts: Vec<_> = table
                    .iter()
                    .filter(|p| &p.horizon == horizon && &p.shape == shape)
                    .collect();
                let lo = pts
                    .iter()
                    .map(|p| p.trans_mm[1])
                    .fold(f64::INFINITY, f64::min)
                    .max(1e-2);
                let hi = pts.iter().map(|p| p.trans_mm[2]).fold(1e-1, f64::max);
                let mut chart = ChartBuilder::on(&areas[r * cols + c])
                    .caption(
                        format!("{shape}, {horizon} ({steps} steps)"),
                        ("sans-serif", 15),
                    )
                    .margin(8)
                    .x_label_area_size(30)
                    .y_label_area_size(52)
                    .build_cartesian_2d(-0.05f64..1.05f64, (lo * 0.8..hi * 1.25).log_scale())
                    .map_err(pe)?;
                chart
                    .configure_mesh()
                    .max_light_lines(0)
                    .y_labels(8)
                    .y_label_formatter(&|v| {
                        format!("{v:.3}")
                            .trim_end_matches('0')
                            .trim_end_matches('.')
                            .to_string()
                    })
                    .x_desc("world level (0 ideal, 0.5 realistic, 1 hard)")
                    .y_desc("final smoothed error (mm)")
                    .draw()
                    .map_err(pe)?;
                for m in Mode::ALL {
                    let mut line: Vec<_> = pts.iter().filter(|p| p.mode == m.name()).collect();
                    line.sort_by(|a, b| a.level.total_cmp(&b.level));
                    if line.is_empty() {
                        continue;
                    }
                    let color = mode_color(m);
                    chart
                        .draw_series(LineSeries::new(
                            line.iter().map(|p| (p.level, p.trans_mm[0].max(lo))),
                            color.stroke_width(2),
                        ))
                        .map_err(pe)?
                        .label(m.name())
                        .legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(2))
                        });
                    chart
                        .draw_series(line.iter().map(|p| {
                            PathElement::new(
                                vec![
                                    (p.level, p.trans_mm[1].max(lo)),
                                    (p.level, p.trans_mm[2].max(lo)),
                                ],
                                color.stroke_width(1),
                            )
                        }))
                        .map_err(pe)?;
                }
                chart
                    .configure_series_labels()
                    .background_style(WHITE.mix(0.8))
                    .border_style(BLACK)
                    .draw()
                    .map_err(pe)?;
            }
        }
        Ok(())
    })
}

/// A pushing log's overlay: the object outline from motion capture (grey) and as estimated
/// (blue) every half second, the open-loop rollout's final outline (orange), and the probe's
/// path (black; thick in contact).
pub fn push_overlay_plot(
    outline: &touchtrack_geometry::ObjectOutline,
    run: &touchtrack_track::pushlog::LogRun,
    name: &str,
) -> Result<Vec<u8>> {
    use touchtrack_track::pushlog::outline_at;
    let tl = &run.timeline;
    let smoothed = &run.trajectories[1];
    let open_loop = &run.trajectories[2];
    let reach = outline.half_extents().norm();
    let poses = tl
        .tip
        .iter()
        .chain(tl.truth.iter().flatten())
        .chain(smoothed);
    let [x0, x1, y0, y1] = extent(poses, reach);
    let side = (x1 - x0).max(y1 - y0) * 1.05;
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let every = ((0.5 * run.rate_hz.max(1.0)) as usize).max(1);
    render((640, 680), |root| {
        let mut chart = square_xy_chart(
            &root,
            &format!("{name}: motion capture (grey), estimate (blue)"),
            (cx, cy),
            side,
        )?;
        let closed = |p: &touchtrack_geometry::Pose2| -> Vec<(f64, f64)> {
            let mut v: Vec<(f64, f64)> = outline_at(outline, p, 96)
                .iter()
                .map(|q| (q[0], q[1]))
                .collect();
            if let Some(first) = v.first().copied() {
                v.push(first);
            }
            v
        };
        let last = tl.times.len().saturating_sub(1);
        for k in (0..tl.times.len())
            .step_by(every)
            .chain(std::iter::once(last))
        {
            if let Some(t) = tl.truth[k] {
                chart
                    .draw_series(LineSeries::new(
                        closed(&t),
                        RGBColor(150, 150, 150).stroke_width(2),
                    ))
                    .map_err(pe)?;
            }
            chart
                .draw_series(LineSeries::new(
                    closed(&smoothed[k]),
                    RGBColor(31, 119, 180),
                ))
                .map_err(pe)?;
        }
        chart
            .draw_series(LineSeries::new(
                closed(&open_loop[last]),
                RGBColor(255, 127, 14),
            ))
            .map_err(pe)?
            .label("open-loop (final)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], RGBColor(255, 127, 14)));
        let path: Vec<(f64, f64)> = tl.tip.iter().map(|p| (p.x, p.y)).collect();
        chart
            .draw_series(LineSeries::new(path, BLACK))
            .map_err(pe)?
            .label("probe path")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK));
        let touching = tl
            .tip
            .iter()
            .zip(&run.contact)
            .filter(|(_, c)| **c)
            .map(|(p, _)| Circle::new((p.x, p.y), 1, BLACK.filled()));
        chart.draw_series(touching).map_err(pe)?;
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(pe)?;
        Ok(())
    })
}

/// The reliability diagram of the tactile model's σ: one panel per component `[tx, ty, θ]`,
/// the observed fraction of errors inside each central Gaussian interval against the expected
/// fraction, one line per shape; the diagonal is perfect calibration.
pub(crate) fn reliability_plot(
    calibration: &std::collections::BTreeMap<String, touchtrack_learn::calibration::Calibration>,
) -> Result<Vec<u8>> {
    let shapes: Vec<(&String, &touchtrack_learn::calibration::Calibration)> = calibration
        .iter()
        .filter(|(k, _)| !k.starts_with("class:"))
        .collect();
    let colors = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(0, 0, 0),
    ];
    let panel = 340u32;
    render((panel * 3, panel + 20), |root| {
        let areas = root.split_evenly((1, 3));
        for (k, (area, name)) in areas.iter().zip(["tx", "ty", "θ"]).enumerate() {
            let mut chart = ChartBuilder::on(area)
                .caption(
                    format!("{name}: observed vs expected coverage"),
                    ("sans-serif", 15),
                )
                .margin(8)
                .x_label_area_size(28)
                .y_label_area_size(36)
                .build_cartesian_2d(0.0..1.0f64, 0.0..1.0f64)
                .map_err(pe)?;
            chart
                .configure_mesh()
                .x_desc("expected")
                .y_desc("observed")
                .light_line_style(WHITE)
                .draw()
                .map_err(pe)?;
            chart
                .draw_series(LineSeries::new([(0.0, 0.0), (1.0, 1.0)], BLACK.mix(0.3)))
                .map_err(pe)?;
            for ((shape, c), color) in shapes.iter().zip(colors.iter().cycle()) {
                let points: Vec<(f64, f64)> = c
                    .reliability
                    .iter()
                    .map(|p| (p.expected, p.observed[k]))
                    .collect();
                chart
                    .draw_series(LineSeries::new(points, color.stroke_width(2)))
                    .map_err(pe)?
                    .label(shape.as_str())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(2))
                    });
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::LowerRight)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK.mix(0.3))
                .draw()
                .map_err(pe)?;
        }
        Ok(())
    })
}

/// The per-frame wall time of a contact frame, image to pose, stacked by stage (medians over
/// contact frames), one bar per shape and one for all.
pub(crate) fn frame_stages_plot(
    all: &touchtrack_track::eval::FrameFigures,
    by_shape: &std::collections::BTreeMap<String, touchtrack_track::eval::FrameFigures>,
) -> Result<Vec<u8>> {
    const STAGES: [(&str, &str, RGBColor); 6] = [
        ("contact", "contact detection", RGBColor(148, 103, 189)),
        ("features", "features", RGBColor(255, 127, 14)),
        ("factors", "network + factors", RGBColor(44, 160, 44)),
        ("shadow", "consistency check", RGBColor(140, 86, 75)),
        ("update", "iSAM2 update", RGBColor(31, 119, 180)),
        ("finish", "estimate", RGBColor(127, 127, 127)),
    ];
    let bars: Vec<(&str, &touchtrack_track::eval::FrameFigures)> = by_shape
        .iter()
        .map(|(k, f)| (k.as_str(), f))
        .chain([("all", all)])
        .collect();
    let stage = |f: &touchtrack_track::eval::FrameFigures, k: &str| {
        f.stages_ms_contact.get(k).map_or(0.0, |v| v[0])
    };
    let top = bars
        .iter()
        .map(|(_, f)| STAGES.iter().map(|(k, _, _)| stage(f, k)).sum::<f64>())
        .fold(1e-3, f64::max)
        * 2.0;
    render((720, 340), |root| {
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "contact frame, image to pose: median ms by stage",
                ("sans-serif", 15),
            )
            .margin(10)
            .x_label_area_size(28)
            .y_label_area_size(52)
            .build_cartesian_2d(0f64..bars.len() as f64, 0f64..top)
            .map_err(pe)?;
        let names: Vec<String> = bars.iter().map(|(k, _)| k.to_string()).collect();
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(bars.len() * 2 + 1)
            .x_label_formatter(&|x| {
                let i = x.floor() as usize;
                match (x - x.floor() - 0.5).abs() < 0.01 && i < names.len() {
                    true => names[i].clone(),
                    false => String::new(),
                }
            })
            .y_desc("ms")
            .draw()
            .map_err(pe)?;
        for (k, label, colour) in STAGES {
            let rects = bars.iter().enumerate().map(|(i, (_, f))| {
                let below: f64 = STAGES
                    .iter()
                    .take_while(|(s, _, _)| *s != k)
                    .map(|(s, _, _)| stage(f, s))
                    .sum();
                let x = i as f64;
                Rectangle::new(
                    [(x + 0.2, below), (x + 0.8, below + stage(f, k))],
                    colour.filled(),
                )
            });
            chart
                .draw_series(rects)
                .map_err(pe)?
                .label(label)
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 12, y + 5)], colour.filled())
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 12))
            .draw()
            .map_err(pe)?;
        Ok(())
    })
}
