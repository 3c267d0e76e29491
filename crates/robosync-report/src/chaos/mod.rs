//! The chaos map's analysis reports, as `robosync chaos …` prints and draws them: the
//! Lyapunov spectrum with its verdict, the bifurcation diagram (CSV, figure, text) and the
//! key sensitivity. The computations are `robosync-chaos`'s; this is what a person reads.

pub mod bifurcation;
pub mod lyapunov;
pub mod sensitivity;

/// A request the analysis cannot run, in words that name the flag to change.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct ChaosReportError(pub String);
