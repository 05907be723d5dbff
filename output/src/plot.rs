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
    drawn(path, || draw(path, title, x_label, y_label, series))
}

/// Creates the directory of `path`, runs `draw` and names `path` in its error: what every PNG
/// writer of this crate does around its drawing.
pub(crate) fn drawn(
    path: &Path,
    draw: impl FnOnce() -> Result<(), BackendError>,
) -> Result<(), PlotError> {
    let plot = || -> Result<(), BackendError> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir)?;
        }
        draw()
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
    let root = canvas(path)?;
    let mut chart = framed(&root, title).build_cartesian_2d(x0..x1, y0..y1 * HEADROOM)?;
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
        legend(&mut chart)?;
    }
    root.present()?;
    Ok(())
}

/// Size of every line and spread plot, pixels.
const PLOT_SIZE_PX: (u32, u32) = (900, 600);
/// Room above the largest value, as a factor of it, so the top line is not on the frame.
const HEADROOM: f64 = 1.05;

type Canvas<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

/// The white PNG canvas of a plot at `path`.
fn canvas(path: &Path) -> Result<Canvas<'_>, BackendError> {
    let root = BitMapBackend::new(path, PLOT_SIZE_PX).into_drawing_area();
    root.fill(&WHITE)?;
    Ok(root)
}

/// The frame every plot shares: title, margin and axis label areas.
fn framed<'a, 'b>(root: &'a Canvas<'b>, title: &str) -> ChartBuilder<'a, 'b, BitMapBackend<'b>> {
    let mut builder = ChartBuilder::on(root);
    builder
        .caption(title, ("sans-serif", 24))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(80);
    builder
}

/// The legend box of the labelled series, drawn the same on every plot.
fn legend<'a, X, Y>(
    chart: &mut ChartContext<'a, BitMapBackend<'a>, Cartesian2d<X, Y>>,
) -> Result<(), BackendError>
where
    X: Ranged,
    Y: Ranged,
{
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

/// One point of a [`spread_plot`]: a value at `x` with the spread drawn as a bar from `low` to
/// `high` (e.g. the mean over seeds, bar mean +- one sample SD).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpreadPoint {
    /// Position on the (logarithmic) x axis, > 0.
    pub x: f64,
    /// The value drawn as a marker and joined by the line.
    pub y: f64,
    /// Lower end of the bar.
    pub low: f64,
    /// Upper end of the bar.
    pub high: f64,
}

/// Draws named series of points with vertical spread bars into a 900 x 600 PNG at `path`,
/// with a logarithmic x axis (parameter studies span decades, e.g. strength scales 1e-2 to
/// 5e-4). Points with a non-positive or non-finite x or a non-finite value are skipped; a
/// non-finite bar end is drawn at the value. The y axis always includes 0.
///
/// ```no_run
/// use output::plot::{spread_plot, SpreadPoint};
/// let p = |x, y, sd| SpreadPoint { x, y, low: y - sd, high: y + sd };
/// spread_plot(std::path::Path::new("damage.png"), "Damage", "strength scale (-)",
///             "damage (%)", &[("Mono 100".into(), vec![p(1e-3, 40.0, 5.0), p(1e-2, 2.0, 1.0)])])
///     .unwrap();
/// ```
pub fn spread_plot(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[(String, Vec<SpreadPoint>)],
) -> Result<(), PlotError> {
    drawn(path, || draw_spread(path, title, x_label, y_label, series))
}

/// The points of a spread series that can be drawn, their bar ends made finite.
fn drawable(points: &[SpreadPoint]) -> Vec<SpreadPoint> {
    points
        .iter()
        .filter(|p| p.x.is_finite() && p.x > 0.0 && p.y.is_finite())
        .map(|p| SpreadPoint {
            low: if p.low.is_finite() { p.low } else { p.y },
            high: if p.high.is_finite() { p.high } else { p.y },
            ..*p
        })
        .collect()
}

/// Half the width of a bar's caps, in pixels.
const CAP_HALF_WIDTH_PX: i32 = 5;

fn draw_spread(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[(String, Vec<SpreadPoint>)],
) -> Result<(), BackendError> {
    let series: Vec<(&String, Vec<SpreadPoint>)> =
        series.iter().map(|(n, s)| (n, drawable(s))).collect();
    let points = || series.iter().flat_map(|(_, s)| s.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, 0.0f64, 0.0f64, f64::NEG_INFINITY);
    for p in points() {
        x0 = x0.min(p.x);
        x1 = x1.max(p.x);
        y0 = y0.min(p.low);
        y1 = y1.max(p.high);
    }
    if !x0.is_finite() {
        (x0, x1) = (1.0, 10.0);
    }
    // Half a decade of margin either side, so the end points' bars are not on the frame.
    let (x0, x1) = (x0 / 10f64.sqrt(), x1 * 10f64.sqrt());
    if y0.partial_cmp(&y1) != Some(std::cmp::Ordering::Less) {
        y1 = y0 + 1.0;
    }
    let root = canvas(path)?;
    let mut chart =
        framed(&root, title).build_cartesian_2d((x0..x1).log_scale(), y0..y1 * HEADROOM)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .x_label_formatter(&|x| format!("{x:.0e}"))
        .draw()?;
    for (i, (name, s)) in series.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        chart
            .draw_series(LineSeries::new(
                s.iter().map(|p| (p.x, p.y)),
                color.stroke_width(2),
            ))?
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        chart.draw_series(s.iter().map(|p| Circle::new((p.x, p.y), 4, color.filled())))?;
        chart.draw_series(s.iter().map(|p| {
            EmptyElement::at((p.x, p.low))
                + PathElement::new(
                    vec![(-CAP_HALF_WIDTH_PX, 0), (CAP_HALF_WIDTH_PX, 0)],
                    color.stroke_width(2),
                )
        }))?;
        chart.draw_series(s.iter().map(|p| {
            EmptyElement::at((p.x, p.high))
                + PathElement::new(
                    vec![(-CAP_HALF_WIDTH_PX, 0), (CAP_HALF_WIDTH_PX, 0)],
                    color.stroke_width(2),
                )
        }))?;
        chart.draw_series(
            s.iter().map(|p| {
                PathElement::new(vec![(p.x, p.low), (p.x, p.high)], color.stroke_width(2))
            }),
        )?;
    }
    if series.len() > 1 {
        legend(&mut chart)?;
    }
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_points_that_cannot_be_drawn_are_dropped_and_bar_ends_made_finite() {
        let p = |x, y, low, high| SpreadPoint { x, y, low, high };
        let kept = drawable(&[
            p(1e-3, 1.0, 0.5, 1.5),
            p(0.0, 1.0, 0.5, 1.5),
            p(-1.0, 1.0, 0.5, 1.5),
            p(1e-2, f64::NAN, 0.5, 1.5),
            p(1e-1, 2.0, f64::NAN, f64::INFINITY),
        ]);
        assert_eq!(kept, vec![p(1e-3, 1.0, 0.5, 1.5), p(1e-1, 2.0, 2.0, 2.0)]);
    }

    #[test]
    fn a_spread_plot_is_written_as_png_and_repeats_bit_for_bit() {
        let dir = std::env::temp_dir().join(format!("drysim-spread-{}", std::process::id()));
        let p = |x, y: f64, sd: f64| SpreadPoint {
            x,
            y,
            low: y - sd,
            high: y + sd,
        };
        let series = vec![
            (
                "a".to_string(),
                vec![p(5e-4, 60.0, 5.0), p(1e-3, 40.0, 8.0)],
            ),
            ("b".to_string(), vec![p(1e-3, 20.0, f64::NAN)]),
        ];
        let (one, two) = (dir.join("one.png"), dir.join("two.png"));
        spread_plot(&one, "t", "x", "y", &series).unwrap();
        spread_plot(&two, "t", "x", "y", &series).unwrap();
        let bytes = std::fs::read(&one).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        assert_eq!(bytes, std::fs::read(&two).unwrap());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
