//! Text that fits its width: a title, a panel title, a legend entry or an axis description
//! that is too wide first shrinks (down to [`MIN_SHRINK`] of its size), then wraps at spaces
//! onto at most the lines it is given, and only then is shortened with "…".

use super::*;

/// The smallest share of its size a text is shrunk to before it wraps.
pub(super) const MIN_SHRINK: f64 = 0.8;

/// A text laid out for a width: its lines and the size they are drawn at.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Fitted {
    pub(super) lines: Vec<String>,
    pub(super) size: f64,
}

pub(super) fn width_at(text: &str, size: f64, style: FontStyle) -> u32 {
    text_width(
        &FontDesc::new(FontFamily::Name(font::FAMILY), size, style),
        text,
    )
}

/// Lays `text` out in at most `max_lines` lines no wider than `max_w` drawing pixels.
pub(super) fn fit(text: &str, size: f64, style: FontStyle, max_w: u32, max_lines: usize) -> Fitted {
    let w = width_at(text, size, style);
    if w <= max_w || text.is_empty() {
        return Fitted {
            lines: vec![text.to_string()],
            size,
        };
    }
    let shrunk = size * f64::from(max_w) / f64::from(w) * 0.99;
    if shrunk >= size * MIN_SHRINK {
        return Fitted {
            lines: vec![text.to_string()],
            size: shrunk,
        };
    }
    let size = size * MIN_SHRINK;
    let mut lines = wrap(text, size, style, max_w);
    if lines.len() > max_lines.max(1) {
        let rest = lines.split_off(max_lines.max(1) - 1).join(" ");
        lines.push(rest);
    }
    let lines = lines
        .into_iter()
        .map(|l| shorten(&l, size, style, max_w))
        .collect();
    Fitted { lines, size }
}

/// Greedy word wrap: each line as long as fits (a single word wider than `max_w` gets a
/// line of its own).
fn wrap(text: &str, size: f64, style: FontStyle, max_w: u32) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    let mut line = String::new();
    for word in text.split(' ').filter(|w| !w.is_empty()) {
        let candidate = if line.is_empty() {
            word.to_string()
        } else {
            format!("{line} {word}")
        };
        if line.is_empty() || width_at(&candidate, size, style) <= max_w {
            line = candidate;
        } else {
            lines.push(std::mem::replace(&mut line, word.to_string()));
        }
    }
    if !line.is_empty() {
        lines.push(line);
    }
    lines
}

/// `text`, or as much of its start as fits with "…" after it.
pub(super) fn shorten(text: &str, size: f64, style: FontStyle, max_w: u32) -> String {
    if width_at(text, size, style) <= max_w {
        return text.to_string();
    }
    let chars: Vec<char> = text.chars().collect();
    let (mut lo, mut hi) = (0usize, chars.len());
    // The longest prefix that fits, by bisection (widths grow with the prefix).
    while lo < hi {
        let mid = (lo + hi).div_ceil(2);
        let s: String = chars[..mid]
            .iter()
            .collect::<String>()
            .trim_end()
            .to_string()
            + "…";
        if width_at(&s, size, style) <= max_w {
            lo = mid;
        } else {
            hi = mid - 1;
        }
    }
    chars[..lo]
        .iter()
        .collect::<String>()
        .trim_end()
        .to_string()
        + "…"
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_text_shrinks_then_wraps_then_shortens() {
        font::ensure_registered().unwrap();
        let s = FontStyle::Normal;
        let text = "Trajectories in the x–y plane — scenario fleet10 (first 8 of 10 followers)";
        let full = width_at(text, 40.0, s);
        let f = fit(text, 40.0, s, full, 2);
        assert_eq!((f.lines.len(), f.size), (1, 40.0));
        let f = fit(text, 40.0, s, full * 9 / 10, 2);
        assert_eq!(f.lines, vec![text.to_string()]);
        assert!(f.size < 40.0 && f.size >= 40.0 * MIN_SHRINK);
        let f = fit(text, 40.0, s, full / 2, 2);
        assert_eq!(f.lines.len(), 2);
        assert_eq!(f.lines.join(" "), text);
        let f = fit(text, 40.0, s, full / 4, 2);
        assert_eq!(f.lines.len(), 2);
        assert!(f.lines[1].ends_with('…'), "{f:?}");
        for l in &f.lines {
            assert!(width_at(l, f.size, s) <= full / 4, "{l}");
        }
    }
}
