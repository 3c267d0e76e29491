//! Drawing a [`Figure`] with plotters onto a bitmap or SVG backend.
//!
//! This file holds the figure as a whole (validation, the title, the grid of panels) and
//! the types the parts share; [`panel`] plans and draws one panel, [`series`] its series and
//! legend, [`annotate`] its annotations, [`fit`] makes text fit its width, and [`raster`]
//! turns the drawing into a PNG.

mod annotate;
mod fit;
mod panel;
mod raster;
mod series;

use annotate::*;
use panel::*;
use raster::*;
use series::*;

use plotters::coord::ranged1d::{AsRangedCoord, Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::decimate::{finite, finite_log_y, prepare_series, MAX_POINTS_PER_SERIES};
use crate::legend::{place, Metrics, Placement};
use crate::scale::{bounds, equalize, format_linear, format_log, pad_linear, pad_log, tick_step};
use crate::{font, Annotation, Figure, Panel, PlotError, Rgb, Series, Style};

impl Figure {
    /// Renders the figure as a PNG file's bytes.
    pub fn render_png(&self) -> Result<Vec<u8>, PlotError> {
        crate::render::render_png(self)
    }

    /// Renders the figure as an SVG document.
    pub fn render_svg(&self) -> Result<String, PlotError> {
        crate::render::render_svg(self)
    }
}

/// Maximum number of labelled ticks on the x and y axes.
const X_TICKS: usize = 10;
const Y_TICKS: usize = 8;
/// Largest share of the plot height given up above the data to make room for a legend that
/// would otherwise cover curves; shorter panels let the (translucent) legend overlap instead.
const MAX_HEADROOM_FRACTION: f64 = 0.35;
/// Largest share of a panel's width a legend beside the axes may take; a wider legend stays
/// inside, over the data.
const MAX_OUTSIDE_LEGEND_FRACTION: f64 = 0.3;
/// Markers drawn on a [`Style::LineWithMarkers`] series.
const MARKERS_PER_SERIES: usize = 16;

/// Sizes derived from the figure size, so a larger figure gets proportionally larger text.
#[derive(Debug, Clone, Copy)]
struct Theme {
    /// Supersampling factor: the bitmap is drawn this many times larger, then averaged down.
    ss: u32,
    scale: f64,
    title: f64,
    panel_title: f64,
    label: f64,
    tick: f64,
    legend: f64,
}

impl Theme {
    fn new(figure: &Figure, ss: u32) -> Self {
        let area = f64::from(figure.width_px) * f64::from(figure.height_px);
        let reference = f64::from(Figure::DEFAULT_WIDTH_PX) * f64::from(Figure::DEFAULT_HEIGHT_PX);
        let scale = (area / reference).sqrt().clamp(0.4, 4.0) * f64::from(ss);
        Self {
            ss,
            scale,
            title: 46.0 * scale,
            panel_title: 36.0 * scale,
            label: 32.0 * scale,
            tick: 28.0 * scale,
            legend: 28.0 * scale,
        }
    }

    /// A theme length (given for the default figure size) in drawing pixels.
    fn px(&self, base: f64) -> u32 {
        (base * self.scale).round().max(1.0) as u32
    }

    /// A length the caller gave in output pixels, in drawing pixels.
    fn user(&self, px: u32) -> u32 {
        px.saturating_mul(self.ss)
    }

    fn font(&self, size: f64) -> FontDesc<'static> {
        FontDesc::new(FontFamily::Name(font::FAMILY), size, FontStyle::Normal)
    }
}

fn color(c: Rgb) -> RGBColor {
    RGBColor(c.r, c.g, c.b)
}

fn validate(figure: &Figure) -> Result<(), PlotError> {
    let min_px = Figure::MIN_SIDE_PX;
    if figure.width_px < min_px || figure.height_px < min_px {
        return Err(PlotError::SizeTooSmall {
            width_px: figure.width_px,
            height_px: figure.height_px,
            min_px,
        });
    }
    if figure.columns == 0 {
        return Err(PlotError::ZeroColumns);
    }
    for panel in &figure.panels {
        for (axis, range) in [("x_range", panel.x_range), ("y_range", panel.y_range)] {
            if let Some((lo, hi)) = range {
                if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                    return Err(PlotError::InvalidRange {
                        panel: panel.title.clone(),
                        axis,
                        lo,
                        hi,
                    });
                }
            }
        }
        if panel.log_y {
            if let Some((lo, _)) = panel.y_range {
                if lo <= 0.0 {
                    return Err(PlotError::NonPositiveLogRange {
                        panel: panel.title.clone(),
                        lo,
                    });
                }
            }
            if panel.equal_aspect {
                return Err(PlotError::EqualAspectWithLogY {
                    panel: panel.title.clone(),
                });
            }
        }
    }
    Ok(())
}

/// Renders the figure into PNG file bytes.
pub(crate) fn render_png(figure: &Figure) -> Result<Vec<u8>, PlotError> {
    validate(figure)?;
    font::ensure_registered()?;
    let (w, h) = (figure.width_px, figure.height_px);
    let (big_w, big_h) = (w * SUPERSAMPLING, h * SUPERSAMPLING);
    let mut big = vec![0u8; big_w as usize * big_h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut big, (big_w, big_h)).into_drawing_area();
        draw_figure(&root, figure, &Theme::new(figure, SUPERSAMPLING))?;
        root.present().map_err(PlotError::draw)?;
    }
    let rgb = downsample(&big, w, h, SUPERSAMPLING);
    encode_png(&rgb, w, h)
}

/// Renders the figure into an SVG document.
pub(crate) fn render_svg(figure: &Figure) -> Result<String, PlotError> {
    validate(figure)?;
    font::ensure_registered()?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (figure.width_px, figure.height_px))
            .into_drawing_area();
        draw_figure(&root, figure, &Theme::new(figure, 1))?;
        root.present().map_err(PlotError::draw)?;
    }
    Ok(svg)
}

fn centered(font: FontDesc<'_>, c: RGBColor) -> TextStyle<'_> {
    font.color(&c).pos(Pos::new(HPos::Center, VPos::Center))
}

/// Line height of fitted text, drawing pixels.
fn line_height(f: &fit::Fitted) -> u32 {
    (f.size * 1.25).round() as u32
}

/// Height of a strip holding `f`: `one_line` for one line, one line height more per line.
fn stacked_strip(f: &fit::Fitted, one_line: f64) -> u32 {
    one_line.round() as u32 + line_height(f) * (f.lines.len().max(1) as u32 - 1)
}

/// Draws the lines of `f` centred on `(x, mid_y)`, one below the other.
fn draw_lines<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    f: &fit::Fitted,
    style: &TextStyle<'_>,
    (x, mid_y): (i32, u32),
) -> Result<(), PlotError> {
    let h = line_height(f) as i32;
    let first = mid_y as i32 - (f.lines.len() as i32 - 1) * h / 2;
    for (k, line) in f.lines.iter().enumerate() {
        area.draw_text(line, style, (x, first + k as i32 * h))
            .map_err(PlotError::draw)?;
    }
    Ok(())
}

fn draw_figure<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    figure: &Figure,
    theme: &Theme,
) -> Result<(), PlotError> {
    root.fill(&WHITE).map_err(PlotError::draw)?;
    let (w, _) = root.dim_in_pixel();
    let body = if figure.title.is_empty() {
        root.clone()
    } else {
        let fitted = fit::fit(
            &figure.title,
            theme.title,
            FontStyle::Bold,
            w.saturating_sub(2 * theme.px(16.0)),
            2,
        );
        let strip = stacked_strip(&fitted, theme.title * 1.6);
        let (top, body) = root.split_vertically(strip);
        let font = FontDesc::new(FontFamily::Name(font::FAMILY), fitted.size, FontStyle::Bold);
        draw_lines(
            &top,
            &fitted,
            &centered(font, BLACK),
            ((w / 2) as i32, strip / 2),
        )?;
        body
    };
    if figure.panels.is_empty() {
        let (bw, bh) = body.dim_in_pixel();
        body.draw_text(
            "no data",
            &centered(theme.font(theme.label), RGBColor(120, 120, 120)),
            ((bw / 2) as i32, (bh / 2) as i32),
        )
        .map_err(PlotError::draw)?;
        return Ok(());
    }
    let columns = figure.columns.min(figure.panels.len()).max(1);
    let rows = figure.panels.len().div_ceil(columns);
    let cells = body.split_evenly((rows, columns));
    let mut plans = Vec::with_capacity(figure.panels.len());
    for (panel, cell) in figure.panels.iter().zip(cells.iter()) {
        plans.push(plan_panel(cell, panel, theme)?);
    }
    // Panels stacked in one column share the y-label width, so their plot areas line up.
    let mut column_label_area = vec![0u32; columns];
    for (i, plan) in plans.iter().enumerate() {
        let c = &mut column_label_area[i % columns];
        *c = (*c).max(plan.y_label_area);
    }
    for (i, plan) in plans.into_iter().enumerate() {
        draw_plan(plan, column_label_area[i % columns], theme)?;
    }
    Ok(())
}

/// Pixel layout of one panel's chart area.
#[derive(Debug, Clone, Copy)]
struct Layout {
    margin: u32,
    x_label_area: u32,
    y_label_area: u32,
    x_ticks: usize,
    y_ticks: usize,
}

/// A series after gap splitting and decimation.
struct Prepared<'s> {
    series: &'s Series,
    runs: Vec<Vec<(f64, f64)>>,
}

fn text_width(font: &FontDesc<'_>, text: &str) -> u32 {
    font.box_size(text).map(|(w, _)| w).unwrap_or(0)
}

/// Everything about a panel that is known before the shared column layout is fixed.
struct Plan<'p, DB: DrawingBackend> {
    area: DrawingArea<DB, Shift>,
    panel: &'p Panel,
    prepared: Vec<Prepared<'p>>,
    has_data: bool,
    x: (f64, f64),
    y: (f64, f64),
    /// Pixels to keep clear inside the plot edges (for circles drawn at data points).
    edge_px: u32,
    margin: u32,
    x_label_area: u32,
    /// Width the y tick labels and axis description need.
    y_label_area: u32,
    y_ticks: usize,
}

impl<DB: DrawingBackend> Plan<'_, DB> {
    fn plot_dims(&self, y_label_area: u32) -> (u32, u32) {
        let (w, h) = self.area.dim_in_pixel();
        (
            w.saturating_sub(2 * self.margin + y_label_area),
            h.saturating_sub(2 * self.margin + self.x_label_area),
        )
    }

    /// Final x and y ranges for a given y-label width: edge room for circles, then equal
    /// aspect if asked for.
    fn ranges(&self, y_label_area: u32) -> ((f64, f64), (f64, f64)) {
        let (pw, ph) = self.plot_dims(y_label_area);
        let widen = |(lo, hi): (f64, f64), fixed: bool, px: u32| {
            let room = f64::from(px) - 2.0 * f64::from(self.edge_px);
            if fixed || self.edge_px == 0 || room <= 0.0 {
                return (lo, hi);
            }
            let pad = (hi - lo) * f64::from(self.edge_px) / room;
            (lo - pad, hi + pad)
        };
        let x = widen(self.x, self.panel.x_range.is_some(), pw);
        let y = if self.panel.log_y {
            self.y
        } else {
            widen(self.y, self.panel.y_range.is_some(), ph)
        };
        if self.panel.equal_aspect {
            equalize(x, y, pw, ph)
        } else {
            (x, y)
        }
    }
}

struct PanelCtx<'a> {
    panel: &'a Panel,
    theme: &'a Theme,
    layout: Layout,
    prepared: &'a [Prepared<'a>],
    has_data: bool,
    x: (f64, f64),
    /// Where the legend goes, its sizes and its entries (shortened to fit).
    legend: Option<(Placement, Metrics, Vec<String>)>,
}

type Chart<'a, DB, Y> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, Y>>;

/// Pixel sizes used to draw one series (and its legend swatch).
#[derive(Debug, Clone, Copy)]
struct Pen {
    color: RGBColor,
    width: u32,
    dash: u32,
    gap: u32,
    marker_r: u32,
    point_r: u32,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_names_the_field() {
        let f = Figure::new("t").with_size_px(10, 1000);
        let e = render_png(&f).unwrap_err();
        assert!(e.to_string().contains("width_px"), "{e}");
        let f = Figure::new("t").with_columns(0);
        assert!(matches!(render_svg(&f), Err(PlotError::ZeroColumns)));
        let f = Figure::new("t").with_panel(Panel::new("p", "x", "y").with_x_range(1.0, 1.0));
        let e = render_svg(&f).unwrap_err();
        assert!(e.to_string().contains("x_range"), "{e}");
        let f = Figure::new("t").with_panel(
            Panel::new("p", "x", "y")
                .with_log_y()
                .with_y_range(0.0, 1.0),
        );
        assert!(matches!(
            render_svg(&f),
            Err(PlotError::NonPositiveLogRange { .. })
        ));
        let f =
            Figure::new("t").with_panel(Panel::new("p", "x", "y").with_log_y().with_equal_aspect());
        assert!(matches!(
            render_svg(&f),
            Err(PlotError::EqualAspectWithLogY { .. })
        ));
    }
}
