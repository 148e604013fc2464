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

/// One line of a plot.
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub color: RGBColor,
    pub dashed: bool,
}

/// A line plot; `equal_axes` gives both axes the same scale (paths in the pool plane).
pub struct Figure {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    pub equal_axes: bool,
}

fn bounds(series: &[Series], equal: bool, aspect: f64) -> ((f64, f64), (f64, f64)) {
    let mut xs = (f64::INFINITY, f64::NEG_INFINITY);
    let mut ys = (f64::INFINITY, f64::NEG_INFINITY);
    for s in series {
        for &(x, y) in &s.points {
            if x.is_finite() && y.is_finite() {
                xs = (xs.0.min(x), xs.1.max(x));
                ys = (ys.0.min(y), ys.1.max(y));
            }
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
    if equal {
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
    let aspect = (w as f64 - 90.0) / (h as f64 - 90.0);
    let (xr, yr) = bounds(&fig.series, fig.equal_axes, aspect);
    let mut chart = ChartBuilder::on(&root)
        .caption(&fig.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(&fig.x_label)
        .y_desc(&fig.y_label)
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(e)?;
    for s in &fig.series {
        let style = ShapeStyle::from(&s.color).stroke_width(2);
        let c = s.color;
        if s.dashed {
            chart
                .draw_series(DashedLineSeries::new(s.points.iter().copied(), 8, 5, style))
                .map_err(e)?
                .label(&s.label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c));
        } else {
            chart
                .draw_series(LineSeries::new(s.points.iter().copied(), style))
                .map_err(e)?
                .label(&s.label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c));
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(e)?;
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
