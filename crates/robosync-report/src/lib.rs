//! # robosync-report
//!
//! What robosync makes of a run for a person to read, above the engine:
//!
//! * [`run_folder`]: `summary.json`, `timeseries.csv` (through the `csv` crate) and the
//!   figures of a run folder, for simulated runs and for fleets of real nodes alike.
//! * [`run_files`]: what a run folder holds and each robot's colour (shared by the two below).
//! * [`run_page`]: the folder's `index.html`, a page that opens offline in any browser:
//!   the summary table, the figures and a playback of the robots with a time slider.
//! * [`safety_figure`]: with `[safety]`, the closest distance against time with the radius,
//!   and circles of half the radius around the closest pair in the paths figure.
//! * [`sweep`]: parameter grids run in parallel, their CSV and figures.
//! * [`preflight`]: `robosync check`, a short run checked against the model's assumptions,
//!   and its human report.
//! * [`graph_report`]: the coupling graph's structure, matrices, spectra and drawing.
//! * [`chaos`]: the chaos map's analysis reports (Lyapunov verdict, bifurcation diagram,
//!   key sensitivity) as text, JSON, CSV and figures.
#![deny(missing_docs)]

pub mod chaos;
pub mod graph_report;
pub mod preflight;
pub mod run_files;
pub mod run_folder;
pub mod run_page;
pub mod safety_figure;
pub mod sweep;
