//! Differential leak: differences of one frame's values.

use robosync_chaos::MaskVariant;
use robosync_link::Mode;

use super::{meters, usable_values, Bench, Cell, Row};
use crate::lab::{capture, MODES};
use crate::LabError;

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
        let mut cell = if mode == Mode::None {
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
            let cap2 = capture(&other, &other.secret(Mode::Chaos)?, &bench.truth)?;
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
