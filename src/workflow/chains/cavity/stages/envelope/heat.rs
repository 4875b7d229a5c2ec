//! A matrix as a heat map (plotters): one cell per entry, its value
//! printed in it, rows and columns labelled (the nu-gap map of the
//! envelope).

use anyhow::{Context, Result};
use plotters::prelude::*;
use std::path::Path;

/// White (0) to dark blue (1): values outside [0, 1] are clipped.
fn colour(v: f64) -> RGBColor {
    let t = v.clamp(0.0, 1.0);
    let mix = |a: f64, b: f64| (a + (b - a) * t).round() as u8;
    RGBColor(mix(255.0, 8.0), mix(255.0, 48.0), mix(255.0, 107.0))
}

/// `values[i][j]` in row i (top to bottom) and column j; labels name both.
pub(crate) fn heat_map(
    path: &Path,
    title: &str,
    labels: &[String],
    values: &[Vec<f64>],
) -> Result<()> {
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
                colour(v).filled(),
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
