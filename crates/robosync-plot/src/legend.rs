//! Legend layout: measuring entries and choosing where the box covers the least data.
//!
//! The box may be laid out in one to n columns and put in any corner or the top/bottom
//! middle; the candidate that covers the fewest sampled curve pixels wins. All coordinates
//! here are pixels relative to the top-left of the plot area.

/// Sizes of one legend, in drawing pixels.
#[derive(Debug, Clone)]
pub(crate) struct Metrics {
    /// Width of each entry's text.
    pub text_w: Vec<i32>,
    /// Height of one row.
    pub row_h: i32,
    /// Length of the line sample left of the text.
    pub swatch: i32,
    /// Space between swatch and text.
    pub gap: i32,
    /// Inner padding of the box.
    pub pad: i32,
    /// Space between columns.
    pub col_gap: i32,
    /// Distance kept from the plot edges.
    pub inset: i32,
}

/// A legend box: position, size and column layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Placement {
    pub x: i32,
    pub y: i32,
    pub w: i32,
    pub h: i32,
    pub cols: usize,
    pub col_w: i32,
}

impl Metrics {
    fn entry_w(&self) -> i32 {
        self.swatch + self.gap + self.text_w.iter().copied().max().unwrap_or(0)
    }

    /// Box size with `cols` columns (entries fill rows left to right).
    pub fn size(&self, cols: usize) -> (i32, i32, i32) {
        let n = self.text_w.len().max(1);
        let cols = cols.clamp(1, n);
        let rows = n.div_ceil(cols) as i32;
        let col_w = self.entry_w();
        let w = 2 * self.pad + cols as i32 * col_w + (cols as i32 - 1) * self.col_gap;
        let h = 2 * self.pad + rows * self.row_h;
        (w, h, col_w)
    }

    /// Most columns whose box still fits in `plot_w`.
    pub fn widest_fitting(&self, plot_w: i32) -> usize {
        (1..=self.text_w.len().max(1))
            .rev()
            .find(|&c| self.size(c).0 + 2 * self.inset <= plot_w)
            .unwrap_or(1)
    }
}

/// Candidate positions in preference order: upper right, upper left, lower right, lower left,
/// upper middle, lower middle, then (unless `top_only`) a grid of inner positions.
fn positions(w: i32, h: i32, (pw, ph): (i32, i32), inset: i32, top_only: bool) -> Vec<(i32, i32)> {
    let (right, bottom, mid) = (pw - w - inset, ph - h - inset, (pw - w) / 2);
    if top_only {
        vec![(right, inset), (inset, inset), (mid, inset)]
    } else {
        let mut v = vec![
            (right, inset),
            (inset, inset),
            (right, bottom),
            (inset, bottom),
            (mid, inset),
            (mid, bottom),
        ];
        for i in 1..8 {
            for j in [1, 2] {
                v.push((
                    inset + (right - inset) * i / 8,
                    inset + (bottom - inset) * j / 3,
                ));
            }
        }
        v
    }
}

fn covered(samples: &[(f64, f64)], (x, y, w, h): (i32, i32, i32, i32)) -> usize {
    let (x0, y0, x1, y1) = (
        f64::from(x),
        f64::from(y),
        f64::from(x + w),
        f64::from(y + h),
    );
    samples
        .iter()
        .filter(|&&(sx, sy)| sx >= x0 && sx <= x1 && sy >= y0 && sy <= y1)
        .count()
}

/// The placement covering the fewest `samples`, with the number it covers. One column is
/// preferred when it covers no more than a wider layout. With `top_only`, only the upper
/// positions with exactly `cols` columns are considered.
pub(crate) fn place(
    m: &Metrics,
    plot: (i32, i32),
    samples: &[(f64, f64)],
    fixed_cols: Option<usize>,
) -> (Placement, usize) {
    let n = m.text_w.len().max(1);
    let col_options: Vec<usize> = match fixed_cols {
        Some(c) => vec![c],
        None => (1..=n).collect(),
    };
    let mut best: Option<(usize, Placement)> = None;
    for cols in col_options {
        let (w, h, col_w) = m.size(cols);
        if w + 2 * m.inset > plot.0 && cols > 1 {
            continue;
        }
        for (x, y) in positions(w, h, plot, m.inset, fixed_cols.is_some()) {
            let c = covered(samples, (x, y, w, h));
            if best.is_none_or(|(bc, _)| c < bc) {
                best = Some((
                    c,
                    Placement {
                        x,
                        y,
                        w,
                        h,
                        cols,
                        col_w,
                    },
                ));
            }
        }
    }
    match best {
        Some((c, p)) => (p, c),
        None => {
            let (w, h, col_w) = m.size(1);
            let p = Placement {
                x: plot.0 - w - m.inset,
                y: m.inset,
                w,
                h,
                cols: 1,
                col_w,
            };
            (p, covered(samples, (p.x, p.y, w, h)))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn metrics(n: usize) -> Metrics {
        Metrics {
            text_w: vec![60; n],
            row_h: 20,
            swatch: 30,
            gap: 5,
            pad: 5,
            col_gap: 10,
            inset: 5,
        }
    }

    #[test]
    fn empty_plot_puts_legend_upper_right_in_one_column() {
        let (p, c) = place(&metrics(3), (800, 400), &[], None);
        assert_eq!(c, 0);
        assert_eq!(p.cols, 1);
        assert_eq!((p.x + p.w + 5, p.y), (800, 5));
    }

    #[test]
    fn legend_avoids_the_occupied_corner() {
        // Data fills the upper half of the plot.
        let samples: Vec<(f64, f64)> = (0..800)
            .flat_map(|x| {
                (0..200)
                    .step_by(10)
                    .map(move |y| (f64::from(x), f64::from(y)))
            })
            .collect();
        let (p, c) = place(&metrics(3), (800, 400), &samples, None);
        assert_eq!(c, 0);
        assert!(p.y >= 200, "{p:?}");
    }

    #[test]
    fn widest_fitting_respects_plot_width() {
        let m = metrics(4);
        assert_eq!(m.widest_fitting(10_000), 4);
        assert_eq!(m.widest_fitting(m.size(2).0 + 10), 2);
        assert_eq!(m.widest_fitting(1), 1);
    }
}
