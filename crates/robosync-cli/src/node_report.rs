//! What a node prints on its standard error: its events as they happen and its closing line.

use robosync_net::{NodeEvent, NodeRecord};

/// Prints node `name`'s event `e` as one line.
pub(crate) fn print_event(name: &str, e: &NodeEvent) {
    match e {
        NodeEvent::Started { t_s } => eprintln!("{name}: started at t = {t_s:.3} s"),
        NodeEvent::Receiving { t_s } => eprintln!("{name}: t = {t_s:.3} s: frames arrive, tracking"),
        NodeEvent::TimedOut { t_s, silent_s } => eprintln!(
            "{name}: t = {t_s:.3} s: no frame accepted for {silent_s:.3} s, commanding zero velocity"
        ),
        NodeEvent::Waiting {
            t_s,
            waited_s,
            reports,
            handshake,
        } => {
            let what = if *handshake {
                "a session handshake with the leader (none completed yet)"
            } else {
                "the leader's first frame"
            };
            eprintln!(
                "{name}: t = {t_s:.3} s: waiting for {what}, {waited_s:.0} s so far (report \
                 {reports}); standing still. Is the leader running, and does one of them \
                 --connect to the other's --listen endpoint?"
            )
        }
        NodeEvent::Odometry { t_s, receiving: true } => {
            eprintln!("{name}: t = {t_s:.3} s: odometry arrives, driving the robot")
        }
        NodeEvent::Odometry { t_s, receiving: false } => eprintln!(
            "{name}: t = {t_s:.3} s: no odometry, commanding zero velocity"
        ),
        NodeEvent::Stopped { t_s, reason } => {
            eprintln!("{name}: t = {t_s:.3} s: stopped the robot ({reason})")
        }
        _ => {}
    }
}

/// A node's closing line; `follower` and `session` (a session mode) say what a silent run
/// lacked.
pub(crate) fn node_line(r: &NodeRecord, follower: bool, session: bool) -> String {
    let lat = match r.latency_summary() {
        Some((p50, p99, max)) => format!(
            ", latency p50 {:.0} µs p99 {:.0} µs max {:.0} µs",
            p50 as f64 / 1e3,
            p99 as f64 / 1e3,
            max as f64 / 1e3
        ),
        None => String::new(),
    };
    let st = &r.stats;
    // `[safety]`: the neighbour poses and the filter.
    let safety = if st.pose_frames_sent + st.pose_frames_accepted > 0 {
        format!(
            "; poses {} sent, {} accepted, {} refused, {} stale drops, {} blind steps, {} filter interventions, {} infeasible steps",
            st.pose_frames_sent,
            st.pose_frames_accepted,
            st.pose_frames_refused,
            st.stale_neighbour_drops,
            st.blind_steps,
            st.filter_interventions,
            st.infeasible_steps
        )
    } else {
        String::new()
    };
    // A follower that never heard its leader says so instead of "0 timeouts".
    let never = match (follower && st.frames_accepted == 0 && st.steps > 0, session) {
        (false, _) => String::new(),
        (true, false) => "; no frame accepted in the whole run, so it stood still".to_string(),
        (true, true) => format!(
            "; no frame accepted in the whole run, so it stood still ({} session handshakes \
             completed)",
            st.handshakes_completed
        ),
    };
    format!(
        "{}: {} steps, {} missed deadlines, {} frames sent, {} accepted, {} refused, {} timeouts{lat}{safety}{never}",
        r.id,
        st.steps,
        st.missed_deadlines,
        st.frames_sent,
        st.frames_accepted,
        st.frames_refused.values().sum::<u64>(),
        st.timeouts
    )
}
