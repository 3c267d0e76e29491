//! No text outside the canvas: titles, panel titles, legends and axis descriptions of
//! figures built to be too wide are measured, in the SVG, against the canvas.

use robosync_plot::{palette, text_outside_canvas, Figure, Panel, Series};

fn wave(k: usize) -> Vec<(f64, f64)> {
    (0..400)
        .map(|i| {
            let t = i as f64 * 0.05;
            (t, (t + k as f64).sin() * (1.0 + k as f64 * 0.1))
        })
        .collect()
}

/// The titles the issue saw cut, a legend of 12 long names, several panels side by side.
fn crowded(width: u32, height: u32, columns: usize) -> Figure {
    let mut fig = Figure::new(
        "Leader's x under the chaotic mask (per_sample) — paper, with the wrong key, \
         the decrypted signal and the plain signal side by side",
    )
    .with_size_px(width, height)
    .with_columns(columns);
    for p in 0..columns {
        let mut panel = Panel::new(
            "Trajectories in the x–y plane — scenario fleet10 (first 8 of 10 followers), \
             leader and references",
            "time since the start of the run, seconds, as integrated by RK4 at the step of the scenario",
            "x position of each robot in the world frame [m]",
        );
        for k in 0..12 {
            panel = panel.with_series(Series::line(
                format!(
                    "follower number {k} of the fleet, listening to its predecessor in the chain"
                ),
                wave(k + p),
                palette::follower(k + 1),
            ));
        }
        fig = fig.with_panel(panel);
    }
    fig
}

#[test]
fn no_text_leaves_the_canvas() {
    for (w, h, cols) in [
        (1600, 1000, 1),
        (1600, 1000, 3),
        (800, 500, 2),
        (480, 320, 1),
    ] {
        let svg = crowded(w, h, cols).render_svg().unwrap();
        let out = text_outside_canvas(&svg).unwrap();
        assert!(out.is_empty(), "{w}×{h}, {cols} columns: {out:#?}");
        // The long title is there, wrapped or shortened, not dropped.
        assert!(
            svg.contains("Leader&apos;s x") || svg.contains("Leader's x"),
            "{w}×{h}"
        );
    }
}

#[test]
fn the_measure_sees_a_text_that_is_cut() {
    let svg = r##"<svg width="100" height="50" viewBox="0 0 100 50" xmlns="http://www.w3.org/2000/svg">
<text x="50" y="25" dy="0.5ex" text-anchor="middle" font-family="DejaVu Sans, sans-serif" font-size="20" opacity="1" fill="#000000">
a title far wider than a hundred pixels
</text>
<text x="50" y="25" dy="0.5ex" text-anchor="middle" font-family="DejaVu Sans, sans-serif" font-size="10" opacity="1" fill="#000000">
fits
</text>
</svg>"##;
    let out = text_outside_canvas(svg).unwrap();
    assert_eq!(out.len(), 1, "{out:#?}");
    assert!(out[0].x.0 < 0.0 && out[0].x.1 > 100.0);
}
