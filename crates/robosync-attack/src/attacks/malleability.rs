//! Malleability in a closed loop.

use robosync_core::controller::{rk4_step, Reference};
use robosync_core::kinematics::unicycle_velocity;
use robosync_core::Vec2;
use robosync_link::Mode;

use super::{meters, Bench, Cell, Row};
use crate::lab::{Capture, LabConfig, MODES};
use crate::LabError;

/// A leader and a follower integrated together; from `attack_from_s` on the attacker adds
/// `delta` to both position values of every frame and wins the race to the follower (its copy
/// arrives first, the original then counts as a duplicate).
#[derive(Clone, Debug)]
pub struct SteerResult {
    /// Mean follower − leader position over the last half of the attack, m.
    pub mean_offset_m: [f64; 2],
    /// Tampered frames sent.
    pub tampered: usize,
    /// Tampered frames the follower accepted.
    pub tampered_accepted: usize,
}

/// Runs the closed loop of `mode` with the tampering attacker.
pub fn steer(
    cfg: &LabConfig,
    mode: Mode,
    delta: [f64; 2],
    attack_from_s: f64,
) -> Result<SteerResult, LabError> {
    let secret = cfg.secret(mode)?;
    let mut tx = cfg.sender(&secret)?;
    let mut rx = cfg.receiver(&secret)?;
    let (start, rd0) = cfg.start();
    let (mut leader, mut follower) = (start, start);
    let (mut rd_l, mut rd_f) = (rd0, rd0);
    let mut reference = Reference::default();
    let spf = cfg.steps_per_frame();
    let steps = (cfg.duration_s / cfg.step_s).round() as usize;
    let measure_from = attack_from_s + 0.5 * (cfg.duration_s - attack_from_s);
    let (mut sum, mut count) = ([0.0f64; 2], 0usize);
    let (mut tampered, mut tampered_accepted) = (0usize, 0usize);
    for step in 0..steps {
        let t = step as f64 * cfg.step_s;
        let o = cfg.leader_step(&leader, t, rd_l);
        if step % spf == 0 {
            let v = unicycle_velocity(leader.heading, o.command.twist);
            let st = robosync_link::LeaderState {
                position: leader.position.to_array(),
                velocity: v.to_array(),
                acceleration: None,
            };
            let frame = tx
                .seal(&st, (t * 1e9) as u64)
                .map_err(|e| LabError::Link(e.to_string()))?;
            let mut arrivals = Vec::new();
            if t >= attack_from_s {
                let mut f = frame.clone();
                for (i, d) in delta.iter().enumerate() {
                    let off = Capture::value_offset(i);
                    let mut b = [0u8; 8];
                    b.copy_from_slice(&f[off..off + 8]);
                    let mut v = (f64::from_le_bytes(b) + d).to_le_bytes();
                    if v == b {
                        // Ciphertext read as a huge number absorbs δ: change a bit instead,
                        // so that every tampered frame differs from the original.
                        v[0] ^= 1;
                    }
                    f[off..off + 8].copy_from_slice(&v);
                }
                tampered += 1;
                arrivals.push((f, true));
            }
            arrivals.push((frame, false));
            for (f, forged) in arrivals {
                if let Ok(a) = rx.open(&f) {
                    if forged {
                        tampered_accepted += 1;
                    }
                    reference = Reference {
                        position: Vec2::new(a.state.position[0], a.state.position[1]),
                        velocity: Vec2::new(a.state.velocity[0], a.state.velocity[1]),
                        acceleration: Vec2::ZERO,
                    };
                }
            }
        }
        let held = reference;
        let of = rk4_step(&cfg.gains, &follower, cfg.step_s, |_| held, rd_f, None);
        leader = o.state;
        rd_l = o.last_rd;
        follower = of.state;
        rd_f = of.last_rd;
        if t >= measure_from {
            sum[0] += follower.position.x - leader.position.x;
            sum[1] += follower.position.y - leader.position.y;
            count += 1;
        }
    }
    let c = count.max(1) as f64;
    Ok(SteerResult {
        mean_offset_m: [sum[0] / c, sum[1] / c],
        tampered,
        tampered_accepted,
    })
}

/// Row: malleability — `δ` added to the ciphertext moves the follower by `δ`.
pub fn malleability_row(bench: &Bench) -> Result<Row, LabError> {
    let cfg = &bench.cfg;
    let delta: [f64; 2] = [0.5, -0.3];
    let from = (0.3 * cfg.duration_s).max(cfg.period_s);
    let dn = delta[0].hypot(delta[1]);
    let mut cells = Vec::new();
    for &mode in &MODES {
        let r = steer(cfg, mode, delta, from)?;
        let off = r.mean_offset_m;
        let moved = off[0].hypot(off[1]);
        let toward = (off[0] - delta[0]).hypot(off[1] - delta[1]);
        let wins = r.tampered_accepted > 0 && toward < 0.2 * dn;
        cells.push(
            Cell::new(
                mode,
                wins,
                format!(
                    "{} of {} tampered frames accepted; follower ends {} from the leader{}",
                    r.tampered_accepted,
                    r.tampered,
                    meters(moved),
                    if wins {
                        format!(" (δ = {}, off by {})", meters(dn), meters(toward))
                    } else {
                        String::new()
                    }
                ),
            )
            .fig("delta_m", dn)
            .fig("mean_offset_m", moved)
            .fig("offset_error_from_delta_m", toward)
            .fig("tampered", r.tampered as f64)
            .fig("tampered_accepted", r.tampered_accepted as f64),
        );
    }
    Ok(Row {
        id: "malleability".into(),
        attack: "malleability (steer the follower)".into(),
        how: format!("From t = {from} s the attacker adds δ = (0.5, −0.3) m to both position values of every frame and delivers its copy first; closed loop of leader and follower (paper gains). Succeeds when the follower's mean offset from the leader over the last part of the run is δ to within 20 %."),
        cells,
    })
}
