//! Text outside the canvas: every `<text>` of a figure's SVG measured with the embedded
//! font against the canvas, so a test can prove that no title, legend entry or label is cut.

use plotters::style::{FontDesc, FontFamily, FontStyle};

use crate::{font, PlotError};

/// One text of an SVG figure that reaches outside its canvas.
#[derive(Debug, Clone, PartialEq)]
pub struct Overflow {
    /// The text.
    pub text: String,
    /// Its horizontal extent, pixels.
    pub x: (f64, f64),
    /// Its vertical extent, pixels.
    pub y: (f64, f64),
    /// The canvas, pixels.
    pub canvas: (f64, f64),
}

fn attr(tag: &str, name: &str) -> Option<String> {
    let key = format!(" {name}=\"");
    let start = tag.find(&key)? + key.len();
    let len = tag[start..].find('"')?;
    Some(tag[start..start + len].to_string())
}

fn unescape(s: &str) -> String {
    s.replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&quot;", "\"")
        .replace("&apos;", "'")
        .replace("&amp;", "&")
}

/// The texts of `svg` (as this crate writes it) whose extent, measured with the embedded
/// font at their size, leaves the canvas. Empty: every text is inside.
pub fn text_outside_canvas(svg: &str) -> Result<Vec<Overflow>, PlotError> {
    font::ensure_registered()?;
    let num = |t: &str, n: &str| attr(t, n).and_then(|v| v.parse::<f64>().ok());
    let head = svg.find("<svg").map(|i| &svg[i..]).unwrap_or("");
    let canvas = (
        num(head, "width").unwrap_or(0.0),
        num(head, "height").unwrap_or(0.0),
    );
    let mut out = Vec::new();
    let mut rest = svg;
    while let Some(i) = rest.find("<text ") {
        rest = &rest[i..];
        let Some(close) = rest.find('>') else { break };
        let tag = &rest[..close];
        let Some(end) = rest.find("</text>") else {
            break;
        };
        let text = unescape(rest[close + 1..end].trim_matches('\n'));
        rest = &rest[end..];
        let (Some(x0), Some(y0), Some(size)) =
            (num(tag, "x"), num(tag, "y"), num(tag, "font-size"))
        else {
            continue;
        };
        // plotters writes the size divided by 1.24.
        let size = size * 1.24;
        let style = if tag.contains("font-weight=\"bold\"") {
            FontStyle::Bold
        } else {
            FontStyle::Normal
        };
        let (w, h) = FontDesc::new(FontFamily::Name(font::FAMILY), size, style)
            .box_size(&text)
            .map(|(w, h)| (f64::from(w), f64::from(h)))
            .unwrap_or((0.0, 0.0));
        let along = match attr(tag, "text-anchor").as_deref() {
            Some("middle") => (-w / 2.0, w / 2.0),
            Some("end") => (-w, 0.0),
            _ => (0.0, w),
        };
        let half = h / 2.0;
        let (x, y) = match attr(tag, "transform") {
            Some(t) if t.starts_with("rotate(270") => {
                ((x0 - half, x0 + half), (y0 - along.1, y0 - along.0))
            }
            Some(t) if t.starts_with("rotate(90") => {
                ((x0 - half, x0 + half), (y0 + along.0, y0 + along.1))
            }
            _ => ((x0 + along.0, x0 + along.1), (y0 - half, y0 + half)),
        };
        if x.0 < 0.0 || x.1 > canvas.0 || y.0 < 0.0 || y.1 > canvas.1 {
            out.push(Overflow { text, x, y, canvas });
        }
    }
    Ok(out)
}
