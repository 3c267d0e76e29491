//! Series and the legend: pens, lines and markers, where the legend goes and how it is drawn.

use super::*;

impl Pen {
    pub(super) fn new(series: &Series, theme: &Theme) -> Self {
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

pub(super) fn draw_series<DB, Y>(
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

/// Legend sizes and entries for the named series of a panel in a plot `pw` wide, `None` if
/// no series has a name. An entry too long for one column of the plot is shortened.
pub(super) fn legend_metrics(
    prepared: &[Prepared<'_>],
    theme: &Theme,
    pw: u32,
) -> Option<(Metrics, Vec<String>)> {
    let font = theme.font(theme.legend);
    let (swatch, gap, pad, inset) = (
        theme.px(48.0),
        theme.px(10.0),
        theme.px(10.0),
        theme.px(10.0),
    );
    let room = pw.saturating_sub(swatch + gap + 2 * pad + 2 * inset);
    let names: Vec<String> = prepared
        .iter()
        .filter(|p| !p.series.name.is_empty())
        .map(|p| fit::shorten(&p.series.name, theme.legend, FontStyle::Normal, room))
        .collect();
    let text_w: Vec<i32> = names.iter().map(|n| text_width(&font, n) as i32).collect();
    if text_w.is_empty() {
        return None;
    }
    Some((
        Metrics {
            text_w,
            row_h: (theme.legend * 1.15).round() as i32,
            swatch: swatch as i32,
            gap: gap as i32,
            pad: pad as i32,
            col_gap: theme.px(24.0) as i32,
            inset: inset as i32,
        },
        names,
    ))
}

/// Samples every drawn run in plot-area pixels (y down), densely enough that a line
/// crossing a legend box is noticed.
pub(super) fn pixel_samples(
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
pub(super) fn add_headroom(y: (f64, f64), fraction: f64, log_y: bool) -> (f64, f64) {
    if log_y {
        let (l0, l1) = (y.0.log10(), y.1.log10());
        (y.0, 10f64.powf(l0 + (l1 - l0) / (1.0 - fraction)))
    } else {
        (y.0, y.0 + (y.1 - y.0) / (1.0 - fraction))
    }
}

/// Draws the legend box `placement` (pixels of `area`: the plot area, or the strip beside
/// it).
pub(super) fn draw_legend<DB>(
    area: &DrawingArea<DB, Shift>,
    placement: &Placement,
    metrics: &Metrics,
    prepared: &[Prepared<'_>],
    names: &[String],
    theme: &Theme,
) -> Result<(), PlotError>
where
    DB: DrawingBackend,
{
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
    for (k, (q, name)) in named.zip(names).enumerate() {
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
        area.draw_text(name, &text_style, (x + metrics.swatch + metrics.gap, y))
            .map_err(PlotError::draw)?;
    }
    Ok(())
}
