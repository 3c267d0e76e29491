//! The gallery: every scenario in `scenarios/` runs (shortened to a few seconds, so the test
//! stays fast), its followers synchronise, its figures keep their text inside the canvas,
//! and its header says what it shows and which command runs it.

use robosync_scenario::{resolve, Role, Source};
use std::path::Path;

#[test]
fn every_scenario_in_the_gallery_runs_and_says_how() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 8, "{files:?}");
    let sets = ["duration_s=6".to_string(), "metrics.settle_s=3".to_string()];
    for path in files {
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        let text = std::fs::read_to_string(&path).unwrap();
        let header: Vec<&str> = text.lines().take_while(|l| l.starts_with('#')).collect();
        assert!(
            header.len() >= 3,
            "{name}: a comment header saying what it shows"
        );
        assert!(
            header
                .iter()
                .any(|l| l.contains("Run it:") && l.contains("robosync ")),
            "{name}: the header names the command that runs it"
        );
        let s = resolve(
            &Source::File {
                path: path.clone(),
                text,
            },
            &sets,
        )
        .unwrap_or_else(|e| panic!("{name}: {e}"));
        let out = robosync_sim::run(&s, |_, _| {}).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(out.metrics.len(), s.robots.len(), "{name}");
        // Every figure of the run folder keeps its text inside its canvas.
        for (fig, figure) in robosync_report::run_folder::figures(&s, &out) {
            let svg = figure.render_svg().unwrap();
            let outside = robosync_plot::text_outside_canvas(&svg).unwrap();
            assert!(outside.is_empty(), "{name} {fig}: {outside:#?}");
        }
        // A safety scenario's crowd needs its whole duration to cross or settle
        // (crates/robosync-sim/tests/safety.rs checks that it does); the others synchronise
        // within the shortened run.
        if s.safety.is_some() {
            continue;
        }
        for m in out.metrics.iter().filter(|m| m.role == Role::Follower) {
            let e = m.errors.error_max_after_settle_m.unwrap();
            assert!(e.is_finite() && e < 1.0, "{name}: {} error {e}", m.id);
        }
    }
}

/// The README's gallery table has a row and a committed figure for every scenario
/// (`robosync gallery` writes both).
#[test]
fn the_readme_gallery_lists_every_scenario_with_its_figure() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let start = readme.find("<!-- gallery:").expect("gallery start marker");
    let end = readme
        .find("<!-- /gallery -->")
        .expect("gallery end marker");
    let table = &readme[start..end];
    for e in std::fs::read_dir(root.join("scenarios")).unwrap() {
        let path = e.unwrap().path();
        if path.extension().is_none_or(|x| x != "toml") {
            continue;
        }
        let stem = path.file_stem().unwrap().to_string_lossy().to_string();
        assert!(
            table.contains(&format!("(scenarios/{stem}.toml)")),
            "{stem}: no row in the README's gallery; run `robosync gallery`"
        );
        let png = root.join("docs/gallery").join(format!("{stem}.png"));
        assert!(
            png.is_file(),
            "{}: missing; run `robosync gallery`",
            png.display()
        );
    }
}
