//! Publication-quality figures (PNG + SVG) for robosync.
//!
//! # Concept
//!
//! A [`Figure`] is plain data: a title, a grid of [`Panel`]s and a pixel size. A panel holds
//! [`Series`] (polylines or markers in data coordinates) and [`Annotation`]s (text, arrows and
//! circles, enough to draw a directed graph). Nothing in the public API mentions `plotters`:
//! callers build values, and [`Figure::save`] turns them into `stem.png` and `stem.svg`.
//!
//! # Design choices
//!
//! * **No system dependencies.** Text is drawn with an embedded DejaVu Sans (see
//!   `assets/LICENSE-DejaVu.txt`) through plotters' pure-Rust `ab_glyph` renderer, registered
//!   once per process. PNG encoding uses the pure-Rust `png` crate. No fontconfig, no freetype.
//! * **Render to memory, then write atomically.** Both files are rendered into buffers, written
//!   to a temporary file in the destination directory and renamed into place, so a reader never
//!   sees a half-written figure and a failed save leaves no stray files.
//! * **Large data is decimated, not refused.** Each continuous run of a series is reduced to at
//!   most [`MAX_POINTS_PER_SERIES`] points by a bucketed min/max filter that keeps, per bucket,
//!   the points holding the extreme x and y values, so peaks and the endpoints survive.
//! * **Bad values break the line, never the program.** NaN and ±inf points (and non-positive
//!   values on a logarithmic axis) are gaps. An empty panel draws an empty axis saying "no data".
//! * **PNG at about twice screen resolution** (1600 × 1000 by default), fonts and line widths
//!   scaled with the figure, so text stays crisp when the image is shrunk into a paper. The
//!   bitmap is drawn at twice that size and averaged down, because plotters' bitmap backend
//!   does not anti-alias lines.
//! * **The legend goes where the data is not.** Candidate boxes (corners, top/bottom middle,
//!   inner positions; one to n columns) are scored by how many curve pixels they would cover;
//!   if every one covers data and the panel is tall enough, the y range gets headroom above
//!   the data for a one-row legend. The box is outlined with a translucent white background.
//!
//! # Example
//!
//! ```no_run
//! use robosync_plot::{palette, Figure, Panel, Series};
//!
//! let t: Vec<f64> = (0..500).map(|i| f64::from(i) * 0.1).collect();
//! let leader: Vec<(f64, f64)> = t.iter().map(|&t| (t, (0.2 * t).sin())).collect();
//! let figure = Figure::new("Leader x")
//!     .with_panel(
//!         Panel::new("x vs time", "t [s]", "x [m]")
//!             .with_series(Series::line("leader", leader, palette::LEADER)),
//!     );
//! let saved = figure.save(std::path::Path::new("/tmp/leader_x"))?;
//! println!("{} {}", saved.png.display(), saved.svg.display());
//! # Ok::<(), robosync_plot::PlotError>(())
//! ```
#![deny(missing_docs)]

mod decimate;
mod error;
mod font;
mod legend;
mod model;
mod overflow;
pub mod palette;
mod render;
mod save;
mod scale;

pub use decimate::{decimate_min_max, MAX_POINTS_PER_SERIES};
pub use error::PlotError;
pub use model::{Annotation, Figure, Panel, Rgb, Series, Style};
pub use overflow::{text_outside_canvas, Overflow};
pub use save::SavedFigure;
