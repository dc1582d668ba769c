//! Figures: line plots in stacked panels, to PNG or SVG by the file's extension, drawn with
//! plotters in pure Rust. Text uses the DejaVu Sans font embedded in the binary, so no system
//! font library is needed to build or to draw.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

/// One line of a panel.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend entry.
    pub label: String,
    /// `(x, y)` points in order of x; a NaN y breaks the line.
    pub points: Vec<(f64, f64)>,
}

/// One set of axes.
#[derive(Clone, Debug, PartialEq)]
pub struct Panel {
    /// Title above the axes.
    pub title: String,
    /// X axis label (with its unit).
    pub x_label: String,
    /// Y axis label (with its unit).
    pub y_label: String,
    /// The lines.
    pub series: Vec<Series>,
    /// Use the same scale on x and y (a trajectory in a plane).
    pub equal_axes: bool,
}

/// Why a figure could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The extension is neither `.png` nor `.svg`.
    #[error("{0}: figures are .png or .svg files")]
    Extension(String),
    /// A panel has no finite point.
    #[error("panel `{0}` has no data to draw")]
    Empty(String),
    /// The drawing backend failed (e.g. the file cannot be written).
    #[error("drawing {path}: {message}")]
    Backend {
        /// The figure's file.
        path: String,
        /// What failed.
        message: String,
    },
}

const COLOURS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Draws `panels` stacked top to bottom into `path` (`.png` or `.svg`), 900 px wide and
/// 330 px per panel. The figure is drawn under a temporary name and moved to `path` once
/// whole.
///
/// # Errors
/// [`PlotError`]: a bad extension, an empty panel, or the file cannot be written.
pub fn draw(path: &Path, title: &str, panels: &[Panel]) -> Result<(), PlotError> {
    if !matches!(path.extension().and_then(|e| e.to_str()), Some("png" | "svg")) {
        return Err(PlotError::Extension(path.display().to_string()));
    }
    let file = crate::output::AtomicFile::reserve(path);
    draw_at(file.temp_path(), title, panels).map_err(|e| match e {
        PlotError::Backend { message, .. } => {
            PlotError::Backend { path: path.display().to_string(), message }
        }
        other => other,
    })?;
    file.commit().map_err(|e| PlotError::Backend { path: path.display().to_string(), message: e.to_string() })
}

fn draw_at(path: &Path, title: &str, panels: &[Panel]) -> Result<(), PlotError> {
    REGISTER.call_once(|| {
        // The bytes are a valid TTF (a test draws text with it).
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
    for p in panels {
        if !p.series.iter().flat_map(|s| &s.points).any(|(x, y)| x.is_finite() && y.is_finite()) {
            return Err(PlotError::Empty(p.title.clone()));
        }
    }
    let size = (900u32, 60 + 330 * panels.len().max(1) as u32);
    let backend_error = |e: &dyn std::fmt::Display| PlotError::Backend {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    match path.extension().and_then(|e| e.to_str()) {
        Some("png") => {
            let root = BitMapBackend::new(path, size).into_drawing_area();
            render(&root, title, panels).map_err(|e| backend_error(&e))?;
            root.present().map_err(|e| backend_error(&e))
        }
        Some("svg") => {
            let root = SVGBackend::new(path, size).into_drawing_area();
            render(&root, title, panels).map_err(|e| backend_error(&e))?;
            root.present().map_err(|e| backend_error(&e))
        }
        _ => Err(PlotError::Extension(path.display().to_string())),
    }
}

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if hi - lo > 1e-12 * (1.0 + hi.abs()) {
        let pad = 0.04 * (hi - lo);
        (lo - pad, hi + pad)
    } else {
        (lo - 1.0, hi + 1.0)
    }
}

fn render<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    panels: &[Panel],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 24))?;
    for (area, panel) in root.split_evenly((panels.len(), 1)).iter().zip(panels) {
        let points = || panel.series.iter().flat_map(|s| s.points.iter());
        let (mut x0, mut x1) = bounds(points().map(|p| p.0));
        let (mut y0, mut y1) = bounds(points().map(|p| p.1));
        if panel.equal_axes {
            let half = 0.5 * (x1 - x0).max(y1 - y0);
            let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
            (x0, x1, y0, y1) = (cx - half, cx + half, cy - half, cy + half);
        }
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart
            .configure_mesh()
            .x_desc(panel.x_label.as_str())
            .y_desc(panel.y_label.as_str())
            .label_style(("sans-serif", 13))
            .axis_desc_style(("sans-serif", 15))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;
        for (i, s) in panel.series.iter().enumerate() {
            let colour = COLOURS[i % COLOURS.len()];
            // NaN breaks the line: draw each finite run on its own.
            let mut runs: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
            for &(x, y) in &s.points {
                if x.is_finite() && y.is_finite() {
                    runs.last_mut().expect("never empty").push((x, y));
                } else if !runs.last().expect("never empty").is_empty() {
                    runs.push(Vec::new());
                }
            }
            for (j, run) in runs.into_iter().filter(|r| !r.is_empty()).enumerate() {
                let line = chart.draw_series(LineSeries::new(run, colour.stroke_width(2)))?;
                if j == 0 {
                    line.label(s.label.as_str()).legend(move |(x, y)| {
                        PathElement::new([(x, y), (x + 18, y)], colour.stroke_width(2))
                    });
                }
            }
        }
        if panel.series.len() > 1 || panel.series.iter().any(|s| !s.label.is_empty()) {
            chart
                .configure_series_labels()
                .label_font(("sans-serif", 13))
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(180, 180, 180))
                .position(SeriesLabelPosition::UpperRight)
                .draw()?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn panel() -> Panel {
        Panel {
            title: "a sine".into(),
            x_label: "t (s)".into(),
            y_label: "y (m)".into(),
            series: vec![
                Series {
                    label: "sin".into(),
                    points: (0..100).map(|i| (i as f64 * 0.1, (i as f64 * 0.1).sin())).collect(),
                },
                Series {
                    label: "gap".into(),
                    points: vec![(0.0, 0.5), (1.0, f64::NAN), (2.0, 0.2), (3.0, 0.1)],
                },
            ],
            equal_axes: false,
        }
    }

    #[test]
    fn png_and_svg_are_written_with_text() {
        let dir = std::env::temp_dir().join(format!("pbvs-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let png = dir.join("f.png");
        draw(&png, "test figure", &[panel(), panel()]).unwrap();
        let bytes = std::fs::read(&png).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        let svg = dir.join("f.svg");
        draw(&svg, "test figure", &[panel()]).unwrap();
        let text = std::fs::read_to_string(&svg).unwrap();
        assert!(text.contains("<svg") && text.contains("a sine") && text.contains("t (s)"));
    }

    #[test]
    fn bad_requests_are_errors() {
        let dir = std::env::temp_dir();
        assert!(matches!(draw(&dir.join("f.jpg"), "x", &[panel()]), Err(PlotError::Extension(_))));
        let mut empty = panel();
        empty.series = vec![Series { label: "nothing".into(), points: vec![(0.0, f64::NAN)] }];
        assert!(matches!(draw(&dir.join("e.png"), "x", &[empty]), Err(PlotError::Empty(_))));
        let r = draw(Path::new("/nonexistent/dir/f.png"), "x", &[panel()]);
        assert!(matches!(r, Err(PlotError::Backend { .. })), "{r:?}");
    }
}
