//! The invariants of a fault run, checked on the records the nodes left.
//!
//! Every follower process's record carries its rows (time, stop flag) and the newest
//! [`TRACE_LEN`](crate::history::TRACE_LEN) accepted frames (sender, sequence, the sender's
//! time stamp, whether the node held it). From those:
//!
//! * **zero in time**: no row moves (stop flag false) on a held state older than
//!   `link.timeout_s` + slack by the sender's time stamp, and every stop comes at most that
//!   long after the last held frame;
//! * **tracking again**: after each recovery (a restart's first step, a `cont`, the end of
//!   a starvation or a link cut) the followers it concerns move again within `recovery_s`;
//! * **no frame twice**: no two accepted frames of one sender with the same sequence number
//!   and time stamp, and the node's own counter of them is 0;
//! * **no older state**: per sender, each held frame's time stamp is later than the one
//!   held before it;
//! * **closest pair** (with `[safety]`): no two robot centres closer than the radius minus
//!   the tolerance the simulator's tests allow (2·look-ahead + 1 cm);
//! * **memory flat**: each process's resident set grows by at most a bound after its first
//!   two seconds.
//!
//! A process killed by a fault left only its flight recording: its rows and counters are
//! checked, its frames are not (the recording keeps no frame trace).

use crate::node::NodeRecord;
use robosync_records::SafetyReport;
use serde::Serialize;

/// One process of a node in a fault run, and what it left.
#[derive(Clone, Debug)]
pub struct Process {
    /// Its record (rebuilt from the flight recording when it was killed).
    pub record: NodeRecord,
    /// Whether the robot is a follower.
    pub follower: bool,
    /// Whether its record came from its flight recording (no frame trace).
    pub from_flight: bool,
    /// Resident-set samples: (simulated time s, KiB).
    pub memory: Vec<(f64, u64)>,
}

/// The end of a fault: the followers it concerns should track again soon after.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Recovery {
    /// What recovered (`leader restarted`, `f3 cont`, …).
    pub label: String,
    /// Simulated time of the recovery, s.
    pub at_s: f64,
    /// The followers that should track again.
    pub followers: Vec<String>,
}

/// What the invariants are checked against.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bounds {
    /// `link.timeout_s`.
    pub timeout_s: f64,
    /// Slack over the timeout for scheduling and the recording period, s.
    pub slack_s: f64,
    /// Tracking again within this of a recovery, s.
    pub recovery_s: f64,
    /// Growth of a resident set allowed, KiB.
    pub memory_growth_kib: u64,
    /// The origin of simulated time, Unix ns.
    pub origin_unix_ns: u64,
    /// Simulated seconds per wall-clock second.
    pub time_scale: f64,
    /// Warm-up before a process's memory is its baseline, simulated s.
    pub memory_warmup_s: f64,
}

/// One invariant's verdict.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Verdict {
    /// The invariant.
    pub invariant: String,
    /// Its bound, as text.
    pub bound: String,
    /// The worst measured figure, as text.
    pub measured: String,
    /// The worst figure as a number (s, count, m or KiB), when there is one.
    pub value: Option<f64>,
    /// Held (`None`: not measured).
    pub pass: Option<bool>,
    /// A line per node or event.
    pub details: Vec<String>,
}

/// All the verdicts of a run.
pub fn check(
    processes: &[Process],
    recoveries: &[Recovery],
    bounds: &Bounds,
    safety: Option<(&SafetyReport, f64)>,
) -> Vec<Verdict> {
    let mut v = vec![
        zero_in_time(processes, bounds),
        tracking_again(processes, recoveries, bounds),
        no_frame_twice(processes),
        no_older_state(processes),
    ];
    if let Some((report, bound)) = safety {
        v.push(closest_pair(report, bound));
    }
    v.push(memory_flat(processes, bounds));
    v
}

/// The held frames of a record, oldest first: (simulated time, sender's time stamp).
fn held(rec: &NodeRecord) -> Vec<(f64, u64)> {
    rec.latency
        .recent
        .iter()
        .filter(|s| s.held)
        .map(|s| (s.t_s, s.sent_unix_ns))
        .collect()
}

fn zero_in_time(processes: &[Process], b: &Bounds) -> Verdict {
    let limit = b.timeout_s + b.slack_s;
    let mut worst_stop = 0.0f64;
    let mut moving_stale = 0usize;
    let mut details = Vec::new();
    for p in processes.iter().filter(|p| p.follower && !p.from_flight) {
        let h = held(&p.record);
        let Some(&(first_t, _)) = h.first() else {
            continue;
        };
        let s = &p.record.series;
        let (mut stop_max, mut stale, mut first_stale) = (0.0f64, 0usize, None);
        let mut k = 0; // held frames at or before row i: h[..k]
        for i in 0..s.t_s.len() {
            let t = s.t_s[i];
            while k < h.len() && h[k].0 <= t {
                k += 1;
            }
            if t < first_t || k == 0 {
                continue;
            }
            let (ta, sent) = h[k - 1];
            let now_ns = b.origin_unix_ns as f64 + t / b.time_scale * 1e9;
            let age_s = (now_ns - sent as f64) / 1e9 * b.time_scale;
            let stopped = s.stopped.get(i).copied().unwrap_or(true);
            if !stopped && (t - ta > limit || age_s > limit) {
                stale += 1;
                first_stale.get_or_insert(t);
            }
            if stopped && i > 0 && !s.stopped[i - 1] {
                stop_max = stop_max.max(t - ta);
            }
        }
        worst_stop = worst_stop.max(stop_max);
        moving_stale += stale;
        details.push(format!(
            "{}: {}; {} rows moved on a state older than {:.2} s{}",
            p.record.id,
            if stop_max > 0.0 {
                format!("stopped at most {stop_max:.3} s after its last held frame")
            } else {
                "never stopped once tracking".into()
            },
            stale,
            limit,
            first_stale
                .map(|t| format!(" (the first at t = {t:.2} s)"))
                .unwrap_or_default()
        ));
    }
    Verdict {
        invariant: "a follower commands zero within link.timeout_s of losing usable state".into(),
        bound: format!(
            "≤ {:.2} s ({:.2} s + {:.2} s slack)",
            limit, b.timeout_s, b.slack_s
        ),
        measured: format!("{worst_stop:.3} s; {moving_stale} rows moved on a stale state"),
        value: Some(worst_stop),
        pass: Some(worst_stop <= limit && moving_stale == 0),
        details,
    }
}

fn tracking_again(processes: &[Process], recoveries: &[Recovery], b: &Bounds) -> Verdict {
    let mut worst = 0.0f64;
    let mut missing = 0usize;
    let mut details = Vec::new();
    for r in recoveries {
        let mut times = Vec::new();
        let mut killed = Vec::new();
        for id in &r.followers {
            // The process of that robot that runs at the recovery, else the first after it.
            let of_robot = || processes.iter().filter(|p| p.record.id == *id);
            let spans = |p: &&Process| {
                let t = &p.record.series.t_s;
                t.first().is_some_and(|&a| a <= r.at_s) && t.last().is_some_and(|&b| b >= r.at_s)
            };
            let p = of_robot().find(spans).or_else(|| {
                of_robot().find(|p| p.record.series.t_s.first().is_some_and(|&a| a >= r.at_s))
            });
            let back = p.and_then(|p| {
                let s = &p.record.series;
                (0..s.t_s.len())
                    .find(|&i| s.t_s[i] >= r.at_s && !s.stopped[i])
                    .map(|i| s.t_s[i] - r.at_s)
            });
            match back {
                Some(d) => {
                    worst = worst.max(d);
                    times.push((id.as_str(), d));
                }
                // Killed by a later fault before it moved again: nothing to measure.
                None if p.is_some_and(|p| p.from_flight) => killed.push(id.as_str()),
                None => missing += 1,
            }
        }
        let slowest = times.iter().copied().max_by(|a, b| a.1.total_cmp(&b.1));
        details.push(format!(
            "{} at t = {:.2} s: {} of {} followers moving again{}{}",
            r.label,
            r.at_s,
            times.len(),
            r.followers.len(),
            slowest
                .map(|(id, d)| format!(", the last ({id}) after {d:.3} s"))
                .unwrap_or_default(),
            if killed.is_empty() {
                String::new()
            } else {
                format!("; killed before it moved again: {}", killed.join(", "))
            }
        ));
    }
    Verdict {
        invariant: "a follower tracks again after a recovery".into(),
        bound: format!("≤ {:.2} s", b.recovery_s),
        measured: format!(
            "{worst:.3} s{}",
            if missing > 0 {
                format!("; {missing} never moved again")
            } else {
                String::new()
            }
        ),
        value: Some(worst),
        pass: Some(worst <= b.recovery_s && missing == 0),
        details,
    }
}

fn no_frame_twice(processes: &[Process]) -> Verdict {
    let mut counted = 0u64;
    let mut traced = 0usize;
    let mut details = Vec::new();
    for p in processes.iter().filter(|p| p.follower) {
        let mut seen = std::collections::BTreeSet::new();
        let twice = p
            .record
            .latency
            .recent
            .iter()
            .filter(|s| s.sent_unix_ns != 0 && !seen.insert((s.from, s.sequence, s.sent_unix_ns)))
            .count();
        let c = p.record.stats.frames_accepted_twice;
        counted += c;
        traced += twice;
        if c > 0 || twice > 0 {
            details.push(format!(
                "{}: {c} counted by the node, {twice} in its frame trace",
                p.record.id
            ));
        }
    }
    let total = counted + traced as u64;
    Verdict {
        invariant: "no frame accepted twice".into(),
        bound: "0".into(),
        measured: total.to_string(),
        value: Some(total as f64),
        pass: Some(total == 0),
        details,
    }
}

fn no_older_state(processes: &[Process]) -> Verdict {
    let mut total = 0usize;
    let mut details = Vec::new();
    for p in processes.iter().filter(|p| p.follower) {
        let mut last: std::collections::BTreeMap<usize, u64> = Default::default();
        let mut bad = 0usize;
        for s in p.record.latency.recent.iter().filter(|s| s.held) {
            let prev = last.insert(s.from, s.sent_unix_ns);
            if prev.is_some_and(|before| s.sent_unix_ns <= before) {
                bad += 1;
            }
        }
        total += bad;
        if bad > 0 {
            details.push(format!(
                "{}: {bad} held frames not newer than the one held before",
                p.record.id
            ));
        }
    }
    Verdict {
        invariant: "no state held older than one held before".into(),
        bound: "0".into(),
        measured: total.to_string(),
        value: Some(total as f64),
        pass: Some(total == 0),
        details,
    }
}

fn closest_pair(report: &SafetyReport, bound_m: f64) -> Verdict {
    let d = report.min_pair_distance_m;
    Verdict {
        invariant: "no pair closer than the simulator's bound ([safety])".into(),
        bound: format!("≥ {bound_m:.3} m"),
        measured: d.map_or("no pair".into(), |d| {
            format!(
                "{d:.3} m{}",
                report
                    .min_pair_t_s
                    .map(|t| format!(" at t = {t:.2} s"))
                    .unwrap_or_default()
            )
        }),
        value: d,
        pass: Some(d.is_none_or(|d| d >= bound_m)),
        details: vec![report.describe()],
    }
}

fn memory_flat(processes: &[Process], b: &Bounds) -> Verdict {
    let mut worst: Option<(i64, String)> = None;
    let mut details = Vec::new();
    for p in processes {
        // From the warm-up after the process's first sample, or after t = 0 if it was
        // sampled during the start-up.
        let Some(&(t0, _)) = p.memory.first() else {
            continue;
        };
        let t0 = t0.max(0.0);
        let after: Vec<&(f64, u64)> = p
            .memory
            .iter()
            .filter(|(t, _)| *t >= t0 + b.memory_warmup_s)
            .collect();
        let (Some(first), Some(last)) = (after.first(), after.last()) else {
            continue;
        };
        let peak = after.iter().map(|(_, k)| *k).max().unwrap_or(last.1);
        let growth = peak as i64 - first.1 as i64;
        details.push(format!(
            "{}: {} KiB at t = {:.1} s, peak {} KiB, {} KiB at t = {:.1} s ({} samples)",
            p.record.id,
            first.1,
            first.0,
            peak,
            last.1,
            last.0,
            after.len()
        ));
        if worst.as_ref().is_none_or(|(g, _)| growth > *g) {
            worst = Some((growth, p.record.id.clone()));
        }
    }
    Verdict {
        invariant: "memory flat (resident-set growth after warm-up)".into(),
        bound: format!("≤ {} KiB per process", b.memory_growth_kib),
        measured: worst
            .as_ref()
            .map_or("not measured".into(), |(g, id)| format!("{g} KiB ({id})")),
        value: worst.as_ref().map(|(g, _)| *g as f64),
        pass: worst.map(|(g, _)| g <= b.memory_growth_kib as i64),
        details,
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // a test fails loudly on the first surprise
mod tests {
    use super::*;
    use crate::history::LatencySample;

    const ORIGIN: u64 = 1_000_000_000_000;

    fn bounds() -> Bounds {
        Bounds {
            timeout_s: 0.5,
            slack_s: 0.2,
            recovery_s: 1.0,
            memory_growth_kib: 1024,
            origin_unix_ns: ORIGIN,
            time_scale: 1.0,
            memory_warmup_s: 2.0,
        }
    }

    /// A follower that receives a frame every 20 ms from t = 0.1 s to `gap.0`, none until
    /// `gap.1`, then again to 10 s, and stops `stop_after` s after its last held frame.
    fn follower(gap: (f64, f64), stop_after: f64) -> Process {
        let mut rec = NodeRecord {
            id: "f1".into(),
            index: 1,
            ..Default::default()
        };
        let mut last = None;
        let mut seq = 0;
        for k in 0..1000 {
            let t = k as f64 * 0.01;
            let frame = k % 2 == 0 && t >= 0.1 && !(gap.0 <= t && t < gap.1);
            if frame {
                rec.latency.recent.push(LatencySample {
                    from: 0,
                    sequence: seq,
                    latency_ns: 1_000_000,
                    t_s: t,
                    sent_unix_ns: ORIGIN + (t * 1e9) as u64 - 1_000_000,
                    held: true,
                });
                seq += 1;
                last = Some(t);
            }
            rec.series.t_s.push(t);
            rec.series
                .stopped
                .push(last.is_none_or(|ta| t - ta > stop_after));
        }
        Process {
            record: rec,
            follower: true,
            from_flight: false,
            memory: Vec::new(),
        }
    }

    fn verdict<'a>(v: &'a [Verdict], what: &str) -> &'a Verdict {
        v.iter().find(|x| x.invariant.contains(what)).unwrap()
    }

    fn recovery(at_s: f64) -> Recovery {
        Recovery {
            label: "leader restarted".into(),
            at_s,
            followers: vec!["f1".into()],
        }
    }

    #[test]
    fn a_follower_that_stops_in_time_and_moves_again_passes() {
        let v = check(
            &[follower((4.0, 6.0), 0.5)],
            &[recovery(6.0)],
            &bounds(),
            None,
        );
        for x in &v {
            assert_ne!(x.pass, Some(false), "{x:?}");
        }
        let z = verdict(&v, "zero");
        assert!((z.value.unwrap() - 0.5).abs() < 0.011, "{z:?}");
        let t = verdict(&v, "tracks again");
        assert!(t.value.unwrap() < 0.02, "{t:?}");
        assert_eq!(verdict(&v, "memory").pass, None);
    }

    #[test]
    fn a_follower_that_stops_late_fails_zero_in_time() {
        let v = check(&[follower((4.0, 6.0), 0.9)], &[], &bounds(), None);
        let z = verdict(&v, "zero");
        assert_eq!(z.pass, Some(false), "{z:?}");
        assert!(z.measured.contains("rows moved on a stale state"), "{z:?}");
    }

    #[test]
    fn moving_on_a_state_stale_by_its_time_stamp_fails_even_if_accepted_just_now() {
        // After a freeze, frames sent long ago are accepted at once: the held state is old.
        let mut p = follower((4.0, 6.0), 0.5);
        for s in p.record.latency.recent.iter_mut().filter(|s| s.t_s >= 6.0) {
            s.sent_unix_ns -= 2_000_000_000;
        }
        let v = check(&[p], &[], &bounds(), None);
        assert_eq!(verdict(&v, "zero").pass, Some(false));
    }

    #[test]
    fn a_follower_that_never_moves_again_or_too_late_fails_tracking() {
        let v = check(
            &[follower((4.0, 10.0), 0.5)],
            &[recovery(6.0)],
            &bounds(),
            None,
        );
        let t = verdict(&v, "tracks again");
        assert_eq!(t.pass, Some(false));
        assert!(t.measured.contains("never moved again"), "{t:?}");
        let v = check(
            &[follower((4.0, 7.5), 0.5)],
            &[recovery(6.0)],
            &bounds(),
            None,
        );
        let t = verdict(&v, "tracks again");
        assert_eq!(t.pass, Some(false));
        assert!((t.value.unwrap() - 1.5).abs() < 0.011, "{t:?}");
    }

    #[test]
    fn a_frame_accepted_twice_or_an_older_state_held_fails() {
        let mut p = follower((4.0, 6.0), 0.5);
        let again = p.record.latency.recent[10];
        p.record.latency.recent.push(again);
        let v = check(&[p], &[], &bounds(), None);
        assert_eq!(verdict(&v, "twice").pass, Some(false));
        // A repeat is also older than the newest held.
        assert_eq!(verdict(&v, "older").pass, Some(false));

        let mut p = follower((4.0, 6.0), 0.5);
        p.record.stats.frames_accepted_twice = 1;
        assert_eq!(
            verdict(&check(&[p], &[], &bounds(), None), "twice").pass,
            Some(false)
        );

        // A restarted sender counts from 0 again, at later time stamps: not older.
        let mut p = follower((4.0, 6.0), 0.5);
        for (k, s) in p
            .record
            .latency
            .recent
            .iter_mut()
            .filter(|s| s.t_s >= 6.0)
            .enumerate()
        {
            s.sequence = k as u64;
        }
        let v = check(&[p.clone()], &[], &bounds(), None);
        assert_eq!(verdict(&v, "older").pass, Some(true));
        assert_eq!(verdict(&v, "twice").pass, Some(true));
        // An older frame held after a newer one fails; the same frame not held does not.
        let n = p.record.latency.recent.len();
        p.record.latency.recent.swap(n - 1, n - 2);
        assert_eq!(
            verdict(&check(&[p.clone()], &[], &bounds(), None), "older").pass,
            Some(false)
        );
        p.record.latency.recent[n - 1].held = false;
        assert_eq!(
            verdict(&check(&[p], &[], &bounds(), None), "older").pass,
            Some(true)
        );
    }

    #[test]
    fn the_closest_pair_and_memory_growth_are_checked_against_their_bounds() {
        let report = SafetyReport {
            filter: true,
            radius_m: 0.3,
            min_pair_distance_m: Some(0.15),
            ..Default::default()
        };
        let v = check(&[], &[], &bounds(), Some((&report, 0.19)));
        assert_eq!(verdict(&v, "closer").pass, Some(false));
        let v = check(&[], &[], &bounds(), Some((&report, 0.1)));
        assert_eq!(verdict(&v, "closer").pass, Some(true));

        let mut p = follower((4.0, 6.0), 0.5);
        // Warm-up growth is not counted; 2 MiB after it is.
        p.memory = vec![(0.0, 1000), (1.0, 9000), (2.5, 10_000), (9.0, 10_500)];
        let v = check(&[p.clone()], &[], &bounds(), None);
        assert_eq!(verdict(&v, "memory").pass, Some(true), "{:?}", v);
        assert_eq!(verdict(&v, "memory").value, Some(500.0));
        p.memory.push((9.5, 12_048));
        let v = check(&[p], &[], &bounds(), None);
        assert_eq!(verdict(&v, "memory").pass, Some(false));
    }
}
