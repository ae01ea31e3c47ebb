//! Figures drawn with [plotters]: axes with readable ticks, axis titles, legends and a
//! bundled font (a DejaVu Sans subset, `assets/fonts/`), rendered to a PNG raster
//! ([`Figure::to_canvas`]) or to SVG ([`Figure::to_svg`]).
//!
//! A [`Figure`] is one or more [`Panel`]s stacked top to bottom; a panel is a set of
//! [`Mark`]s in data coordinates, optionally over a gray raster sampled in data coordinates
//! (a sonar frame placed by a pose). The plot functions of the pipelines (CML map, errors,
//! innovations and mosaic; VISTA's detection performance; MATRIX's top view) build figures;
//! the overlay canvas ([`crate::draw`]) stays for pixel-exact overlays on images.

use crate::draw::{Canvas, Rgb};
use crate::error::ImageError;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::{ReverseCoordTranslate, Shift};
use plotters::prelude::*;
use std::sync::Once;

/// The bundled font (DejaVu Sans, subset to ASCII, a few symbols and Greek; licence in
/// `assets/fonts/LICENSE`).
/// Where a panel's legend goes.
pub use plotters::chart::SeriesLabelPosition as LegendPosition;

const FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans-subset.ttf");
const FAMILY: &str = "sans-serif";

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // the bytes are a valid font (checked by the tests); a failure leaves text
        // undrawable, which the render reports as an error instead of panicking
        let _ = plotters::style::register_font(FAMILY, FontStyle::Normal, FONT);
    });
}

/// A gray raster in data coordinates: `sample(x, y)` is the value at a data point, `None`
/// outside the image (left at the panel's background).
pub type Raster<'a> = Box<dyn Fn(f64, f64) -> Option<u8> + 'a>;

/// One thing drawn in a panel, in data coordinates.
#[derive(Clone, Debug)]
pub enum Mark {
    /// A polyline; NaN points break it.
    Line {
        /// Data points.
        points: Vec<(f64, f64)>,
        /// Colour.
        color: Rgb,
        /// Stroke width, pixels.
        width: u32,
        /// Legend entry (none: not in the legend).
        label: Option<String>,
    },
    /// Filled dots of `radius` pixels.
    Dots {
        /// Data points.
        points: Vec<(f64, f64)>,
        /// Colour.
        color: Rgb,
        /// Radius, pixels.
        radius: u32,
        /// Legend entry (none: not in the legend).
        label: Option<String>,
    },
    /// Ring markers of `radius` pixels.
    Rings {
        /// Data points.
        points: Vec<(f64, f64)>,
        /// Colour.
        color: Rgb,
        /// Radius, pixels.
        radius: u32,
    },
    /// Crosses of half-size `size` pixels.
    Crosses {
        /// Data points.
        points: Vec<(f64, f64)>,
        /// Colour.
        color: Rgb,
        /// Size, pixels (font size for text).
        size: u32,
        /// Legend entry (none: not in the legend).
        label: Option<String>,
    },
    /// Square markers of half-size `size` pixels.
    Squares {
        /// Data points.
        points: Vec<(f64, f64)>,
        /// Colour.
        color: Rgb,
        /// Half-size, pixels.
        size: i32,
    },
    /// A closed outline (ellipses are given as polygons, see [`ellipse`]).
    Outline {
        /// Vertices, data coordinates.
        points: Vec<(f64, f64)>,
        /// Colour.
        color: Rgb,
    },
    /// Text whose left baseline is `dx, dy` pixels from `at`.
    Text {
        /// Anchor, data coordinates.
        at: (f64, f64),
        /// The text.
        text: String,
        /// Colour.
        color: Rgb,
        /// Size, pixels (font size for text).
        size: u32,
        /// Pixel offset of the text from the anchor.
        offset: (i32, i32),
    },
}

impl Mark {
    /// A polyline with a legend entry.
    pub fn line(points: Vec<(f64, f64)>, color: Rgb, label: &str) -> Self {
        Mark::Line {
            points,
            color,
            width: 2,
            label: (!label.is_empty()).then(|| label.to_string()),
        }
    }
}

/// One set of axes.
pub struct Panel<'a> {
    /// Caption above the axes.
    pub title: String,
    /// Axis titles (with units).
    pub x_label: String,
    /// See `x_label`.
    pub y_label: String,
    /// Data ranges (widened when empty; for `equal`, widened to one scale on both axes).
    pub x: (f64, f64),
    /// See `x`.
    pub y: (f64, f64),
    /// Same scale on both axes (maps, top views).
    pub equal: bool,
    /// The plot area's background.
    pub background: Rgb,
    /// A gray image under the marks, sampled at each plot-area pixel.
    pub raster: Option<Raster<'a>>,
    /// What is drawn, in order.
    pub marks: Vec<Mark>,
    /// Where the legend goes (only drawn when a mark has a label).
    pub legend: LegendPosition,
}

impl<'a> Panel<'a> {
    /// An empty panel over `x × y` on a white background.
    pub fn new(title: &str, x_label: &str, y_label: &str, x: (f64, f64), y: (f64, f64)) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            x,
            y,
            equal: false,
            background: crate::draw::WHITE,
            raster: None,
            marks: Vec::new(),
            legend: LegendPosition::UpperRight,
        }
    }
}

/// Panels stacked top to bottom in a `width × height` figure.
pub struct Figure<'a> {
    /// Size in pixels.
    pub width: u32,
    /// See `width`.
    pub height: u32,
    /// The panels, top to bottom, each an equal share of the height.
    pub panels: Vec<Panel<'a>>,
}

/// Polygon (48 points) of the ellipse with centre `c`, semi-axes `a`, `b` and the angle
/// `angle` (rad, counter-clockwise from +x) of the `a` axis.
pub fn ellipse(c: (f64, f64), a: f64, b: f64, angle: f64) -> Vec<(f64, f64)> {
    let (s, co) = angle.sin_cos();
    (0..48)
        .map(|k| {
            let t = std::f64::consts::TAU * k as f64 / 48.0;
            let (u, v) = (a * t.cos(), b * t.sin());
            (c.0 + co * u - s * v, c.1 + s * u + co * v)
        })
        .collect()
}

/// A non-empty range: an empty or non-finite one becomes ±1 around its value (or 0..1).
fn widen(r: (f64, f64)) -> (f64, f64) {
    let (a, b) = r;
    if !a.is_finite() || !b.is_finite() {
        return (0.0, 1.0);
    }
    if (b - a).abs() < 1e-12 {
        (a - 1.0, b + 1.0)
    } else {
        (a.min(b), a.max(b))
    }
}

/// Widens the shorter of `x`, `y` so that one data unit has the same length in pixels on
/// both axes of a `w × h` pixel plot area.
fn equalise(x: (f64, f64), y: (f64, f64), w: f64, h: f64) -> ((f64, f64), (f64, f64)) {
    let sx = (x.1 - x.0) / w.max(1.0);
    let sy = (y.1 - y.0) / h.max(1.0);
    if sx > sy {
        let (c, half) = (0.5 * (y.0 + y.1), 0.5 * sx * h);
        (x, (c - half, c + half))
    } else {
        let (c, half) = (0.5 * (x.0 + x.1), 0.5 * sy * w);
        ((c - half, c + half), y)
    }
}

fn rgb(c: Rgb) -> RGBColor {
    RGBColor(c[0], c[1], c[2])
}

type Err<DB> = DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>;
type Chart<'b, DB> = ChartContext<'b, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

fn build<'b, DB: DrawingBackend>(
    area: &'b DrawingArea<DB, Shift>,
    p: &Panel,
    x: (f64, f64),
    y: (f64, f64),
) -> Result<Chart<'b, DB>, Err<DB>> {
    ChartBuilder::on(area)
        .caption(&p.title, (FAMILY, 15))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(58)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    root: &DrawingArea<DB, Shift>,
    p: &Panel,
) -> Result<(), Err<DB>> {
    let (mut x, mut y) = (widen(p.x), widen(p.y));
    if p.equal {
        let probe = build(area, p, x, y)?;
        let (w, h) = probe.plotting_area().dim_in_pixel();
        (x, y) = equalise(x, y, w as f64, h as f64);
        area.fill(&WHITE)?;
    }
    let mut chart = build(area, p, x, y)?;
    let (xr, yr) = chart.plotting_area().get_pixel_range();
    root.draw(&Rectangle::new(
        [(xr.start, yr.start), (xr.end - 1, yr.end - 1)],
        rgb(p.background).filled(),
    ))?;
    if let Some(sample) = &p.raster {
        let spec = chart.as_coord_spec().clone();
        for py in yr.clone() {
            for px in xr.clone() {
                let v = spec
                    .reverse_translate((px, py))
                    .and_then(|(wx, wy)| sample(wx, wy));
                if let Some(v) = v {
                    root.draw_pixel((px, py), &RGBColor(v, v, v))?;
                }
            }
        }
    }
    // over a raster only a faint coarse grid, so the image stays readable
    let (light, bold) = if p.raster.is_some() {
        (TRANSPARENT, RGBColor(160, 160, 160).mix(0.25))
    } else {
        (
            RGBColor(200, 200, 200).mix(0.35),
            RGBColor(160, 160, 160).mix(0.5),
        )
    };
    let (fx, fy) = (tick_format(x.1 - x.0), tick_format(y.1 - y.0));
    chart
        .configure_mesh()
        .x_desc(&p.x_label)
        .y_desc(&p.y_label)
        .x_label_formatter(&fx)
        .y_label_formatter(&fy)
        .label_style((FAMILY, 12))
        .axis_desc_style((FAMILY, 13))
        .light_line_style(light)
        .bold_line_style(bold)
        .draw()?;
    let mut labelled = false;
    for m in &p.marks {
        labelled |= draw_mark(&mut chart, m)?;
    }
    if labelled {
        chart
            .configure_series_labels()
            .position(p.legend.clone())
            .label_font((FAMILY, 12))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()?;
    }
    Ok(())
}

/// Tick labels for an axis spanning `span`: enough decimals for about ten ticks, and no
/// negative zero.
fn tick_format(span: f64) -> impl Fn(&f64) -> String {
    let decimals = (-(span.abs().max(1e-12) / 10.0).log10().floor()).clamp(0.0, 6.0) as usize;
    move |v: &f64| {
        let s = format!("{v:.decimals$}");
        match s.strip_prefix('-') {
            Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
            _ => s,
        }
    }
}

/// Splits a polyline at non-finite points.
fn runs(points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    let mut out = vec![Vec::new()];
    for &(a, b) in points {
        if a.is_finite() && b.is_finite() {
            out.last_mut().expect("non-empty").push((a, b));
        } else if !out.last().expect("non-empty").is_empty() {
            out.push(Vec::new());
        }
    }
    out.retain(|r| !r.is_empty());
    out
}

fn finite(points: &[(f64, f64)]) -> impl Iterator<Item = (f64, f64)> + '_ {
    points
        .iter()
        .copied()
        .filter(|(a, b)| a.is_finite() && b.is_finite())
}

/// Draws one mark; true when it added a legend entry.
fn draw_mark<DB: DrawingBackend>(chart: &mut Chart<DB>, m: &Mark) -> Result<bool, Err<DB>> {
    let legend = |label: &Option<String>| label.clone();
    match m {
        Mark::Line {
            points,
            color,
            width,
            label,
        } => {
            let style = rgb(*color).stroke_width(*width);
            let mut first = true;
            for r in runs(points) {
                let a = chart.draw_series(LineSeries::new(r, style))?;
                if let (true, Some(l)) = (first, legend(label)) {
                    a.label(l)
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
                }
                first = false;
            }
            Ok(label.is_some() && !first)
        }
        Mark::Dots {
            points,
            color,
            radius,
            label,
        } => {
            let c = rgb(*color);
            let r = *radius;
            let a = chart.draw_series(finite(points).map(|p| Circle::new(p, r, c.filled())))?;
            if let Some(l) = legend(label) {
                a.label(l)
                    .legend(move |(x, y)| Circle::new((x + 10, y), r.max(3), c.filled()));
            }
            Ok(label.is_some())
        }
        Mark::Rings {
            points,
            color,
            radius,
        } => {
            let c = rgb(*color).stroke_width(2);
            chart.draw_series(finite(points).map(|p| Circle::new(p, *radius, c)))?;
            Ok(false)
        }
        Mark::Crosses {
            points,
            color,
            size,
            label,
        } => {
            let c = rgb(*color).stroke_width(2);
            let s = *size;
            let a = chart.draw_series(finite(points).map(|p| Cross::new(p, s, c)))?;
            if let Some(l) = legend(label) {
                a.label(l)
                    .legend(move |(x, y)| Cross::new((x + 10, y), s, c));
            }
            Ok(label.is_some())
        }
        Mark::Squares {
            points,
            color,
            size,
        } => {
            let c = rgb(*color).stroke_width(2);
            let s = *size;
            chart.draw_series(
                finite(points).map(|p| EmptyElement::at(p) + Rectangle::new([(-s, -s), (s, s)], c)),
            )?;
            Ok(false)
        }
        Mark::Outline { points, color } => {
            let mut pts: Vec<(f64, f64)> = finite(points).collect();
            if let Some(&f) = pts.first() {
                pts.push(f);
            }
            chart.draw_series(std::iter::once(PathElement::new(
                pts,
                rgb(*color).stroke_width(1),
            )))?;
            Ok(false)
        }
        Mark::Text {
            at,
            text,
            color,
            size,
            offset,
        } => {
            if at.0.is_finite() && at.1.is_finite() {
                let style = (FAMILY, *size).into_font().color(&rgb(*color));
                let (dx, dy) = *offset;
                chart.draw_series(std::iter::once(
                    EmptyElement::at(*at)
                        + plotters::element::Text::new(text.clone(), (dx, dy), style),
                ))?;
            }
            Ok(false)
        }
    }
}

fn draw_figure<DB: DrawingBackend>(
    f: &Figure,
    root: DrawingArea<DB, Shift>,
) -> Result<(), Err<DB>> {
    root.fill(&WHITE)?;
    let n = f.panels.len().max(1);
    let areas = root.split_evenly((n, 1));
    for (p, a) in f.panels.iter().zip(&areas) {
        draw_panel(a, &root, p)?;
    }
    root.present()
}

impl Figure<'_> {
    fn error(&self, e: impl std::fmt::Display) -> ImageError {
        ImageError::Chart {
            what: self
                .panels
                .first()
                .map_or_else(|| "figure".to_string(), |p| p.title.clone()),
            reason: e.to_string(),
        }
    }

    /// Renders the figure into an RGB canvas (for PNG).
    pub fn to_canvas(&self) -> Result<Canvas, ImageError> {
        register_font();
        let (w, h) = (self.width.max(16), self.height.max(16));
        let mut c = Canvas::new(w as usize, h as usize, crate::draw::WHITE);
        {
            let root = BitMapBackend::with_buffer(&mut c.rgb, (w, h)).into_drawing_area();
            draw_figure(self, root).map_err(|e| self.error(e))?;
        }
        Ok(c)
    }

    /// Renders the figure as an SVG document (a raster layer becomes one rectangle per
    /// pixel, so keep rasters to PNG).
    pub fn to_svg(&self) -> Result<String, ImageError> {
        register_font();
        let mut s = String::new();
        {
            let root = SVGBackend::with_string(&mut s, (self.width.max(16), self.height.max(16)))
                .into_drawing_area();
            draw_figure(self, root).map_err(|e| self.error(e))?;
        }
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::draw::{BLUE, RED};

    fn figure() -> Figure<'static> {
        let mut p = Panel::new("test chart ±1σ", "time (s)", "m", (0.0, 10.0), (-1.0, 1.0));
        let pts: Vec<(f64, f64)> = (0..=100)
            .map(|i| (0.1 * i as f64, (0.1 * i as f64).sin()))
            .collect();
        p.marks.push(Mark::line(pts, BLUE, "error"));
        p.marks
            .push(Mark::line(vec![(0.0, 0.5), (10.0, 0.5)], RED, "bound"));
        Figure {
            width: 400,
            height: 300,
            panels: vec![p],
        }
    }

    #[test]
    fn the_bundled_font_parses() {
        assert!(plotters::style::register_font("vigil-test", FontStyle::Normal, FONT).is_ok());
    }

    #[test]
    fn a_chart_draws_its_series_text_and_is_deterministic() {
        let a = figure().to_canvas().unwrap();
        let b = figure().to_canvas().unwrap();
        assert_eq!(a.rgb, b.rgb, "rendering must be deterministic");
        let count = |c: Rgb| a.rgb.chunks(3).filter(|p| p == &c.as_slice()).count();
        assert!(
            count(BLUE) > 300,
            "the blue series is drawn: {}",
            count(BLUE)
        );
        assert!(count(RED) > 300, "the red bound is drawn: {}", count(RED));
        // text (title, ticks, labels) puts dark antialiased pixels outside the plot area
        let dark_top = (0..30 * 400)
            .filter(|&i| a.rgb[3 * i] < 100 && a.rgb[3 * i + 2] < 100)
            .count();
        assert!(dark_top > 50, "the title is drawn: {dark_top} dark pixels");
    }

    #[test]
    fn svg_has_the_title_and_the_series() {
        let s = figure().to_svg().unwrap();
        assert!(s.starts_with("<svg"), "{}", &s[..40.min(s.len())]);
        assert!(s.contains("test chart ±1σ"));
        assert!(s.contains("<polyline"), "series drawn as polylines");
    }

    #[test]
    fn equal_axes_use_one_scale_and_the_raster_is_sampled() {
        let mut p = Panel::new("map", "x (m)", "y (m)", (0.0, 10.0), (0.0, 2.0));
        p.equal = true;
        p.raster = Some(Box::new(|x, y| {
            ((0.0..=1.0).contains(&x) && (0.0..=1.0).contains(&y)).then_some(200)
        }));
        let f = Figure {
            width: 500,
            height: 500,
            panels: vec![p],
        };
        let c = f.to_canvas().unwrap();
        let grey = c.rgb.chunks(3).filter(|p| p == &[200, 200, 200]).count();
        // a 1 m square at equal scale over a ~10 m wide area of ~420 px: about 42² px
        assert!((900..2500).contains(&grey), "raster pixels: {grey}");
    }

    #[test]
    fn tick_labels_have_sensible_decimals_and_no_negative_zero() {
        let f = tick_format(0.16);
        assert_eq!(f(&0.04), "0.04");
        assert_eq!(f(&-0.0001), "0.00");
        assert_eq!(tick_format(400.0)(&-150.0), "-150");
        assert_eq!(tick_format(8.0)(&2.5), "2.5");
    }

    #[test]
    fn ellipse_points_lie_on_the_ellipse() {
        for (x, y) in ellipse((1.0, 2.0), 3.0, 1.0, 0.5) {
            let (dx, dy) = (x - 1.0, y - 2.0);
            let (s, c) = 0.5f64.sin_cos();
            let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
            assert!(((u / 3.0).powi(2) + v.powi(2) - 1.0).abs() < 1e-9);
        }
    }
}
