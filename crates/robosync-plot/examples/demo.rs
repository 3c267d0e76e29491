//! Writes demo figures: a 3-panel pose-vs-time figure, an x–y trajectory with equal aspect, a
//! communication graph and a log-scale error plot.
//!
//! `cargo run -p robosync-plot --example demo -- /tmp/robosync-plot-demo`

use std::f64::consts::PI;
use std::path::PathBuf;

use robosync_plot::{palette, Annotation, Figure, Panel, Series, Style};

/// Synthetic leader/follower data resembling the paper's lemniscate experiment.
struct Run {
    t: Vec<f64>,
    desired: Vec<[f64; 3]>,
    leader: Vec<[f64; 3]>,
    followers: Vec<Vec<[f64; 3]>>,
}

fn simulate() -> Run {
    let (a, w1, w2) = (0.8, 2.0 * PI / 50.0, 2.0 * PI / 25.0);
    let n = 50_001; // 1 ms steps over 50 s: exercises decimation
    let mut run = Run {
        t: Vec::with_capacity(n),
        desired: Vec::with_capacity(n),
        leader: Vec::with_capacity(n),
        followers: vec![Vec::with_capacity(n), Vec::with_capacity(n)],
    };
    for i in 0..n {
        let t = i as f64 * 1e-3;
        let (xd, yd) = (a * (w1 * t).sin(), a * (w2 * t).sin());
        let th = (a * w2 * (w2 * t).cos()).atan2(a * w1 * (w1 * t).cos());
        let decay = (-0.8 * t).exp();
        let leader = [xd - 0.3 * decay, yd + 0.2 * decay, th - 0.9 * decay];
        run.t.push(t);
        run.desired.push([xd, yd, th]);
        for (k, f) in run.followers.iter_mut().enumerate() {
            let lag = (-(0.5 - 0.15 * k as f64) * t).exp();
            f.push([
                leader[0] - (0.4 + 0.1 * k as f64) * lag,
                leader[1] - 0.3 * lag,
                leader[2] + 0.6 * lag,
            ]);
        }
        run.leader.push(leader);
    }
    run
}

fn column(t: &[f64], states: &[[f64; 3]], j: usize) -> Vec<(f64, f64)> {
    t.iter().zip(states).map(|(&t, s)| (t, s[j])).collect()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::env::args()
        .nth(1)
        .map_or_else(|| PathBuf::from("/tmp/robosync-plot-demo"), PathBuf::from);
    std::fs::create_dir_all(&dir)?;
    let run = simulate();

    // 1. x, y, θ against time, three rows.
    let mut pose = Figure::new("Leader–follower synchronisation (lemniscate)");
    for (j, (name, unit)) in [("x", "x [m]"), ("y", "y [m]"), ("θ", "θ [rad]")]
        .into_iter()
        .enumerate()
    {
        let mut panel = Panel::new(format!("{name} vs time"), "t [s]", unit)
            .with_series(Series::dashed(
                "desired",
                column(&run.t, &run.desired, j),
                palette::DESIRED,
            ))
            .with_series(Series::line(
                "leader",
                column(&run.t, &run.leader, j),
                palette::LEADER,
            ));
        for (k, f) in run.followers.iter().enumerate() {
            panel = panel.with_series(Series::line(
                format!("follower {}", k + 1),
                column(&run.t, f, j),
                palette::follower(k + 1),
            ));
        }
        pose = pose.with_panel(panel);
    }
    let saved = pose.save(&dir.join("pose_vs_time"))?;
    println!("{}\n{}", saved.png.display(), saved.svg.display());
    let saved = pose
        .with_size_px(1600, 1800)
        .save(&dir.join("pose_vs_time_tall"))?;
    println!("{}\n{}", saved.png.display(), saved.svg.display());

    // 2. The plane, equal aspect.
    let xy = |s: &[[f64; 3]]| s.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>();
    let mut plane = Panel::new("trajectories in the plane", "x [m]", "y [m]")
        .with_equal_aspect()
        .with_series(Series::dashed(
            "desired",
            xy(&run.desired),
            palette::DESIRED,
        ))
        .with_series(Series::line("leader", xy(&run.leader), palette::LEADER));
    for (k, f) in run.followers.iter().enumerate() {
        plane = plane.with_series(Series::line(
            format!("follower {}", k + 1),
            xy(f),
            palette::follower(k + 1),
        ));
    }
    plane = plane
        .with_series(Series::points("start", vec![(0.0, 0.0)], palette::GREY).with_width_px(8))
        .with_annotation(Annotation::text((0.08, -0.08), "start", palette::GREY));
    let saved = Figure::new("x–y trajectory")
        .with_size_px(1600, 1200)
        .with_panel(plane)
        .save(&dir.join("plane"))?;
    println!("{}\n{}", saved.png.display(), saved.svg.display());

    // 3. A directed communication graph: leader → 1 → 2, leader → 3.
    let nodes = [
        ("L", (0.0, 0.0), palette::LEADER),
        ("1", (1.0, 0.6), palette::follower(1)),
        ("2", (2.0, 0.6), palette::follower(2)),
        ("3", (1.0, -0.6), palette::follower(3)),
    ];
    let mut graph = Panel::new("communication graph", "", "")
        .with_equal_aspect()
        .with_hidden_axes();
    for (from, to) in [(0, 1), (1, 2), (0, 3), (3, 2)] {
        graph = graph.with_annotation(Annotation::Arrow {
            from: nodes[from].1,
            to: nodes[to].1,
            color: palette::GREY,
            width_px: 4,
            trim_px: 44,
        });
    }
    for (label, at, color) in nodes {
        graph = graph
            .with_annotation(Annotation::Circle {
                center: at,
                radius_px: 40,
                color,
                fill: Some(robosync_plot::Rgb::new(255, 255, 255)),
            })
            .with_annotation(Annotation::Text {
                at,
                text: label.into(),
                color,
                scale: 1.4,
            });
    }
    // 4. Tracking error on a log axis, with a NaN gap.
    let mut err: Vec<(f64, f64)> = run
        .t
        .iter()
        .zip(&run.leader)
        .zip(&run.followers[0])
        .map(|((&t, l), f)| (t, (l[0] - f[0]).hypot(l[1] - f[1])))
        .collect();
    for p in &mut err[20_000..20_500] {
        p.1 = f64::NAN;
    }
    let errors = Panel::new("follower 1 tracking error", "t [s]", "‖p_L − p_1‖ [m]")
        .with_log_y()
        .with_series(
            Series::line("follower 1", err, palette::follower(1))
                .with_style(Style::LineWithMarkers),
        )
        .with_series(Series::line("empty", Vec::new(), palette::follower(2)));
    let saved = Figure::new("graph and error")
        .with_columns(2)
        .with_size_px(2000, 900)
        .with_panel(graph)
        .with_panel(errors)
        .save(&dir.join("graph_error"))?;
    println!("{}\n{}", saved.png.display(), saved.svg.display());
    Ok(())
}
