//! Figures (PNG and SVG) with plotters. The font is embedded (DejaVu Sans, see
//! assets/DejaVuSans.LICENSE), so text renders on a machine without any system fonts.

use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

static FONT: Once = Once::new();

fn register_font() {
    FONT.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../../assets/DejaVuSans.ttf");
        // The font is part of the binary; registration only fails on a corrupt build.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, bytes);
    });
}

/// Distinct line colours for plots with one series per run.
pub const PALETTE: [RGBColor; 6] = [
    RGBColor(20, 60, 200),
    RGBColor(210, 60, 20),
    RGBColor(30, 150, 60),
    RGBColor(150, 40, 160),
    RGBColor(200, 150, 20),
    RGBColor(20, 160, 170),
];

/// The i-th colour of [`PALETTE`], cycling.
pub fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// One line of a plot. A series with an empty label has no legend entry.
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub color: RGBColor,
    pub dashed: bool,
}

/// A closed polygon drawn thin under the lines: the body's outline at one instant (the
/// paper's Figs 3–5 show the robot every second along its path).
pub struct Outline {
    pub points: Vec<(f64, f64)>,
    pub color: RGBColor,
}

/// A line plot; `equal_axes` gives both axes the same scale (paths in the pool plane). The
/// legend sits to the right of the plot, never over the data.
pub struct Figure {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    pub equal_axes: bool,
    pub outlines: Vec<Outline>,
}

impl Figure {
    /// A figure without outlines.
    pub fn lines(title: String, x_label: &str, y_label: &str, series: Vec<Series>) -> Figure {
        Figure {
            title,
            x_label: x_label.into(),
            y_label: y_label.into(),
            series,
            equal_axes: false,
            outlines: Vec::new(),
        }
    }
    /// A path in the pool plane: equal axes, x and y in m.
    pub fn path(title: String, series: Vec<Series>, outlines: Vec<Outline>) -> Figure {
        Figure {
            title,
            x_label: "x [m]".into(),
            y_label: "y [m]".into(),
            series,
            equal_axes: true,
            outlines,
        }
    }
}

fn bounds(fig: &Figure, aspect: f64) -> ((f64, f64), (f64, f64)) {
    let mut xs = (f64::INFINITY, f64::NEG_INFINITY);
    let mut ys = (f64::INFINITY, f64::NEG_INFINITY);
    let points = fig
        .series
        .iter()
        .flat_map(|s| s.points.iter())
        .chain(fig.outlines.iter().flat_map(|o| o.points.iter()));
    for &(x, y) in points {
        if x.is_finite() && y.is_finite() {
            xs = (xs.0.min(x), xs.1.max(x));
            ys = (ys.0.min(y), ys.1.max(y));
        }
    }
    if !xs.0.is_finite() {
        return ((0.0, 1.0), (0.0, 1.0));
    }
    let pad = |r: (f64, f64)| {
        let w = (r.1 - r.0).max(1e-6);
        (r.0 - 0.05 * w, r.1 + 0.05 * w)
    };
    let (mut xr, mut yr) = (pad(xs), pad(ys));
    if fig.equal_axes {
        let (w, h) = (xr.1 - xr.0, yr.1 - yr.0);
        if w / h > aspect {
            let c = 0.5 * (yr.0 + yr.1);
            yr = (c - 0.5 * w / aspect, c + 0.5 * w / aspect);
        } else {
            let c = 0.5 * (xr.0 + xr.1);
            xr = (c - 0.5 * h * aspect, c + 0.5 * h * aspect);
        }
    }
    (xr, yr)
}

/// What plotters said when it could not draw (the backend's error type is generic).
struct DrawFailure(String);

const LABEL_FONT: u32 = 14;

/// Width of the legend strip for these labels [px]: the longest label at ~0.6 em a
/// character, the line sample and margins; at most 40 % of the figure.
fn legend_width(fig: &Figure, width: u32) -> u32 {
    let longest = fig
        .series
        .iter()
        .map(|s| s.label.chars().count())
        .max()
        .unwrap_or(0);
    if longest == 0 {
        return 0;
    }
    let w = 48 + (longest as f64 * 0.6 * LABEL_FONT as f64).ceil() as u32;
    w.min(width * 2 / 5)
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    fig: &Figure,
) -> Result<(), DrawFailure>
where
    DB::ErrorType: 'static,
{
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| DrawFailure(x.to_string());
    root.fill(&WHITE).map_err(e)?;
    let (w, h) = root.dim_in_pixel();
    let lw = legend_width(fig, w);
    let (plot, legend) = root.split_horizontally(w - lw);
    let aspect = ((w - lw) as f64 - 90.0) / (h as f64 - 90.0);
    let (xr, yr) = bounds(fig, aspect);
    let mut chart = ChartBuilder::on(&plot)
        .caption(&fig.title, ("sans-serif", 17))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(&fig.x_label)
        .y_desc(&fig.y_label)
        .label_style(("sans-serif", LABEL_FONT))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(e)?;
    for o in &fig.outlines {
        let mut ring = o.points.clone();
        if let Some(&first) = o.points.first() {
            ring.push(first);
        }
        chart
            .draw_series(std::iter::once(PathElement::new(
                ring,
                ShapeStyle::from(&o.color.mix(0.55)).stroke_width(1),
            )))
            .map_err(e)?;
    }
    for s in &fig.series {
        let style = ShapeStyle::from(&s.color).stroke_width(2);
        if s.dashed {
            chart
                .draw_series(DashedLineSeries::new(s.points.iter().copied(), 8, 5, style))
                .map_err(e)?;
        } else {
            chart
                .draw_series(LineSeries::new(s.points.iter().copied(), style))
                .map_err(e)?;
        }
    }
    // The legend, in its own strip right of the plot: a line sample and the label per series.
    let font = ("sans-serif", LABEL_FONT).into_font().color(&BLACK);
    let mut y = 48;
    for s in fig.series.iter().filter(|s| !s.label.is_empty()) {
        let style = ShapeStyle::from(&s.color).stroke_width(2);
        if s.dashed {
            for x0 in [6, 20] {
                legend
                    .draw(&PathElement::new(vec![(x0, y), (x0 + 8, y)], style))
                    .map_err(e)?;
            }
        } else {
            legend
                .draw(&PathElement::new(vec![(6, y), (34, y)], style))
                .map_err(e)?;
        }
        legend
            .draw(&Text::new(s.label.clone(), (40, y - 7), font.clone()))
            .map_err(e)?;
        y += 20;
    }
    root.present().map_err(e)?;
    Ok(())
}

/// Render to `path`: PNG, or SVG when the extension is `.svg`. Written to a temporary file
/// and renamed.
pub fn save(fig: &Figure, path: &Path, size: (u32, u32)) -> Result<(), super::ReportError> {
    register_font();
    let svg = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("svg"));
    let tmp = crate::output::temp_sibling(path)?;
    let r = if svg {
        draw(SVGBackend::new(&tmp, size).into_drawing_area(), fig)
    } else {
        draw(BitMapBackend::new(&tmp, size).into_drawing_area(), fig)
    };
    match r {
        Ok(()) => Ok(crate::output::commit(tmp, path)?),
        Err(DrawFailure(m)) => {
            let _ = std::fs::remove_file(&tmp);
            Err(super::ReportError::Draw {
                path: path.to_path_buf(),
                message: m,
            })
        }
    }
}
