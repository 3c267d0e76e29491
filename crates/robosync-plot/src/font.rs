//! The embedded font, registered with plotters' `ab_glyph` renderer exactly once.

use std::sync::OnceLock;

use plotters::style::FontStyle;

use crate::PlotError;

/// Family name under which the embedded font is registered.
///
/// plotters writes the family name verbatim into the SVG `font-family` attribute, so the name is
/// also a CSS font list: viewers without DejaVu Sans fall back to their sans-serif font.
pub(crate) const FAMILY: &str = "DejaVu Sans, sans-serif";

static REGULAR: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static BOLD: &[u8] = include_bytes!("../assets/DejaVuSans-Bold.ttf");

static REGISTERED: OnceLock<bool> = OnceLock::new();

/// Registers the embedded fonts on first call; later calls only return the first outcome.
pub(crate) fn ensure_registered() -> Result<(), PlotError> {
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FAMILY, FontStyle::Normal, REGULAR).is_ok()
            && plotters::style::register_font(FAMILY, FontStyle::Bold, BOLD).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(PlotError::Font)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registration_is_idempotent() {
        ensure_registered().unwrap();
        ensure_registered().unwrap();
    }
}
