//! Known plaintext → state recovery.

use robosync_chaos::MaskVariant;
use robosync_link::Mode;

use super::{Bench, Cell, Row};
use crate::lab::{Capture, LabConfig, Truth, MODES};
use crate::recover::{
    decimal_parameter_grid, forecast, keystream_index, recover_state, samples_from_known,
    search_parameters, KnownSamples, Recovery,
};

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
    if mode == Mode::None {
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

/// Row: the same with b, c, η unknown: the attacker searches short decimals (docs/design.md §2's
/// bounded region) for parameters under which an exact state exists.
pub fn kpa_unknown_row(bench: &Bench, frames_hint: usize) -> Row {
    let grid = decimal_parameter_grid();
    let cfg = &bench.cfg;
    let mut cells = Vec::new();
    for &mode in &MODES {
        if mode == Mode::None {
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
