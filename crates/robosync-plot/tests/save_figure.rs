//! Saving figures end to end: files on disk, their formats and contents.

use std::fs;
use std::path::PathBuf;

use robosync_plot::{palette, Annotation, Figure, Panel, PlotError, Series, Style};

/// A fresh, empty directory under the system temp dir for one test.
#[allow(clippy::unwrap_used)] // test helper: a failure here is the test failing
fn scratch(name: &str) -> PathBuf {
    let dir =
        std::env::temp_dir().join(format!("robosync-plot-test-{}-{name}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    dir
}

fn sine(n: usize) -> Vec<(f64, f64)> {
    (0..n)
        .map(|i| {
            let t = i as f64 * 0.01;
            (t, t.sin())
        })
        .collect()
}

#[allow(clippy::unwrap_used)] // test helper: a failure here is the test failing
fn decode_png(bytes: &[u8]) -> (u32, u32) {
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
    let decoder = png::Decoder::new(bytes);
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    (info.width, info.height)
}

#[test]
fn save_writes_a_decodable_png_and_an_svg_with_title_and_legend() {
    let dir = scratch("basic");
    let figure = Figure::new("Pose <vs> time")
        .with_size_px(800, 600)
        .with_panel(
            Panel::new("x", "t [s]", "x [m]")
                .with_series(Series::line("leader", sine(500), palette::LEADER))
                .with_series(Series::dashed("desired", sine(500), palette::DESIRED))
                .with_series(
                    Series::line("follower 1", sine(500), palette::follower(1))
                        .with_style(Style::LineWithMarkers),
                ),
        );
    let saved = figure.save(&dir.join("fig")).unwrap();
    assert_eq!(saved.png, dir.join("fig.png"));
    assert_eq!(saved.svg, dir.join("fig.svg"));
    assert_eq!(decode_png(&fs::read(&saved.png).unwrap()), (800, 600));
    let svg = fs::read_to_string(&saved.svg).unwrap();
    assert!(svg.starts_with("<svg"), "{}", &svg[..60.min(svg.len())]);
    assert!(svg.contains("Pose &lt;vs&gt; time"), "escaped title");
    for name in ["leader", "desired", "follower 1", "t [s]", "x [m]"] {
        assert!(svg.contains(name), "SVG lacks {name:?}");
    }
    let _ = fs::remove_dir_all(&dir);
}

#[test]
fn png_is_not_blank_and_has_the_leader_colour() {
    let figure = Figure::new("").with_size_px(400, 300).with_panel(
        Panel::new("", "t", "x")
            .with_series(Series::line("leader", sine(300), palette::LEADER).with_width_px(4)),
    );
    let bytes = figure.render_png().unwrap();
    let mut decoder = png::Decoder::new(&bytes[..]);
    // The PNG is indexed: expand its palette to RGB.
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    reader.next_frame(&mut buf).unwrap();
    let leader = [palette::LEADER.r, palette::LEADER.g, palette::LEADER.b];
    let red = buf.chunks(3).filter(|px| *px == leader).count();
    assert!(red > 100, "only {red} leader-coloured pixels");
}

#[test]
fn nan_inf_empty_and_constant_data_render_without_error() {
    let mut broken = sine(1000);
    broken[10].1 = f64::NAN;
    broken[500] = (f64::INFINITY, 0.0);
    broken[501] = (0.0, f64::NEG_INFINITY);
    let figure = Figure::new("edge cases")
        .with_size_px(900, 900)
        .with_columns(2)
        .with_panel(Panel::new("nan", "t", "x").with_series(Series::line(
            "broken",
            broken,
            palette::LEADER,
        )))
        .with_panel(Panel::new("all nan", "t", "x").with_series(Series::points(
            "nothing",
            vec![(f64::NAN, f64::NAN); 5],
            palette::FOLLOWER,
        )))
        .with_panel(Panel::new("empty", "t", "x"))
        .with_panel(Panel::new("constant", "t", "x").with_series(Series::line(
            "flat",
            vec![(1.0, 3.0), (1.0, 3.0)],
            palette::FOLLOWER,
        )))
        .with_panel(
            Panel::new("log", "t", "e")
                .with_log_y()
                .with_series(Series::line(
                    "e",
                    vec![(0.0, 1.0), (1.0, 0.0), (2.0, -1.0), (3.0, 1e-3)],
                    palette::FOLLOWER,
                )),
        );
    let svg = figure.render_svg().unwrap();
    assert!(svg.contains("no data"));
    assert!(svg.contains("nothing"), "empty series stays in the legend");
    figure.render_png().unwrap();
    // No panels at all is also just an empty figure.
    Figure::new("nothing").render_png().unwrap();
}

#[test]
fn a_million_points_are_decimated() {
    let mut pts = sine(1_000_000);
    pts[777_777].1 = 50.0;
    let figure = Figure::new("big").with_size_px(800, 400).with_panel(
        Panel::new("", "t", "x").with_series(Series::line("big", pts, palette::LEADER)),
    );
    let svg = figure.render_svg().unwrap();
    // Every drawn vertex appears in one polyline's points attribute; far fewer than a million.
    assert!(svg.len() < 400_000, "SVG has {} bytes", svg.len());
    // The spike sets the range, so the y axis reaches 50.
    let texts: Vec<&str> = svg.lines().filter(|l| !l.starts_with('<')).collect();
    assert!(
        texts.contains(&"50"),
        "spike survived decimation: {texts:?}"
    );
}

#[test]
fn graph_annotations_render() {
    let figure = Figure::new("graph").with_size_px(600, 400).with_panel(
        Panel::new("", "", "")
            .with_equal_aspect()
            .with_hidden_axes()
            .with_annotation(Annotation::circle((0.0, 0.0), 20, palette::LEADER))
            .with_annotation(Annotation::circle((1.0, 0.0), 20, palette::FOLLOWER))
            .with_annotation(Annotation::arrow((0.0, 0.0), (1.0, 0.0), palette::GREY))
            .with_annotation(Annotation::text((0.0, 0.0), "L", palette::LEADER)),
    );
    let svg = figure.render_svg().unwrap();
    assert!(svg.contains("<circle"));
    assert!(svg.contains("<polygon"), "arrow head");
    assert!(!svg.contains("no data"));
}

#[test]
fn atomic_save_leaves_no_temporary_files_and_overwrites() {
    let dir = scratch("atomic");
    let figure = Figure::new("a").with_size_px(300, 200).with_panel(
        Panel::new("", "t", "x").with_series(Series::line("s", sine(10), palette::LEADER)),
    );
    figure.save(&dir.join("run.v2")).unwrap();
    figure.save(&dir.join("run.v2")).unwrap();
    let mut names: Vec<String> = fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["run.v2.png", "run.v2.svg"]);
    let _ = fs::remove_dir_all(&dir);
}

#[test]
fn failed_save_names_the_path_and_leaves_nothing() {
    let dir = scratch("missing");
    let stem = dir.join("no-such-dir").join("fig");
    let figure = Figure::new("a").with_size_px(300, 200);
    let err = figure.save(&stem).unwrap_err();
    assert!(matches!(err, PlotError::Io { .. }), "{err:?}");
    assert!(err.to_string().contains("no-such-dir"), "{err}");
    assert_eq!(fs::read_dir(&dir).unwrap().count(), 0);
    let _ = fs::remove_dir_all(&dir);
}

#[test]
fn invalid_figures_are_rejected_before_writing() {
    let dir = scratch("invalid");
    let figure = Figure::new("a").with_size_px(10, 10);
    assert!(matches!(
        figure.save(&dir.join("fig")),
        Err(PlotError::SizeTooSmall { .. })
    ));
    assert!(matches!(
        Figure::new("a").save(std::path::Path::new("")),
        Err(PlotError::InvalidStem { .. })
    ));
    assert_eq!(fs::read_dir(&dir).unwrap().count(), 0);
    let _ = fs::remove_dir_all(&dir);
}
