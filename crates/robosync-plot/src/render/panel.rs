//! One panel: its plan (ranges, label areas, ticks) and its chart (mesh, series, annotations, legend).

use super::*;

pub(super) fn plan_panel<'p, DB: DrawingBackend>(
    cell: &DrawingArea<DB, Shift>,
    panel: &'p Panel,
    theme: &Theme,
) -> Result<Plan<'p, DB>, PlotError> {
    let area = if panel.title.is_empty() {
        cell.clone()
    } else {
        let (cw, _) = cell.dim_in_pixel();
        let fitted = fit::fit(
            &panel.title,
            theme.panel_title,
            FontStyle::Normal,
            cw.saturating_sub(2 * theme.px(16.0)),
            2,
        );
        let strip = stacked_strip(&fitted, theme.panel_title * 1.5);
        let (top, rest) = cell.split_vertically(strip);
        let style = centered(theme.font(fitted.size), BLACK);
        draw_lines(
            &top,
            &fitted,
            &style,
            ((cw / 2) as i32, strip / 2 + theme.px(4.0) / 2),
        )?;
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

pub(super) fn draw_plan<DB: DrawingBackend>(
    mut plan: Plan<'_, DB>,
    y_label_area: u32,
    theme: &Theme,
) -> Result<(), PlotError> {
    let (mut x, mut y) = plan.ranges(y_label_area);
    let (pw, ph) = plan.plot_dims(y_label_area);
    let log_y = plan.panel.log_y;
    let legend = legend_metrics(&plan.prepared, theme, pw).map(|(metrics, names)| {
        let samples = pixel_samples(&plan.prepared, x, y, log_y, (pw, ph));
        let (mut placement, mut covered) = place(&metrics, (pw as i32, ph as i32), &samples, None);
        // Nowhere free: make room above the data for a legend laid out as wide as fits.
        let free_range = plan.panel.y_range.is_none() && !plan.panel.equal_aspect;
        if covered > 0 && free_range && ph > 0 {
            let cols = metrics.widest_fitting(pw as i32);
            let (_, h, _) = metrics.size(cols);
            let fraction = f64::from(h + metrics.inset) / f64::from(ph);
            if fraction <= MAX_HEADROOM_FRACTION {
                y = add_headroom(y, fraction, log_y);
                let samples = pixel_samples(&plan.prepared, x, y, log_y, (pw, ph));
                (placement, covered) =
                    place(&metrics, (pw as i32, ph as i32), &samples, Some(cols));
            }
        }
        (placement, metrics, names, covered)
    });
    // Still over the data (an equal-aspect plot cannot make headroom): the legend moves to
    // a strip right of the axes, when that strip leaves the plot most of the width.
    let mut outside = None;
    if let Some((_, metrics, _, covered)) = &legend {
        let (aw, ah) = plan.area.dim_in_pixel();
        let (w, h, col_w) = metrics.size(1);
        let strip = (w + 2 * metrics.inset) as u32;
        let fits = h + 2 * metrics.inset + 2 * plan.margin as i32 <= ah as i32;
        if *covered > 0 && fits && f64::from(strip) <= MAX_OUTSIDE_LEGEND_FRACTION * f64::from(aw) {
            let (left, right) = plan.area.split_horizontally(aw - strip);
            plan.area = left;
            (x, y) = plan.ranges(y_label_area);
            let placement = Placement {
                x: metrics.inset,
                y: plan.margin as i32 + metrics.inset,
                w,
                h,
                cols: 1,
                col_w,
            };
            outside = Some((right, placement));
        }
    }
    let (outside_legend, legend) = match (outside, legend) {
        (Some((strip, placement)), Some((_, metrics, names, _))) => {
            (Some((strip, placement, metrics, names)), None)
        }
        (_, legend) => (None, legend.map(|(p, m, n, _)| (p, m, n))),
    };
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
        })?;
    } else {
        let step = tick_step(y, layout.y_ticks);
        let magnitude = y.0.abs().max(y.1.abs());
        draw_chart(&plan.area, &ctx, y.0..y.1, &move |v: &f64| {
            format_linear(*v, step, magnitude)
        })?;
    }
    if let Some((strip, placement, metrics, names)) = outside_legend {
        draw_legend(&strip, &placement, &metrics, &plan.prepared, &names, theme)?;
    }
    Ok(())
}

/// Tick labels at both ends of a y range (the widest ones in practice).
pub(super) fn y_tick_extremes(y: (f64, f64), log: bool, max_ticks: usize) -> Vec<String> {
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

pub(super) fn draw_chart<DB, Y>(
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
        // The axis descriptions run along the plot area: no longer than its sides.
        let (aw, ah) = area.dim_in_pixel();
        let side = 2 * layout.margin;
        let pw = aw.saturating_sub(side + layout.y_label_area);
        let ph = ah.saturating_sub(side + layout.x_label_area);
        let x_desc = fit::shorten(&panel.x_label, theme.label, FontStyle::Normal, pw);
        let y_desc = fit::shorten(&panel.y_label, theme.label, FontStyle::Normal, ph);
        chart
            .configure_mesh()
            .x_desc(x_desc.as_str())
            .y_desc(y_desc.as_str())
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

    if let Some((placement, metrics, names)) = &ctx.legend {
        let area = chart.plotting_area().strip_coord_spec();
        draw_legend(&area, placement, metrics, ctx.prepared, names, theme)?;
    }
    Ok(())
}
