//! Atomic writing of the rendered files.

use std::ffi::OsString;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::{Figure, PlotError};

/// The files written by [`Figure::save`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SavedFigure {
    /// Path of the PNG image.
    pub png: PathBuf,
    /// Path of the SVG image.
    pub svg: PathBuf,
}

impl Figure {
    /// Writes `stem.png` and `stem.svg` (the extensions are appended to `stem`).
    ///
    /// Both images are rendered before anything is written; each file is written to a
    /// temporary file in the same directory and renamed into place, so an existing figure is
    /// replaced whole or not at all.
    pub fn save(&self, stem: &Path) -> Result<SavedFigure, PlotError> {
        save(self, stem)
    }
}

/// Distinguishes temporary files of concurrent saves within one process.
static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

pub(crate) fn save(figure: &Figure, stem: &Path) -> Result<SavedFigure, PlotError> {
    if stem.file_name().is_none() {
        return Err(PlotError::InvalidStem {
            stem: stem.to_path_buf(),
        });
    }
    // Render both before touching the file system: a drawing error writes nothing.
    let png = figure.render_png()?;
    let svg = figure.render_svg()?;
    let png_path = with_suffix(stem, ".png");
    let svg_path = with_suffix(stem, ".svg");
    write_atomic(&png_path, &png)?;
    write_atomic(&svg_path, svg.as_bytes())?;
    Ok(SavedFigure {
        png: png_path,
        svg: svg_path,
    })
}

/// `stem` + `suffix`, keeping any dots already in the stem (`run.v2` → `run.v2.png`).
fn with_suffix(stem: &Path, suffix: &str) -> PathBuf {
    let mut s: OsString = stem.as_os_str().to_owned();
    s.push(suffix);
    PathBuf::from(s)
}

/// Writes `bytes` to a hidden temporary file beside `path`, syncs it and renames it over
/// `path`. On failure the temporary file is removed.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), PlotError> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path.file_name().map(OsString::from).unwrap_or_default();
    let mut temp_name = OsString::from(".");
    temp_name.push(&name);
    temp_name.push(format!(
        ".{}.{}.tmp",
        std::process::id(),
        TEMP_COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let temp = dir.join(temp_name);
    let io_err = |p: &Path| {
        let p = p.to_path_buf();
        move |source| PlotError::Io { path: p, source }
    };
    let result = (|| {
        let mut file = fs::File::create(&temp).map_err(io_err(path))?;
        file.write_all(bytes).map_err(io_err(path))?;
        file.sync_all().map_err(io_err(path))?;
        drop(file);
        fs::rename(&temp, path).map_err(io_err(path))
    })();
    if result.is_err() {
        // Best effort: the temp file may not even exist.
        let _ = fs::remove_file(&temp);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn suffix_is_appended_not_substituted() {
        assert_eq!(
            with_suffix(Path::new("out/run.v2"), ".png"),
            PathBuf::from("out/run.v2.png")
        );
    }
}
