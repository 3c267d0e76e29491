//! The followers' inner loop: structure-of-arrays packs of [`LANES`] robots, integrated with
//! the same classical RK4 step as [`robosync_core::controller::rk4_step`], operation for
//! operation, so that a pack gives bit-identical results to the plain per-robot path (a test
//! pins it). Every lane runs the same straight-line arithmetic — the singular case ‖ξ‖ ≈ 0
//! and the wheel-speed limit are selects, not branches, and the heading's projection back
//! onto S¹ is one Newton step ([`Heading::from_near_unit`]; a lane that is not near unit
//! length is normalised exactly after the loop) — so the compiler turns the lane loops into
//! vector instructions.
//!
//! A pack holds its robots' state, the reference each one tracks over the current block of
//! steps (a follower's reference is built from held frames, constant between frames), the
//! gains, and the error and energy accumulators. Nothing is allocated here.

use robosync_core::controller::{Reference, TrackingState, XI_SINGULAR_MPS};
use robosync_core::geometry::NEAR_UNIT;
use robosync_core::{DiffDrive, Gains, Heading, Vec2};

/// Robots per pack: one AVX-512 register, two AVX2 registers, four SSE2 registers of f64.
pub const LANES: usize = 8;

pub(crate) type Lanes = [f64; LANES];

const ZERO: Lanes = [0.0; LANES];

/// The state, reference, gains and accumulators of [`LANES`] followers.
#[derive(Clone, Debug)]
pub struct Pack {
    /// Position p.
    pub px: Lanes,
    /// Position p, y.
    pub py: Lanes,
    /// Heading vector r.
    pub rx: Lanes,
    /// Heading vector r, y.
    pub ry: Lanes,
    /// ξ.
    pub xix: Lanes,
    /// ξ, y.
    pub xiy: Lanes,
    /// The last desired heading r_d (held through ‖ξ‖ ≈ 0).
    pub rdx: Lanes,
    /// The last desired heading, y.
    pub rdy: Lanes,
    /// Reference position, constant over a block.
    pub ref_px: Lanes,
    /// Reference position, y.
    pub ref_py: Lanes,
    /// Reference velocity.
    pub ref_vx: Lanes,
    /// Reference velocity, y.
    pub ref_vy: Lanes,
    /// Reference acceleration (zero in paper mode).
    pub ref_ax: Lanes,
    /// Reference acceleration, y.
    pub ref_ay: Lanes,
    /// The true-state reference used by the metrics: either the reference point itself
    /// ([`TrueReference::PerLane`]) or the lane's formation offset relative to the leader
    /// ([`TrueReference::LeaderPath`]).
    pub true_x: Lanes,
    /// The true-state reference, y.
    pub true_y: Lanes,
    /// λ₁.
    pub l1: Lanes,
    /// Λ₂ row-major.
    pub l2: [Lanes; 4],
    /// Λ₃ row-major.
    pub l3: [Lanes; 4],
    /// Σ e² over the steps.
    pub sum_sq: Lanes,
    /// max e².
    pub max_sq: Lanes,
    /// max e² for t ≥ settle.
    pub max_settled_sq: Lanes,
    /// The last e².
    pub last_sq: Lanes,
    /// Σ (ω_L² + ω_R²)·dt of the commands applied.
    pub energy: Lanes,
    /// Steps in which some RK4 stage was singular.
    pub singular_steps: [u32; LANES],
    /// Steps in which some RK4 stage was wheel-limited.
    pub limited_steps: [u32; LANES],
    /// Steps in which the safety filter replaced the command (`[safety]` only).
    pub filtered_steps: [u32; LANES],
    /// Steps in which the safety filter found no safe command (`[safety]` only).
    pub infeasible_steps: [u32; LANES],
}

impl Default for Pack {
    fn default() -> Self {
        Pack {
            px: ZERO,
            py: ZERO,
            // Unused lanes integrate a robot at rest facing +x: finite, never read.
            rx: [1.0; LANES],
            ry: ZERO,
            xix: [1.0; LANES],
            xiy: ZERO,
            rdx: [1.0; LANES],
            rdy: ZERO,
            ref_px: ZERO,
            ref_py: ZERO,
            ref_vx: ZERO,
            ref_vy: ZERO,
            ref_ax: ZERO,
            ref_ay: ZERO,
            true_x: ZERO,
            true_y: ZERO,
            l1: [1.0; LANES],
            l2: [[1.0; LANES], ZERO, ZERO, [1.0; LANES]],
            l3: [[1.0; LANES], ZERO, ZERO, [1.0; LANES]],
            sum_sq: ZERO,
            max_sq: ZERO,
            max_settled_sq: ZERO,
            last_sq: ZERO,
            energy: ZERO,
            singular_steps: [0; LANES],
            limited_steps: [0; LANES],
            filtered_steps: [0; LANES],
            infeasible_steps: [0; LANES],
        }
    }
}

impl Pack {
    /// Puts a robot into lane `l`.
    pub fn set_robot(&mut self, l: usize, s: &TrackingState, last_rd: Heading, g: &Gains) {
        self.set_state(l, s, last_rd);
        self.l1[l] = g.lambda1;
        for (k, (a, b)) in g
            .lambda2
            .0
            .iter()
            .flatten()
            .zip(g.lambda3.0.iter().flatten())
            .enumerate()
        {
            self.l2[k][l] = *a;
            self.l3[k][l] = *b;
        }
    }

    /// Replaces the state and held desired heading of lane `l` (gains and accumulators stay).
    pub fn set_state(&mut self, l: usize, s: &TrackingState, last_rd: Heading) {
        self.px[l] = s.position.x;
        self.py[l] = s.position.y;
        let r = s.heading.vector();
        self.rx[l] = r.x;
        self.ry[l] = r.y;
        self.xix[l] = s.xi.x;
        self.xiy[l] = s.xi.y;
        let rd = last_rd.vector();
        self.rdx[l] = rd.x;
        self.rdy[l] = rd.y;
    }

    /// The state of lane `l`.
    pub fn state(&self, l: usize) -> TrackingState {
        TrackingState {
            position: Vec2::new(self.px[l], self.py[l]),
            heading: Heading::from_vector(Vec2::new(self.rx[l], self.ry[l])).unwrap_or_default(),
            xi: Vec2::new(self.xix[l], self.xiy[l]),
        }
    }

    /// The last desired heading of lane `l`.
    pub fn last_rd(&self, l: usize) -> Heading {
        Heading::from_vector(Vec2::new(self.rdx[l], self.rdy[l])).unwrap_or_default()
    }

    /// The position of lane `l`.
    pub fn position(&self, l: usize) -> Vec2 {
        Vec2::new(self.px[l], self.py[l])
    }

    /// The gains of lane `l`.
    pub fn gains(&self, l: usize) -> Gains {
        let m = |a: &[Lanes; 4]| robosync_core::Mat2([[a[0][l], a[1][l]], [a[2][l], a[3][l]]]);
        Gains {
            lambda1: self.l1[l],
            lambda2: m(&self.l2),
            lambda3: m(&self.l3),
        }
    }

    /// Sets the reference lane `l` tracks over the next block.
    pub fn set_reference(&mut self, l: usize, r: &Reference) {
        self.ref_px[l] = r.position.x;
        self.ref_py[l] = r.position.y;
        self.ref_vx[l] = r.velocity.x;
        self.ref_vy[l] = r.velocity.y;
        self.ref_ax[l] = r.acceleration.x;
        self.ref_ay[l] = r.acceleration.y;
    }

    /// The reference of lane `l`.
    pub fn reference(&self, l: usize) -> Reference {
        Reference {
            position: Vec2::new(self.ref_px[l], self.ref_py[l]),
            velocity: Vec2::new(self.ref_vx[l], self.ref_vy[l]),
            acceleration: Vec2::new(self.ref_ax[l], self.ref_ay[l]),
        }
    }

    /// Sets lane `l`'s true-state reference (or offset, see [`TrueReference`]).
    pub fn set_true(&mut self, l: usize, v: Vec2) {
        self.true_x[l] = v.x;
        self.true_y[l] = v.y;
    }
}

/// Where the metrics' reference point of each lane comes from during a block.
#[derive(Clone, Copy, Debug)]
pub enum TrueReference<'a> {
    /// `true_x/true_y` hold the point itself (blocks of one step).
    PerLane,
    /// Every lane listens to the leader only: the point at step `s` of the block is
    /// `(path[s] − leader_offset) + true_{x,y}` — the formation reference of a star, as
    /// `robosync_core::formation::neighbor_reference` computes it.
    LeaderPath {
        /// The leader's true position at the start of each step of the block.
        path: &'a [Vec2],
        /// The leader's own formation offset.
        leader_offset: Vec2,
    },
}

/// What the kernel needs to know about a block of steps.
#[derive(Clone, Copy, Debug)]
pub struct Block<'a> {
    /// Steps to integrate.
    pub steps: usize,
    /// The step index of the first step (times are `(first_step + s)·dt`, as in the engine).
    pub first_step: usize,
    /// Step, s.
    pub dt: f64,
    /// Metrics count `max_after_settle` from this time on, s.
    pub settle_s: f64,
    /// The metrics' reference.
    pub truth: TrueReference<'a>,
    /// The wheel-speed limit, when the model has one.
    pub drive: Option<&'a DiffDrive>,
    /// The model whose wheel speeds the energy is measured on.
    pub energy_drive: &'a DiffDrive,
}

/// The wheel model as broadcast constants.
#[derive(Clone, Copy)]
pub(crate) struct Wheels {
    pub(crate) sep: f64,
    pub(crate) radius: f64,
    pub(crate) max: f64,
}

/// The build of the kernel that [`advance`] runs on this CPU.
///
/// On x86-64 the kernel is compiled three times — for the baseline (SSE2, which every x86-64
/// CPU has), for AVX2 and for AVX-512F — and the widest the CPU supports is chosen at run
/// time (the detection is cached by the standard library). Elsewhere there is one build for
/// the target's baseline: NEON on AArch64, plain code the compiler vectorises as it can on
/// other targets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum InstructionSet {
    /// x86-64 with AVX-512F: one 512-bit register holds a pack's 8 lanes.
    Avx512f,
    /// x86-64 with AVX2: two 256-bit registers per pack.
    Avx2,
    /// x86-64 baseline: four 128-bit SSE2 registers per pack.
    Sse2,
    /// AArch64 baseline: four 128-bit NEON registers per pack.
    Neon,
    /// Any other target: the baseline build of that target.
    Portable,
}

impl InstructionSet {
    /// The build [`advance`] dispatches to on this CPU.
    pub fn detected() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return InstructionSet::Avx512f;
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                return InstructionSet::Avx2;
            }
            InstructionSet::Sse2
        }
        #[cfg(target_arch = "aarch64")]
        {
            InstructionSet::Neon
        }
        #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
        {
            InstructionSet::Portable
        }
    }

    /// Its name: `avx512f`, `avx2`, `sse2`, `neon` or `portable`.
    pub fn name(self) -> &'static str {
        match self {
            InstructionSet::Avx512f => "avx512f",
            InstructionSet::Avx2 => "avx2",
            InstructionSet::Sse2 => "sse2",
            InstructionSet::Neon => "neon",
            InstructionSet::Portable => "portable",
        }
    }
}

/// Integrates `block.steps` RK4 steps of every lane of `p`, accumulating the metrics at the
/// start of each step (as the engine does for the leader), with the build
/// [`InstructionSet::detected`] names.
///
/// The arithmetic is IEEE-754 lane by lane (no fused multiply-add: Rust never contracts
/// `a·b + c`), so every build gives bit-identical results.
pub fn advance(p: &mut Pack, block: &Block<'_>) {
    match InstructionSet::detected() {
        #[cfg(target_arch = "x86_64")]
        InstructionSet::Avx512f => {
            // SAFETY: the CPU has been checked to support AVX-512F.
            #[allow(unsafe_code)]
            unsafe {
                advance_avx512(p, block);
            }
        }
        #[cfg(target_arch = "x86_64")]
        InstructionSet::Avx2 => {
            // SAFETY: the CPU has been checked to support AVX2.
            #[allow(unsafe_code)]
            unsafe {
                advance_avx2(p, block);
            }
        }
        _ => advance_portable(p, block),
    }
}

/// The name of the build [`advance`] uses on this CPU (see [`InstructionSet::name`]).
pub fn instruction_set() -> &'static str {
    InstructionSet::detected().name()
}

/// [`advance`] compiled for the baseline instruction set only.
pub fn advance_portable(p: &mut Pack, block: &Block<'_>) {
    advance_any(p, block)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn advance_avx2(p: &mut Pack, block: &Block<'_>) {
    advance_any(p, block)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn advance_avx512(p: &mut Pack, block: &Block<'_>) {
    advance_any(p, block)
}

#[inline(always)]
fn advance_any(p: &mut Pack, block: &Block<'_>) {
    match block.drive {
        Some(d) if d.max_wheel_speed_radps.is_finite() => advance_with::<true>(p, block, d),
        _ => advance_with::<false>(p, block, block.energy_drive),
    }
}

/// One lane's integrated state and held desired heading.
#[derive(Clone, Copy)]
pub(crate) struct Lane {
    pub(crate) px: f64,
    pub(crate) py: f64,
    pub(crate) rx: f64,
    pub(crate) ry: f64,
    pub(crate) xx: f64,
    pub(crate) xy: f64,
}

/// One lane's derivative (as `closed_loop_derivative`) with its command.
#[derive(Clone, Copy)]
pub(crate) struct LaneDeriv {
    pub(crate) d: Lane,
    pub(crate) hx: f64,
    pub(crate) hy: f64,
    pub(crate) nu: f64,
    pub(crate) omega: f64,
    pub(crate) singular: bool,
    pub(crate) limited: bool,
}

impl LaneParams {
    /// Lane `l`'s gains and reference in `p`.
    #[inline(always)]
    pub(crate) fn of(p: &Pack, l: usize) -> LaneParams {
        LaneParams {
            l1: p.l1[l],
            l2: [p.l2[0][l], p.l2[1][l], p.l2[2][l], p.l2[3][l]],
            l3: [p.l3[0][l], p.l3[1][l], p.l3[2][l], p.l3[3][l]],
            rpx: p.ref_px[l],
            rpy: p.ref_py[l],
            rvx: p.ref_vx[l],
            rvy: p.ref_vy[l],
            rax: p.ref_ax[l],
            ray: p.ref_ay[l],
        }
    }
}

/// One lane's gains and reference.
#[derive(Clone, Copy)]
pub(crate) struct LaneParams {
    pub(crate) l1: f64,
    pub(crate) l2: [f64; 4],
    pub(crate) l3: [f64; 4],
    pub(crate) rpx: f64,
    pub(crate) rpy: f64,
    pub(crate) rvx: f64,
    pub(crate) rvy: f64,
    pub(crate) rax: f64,
    pub(crate) ray: f64,
}

impl Lane {
    #[inline(always)]
    pub(crate) fn plus(&self, k: &Lane, h: f64) -> Lane {
        Lane {
            px: self.px + k.px * h,
            py: self.py + k.py * h,
            rx: self.rx + k.rx * h,
            ry: self.ry + k.ry * h,
            xx: self.xx + k.xx * h,
            xy: self.xy + k.xy * h,
        }
    }
}

/// One lane's controller output (as `control`): ξ̇, the desired heading, the twist.
#[derive(Clone, Copy)]
pub(crate) struct LaneControl {
    pub(crate) xdx: f64,
    pub(crate) xdy: f64,
    pub(crate) hx: f64,
    pub(crate) hy: f64,
    pub(crate) nu: f64,
    pub(crate) omega: f64,
    pub(crate) singular: bool,
}

/// One lane's derivative: [`lane_control`], then [`lane_plant`] on its twist.
#[inline(always)]
pub(crate) fn lane_derivative<const LIMIT: bool>(
    k: &LaneParams,
    s: &Lane,
    lrx: f64,
    lry: f64,
    wheels: Wheels,
) -> LaneDeriv {
    let c = lane_control(k, s, lrx, lry);
    lane_plant::<LIMIT>(s, &c, c.nu, c.omega, wheels)
}

/// The controller of one lane at state `s` with the held desired heading `(lrx, lry)`.
#[inline(always)]
pub(crate) fn lane_control(k: &LaneParams, s: &Lane, lrx: f64, lry: f64) -> LaneControl {
    // ξ̇ = a_ref + Λ₂(v_ref − ξ) − Λ₃(p − p_ref)   (control, in the same order)
    let (vx, vy) = (k.rvx - s.xx, k.rvy - s.xy);
    let (ex, ey) = (s.px - k.rpx, s.py - k.rpy);
    let a2x = k.l2[0] * vx + k.l2[1] * vy;
    let a2y = k.l2[2] * vx + k.l2[3] * vy;
    let a3x = k.l3[0] * ex + k.l3[1] * ey;
    let a3y = k.l3[2] * ex + k.l3[3] * ey;
    let xdx = (k.rax + a2x) - a3x;
    let xdy = (k.ray + a2y) - a3y;
    let xi_sq = s.xx * s.xx + s.xy * s.xy;
    let nu = xi_sq.sqrt();
    let regular = nu > XI_SINGULAR_MPS;
    let inv = 1.0 / nu;
    let cross = s.xx * xdy - s.xy * xdx;
    let hx = if regular { s.xx * inv } else { lrx };
    let hy = if regular { s.xy * inv } else { lry };
    let omega_d = if regular { cross * (inv * inv) } else { 0.0 };
    let omega = omega_d + k.l1 * (hx * -s.ry + hy * s.rx);
    LaneControl {
        xdx,
        xdy,
        hx,
        hy,
        nu,
        omega,
        singular: !regular,
    }
}

/// The plant of one lane at state `s` under the twist `(nu, omega)` (the controller's `c`,
/// or what a filter made of it): the wheel limit when `LIMIT`, then the derivative.
#[inline(always)]
pub(crate) fn lane_plant<const LIMIT: bool>(
    s: &Lane,
    c: &LaneControl,
    nu: f64,
    omega: f64,
    wheels: Wheels,
) -> LaneDeriv {
    let (nu, omega, limited) = if LIMIT {
        // DiffDrive::limit_twist as selects.
        let half_turn = omega * wheels.sep / 2.0;
        let left = (nu - half_turn) / wheels.radius;
        let right = (nu + half_turn) / wheels.radius;
        let peak = left.abs().max(right.abs());
        let clipped = peak > wheels.max;
        let kk = wheels.max / peak;
        let (left, right) = (left * kk, right * kk);
        let lnu = wheels.radius * (right + left) / 2.0;
        let lom = wheels.radius * (right - left) / wheels.sep;
        (
            if clipped { lnu } else { nu },
            if clipped { lom } else { omega },
            clipped,
        )
    } else {
        (nu, omega, false)
    };
    LaneDeriv {
        d: Lane {
            px: s.rx * nu,
            py: s.ry * nu,
            rx: -s.ry * omega,
            ry: s.rx * omega,
            xx: c.xdx,
            xy: c.xdy,
        },
        hx: c.hx,
        hy: c.hy,
        nu,
        omega,
        singular: c.singular,
        limited,
    }
}

/// The constants of one RK4 step of a pack.
#[derive(Clone, Copy)]
pub(crate) struct StepConsts {
    pub(crate) dt: f64,
    pub(crate) h: f64,
    pub(crate) w: f64,
    pub(crate) wheels: Wheels,
    energy_scale: f64,
    half_sep: f64,
}

impl StepConsts {
    /// Steps of `dt` with the wheel model `d` (its limit, when the kernel applies one), the
    /// energy measured on `energy_drive`'s wheels.
    pub(crate) fn new(dt: f64, d: &DiffDrive, energy_drive: &DiffDrive) -> Self {
        StepConsts {
            dt,
            h: dt / 2.0,
            w: dt / 6.0,
            wheels: Wheels {
                sep: d.wheel_separation_m,
                radius: d.wheel_radius_m,
                max: d.max_wheel_speed_radps,
            },
            energy_scale: robosync_records::wheel_energy_scale(energy_drive, dt),
            half_sep: energy_drive.wheel_separation_m / 2.0,
        }
    }
}

/// Lanes whose heading left the unit circle in a step: for each, the new heading vector and
/// the old one.
pub(crate) struct FarLanes {
    far: [bool; LANES],
    r: [(f64, f64, f64, f64); LANES],
}

impl FarLanes {
    pub(crate) fn new() -> Self {
        FarLanes {
            far: [false; LANES],
            r: [(0.0, 0.0, 0.0, 0.0); LANES],
        }
    }

    /// Normalises the far lanes' headings exactly (the old heading when the new one is not
    /// a direction), as `Heading::from_near_unit` does off the unit circle.
    #[inline(always)]
    pub(crate) fn normalise(&self, p: &mut Pack) {
        if self.far.iter().any(|&f| f) {
            for l in 0..LANES {
                if self.far[l] {
                    let (x, y, ox, oy) = self.r[l];
                    let r = Heading::from_vector(Vec2::new(x, y))
                        .map(Heading::vector)
                        .unwrap_or(Vec2::new(ox, oy));
                    p.rx[l] = r.x;
                    p.ry[l] = r.y;
                }
            }
        }
    }
}

/// Lane `l` through one RK4 step, exactly as [`robosync_core::controller::rk4_step`]: the
/// squared error against `target` accumulated at the step's start (`settled`: t ≥ settle),
/// then the four stages against `stages` — the gains with the reference at the step's
/// start, middle and end (the same three for a follower, whose reference holds over the
/// step) — and the command's energy. A heading that leaves the unit circle is left to
/// [`FarLanes::normalise`].
#[inline(always)]
pub(crate) fn step_lane<const LIMIT: bool>(
    p: &mut Pack,
    l: usize,
    target: (f64, f64),
    settled: bool,
    stages: [&LaneParams; 3],
    c: &StepConsts,
    far: &mut FarLanes,
) {
    let (dt, h, wheels) = (c.dt, c.h, c.wheels);
    let (dx, dy) = (p.px[l] - target.0, p.py[l] - target.1);
    p.push_error(l, dx * dx + dy * dy, settled);

    let [k_start, k_mid, k_end] = stages;
    let s = Lane {
        px: p.px[l],
        py: p.py[l],
        rx: p.rx[l],
        ry: p.ry[l],
        xx: p.xix[l],
        xy: p.xiy[l],
    };
    let k1 = lane_derivative::<LIMIT>(k_start, &s, p.rdx[l], p.rdy[l], wheels);
    let k2 = lane_derivative::<LIMIT>(k_mid, &s.plus(&k1.d, h), k1.hx, k1.hy, wheels);
    let k3 = lane_derivative::<LIMIT>(k_mid, &s.plus(&k2.d, h), k2.hx, k2.hy, wheels);
    let k4 = lane_derivative::<LIMIT>(k_end, &s.plus(&k3.d, dt), k3.hx, k3.hy, wheels);
    finish_lane(p, l, &s, [&k1, &k2, &k3, &k4], c, far);
}

/// The end of lane `l`'s RK4 step from `s` with the stages' derivatives `k`: the new state
/// (the heading to [`FarLanes::normalise`] when it left the unit circle), the held desired
/// heading, the energy of the first stage's command and the step's counters.
#[inline(always)]
pub(crate) fn finish_lane(
    p: &mut Pack,
    l: usize,
    s: &Lane,
    [k1, k2, k3, k4]: [&LaneDeriv; 4],
    c: &StepConsts,
    far: &mut FarLanes,
) {
    let w = c.w;
    let comb = |a: f64, b: f64, c: f64, d: f64| (a + (b + c) * 2.0 + d) * w;
    let nrx = s.rx + comb(k1.d.rx, k2.d.rx, k3.d.rx, k4.d.rx);
    let nry = s.ry + comb(k1.d.ry, k2.d.ry, k3.d.ry, k4.d.ry);
    // Heading::from_near_unit: one Newton step when |r|² is within NEAR_UNIT of 1
    // (always, in practice); other lanes are normalised exactly after the loop.
    let n2 = nrx * nrx + nry * nry;
    // NaN counts as far: the exact path then keeps the old heading.
    let near = (n2 - 1.0).abs() < NEAR_UNIT;
    far.far[l] = !near;
    far.r[l] = (nrx, nry, s.rx, s.ry);
    let newton = 1.5 - 0.5 * n2;
    p.px[l] = s.px + comb(k1.d.px, k2.d.px, k3.d.px, k4.d.px);
    p.py[l] = s.py + comb(k1.d.py, k2.d.py, k3.d.py, k4.d.py);
    p.rx[l] = nrx * newton;
    p.ry[l] = nry * newton;
    p.xix[l] = s.xx + comb(k1.d.xx, k2.d.xx, k3.d.xx, k4.d.xx);
    p.xiy[l] = s.xy + comb(k1.d.xy, k2.d.xy, k3.d.xy, k4.d.xy);
    p.rdx[l] = k4.hx;
    p.rdy[l] = k4.hy;
    // Energy of the command applied at the start of the step (wheel_energy).
    let half_turn = k1.omega * c.half_sep;
    p.energy[l] += (k1.nu * k1.nu + half_turn * half_turn) * c.energy_scale;
    let sing = k1.singular | k2.singular | k3.singular | k4.singular;
    let lim = k1.limited | k2.limited | k3.limited | k4.limited;
    p.singular_steps[l] += u32::from(sing);
    p.limited_steps[l] += u32::from(lim);
}

#[inline(always)]
fn advance_with<const LIMIT: bool>(p: &mut Pack, block: &Block<'_>, d: &DiffDrive) {
    let c = StepConsts::new(block.dt, d, block.energy_drive);
    let mut far = FarLanes::new();
    for step in 0..block.steps {
        let t = (block.first_step + step) as f64 * block.dt;
        let settled = t >= block.settle_s;
        let (bx, by, per_lane) = match block.truth {
            TrueReference::PerLane => (0.0, 0.0, true),
            TrueReference::LeaderPath {
                path,
                leader_offset,
            } => {
                let lp = path[step];
                (lp.x - leader_offset.x, lp.y - leader_offset.y, false)
            }
        };
        for l in 0..LANES {
            // Metrics at t, from the true state.
            let target = if per_lane {
                (p.true_x[l], p.true_y[l])
            } else {
                (bx * 1.0 + p.true_x[l], by * 1.0 + p.true_y[l])
            };
            let k = LaneParams::of(p, l);
            step_lane::<LIMIT>(p, l, target, settled, [&k, &k, &k], &c, &mut far);
        }
        far.normalise(p);
    }
}

impl Pack {
    /// Adds one squared error sample to lane `l` (`settled`: t ≥ `metrics.settle_s`): what
    /// every step of every path and the final instant of a run accumulate. The settled
    /// maximum is a select, not a branch, so lane loops that call it stay vector code.
    #[inline(always)]
    pub fn push_error(&mut self, l: usize, e2: f64, settled: bool) {
        self.sum_sq[l] += e2;
        self.max_sq[l] = self.max_sq[l].max(e2);
        self.max_settled_sq[l] = if settled {
            self.max_settled_sq[l].max(e2)
        } else {
            self.max_settled_sq[l]
        };
        self.last_sq[l] = e2;
    }
}

/// A small deterministic generator of the crate's test values.
#[cfg(test)]
pub(crate) struct Lcg(pub(crate) u64);

#[cfg(test)]
impl Lcg {
    /// The next value in [0, 1).
    pub(crate) fn unit(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    /// The next value in [−1, 1).
    pub(crate) fn next(&mut self) -> f64 {
        self.unit() * 2.0 - 1.0
    }
}

#[cfg(test)]
mod tests;
