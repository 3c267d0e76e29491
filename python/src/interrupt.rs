//! Long work with the GIL released and Ctrl-C honoured.
//!
//! The work runs on a scoped thread while the calling (Python main) thread waits with the
//! GIL released, taking it back every 50 ms for `Python::check_signals`. A pending signal
//! (KeyboardInterrupt) sets the stop flag; the engine's progress callback sees it and unwinds
//! out of the engine with [`Interrupted`], which is caught here and the signal's exception
//! raised. Nothing of a stopped run is kept.

use pyo3::exceptions::{PyKeyboardInterrupt, PyRuntimeError};
use pyo3::prelude::*;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

/// Marker of a run stopped by Ctrl-C (unwound out of the engine's progress callback).
pub struct Interrupted;

/// How often the waiting thread looks for a signal.
const SIGNAL_POLL: Duration = Duration::from_millis(50);

/// Runs `work(stop)` off the GIL; returns its result, or the exception of a signal that
/// arrived meanwhile (the work is asked to stop through `stop`).
pub fn run_interruptible<T, F>(py: Python<'_>, work: F) -> PyResult<T>
where
    T: Send,
    F: FnOnce(&AtomicBool) -> T + Send,
{
    let stop = AtomicBool::new(false);
    let (result, signal) = py.detach(|| {
        std::thread::scope(|s| {
            let (tx, rx) = mpsc::channel();
            let stop = &stop;
            s.spawn(move || {
                let r = catch_unwind(AssertUnwindSafe(|| work(stop)));
                let _ = tx.send(r);
            });
            let mut signal: Option<PyErr> = None;
            loop {
                match rx.recv_timeout(SIGNAL_POLL) {
                    Ok(r) => return (Some(r), signal),
                    Err(mpsc::RecvTimeoutError::Timeout) => {
                        if signal.is_none() {
                            if let Err(e) = Python::attach(|py| py.check_signals()) {
                                stop.store(true, Ordering::Relaxed);
                                signal = Some(e);
                            }
                        }
                    }
                    Err(mpsc::RecvTimeoutError::Disconnected) => return (None, signal),
                }
            }
        })
    });
    if let Some(e) = signal {
        return Err(e);
    }
    match result {
        Some(Ok(v)) => Ok(v),
        Some(Err(payload)) if payload.is::<Interrupted>() => {
            Err(PyKeyboardInterrupt::new_err("the run was stopped"))
        }
        Some(Err(payload)) => {
            let msg = payload
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown panic".into());
            Err(PyRuntimeError::new_err(format!(
                "the robosync engine failed: {msg} (a bug: please report it)"
            )))
        }
        None => Err(PyRuntimeError::new_err(
            "the robosync engine's thread ended without a result",
        )),
    }
}
