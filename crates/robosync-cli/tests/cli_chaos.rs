//! End-to-end tests of `robosync chaos …` and `robosync keygen`: the binary is spawned in a
//! temporary folder, with small iteration counts so that each test takes well under a second.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests fail loudly

mod common;

use common::{ok_json, robosync, stderr};

const PAPER_TOML: &str = include_str!("../../robosync-chaos/keys/paper.toml");

#[test]
fn lyapunov_json_is_hyperchaotic_and_sums_to_the_mean_log_det() {
    let dir = tempfile::tempdir().unwrap();
    let j = ok_json(&robosync(
        &[
            "chaos",
            "lyapunov",
            "--iterations",
            "20000",
            "--transient",
            "500",
            "--json",
        ],
        dir.path(),
    ));
    let l: Vec<f64> = j["exponents"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(l.len(), 4);
    assert!(l.windows(2).all(|w| w[0] >= w[1]), "not sorted: {l:?}");
    let positive = l.iter().filter(|&&x| x > 0.0).count();
    assert!(positive >= 2, "{l:?}");
    assert_eq!(j["positive"].as_u64().unwrap(), positive as u64);
    let sum = j["sum"].as_f64().unwrap();
    assert!((sum - l.iter().sum::<f64>()).abs() < 1e-12);
    let det = j["mean_log_abs_det_jacobian"].as_f64().unwrap();
    assert!(
        (sum - det).abs() < 1e-9,
        "Σλ = {sum}, mean ln|det J| = {det}"
    );
    assert_eq!(j["iterations"], 20000);
}

#[test]
fn lyapunov_human_output_says_hyperchaotic() {
    let dir = tempfile::tempdir().unwrap();
    let out = robosync(&["chaos", "lyapunov", "--iterations", "5000"], dir.path());
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("hyperchaotic"), "{text}");
    assert!(text.contains("nats per iteration"), "{text}");
}

#[test]
fn keystream_json_equals_the_golden_vectors() {
    let dir = tempfile::tempdir().unwrap();
    let j = ok_json(&robosync(
        &["chaos", "keystream", "--count", "64", "--json"],
        dir.path(),
    ));
    let ks: Vec<f64> = j["keystream"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(ks.len(), 64);
    // crates/robosync-chaos/tests/golden.rs: s(0), s(1), s(2), s(63) of the paper key.
    for (k, bits) in [
        (0, 0x3ff0_0000_0000_0000_u64),
        (1, 0xbcb1_a626_3314_5c07),
        (2, 0xbfe5_9d64_f5c3_d198),
        (63, 0xbfc5_9349_d839_618c),
    ] {
        assert_eq!(ks[k].to_bits(), bits, "s({k}) = {}", ks[k]);
    }
}

#[test]
fn keystream_human_output_has_index_value_and_bits() {
    let dir = tempfile::tempdir().unwrap();
    let out = robosync(
        &["chaos", "keystream", "--count", "3", "--bits"],
        dir.path(),
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(lines[0], "0\t0x3ff0000000000000\t1.0");
    assert_eq!(lines[1], "1\t0xbcb1a62633145c07\t-2.4492935982947064e-16");
}

#[test]
fn keystream_count_out_of_range_exits_2() {
    let dir = tempfile::tempdir().unwrap();
    for count in ["0", "10000001"] {
        let out = robosync(&["chaos", "keystream", "--count", count], dir.path());
        assert_eq!(out.status.code(), Some(2), "--count {count}");
        assert!(stderr(&out).contains("--count"), "{}", stderr(&out));
        assert!(out.stdout.is_empty());
    }
}

#[test]
fn sensitivity_json_gives_the_documented_horizons() {
    let dir = tempfile::tempdir().unwrap();
    let j = ok_json(&robosync(&["chaos", "sensitivity", "--json"], dir.path()));
    assert_eq!(j["first_propagated_difference"], 2);
    let iterations: Vec<u64> = j["horizons"]
        .as_array()
        .unwrap()
        .iter()
        .map(|h| h["iteration"].as_u64().unwrap())
        .collect();
    assert_eq!(iterations, [39, 58, 67]); // docs/chaos.md, key sensitivity table
}

#[test]
fn bifurcation_writes_png_svg_and_csv_with_one_row_per_point() {
    let dir = tempfile::tempdir().unwrap();
    let args = [
        "chaos",
        "bifurcation",
        "--param",
        "eta",
        "--from",
        "-1",
        "--to",
        "0",
        "--steps",
        "11",
        "--samples",
        "20",
        "--transient",
        "100",
        "--out",
        "bif",
    ];
    let out = robosync(&args, dir.path());
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("bif/bifurcation.png"), "{text}");
    for f in ["bifurcation.png", "bifurcation.svg", "bifurcation.csv"] {
        let len = dir.path().join("bif").join(f).metadata().unwrap().len();
        assert!(len > 100, "{f}: {len} bytes");
    }
    let csv = std::fs::read_to_string(dir.path().join("bif/bifurcation.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("eta,xa1"));
    let rows: Vec<(f64, f64)> = lines
        .map(|l| {
            let (p, x) = l.split_once(',').unwrap();
            (p.parse().unwrap(), x.parse().unwrap())
        })
        .collect();
    assert_eq!(rows.len(), 11 * 20);
    assert_eq!(rows[0].0, -1.0);
    assert_eq!(rows[rows.len() - 1].0, 0.0);
    assert!(rows.iter().all(|&(_, x)| x.abs() <= 1.0));
}

#[test]
fn bifurcation_counts_diverged_values_and_leaves_them_out() {
    let dir = tempfile::tempdir().unwrap();
    let j = ok_json(&robosync(
        &[
            "chaos",
            "bifurcation",
            "--param",
            "b",
            "--from",
            "0.5",
            "--to",
            "1.5",
            "--steps",
            "11",
            "--samples",
            "20",
            "--transient",
            "200",
            "--json",
        ],
        dir.path(),
    ));
    let diverged = j["diverged_count"].as_u64().unwrap();
    assert!(diverged > 0 && diverged < 11, "{j}");
    assert!(j["diverged"]
        .as_array()
        .unwrap()
        .iter()
        .all(|b| b.as_f64().unwrap() > 1.0));
    assert_eq!(j["points"].as_u64().unwrap(), 20 * (11 - diverged));
    // The default output folder.
    let csv = std::fs::read_to_string(dir.path().join("out/bifurcation/bifurcation.csv")).unwrap();
    assert_eq!(csv.lines().count() as u64, 1 + 20 * (11 - diverged));
}

#[test]
fn bifurcation_bad_flags_exit_2_naming_the_flag_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let base = ["chaos", "bifurcation", "--param", "b"];
    let cases: [(&[&str], &str); 6] = [
        (&["--from", "0", "--to", "1", "--steps", "0"], "--steps"),
        (&["--from", "1", "--to", "1", "--steps", "5"], "--from"),
        (&["--from", "1", "--to", "0", "--steps", "5"], "--from"),
        (&["--from", "nan", "--to", "1", "--steps", "5"], "--from"),
        (&["--from", "0", "--to", "inf", "--steps", "5"], "--to"),
        (&["--from", "0", "--to", "1", "--steps", "x"], "--steps"),
    ];
    for (extra, flag) in cases {
        let args: Vec<&str> = base.iter().chain(extra).copied().collect();
        let out = robosync(&args, dir.path());
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = stderr(&out);
        assert!(err.contains(flag), "{args:?}: {err}");
    }
    let out = robosync(
        &[
            "chaos",
            "bifurcation",
            "--param",
            "d",
            "--from",
            "0",
            "--to",
            "1",
            "--steps",
            "2",
        ],
        dir.path(),
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("--param"), "{}", stderr(&out));
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        0,
        "nothing written"
    );
}

#[test]
fn diverging_key_file_exits_2_naming_b_in_every_command() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("bad.toml"),
        PAPER_TOML.replace("b = -0.5", "b = 1.5"),
    )
    .unwrap();
    let commands: [&[&str]; 4] = [
        &["chaos", "lyapunov", "--iterations", "10"],
        &["chaos", "keystream", "--count", "4"],
        &["chaos", "sensitivity"],
        &[
            "chaos",
            "bifurcation",
            "--param",
            "c",
            "--from",
            "1",
            "--to",
            "2",
            "--steps",
            "2",
        ],
    ];
    for cmd in commands {
        let args: Vec<&str> = cmd.iter().copied().chain(["--key", "bad.toml"]).collect();
        let out = robosync(&args, dir.path());
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = stderr(&out);
        assert!(
            err.contains("bad.toml") && err.contains("`b`") && err.contains("diverges"),
            "{args:?}: {err}"
        );
        assert!(out.stdout.is_empty());
    }
    assert!(!dir.path().join("out").exists());
}

#[test]
fn key_file_option_changes_the_keystream() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("paper.toml"), PAPER_TOML).unwrap();
    std::fs::write(
        dir.path().join("other.toml"),
        PAPER_TOML.replace("x_a = [1.0,", "x_a = [0.5,"),
    )
    .unwrap();
    let run = |key: &str| {
        ok_json(&robosync(
            &["chaos", "keystream", "--count", "8", "--json", "--key", key],
            dir.path(),
        ))
    };
    let default = ok_json(&robosync(
        &["chaos", "keystream", "--count", "8", "--json"],
        dir.path(),
    ));
    assert_eq!(run("paper.toml"), default);
    let other = run("other.toml");
    assert_eq!(other["keystream"][0], 0.5);
    assert_ne!(other, default);
    let missing = robosync(&["chaos", "sensitivity", "--key", "none.toml"], dir.path());
    assert_eq!(missing.status.code(), Some(2));
    assert!(stderr(&missing).contains("none.toml"));
}

#[cfg(unix)]
#[test]
fn keygen_writes_an_owner_only_file_and_refuses_to_overwrite_it() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let out = robosync(&["keygen", "--out", "fleet.key"], dir.path());
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("fleet.key") && text.contains("0600"),
        "{text}"
    );
    let path = dir.path().join("fleet.key");
    let mode = path.metadata().unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o600);
    let first = std::fs::read_to_string(&path).unwrap();
    assert!(first.starts_with("robosync-psk-v1 "));
    assert!(
        !text.contains(first.trim_start_matches("robosync-psk-v1 ").trim()),
        "secret printed"
    );

    let again = robosync(&["keygen", "--out", "fleet.key"], dir.path());
    assert_eq!(again.status.code(), Some(2));
    assert!(
        stderr(&again).contains("already exists"),
        "{}",
        stderr(&again)
    );
    assert_eq!(
        std::fs::read_to_string(&path).unwrap(),
        first,
        "key replaced"
    );

    let nowhere = robosync(&["keygen", "--out", "no/such/dir/k.key"], dir.path());
    assert_eq!(nowhere.status.code(), Some(2));
    assert!(stderr(&nowhere).contains("no/such/dir/k.key"));
}

#[test]
fn help_texts_say_what_the_numbers_mean() {
    let dir = tempfile::tempdir().unwrap();
    for (cmd, phrase) in [
        ("lyapunov", "nats per iteration"),
        ("bifurcation", "diverge"),
        ("keystream", "x̃ = x + A·s(k)"),
        ("sensitivity", "one unit in the last place"),
    ] {
        let out = robosync(&["chaos", cmd, "--help"], dir.path());
        assert!(out.status.success());
        // Help is wrapped to the terminal: compare with whitespace collapsed.
        let text = String::from_utf8_lossy(&out.stdout)
            .split_whitespace()
            .collect::<Vec<_>>()
            .join(" ");
        assert!(text.contains(phrase), "{cmd}: {text}");
    }
}
