//! `robosync.chaos`: the paper's hyperchaotic map (keystream, Lyapunov spectrum, key
//! sensitivity), as `robosync chaos …` computes them.

use crate::convert::py_to_toml;
use crate::ChaosKeyError;
use numpy::PyArray1;
use pyo3::exceptions::{PyOSError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};
use robosync_chaos::{
    key_sensitivity, load_key_toml, lyapunov_spectrum, mean_log_abs_det_jacobian, ChaosKey,
    Keystream, KEY_SENSITIVITY_MAX_ITERATIONS,
};
use std::path::PathBuf;

/// The most samples one `keystream` call returns (8 bytes each: 800 MB).
pub const MAX_KEYSTREAM_COUNT: usize = 100_000_000;

/// A key from Python: `None` (the paper key), a dict with the key file's fields (`b`, `c`,
/// `eta`, `coupling`, `x_a`, `x_b`, `masked`, `amplitude`), TOML text, or a key file's path.
pub fn key_of(key: Option<&Bound<'_, PyAny>>) -> PyResult<ChaosKey> {
    let Some(key) = key.filter(|k| !k.is_none()) else {
        return Ok(ChaosKey::paper());
    };
    let (text, origin) = if let Ok(d) = key.cast::<PyDict>() {
        let tree = py_to_toml(d.as_any(), "")?;
        let text = toml::to_string(&tree)
            .map_err(|e| PyValueError::new_err(format!("the key dict is not TOML: {e}")))?;
        (text, "the key dict".to_string())
    } else if let Ok(s) = key.cast::<PyString>() {
        let s = s.to_str()?;
        if s.contains('=') {
            (s.to_string(), "the key text".to_string())
        } else {
            read_key(PathBuf::from(s))?
        }
    } else if key.hasattr("__fspath__")? {
        read_key(key.extract()?)?
    } else {
        return Err(PyTypeError::new_err(format!(
            "key = {}: give None (the paper key), a dict of key fields, TOML text or a key file path",
            key.repr()?
        )));
    };
    load_key_toml(&text).map_err(|e| ChaosKeyError::new_err(format!("in {origin}: {e}")))
}

fn read_key(path: PathBuf) -> PyResult<(String, String)> {
    let text = std::fs::read_to_string(&path)
        .map_err(|e| PyOSError::new_err(format!("cannot read key file {}: {e}", path.display())))?;
    Ok((text, path.display().to_string()))
}

/// The keystream `s(0) … s(n−1)` of a key (dimensionless; the mask is `A·s(k)`), as float64.
#[pyfunction]
#[pyo3(signature = (n, key = None))]
pub fn keystream<'py>(
    py: Python<'py>,
    n: usize,
    key: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    if n > MAX_KEYSTREAM_COUNT {
        return Err(PyValueError::new_err(format!(
            "n = {n} is out of range: give 0 … {MAX_KEYSTREAM_COUNT} samples"
        )));
    }
    let key = key_of(key)?;
    let values = py.detach(|| -> Result<Vec<f64>, String> {
        let mut ks = Keystream::new(&key, 0);
        (0..n as u64)
            .map(|k| ks.sample(k).map_err(|e| e.to_string()))
            .collect()
    });
    let values = values.map_err(ChaosKeyError::new_err)?;
    Ok(PyArray1::from_vec(py, values))
}

/// The Lyapunov spectrum of the map (`robosync chaos lyapunov`): a dict with `exponents`
/// (λ1 ≥ … ≥ λ4, nats per iteration, float64 array), `sum`, `mean_log_abs_det_jacobian`,
/// `positive` (count of λ > 0), `iterations` and `transient`.
#[pyfunction]
#[pyo3(signature = (key = None, *, iterations = 100_000, transient = 1000))]
pub fn lyapunov<'py>(
    py: Python<'py>,
    key: Option<&Bound<'py, PyAny>>,
    iterations: usize,
    transient: usize,
) -> PyResult<Bound<'py, PyDict>> {
    if iterations == 0 {
        return Err(PyValueError::new_err(
            "iterations = 0: average over at least one iteration",
        ));
    }
    let key = key_of(key)?;
    let (exponents, det) = py.detach(|| {
        (
            lyapunov_spectrum(&key, iterations, transient),
            mean_log_abs_det_jacobian(&key, iterations, transient),
        )
    });
    if exponents.iter().any(|l| !l.is_finite()) {
        return Err(ChaosKeyError::new_err(format!(
            "the Lyapunov spectrum is not finite ({exponents:?}): the orbit left every bound \
             within {transient} + {iterations} iterations; check the key"
        )));
    }
    let d = PyDict::new(py);
    d.set_item("exponents", PyArray1::from_slice(py, &exponents))?;
    d.set_item("sum", exponents.iter().sum::<f64>())?;
    d.set_item("mean_log_abs_det_jacobian", det)?;
    d.set_item("positive", exponents.iter().filter(|&&l| l > 0.0).count())?;
    d.set_item("iterations", iterations)?;
    d.set_item("transient", transient)?;
    Ok(d)
}

/// Key sensitivity (`robosync chaos sensitivity`): the keystream of the key against the same
/// key with `x_a1(0)` one ulp up. A dict with `first_bit_difference` (iteration of the first
/// differing bit), `first_propagated_difference` (first k ≥ 1 that differs) and `horizon`
/// (first k with |Δs| > `threshold`, dimensionless), each `None` if not within
/// `max_iterations`.
#[pyfunction]
#[pyo3(signature = (key = None, *, threshold = 1e-3, max_iterations = KEY_SENSITIVITY_MAX_ITERATIONS))]
pub fn sensitivity<'py>(
    py: Python<'py>,
    key: Option<&Bound<'py, PyAny>>,
    threshold: f64,
    max_iterations: u64,
) -> PyResult<Bound<'py, PyDict>> {
    if !(threshold.is_finite() && threshold > 0.0) {
        return Err(PyValueError::new_err(format!(
            "threshold = {threshold}: give a positive number"
        )));
    }
    let key = key_of(key)?;
    let r = py.detach(|| key_sensitivity(&key, threshold, max_iterations));
    let d = PyDict::new(py);
    d.set_item("first_bit_difference", r.first_bit_difference)?;
    d.set_item("first_propagated_difference", r.first_propagated_difference)?;
    d.set_item("horizon", r.horizon)?;
    d.set_item("threshold", threshold)?;
    d.set_item("max_iterations", max_iterations)?;
    Ok(d)
}
