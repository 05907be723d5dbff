//! Line plots as PNG, one style for every plot of a results directory.

use plotters::prelude::*;
use std::path::Path;

/// `(x, y)` points of one line.
pub type Series = Vec<(f64, f64)>;

/// The plotting backend's error, kept as the source of a [`PlotError`].
pub type BackendError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Why a plot could not be drawn.
#[derive(Debug, thiserror::Error)]
#[error("plot {path}: {source}")]
pub struct PlotError {
    /// The file.
    pub path: String,
    /// What went wrong: the backend's error, or the directory that could not be created.
    #[source]
    pub source: BackendError,
}

/// Draws named lines into a 900 x 600 PNG at `path` (creating its directory). Non-finite
/// points are skipped when the axes are fitted; the y axis always includes 0.
///
/// ```no_run
/// use output::plot::line_plot;
/// line_plot(std::path::Path::new("rate.png"), "Drying rate", "S (-)", "rate (mg/h)",
///           &[("rate".into(), vec![(1.0, 2.0), (0.5, 2.0)])]).unwrap();
/// ```
pub fn line_plot(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[(String, Series)],
) -> Result<(), PlotError> {
    let plot = || -> Result<(), BackendError> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir)?;
        }
        draw(path, title, x_label, y_label, series)
    };
    plot().map_err(|source| PlotError {
        path: path.display().to_string(),
        source,
    })
}

fn draw(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[(String, Series)],
) -> Result<(), BackendError> {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (_, s) in series {
        for &(x, y) in s {
            if x.is_finite() && y.is_finite() {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
    }
    if !x0.is_finite() || !y0.is_finite() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if x0.partial_cmp(&x1) != Some(std::cmp::Ordering::Less) {
        x1 = x0 + 1.0;
    }
    y0 = y0.min(0.0);
    if y0.partial_cmp(&y1) != Some(std::cmp::Ordering::Less) {
        y1 = y0 + 1.0;
    }
    let root = BitMapBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 24))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(80)
        .build_cartesian_2d(x0..x1, y0..y1 * 1.05)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .draw()?;
    for (i, (name, s)) in series.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        chart
            .draw_series(LineSeries::new(
                s.iter()
                    .copied()
                    .filter(|(x, y)| x.is_finite() && y.is_finite()),
                color.stroke_width(2),
            ))?
            .label(name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
    }
    if series.len() > 1 {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    Ok(())
}
