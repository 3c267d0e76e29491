//! The `[realism]` sampled-data model ([`crate::realism`]) for a whole pack of [`LANES`]
//! robots at once: the engine's followers, and a batch's followers and leaders
//! ([`crate::batch`]).
//!
//! A [`RealismPack`] sits beside a [`Pack`] and holds, in structure-of-arrays form,
//! what [`RealismState`](crate::realism::RealismState) holds for one robot: the odometry
//! estimate, the actuator delay line (one ring for the pack: `delay_steps` is the same for
//! every robot of a scenario), the last applied twist and the report counters. [`step`]
//! advances all lanes one step with the arithmetic of `RealismState::step`, operation for
//! operation, as the engine's per-lane path runs it (the pack's heading and held desired
//! heading normalised as [`Pack::state`] and [`Pack::last_rd`] do — or read as stored, as the
//! engine's leader keeps them, for a pack of [`Headings::Unit`] — then measure, control,
//! delay, limits, arc, odometry, metrics and energy), so a run gives the same bits either
//! way (the engine's tests pin it).
//!
//! Every stage is a straight-line loop over the lanes: the singular case, the limits and the
//! small-angle series of the arc are selects, not branches. What only some robots need — the
//! held desired heading of a singular ξ, the twist of clipped wheel speeds, the series of an
//! arc that hardly turns — is computed for a pack only when one of its lanes needs it (one
//! test per pack; the other lanes' bits are the same either way), and the wheel speeds the
//! limit computed are the encoders' input when none clipped. The sines, cosines and logarithms
//! are [`crate::lanemath`]'s (the scalar model uses the same ones); the counter-based draws
//! hash (seed, robot, step, draw) as [`crate::realism::uniform`] does, with the per-robot
//! part of the key hashed once. Options that are off for the scenario skip their loops
//! (they are the same for every lane). Like [`kernel::advance`](crate::kernel::advance), the
//! step is compiled for SSE2, AVX2 and AVX-512F and dispatched at run time.

use crate::kernel::{InstructionSet, Pack, LANES};
use crate::lanemath;
use crate::realism::{
    mix, RealismParams, PAIR_ENCODER, PAIR_HEADING, PAIR_POSITION, PAIR_SLIP, STREAM,
};
use robosync_core::controller::{TrackingState, XI_SINGULAR_MPS};
use robosync_core::{DiffDrive, Twist, Vec2};
use robosync_records::RealismReport;

type Lanes = [f64; LANES];

const ZERO: Lanes = [0.0; LANES];

/// How a pack's heading vectors are read at the start of a step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Headings {
    /// Normalised again, as [`Pack::state`] and [`Pack::last_rd`] read them: what the engine's
    /// followers do (their pack is shared with the ideal kernel, whose RK4 heading drifts off
    /// unit length).
    Renormalised,
    /// Read as stored: every heading of the pack is a unit vector the model produced (or a
    /// start `Heading`), as the engine's leader keeps its `TrackingState` — the batch's
    /// leaders ([`crate::batch`]) step this way with the scalar leader's bits.
    Unit,
}

/// The part of the draws' key that belongs to one robot of one run:
/// `mix(mix(seed ^ STREAM) ^ robot)` (as [`crate::realism::uniform`] keys them).
pub fn draw_key(seed: u64, robot: usize) -> u64 {
    mix(mix(seed ^ STREAM) ^ robot as u64)
}

/// The realism state of the [`LANES`] robots of one [`Pack`].
#[derive(Clone, Debug)]
pub struct RealismPack {
    /// Per lane, the robot's part of the draws' key ([`draw_key`]).
    key: [u64; LANES],
    /// How the pack's headings are read.
    headings: Headings,
    /// The odometry estimate: position and heading vector.
    est_px: Lanes,
    est_py: Lanes,
    est_rx: Lanes,
    est_ry: Lanes,
    /// Commands waiting to be applied (ν, ω), a ring of `delay_steps` entries; `next` is the
    /// oldest.
    delay_nu: Vec<Lanes>,
    delay_omega: Vec<Lanes>,
    next: usize,
    /// The twist applied during the last step.
    last_nu: Lanes,
    last_omega: Lanes,
    /// Odometry drift: the squares of the last and the largest (the square root is taken
    /// when they are reported: it is monotone, so √max = max √), and sin of the last
    /// heading drift.
    drift_final_sq: Lanes,
    drift_max_sq: Lanes,
    heading_sin_final: Lanes,
    speed_limited: [u64; LANES],
    rate_limited: [u64; LANES],
    wheel_limited: [u64; LANES],
}

impl RealismPack {
    /// The realism state of `pack`'s robots in their initial state, at rest; `robots` are
    /// their scenario indices (`None`: a padding lane), `seed` keys their draws.
    pub fn new(
        params: &RealismParams,
        pack: &Pack,
        robots: &[Option<usize>; LANES],
        seed: u64,
    ) -> Self {
        let keys = robots.map(|robot| draw_key(seed, robot.unwrap_or(0)));
        Self::keyed(params, pack, keys, Headings::Renormalised)
    }

    /// The realism state of `pack`'s robots in their initial state, at rest, each lane with
    /// its own key ([`draw_key`] of its run's seed and its robot), the headings read as
    /// `headings` says.
    pub fn keyed(
        params: &RealismParams,
        pack: &Pack,
        keys: [u64; LANES],
        headings: Headings,
    ) -> Self {
        let mut r = RealismPack {
            key: keys,
            headings,
            est_px: ZERO,
            est_py: ZERO,
            est_rx: ZERO,
            est_ry: ZERO,
            delay_nu: vec![ZERO; params.delay_steps],
            delay_omega: vec![ZERO; params.delay_steps],
            next: 0,
            last_nu: ZERO,
            last_omega: ZERO,
            drift_final_sq: ZERO,
            drift_max_sq: ZERO,
            heading_sin_final: ZERO,
            speed_limited: [0; LANES],
            rate_limited: [0; LANES],
            wheel_limited: [0; LANES],
        };
        for l in 0..LANES {
            // RealismState::new of the pack's state: the estimate starts at the true pose.
            let (hx, hy) = r.heading(pack, l);
            (r.est_px[l], r.est_py[l], r.est_rx[l], r.est_ry[l]) = (pack.px[l], pack.py[l], hx, hy);
        }
        r
    }

    /// Lane `l`'s heading vector, read as [`Headings`] says.
    fn heading(&self, p: &Pack, l: usize) -> (f64, f64) {
        match self.headings {
            Headings::Renormalised => normalised(p.rx[l], p.ry[l], 1.0, 0.0),
            Headings::Unit => (p.rx[l], p.ry[l]),
        }
    }

    /// What lane `l` of `p` reads at step `step` — [`measured`](Self::measured) of the
    /// lane's true state as this pack reads it.
    pub fn measured_in(
        &self,
        params: &RealismParams,
        p: &Pack,
        l: usize,
        step: u64,
    ) -> (Vec2, Vec2, Vec2) {
        let h = self.heading(p, l);
        let (position, heading) = self.measured_pose(params, l, (p.px[l], p.py[l]), h, step);
        (position, heading, Vec2::new(p.xix[l], p.xiy[l]))
    }

    /// Drift and limit counters of lane `l` so far (as [`RealismState::report`]).
    ///
    /// [`RealismState::report`]: crate::realism::RealismState::report
    pub fn report(&self, l: usize) -> RealismReport {
        RealismReport {
            odometry_drift_final_m: self.drift_final_sq[l].sqrt(),
            odometry_drift_max_m: self.drift_max_sq[l].sqrt(),
            odometry_heading_drift_final_rad: self.heading_sin_final[l].asin().abs(),
            speed_limited_steps: self.speed_limited[l],
            rate_limited_steps: self.rate_limited[l],
            wheel_limited_steps: self.wheel_limited[l],
        }
    }

    /// The command lane `l` applied during the last step (zero before the first).
    pub fn last_applied(&self, l: usize) -> Twist {
        Twist {
            linear_mps: self.last_nu[l],
            angular_radps: self.last_omega[l],
        }
    }

    /// What lane `l`'s controller reads at step `step` when its true state is `true_state`:
    /// (position, heading vector, ξ), the bits [`step`] measures (as
    /// [`RealismState::measured`]).
    ///
    /// [`RealismState::measured`]: crate::realism::RealismState::measured
    pub fn measured(
        &self,
        params: &RealismParams,
        l: usize,
        true_state: &TrackingState,
        step: u64,
    ) -> (Vec2, Vec2, Vec2) {
        let (p, h) = (true_state.position, true_state.heading.vector());
        let (position, heading) = self.measured_pose(params, l, (p.x, p.y), (h.x, h.y), step);
        (position, heading, true_state.xi)
    }

    /// The measured pose of lane `l` whose true pose is `(position, heading)`.
    fn measured_pose(
        &self,
        params: &RealismParams,
        l: usize,
        (x, y): (f64, f64),
        (hx, hy): (f64, f64),
        step: u64,
    ) -> (Vec2, Vec2) {
        let c = &params.config;
        let (mut px, mut py, mut rx, mut ry) = if c.odometry {
            (
                self.est_px[l],
                self.est_py[l],
                self.est_rx[l],
                self.est_ry[l],
            )
        } else {
            (x, y, hx, hy)
        };
        let step_key = mix(self.key[l] ^ step);
        if c.pose_noise_std_m > 0.0 {
            (px, py) = pose_noise(px, py, step_key, c.pose_noise_std_m);
        }
        if c.heading_noise_std_rad > 0.0 {
            (rx, ry) = heading_noise(rx, ry, step_key, c.heading_noise_std_rad);
        }
        (Vec2::new(px, py), Vec2::new(rx, ry))
    }
}

/// What one step of a pack needs besides the packs themselves.
#[derive(Clone, Copy, Debug)]
pub struct RealismBlock<'a> {
    /// The model's parameters (the same for every robot of a scenario).
    pub params: &'a RealismParams,
    /// Step, s.
    pub dt: f64,
    /// The step's number k (t = k·dt), the draws' key.
    pub step: u64,
    /// Whether t ≥ `metrics.settle_s`.
    pub settled: bool,
    /// The model whose wheel speeds the energy is measured on.
    pub energy_drive: &'a DiffDrive,
}

/// The uniform number [`crate::realism::uniform`] draws for `draw` of the step whose key is
/// `step_key = mix(robot key ^ step)`, the same bits.
#[inline(always)]
fn uniform_keyed(step_key: u64, draw: u64) -> f64 {
    let v = mix(step_key ^ draw) >> 11;
    // `v as f64` (exact: v < 2⁵³) from two halves below 2⁵², which vectorises.
    let a = lanemath::small_u64_to_f64(v >> 1) * 2.0 + lanemath::small_u64_to_f64(v & 1);
    (a + 0.5) * (1.0 / (1u64 << 53) as f64)
}

/// [`crate::realism::normal_pair`] of the step whose key is `step_key`.
#[inline(always)]
fn normal_pair_keyed(step_key: u64, pair: u64) -> (f64, f64) {
    let u1 = uniform_keyed(step_key, 2 * pair);
    let u2 = uniform_keyed(step_key, 2 * pair + 1);
    let r = (-2.0 * lanemath::ln(u1)).sqrt();
    let (s, c) = lanemath::sin_cos(std::f64::consts::TAU * u2);
    (r * c, r * s)
}

/// `Heading::from_vector((x, y))`'s vector, `(fx, fy)` when that fails.
#[inline(always)]
fn normalised(x: f64, y: f64, fx: f64, fy: f64) -> (f64, f64) {
    let n = (x * x + y * y).sqrt();
    let ok = n.is_finite() && n > 0.0;
    let inv = 1.0 / n;
    (if ok { x * inv } else { fx }, if ok { y * inv } else { fy })
}

/// `realism::turn` of the heading vector `(x, y)` by the angle whose sine and cosine are
/// `(s, c)`.
#[inline(always)]
fn turn(x: f64, y: f64, s: f64, c: f64) -> (f64, f64) {
    normalised(c * x - s * y, s * x + c * y, x, y)
}

/// [`crate::realism::arc`] for every lane: the poses `(px, py, rx, ry)` after holding
/// (ν, ω) for `dt`. The small-angle series (|ω dt / 2| < 10⁻⁴) is evaluated only when some
/// lane needs it: the other lanes' sinc is `sin(ω dt / 2) / (ω dt / 2)` either way.
#[inline(always)]
fn arcs(pose: [&Lanes; 4], nu: &Lanes, omega: &Lanes, dt: f64) -> [Lanes; 4] {
    let (mut s, mut c, mut sinc) = (ZERO, ZERO, ZERO);
    let mut small = [false; LANES];
    let mut any_small = false;
    for l in 0..LANES {
        let half = omega[l] * dt / 2.0;
        (s[l], c[l]) = lanemath::sin_cos(half);
        sinc[l] = s[l] / half;
        small[l] = half.abs() < 1e-4;
        any_small |= small[l];
    }
    if any_small {
        for l in 0..LANES {
            let half = omega[l] * dt / 2.0;
            let h2 = half * half;
            let series = 1.0 - h2 / 6.0 * (1.0 - h2 / 20.0);
            sinc[l] = if small[l] { series } else { sinc[l] };
        }
    }
    let [px, py, rx, ry] = pose;
    let mut out = [ZERO; 4];
    for l in 0..LANES {
        let (mx, my) = turn(rx[l], ry[l], s[l], c[l]);
        let k = nu[l] * dt * sinc[l];
        let (hx, hy) = turn(mx, my, s[l], c[l]);
        (out[0][l], out[1][l], out[2][l], out[3][l]) = (px[l] + mx * k, py[l] + my * k, hx, hy);
    }
    out
}

/// The pose noise added to a measured position.
#[inline(always)]
fn pose_noise(px: f64, py: f64, step_key: u64, std: f64) -> (f64, f64) {
    let (nx, ny) = normal_pair_keyed(step_key, PAIR_POSITION);
    (px + nx * std, py + ny * std)
}

/// The heading noise turning a measured heading vector.
#[inline(always)]
fn heading_noise(rx: f64, ry: f64, step_key: u64, std: f64) -> (f64, f64) {
    let (nh, _) = normal_pair_keyed(step_key, PAIR_HEADING);
    let (s, c) = lanemath::sin_cos(nh * std);
    turn(rx, ry, s, c)
}

/// `DiffDrive::wheels_from_twist` and whether `DiffDrive::limit_wheels` clips them (a NaN
/// peak counts as clipped, as there).
#[inline(always)]
fn wheels(d: &DiffDrive, nu: f64, omega: f64) -> (f64, f64, bool) {
    let half_turn = omega * d.wheel_separation_m / 2.0;
    let left = (nu - half_turn) / d.wheel_radius_m;
    let right = (nu + half_turn) / d.wheel_radius_m;
    let peak = left.abs().max(right.abs());
    let max = d.max_wheel_speed_radps;
    let inside = peak <= max || !max.is_finite();
    (left, right, !inside)
}

/// The twist of clipped wheel speeds: `DiffDrive::twist_from_wheels` after
/// `DiffDrive::limit_wheels` scaled them.
#[inline(always)]
fn clip_wheels(d: &DiffDrive, left: f64, right: f64) -> (f64, f64) {
    let k = d.max_wheel_speed_radps / left.abs().max(right.abs());
    let (left, right) = (left * k, right * k);
    (
        d.wheel_radius_m * (right + left) / 2.0,
        d.wheel_radius_m * (right - left) / d.wheel_separation_m,
    )
}

/// `DiffDrive::limit_twist`: the twist after the wheel-speed limit, and whether it clipped.
#[inline(always)]
fn limit_twist(d: &DiffDrive, nu: f64, omega: f64) -> (f64, f64, bool) {
    let (left, right, clipped) = wheels(d, nu, omega);
    let (cn, cw) = clip_wheels(d, left, right);
    (
        if clipped { cn } else { nu },
        if clipped { cw } else { omega },
        clipped,
    )
}

/// One step of every lane of `p` and `r` (see the [module documentation](self)), with the
/// build [`InstructionSet::detected`] names.
pub fn step(p: &mut Pack, r: &mut RealismPack, b: &RealismBlock<'_>) {
    step_with(InstructionSet::detected(), p, r, b)
}

/// [`step`] with the build for `isa` (the baseline build when this CPU lacks it).
pub fn step_with(isa: InstructionSet, p: &mut Pack, r: &mut RealismPack, b: &RealismBlock<'_>) {
    match isa {
        #[cfg(target_arch = "x86_64")]
        InstructionSet::Avx512f if std::arch::is_x86_feature_detected!("avx512f") => {
            // SAFETY: the CPU has been checked to support AVX-512F.
            #[allow(unsafe_code)]
            unsafe {
                step_avx512(p, r, b);
            }
        }
        #[cfg(target_arch = "x86_64")]
        InstructionSet::Avx2 if std::arch::is_x86_feature_detected!("avx2") => {
            // SAFETY: the CPU has been checked to support AVX2.
            #[allow(unsafe_code)]
            unsafe {
                step_avx2(p, r, b);
            }
        }
        _ => step_any(p, r, b),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn step_avx2(p: &mut Pack, r: &mut RealismPack, b: &RealismBlock<'_>) {
    step_any(p, r, b)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn step_avx512(p: &mut Pack, r: &mut RealismPack, b: &RealismBlock<'_>) {
    step_any(p, r, b)
}

// Why one function of about 215 lines: it is one straight-line stage over the lanes of a
// pack (measure, control, delay, limit, the exact arc, odometry), compiled once per
// instruction set through `#[inline(always)]` (`step_avx2`, `step_avx512`). Each part is a loop
// over the lanes writing arrays the next part reads; cut into functions, those arrays would be
// passed through memory between calls that the compiler no longer sees as one block.
#[inline(always)]
fn step_any(p: &mut Pack, r: &mut RealismPack, b: &RealismBlock<'_>) {
    let prm = b.params;
    let c = &prm.config;
    let d = &prm.drive;
    let dt = b.dt;
    let settled = b.settled;

    // Metrics at t from the true state; the heading and held desired heading as the pack's
    // Headings say (Pack::state / Pack::last_rd, or as stored); the measured pose before
    // noise.
    let mut step_key = [0u64; LANES];
    let (mut hx, mut hy) = (ZERO, ZERO);
    // ‖ξ‖, the commanded speed; the held desired heading is read only where it is singular.
    let mut xi_norm = ZERO;
    let mut singular = [false; LANES];
    let mut any_singular = false;
    for l in 0..LANES {
        let (dx, dy) = (p.px[l] - p.true_x[l], p.py[l] - p.true_y[l]);
        p.push_error(l, dx * dx + dy * dy, settled);
        step_key[l] = mix(r.key[l] ^ b.step);
        let (xx, xy) = (p.xix[l], p.xiy[l]);
        xi_norm[l] = (xx * xx + xy * xy).sqrt();
        // As the controller: a NaN norm is singular too.
        let regular = xi_norm[l] > XI_SINGULAR_MPS;
        singular[l] = !regular;
        any_singular |= singular[l];
    }
    let (mut lrx, mut lry) = (ZERO, ZERO);
    match r.headings {
        Headings::Renormalised => {
            for l in 0..LANES {
                (hx[l], hy[l]) = normalised(p.rx[l], p.ry[l], 1.0, 0.0);
            }
            if any_singular {
                for l in 0..LANES {
                    (lrx[l], lry[l]) = normalised(p.rdx[l], p.rdy[l], 1.0, 0.0);
                }
            }
        }
        Headings::Unit => (hx, hy, lrx, lry) = (p.rx, p.ry, p.rdx, p.rdy),
    }
    let (mut mpx, mut mpy, mut mrx, mut mry) = if c.odometry {
        (r.est_px, r.est_py, r.est_rx, r.est_ry)
    } else {
        (p.px, p.py, hx, hy)
    };
    if c.pose_noise_std_m > 0.0 {
        for l in 0..LANES {
            (mpx[l], mpy[l]) = pose_noise(mpx[l], mpy[l], step_key[l], c.pose_noise_std_m);
        }
    }
    if c.heading_noise_std_rad > 0.0 {
        for l in 0..LANES {
            (mrx[l], mry[l]) = heading_noise(mrx[l], mry[l], step_key[l], c.heading_noise_std_rad);
        }
    }

    // Control on the measured pose (robosync_core::controller::control), ξ by forward
    // Euler, then the delay line.
    let (mut nu, mut omega) = (ZERO, ZERO);
    for l in 0..LANES {
        let (xx, xy) = (p.xix[l], p.xiy[l]);
        let (vx, vy) = (p.ref_vx[l] - xx, p.ref_vy[l] - xy);
        let (ex, ey) = (mpx[l] - p.ref_px[l], mpy[l] - p.ref_py[l]);
        let a2x = p.l2[0][l] * vx + p.l2[1][l] * vy;
        let a2y = p.l2[2][l] * vx + p.l2[3][l] * vy;
        let a3x = p.l3[0][l] * ex + p.l3[1][l] * ey;
        let a3y = p.l3[2][l] * ex + p.l3[3][l] * ey;
        let xdx = (p.ref_ax[l] + a2x) - a3x;
        let xdy = (p.ref_ay[l] + a2y) - a3y;
        let n = xi_norm[l];
        let regular = !singular[l];
        let inv = 1.0 / n;
        let rdx = if regular { xx * inv } else { lrx[l] };
        let rdy = if regular { xy * inv } else { lry[l] };
        let omega_d = if regular {
            (xx * xdy - xy * xdx) * (inv * inv)
        } else {
            0.0
        };
        nu[l] = n;
        omega[l] = omega_d + p.l1[l] * (rdx * -mry[l] + rdy * mrx[l]);
        p.xix[l] = xx + xdx * dt;
        p.xiy[l] = xy + xdy * dt;
        p.rdx[l] = rdx;
        p.rdy[l] = rdy;
    }
    if !r.delay_nu.is_empty() {
        let (ring_nu, ring_omega) = (&mut r.delay_nu[r.next], &mut r.delay_omega[r.next]);
        for l in 0..LANES {
            (nu[l], ring_nu[l]) = (ring_nu[l], nu[l]);
            (omega[l], ring_omega[l]) = (ring_omega[l], omega[l]);
        }
        r.next = (r.next + 1) % r.delay_nu.len();
    }

    // Limits: speeds, the wheel-speed limit, then the rates from the last applied twist.
    let mut wheel = [false; LANES];
    // The wheel speeds of the applied twist, when the limits have computed them.
    let applied_wheels: Option<(Lanes, Lanes)>;
    if let Some(lim) = &prm.limits {
        let (max_dv, max_dw) = (
            lim.max_linear_accel_mps2 * dt,
            lim.max_angular_accel_radps2 * dt,
        );
        for l in 0..LANES {
            let k = (lim.max_linear_mps / nu[l].abs())
                .min(lim.max_angular_radps / omega[l].abs())
                .min(1.0);
            let speed = k < 1.0;
            let (tn, tw) = if speed {
                (nu[l] * k, omega[l] * k)
            } else {
                (nu[l], omega[l])
            };
            let (tn, tw, clipped) = limit_twist(d, tn, tw);
            let (ln, lw) = (r.last_nu[l], r.last_omega[l]);
            let (dv, dw) = (tn - ln, tw - lw);
            let within = dv.abs() <= max_dv && dw.abs() <= max_dw;
            let (en, ew) = (
                ln + dv.clamp(-max_dv, max_dv),
                lw + dw.clamp(-max_dw, max_dw),
            );
            let each_clipped = limit_twist(d, en, ew).2;
            let k = (max_dv / dv.abs()).min(max_dw / dw.abs()).min(1.0);
            let (sn, sw) = (ln + dv * k, lw + dw * k);
            let (an, aw) = if each_clipped { (sn, sw) } else { (en, ew) };
            nu[l] = if within { tn } else { an };
            omega[l] = if within { tw } else { aw };
            wheel[l] = clipped;
            r.speed_limited[l] += u64::from(speed);
            r.rate_limited[l] += u64::from(!within);
        }
        applied_wheels = None;
    } else {
        // The wheel-speed limit alone: the wheel speeds of the command are those of the
        // applied twist unless some lane clipped.
        let (mut left, mut right) = (ZERO, ZERO);
        let mut any_clipped = false;
        for l in 0..LANES {
            (left[l], right[l], wheel[l]) = wheels(d, nu[l], omega[l]);
            any_clipped |= wheel[l];
        }
        if any_clipped {
            for l in 0..LANES {
                let (cn, cw) = clip_wheels(d, left[l], right[l]);
                nu[l] = if wheel[l] { cn } else { nu[l] };
                omega[l] = if wheel[l] { cw } else { omega[l] };
            }
            applied_wheels = None;
        } else {
            applied_wheels = Some((left, right));
        }
    }

    // The plant along the arc of the applied twist; energy and counters.
    let energy_scale = robosync_records::wheel_energy_scale(b.energy_drive, dt);
    let energy_half_sep = b.energy_drive.wheel_separation_m / 2.0;
    [p.px, p.py, p.rx, p.ry] = arcs([&p.px, &p.py, &hx, &hy], &nu, &omega, dt);
    for l in 0..LANES {
        let (an, aw) = (nu[l], omega[l]);
        r.last_nu[l] = an;
        r.last_omega[l] = aw;
        let half_turn = aw * energy_half_sep;
        p.energy[l] += (an * an + half_turn * half_turn) * energy_scale;
        p.singular_steps[l] += u32::from(singular[l]);
        p.limited_steps[l] += u32::from(wheel[l]);
        r.wheel_limited[l] += u64::from(wheel[l]);
    }

    // Odometry: the encoders read the applied wheel speeds with slip and noise; the
    // estimate integrates their twist along the same arc.
    if c.odometry {
        let (mut read_l, mut read_r) = applied_wheels.unwrap_or_else(|| {
            let (mut left, mut right) = (ZERO, ZERO);
            for l in 0..LANES {
                (left[l], right[l], _) = wheels(d, nu[l], omega[l]);
            }
            (left, right)
        });
        let (b0, b1) = (1.0 + c.slip_bias[0], 1.0 + c.slip_bias[1]);
        if c.slip_std > 0.0 {
            for l in 0..LANES {
                let (s_l, s_r) = normal_pair_keyed(step_key[l], PAIR_SLIP);
                read_l[l] *= b0 + c.slip_std * s_l;
                read_r[l] *= b1 + c.slip_std * s_r;
            }
        } else {
            for l in 0..LANES {
                read_l[l] *= b0;
                read_r[l] *= b1;
            }
        }
        if c.encoder_noise_std_radps > 0.0 {
            for l in 0..LANES {
                let (e_l, e_r) = normal_pair_keyed(step_key[l], PAIR_ENCODER);
                read_l[l] += c.encoder_noise_std_radps * e_l;
                read_r[l] += c.encoder_noise_std_radps * e_r;
            }
        }
        let (mut en, mut ew) = (ZERO, ZERO);
        for l in 0..LANES {
            en[l] = d.wheel_radius_m * (read_r[l] + read_l[l]) / 2.0;
            ew[l] = d.wheel_radius_m * (read_r[l] - read_l[l]) / d.wheel_separation_m;
        }
        let est = arcs([&r.est_px, &r.est_py, &r.est_rx, &r.est_ry], &en, &ew, dt);
        [r.est_px, r.est_py, r.est_rx, r.est_ry] = est;
        for l in 0..LANES {
            let (dx, dy) = (p.px[l] - r.est_px[l], p.py[l] - r.est_py[l]);
            let drift_sq = dx * dx + dy * dy;
            r.drift_final_sq[l] = drift_sq;
            r.drift_max_sq[l] = r.drift_max_sq[l].max(drift_sq);
            r.heading_sin_final[l] = p.rx[l] * r.est_ry[l] - p.ry[l] * r.est_rx[l];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::realism::{uniform, RealismState};
    use robosync_core::controller::Reference;
    use robosync_core::{Gains, Heading, Mat2};
    use robosync_scenario::RealismConfig;

    #[test]
    fn keyed_draws_are_the_generators_bits() {
        for (seed, robot, step) in [(0u64, 0u64, 0u64), (7, 3, 1_000_000), (u64::MAX, 99, 5)] {
            let key = mix(mix(seed ^ STREAM) ^ robot);
            let sk = mix(key ^ step);
            for draw in 0..8 {
                assert_eq!(
                    uniform_keyed(sk, draw).to_bits(),
                    uniform(seed, robot, step, draw).to_bits()
                );
            }
            for pair in 0..4 {
                let (a, b) = normal_pair_keyed(sk, pair);
                let (x, y) = crate::realism::normal_pair(seed, robot, step, pair);
                assert_eq!((a.to_bits(), b.to_bits()), (x.to_bits(), y.to_bits()));
            }
        }
    }

    /// A random start state and gains for lane `l` of a test pack; lane 0 starts with ξ = 0
    /// (singular from the start).
    fn random_lane(g: &mut Lcg, l: usize) -> (TrackingState, Gains) {
        let xi = if l == 0 {
            Vec2::ZERO
        } else {
            Vec2::new(g.next(), g.next())
        };
        let s = TrackingState {
            position: Vec2::new(g.next(), g.next()),
            heading: Heading::from_angle(g.next() * 3.0),
            xi,
        };
        let gains = Gains {
            lambda1: 2.0 + g.next(),
            lambda2: Mat2([[3.0 + g.next(), 0.1 * g.next()], [0.0, 3.0]]),
            lambda3: Mat2([[4.0, 0.0], [0.2 * g.next(), 4.0 + g.next()]]),
        };
        (s, gains)
    }

    #[test]
    fn a_pack_of_unit_headings_steps_like_the_scalar_leader() {
        // The engine's leader keeps its TrackingState and held heading as the model returns
        // them (no renormalisation); a Headings::Unit pack gives its bits, lane by lane.
        let drive = DiffDrive {
            max_wheel_speed_radps: 20.0,
            ..DiffDrive::ROSBOT_2_PRO
        };
        let dt = 0.001;
        for (name, config) in configs() {
            let params = RealismParams::new(&config, drive, dt);
            let mut g = Lcg(17);
            let mut pack = Pack::default();
            let mut robots = Vec::new();
            for l in 0..LANES {
                let (s, gains) = random_lane(&mut g, l);
                let rd = Heading::from_vector(s.xi).unwrap_or_default();
                pack.set_robot(l, &s, rd, &gains);
                let seed = 40 + l as u64;
                let model = RealismState::new(params, &s, 0, seed);
                robots.push((s, rd, gains, model, seed));
            }
            let keys = std::array::from_fn(|l| draw_key(robots[l].4, 0));
            let mut r = RealismPack::keyed(&params, &pack, keys, Headings::Unit);
            for k in 0..600u64 {
                let t = k as f64 * dt;
                let reference = Reference {
                    position: Vec2::new(t.cos(), (2.0 * t).sin()) * 1.5,
                    velocity: Vec2::new(-t.sin(), 2.0 * (2.0 * t).cos()) * 1.5,
                    acceleration: Vec2::new(-t.cos(), -4.0 * (2.0 * t).sin()) * 1.5,
                };
                for (l, (s, rd, gains, model, _)) in robots.iter_mut().enumerate() {
                    let (pm, hm, _) = r.measured_in(&params, &pack, l, k);
                    let m = model.measured(s, k);
                    assert_eq!(
                        [pm.x, pm.y, hm.x, hm.y].map(f64::to_bits),
                        [
                            m.position.x,
                            m.position.y,
                            m.heading.vector().x,
                            m.heading.vector().y
                        ]
                        .map(f64::to_bits),
                        "{name}, lane {l}, step {k}"
                    );
                    let out = model.step(gains, &reference, s, *rd, dt, k);
                    (*s, *rd) = (out.state, out.last_rd);
                    pack.set_reference(l, &reference);
                    pack.set_true(l, reference.position);
                }
                let b = RealismBlock {
                    params: &params,
                    dt,
                    step: k,
                    settled: k >= 100,
                    energy_drive: &drive,
                };
                step(&mut pack, &mut r, &b);
                for (l, (s, rd, ..)) in robots.iter().enumerate() {
                    let v = s.heading.vector();
                    assert_eq!(
                        [pack.px[l], pack.py[l], pack.rx[l], pack.ry[l]].map(f64::to_bits),
                        [s.position.x, s.position.y, v.x, v.y].map(f64::to_bits),
                        "{name}, lane {l}, step {k}"
                    );
                    assert_eq!(
                        [pack.xix[l], pack.xiy[l], pack.rdx[l], pack.rdy[l]].map(f64::to_bits),
                        [s.xi.x, s.xi.y, rd.vector().x, rd.vector().y].map(f64::to_bits),
                        "{name}, lane {l}, step {k}"
                    );
                }
            }
            for (l, (.., model, _)) in robots.iter().enumerate() {
                assert_eq!(
                    format!("{:?}", r.report(l)),
                    format!("{:?}", model.report()),
                    "{name}"
                );
            }
            assert!(pack.singular_steps[0] > 0, "{name}");
        }
    }

    #[test]
    fn arcs_are_the_scalar_arcs_bit_for_bit_on_both_sides_of_the_series() {
        let dt = 0.001;
        let mut g = Lcg(9);
        // Per pack: turn rates around the series' edge |ω dt / 2| = 1e-4 (ω = 0.2 rad/s),
        // exactly zero, and large; in some packs no lane needs the series.
        for round in 0..200 {
            let pick = |g: &mut Lcg, l: usize| match (round % 4, l % 4) {
                (0, _) => 0.2 * (1.0 + g.next()),
                (_, 0) => 0.2 + 1e-12 * g.next(),
                (_, 1) => 0.0,
                (_, 2) => 0.2 * g.next(),
                _ => 20.0 * g.next(),
            };
            let omega: Lanes = std::array::from_fn(|l| pick(&mut g, l));
            let nu: Lanes = std::array::from_fn(|_| g.next());
            let poses: Vec<(Vec2, Heading)> = (0..LANES)
                .map(|_| {
                    let h = Heading::from_angle(g.next() * 3.0);
                    (Vec2::new(g.next(), g.next()), h)
                })
                .collect();
            let lanes = |f: &dyn Fn(&(Vec2, Heading)) -> f64| -> Lanes {
                std::array::from_fn(|l| f(&poses[l]))
            };
            let (px, py) = (lanes(&|p| p.0.x), lanes(&|p| p.0.y));
            let (rx, ry) = (lanes(&|p| p.1.vector().x), lanes(&|p| p.1.vector().y));
            let out = arcs([&px, &py, &rx, &ry], &nu, &omega, dt);
            for l in 0..LANES {
                let twist = Twist {
                    linear_mps: nu[l],
                    angular_radps: omega[l],
                };
                let (p, h) = crate::realism::arc(poses[l].0, poses[l].1, twist, dt);
                let want = [p.x, p.y, h.vector().x, h.vector().y].map(f64::to_bits);
                let got = [out[0][l], out[1][l], out[2][l], out[3][l]].map(f64::to_bits);
                assert_eq!(got, want, "round {round}, lane {l}, ω = {:e}", omega[l]);
            }
        }
    }

    /// The configurations the tests run: everything on, then each option alone.
    pub(crate) fn configs() -> Vec<(&'static str, RealismConfig)> {
        let off = RealismConfig::default();
        vec![
            (
                "all",
                RealismConfig {
                    limits: true,
                    odometry: true,
                    slip_std: 0.05,
                    slip_bias: [0.0, 0.005],
                    encoder_noise_std_radps: 0.05,
                    pose_noise_std_m: 0.01,
                    heading_noise_std_rad: 0.02,
                    actuator_delay_s: 0.003,
                    ..off
                },
            ),
            (
                "limits",
                RealismConfig {
                    limits: true,
                    max_linear_mps: Some(0.3),
                    max_linear_accel_mps2: Some(0.5),
                    ..off
                },
            ),
            (
                "odometry",
                RealismConfig {
                    odometry: true,
                    ..off
                },
            ),
            (
                "slip",
                RealismConfig {
                    odometry: true,
                    slip_std: 0.1,
                    ..off
                },
            ),
            (
                "encoder",
                RealismConfig {
                    odometry: true,
                    encoder_noise_std_radps: 0.2,
                    ..off
                },
            ),
            (
                "pose",
                RealismConfig {
                    pose_noise_std_m: 0.02,
                    ..off
                },
            ),
            (
                "heading",
                RealismConfig {
                    heading_noise_std_rad: 0.05,
                    ..off
                },
            ),
            (
                "delay",
                RealismConfig {
                    actuator_delay_s: 0.005,
                    ..off
                },
            ),
        ]
    }

    use crate::kernel::Lcg;

    /// The engine's per-lane scalar step (engine.rs `PackStep::step_realism`).
    fn scalar_lane(
        p: &mut Pack,
        l: usize,
        rs: &mut RealismState,
        dt: f64,
        k: u64,
        settled: bool,
        ed: &DiffDrive,
    ) {
        let e2 = (p.position(l) - Vec2::new(p.true_x[l], p.true_y[l])).norm_sq();
        p.push_error(l, e2, settled);
        let out = rs.step(
            &p.gains(l),
            &p.reference(l),
            &p.state(l),
            p.last_rd(l),
            dt,
            k,
        );
        p.set_state(l, &out.state, out.last_rd);
        p.energy[l] += robosync_records::wheel_energy(ed, out.applied, dt);
        p.singular_steps[l] += u32::from(out.command.singular);
        p.limited_steps[l] += u32::from(out.wheel_limited);
    }

    #[test]
    fn a_realism_pack_steps_exactly_like_the_scalar_model_lane_by_lane() {
        let drive = DiffDrive {
            max_wheel_speed_radps: 20.0,
            ..DiffDrive::ROSBOT_2_PRO
        };
        let dt = 0.001;
        let isas = [
            InstructionSet::detected(),
            InstructionSet::Avx2,
            InstructionSet::Sse2,
        ];
        for (name, config) in configs() {
            let params = RealismParams::new(&config, drive, dt);
            for seed in 1..6u64 {
                let mut g = Lcg(seed);
                let mut pack = Pack::default();
                let robots: [Option<usize>; LANES] = std::array::from_fn(|l| Some(l + 1));
                for l in 0..LANES {
                    let (s, gains) = random_lane(&mut g, l);
                    pack.set_robot(l, &s, Heading::from_angle(g.next()), &gains);
                }
                let mut scalar = pack.clone();
                let mut models: Vec<RealismState> = (0..LANES)
                    .map(|l| RealismState::new(params, &pack.state(l), l + 1, seed))
                    .collect();
                let mut rpacks: Vec<(Pack, RealismPack)> = isas
                    .iter()
                    .map(|_| {
                        (
                            pack.clone(),
                            RealismPack::new(&params, &pack, &robots, seed),
                        )
                    })
                    .collect();
                for k in 0..400u64 {
                    // A fast reference that moves by frames (every 20 steps).
                    let tf = (k / 20 * 20) as f64 * dt;
                    for l in 0..LANES {
                        let w = 1.0 + l as f64 * 0.3;
                        let reference = Reference {
                            position: Vec2::new((w * tf).cos(), (w * tf).sin()) * 1.5,
                            velocity: Vec2::new(-(w * tf).sin(), (w * tf).cos()) * (1.5 * w),
                            acceleration: Vec2::ZERO,
                        };
                        for q in
                            std::iter::once(&mut scalar).chain(rpacks.iter_mut().map(|(p, _)| p))
                        {
                            q.set_reference(l, &reference);
                            q.set_true(l, reference.position);
                        }
                    }
                    let settled = k >= 100;
                    for (l, rs) in models.iter_mut().enumerate() {
                        scalar_lane(&mut scalar, l, rs, dt, k, settled, &drive);
                    }
                    for (isa, (p, r)) in isas.iter().zip(rpacks.iter_mut()) {
                        let b = RealismBlock {
                            params: &params,
                            dt,
                            step: k,
                            settled,
                            energy_drive: &drive,
                        };
                        step_with(*isa, p, r, &b);
                    }
                }
                for (isa, (p, r)) in isas.iter().zip(&rpacks) {
                    let ctx = format!("{name}, seed {seed}, {}", isa.name());
                    let bits = |a: &Lanes| a.map(f64::to_bits);
                    for (x, y) in [
                        (&p.px, &scalar.px),
                        (&p.py, &scalar.py),
                        (&p.rx, &scalar.rx),
                        (&p.ry, &scalar.ry),
                        (&p.xix, &scalar.xix),
                        (&p.xiy, &scalar.xiy),
                        (&p.rdx, &scalar.rdx),
                        (&p.rdy, &scalar.rdy),
                        (&p.sum_sq, &scalar.sum_sq),
                        (&p.max_sq, &scalar.max_sq),
                        (&p.max_settled_sq, &scalar.max_settled_sq),
                        (&p.last_sq, &scalar.last_sq),
                        (&p.energy, &scalar.energy),
                    ] {
                        assert_eq!(bits(x), bits(y), "{ctx}");
                    }
                    assert_eq!(p.singular_steps, scalar.singular_steps, "{ctx}");
                    assert_eq!(p.limited_steps, scalar.limited_steps, "{ctx}");
                    for (l, rs) in models.iter().enumerate() {
                        let (a, b) = (r.report(l), rs.report());
                        assert_eq!(format!("{a:?}"), format!("{b:?}"), "{ctx}, lane {l}");
                        assert_eq!(
                            a.odometry_drift_max_m.to_bits(),
                            b.odometry_drift_max_m.to_bits()
                        );
                        let (ta, tb) = (r.last_applied(l), rs.last_applied());
                        assert_eq!(ta.linear_mps.to_bits(), tb.linear_mps.to_bits(), "{ctx}");
                        assert_eq!(ta.angular_radps.to_bits(), tb.angular_radps.to_bits());
                        let st = scalar.state(l);
                        let m = rs.measured(&st, 400);
                        let (mp, mr, mx) = r.measured(&params, l, &st, 400);
                        assert_eq!(
                            [mp.x, mp.y, mr.x, mr.y, mx.x].map(f64::to_bits),
                            [
                                m.position.x,
                                m.position.y,
                                m.heading.vector().x,
                                m.heading.vector().y,
                                m.xi.x
                            ]
                            .map(f64::to_bits),
                            "{ctx}, lane {l}"
                        );
                    }
                }
                // The case exercises what it names.
                let rep = models[3].report();
                match name {
                    "all" | "limits" => assert!(rep.rate_limited_steps > 0, "{name}"),
                    "slip" | "encoder" => assert!(rep.odometry_drift_max_m > 1e-6, "{name}"),
                    _ => {}
                }
                // Every configuration but the slow "limits" one clips some lanes at the
                // wheel-speed limit and not others (the packs' clipped and unclipped paths),
                // and lane 0 starts singular.
                if name != "limits" {
                    assert!(scalar.limited_steps.iter().any(|&k| k > 0), "{name}");
                }
                assert!(scalar.limited_steps.iter().any(|&k| k < 400), "{name}");
                assert!(scalar.singular_steps[0] > 0);
            }
        }
    }
}
