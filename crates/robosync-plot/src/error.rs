//! Errors of figure validation, rendering and saving.

use std::path::PathBuf;

/// Everything that can go wrong when a [`Figure`](crate::Figure) is rendered or saved.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlotError {
    /// The figure's pixel size is too small to draw anything.
    #[error(
        "figure size {width_px}x{height_px} px is too small: width_px and height_px must each be at least {min_px}"
    )]
    SizeTooSmall {
        /// Requested width.
        width_px: u32,
        /// Requested height.
        height_px: u32,
        /// Smallest accepted value for either side.
        min_px: u32,
    },
    /// `Figure::columns` is zero.
    #[error("figure `columns` is 0: use at least 1 column")]
    ZeroColumns,
    /// An explicit axis range is empty, reversed or not finite.
    #[error(
        "panel {panel:?}: {axis} = ({lo}, {hi}) is not a valid range: give finite values with lo < hi"
    )]
    InvalidRange {
        /// Title of the offending panel.
        panel: String,
        /// `"x_range"` or `"y_range"`.
        axis: &'static str,
        /// Lower bound given.
        lo: f64,
        /// Upper bound given.
        hi: f64,
    },
    /// A logarithmic y axis was given a range that reaches zero or below.
    #[error(
        "panel {panel:?}: log_y is set but y_range starts at {lo}: a log axis needs y_range with lo > 0"
    )]
    NonPositiveLogRange {
        /// Title of the offending panel.
        panel: String,
        /// Lower bound given.
        lo: f64,
    },
    /// `equal_aspect` and `log_y` were both requested.
    #[error(
        "panel {panel:?}: equal_aspect and log_y are both set: equal aspect needs two linear axes, unset one of them"
    )]
    EqualAspectWithLogY {
        /// Title of the offending panel.
        panel: String,
    },
    /// The stem passed to [`Figure::save`](crate::Figure::save) has no file name.
    #[error("save stem {stem:?} has no file name: pass a path like `out/figure` (the extensions are added)")]
    InvalidStem {
        /// The stem as given.
        stem: PathBuf,
    },
    /// The embedded font could not be registered with the renderer.
    #[error("the embedded DejaVu font could not be loaded by the renderer")]
    Font,
    /// The drawing backend reported an error.
    #[error("drawing failed: {0}")]
    Draw(String),
    /// PNG encoding failed.
    #[error("PNG encoding failed: {0}")]
    Encode(String),
    /// Writing or renaming a file failed.
    #[error("cannot write {path:?}: {source} (does the directory exist and is it writable?)")]
    Io {
        /// The file being written.
        path: PathBuf,
        /// Underlying I/O error.
        source: std::io::Error,
    },
}

impl PlotError {
    /// Wraps any drawing error (plotters' errors are generic over the backend) as text.
    pub(crate) fn draw(err: impl std::fmt::Display) -> Self {
        Self::Draw(err.to_string())
    }
}
