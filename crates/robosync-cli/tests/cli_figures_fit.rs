//! Every figure the documented commands write keeps its text inside the canvas: the coupling
//! graph (paper, a 40-robot fleet, a ring), a sweep, a bifurcation diagram, the figures a
//! replay draws from a recording. (The run figures of every gallery scenario are checked by the
//! report crate's gallery test, a real-node fleet's by cli_nodes.) Each SVG is measured with
//! `robosync_plot::text_outside_canvas`, the same metric the figure fitting uses.

#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;

use common::{assert_success, robosync};
use std::path::{Path, PathBuf};

/// Every `.svg` below `dir`, sorted.
fn svgs_under(dir: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "svg") {
                found.push(path);
            }
        }
    }
    found.sort();
    found
}

/// Runs `robosync args` in `cwd`, then checks every SVG under `out`: at least `min_figures`
/// of them, none with text outside its canvas.
fn check_figures(cwd: &Path, args: &[&str], out: &Path, min_figures: usize) {
    assert_success(&robosync(args, cwd));
    let figures = svgs_under(out);
    assert!(
        figures.len() >= min_figures,
        "{args:?} wrote {} SVGs under {}, expected at least {min_figures}",
        figures.len(),
        out.display()
    );
    for path in figures {
        let svg = std::fs::read_to_string(&path).unwrap();
        let outside = robosync_plot::text_outside_canvas(&svg).unwrap();
        assert!(
            outside.is_empty(),
            "{args:?}: {} has text outside its canvas: {outside:?}",
            path.display()
        );
    }
}

#[test]
fn graph_figures_keep_their_text_inside() {
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let paper = root.join("scenarios/paper.toml");
    let ring = root.join("scenarios/ring-pinned.toml");
    check_figures(
        cwd,
        &["graph", paper.to_str().unwrap(), "--out", "g-paper"],
        &cwd.join("g-paper"),
        1,
    );
    check_figures(
        cwd,
        &["graph", ring.to_str().unwrap(), "--out", "g-ring"],
        &cwd.join("g-ring"),
        1,
    );
    check_figures(
        cwd,
        &[
            "graph",
            "--set",
            "fleet.followers=40",
            "--set",
            "topology.kind=\"chain\"",
            "--out",
            "g-fleet",
        ],
        &cwd.join("g-fleet"),
        1,
    );
}

#[test]
fn sweep_figures_keep_their_text_inside() {
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path();
    check_figures(
        cwd,
        &[
            "sweep",
            "--set",
            "duration_s=2",
            "--set",
            "metrics.settle_s=1",
            "--set-range",
            "gains.follower.lambda1=1:5:3",
            "--set-range",
            "link.period_s=0.01:0.05:2",
            "--seeds",
            "2",
            "--set",
            "channel.loss_probability=0.2",
            "--out",
            "sweep",
        ],
        &cwd.join("sweep"),
        1,
    );
}

#[test]
fn bifurcation_figure_keeps_its_text_inside() {
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path();
    for param in ["b", "eta"] {
        let out = format!("bif-{param}");
        check_figures(
            cwd,
            &[
                "chaos",
                "bifurcation",
                "--param",
                param,
                "--from",
                "-1.5",
                "--to",
                "1.5",
                "--steps",
                "41",
                "--out",
                &out,
            ],
            &cwd.join(&out),
            1,
        );
    }
}

#[test]
fn replayed_figures_keep_their_text_inside() {
    let dir = tempfile::tempdir().unwrap();
    let cwd = dir.path();
    check_figures(
        cwd,
        &[
            "run",
            "--mcap",
            "--set",
            "duration_s=3",
            "--set",
            "metrics.settle_s=1",
            "--out",
            "run",
        ],
        &cwd.join("run"),
        3,
    );
    check_figures(
        cwd,
        &["replay", "run/run.mcap", "--figures", "replayed"],
        &cwd.join("replayed"),
        3,
    );
}
