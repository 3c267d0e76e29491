//! A day: a leader and three followers in a session mode on the in-memory bus,
//! `link.rekey_s = 120`, 24 h = 86 400 simulated seconds, control and frames at 50 Hz
//! (`step_s = link.period_s = 0.02`; the paper's 1 kHz steps would be 20 times as many).
//! The nodes run in turn on one thread (`run_nodes_in_turn`: the lockstep clock's order and
//! records without a context switch per step). Measured through the run: the process's
//! resident memory (VmRSS every simulated minute), every session of every link
//! (the first frame each follower accepted under a new stream), every frame the leader
//! sealed and every frame a follower accepted or refused, the gaps between accepted frames,
//! and each follower's distance to the leader on every recorded row.
//!
//! The full day (17·10⁶ node steps) is `#[ignore]`d in the debug workspace tests; CI runs it
//! alone in its release test binary (`cargo test --release -p robosync-net --test
//! day_in_a_minute -- --ignored`). The debug tests run the same checks over half an hour in
//! `chaos+session` (15 sessions per link). Each is alone in its run of this binary, so
//! nothing else allocates in the process while it runs.
//!
//! `ROBOSYNC_DAY_OUT=DIR` writes the figures as `DIR/day.json` and the figure `DIR/net-day`
//! (PNG and SVG: resident memory over the day, and the frame gap across every rekey).
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on the first surprise

mod common;
use common::T0_NS;
use robosync_net::{
    run_nodes_in_turn, FrameEvent, FrameOutcome, MemoryBus, NodeObserver, NodeRecord,
};
use robosync_records::RobotSeries;
use robosync_scenario::{Mode, Scenario};
use serde::Serialize;
use std::sync::Mutex;
use std::time::{Duration, Instant};

const FOLLOWERS: usize = 3;
const REKEY_S: f64 = 120.0;
const STEP_S: f64 = 0.02;
/// Simulated seconds between two readings of VmRSS.
const SAMPLE_S: f64 = 60.0;
/// From here on every bounded buffer is full: the series (16 384 rows at 20 ms = 328 s), the
/// traces and the latency samples (4096 frames at 50 Hz = 82 s).
const FULL_S: f64 = 400.0;
/// A refused or lost frame within this many simulated seconds of a rekey counts as one lost
/// "around a rekey" (the previous session's grace is 10 s).
const AROUND_S: f64 = 10.0;
/// Shared origin: this long after the lockstep's start, ns.
const LEAD_NS: u64 = 100_000_000;

/// CPU time of this process so far (user and system), s (Linux: USER_HZ = 100).
fn cpu_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // The fields after the command name (which ends with the last ')').
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    // utime and stime are fields 14 and 15 of proc_pid_stat(5), 12 and 13 after the name.
    (ticks(11) + ticks(12)) / 100.0
}

fn scenario(cipher: Mode, duration_s: f64) -> Scenario {
    let mut s = Scenario::paper();
    for n in 2..=FOLLOWERS {
        let mut f = s.robots[1].clone();
        f.id = format!("follower{n}");
        f.x_m = 0.1 * n as f64;
        f.y_m = -0.1 * n as f64;
        s.robots.push(f);
    }
    s.link.cipher = cipher;
    s.link.rekey_s = REKEY_S;
    s.step_s = STEP_S;
    s.output.record_period_s = STEP_S;
    s.duration_s = duration_s;
    s
}

/// One session of a link as its follower saw it.
#[derive(Clone, Debug, Serialize)]
struct Session {
    /// Simulated time of the first frame accepted under it, s.
    first_frame_s: f64,
    /// Time since the previous accepted frame (of the previous session), s.
    gap_s: Option<f64>,
}

/// What one link `leader → follower` did over the run.
#[derive(Clone, Debug, Default, Serialize)]
struct LinkLog {
    follower: String,
    sealed: u64,
    accepted: u64,
    refused: u64,
    /// Accepted frames whose sequence number is not the previous one's + 1 in its stream.
    sequence_breaks: u64,
    /// Frames missing between consecutive accepted ones (a gap of n periods misses n − 1).
    lost: u64,
    /// The longest time between two accepted frames, s.
    max_gap_s: f64,
    /// Times of refused frames and of gaps, s (the first 256).
    #[serde(skip)]
    trouble_s: Vec<f64>,
    sessions: Vec<Session>,
    #[serde(skip)]
    last: Option<(f64, u64, u64)>,
    /// Distance to the leader after `metrics.settle_s`, m: the largest, and per hour.
    error_max_after_settle_m: f64,
    error_max_per_hour_m: Vec<f64>,
    rows_compared: u64,
}

#[derive(Debug, Default)]
struct DayLog {
    links: Vec<LinkLog>,
    /// The leader's newest row: (t, x, y).
    leader_row: Option<(f64, f64, f64)>,
    /// Rows of a follower without the leader's row of the same instant.
    rows_unmatched: u64,
    /// (simulated s, VmRSS bytes).
    rss: Vec<(f64, u64)>,
}

impl DayLog {
    fn new(s: &Scenario) -> Self {
        let hours = (s.duration_s / 3600.0).ceil() as usize;
        let sessions = (s.duration_s / REKEY_S) as usize + 2;
        Self {
            links: s.robots[1..]
                .iter()
                .map(|r| LinkLog {
                    follower: r.id.clone(),
                    sessions: Vec::with_capacity(sessions),
                    trouble_s: Vec::with_capacity(TROUBLE_KEPT),
                    error_max_per_hour_m: vec![0.0; hours],
                    ..Default::default()
                })
                .collect(),
            rss: Vec::with_capacity((s.duration_s / SAMPLE_S) as usize + 4),
            ..Default::default()
        }
    }
}

/// Times of trouble a link keeps (the first).
const TROUBLE_KEPT: usize = 256;

fn note(trouble: &mut Vec<f64>, t: f64) {
    if trouble.len() < TROUBLE_KEPT {
        trouble.push(t);
    }
}

/// The observer of node `node` (0: the leader, i: link i − 1).
struct Observer<'a> {
    node: usize,
    log: &'a Mutex<DayLog>,
    settle_s: f64,
    period_s: f64,
}

impl NodeObserver for Observer<'_> {
    fn frame(&self, f: &FrameEvent<'_>) {
        let mut log = self.log.lock().unwrap();
        let period = self.period_s;
        if self.node == 0 {
            if f.outcome == FrameOutcome::Sealed {
                let link = log.links.iter_mut().find(|l| l.follower == f.to).unwrap();
                link.sealed += 1;
            }
            return;
        }
        let link = &mut log.links[self.node - 1];
        match f.outcome {
            FrameOutcome::Accepted => {
                link.accepted += 1;
                let (stream, seq) = (f.stream.unwrap(), f.sequence.unwrap());
                let gap = link.last.map(|(t, _, _)| f.t_s - t);
                if let Some(g) = gap {
                    link.max_gap_s = link.max_gap_s.max(g);
                    let missed = (g / period).round() as u64;
                    if missed > 1 {
                        link.lost += missed - 1;
                        note(&mut link.trouble_s, f.t_s);
                    }
                }
                match link.last {
                    Some((_, s, q)) if s == stream => {
                        if seq != q + 1 {
                            link.sequence_breaks += 1;
                        }
                    }
                    _ => link.sessions.push(Session {
                        first_frame_s: f.t_s,
                        gap_s: gap,
                    }),
                }
                link.last = Some((f.t_s, stream, seq));
            }
            FrameOutcome::Refused(_) => {
                link.refused += 1;
                note(&mut link.trouble_s, f.t_s);
            }
            FrameOutcome::Sealed => {}
        }
    }

    fn row(&self, t_s: f64, series: &RobotSeries, k: usize) {
        let mut log = self.log.lock().unwrap();
        let (x, y) = (series.x_m[k], series.y_m[k]);
        if self.node == 0 {
            log.leader_row = Some((t_s, x, y));
            return;
        }
        let Some((tl, xl, yl)) = log.leader_row.filter(|r| r.0 == t_s) else {
            log.rows_unmatched += 1;
            return;
        };
        let link = &mut log.links[self.node - 1];
        link.rows_compared += 1;
        if tl >= self.settle_s {
            let e = (x - xl).hypot(y - yl);
            link.error_max_after_settle_m = link.error_max_after_settle_m.max(e);
            let hour = ((tl / 3600.0) as usize).min(link.error_max_per_hour_m.len() - 1);
            let h = &mut link.error_max_per_hour_m[hour];
            *h = h.max(e);
        }
    }
}

/// The figures of a run.
#[derive(Debug, Serialize)]
struct Day {
    mode: String,
    duration_s: f64,
    wall_s: f64,
    /// CPU time of the run (user and system), s.
    cpu_s: f64,
    node_steps: u64,
    rss_start_mib: f64,
    rss_full_mib: f64,
    rss_final_mib: f64,
    rss_peak_after_full_mib: f64,
    /// Final minus the reading at `FULL_S`.
    rss_growth_mib: f64,
    links: Vec<LinkLog>,
    refused_around_rekeys: u64,
    lost_around_rekeys: u64,
    leader_handshakes: u64,
    follower_handshakes: Vec<u64>,
    handshakes_refused: u64,
    rows_unmatched: u64,
    #[serde(skip)]
    rss: Vec<(f64, u64)>,
    #[serde(skip)]
    records: Vec<NodeRecord>,
}

fn mib(b: u64) -> f64 {
    b as f64 / f64::from(1 << 20)
}

/// Runs the leader and the followers of `s` in turn on this thread, reading VmRSS every
/// simulated minute.
fn run_day(s: &Scenario) -> Day {
    let rss0 = common::rss_bytes().unwrap();
    let duration_s = s.duration_s;
    let (kps, roster) = common::keys(s, "day");
    let log = Mutex::new(DayLog::new(s));
    let origin = T0_NS + LEAD_NS;
    let configs: Vec<_> = (0..s.robots.len())
        .map(|i| common::session_config(i, "day", 1.0, origin, duration_s, &kps, &roster))
        .collect();
    let observers: Vec<Observer<'_>> = (0..s.robots.len())
        .map(|node| Observer {
            node,
            log: &log,
            settle_s: s.metrics.settle_s,
            period_s: s.link.period_s,
        })
        .collect();
    let observers: Vec<&dyn NodeObserver> =
        observers.iter().map(|o| o as &dyn NodeObserver).collect();
    let wall = Instant::now();
    let cpu0 = cpu_s();
    let mut next_sample = 0.0;
    // Before each step that moves the clock: VmRSS at every simulated minute it passed, a
    // line every simulated hour.
    let sample = |mono: Duration| {
        let t_now = mono.as_secs_f64() - LEAD_NS as f64 * 1e-9;
        while next_sample <= t_now {
            let rss = common::rss_bytes().unwrap();
            log.lock().unwrap().rss.push((next_sample, rss));
            if next_sample > 0.0 && next_sample % 3600.0 == 0.0 {
                eprintln!(
                    "day: t = {:>2.0} h, {:.1} s of wall time, VmRSS {:.2} MiB",
                    next_sample / 3600.0,
                    wall.elapsed().as_secs_f64(),
                    mib(rss)
                );
            }
            next_sample += SAMPLE_S;
        }
    };
    let records =
        run_nodes_in_turn(s, &configs, &MemoryBus::new(), T0_NS, &observers, sample).unwrap();
    // The final reading, with every record still held.
    let rss_final = common::rss_bytes().unwrap();
    let wall_s = wall.elapsed().as_secs_f64();
    let mut log = log.into_inner().unwrap();
    log.rss.push((duration_s, rss_final));
    let full = log
        .rss
        .iter()
        .find(|(t, _)| *t >= FULL_S.min(duration_s))
        .map(|&(_, r)| r)
        .unwrap();
    let peak = log
        .rss
        .iter()
        .filter(|(t, _)| *t >= FULL_S.min(duration_s))
        .map(|&(_, r)| r)
        .max()
        .unwrap()
        .max(rss_final);
    // Rekeys: every session after the first.
    let near_rekey = |link: &LinkLog, t: f64| {
        link.sessions[1..]
            .iter()
            .any(|r| (r.first_frame_s - t).abs() <= AROUND_S)
    };
    let around = |refused: bool| -> u64 {
        log.links
            .iter()
            .map(|l| {
                let n = l.trouble_s.iter().filter(|&&t| near_rekey(l, t)).count() as u64;
                // A link with more trouble than the first 256 noted counts it all.
                let all = if refused { l.refused } else { l.lost };
                if l.trouble_s.len() == TROUBLE_KEPT {
                    all
                } else {
                    n.min(all)
                }
            })
            .sum()
    };
    let day = Day {
        mode: s.link.cipher.as_str().into(),
        duration_s,
        wall_s,
        cpu_s: cpu_s() - cpu0,
        node_steps: records.iter().map(|r| r.stats.steps).sum(),
        rss_start_mib: mib(rss0),
        rss_full_mib: mib(full),
        rss_final_mib: mib(rss_final),
        rss_peak_after_full_mib: mib(peak),
        rss_growth_mib: (rss_final as f64 - full as f64) / f64::from(1 << 20),
        refused_around_rekeys: around(true),
        lost_around_rekeys: around(false),
        leader_handshakes: records[0].stats.handshakes_completed,
        follower_handshakes: records[1..]
            .iter()
            .map(|r| r.stats.handshakes_completed)
            .collect(),
        handshakes_refused: records.iter().map(|r| r.stats.handshakes_refused).sum(),
        rows_unmatched: log.rows_unmatched,
        links: log.links,
        rss: log.rss,
        records,
    };
    if let Ok(dir) = std::env::var("ROBOSYNC_DAY_OUT") {
        write_out(&day, std::path::Path::new(&dir));
    }
    day
}

/// `DIR/day.json` and the figure `DIR/net-day.{png,svg}`.
fn write_out(day: &Day, dir: &std::path::Path) {
    use robosync_plot::{palette, Figure, Panel, Series};
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(
        dir.join("day.json"),
        serde_json::to_string_pretty(day).unwrap(),
    )
    .unwrap();
    let hours = |t: f64| t / 3600.0;
    let rss: Vec<(f64, f64)> = day.rss.iter().map(|&(t, r)| (hours(t), mib(r))).collect();
    let rss_at = |t: f64| {
        rss.iter()
            .rev()
            .find(|p| p.0 <= hours(t))
            .map_or(rss[0].1, |p| p.1)
    };
    let rekeys: Vec<f64> = day.links[0].sessions[1..]
        .iter()
        .map(|r| r.first_frame_s)
        .collect();
    let memory = Panel::new(
        format!(
            "resident memory of the process (VmRSS, read every simulated minute): {:+.3} MiB \
             from t = {FULL_S:.0} s to the end",
            day.rss_growth_mib
        ),
        "simulated time [h]",
        "VmRSS [MiB]",
    )
    .with_x_range(0.0, hours(day.duration_s))
    .with_y_range(0.0, (day.rss_peak_after_full_mib * 1.25).ceil())
    .with_series(Series::points(
        format!(
            "a rekey of {} ({} in all)",
            day.links[0].follower,
            rekeys.len()
        ),
        rekeys.iter().map(|&t| (hours(t), rss_at(t))).collect(),
        palette::follower(0),
    ))
    .with_series(Series::line("VmRSS", rss.clone(), palette::LEADER).with_width_px(2));
    let all: usize = day.links.iter().map(|l| l.sessions.len() - 1).sum();
    let mut gaps = Panel::new(
        format!(
            "from the last frame of a session to the first of the next, all {all} rekeys of \
             the {} links: one frame period, none lost",
            day.links.len()
        ),
        "simulated time [h]",
        "gap [ms]",
    )
    .with_x_range(0.0, hours(day.duration_s))
    .with_y_range(0.0, 60.0);
    for (i, l) in day.links.iter().enumerate() {
        let points = l.sessions[1..]
            .iter()
            .map(|r| (hours(r.first_frame_s), r.gap_s.unwrap() * 1e3))
            .collect();
        gaps = gaps.with_series(Series::points(
            format!("{} ({} rekeys)", l.follower, l.sessions.len() - 1),
            points,
            palette::follower(i),
        ));
    }
    Figure::new(format!(
        "{:.0} h simulated in {:.0} s of CPU time: a leader and {} followers in {}, rekeying \
         every {REKEY_S:.0} s",
        hours(day.duration_s),
        day.cpu_s,
        day.links.len(),
        day.mode
    ))
    .with_panel(memory)
    .with_panel(gaps)
    .with_size_px(1600, 1000)
    .save(&dir.join("net-day"))
    .unwrap();
}

fn report(day: &Day) {
    eprintln!(
        "day: {} s simulated in {} in {:.1} s of wall time, {:.1} s of CPU time ({} node \
         steps, {:.1} µs of CPU each); \
         VmRSS {:.2} MiB at start, {:.2} MiB at t = {FULL_S} s, {:.2} MiB at the end \
         (growth {:+.3} MiB, peak {:.2} MiB); handshakes: leader {}, followers {:?}, {} refused",
        day.duration_s,
        day.mode,
        day.wall_s,
        day.cpu_s,
        day.node_steps,
        day.cpu_s / day.node_steps as f64 * 1e6,
        day.rss_start_mib,
        day.rss_full_mib,
        day.rss_final_mib,
        day.rss_growth_mib,
        day.rss_peak_after_full_mib,
        day.leader_handshakes,
        day.follower_handshakes,
        day.handshakes_refused,
    );
    for l in &day.links {
        let periods: Vec<f64> = l
            .sessions
            .windows(2)
            .map(|w| w[1].first_frame_s - w[0].first_frame_s)
            .collect();
        let (lo, hi) = periods
            .iter()
            .fold((f64::MAX, 0.0f64), |(a, b), &p| (a.min(p), b.max(p)));
        eprintln!(
            "day: {}: {} sessions ({} rekeys, {:.3}–{:.3} s apart), {} of {} sealed frames \
             accepted, {} refused, {} lost, {} sequence breaks, longest gap {:.0} ms; error \
             after settling at most {:.2e} m",
            l.follower,
            l.sessions.len(),
            l.sessions.len() - 1,
            lo,
            hi,
            l.accepted,
            l.sealed,
            l.refused,
            l.lost,
            l.sequence_breaks,
            l.max_gap_s * 1e3,
            l.error_max_after_settle_m,
        );
        eprintln!(
            "day: {}: largest error per hour, m: {:.4?}",
            l.follower, l.error_max_per_hour_m
        );
    }
}

/// What every run must show.
fn check(s: &Scenario, day: &Day) {
    let period = s.link.period_s;
    for r in &day.records {
        assert_eq!(r.stats.steps, (s.duration_s / s.step_s).round() as u64);
        assert_eq!(r.stats.missed_deadlines, 0, "{}", r.id);
        assert_eq!(r.stats.handshakes_refused, 0, "{}: {:?}", r.id, r.stats);
        assert!(r.series.t_s.len() <= robosync_net::history::RECORD_ROWS);
    }
    // One session at the start, then a rekey every `rekey_s` (plus the handshake's steps).
    let expected = (s.duration_s / REKEY_S).floor() as u64;
    for (l, r) in day.links.iter().zip(&day.records[1..]) {
        let sessions = l.sessions.len() as u64;
        assert!(
            sessions == expected || sessions == expected + 1,
            "{}: {sessions} sessions in {} s",
            l.follower,
            s.duration_s
        );
        assert_eq!(r.stats.handshakes_completed, sessions, "{}", l.follower);
        for w in l.sessions.windows(2) {
            let apart = w[1].first_frame_s - w[0].first_frame_s;
            assert!(
                (REKEY_S..REKEY_S + 1.0).contains(&apart),
                "{}: sessions {apart} s apart",
                l.follower
            );
            // No frame missing across the rekey: the next frame, one period later.
            let gap = w[1].gap_s.unwrap();
            assert!((gap - period).abs() < 1e-9, "{}: gap {gap} s", l.follower);
        }
        assert_eq!(l.refused, 0, "{}: {:?}", l.follower, r.stats.frames_refused);
        assert!(r.stats.frames_refused.is_empty());
        assert_eq!(r.stats.frames_accepted_twice, 0);
        assert_eq!((l.lost, l.sequence_breaks), (0, 0), "{}", l.follower);
        assert!((l.max_gap_s - period).abs() < 1e-9, "{}", l.follower);
        // Every frame sealed was accepted (the last one may come after the follower's end).
        assert!(l.sealed - l.accepted <= 1, "{} {}", l.sealed, l.accepted);
        assert_eq!(r.stats.timeouts, 0, "{}", l.follower);
        assert!(
            l.error_max_after_settle_m < 0.05,
            "{}: {} m",
            l.follower,
            l.error_max_after_settle_m
        );
        let rows = ((s.duration_s - s.metrics.settle_s) / s.output.record_period_s) as u64;
        assert!(l.rows_compared >= rows, "{} {rows}", l.rows_compared);
    }
    assert_eq!(
        day.leader_handshakes,
        day.follower_handshakes.iter().sum::<u64>()
    );
    assert_eq!((day.refused_around_rekeys, day.lost_around_rekeys), (0, 0));
    assert_eq!(day.rows_unmatched, 0);
    assert!(
        day.rss_growth_mib < 2.0,
        "resident memory grew by {:.3} MiB from t = {FULL_S} s to the end",
        day.rss_growth_mib
    );
}

#[test]
fn half_an_hour_in_chaos_session_rekeys_every_120_s_without_losing_a_frame() {
    if common::rss_bytes().is_none() {
        eprintln!("no /proc/self/status: skipped");
        return;
    }
    let s = scenario(Mode::ChaosSession, 1800.0);
    let day = run_day(&s);
    report(&day);
    check(&s, &day);
}

#[test]
#[ignore = "the full day: 17·10⁶ node steps, run in release (see the module docs)"]
fn a_day_in_session_mode_has_720_sessions_per_link_in_flat_memory() {
    if common::rss_bytes().is_none() {
        eprintln!("no /proc/self/status: skipped");
        return;
    }
    let mode = match std::env::var("ROBOSYNC_DAY_MODE").as_deref() {
        Ok("chaos+session") => Mode::ChaosSession,
        _ => Mode::Session,
    };
    let s = scenario(mode, 86_400.0);
    let day = run_day(&s);
    report(&day);
    check(&s, &day);
    for l in &day.links {
        assert_eq!(l.sessions.len(), 720, "{}", l.follower);
    }
}
