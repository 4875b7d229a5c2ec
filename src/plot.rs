//! PNG plots shared by the subcommands (plotters, bitmap backend; fonts from
//! fontconfig). Every function writes one file and returns an error naming it.

use anyhow::{Context, Result, bail};
use plotters::coord::Shift;
use plotters::coord::ranged1d::ValueFormatter;
use plotters::prelude::*;
use std::ops::Range;
use std::path::Path;

/// One labelled line of a plot.
#[derive(Debug, Clone)]
pub struct Curve {
    pub label: String,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
}

impl Curve {
    pub fn new(label: impl Into<String>, x: Vec<f64>, y: Vec<f64>) -> Self {
        Curve {
            label: label.into(),
            x,
            y,
        }
    }
}

const SIZE: (u32, u32) = (1000, 650);
const BODE_SIZE: (u32, u32) = (1000, 900);

/// Colour-blind-safe palette (Okabe-Ito), cycled over curves.
const PALETTE: [RGBColor; 7] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(0, 0, 0),
];

/// Line plot of several curves, each axis linear or logarithmic.
/// On a log axis, points with non-positive values are left out.
pub fn lines(
    path: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    log_x: bool,
    log_y: bool,
    curves: &[Curve],
) -> Result<()> {
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    panel(&root, title, xlabel, ylabel, log_x, log_y, curves)?;
    root.present()
        .with_context(|| format!("cannot write the plot {}", path.display()))?;
    Ok(())
}

/// Bode plot: magnitudes in dB above, phases in degrees below, log frequency.
pub fn bode(
    path: &Path,
    title: &str,
    freq_label: &str,
    mags_db: &[Curve],
    phases_deg: &[Curve],
) -> Result<()> {
    let root = BitMapBackend::new(path, BODE_SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(BODE_SIZE.1 / 2);
    panel(&top, title, "", "magnitude (dB)", true, false, mags_db)?;
    panel(
        &bottom,
        "",
        freq_label,
        "phase (deg)",
        true,
        false,
        phases_deg,
    )?;
    root.present()
        .with_context(|| format!("cannot write the plot {}", path.display()))?;
    Ok(())
}

/// Panels in a grid, `cols` wide, each a titled line plot with its own
/// axes (e.g. one row per Mach number, LQG and robust side by side).
pub fn grid(
    path: &Path,
    cols: usize,
    xlabel: &str,
    ylabel: &str,
    panels: &[(String, Vec<Curve>)],
) -> Result<()> {
    if panels.is_empty() || cols == 0 {
        bail!("nothing to plot in {}: no panels", path.display());
    }
    let rows = panels.len().div_ceil(cols);
    let size = (700 * cols as u32, 380 * rows as u32);
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((rows, cols));
    for (area, (title, curves)) in areas.iter().zip(panels) {
        panel(area, title, xlabel, ylabel, false, false, curves)?;
    }
    root.present()
        .with_context(|| format!("cannot write the plot {}", path.display()))?;
    Ok(())
}

/// Bars on a log axis, index 1.. on x: Hankel singular values.
pub fn bars_log(path: &Path, title: &str, values: &[f64]) -> Result<()> {
    let pos: Vec<f64> = values.iter().copied().filter(|v| *v > 0.0).collect();
    if pos.is_empty() {
        bail!("nothing to plot in {}: no positive values", path.display());
    }
    let hi = pos.iter().copied().fold(f64::MIN, f64::max) * 2.0;
    let lo = pos.iter().copied().fold(f64::MAX, f64::min) / 2.0;
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 26))
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(0.5..values.len() as f64 + 0.5, (lo..hi).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("index j")
        .y_desc("Hankel singular value")
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .label_style(("sans-serif", 18))
        .axis_desc_style(("sans-serif", 20))
        .draw()?;
    let w = 0.4;
    chart.draw_series(
        values
            .iter()
            .enumerate()
            .filter(|(_, v)| **v > 0.0)
            .map(|(i, &v)| {
                let x = (i + 1) as f64;
                Rectangle::new([(x - w, lo), (x + w, v)], PALETTE[0].filled())
            }),
    )?;
    root.present()
        .with_context(|| format!("cannot write the plot {}", path.display()))?;
    Ok(())
}

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    log_x: bool,
    log_y: bool,
    curves: &[Curve],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let keep = |v: f64, log: bool| v.is_finite() && (!log || v > 0.0);
    let pts: Vec<Vec<(f64, f64)>> = curves
        .iter()
        .map(|c| {
            c.x.iter()
                .zip(&c.y)
                .map(|(&x, &y)| (x, y))
                .filter(|&(x, y)| keep(x, log_x) && keep(y, log_y))
                .collect()
        })
        .collect();
    let all: Vec<(f64, f64)> = pts.iter().flatten().copied().collect();
    if all.is_empty() {
        bail!("nothing to plot in '{title}': no finite points");
    }
    let xr = range(all.iter().map(|p| p.0), log_x);
    let yr = range(all.iter().map(|p| p.1), log_y);
    let mut b = ChartBuilder::on(area);
    b.margin(15).x_label_area_size(50).y_label_area_size(80);
    if !title.is_empty() {
        b.caption(title, ("sans-serif", 26));
    }
    // The coordinate type differs per axis kind, so build each combination
    // and share the drawing code through one generic function.
    match (log_x, log_y) {
        (false, false) => draw(b.build_cartesian_2d(xr, yr)?, xlabel, ylabel, curves, &pts),
        (true, false) => draw(
            b.build_cartesian_2d(xr.log_scale(), yr)?,
            xlabel,
            ylabel,
            curves,
            &pts,
        ),
        (false, true) => draw(
            b.build_cartesian_2d(xr, yr.log_scale())?,
            xlabel,
            ylabel,
            curves,
            &pts,
        ),
        (true, true) => draw(
            b.build_cartesian_2d(xr.log_scale(), yr.log_scale())?,
            xlabel,
            ylabel,
            curves,
            &pts,
        ),
    }
}

fn draw<'a, DB, X, Y>(
    mut chart: ChartContext<'a, DB, Cartesian2d<X, Y>>,
    xlabel: &str,
    ylabel: &str,
    curves: &[Curve],
    pts: &[Vec<(f64, f64)>],
) -> Result<()>
where
    DB: DrawingBackend + 'a,
    DB::ErrorType: 'static,
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    chart
        .configure_mesh()
        .x_desc(xlabel)
        .y_desc(ylabel)
        .x_label_formatter(&|v| fmt_tick(*v))
        .y_label_formatter(&|v| fmt_tick(*v))
        .label_style(("sans-serif", 18))
        .axis_desc_style(("sans-serif", 20))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    for (i, (c, p)) in curves.iter().zip(pts).enumerate() {
        let col = PALETTE[i % PALETTE.len()];
        let s = chart.draw_series(LineSeries::new(p.iter().copied(), col.stroke_width(2)))?;
        if !c.label.is_empty() {
            s.label(c.label.clone()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
            });
        }
    }
    if curves.iter().any(|c| !c.label.is_empty()) {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 18))
            .position(SeriesLabelPosition::UpperRight)
            .draw()?;
    }
    Ok(())
}

/// Axis range with a little padding; a log range spans whole data, a
/// degenerate range is widened so plotters can draw it.
fn range(vals: impl Iterator<Item = f64>, log: bool) -> Range<f64> {
    let (mut lo, mut hi) = vals.fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
    if log {
        if hi <= lo * 1.0001 {
            lo /= 2.0;
            hi *= 2.0;
        }
        lo..hi
    } else {
        if hi - lo <= 1e-12 * hi.abs().max(1e-300) {
            lo -= 0.5 * lo.abs().max(1.0);
            hi += 0.5 * hi.abs().max(1.0);
        }
        let pad = 0.04 * (hi - lo);
        (lo - pad)..(hi + pad)
    }
}

fn fmt_tick(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-3..1e4).contains(&a) {
        format!("{v:.0e}")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// A matrix as a heat map: one cell per entry, its value printed in it,
/// rows and columns labelled (the envelope's nu-gap maps).
/// White (0) to dark blue (1): values outside [0, 1] are clipped.
fn heat_colour(v: f64) -> RGBColor {
    let t = v.clamp(0.0, 1.0);
    let mix = |a: f64, b: f64| (a + (b - a) * t).round() as u8;
    RGBColor(mix(255.0, 8.0), mix(255.0, 48.0), mix(255.0, 107.0))
}

/// `values[i][j]` in row i (top to bottom) and column j; labels name both.
pub fn heat_map(path: &Path, title: &str, labels: &[String], values: &[Vec<f64>]) -> Result<()> {
    let n = labels.len().max(1);
    let cell = 70u32;
    let size = (160 + cell * n as u32, 140 + cell * n as u32);
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..n as f64, 0.0..n as f64)?;
    let label_of = |v: &f64| {
        let i = v.floor() as usize;
        if (v - v.floor() - 0.5).abs() < 1e-6 && i < labels.len() {
            labels[i].clone()
        } else {
            String::new()
        }
    };
    let row_label = |v: &f64| {
        let i = v.floor() as usize;
        if (v - v.floor() - 0.5).abs() < 1e-6 && i < labels.len() {
            labels[labels.len() - 1 - i].clone()
        } else {
            String::new()
        }
    };
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(2 * n + 1)
        .y_labels(2 * n + 1)
        .x_label_formatter(&label_of)
        .y_label_formatter(&row_label)
        .draw()?;
    for (i, row) in values.iter().enumerate() {
        for (j, &v) in row.iter().enumerate() {
            let y0 = (n - 1 - i) as f64;
            let x0 = j as f64;
            chart.draw_series(std::iter::once(Rectangle::new(
                [(x0, y0), (x0 + 1.0, y0 + 1.0)],
                heat_colour(v).filled(),
            )))?;
            let ink = if v > 0.55 { WHITE } else { BLACK };
            chart.draw_series(std::iter::once(Text::new(
                format!("{v:.2}"),
                (x0 + 0.3, y0 + 0.6),
                ("sans-serif", 15).into_font().color(&ink),
            )))?;
        }
    }
    root.present()
        .with_context(|| format!("cannot write the plot {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_all_three_kinds() {
        let dir = tempfile::tempdir().unwrap();
        let f: Vec<f64> = (1..200).map(|k| k as f64 * 0.05).collect();
        let m: Vec<f64> = f.iter().map(|x| -20.0 * (1.0 + x * x).log10()).collect();
        let ph: Vec<f64> = f.iter().map(|x| -x.atan().to_degrees()).collect();
        let p = dir.path().join("l.png");
        lines(
            &p,
            "t",
            "x",
            "y",
            true,
            false,
            &[Curve::new("a", f.clone(), m.clone())],
        )
        .unwrap();
        assert!(std::fs::metadata(&p).unwrap().len() > 1000);
        let p = dir.path().join("b.png");
        bode(
            &p,
            "b",
            "f",
            &[Curve::new("m", f.clone(), m)],
            &[Curve::new("m", f, ph)],
        )
        .unwrap();
        assert!(std::fs::metadata(&p).unwrap().len() > 1000);
        let p = dir.path().join("h.png");
        bars_log(&p, "hsv", &[10.0, 3.0, 1.0, 1e-3, 1e-8]).unwrap();
        assert!(std::fs::metadata(&p).unwrap().len() > 1000);
        if let Ok(d) = std::env::var("CAVITY_PLOT_KEEP") {
            for n in ["l.png", "b.png", "h.png"] {
                std::fs::copy(dir.path().join(n), Path::new(&d).join(n)).unwrap();
            }
        }
        let e = lines(&dir.path().join("e.png"), "e", "x", "y", true, true, &[]);
        assert!(e.is_err());
    }
}
