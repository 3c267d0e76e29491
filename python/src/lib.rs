//! # robosync-python: the native module `robosync._robosync`
//!
//! PyO3 bindings over the workspace crates: the simulation engine and its sweep
//! (`robosync-sim`, [`run`]), the chaotic map ([`chaos`]) and the link's frames ([`link`]).
//! The Python package `robosync` (python/robosync/) re-exports them with docstrings and type
//! stubs. Long computations release the GIL; a run or sweep stops on Ctrl-C
//! ([`interrupt`]). Every user error is a Python exception carrying the CLI's message, which
//! names the field, the value and the fix.

use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyValueError};
use pyo3::prelude::*;

pub mod chaos;
pub mod convert;
pub mod interrupt;
pub mod link;
pub mod run;

create_exception!(
    robosync,
    ScenarioError,
    PyValueError,
    "A scenario that cannot run: the message names the field, the value and the fix; `fields` lists (field, value, allowed)."
);
create_exception!(
    robosync,
    SweepError,
    PyValueError,
    "A sweep that cannot be planned or run (the point's parameters and the field at fault)."
);
create_exception!(
    robosync,
    ChaosKeyError,
    PyValueError,
    "A chaotic key that is refused (the field, the value and the fix)."
);
create_exception!(
    robosync,
    LinkError,
    PyValueError,
    "A link that cannot be built, or a frame that cannot be sealed."
);
create_exception!(
    robosync,
    FrameRefused,
    PyException,
    "A frame the receiver refused; `reason` is the countable reason (replay, authentication, ...)."
);

#[pymodule]
fn _robosync(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("ScenarioError", py.get_type::<ScenarioError>())?;
    m.add("SweepError", py.get_type::<SweepError>())?;
    m.add("ChaosKeyError", py.get_type::<ChaosKeyError>())?;
    m.add("LinkError", py.get_type::<LinkError>())?;
    m.add("FrameRefused", py.get_type::<FrameRefused>())?;
    m.add("MODES", link::MODES.to_vec())?;
    m.add_class::<run::Run>()?;
    m.add_function(wrap_pyfunction!(run::run, m)?)?;
    m.add_function(wrap_pyfunction!(run::sweep, m)?)?;
    m.add_function(wrap_pyfunction!(chaos::keystream, m)?)?;
    m.add_function(wrap_pyfunction!(chaos::lyapunov, m)?)?;
    m.add_function(wrap_pyfunction!(chaos::sensitivity, m)?)?;
    m.add_class::<link::Sender>()?;
    m.add_class::<link::Receiver>()?;
    Ok(())
}
