//! A rendered picture of the aggregate (PNG), as thesis Fig. 6.3-6.4 show it: the spheres seen
//! from the front (orthographic, along +y; x to the right, z up), farther ones drawn first,
//! each coloured by a value (the capillary force), the liquid-filled pores as blue dots and the
//! broken bonds as marks by mode, one panel per state side by side.
//!
//! Free of any simulation type: the caller hands in plain spheres, dots and marks.

use crate::plot::{BackendError, PlotError};
use plotters::prelude::*;
use std::path::Path;

/// One sphere: centre (m), radius (m), the value its colour shows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ball {
    /// Centre, m.
    pub centre: [f64; 3],
    /// Radius, m.
    pub radius: f64,
    /// The value the colour scale shows (e.g. |F| in N).
    pub value: f64,
}

/// How a bond broke (the marks' colours).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BreakMode {
    /// Tension.
    Tension,
    /// Shear.
    Shear,
}

/// One panel: a state of the aggregate.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct View {
    /// Title over the panel (e.g. `S = 0.50`).
    pub title: String,
    /// The spheres.
    pub balls: Vec<Ball>,
    /// Liquid-filled pores (their centres, m).
    pub liquid: Vec<[f64; 3]>,
    /// Broken bonds (where they were, m) and how they broke.
    pub breaks: Vec<([f64; 3], BreakMode)>,
}

/// Pixels of one panel (width, height) and of the legend line below the panels.
const PANEL: (u32, u32) = (520, 700);
const LEGEND_HEIGHT: u32 = 60;
/// Liquid dots and break marks as shares of the mean sphere radius on screen.
const DOT_SHARE: f64 = 0.12;
const MARK_SHARE: f64 = 0.18;

/// Colour of `t` in [0, 1] on a perceptual dark-blue -> green -> yellow scale (viridis-like,
/// five anchors interpolated linearly).
pub fn colour(t: f64) -> RGBColor {
    const ANCHORS: [(u8, u8, u8); 5] = [
        (68, 1, 84),
        (59, 82, 139),
        (33, 145, 140),
        (94, 201, 98),
        (253, 231, 37),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (ANCHORS.len() - 1) as f64;
    let k = (x.floor() as usize).min(ANCHORS.len() - 2);
    let f = x - k as f64;
    let mix = |a: u8, b: u8| (a as f64 + f * (b as f64 - a as f64)).round() as u8;
    let (a, b) = (ANCHORS[k], ANCHORS[k + 1]);
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Draws `views` side by side into a PNG at `path` (creating its directory), every panel on the
/// same length scale and the same colour scale `[0, value_max]`, with a legend naming
/// `value_label` and `value_max`. A view without spheres leaves its panel blank.
pub fn render_views(
    path: &Path,
    views: &[View],
    value_label: &str,
    value_max: f64,
) -> Result<(), PlotError> {
    crate::plot::drawn(path, || {
        let root = BitMapBackend::new(path, picture_size(views)).into_drawing_area();
        draw_views(&root, views, value_label, value_max)?;
        root.present()?;
        Ok(())
    })
}

/// Pixels of the whole picture of `views`.
fn picture_size(views: &[View]) -> (u32, u32) {
    (PANEL.0 * views.len().max(1) as u32, PANEL.1 + LEGEND_HEIGHT)
}

fn draw_views<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    views: &[View],
    value_label: &str,
    value_max: f64,
) -> Result<(), BackendError>
where
    DB::ErrorType: 'static,
{
    let panels = views.len().max(1) as u32;
    root.fill(&WHITE)?;
    let (top, legend) = root.split_vertically(PANEL.1);
    // One length scale for every panel: the x-z extent of all spheres.
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for b in views.iter().flat_map(|v| &v.balls) {
        for (k, axis) in [0, 2].into_iter().enumerate() {
            lo[k] = lo[k].min(b.centre[axis] - b.radius);
            hi[k] = hi[k].max(b.centre[axis] + b.radius);
        }
    }
    let balls: usize = views.iter().map(|v| v.balls.len()).sum();
    let mean_radius = views
        .iter()
        .flat_map(|v| &v.balls)
        .map(|b| b.radius)
        .sum::<f64>()
        / balls.max(1) as f64;
    let margin = 30.0;
    let title_height = 40.0;
    let scale = if balls == 0 {
        1.0
    } else {
        ((PANEL.0 as f64 - 2.0 * margin) / (hi[0] - lo[0]))
            .min((PANEL.1 as f64 - title_height - margin) / (hi[1] - lo[1]))
    };
    let to_pixel = |p: [f64; 3]| -> (i32, i32) {
        let x = margin + (p[0] - lo[0]) * scale;
        let y = PANEL.1 as f64 - margin - (p[2] - lo[1]) * scale;
        (x.round() as i32, y.round() as i32)
    };
    let value_max = if value_max > 0.0 { value_max } else { 1.0 };
    for (area, view) in top.split_evenly((1, panels as usize)).iter().zip(views) {
        area.draw_text(
            &view.title,
            &("sans-serif", 24).into_font().color(&BLACK),
            (margin as i32, 8),
        )?;
        // Far to near: the camera looks along +y, so larger y is farther.
        let mut order: Vec<&Ball> = view.balls.iter().collect();
        order.sort_by(|a, b| b.centre[1].total_cmp(&a.centre[1]));
        for b in order {
            let r = ((b.radius * scale).round() as i32).max(1);
            let fill = colour(b.value / value_max);
            area.draw(&Circle::new(to_pixel(b.centre), r, fill.mix(0.85).filled()))?;
            area.draw(&Circle::new(to_pixel(b.centre), r, BLACK.mix(0.35)))?;
        }
        let dot = ((DOT_SHARE * mean_radius * scale).round() as i32).max(1);
        for p in &view.liquid {
            area.draw(&Circle::new(
                to_pixel(*p),
                dot,
                RGBColor(30, 110, 230).mix(0.8).filled(),
            ))?;
        }
        let mark = ((MARK_SHARE * mean_radius * scale).round() as i32).max(2);
        for (p, mode) in &view.breaks {
            let (x, y) = to_pixel(*p);
            let style = match mode {
                BreakMode::Tension => RGBColor(220, 30, 30).stroke_width(2),
                BreakMode::Shear => RGBColor(255, 140, 0).stroke_width(2),
            };
            match mode {
                BreakMode::Tension => {
                    area.draw(&PathElement::new(
                        vec![(x - mark, y - mark), (x + mark, y + mark)],
                        style,
                    ))?;
                    area.draw(&PathElement::new(
                        vec![(x - mark, y + mark), (x + mark, y - mark)],
                        style,
                    ))?;
                }
                BreakMode::Shear => {
                    area.draw(&PathElement::new(vec![(x - mark, y), (x + mark, y)], style))?;
                    area.draw(&PathElement::new(vec![(x, y - mark), (x, y + mark)], style))?;
                }
            }
        }
    }
    // Legend: the colour scale and the symbols.
    let font = ("sans-serif", 18).into_font().color(&BLACK);
    let bar = (20i32, 10i32, 260i32, 30i32);
    for i in 0..(bar.2 - bar.0) {
        let t = f64::from(i) / f64::from(bar.2 - bar.0 - 1);
        legend.draw(&Rectangle::new(
            [(bar.0 + i, bar.1), (bar.0 + i + 1, bar.3)],
            colour(t).filled(),
        ))?;
    }
    legend.draw_text(
        &format!("sphere colour: {value_label}, 0 to {value_max:.3e}"),
        &font,
        (bar.2 + 12, bar.1 + 2),
    )?;
    legend.draw_text(
        "blue dots: liquid-filled pores   red x: tension break   orange +: shear break   (front view, x right, z up)",
        &("sans-serif", 15).into_font().color(&BLACK),
        (bar.0, bar.3 + 8),
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_colour_scale_runs_from_dark_to_bright_and_clamps() {
        let brightness = |c: RGBColor| u32::from(c.0) + u32::from(c.1) + u32::from(c.2);
        let steps: Vec<u32> = (0..=10)
            .map(|k| brightness(colour(k as f64 / 10.0)))
            .collect();
        assert!(steps.windows(2).all(|w| w[0] <= w[1]), "{steps:?}");
        assert_eq!(colour(-1.0), colour(0.0));
        assert_eq!(colour(2.0), colour(1.0));
        assert_eq!(colour(f64::NAN), colour(0.0));
    }

    /// A sphere at the top of the colour scale shows in its colour where its centre projects,
    /// one at the bottom in the bottom colour, and the panel of an empty view stays white; the
    /// PNG file is written.
    #[test]
    fn a_rendered_sphere_shows_where_it_projects() {
        let ball = |x: f64, z: f64, value: f64| Ball {
            centre: [x, 0.0, z],
            radius: 1e-4,
            value,
        };
        let views = [
            View {
                title: "S = 0.90".into(),
                balls: vec![ball(0.0, 0.0, 1.0), ball(1e-3, 1e-3, 0.0)],
                liquid: vec![[5e-4, 0.0, 5e-4]],
                breaks: vec![([1e-3, 0.0, 0.0], BreakMode::Tension)],
            },
            View::default(),
        ];
        let (w, h) = picture_size(&views);
        let mut pixels = vec![0u8; (w * h * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut pixels, (w, h)).into_drawing_area();
            draw_views(&root, &views, "|F| (N)", 1.0).unwrap();
            root.present().unwrap();
        }
        let at = |x: u32, y: u32| {
            let i = ((y * w + x) * 3) as usize;
            (pixels[i], pixels[i + 1], pixels[i + 2])
        };
        // The extent is 1.2 mm both ways: margin 30 px, scale min(460, 630) px / 1.2 mm.
        let scale = (PANEL.0 as f64 - 60.0) / 1.2e-3;
        let project = |x: f64, z: f64| {
            (
                (30.0 + (x + 1e-4) * scale).round() as u32,
                (PANEL.1 as f64 - 30.0 - (z + 1e-4) * scale).round() as u32,
            )
        };
        let blend = |c: RGBColor| {
            let m = |v: u8| (0.85 * v as f64 + 0.15 * 255.0) as i32;
            (m(c.0), m(c.1), m(c.2))
        };
        let near = |got: (u8, u8, u8), want: (i32, i32, i32)| {
            (i32::from(got.0) - want.0).abs() <= 3
                && (i32::from(got.1) - want.1).abs() <= 3
                && (i32::from(got.2) - want.2).abs() <= 3
        };
        let (x, y) = project(0.0, 0.0);
        assert!(near(at(x + 3, y), blend(colour(1.0))), "{:?}", at(x + 3, y));
        let (x, y) = project(1e-3, 1e-3);
        assert!(
            near(at(x + 3, y + 3), blend(colour(0.0))),
            "{:?}",
            at(x + 3, y + 3)
        );
        assert_eq!(at(PANEL.0 + PANEL.0 / 2, PANEL.1 / 2), (255, 255, 255));

        let dir = std::env::temp_dir().join(format!("drysim-render-{}", std::process::id()));
        let path = dir.join("views.png");
        render_views(&path, &views, "|F| (N)", 1.0).unwrap();
        assert_eq!(&std::fs::read(&path).unwrap()[1..4], b"PNG");
        let _ = std::fs::remove_dir_all(dir);
    }
}
