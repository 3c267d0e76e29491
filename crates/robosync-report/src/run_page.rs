//! The run page: `index.html` in every run folder, a page that opens in any browser from a
//! file browser or a mail attachment — no network, no CDN, nothing to install.
//!
//! It holds the summary table, the figures beside it (`paths.svg`, …, linked by relative
//! name) and a playback of the robots moving along their paths: a `<canvas>` drawn by a
//! few lines of plain JavaScript from the run's positions, inlined as JSON and decimated
//! to at most [`MAX_FRAMES`] instants of at most [`MAX_ROBOTS`] robots, so the page stays
//! under about a megabyte whatever the run's length or fleet size. Positions are stored in
//! whole millimetres and headings in milliradians.
//!
//! `index.html#t=12.5` opens paused at t = 12.5 s (what the CI check's screenshots use).
//! The page reports a script error in its title and in `<body data-status="error">`;
//! a page that drew its first frame has `data-status="ok"`.

use crate::run_files::{color_of, run_files};
use robosync_plot::Rgb;
use robosync_records::RunOutput;
use robosync_scenario::{Role, Scenario};
use serde_json::{json, Value};
use std::fmt::Write as _;

pub use crate::run_files::RUN_PAGE;

/// At most this many instants are inlined for the playback (evenly spaced, the last one
/// included).
pub const MAX_FRAMES: usize = 600;

/// At most this many robots are drawn in the playback: the leader and the first followers
/// (every robot is in the summary table).
pub const MAX_ROBOTS: usize = 100;

const TEMPLATE: &str = include_str!("run_page.html");

/// The indices of at most `max` evenly spaced instants out of `len`, first and last included.
pub fn frame_indices(len: usize, max: usize) -> Vec<usize> {
    if len <= max {
        return (0..len).collect();
    }
    if max < 2 {
        return vec![len - 1; max];
    }
    (0..max)
        .map(|i| ((i as u128 * (len - 1) as u128) / (max - 1) as u128) as usize)
        .collect()
}

/// Escapes text for HTML element content and attribute values.
pub fn escape_html(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

fn hex(c: Rgb) -> String {
    format!("#{:02x}{:02x}{:02x}", c.r, c.g, c.b)
}

fn milli(v: &[f64], idx: &[usize]) -> Vec<i64> {
    idx.iter()
        .map(|&k| {
            let x = (v[k] * 1000.0).round();
            if x.is_finite() {
                x as i64
            } else {
                0
            }
        })
        .collect()
}

/// The robots the playback draws, in scenario order: indices into `scenario.robots`.
fn drawn(scenario: &Scenario, out: &RunOutput) -> Vec<usize> {
    let leader = scenario.leader_index();
    let mut v: Vec<usize> = Vec::new();
    if out
        .timeseries
        .robots
        .get(leader)
        .is_some_and(|s| !s.is_empty())
    {
        v.push(leader);
    }
    for (i, s) in out.timeseries.robots.iter().enumerate() {
        if v.len() >= MAX_ROBOTS {
            break;
        }
        if i != leader && !s.is_empty() {
            v.push(i);
        }
    }
    v.sort_unstable();
    v
}

/// The playback's data: instants, per drawn robot its id, colour and path, and the
/// leader's reference path.
pub fn playback_data(scenario: &Scenario, out: &RunOutput) -> Value {
    let ts = &out.timeseries;
    let idx = frame_indices(ts.t_s.len(), MAX_FRAMES);
    let t: Vec<f64> = idx
        .iter()
        .map(|&k| (ts.t_s[k] * 1e4).round() / 1e4)
        .collect();
    let robots: Vec<Value> = drawn(scenario, out)
        .into_iter()
        .map(|i| {
            let s = &ts.robots[i];
            json!({
                "id": scenario.robots[i].id,
                "leader": scenario.robots[i].role == Role::Leader,
                "color": hex(color_of(scenario, i)),
                "x_mm": milli(&s.x_m, &idx),
                "y_mm": milli(&s.y_m, &idx),
                "theta_mrad": milli(&s.theta_rad, &idx),
            })
        })
        .collect();
    let leader = ts
        .robots
        .get(scenario.leader_index())
        .filter(|s| !s.is_empty());
    let reference = match leader {
        Some(s) => json!({ "x_mm": milli(&s.ref_x_m, &idx), "y_mm": milli(&s.ref_y_m, &idx) }),
        None => json!({ "x_mm": [], "y_mm": [] }),
    };
    json!({ "t_s": t, "robots": robots, "reference": reference })
}

/// JSON that is safe inside a `<script>` element: no `</` closes it early.
fn script_json(v: &Value) -> String {
    v.to_string()
        .replace("</", "<\\/")
        .replace("<!--", "<\\!--")
}

fn summary_table(scenario: &Scenario, out: &RunOutput) -> String {
    let mut s = String::from(
        "<table id=\"summary\">\n<tr><th>robot</th><th>role</th><th>rms [m]</th><th>max [m]</th>\
         <th>final [m]</th><th>max t≥settle [m]</th></tr>\n",
    );
    for (i, m) in out.metrics.iter().enumerate() {
        let role = match m.role {
            Role::Leader => "leader",
            Role::Follower => "follower",
        };
        let swatch = if out.timeseries.robots.get(i).is_some_and(|r| !r.is_empty()) {
            format!(
                "<span class=\"swatch\" style=\"background:{}\"></span>",
                hex(color_of(scenario, i))
            )
        } else {
            String::new()
        };
        let _ = writeln!(
            s,
            "<tr><td>{swatch}{}</td><td class=\"text\">{role}</td><td>{:.3e}</td><td>{:.3e}</td>\
             <td>{:.3e}</td><td>{}</td></tr>",
            escape_html(&m.id),
            m.errors.error_rms_m,
            m.errors.error_max_m,
            m.errors.error_final_m,
            m.errors.max_after_settle_text()
        );
    }
    s.push_str("</table>\n");
    let l = &out.link;
    let refused: Vec<String> = l
        .frames_refused
        .iter()
        .map(|(k, v)| format!("{v} {}", escape_html(k)))
        .collect();
    let _ = writeln!(
        s,
        "<p class=\"note\">Link ({}): {} frames sent, {} delivered, {} accepted, refused: {}; \
         largest decryption error {:.3e}. {} integration steps.</p>",
        scenario.link.cipher.as_str(),
        l.frames_sent,
        l.frames_delivered,
        l.frames_accepted,
        if refused.is_empty() {
            "none".to_string()
        } else {
            refused.join(", ")
        },
        l.max_decryption_error,
        out.steps
    );
    s
}

fn figures_html(scenario: &Scenario) -> String {
    let mut s = String::new();
    for f in run_files(scenario) {
        if let Some(stem) = f.strip_suffix(".svg") {
            let _ = writeln!(
                s,
                "<figure><img src=\"{stem}.svg\" alt=\"{stem}\" loading=\"lazy\">\
                 <figcaption class=\"note\">{stem} (<a href=\"{stem}.png\">PNG</a>, \
                 <a href=\"{stem}.svg\">SVG</a>)</figcaption></figure>"
            );
        }
    }
    s.push_str(
        "<p class=\"note\">Data: <a href=\"summary.json\">summary.json</a>, \
         <a href=\"timeseries.csv\">timeseries.csv</a>.</p>\n",
    );
    s
}

/// The complete `index.html` of a run.
pub fn run_page(scenario: &Scenario, out: &RunOutput) -> String {
    let drawn = drawn(scenario, out).len();
    let recorded = out
        .timeseries
        .robots
        .iter()
        .filter(|s| !s.is_empty())
        .count();
    let frames = out.timeseries.t_s.len().min(MAX_FRAMES);
    let note = if drawn < recorded {
        format!("Playback of {frames} instants; {drawn} of {recorded} recorded robots are drawn.")
    } else {
        format!("Playback of {frames} instants.")
    };
    let title = format!("robosync run: {}", scenario.name);
    let subtitle = format!(
        "{} robots, {:.1} s simulated, step {} s, link {} every {} s.",
        scenario.robots.len(),
        scenario.duration_s,
        scenario.step_s,
        scenario.link.cipher.as_str(),
        scenario.link.period_s
    );
    // Placeholders are replaced in one pass, so text from the scenario (robot ids, the
    // name) can never be taken for a later placeholder.
    let parts: [(&str, String); 7] = [
        ("{{VERSION}}", env!("CARGO_PKG_VERSION").to_string()),
        ("{{TITLE}}", escape_html(&title)),
        ("{{SUBTITLE}}", escape_html(&subtitle)),
        ("{{PLAYBACK_NOTE}}", escape_html(&note)),
        ("{{SUMMARY}}", summary_table(scenario, out)),
        ("{{FIGURES}}", figures_html(scenario)),
        ("{{DATA}}", script_json(&playback_data(scenario, out))),
    ];
    let mut html = String::with_capacity(TEMPLATE.len() + (1 << 16));
    let mut rest = TEMPLATE;
    while let Some(at) = rest.find("{{") {
        html.push_str(&rest[..at]);
        let tail = &rest[at..];
        match parts.iter().find(|(k, _)| tail.starts_with(k)) {
            Some((k, v)) => {
                html.push_str(v);
                rest = &tail[k.len()..];
            }
            None => {
                html.push_str("{{");
                rest = &tail[2..];
            }
        }
    }
    html.push_str(rest);
    html
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_indices_are_bounded_and_keep_both_ends() {
        assert_eq!(frame_indices(5, 600), vec![0, 1, 2, 3, 4]);
        assert_eq!(frame_indices(0, 600), Vec::<usize>::new());
        let v = frame_indices(30_001, 600);
        assert_eq!(v.len(), 600);
        assert_eq!((v[0], v[599]), (0, 30_000));
        assert!(v.windows(2).all(|w| w[0] < w[1]));
    }

    #[test]
    fn robot_ids_cannot_break_out_of_the_page() {
        let mut s = Scenario::paper();
        s.duration_s = 0.2;
        s.metrics.settle_s = 0.0;
        s.robots[1].id = "</script><b>{{DATA}}".into();
        let out = robosync_sim::run(&s, |_, _| {}).unwrap();
        let html = run_page(&s, &out);
        assert_eq!(html.matches("</script>").count(), 2, "two scripts close");
        assert!(html.contains("&lt;/script&gt;&lt;b&gt;{{DATA}}"));
        assert!(!html.contains("{{SUMMARY}}"));
        // No address outside the folder: the page works offline.
        for needle in ["http://", "https://", "src=\"//"] {
            assert!(!html.contains(needle), "{needle}");
        }
    }

    #[test]
    fn playback_data_is_decimated_and_in_millimetres() {
        let mut s = Scenario::paper();
        s.duration_s = 2.0;
        s.metrics.settle_s = 0.0;
        let out = robosync_sim::run(&s, |_, _| {}).unwrap();
        let d = playback_data(&s, &out);
        let n = d["t_s"].as_array().unwrap().len();
        assert_eq!(n, out.timeseries.t_s.len().min(MAX_FRAMES));
        let r = &d["robots"][0];
        assert_eq!(r["x_mm"].as_array().unwrap().len(), n);
        let x0 = out.timeseries.robots[0].x_m[0];
        assert_eq!(r["x_mm"][0].as_i64().unwrap(), (x0 * 1000.0).round() as i64);
    }
}
