//! Annotations: text, arrows and circles in data coordinates.

use super::*;

pub(super) fn draw_annotation<DB, Y>(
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

pub(super) fn draw_arrow<DB, Y>(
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
