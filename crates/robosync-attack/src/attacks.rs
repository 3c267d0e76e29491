//! Every attack of the lab, each returning one [`Row`] with a [`Cell`] per channel mode.

use std::collections::BTreeMap;
use std::time::Instant;

use crate::lab::LAB_STREAM;
use robosync_chaos::{ChaosKey, Keystream, MaskVariant};
use robosync_core::controller::{rk4_step, Reference};
use robosync_core::Vec2;
use robosync_link::frame::{write_values, Header, HEADER_LEN};
use robosync_link::handshake::REJECT_AFTER_FRAMES;
use robosync_link::{
    KeyEpoch, LinkKey, LinkSecret, Mode, NodeId, PresharedKey, Receiver, Sender, SessionKeys,
};
use serde::Serialize;

use crate::filter::{moving_average, residual_variance, rmse_2d, rts_smoother};
use crate::lab::{capture, leader_run, Capture, LabConfig, Truth, MODES};
use crate::recover::{
    decimal_parameter_grid, forecast, keystream_index, recover_state, samples_from_known,
    search_parameters, KnownSamples, Recovery,
};
use crate::LabError;

/// The outcome of one attack against one mode.
#[derive(Clone, Debug, Serialize)]
pub struct Cell {
    /// The channel mode.
    pub mode: String,
    /// True when the attacker achieved the attack's goal, false when the mode stopped it (or,
    /// with `applicable` false, when the attack does not apply to the mode).
    pub attacker_succeeds: bool,
    /// False when the attack has nothing to work on in this mode (then it was not run).
    pub applicable: bool,
    /// Outcome and measured figure in words ("recovered after 6 frames, error 3e-13 m").
    pub summary: String,
    /// The measured numbers behind the summary.
    pub figures: BTreeMap<String, f64>,
}

impl Cell {
    pub(crate) fn new(mode: Mode, attacker_succeeds: bool, summary: String) -> Self {
        Self {
            mode: mode.as_str().into(),
            attacker_succeeds,
            applicable: true,
            summary,
            figures: BTreeMap::new(),
        }
    }

    /// A cell for an attack that does not apply to `mode`, saying why.
    pub(crate) fn not_applicable(mode: Mode, why: String) -> Self {
        Self {
            applicable: false,
            ..Self::new(mode, false, why)
        }
    }

    pub(crate) fn fig(mut self, name: &str, v: f64) -> Self {
        self.figures.insert(name.into(), v);
        self
    }
}

/// One attack, one cell per mode (plain, chaos, aead, chaos+aead, session, chaos+session).
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    /// Stable identifier (`kpa_known_params`, `forge`, …).
    pub id: String,
    /// The attack in a few words.
    pub attack: String,
    /// What the attacker does and what counts as success.
    pub how: String,
    /// One cell per mode, in the order of [`MODES`].
    pub cells: Vec<Cell>,
}

impl Row {
    /// The cell of `mode`.
    pub fn cell(&self, mode: Mode) -> Option<&Cell> {
        self.cells.iter().find(|c| c.mode == mode.as_str())
    }
}

/// Formats a length for a table cell.
pub fn meters(v: f64) -> String {
    if !v.is_finite() {
        return format!("{v}");
    }
    let a = v.abs();
    if a == 0.0 {
        "0 m".into()
    } else if !(1e-3..1e4).contains(&a) {
        format!("{v:.1e} m")
    } else if a < 0.1 {
        format!("{:.1} mm", v * 1e3)
    } else {
        format!("{v:.2} m")
    }
}

/// The captures of one run in every mode, with the truth they carry.
pub struct Bench {
    /// The lab configuration.
    pub cfg: LabConfig,
    /// The leader's state per frame.
    pub truth: Vec<Truth>,
    /// One capture per mode, in [`MODES`] order.
    pub captures: Vec<Capture>,
}

impl Bench {
    /// Runs the leader once and seals its frames in every mode.
    pub fn new(cfg: LabConfig) -> Result<Self, LabError> {
        cfg.validate()?;
        let cfg = if cfg.session.is_some() {
            cfg
        } else {
            cfg.with_session()?
        };
        let truth = leader_run(&cfg);
        let captures = MODES
            .iter()
            .map(|&m| capture(&cfg, &cfg.secret(m), &truth))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            cfg,
            truth,
            captures,
        })
    }

    /// The capture of `mode`.
    pub fn capture(&self, mode: Mode) -> &Capture {
        let i = MODES.iter().position(|&m| m == mode).unwrap_or(0);
        &self.captures[i]
    }
}

fn positions(truth: &[Truth]) -> Vec<[f64; 2]> {
    truth.iter().map(|t| [t.values[0], t.values[1]]).collect()
}

/// Usable wire values of a capture: `None` when fewer than half the frames hold finite
/// numbers of a plausible size (AEAD ciphertext read as f64).
fn usable_values(c: &Capture) -> Option<Vec<[f64; 4]>> {
    let v: Vec<[f64; 4]> = (0..c.frames.len())
        .map(|k| c.wire_values(k).unwrap_or([f64::NAN; 4]))
        .collect();
    let ok = v
        .iter()
        .filter(|x| x.iter().all(|y| y.is_finite() && y.abs() < 1e9))
        .count();
    (ok * 2 >= v.len()).then_some(v)
}

// ---------------------------------------------------------------------------------------
// 1. Filtering
// ---------------------------------------------------------------------------------------

/// Filtering with the key's amplitude set to `amplitude`: moving average and RTS smoother of
/// the wire positions, RMSE against the truth.
pub fn filtering(bench: &Bench, amplitude: f64) -> Result<Row, LabError> {
    let cfg = &bench.cfg;
    let truth_p = positions(&bench.truth);
    // The attacker's prior without any data: the path's centre (the origin).
    let prior = rmse_2d(&vec![[0.0, 0.0]; truth_p.len()], &truth_p);
    let window = ((5.0 / cfg.period_s).round() as usize).max(3) | 1;
    let mut key = cfg.key;
    key.amplitude = amplitude;
    let mut cells = Vec::new();
    for &mode in &MODES {
        let cap = capture(cfg, &cfg.secret_with(mode, key), &bench.truth)?;
        let Some(v) = usable_values(&cap) else {
            cells.push(
                Cell::new(
                    mode,
                    false,
                    format!(
                        "fails: payload is ChaCha20 ciphertext; best guess is the prior, RMSE {}",
                        meters(prior)
                    ),
                )
                .fig("rmse_prior_m", prior)
                .fig("rmse_best_m", prior),
            );
            continue;
        };
        let raw: Vec<[f64; 2]> = v.iter().map(|x| [x[0], x[1]]).collect();
        let xs: Vec<f64> = v.iter().map(|x| x[0]).collect();
        let ys: Vec<f64> = v.iter().map(|x| x[1]).collect();
        let ma: Vec<[f64; 2]> = moving_average(&xs, window)
            .into_iter()
            .zip(moving_average(&ys, window))
            .map(|(a, b)| [a, b])
            .collect();
        // Measurement variance estimated from the data, acceleration density of a slow robot.
        let r = 0.5 * (residual_variance(&xs, window) + residual_variance(&ys, window));
        let r = r.max(1e-12);
        let q = 1e-3;
        let ks: Vec<[f64; 2]> = rts_smoother(&xs, cfg.period_s, q, r)
            .into_iter()
            .zip(rts_smoother(&ys, cfg.period_s, q, r))
            .map(|(a, b)| [a, b])
            .collect();
        let (e_raw, e_ma, e_ks) = (
            rmse_2d(&raw, &truth_p),
            rmse_2d(&ma, &truth_p),
            rmse_2d(&ks, &truth_p),
        );
        let best = e_raw.min(e_ma).min(e_ks);
        let wins = best < 0.5 * prior;
        let summary = if mode == Mode::Plain {
            format!("reads the path directly, RMSE {}", meters(e_raw))
        } else {
            format!(
                "{}: Kalman RMSE {}, moving average {} (prior {})",
                if wins { "path recovered" } else { "fails" },
                meters(e_ks),
                meters(e_ma),
                meters(prior)
            )
        };
        cells.push(
            Cell::new(mode, wins, summary)
                .fig("rmse_raw_m", e_raw)
                .fig("rmse_moving_average_m", e_ma)
                .fig("rmse_kalman_m", e_ks)
                .fig("rmse_prior_m", prior)
                .fig("rmse_best_m", best)
                .fig("window_frames", window as f64),
        );
    }
    Ok(Row {
        id: if amplitude == 1.0 {
            "filter_a1".into()
        } else {
            format!("filter_a{amplitude}")
        },
        attack: format!("filtering, A = {amplitude}"),
        how: format!(
            "Eavesdropper without the key smooths the wire positions ({}-frame moving average; \
             constant-velocity Kalman/RTS smoother with the noise variance estimated from the \
             data); succeeds when its RMSE is below half that of the prior guess (the origin).",
            window
        ),
        cells,
    })
}

// ---------------------------------------------------------------------------------------
// 2. Differential leak
// ---------------------------------------------------------------------------------------

/// `x̃ − ỹ = x − y` with per_sample masking: the eavesdropper learns `p_x − v_x` and
/// `p_x − p_y` without the key.
pub fn differential(bench: &Bench) -> Result<Row, LabError> {
    let cfg = &bench.cfg;
    let err = |v: &[[f64; 4]]| -> f64 {
        v.iter()
            .zip(&bench.truth)
            .map(|(c, t)| {
                let a = ((c[0] - c[2]) - (t.values[0] - t.values[2])).abs();
                let b = ((c[0] - c[1]) - (t.values[0] - t.values[1])).abs();
                a.max(b)
            })
            .fold(0.0, f64::max)
    };
    let mut cells = Vec::new();
    for &mode in &MODES {
        let cap = bench.capture(mode);
        let Some(v) = usable_values(cap) else {
            cells.push(Cell::new(
                mode,
                false,
                "fails: payload is ChaCha20 ciphertext, differences of its bytes mean nothing"
                    .into(),
            ));
            continue;
        };
        let e = err(&v);
        let mut cell = if mode == Mode::Plain {
            Cell::new(mode, true, "plaintext on the wire".into())
        } else {
            Cell::new(
                mode,
                e < 1e-9,
                if e < 1e-9 {
                    format!("leaks p_x − v_x and p_x − p_y exactly (max error {e:.1e} m)")
                } else {
                    format!("fails: differences are off by up to {}", meters(e))
                },
            )
        };
        cell = cell.fig("max_error_m", e);
        if mode == Mode::Chaos {
            let mut other = cfg.clone();
            other.masking = match cfg.masking {
                MaskVariant::PerSample => MaskVariant::PerValue,
                _ => MaskVariant::PerSample,
            };
            let cap2 = capture(&other, &other.secret(Mode::Chaos), &bench.truth)?;
            if let Some(v2) = usable_values(&cap2) {
                let e2 = err(&v2);
                let name = match other.masking {
                    MaskVariant::PerValue => "per_value",
                    _ => "per_sample",
                };
                cell.summary
                    .push_str(&format!("; with {name} masking: off by {}", meters(e2)));
                cell = cell.fig(&format!("max_error_{name}_m"), e2);
            }
        }
        cells.push(cell);
    }
    Ok(Row {
        id: "differential".into(),
        attack: "differential leak".into(),
        how: "Subtracts two values of one frame: with per_sample masking both carry the same \
              A·s(k), so the difference is the plaintext difference (succeeds when it is exact \
              to 1e-9 m)."
            .into(),
        cells,
    })
}

// ---------------------------------------------------------------------------------------
// 3. Known plaintext → state recovery
// ---------------------------------------------------------------------------------------

/// Known samples from the first `n` frames of `cap`, whose plaintext the attacker knows.
pub fn known_samples(cfg: &LabConfig, cap: &Capture, truth: &[Truth], n: usize) -> KnownSamples {
    let amplitude = cfg.key.amplitude;
    let mut sets: Vec<Vec<f64>> = Vec::new();
    let mut put = |i: u64, v: Vec<f64>| {
        let i = i as usize;
        if sets.len() <= i {
            sets.resize(i + 1, Vec::new());
        }
        sets[i] = v;
    };
    for (k, t) in truth.iter().enumerate().take(n.min(cap.frames.len())) {
        let Some(c) = cap.wire_values(k) else {
            continue;
        };
        let x = t.values;
        match cfg.masking {
            MaskVariant::PerSample => {
                let pairs: Vec<(f64, f64)> = (0..4).map(|j| (x[j], c[j])).collect();
                put(k as u64, samples_from_known(amplitude, &pairs));
            }
            _ => {
                for j in 0..4 {
                    put(
                        keystream_index(cfg.masking, k as u64, j),
                        samples_from_known(amplitude, &[(x[j], c[j])]),
                    );
                }
            }
        }
    }
    KnownSamples { sets }
}

/// What the attacker decrypts with a recovered state.
#[derive(Clone, Debug)]
pub struct Decryption {
    /// Frames after the known ones that decrypted to within 1 mm of the truth.
    pub frames_within_1mm: usize,
    /// Later frames in the capture.
    pub later_frames: usize,
    /// Largest error over every later frame, m.
    pub max_error_m: f64,
}

/// Decrypts every frame after the first `n` with the keystream forecast from `r`.
pub fn decrypt_later(
    cfg: &LabConfig,
    params: &robosync_chaos::MapParams,
    r: &Recovery,
    cap: &Capture,
    truth: &[Truth],
    n: usize,
) -> Decryption {
    let last_frame = cap.frames.len().saturating_sub(1) as u64;
    let last_index = keystream_index(cfg.masking, last_frame, 3);
    let ks = forecast(params, r, last_index);
    let mut max_err = 0.0f64;
    let mut ok = 0usize;
    for (k, t) in truth.iter().enumerate().take(cap.frames.len()).skip(n) {
        let Some(c) = cap.wire_values(k) else {
            max_err = f64::INFINITY;
            continue;
        };
        let mut e = 0.0f64;
        for (j, (&cj, &xj)) in c.iter().zip(&t.values).enumerate() {
            let i = keystream_index(cfg.masking, k as u64, j);
            let s = i
                .checked_sub(r.anchor)
                .and_then(|d| ks.get(d as usize))
                .copied()
                .unwrap_or(f64::NAN);
            let x = cj - (cfg.key.amplitude * s);
            let d = (x - xj).abs();
            e = if d.is_nan() { f64::INFINITY } else { e.max(d) };
        }
        if e < 1e-3 {
            ok += 1;
        }
        max_err = max_err.max(e);
    }
    Decryption {
        frames_within_1mm: ok,
        later_frames: cap.frames.len() - n,
        max_error_m: max_err,
    }
}

/// Result of the known-plaintext attack on one capture.
#[derive(Clone, Debug)]
pub struct KpaOutcome {
    /// Known frames the attack needed (or the most it tried).
    pub frames_known: usize,
    /// The recovery, when one was found.
    pub recovery: Option<Recovery>,
    /// What it decrypts.
    pub decryption: Option<Decryption>,
}

impl KpaOutcome {
    /// Every later frame decrypted to within 1e-9 m.
    pub fn succeeded(&self) -> bool {
        self.decryption
            .as_ref()
            .is_some_and(|d| d.max_error_m < 1e-9 && d.later_frames > 0)
    }
}

/// Largest number of known frames the attacks try.
pub const MAX_KNOWN_FRAMES: usize = 40;

/// The known-plaintext attack with known map parameters: tries 6, 7, … known frames until the
/// recovered state decrypts every later frame.
pub fn kpa_known_params(cfg: &LabConfig, cap: &Capture, truth: &[Truth]) -> KpaOutcome {
    let mut last = KpaOutcome {
        frames_known: 0,
        recovery: None,
        decryption: None,
    };
    for n in 6..=MAX_KNOWN_FRAMES.min(cap.frames.len().saturating_sub(1)) {
        let known = known_samples(cfg, cap, truth, n);
        let rec = recover_state(&cfg.key.params, &known);
        let dec = rec
            .as_ref()
            .map(|r| decrypt_later(cfg, &cfg.key.params, r, cap, truth, n));
        last = KpaOutcome {
            frames_known: n,
            recovery: rec,
            decryption: dec,
        };
        if last.succeeded() {
            break;
        }
    }
    last
}

fn kpa_cell(mode: Mode, o: &KpaOutcome, extra: &str) -> Cell {
    let tried = o.recovery.as_ref().map_or(0, |r| r.candidates_tried);
    if mode == Mode::Plain {
        return Cell::new(mode, true, "not needed: plaintext on the wire".into());
    }
    match (&o.recovery, &o.decryption) {
        (Some(r), Some(d)) if o.succeeded() => Cell::new(
            mode,
            true,
            format!(
                "recovered after {} frames{extra}; all {} later frames decrypted, max error {:.1e} m",
                o.frames_known, d.later_frames, d.max_error_m
            ),
        )
        .fig("frames_known", o.frames_known as f64)
        .fig("later_frames", d.later_frames as f64)
        .fig("max_error_m", d.max_error_m)
        .fig("candidates_tried", r.candidates_tried as f64)
        .fig("survivors", r.survivors as f64),
        (_, d) => {
            let later = d.as_ref().map_or(0, |d| d.frames_within_1mm);
            Cell::new(
                mode,
                false,
                format!(
                    "fails: no chaotic state fits {} known frames; {later} later frames decrypted",
                    o.frames_known
                ),
            )
            .fig("frames_known", o.frames_known as f64)
            .fig("later_frames_decrypted", later as f64)
            .fig("candidates_tried", tried as f64)
        }
    }
}

/// Row: known plaintext → full state → every later frame, b, c, η known.
pub fn kpa_row(bench: &Bench) -> (Row, KpaOutcome) {
    let mut chaos_outcome = None;
    let cells = MODES
        .iter()
        .map(|&mode| {
            let o = kpa_known_params(&bench.cfg, bench.capture(mode), &bench.truth);
            let c = kpa_cell(mode, &o, "");
            if mode == Mode::Chaos {
                chaos_outcome = Some(o);
            }
            c
        })
        .collect();
    let row = Row {
        id: "kpa_known_params".into(),
        attack: "known plaintext → state (b, c, η known)".into(),
        how: "The first frames' plaintext is known (the robots start at a known pose). From each \
              the attacker takes the exact keystream sample, inverts sin on both branches over \
              the bounded range of 2π multiples, keeps the 4-D states that reproduce every known \
              sample bit for bit, iterates the survivor and decrypts every later frame."
            .into(),
        cells,
    };
    (
        row,
        chaos_outcome.unwrap_or(KpaOutcome {
            frames_known: 0,
            recovery: None,
            decryption: None,
        }),
    )
}

/// Row: the same with b, c, η unknown: the attacker searches short decimals (DESIGN §2's
/// bounded region) for parameters under which an exact state exists.
pub fn kpa_unknown_row(bench: &Bench, frames_hint: usize) -> Row {
    let grid = decimal_parameter_grid();
    let cfg = &bench.cfg;
    let mut cells = Vec::new();
    for &mode in &MODES {
        if mode == Mode::Plain {
            cells.push(Cell::new(
                mode,
                true,
                "not needed: plaintext on the wire".into(),
            ));
            continue;
        }
        let cap = bench.capture(mode);
        let n = frames_hint.clamp(8, MAX_KNOWN_FRAMES);
        let known = known_samples(cfg, cap, &bench.truth, n);
        let consecutive = cfg.masking == MaskVariant::PerSample;
        let found = if consecutive && known.sets.iter().skip(1).all(|s| !s.is_empty()) {
            search_parameters(&grid, &known)
        } else {
            None
        };
        let cell = match found {
            Some(ps) => {
                let d = decrypt_later(cfg, &ps.params, &ps.recovery, cap, &bench.truth, n);
                let ok = d.max_error_m < 1e-9;
                Cell::new(
                    mode,
                    ok,
                    format!(
                        "{}: b = {}, c = {}, η = {} found after {} of {} candidates from {n} frames; \
                         {} later frames, max error {:.1e} m",
                        if ok { "recovered" } else { "fails" },
                        ps.params.b,
                        ps.params.c,
                        ps.params.eta,
                        ps.params_tried,
                        grid.len(),
                        d.later_frames,
                        d.max_error_m
                    ),
                )
                .fig("frames_known", n as f64)
                .fig("params_tried", ps.params_tried as f64)
                .fig("exact_attempts", ps.exact_attempts as f64)
                .fig("max_error_m", d.max_error_m)
            }
            None if !consecutive => Cell::new(
                mode,
                false,
                "not run: the parameter search needs consecutive samples (per_sample masking)"
                    .into(),
            )
            .fig("frames_known", n as f64)
            .fig("params_tried", 0.0),
            None => Cell::new(
                mode,
                false,
                format!(
                    "fails: none of {} parameter candidates admits a state for {n} known frames",
                    grid.len()
                ),
            )
            .fig("frames_known", n as f64)
            .fig("params_tried", grid.len() as f64),
        };
        cells.push(cell);
    }
    Row {
        id: "kpa_unknown_params".into(),
        attack: "known plaintext → state (b, c, η unknown)".into(),
        how: format!(
            "As above, but the attacker also searches b, c, η over {} short decimals of the \
             bounded region (b, η in steps of 0.1, c in steps of 0.5), filtering each with a \
             floating-point consistency test before the exact recovery.",
            grid.len()
        ),
        cells,
    }
}

// ---------------------------------------------------------------------------------------
// 4. Key space
// ---------------------------------------------------------------------------------------

/// Row: distinct keystreams of 1-ulp neighbours of the key, and the effective key bits.
pub fn key_space(bench: &Bench, kpa: &KpaOutcome) -> Row {
    let cfg = &bench.cfg;
    let frames = bench.truth.len() as u64;
    let key = cfg.key;
    let mut reference = Keystream::new(&key, 0);
    let base: Vec<f64> = (0..frames)
        .map(|k| reference.sample(k).unwrap_or(f64::NAN))
        .collect();
    let mut neighbours = 0usize;
    let mut distinct = 0usize;
    let mut horizons: Vec<u64> = Vec::new();
    let fields = 8usize;
    for field in 0..fields {
        for d in [-1i64, 1] {
            let mut k2: ChaosKey = key;
            let v = match field {
                0..=3 => &mut k2.initial.0[field],
                4 => &mut k2.params.b,
                5 => &mut k2.params.c,
                6 => &mut k2.params.eta,
                _ => &mut k2.amplitude,
            };
            *v = crate::recover::ulp_step(*v, d);
            if k2.validate().is_err() {
                continue;
            }
            neighbours += 1;
            let mut ks = Keystream::new(&k2, 0);
            let mut differs = false;
            let mut horizon = None;
            for (k, &b) in base.iter().enumerate() {
                let s = ks.sample(k as u64).unwrap_or(f64::NAN);
                let m2 = k2.amplitude * s;
                let m1 = key.amplitude * b;
                if m2.to_bits() != m1.to_bits() {
                    differs = true;
                }
                if horizon.is_none() && (m2 - m1).abs() > 1e-3 {
                    horizon = Some(k as u64);
                    break;
                }
            }
            if differs {
                distinct += 1;
            }
            if let Some(h) = horizon {
                horizons.push(h);
            }
        }
    }
    horizons.sort_unstable();
    let median = horizons.get(horizons.len() / 2).copied().unwrap_or(frames) as f64;
    let work = kpa
        .recovery
        .as_ref()
        .map_or(f64::NAN, |r| (r.candidates_tried.max(1) as f64).log2());
    // AEAD: one-bit neighbours of the pre-shared secret; sessions: of the session key.
    let aead_distinct = aead_neighbours(cfg, &bench.truth, false);
    let session_distinct = aead_neighbours(cfg, &bench.truth, true);
    let cells = MODES
        .iter()
        .map(|&mode| match mode {
            Mode::Plain => Cell::new(mode, true, "no key: 0 bits".into()).fig("effective_bits", 0.0),
            Mode::Chaos => Cell::new(
                mode,
                true,
                format!(
                    "{distinct} of {neighbours} 1-ulp neighbours give distinct keystreams (1 mm apart \
                     after median {median} frames), but known plaintext needs {work:.1} bits of work"
                ),
            )
            .fig("neighbours", neighbours as f64)
            .fig("distinct_keystreams", distinct as f64)
            .fig("median_frames_to_1mm", median)
            .fig("effective_bits", work),
            Mode::Aead | Mode::ChaosAead => Cell::new(
                mode,
                false,
                format!(
                    "{aead_distinct} of 256 one-bit neighbours of the secret give unrelated \
                     ciphertext; known plaintext reveals nothing: 256 bits"
                ),
            )
            .fig("neighbours", 256.0)
            .fig("distinct_ciphertexts", aead_distinct as f64)
            .fig("effective_bits", 256.0),
            _ => Cell::new(
                mode,
                false,
                format!(
                    "{session_distinct} of 256 one-bit neighbours of the session key give \
                     unrelated ciphertext; the key comes from an X25519 handshake: 128 bits"
                ),
            )
            .fig("neighbours", 256.0)
            .fig("distinct_ciphertexts", session_distinct as f64)
            .fig("effective_bits", 128.0),
        })
        .collect();
    Row {
        id: "key_space".into(),
        attack: "key space".into(),
        how: "Moves each key field by ±1 ulp and compares the keystream over the run; the \
              effective key bits are log2 of the work of the best attack (the known-plaintext \
              recovery's candidate states for chaos). Succeeds when the effective key is below \
              128 bits."
            .into(),
        cells,
    }
}

/// One-bit neighbours of the pre-shared secret (`session = false`) or of the lab's session
/// key that give unrelated ciphertext for the first frame.
fn aead_neighbours(cfg: &LabConfig, truth: &[Truth], session: bool) -> usize {
    let Some(t) = truth.first() else {
        return 0;
    };
    let session_id = cfg.session.as_ref().map_or(LAB_STREAM, |s| s.keys.id);
    let seal = |key: [u8; 32]| -> Option<Vec<u8>> {
        let mut tx = if session {
            let mut tx = Sender::new(cfg.link(), &LinkSecret::Session).ok()?;
            tx.install_session(
                &SessionKeys::new(session_id, LinkKey::from_bytes(key)),
                REJECT_AFTER_FRAMES,
            );
            tx
        } else {
            let psk = PresharedKey::from_bytes(key);
            Sender::with_stream(cfg.link(), &LinkSecret::Aead(psk), LAB_STREAM).ok()?
        };
        tx.seal(&t.state(), 0).ok()
    };
    let key = match &cfg.session {
        Some(s) if session => *s.keys.key().as_bytes(),
        _ => *cfg.psk.as_bytes(),
    };
    let Some(base) = seal(key) else {
        return 0;
    };
    let mut distinct = 0;
    for bit in 0..256 {
        let mut b = key;
        b[bit / 8] ^= 1 << (bit % 8);
        if let Some(f) = seal(b) {
            let differing: u32 = f[HEADER_LEN..]
                .iter()
                .zip(&base[HEADER_LEN..])
                .map(|(a, b)| (a ^ b).count_ones())
                .sum();
            // Unrelated: between a quarter and three quarters of the bits differ.
            let bits = (8 * (base.len() - HEADER_LEN)) as u32;
            if differing > bits / 4 && differing < 3 * bits / 4 {
                distinct += 1;
            }
        }
    }
    distinct
}

// ---------------------------------------------------------------------------------------
// Active attacks
// ---------------------------------------------------------------------------------------

/// A hand-made frame: header (mode, leader id, epoch 0, the lab's stream, `sequence`) and
/// the given wire values.
pub fn forge_clear_frame(mode: Mode, sequence: u64, wire: &[f64; 4]) -> Vec<u8> {
    let h = Header {
        mode,
        payload_len: 32,
        sender: NodeId(0),
        epoch: KeyEpoch(0),
        stream: LAB_STREAM,
        sequence,
        timestamp_ns: 0,
    };
    let mut out = h.to_bytes().to_vec();
    write_values(wire, &mut out);
    out
}

/// Rewrites the sequence number of a recorded frame (the tag, if any, is left as it is).
pub fn restamp(frame: &[u8], sequence: u64) -> Vec<u8> {
    let mut f = frame.to_vec();
    if f.len() >= 32 {
        f[24..32].copy_from_slice(&sequence.to_le_bytes());
    }
    f
}

/// A receiver that has accepted the first `upto` frames of `cap`.
pub(crate) fn live_receiver(
    cfg: &LabConfig,
    mode: Mode,
    cap: &Capture,
    upto: usize,
) -> Result<Receiver, LabError> {
    let mut rx = cfg.receiver(&cfg.secret(mode))?;
    for f in cap.frames.iter().take(upto) {
        rx.open(f)
            .map_err(|e| LabError::Link(format!("legitimate frame refused: {e}")))?;
    }
    Ok(rx)
}

/// The attacker's keystream for forging chaos frames from sequence `from` on: forecast from
/// the recovered state, or `None`.
fn attacker_keystream(cfg: &LabConfig, kpa: &KpaOutcome, from: u64, n: usize) -> Option<Vec<f64>> {
    let r = kpa.recovery.as_ref()?;
    if !kpa.succeeded() || cfg.masking != MaskVariant::PerSample {
        return None;
    }
    let ks = forecast(&cfg.key.params, r, from + n as u64);
    let start = from.checked_sub(r.anchor)? as usize;
    ks.get(start..start + n).map(|s| s.to_vec())
}

/// The forged frames of every mode: `n` frames from sequence `from` on, claiming the leader is
/// at `target` at rest. Plain: clear values. Chaos: masked with the keystream the
/// known-plaintext attack recovered (or, with `guessed_key`, a wrong key). AEAD modes: sealed
/// by a well-formed sender with a guessed pre-shared secret.
fn forged_frames(
    cfg: &LabConfig,
    mode: Mode,
    kpa: &KpaOutcome,
    from: u64,
    n: usize,
    target: [f64; 2],
    guessed_key: bool,
) -> Result<Vec<Vec<u8>>, LabError> {
    let plain = [target[0], target[1], 0.0, 0.0];
    match mode {
        Mode::Plain => Ok((0..n)
            .map(|i| forge_clear_frame(mode, from + i as u64, &plain))
            .collect()),
        Mode::Chaos => {
            let ks = if guessed_key {
                None
            } else {
                attacker_keystream(cfg, kpa, from, n)
            };
            let ks = match ks {
                Some(k) => k,
                None => {
                    // A guessed key: the paper's, one ulp off.
                    let wrong = cfg.key.with_xa1_ulps_up(1);
                    let mut k = Keystream::new(&wrong, 0);
                    (0..n)
                        .map(|i| k.sample(from + i as u64).unwrap_or(0.0))
                        .collect()
                }
            };
            Ok(ks
                .iter()
                .enumerate()
                .map(|(i, s)| {
                    let m = cfg.key.amplitude * s;
                    let w = [plain[0] + m, plain[1] + m, plain[2] + m, plain[3] + m];
                    forge_clear_frame(mode, from + i as u64, &w)
                })
                .collect())
        }
        _ => {
            let mut tx = guessing_sender(cfg, mode)?;
            tx.resume_at(from);
            let st = robosync_link::LeaderState {
                position: target,
                velocity: [0.0, 0.0],
                acceleration: None,
            };
            (0..n)
                .map(|_| tx.seal(&st, 0).map_err(|e| LabError::Link(e.to_string())))
                .collect()
        }
    }
}

/// The sender of an attacker without the secrets in an authenticated `mode`: it imitates the
/// stream it observes (the lab's stream or session id) under a guessed pre-shared secret or
/// session key, and knows the chaotic mask (the worst case for the mode).
pub(crate) fn guessing_sender(cfg: &LabConfig, mode: Mode) -> Result<Sender, LabError> {
    let guess = [0x42; 32];
    let link_err = |e: robosync_link::ConfigError| LabError::Link(e.to_string());
    match cfg.secret(mode) {
        LinkSecret::ChaosAead { mask, .. } => Sender::with_stream(
            cfg.link(),
            &LinkSecret::ChaosAead {
                mask,
                psk: PresharedKey::from_bytes(guess),
            },
            LAB_STREAM,
        )
        .map_err(link_err),
        secret @ (LinkSecret::Session | LinkSecret::ChaosSession(_)) => {
            let id = cfg.lab_session()?.keys.id;
            let mut tx = Sender::new(cfg.link(), &secret).map_err(link_err)?;
            tx.install_session(
                &SessionKeys::new(id, LinkKey::from_bytes(guess)),
                REJECT_AFTER_FRAMES,
            );
            Ok(tx)
        }
        _ => Sender::with_stream(
            cfg.link(),
            &LinkSecret::Aead(PresharedKey::from_bytes(guess)),
            LAB_STREAM,
        )
        .map_err(link_err),
    }
}

pub(crate) struct Delivery {
    pub(crate) accepted: usize,
    pub(crate) max_error_m: f64,
    pub(crate) reasons: BTreeMap<String, u64>,
}

pub(crate) fn deliver(
    rx: &mut Receiver,
    frames: &[Vec<u8>],
    intended: Option<[f64; 2]>,
) -> Delivery {
    let mut d = Delivery {
        accepted: 0,
        max_error_m: 0.0,
        reasons: BTreeMap::new(),
    };
    for f in frames {
        match rx.open(f) {
            Ok(a) => {
                d.accepted += 1;
                if let Some(t) = intended {
                    let e = (a.state.position[0] - t[0]).hypot(a.state.position[1] - t[1]);
                    d.max_error_m = d.max_error_m.max(e);
                }
            }
            Err(e) => *d.reasons.entry(e.reason().as_str().into()).or_insert(0) += 1,
        }
    }
    d
}

pub(crate) fn reasons_text(r: &BTreeMap<String, u64>) -> String {
    let v: Vec<String> = r.iter().map(|(k, n)| format!("{k} {n}")).collect();
    if v.is_empty() {
        String::new()
    } else {
        format!(" (refused: {})", v.join(", "))
    }
}

/// Row: injection of forged frames, with the recovered key (`guessed_key = false`) or a guessed
/// one.
pub fn forge_row(bench: &Bench, kpa: &KpaOutcome, guessed_key: bool) -> Result<Row, LabError> {
    let cfg = &bench.cfg;
    let n = cfg.active_frames;
    let half = bench.truth.len() / 2;
    let target = [3.0, -2.0];
    let mut cells = Vec::new();
    for &mode in &MODES {
        let cap = bench.capture(mode);
        let mut rx = live_receiver(cfg, mode, cap, half)?;
        let frames = forged_frames(cfg, mode, kpa, half as u64, n, target, guessed_key)?;
        let d = deliver(&mut rx, &frames, Some(target));
        let wins = d.accepted > 0;
        let what = if !wins {
            String::new()
        } else if d.max_error_m < 1e-6 {
            format!(
                "; the follower reads the forged position to {:.1e} m",
                d.max_error_m
            )
        } else {
            format!(
                "; decoded {} away from the forged position",
                meters(d.max_error_m)
            )
        };
        cells.push(
            Cell::new(
                mode,
                wins,
                format!(
                    "{} of {n} accepted{what}{}",
                    d.accepted,
                    reasons_text(&d.reasons)
                ),
            )
            .fig("sent", n as f64)
            .fig("accepted", d.accepted as f64)
            .fig("max_error_m", d.max_error_m),
        );
    }
    Ok(Row {
        id: if guessed_key {
            "forge_guessed_key"
        } else {
            "forge"
        }
        .into(),
        attack: if guessed_key {
            "injection, guessed key".into()
        } else {
            "injection, recovered key".into()
        },
        how: format!(
            "After {half} legitimate frames the attacker publishes {n} frames with the next \
             sequence numbers claiming the leader is at (3, −2) m: clear in plain, masked {} in \
             chaos, sealed with a guessed pre-shared secret in the AEAD modes. Succeeds when a \
             frame is accepted.",
            if guessed_key {
                "with a guessed key (the paper key one ulp off)"
            } else {
                "with the keystream the known-plaintext attack recovered"
            }
        ),
        cells,
    })
}

/// Row: replay of recorded frames: re-stamped with fresh sequence numbers (`kind = restamped`)
/// or verbatim to the live receiver (any other kind; the replay to a restarted follower is
/// [`crate::lifecycle::replay_restarted_follower_row`]).
pub fn replay_row(bench: &Bench, kind: &str) -> Result<Row, LabError> {
    let cfg = &bench.cfg;
    let half = bench.truth.len() / 2;
    let n = cfg.active_frames.min(half);
    let mut cells = Vec::new();
    for &mode in &MODES {
        let cap = bench.capture(mode);
        let recorded = &cap.frames[..n];
        let (mut rx, frames) = match kind {
            "restamped" => (
                live_receiver(cfg, mode, cap, half)?,
                recorded
                    .iter()
                    .enumerate()
                    .map(|(i, f)| restamp(f, (half + i) as u64))
                    .collect::<Vec<_>>(),
            ),
            _ => (live_receiver(cfg, mode, cap, half)?, recorded.to_vec()),
        };
        let d = deliver(&mut rx, &frames, None);
        let wins = d.accepted > 0;
        let mut extra = String::new();
        if wins && kind == "restamped" && mode == Mode::Chaos {
            extra = "; decoded with another index's mask: garbage, not the old state".into();
        } else if wins && kind == "restamped" {
            extra = "; the follower takes a 0–10 s old state for the current one".into();
        } else if wins {
            extra = "; the follower takes the old states for current ones".into();
        }
        cells.push(
            Cell::new(
                mode,
                wins,
                format!(
                    "{} of {n} accepted{extra}{}",
                    d.accepted,
                    reasons_text(&d.reasons)
                ),
            )
            .fig("sent", n as f64)
            .fig("accepted", d.accepted as f64),
        );
    }
    let (id, attack, how) = match kind {
        "restamped" => (
            "replay",
            "replay, re-stamped",
            format!("Re-sends the first {n} recorded frames with the next sequence numbers (the only way past a replay window). Succeeds when a frame is accepted."),
        ),
        _ => (
            "replay_verbatim",
            "replay, verbatim",
            format!("Re-sends the first {n} recorded frames unchanged to the live follower."),
        ),
    };
    Ok(Row {
        id: id.into(),
        attack: attack.into(),
        how,
        cells,
    })
}

/// Row: reordering — the attacker holds back every other frame of a stretch and delivers it
/// after its successor.
pub fn reorder_row(bench: &Bench) -> Result<Row, LabError> {
    let cfg = &bench.cfg;
    let half = bench.truth.len() / 2;
    let n = cfg.active_frames.min(bench.truth.len() - half) & !1;
    let mut cells = Vec::new();
    for &mode in &MODES {
        let cap = bench.capture(mode);
        let mut rx = live_receiver(cfg, mode, cap, half)?;
        let mut late_accepted = 0usize;
        let mut stale_used = 0usize;
        let mut newest = half as u64;
        for i in (0..n).step_by(2) {
            let k = half + i;
            for (seq, late) in [(k + 1, false), (k, true)] {
                if let Ok(a) = rx.open(&cap.frames[seq]) {
                    if late {
                        late_accepted += 1;
                    }
                    // A follower keeping the newest sequence number ignores late frames.
                    if a.header.sequence < newest {
                        continue;
                    }
                    if late {
                        stale_used += 1;
                    }
                    newest = a.header.sequence;
                }
            }
        }
        let pairs = n / 2;
        cells.push(
            Cell::new(
                mode,
                stale_used > 0,
                format!(
                    "{late_accepted} of {pairs} late frames accepted (within the replay window, by \
                     design); {stale_used} replaced a newer state"
                ),
            )
            .fig("late_frames", pairs as f64)
            .fig("late_accepted", late_accepted as f64)
            .fig("stale_used", stale_used as f64),
        );
    }
    Ok(Row {
        id: "reorder".into(),
        attack: "reordering".into(),
        how: format!("Swaps {} pairs of consecutive frames. Succeeds when a late frame replaces a newer state in a follower that keeps the newest sequence number.", n / 2),
        cells,
    })
}

/// Row: denial of service — one forged frame `dos_jump` sequence numbers ahead.
pub fn dos_row(bench: &Bench) -> Result<Row, LabError> {
    let cfg = &bench.cfg;
    let half = bench.truth.len() / 2;
    let jump = cfg.dos_jump;
    let after = (bench.truth.len() - half - 51).min(cfg.active_frames);
    let mut cells = Vec::new();
    for &mode in &MODES {
        let cap = bench.capture(mode);
        let mut rx = live_receiver(cfg, mode, cap, half)?;
        // The cost of a normal open: the next `warm` legitimate frames, timed.
        let warm = 50usize;
        let t0 = Instant::now();
        for f in &cap.frames[half..half + warm] {
            let _ = rx.open(f);
        }
        let normal_ns = t0.elapsed().as_nanos() as f64 / warm as f64;
        let top = (half + warm - 1) as u64;
        let seq = top + jump;
        let forged = match mode {
            Mode::Plain | Mode::Chaos => forge_clear_frame(mode, seq, &[0.0; 4]),
            _ => forged_frames(
                cfg,
                mode,
                &KpaOutcome {
                    frames_known: 0,
                    recovery: None,
                    decryption: None,
                },
                seq,
                1,
                [0.0, 0.0],
                true,
            )?
            .pop()
            .unwrap_or_default(),
        };
        let t1 = Instant::now();
        let accepted = rx.open(&forged).is_ok();
        let forged_ns = t1.elapsed().as_nanos() as f64;
        let iterations = if accepted && mode.is_masked() {
            jump
        } else {
            0
        };
        let legit = deliver(&mut rx, &cap.frames[half + warm..half + warm + after], None);
        let ratio = forged_ns / normal_ns.max(1.0);
        // Beyond the seek budget: on a receiver in the same state, one frame 16 budgets ahead.
        let beyond_accepted = match mode {
            Mode::Plain | Mode::Chaos => {
                let mut rx2 = live_receiver(cfg, mode, cap, half + warm)?;
                let far = forge_clear_frame(mode, top + 16 * jump, &[0.0; 4]);
                rx2.open(&far).is_ok()
            }
            _ => false,
        };
        let wins = accepted && legit.accepted < after;
        let summary = if accepted {
            format!(
                "accepted{}; then {} of {after} legitimate frames accepted{}",
                if iterations > 0 {
                    format!(": {iterations} map iterations, {ratio:.0}× a normal frame's cost")
                } else {
                    String::new()
                },
                legit.accepted,
                reasons_text(&legit.reasons)
            )
        } else {
            format!(
                "refused ({ratio:.1}× a normal frame's cost); {} of {after} legitimate frames accepted",
                legit.accepted
            )
        };
        cells.push(
            Cell::new(mode, wins, summary)
                .fig("jump_frames", jump as f64)
                .fig("map_iterations", iterations as f64)
                .fig("cost_ratio", ratio)
                .fig("legit_after", after as f64)
                .fig("legit_accepted", legit.accepted as f64)
                .fig(
                    "beyond_budget_accepted",
                    f64::from(u8::from(beyond_accepted)),
                ),
        );
    }
    Ok(Row {
        id: "dos_far_ahead".into(),
        attack: "one frame far ahead (denial of service)".into(),
        how: format!("Sends one forged frame {jump} sequence numbers ahead of the newest, the chaos receivers' keystream seek budget per frame (max_sequence_jump): a chaos receiver iterates its keystream that far before unmasking (authenticated receivers check the tag first), and an accepted frame slides the replay window so the leader's own frames fall left of it until the stream starts over after {} refusals in a row. A frame 16 budgets ahead is also sent to a receiver in the same state (beyond_budget_accepted; chaos refuses it unseen). Succeeds when legitimate frames are refused afterwards. Cost ratios are wall-clock, from this run.", robosync_link::REJOIN_AFTER_REFUSALS),
        cells,
    })
}

// ---------------------------------------------------------------------------------------
// 5. Malleability in a closed loop
// ---------------------------------------------------------------------------------------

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
    let secret = cfg.secret(mode);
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
            let v = leader.heading.vector() * o.command.twist.linear_mps;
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
