//! Drawing a [`Figure`] with plotters onto a bitmap or SVG backend.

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

/// Maximum number of labelled ticks on the x and y axes.
const X_TICKS: usize = 10;
const Y_TICKS: usize = 8;
/// Largest share of the plot height given up above the data to make room for a legend that
/// would otherwise cover curves; shorter panels let the (translucent) legend overlap instead.
const MAX_HEADROOM_FRACTION: f64 = 0.35;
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

/// plotters' bitmap backend does not anti-alias lines; drawing at this factor and averaging
/// blocks of pixels does.
const SUPERSAMPLING: u32 = 2;

/// Averages `factor × factor` blocks of an RGB image of `(w * factor) × (h * factor)` pixels.
fn downsample(big: &[u8], w: u32, h: u32, factor: u32) -> Vec<u8> {
    let (w, h, f) = (w as usize, h as usize, factor as usize);
    let big_w = w * f;
    let mut out = vec![0u8; w * h * 3];
    let n = (f * f) as u32;
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let mut sum = 0u32;
                for dy in 0..f {
                    let row = (y * f + dy) * big_w;
                    for dx in 0..f {
                        sum += u32::from(big[(row + x * f + dx) * 3 + c]);
                    }
                }
                out[(y * w + x) * 3 + c] = ((sum + n / 2) / n) as u8;
            }
        }
    }
    out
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

fn encode_png(rgb: &[u8], width: u32, height: u32) -> Result<Vec<u8>, PlotError> {
    let mut out = Vec::new();
    {
        let mut encoder = png::Encoder::new(&mut out, width, height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        // 144 dpi: the default size is meant to be shown at half its pixel size.
        encoder.set_pixel_dims(Some(png::PixelDimensions {
            xppu: 5669,
            yppu: 5669,
            unit: png::Unit::Meter,
        }));
        let mut writer = encoder
            .write_header()
            .map_err(|e| PlotError::Encode(e.to_string()))?;
        writer
            .write_image_data(rgb)
            .map_err(|e| PlotError::Encode(e.to_string()))?;
        writer
            .finish()
            .map_err(|e| PlotError::Encode(e.to_string()))?;
    }
    Ok(out)
}

fn centered(font: FontDesc<'_>, c: RGBColor) -> TextStyle<'_> {
    font.color(&c).pos(Pos::new(HPos::Center, VPos::Center))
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
        let strip = (theme.title * 1.6).round() as u32;
        let (top, body) = root.split_vertically(strip);
        let style = FontDesc::new(FontFamily::Name(font::FAMILY), theme.title, FontStyle::Bold)
            .color(&BLACK)
            .pos(Pos::new(HPos::Center, VPos::Center));
        top.draw_text(&figure.title, &style, ((w / 2) as i32, (strip / 2) as i32))
            .map_err(PlotError::draw)?;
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

fn plan_panel<'p, DB: DrawingBackend>(
    cell: &DrawingArea<DB, Shift>,
    panel: &'p Panel,
    theme: &Theme,
) -> Result<Plan<'p, DB>, PlotError> {
    let area = if panel.title.is_empty() {
        cell.clone()
    } else {
        let (cw, _) = cell.dim_in_pixel();
        let strip = (theme.panel_title * 1.5).round() as u32;
        let (top, rest) = cell.split_vertically(strip);
        top.draw_text(
            &panel.title,
            &centered(theme.font(theme.panel_title), BLACK),
            ((cw / 2) as i32, (strip / 2 + theme.px(4.0) / 2) as i32),
        )
        .map_err(PlotError::draw)?;
        rest
    };

    let keep = if panel.log_y { finite_log_y } else { finite };
    let prepared: Vec<Prepared<'p>> = panel
        .series
        .iter()
        .map(|s| Prepared {
            series: s,
            runs: prepare_series(&s.points, keep, MAX_POINTS_PER_SERIES),
        })
        .collect();
    let anchors: Vec<(f64, f64)> = panel
        .annotations
        .iter()
        .flat_map(Annotation::anchor_points)
        .filter(|&p| keep(p))
        .collect();
    let extent = bounds(
        prepared
            .iter()
            .flat_map(|p| p.runs.iter().flatten().copied())
            .chain(anchors.iter().copied()),
    );
    let edge_px = panel
        .annotations
        .iter()
        .map(|a| match a {
            Annotation::Circle { radius_px, .. } => theme.user(*radius_px) + theme.px(4.0),
            _ => 0,
        })
        .max()
        .unwrap_or(0);

    let x = match (panel.x_range, extent) {
        (Some(r), _) => r,
        (None, Some([ex, _])) => pad_linear(ex),
        (None, None) => (0.0, 1.0),
    };
    let y = match (panel.y_range, extent, panel.log_y) {
        (Some(r), _, _) => r,
        (None, Some([_, ey]), false) => pad_linear(ey),
        (None, Some([_, ey]), true) => pad_log(ey),
        (None, None, false) => (0.0, 1.0),
        (None, None, true) => (1.0, 10.0),
    };

    let desc_room = (theme.label * 1.5).round() as u32;
    let x_label_area = if panel.hide_axes {
        0
    } else {
        (theme.tick * 1.3).round() as u32 + desc_room
    };
    let mut plan = Plan {
        area,
        panel,
        prepared,
        has_data: extent.is_some(),
        x,
        y,
        edge_px,
        margin: theme.px(16.0),
        x_label_area,
        y_label_area: 0,
        y_ticks: Y_TICKS,
    };
    let (_, ph) = plan.plot_dims(0);
    plan.y_ticks = ((f64::from(ph) / (theme.tick * 2.2)) as usize).clamp(3, Y_TICKS);
    if !panel.hide_axes {
        let tick_font = theme.font(theme.tick);
        let label_width = |y: (f64, f64)| {
            y_tick_extremes(y, panel.log_y, plan.y_ticks)
                .iter()
                .map(|s| text_width(&tick_font, s))
                .max()
                .unwrap_or(0)
                + theme.px(14.0)
                + desc_room
        };
        // Equal aspect may widen y, so measure the labels of the widened range too.
        let first = label_width(plan.y);
        let (_, widened) = plan.ranges(first);
        plan.y_label_area = first.max(label_width(widened));
    }
    Ok(plan)
}

fn draw_plan<DB: DrawingBackend>(
    plan: Plan<'_, DB>,
    y_label_area: u32,
    theme: &Theme,
) -> Result<(), PlotError> {
    let (x, mut y) = plan.ranges(y_label_area);
    let (pw, ph) = plan.plot_dims(y_label_area);
    let log_y = plan.panel.log_y;
    let legend = legend_metrics(&plan.prepared, theme).map(|metrics| {
        let samples = pixel_samples(&plan.prepared, x, y, log_y, (pw, ph));
        let (mut placement, covered) = place(&metrics, (pw as i32, ph as i32), &samples, None);
        // Nowhere free: make room above the data for a legend laid out as wide as fits.
        let free_range = plan.panel.y_range.is_none() && !plan.panel.equal_aspect;
        if covered > 0 && free_range && ph > 0 {
            let cols = metrics.widest_fitting(pw as i32);
            let (_, h, _) = metrics.size(cols);
            let fraction = f64::from(h + metrics.inset) / f64::from(ph);
            if fraction <= MAX_HEADROOM_FRACTION {
                y = add_headroom(y, fraction, log_y);
                let samples = pixel_samples(&plan.prepared, x, y, log_y, (pw, ph));
                placement = place(&metrics, (pw as i32, ph as i32), &samples, Some(cols)).0;
            }
        }
        (placement, metrics)
    });
    let layout = Layout {
        margin: plan.margin,
        x_label_area: plan.x_label_area,
        y_label_area,
        x_ticks: ((f64::from(pw) / (theme.tick * 4.0)) as usize).clamp(3, X_TICKS),
        y_ticks: plan.y_ticks,
    };
    let ctx = PanelCtx {
        panel: plan.panel,
        theme,
        layout,
        prepared: &plan.prepared,
        has_data: plan.has_data,
        x,
        legend,
    };
    if plan.panel.log_y {
        draw_chart(&plan.area, &ctx, (y.0..y.1).log_scale(), &|v: &f64| {
            format_log(*v)
        })
    } else {
        let step = tick_step(y, layout.y_ticks);
        let magnitude = y.0.abs().max(y.1.abs());
        draw_chart(&plan.area, &ctx, y.0..y.1, &move |v: &f64| {
            format_linear(*v, step, magnitude)
        })
    }
}

/// Tick labels at both ends of a y range (the widest ones in practice).
fn y_tick_extremes(y: (f64, f64), log: bool, max_ticks: usize) -> Vec<String> {
    if log {
        let lo = 10f64.powf(y.0.log10().ceil());
        let hi = 10f64.powf(y.1.log10().floor());
        vec![
            format_log(lo),
            format_log(hi),
            format_log(y.0),
            format_log(y.1),
        ]
    } else {
        let step = tick_step(y, max_ticks);
        let magnitude = y.0.abs().max(y.1.abs());
        let first = (y.0 / step).ceil() * step;
        let last = (y.1 / step).floor() * step;
        vec![
            format_linear(first, step, magnitude),
            format_linear(last, step, magnitude),
            format_linear(first + step, step, magnitude),
        ]
    }
}

struct PanelCtx<'a> {
    panel: &'a Panel,
    theme: &'a Theme,
    layout: Layout,
    prepared: &'a [Prepared<'a>],
    has_data: bool,
    x: (f64, f64),
    legend: Option<(Placement, Metrics)>,
}

type Chart<'a, DB, Y> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, Y>>;

fn draw_chart<DB, Y>(
    area: &DrawingArea<DB, Shift>,
    ctx: &PanelCtx<'_>,
    y_spec: Y,
    y_format: &dyn Fn(&f64) -> String,
) -> Result<(), PlotError>
where
    DB: DrawingBackend,
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let (panel, theme, layout) = (ctx.panel, ctx.theme, ctx.layout);
    let mut chart = ChartBuilder::on(area)
        .margin(layout.margin)
        .x_label_area_size(layout.x_label_area)
        .y_label_area_size(layout.y_label_area)
        .build_cartesian_2d(ctx.x.0..ctx.x.1, y_spec)
        .map_err(PlotError::draw)?;

    if !panel.hide_axes {
        let x_step = tick_step(ctx.x, layout.x_ticks);
        let x_magnitude = ctx.x.0.abs().max(ctx.x.1.abs());
        let x_format = move |v: &f64| format_linear(*v, x_step, x_magnitude);
        let line_px = theme.px(1.5);
        chart
            .configure_mesh()
            .x_desc(panel.x_label.as_str())
            .y_desc(panel.y_label.as_str())
            .x_labels(layout.x_ticks)
            .y_labels(layout.y_ticks)
            .x_label_formatter(&x_format)
            .y_label_formatter(y_format)
            .label_style(theme.font(theme.tick).color(&BLACK))
            .axis_desc_style(theme.font(theme.label).color(&BLACK))
            .bold_line_style(
                RGBColor(0, 0, 0)
                    .mix(0.13)
                    .stroke_width(line_px.div_ceil(2)),
            )
            .light_line_style(RGBColor(0, 0, 0).mix(0.045).stroke_width(1))
            .axis_style(RGBColor(40, 40, 40).stroke_width(line_px))
            .set_all_tick_mark_size(theme.px(6.0))
            .draw()
            .map_err(PlotError::draw)?;
    }

    for prepared in ctx.prepared {
        draw_series(&mut chart, prepared, theme)?;
    }
    for annotation in &panel.annotations {
        draw_annotation(&mut chart, annotation, theme)?;
    }

    let (pw, ph) = chart.plotting_area().dim_in_pixel();
    if !ctx.has_data {
        chart
            .plotting_area()
            .strip_coord_spec()
            .draw_text(
                "no data",
                &centered(theme.font(theme.label), RGBColor(120, 120, 120)),
                ((pw / 2) as i32, (ph / 2) as i32),
            )
            .map_err(PlotError::draw)?;
    }

    if let Some((placement, metrics)) = &ctx.legend {
        draw_legend(&chart, ctx.prepared, placement, metrics, theme)?;
    }
    Ok(())
}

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

impl Pen {
    fn new(series: &Series, theme: &Theme) -> Self {
        let width = theme.user(series.width_px.max(1));
        Self {
            color: color(series.color),
            width,
            dash: theme.px(14.0),
            gap: theme.px(9.0),
            marker_r: (width * 2).max(theme.px(4.0)),
            point_r: width.max(2 * theme.ss),
        }
    }
}

fn draw_series<DB, Y>(
    chart: &mut Chart<'_, DB, Y>,
    prepared: &Prepared<'_>,
    theme: &Theme,
) -> Result<(), PlotError>
where
    DB: DrawingBackend,
    Y: Ranged<ValueType = f64>,
{
    let series = prepared.series;
    let pen = Pen::new(series, theme);
    let line = pen.color.stroke_width(pen.width);
    let total: usize = prepared.runs.iter().map(Vec::len).sum();
    let every = total.div_ceil(MARKERS_PER_SERIES).max(1);
    let mut index = 0usize;
    for run in &prepared.runs {
        match series.style {
            Style::Line => chart
                .draw_series(LineSeries::new(run.iter().copied(), line))
                .map(|_| ()),
            Style::Dashed => chart
                .draw_series(DashedLineSeries::new(
                    run.iter().copied(),
                    pen.dash,
                    pen.gap,
                    line,
                ))
                .map(|_| ()),
            Style::Points => chart
                .draw_series(
                    run.iter()
                        .map(|&p| Circle::new(p, pen.point_r, pen.color.filled())),
                )
                .map(|_| ()),
            Style::LineWithMarkers => {
                chart
                    .draw_series(LineSeries::new(run.iter().copied(), line))
                    .map_err(PlotError::draw)?;
                // Markers evenly spaced over the whole series, not restarted in each run.
                let first = (every - index % every) % every;
                chart
                    .draw_series(
                        run.iter()
                            .skip(first)
                            .step_by(every)
                            .map(|&p| Circle::new(p, pen.marker_r, pen.color.filled())),
                    )
                    .map(|_| ())
            }
        }
        .map_err(PlotError::draw)?;
        index += run.len();
    }
    Ok(())
}

/// Legend sizes for the named series of a panel, `None` if no series has a name.
fn legend_metrics(prepared: &[Prepared<'_>], theme: &Theme) -> Option<Metrics> {
    let font = theme.font(theme.legend);
    let text_w: Vec<i32> = prepared
        .iter()
        .filter(|p| !p.series.name.is_empty())
        .map(|p| text_width(&font, &p.series.name) as i32)
        .collect();
    if text_w.is_empty() {
        return None;
    }
    Some(Metrics {
        text_w,
        row_h: (theme.legend * 1.15).round() as i32,
        swatch: theme.px(48.0) as i32,
        gap: theme.px(10.0) as i32,
        pad: theme.px(10.0) as i32,
        col_gap: theme.px(24.0) as i32,
        inset: theme.px(10.0) as i32,
    })
}

/// Samples every drawn run in plot-area pixels (y down), densely enough that a line
/// crossing a legend box is noticed.
fn pixel_samples(
    prepared: &[Prepared<'_>],
    x: (f64, f64),
    y: (f64, f64),
    log_y: bool,
    (pw, ph): (u32, u32),
) -> Vec<(f64, f64)> {
    let (pw, ph) = (f64::from(pw), f64::from(ph));
    let map_y = |v: f64| if log_y { v.log10() } else { v };
    let (y0, y1) = (map_y(y.0), map_y(y.1));
    let to_px = |&(a, b): &(f64, f64)| {
        (
            (a - x.0) / (x.1 - x.0) * pw,
            (y1 - map_y(b)) / (y1 - y0) * ph,
        )
    };
    let mut out = Vec::new();
    for p in prepared {
        for run in &p.runs {
            let pixels: Vec<(f64, f64)> = run.iter().map(to_px).collect();
            out.extend(pixels.first().copied());
            if p.series.style == Style::Points {
                out.extend(pixels.iter().skip(1).copied());
                continue;
            }
            for pair in pixels.windows(2) {
                let ((x0, y0), (x1, y1)) = (pair[0], pair[1]);
                let steps = ((x1 - x0).hypot(y1 - y0) / 6.0).ceil().clamp(1.0, 256.0) as u32;
                for k in 1..=steps {
                    let t = f64::from(k) / f64::from(steps);
                    out.push((x0 + (x1 - x0) * t, y0 + (y1 - y0) * t));
                }
            }
        }
    }
    out
}

/// Raises the top of `y` so that the top `fraction` of the plot height is free of data.
fn add_headroom(y: (f64, f64), fraction: f64, log_y: bool) -> (f64, f64) {
    if log_y {
        let (l0, l1) = (y.0.log10(), y.1.log10());
        (y.0, 10f64.powf(l0 + (l1 - l0) / (1.0 - fraction)))
    } else {
        (y.0, y.0 + (y.1 - y.0) / (1.0 - fraction))
    }
}

fn draw_legend<DB, Y>(
    chart: &Chart<'_, DB, Y>,
    prepared: &[Prepared<'_>],
    placement: &Placement,
    metrics: &Metrics,
    theme: &Theme,
) -> Result<(), PlotError>
where
    DB: DrawingBackend,
    Y: Ranged<ValueType = f64>,
{
    let area = chart.plotting_area().strip_coord_spec();
    let p = placement;
    let rect = [(p.x, p.y), (p.x + p.w, p.y + p.h)];
    area.draw(&Rectangle::new(rect, WHITE.mix(0.85).filled()))
        .map_err(PlotError::draw)?;
    area.draw(&Rectangle::new(
        rect,
        RGBColor(0, 0, 0).mix(0.35).stroke_width(theme.ss),
    ))
    .map_err(PlotError::draw)?;
    let font = theme.font(theme.legend).color(&BLACK);
    let text_style = font.pos(Pos::new(HPos::Left, VPos::Center));
    let named = prepared.iter().filter(|q| !q.series.name.is_empty());
    for (k, q) in named.enumerate() {
        let (row, col) = ((k / p.cols) as i32, (k % p.cols) as i32);
        let x = p.x + metrics.pad + col * (p.col_w + metrics.col_gap);
        let y = p.y + metrics.pad + row * metrics.row_h + metrics.row_h / 2;
        let pen = Pen::new(q.series, theme);
        let line = pen.color.stroke_width(pen.width);
        let ends = vec![(x, y), (x + metrics.swatch, y)];
        let mid = (x + metrics.swatch / 2, y);
        let drawn = match q.series.style {
            Style::Line => area.draw(&PathElement::new(ends, line)),
            Style::Dashed => {
                let (d, g) = (pen.dash * 2 / 3, pen.gap * 2 / 3);
                area.draw(&DashedPathElement::new(ends, d, g, line))
            }
            Style::Points => area.draw(&Circle::new(
                mid,
                pen.point_r + theme.ss,
                pen.color.filled(),
            )),
            Style::LineWithMarkers => area
                .draw(&PathElement::new(ends, line))
                .and_then(|()| area.draw(&Circle::new(mid, pen.marker_r, pen.color.filled()))),
        };
        drawn.map_err(PlotError::draw)?;
        area.draw_text(
            &q.series.name,
            &text_style,
            (x + metrics.swatch + metrics.gap, y),
        )
        .map_err(PlotError::draw)?;
    }
    Ok(())
}

fn draw_annotation<DB, Y>(
    chart: &mut Chart<'_, DB, Y>,
    annotation: &Annotation,
    theme: &Theme,
) -> Result<(), PlotError>
where
    DB: DrawingBackend,
    Y: Ranged<ValueType = f64>,
{
    match annotation {
        Annotation::Text {
            at,
            text,
            color: c,
            scale,
        } => {
            if !finite(*at) {
                return Ok(());
            }
            let size = theme.tick
                * if scale.is_finite() && *scale > 0.0 {
                    *scale
                } else {
                    1.0
                };
            let style = centered(theme.font(size), color(*c));
            chart
                .draw_series(std::iter::once(Text::new(text.clone(), *at, style)))
                .map_err(PlotError::draw)?;
        }
        Annotation::Circle {
            center,
            radius_px,
            color: c,
            fill,
        } => {
            if !finite(*center) {
                return Ok(());
            }
            if let Some(f) = fill {
                chart
                    .draw_series(std::iter::once(Circle::new(
                        *center,
                        theme.user(*radius_px),
                        color(*f).filled(),
                    )))
                    .map_err(PlotError::draw)?;
            }
            chart
                .draw_series(std::iter::once(Circle::new(
                    *center,
                    theme.user(*radius_px),
                    color(*c).stroke_width(theme.px(3.0)),
                )))
                .map_err(PlotError::draw)?;
        }
        Annotation::Arrow {
            from,
            to,
            color: c,
            width_px,
            trim_px,
        } => {
            if !(finite(*from) && finite(*to)) {
                return Ok(());
            }
            draw_arrow(
                chart,
                (*from, *to),
                color(*c),
                theme.user((*width_px).max(1)),
                theme.user(*trim_px),
            )?;
        }
    }
    Ok(())
}

fn draw_arrow<DB, Y>(
    chart: &Chart<'_, DB, Y>,
    (from, to): ((f64, f64), (f64, f64)),
    c: RGBColor,
    width_px: u32,
    trim_px: u32,
) -> Result<(), PlotError>
where
    DB: DrawingBackend,
    Y: Ranged<ValueType = f64>,
{
    let area = chart.plotting_area().strip_coord_spec();
    let (bx, by) = chart.plotting_area().get_base_pixel();
    let to_px = |p: &(f64, f64)| {
        let (x, y) = chart.backend_coord(p);
        (f64::from(x - bx), f64::from(y - by))
    };
    let (a, b) = (to_px(&from), to_px(&to));
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len = dx.hypot(dy);
    let trim = f64::from(trim_px);
    let head = f64::from(width_px) * 5.0;
    if len.is_nan() || len <= 2.0 * trim + head * 0.5 {
        return Ok(());
    }
    let (ux, uy) = (dx / len, dy / len);
    let start = (a.0 + ux * trim, a.1 + uy * trim);
    let tip = (b.0 - ux * trim, b.1 - uy * trim);
    let neck = (tip.0 - ux * head * 0.8, tip.1 - uy * head * 0.8);
    let back = (tip.0 - ux * head, tip.1 - uy * head);
    let half = head * 0.42;
    let round = |(x, y): (f64, f64)| (x.round() as i32, y.round() as i32);
    area.draw(&PathElement::new(
        vec![round(start), round(neck)],
        c.stroke_width(width_px),
    ))
    .map_err(PlotError::draw)?;
    area.draw(&Polygon::new(
        vec![
            round(tip),
            round((back.0 - uy * half, back.1 + ux * half)),
            round((back.0 + uy * half, back.1 - ux * half)),
        ],
        c.filled(),
    ))
    .map_err(PlotError::draw)?;
    Ok(())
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
