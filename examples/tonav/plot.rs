//! `--plot DIR`: PNG plots of one simulated run with plotters.
//!
//! Text needs a TrueType font: `TONAV_PLOT_FONT`, else DejaVu Sans from the usual
//! system folders; without one the plots are drawn without labels.

use std::path::Path;

use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use tonav::control::AamMode;
use tonav::mission::Stage;
use tonav::mission::sim::SimRun;

type PlotResult = Result<(), Box<dyn std::error::Error>>;

const FONT_PATHS: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
];

/// Registers a font for the plots' text; `false` if none was found.
pub(crate) fn init_font() -> bool {
    let candidates = std::env::var("TONAV_PLOT_FONT")
        .ok()
        .into_iter()
        .chain(FONT_PATHS.iter().map(|s| (*s).to_owned()));
    for path in candidates {
        if let Ok(bytes) = std::fs::read(&path) {
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                return true;
            }
        }
    }
    false
}

type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Draws `points` as a line in `style`, with a legend entry if `label` is given.
fn line<'a, 'b: 'a>(
    chart: &mut Chart<'a, 'b>,
    points: Vec<(f64, f64)>,
    style: impl Into<ShapeStyle>,
    label: Option<&str>,
) -> PlotResult {
    let style = style.into();
    let series = chart.draw_series(LineSeries::new(points, style))?;
    if let Some(label) = label {
        let colour = style.color;
        series
            .label(label)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], colour));
    }
    Ok(())
}

/// Draws the legend box of the series labelled so far.
fn legend_box<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>) -> PlotResult {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-3);
    (lo - pad, hi + pad)
}

/// Writes `<task>_path.png`, `<task>_errors.png`, `<task>_target.png` and
/// `<task>_joints.png` into `dir`.
pub(crate) fn plot_run(run: &SimRun, dir: &Path, text: bool) -> PlotResult {
    std::fs::create_dir_all(dir)?;
    let name = run.report.task.clone();
    path_plot(run, &dir.join(format!("{name}_path.png")), text)?;
    errors_plot(run, &dir.join(format!("{name}_errors.png")), text)?;
    target_plot(run, &dir.join(format!("{name}_target.png")), text)?;
    joints_plot(run, &dir.join(format!("{name}_joints.png")), text)?;
    Ok(())
}

fn path_plot(run: &SimRun, file: &Path, text: bool) -> PlotResult {
    let root = BitMapBackend::new(file, (800, 700)).into_drawing_area();
    root.fill(&WHITE)?;
    let s = &run.scenario;
    let ready = s.manipulation.ready_pose;
    let target = s.task.pose;
    let true_xy: Vec<(f64, f64)> = run
        .trace
        .iter()
        .map(|t| (t.true_xy_yaw.0, t.true_xy_yaw.1))
        .collect();
    let odom_xy: Vec<(f64, f64)> = run
        .trace
        .iter()
        .map(|t| (t.record.odometry_xy_yaw.0, t.record.odometry_xy_yaw.1))
        .collect();
    let xs = true_xy
        .iter()
        .chain(&odom_xy)
        .map(|p| p.0)
        .chain([ready.x_m, target.x_m]);
    let ys = true_xy
        .iter()
        .chain(&odom_xy)
        .map(|p| p.1)
        .chain([ready.y_m, target.y_m]);
    let (x0, x1) = range(xs);
    let (y0, y1) = range(ys);
    let mut b = ChartBuilder::on(&root);
    b.margin(15);
    if text {
        b.caption(
            format!("{}: base path (world frame, m)", run.report.task),
            ("sans-serif", 22),
        )
        .x_label_area_size(35)
        .y_label_area_size(45);
    }
    let mut chart = b.build_cartesian_2d(x0..x1, y0..y1)?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc("x (m)").y_desc("y (m)");
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw()?;
    line(
        &mut chart,
        true_xy,
        BLUE.stroke_width(2),
        text.then_some("true base path"),
    )?;
    line(
        &mut chart,
        odom_xy,
        RED.stroke_width(1),
        text.then_some("odometry"),
    )?;
    let arrow =
        |x: f64, y: f64, yaw: f64, len: f64| [(x, y), (x + len * yaw.cos(), y + len * yaw.sin())];
    let a = chart.draw_series([Circle::new((ready.x_m, ready.y_m), 6, GREEN.filled())])?;
    if text {
        a.label("manipulation-ready pose")
            .legend(|(x, y)| Circle::new((x + 10, y), 5, GREEN.filled()));
    }
    chart.draw_series([PathElement::new(
        arrow(ready.x_m, ready.y_m, ready.yaw_rad, 0.3),
        GREEN.stroke_width(3),
    )])?;
    let a = chart.draw_series([TriangleMarker::new(
        (target.x_m, target.y_m),
        8,
        BLACK.filled(),
    )])?;
    if text {
        a.label("target (task object front)")
            .legend(|(x, y)| TriangleMarker::new((x + 10, y), 5, BLACK.filled()));
    }
    if let Some(last) = run.trace.last() {
        let (x, y, yaw) = last.true_xy_yaw;
        chart.draw_series([PathElement::new(
            arrow(x, y, yaw, 0.3),
            BLUE.stroke_width(3),
        )])?;
    }
    if text {
        legend_box(&mut chart)?;
    }
    root.present()?;
    Ok(())
}

fn mode_level(m: Option<AamMode>) -> Option<f64> {
    Some(match m? {
        AamMode::Align => 1.0,
        AamMode::Approach => 2.0,
        AamMode::Ready => 3.0,
        AamMode::SafeStop(_) => 0.0,
    })
}

fn errors_plot(run: &SimRun, file: &Path, text: bool) -> PlotResult {
    let root = BitMapBackend::new(file, (900, 700)).into_drawing_area();
    root.fill(&WHITE)?;
    let app: Vec<_> = run
        .trace
        .iter()
        .filter(|t| t.record.stage == Stage::Approach)
        .collect();
    let (t0, t1) = range(app.iter().map(|t| t.record.t_s));
    let (top, bottom) = root.split_vertically(460);
    let eu: Vec<(f64, f64)> = app
        .iter()
        .filter_map(|t| Some((t.record.t_s, t.record.e_u?)))
        .collect();
    let ed: Vec<(f64, f64)> = app
        .iter()
        .filter_map(|t| Some((t.record.t_s, t.record.e_d_m?)))
        .collect();
    let (lo, hi) = range(eu.iter().chain(&ed).map(|p| p.1));
    let mut b = ChartBuilder::on(&top);
    b.margin(15);
    if text {
        b.caption(
            format!("{}: approach errors", run.report.task),
            ("sans-serif", 22),
        )
        .x_label_area_size(30)
        .y_label_area_size(50);
    }
    let mut chart = b.build_cartesian_2d(t0..t1, lo..hi)?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.y_desc("e_u (1), e_d (m)");
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw()?;
    line(&mut chart, eu, BLUE, text.then_some("e_u"))?;
    line(&mut chart, ed, RED, text.then_some("e_d (m)"))?;
    if text {
        legend_box(&mut chart)?;
    }
    let mode: Vec<(f64, f64)> = app
        .iter()
        .filter_map(|t| Some((t.record.t_s, mode_level(t.record.mode)?)))
        .collect();
    let mut b = ChartBuilder::on(&bottom);
    b.margin(15);
    if text {
        b.x_label_area_size(30).y_label_area_size(50);
    }
    let mut chart = b.build_cartesian_2d(t0..t1, -0.5..3.5)?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc("t (s)")
            .y_desc("mode")
            .y_labels(4)
            .y_label_formatter(&|v: &f64| match v.round() as i64 {
                0 => "SafeStop".into(),
                1 => "Align".into(),
                2 => "Approach".into(),
                3 => "Ready".into(),
                _ => String::new(),
            });
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw()?;
    chart.draw_series(LineSeries::new(mode, BLACK.stroke_width(2)))?;
    root.present()?;
    Ok(())
}

fn target_plot(run: &SimRun, file: &Path, text: bool) -> PlotResult {
    let root = BitMapBackend::new(file, (900, 700)).into_drawing_area();
    root.fill(&WHITE)?;
    let nav: Vec<_> = run
        .trace
        .iter()
        .filter(|t| t.record.stage != Stage::Manipulation)
        .collect();
    let (t0, t1) = range(nav.iter().map(|t| t.record.t_s));
    let panels = root.split_evenly((2, 1));
    for (k, (panel, axis)) in panels.iter().zip(["x (right)", "z (depth)"]).enumerate() {
        let i = if k == 0 { 0 } else { 2 };
        let filt: Vec<(f64, f64)> = nav
            .iter()
            .filter_map(|t| Some((t.record.t_s, t.record.target_camera_m?[i])))
            .collect();
        let truth: Vec<(f64, f64)> = nav
            .iter()
            .filter(|t| t.record.target_camera_m.is_some())
            .filter_map(|t| Some((t.record.t_s, t.true_target_camera_m?[i])))
            .collect();
        let meas: Vec<(f64, f64)> = nav
            .iter()
            .filter_map(|t| Some((t.record.t_s, t.record.fused?.1[i])))
            .collect();
        let (lo, hi) = range(filt.iter().chain(&meas).map(|p| p.1));
        let mut b = ChartBuilder::on(panel);
        b.margin(12);
        if text {
            if k == 0 {
                b.caption(
                    format!("{}: target in the camera frame (filtered vs true; dots: measurements at arrival)", run.report.task),
                    ("sans-serif", 18),
                );
            }
            b.x_label_area_size(30).y_label_area_size(50);
        }
        let mut chart = b.build_cartesian_2d(t0..t1, lo..hi)?;
        let mut mesh = chart.configure_mesh();
        if text {
            mesh.x_desc("t (s)").y_desc(format!("{axis} (m)"));
        } else {
            mesh.x_labels(0).y_labels(0);
        }
        mesh.draw()?;
        line(
            &mut chart,
            truth,
            GREEN.stroke_width(2),
            text.then_some("true (body origin)"),
        )?;
        line(&mut chart, filt, BLUE, text.then_some("filtered"))?;
        let a = chart.draw_series(meas.iter().map(|p| Circle::new(*p, 2, RED.filled())))?;
        if text {
            a.label("measurement (capture frame) at arrival")
                .legend(|(x, y)| Circle::new((x + 10, y), 3, RED.filled()));
            legend_box(&mut chart)?;
        }
    }
    root.present()?;
    Ok(())
}

fn joints_plot(run: &SimRun, file: &Path, text: bool) -> PlotResult {
    let root = BitMapBackend::new(file, (900, 800)).into_drawing_area();
    root.fill(&WHITE)?;
    let man: Vec<_> = run
        .trace
        .iter()
        .filter(|t| t.record.q_rad.is_some())
        .collect();
    let (t0, t1) = range(man.iter().map(|t| t.record.t_s));
    let panels = root.split_evenly((3, 1));
    for (j, panel) in panels.iter().enumerate() {
        let q: Vec<(f64, f64)> = man
            .iter()
            .filter_map(|t| Some((t.record.t_s, t.record.q_rad?[j])))
            .collect();
        let r: Vec<(f64, f64)> = man
            .iter()
            .filter_map(|t| Some((t.record.t_s, t.record.q_ref_rad?[j])))
            .collect();
        let (lo, hi) = range(q.iter().chain(&r).map(|p| p.1));
        let mut b = ChartBuilder::on(panel);
        b.margin(10);
        if text {
            if j == 0 {
                b.caption(
                    format!("{}: joints 1-3 (reference vs measured)", run.report.task),
                    ("sans-serif", 18),
                );
            }
            b.x_label_area_size(25).y_label_area_size(50);
        }
        let mut chart = b.build_cartesian_2d(t0..t1, lo..hi)?;
        let mut mesh = chart.configure_mesh();
        if text {
            mesh.y_desc(format!("q{} (rad)", j + 1));
        } else {
            mesh.x_labels(0).y_labels(0);
        }
        mesh.draw()?;
        line(&mut chart, r, RED, text.then_some("q_ref"))?;
        line(&mut chart, q, BLUE, text.then_some("q"))?;
        if text {
            legend_box(&mut chart)?;
        }
    }
    root.present()?;
    Ok(())
}

/// One labelled joint trajectory for [`joints_comparison`]: `(t_s, [q1, q2, q3])`.
pub(crate) type JointSeries = (String, Vec<(f64, [f64; 3])>);

/// Joints 1-3 of several runs over time, one colour per run (the paper's Fig. 8).
pub(crate) fn joints_comparison(
    series: &[JointSeries],
    title: &str,
    file: &Path,
    text: bool,
) -> PlotResult {
    const COLOURS: [RGBColor; 4] = [RED, BLUE, RGBColor(0, 140, 0), RGBColor(200, 120, 0)];
    let root = BitMapBackend::new(file, (900, 800)).into_drawing_area();
    root.fill(&WHITE)?;
    let (t0, t1) = range(series.iter().flat_map(|(_, s)| s.iter().map(|p| p.0)));
    for (j, panel) in root.split_evenly((3, 1)).iter().enumerate() {
        let (lo, hi) = range(
            series
                .iter()
                .flat_map(|(_, s)| s.iter().map(move |p| p.1[j])),
        );
        let mut b = ChartBuilder::on(panel);
        b.margin(10);
        if text {
            if j == 0 {
                b.caption(title, ("sans-serif", 18));
            }
            b.x_label_area_size(25).y_label_area_size(50);
        }
        let mut chart = b.build_cartesian_2d(t0..t1, lo..hi)?;
        let mut mesh = chart.configure_mesh();
        if text {
            mesh.y_desc(format!("q{} (rad)", j + 1)).x_desc("t (s)");
        } else {
            mesh.x_labels(0).y_labels(0);
        }
        mesh.draw()?;
        for (i, (label, points)) in series.iter().enumerate() {
            let colour = COLOURS[i % COLOURS.len()];
            let p = points.iter().map(|(t, q)| (*t, q[j])).collect();
            line(
                &mut chart,
                p,
                colour,
                (text && j == 0).then_some(label.as_str()),
            )?;
        }
        if text && j == 0 {
            legend_box(&mut chart)?;
        }
    }
    root.present()?;
    Ok(())
}
