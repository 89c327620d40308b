//! Figures of `exo-lab report`, drawn with plotters as SVG and PNG: the
//! time course of one run per controller (the paper's Figs. 3–5: torques,
//! velocities, command, mode sequence) and the per-phase bars of Table II.

use crate::simulate::ControllerReport;
use exo_sim::experiment::Sample;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::error::Error;
use std::path::Path;

type Result<T> = std::result::Result<T, Box<dyn Error>>;

/// Where the text font comes from: plotters draws text with ab_glyph and
/// needs a TrueType file (Debian: fonts-dejavu-core, installed by scripts/setup.sh).
const FONT_CANDIDATES: [&str; 3] =
    ["/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf", "/usr/share/fonts/dejavu/DejaVuSans.ttf", "/usr/share/fonts/TTF/DejaVuSans.ttf"];

/// Register the font once; a clear error when none is installed.
pub fn load_font() -> Result<()> {
    static DONE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    if *DONE.get_or_init(|| {
        FONT_CANDIDATES.iter().any(|p| {
            std::fs::read(p).is_ok_and(|bytes| {
                plotters::style::register_font("sans-serif", FontStyle::Normal, Box::leak(bytes.into_boxed_slice())).is_ok()
            })
        })
    }) {
        Ok(())
    } else {
        Err(format!("no font for the plots: install fonts-dejavu-core (looked for {})", FONT_CANDIDATES.join(", ")).into())
    }
}

const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(127, 127, 127),
];

fn range(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !(lo < hi) {
        return (lo.min(0.0) - 1.0)..(hi.max(0.0) + 1.0);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad)..(hi + pad)
}

type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The legend box every figure uses.
fn draw_legend<'a, DB: DrawingBackend + 'a>(chart: &mut Chart<'a, DB>) -> Result<()>
where
    DB::ErrorType: 'static,
{
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

type Series<'a> = (&'a str, &'a dyn Fn(&Sample) -> f64);
/// A curve of one run: its label, the run's samples, what is drawn of each.
type Curve<'a> = (&'a str, &'a [Sample], &'a dyn Fn(&Sample) -> f64);

fn panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, samples: &[Sample], title: &str, unit: &str, series: &[Series]) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let runs: Vec<Curve> = series.iter().map(|(l, f)| (*l, samples, *f)).collect();
    marked_panel(area, &runs, title, unit, &[])
}

/// A time (transition) marked on a panel: a dashed vertical line and its label.
pub type Mark<'a> = (f64, &'a str);

/// Curves of possibly different runs on one time axis, with marks.
fn marked_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, runs: &[Curve], title: &str, unit: &str, marks: &[Mark]) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let t = range(runs.iter().flat_map(|(_, s, _)| s.iter().map(|x| x.t)));
    let y = range(runs.iter().flat_map(|(_, s, f)| s.iter().map(f)));
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 16))
        .margin(6)
        .x_label_area_size(28)
        .y_label_area_size(56)
        .build_cartesian_2d(t, y)?;
    chart.configure_mesh().x_desc("t [s]").y_desc(unit).light_line_style(WHITE.mix(0.0)).draw()?;
    let (t_span, y_span) = (chart.x_range(), chart.y_range());
    for &(at, label) in marks.iter().filter(|m| t_span.contains(&m.0)) {
        let grey = RGBColor(120, 120, 120);
        chart.draw_series(DashedLineSeries::new([(at, y_span.start), (at, y_span.end)], 4, 3, grey.stroke_width(1)))?;
        chart.draw_series(std::iter::once(Text::new(label.to_string(), (at, y_span.end), ("sans-serif", 11).into_font().color(&grey))))?;
    }
    for (i, (label, samples, f)) in runs.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        chart
            .draw_series(LineSeries::new(samples.iter().map(|s| (s.t, f(s))), colour.stroke_width(1)))?
            .label(*label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2)));
    }
    draw_legend(&mut chart)?;
    Ok(())
}

/// A scenario's time course: τ_i of every run given (the first is the one
/// whose knee, learnt terms and modes are shown below), the transitions marked.
fn scenario_timeline<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    runs: &[(&str, &[Sample])],
    marks: &[Mark],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let areas = root.split_evenly((4, 1));
    let tau_i = |s: &Sample| s.tau_i;
    let by_run: Vec<Curve> = runs.iter().map(|(n, s)| (*n, *s, &tau_i as &dyn Fn(&Sample) -> f64)).collect();
    marked_panel(&areas[0], &by_run, &format!("{title}: interaction torque τ_i"), "Nm", marks)?;
    let (name, first) = runs[0];
    let (phi_h, phi_r) = (|s: &Sample| s.phi_h, |s: &Sample| s.phi_r);
    marked_panel(
        &areas[1],
        &[("wearer's knee φ_h", first, &phi_h), ("robot's link φ_r", first, &phi_r)],
        &format!("{name}: knee"),
        "rad",
        marks,
    )?;
    let (predicted, repetitive) = (|s: &Sample| s.tau_r_predicted, |s: &Sample| s.tau_r_repetitive);
    marked_panel(
        &areas[2],
        &[("gait predictor's feed-forward", first, &predicted), ("repetitive correction", first, &repetitive)],
        &format!("{name}: the learnt terms of τ_r desired"),
        "Nm",
        marks,
    )?;
    let (true_mode, used) = (|s: &Sample| s.true_mode as f64, |s: &Sample| s.mode as f64 + 0.1);
    marked_panel(
        &areas[3],
        &[("true", first, &true_mode), ("used by the controller", first, &used)],
        &format!("{name}: Markov mode (0 = LR … 4 = TSW; standing is 1)"),
        "mode",
        marks,
    )?;
    root.present()?;
    Ok(())
}

/// A scenario's time course as `stem.svg` and `stem.png` (see [`scenario_timeline`]).
pub fn write_scenario_timeline(dir: &Path, stem: &str, title: &str, runs: &[(&str, &[Sample])], marks: &[Mark]) -> Result<()> {
    load_font()?;
    scenario_timeline(SVGBackend::new(&dir.join(format!("{stem}.svg")), (1400, 1100)).into_drawing_area(), title, runs, marks)?;
    scenario_timeline(BitMapBackend::new(&dir.join(format!("{stem}.png")), (1400, 1100)).into_drawing_area(), title, runs, marks)?;
    Ok(())
}

/// A recorded run's time course (`exo-lab analyze`): torques, knee,
/// command, detected phase and whether the leg was running, the stops and
/// the operator's commands marked. Quantities the log does not hold are NaN
/// in `samples` and not drawn.
fn recorded_timeline<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, title: &str, samples: &[Sample], marks: &[Mark]) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let areas = root.split_evenly((4, 1));
    let (tau_i, tau_r, tau_d) = (|s: &Sample| s.tau_i, |s: &Sample| s.tau_r, |s: &Sample| s.tau_r_desired);
    marked_panel(
        &areas[0],
        &[("τ_i", samples, &tau_i), ("τ_r", samples, &tau_r), ("τ_r desired", samples, &tau_d)],
        &format!("{title}: torques"),
        "Nm",
        marks,
    )?;
    let (knee, knee_rate) = (|s: &Sample| s.knee_estimate, |s: &Sample| s.dphi_h);
    marked_panel(
        &areas[1],
        &[("knee angle (estimate) [rad]", samples, &knee), ("knee velocity [rad/s]", samples, &knee_rate)],
        "knee",
        "rad, rad/s",
        marks,
    )?;
    let (command, motor) = (|s: &Sample| s.command, |s: &Sample| s.motor_velocity);
    marked_panel(&areas[2], &[("ω command", samples, &command), ("ω measured", samples, &motor)], "motor velocity", "rad/s", marks)?;
    let (phase, running) = (|s: &Sample| s.mode as f64, |s: &Sample| if s.running { 5.0 } else { -1.0 });
    marked_panel(
        &areas[3],
        &[("detected phase (0 = LR … 4 = TSW)", samples, &phase), ("running (5) or not (−1)", samples, &running)],
        "gait phase and supervisor",
        "",
        marks,
    )?;
    root.present()?;
    Ok(())
}

/// A recorded run's time course as `stem.svg` and `stem.png` (see [`recorded_timeline`]).
pub fn write_recorded_timeline(dir: &Path, stem: &str, title: &str, samples: &[Sample], marks: &[Mark]) -> Result<()> {
    load_font()?;
    recorded_timeline(SVGBackend::new(&dir.join(format!("{stem}.svg")), (1400, 1100)).into_drawing_area(), title, samples, marks)?;
    recorded_timeline(BitMapBackend::new(&dir.join(format!("{stem}.png")), (1400, 1100)).into_drawing_area(), title, samples, marks)?;
    Ok(())
}

fn timeline<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, name: &str, samples: &[Sample]) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let areas = root.split_evenly((5, 1));
    panel(
        &areas[0],
        samples,
        &format!("{name}: torques"),
        "Nm",
        &[("τ_i", &|s| s.tau_i), ("τ_r", &|s| s.tau_r), ("τ_r desired", &|s| s.tau_r_desired)],
    )?;
    panel(
        &areas[1],
        samples,
        "the learnt terms of τ_r desired",
        "Nm",
        &[("gait predictor's feed-forward", &|s| s.tau_r_predicted), ("repetitive correction", &|s| s.tau_r_repetitive)],
    )?;
    panel(&areas[2], samples, "knee velocities", "rad/s", &[("human φ̇_h", &|s| s.dphi_h), ("robot φ̇_r", &|s| s.dphi_r)])?;
    panel(&areas[3], samples, "motor command", "rad/s", &[("ω command", &|s| s.command)])?;
    panel(
        &areas[4],
        samples,
        "Markov mode (0 = LR … 4 = TSW)",
        "mode",
        &[("true", &|s| s.true_mode as f64), ("used by the controller", &|s| s.mode as f64 + 0.1)],
    )?;
    root.present()?;
    Ok(())
}

/// The time course of one run, as `stem.svg` and `stem.png`.
pub fn write_timeline(dir: &Path, stem: &str, name: &str, samples: &[Sample]) -> Result<()> {
    load_font()?;
    timeline(SVGBackend::new(&dir.join(format!("{stem}.svg")), (1100, 1250)).into_drawing_area(), name, samples)?;
    timeline(BitMapBackend::new(&dir.join(format!("{stem}.png")), (1100, 1250)).into_drawing_area(), name, samples)?;
    Ok(())
}

fn bars<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    unit: &str,
    controllers: &[(&str, &ControllerReport)],
    value: &dyn Fn(&crate::simulate::PhaseRow) -> (f64, f64),
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let phases = controllers[0].1.phases.len();
    let y = range(controllers.iter().flat_map(|(_, c)| {
        c.phases.iter().flat_map(|p| {
            let (m, s) = value(p);
            [m - s, m + s, 0.0]
        })
    }));
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(-0.5..(phases as f64 - 0.5), y)?;
    let names: Vec<String> = controllers[0].1.phases.iter().map(|p| p.phase.clone()).collect();
    chart
        .configure_mesh()
        .x_labels(phases)
        .x_label_formatter(&|x| names.get(x.round() as usize).filter(|_| (x - x.round()).abs() < 1e-6).cloned().unwrap_or_default())
        .y_desc(unit)
        .draw()?;
    let width = 0.8 / controllers.len() as f64;
    for (j, (name, c)) in controllers.iter().enumerate() {
        let colour = COLOURS[j % COLOURS.len()];
        let x0 = |i: usize| i as f64 - 0.4 + j as f64 * width;
        chart
            .draw_series(c.phases.iter().enumerate().map(|(i, p)| {
                let (m, _) = value(p);
                Rectangle::new([(x0(i), 0.0), (x0(i) + width * 0.9, m)], colour.filled())
            }))?
            .label(*name)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], colour.filled()));
        chart.draw_series(c.phases.iter().enumerate().map(|(i, p)| {
            let (m, s) = value(p);
            ErrorBar::new_vertical(x0(i) + width * 0.45, m - s, m, m + s, BLACK.stroke_width(1), 6)
        }))?;
    }
    draw_legend(&mut chart)?;
    root.present()?;
    Ok(())
}

/// Per-phase mean ± std bars of τ_i and Δφ for every controller.
pub fn write_phase_bars(dir: &Path, controllers: &[(&str, &ControllerReport)]) -> Result<()> {
    load_font()?;
    let tau = |p: &crate::simulate::PhaseRow| (p.tau_i_mean, p.tau_i_std);
    let dphi = |p: &crate::simulate::PhaseRow| (p.dphi_mean, p.dphi_std);
    for (stem, title, unit, f) in [
        ("phases_tau_i", "interaction torque τ_i per phase (mean ± std)", "Nm", &tau as &dyn Fn(&crate::simulate::PhaseRow) -> (f64, f64)),
        ("phases_dphi", "misalignment Δφ = φ_r − φ_h per phase (mean ± std)", "rad", &dphi),
    ] {
        bars(SVGBackend::new(&dir.join(format!("{stem}.svg")), (1000, 600)).into_drawing_area(), title, unit, controllers, f)?;
        bars(BitMapBackend::new(&dir.join(format!("{stem}.png")), (1000, 600)).into_drawing_area(), title, unit, controllers, f)?;
    }
    Ok(())
}
