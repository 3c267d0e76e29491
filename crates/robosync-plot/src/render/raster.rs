//! The bitmap: supersampled drawing averaged down, and the PNG encoding.

use super::*;

/// plotters' bitmap backend does not anti-alias lines; drawing at this factor and averaging
/// blocks of pixels does.
pub(super) const SUPERSAMPLING: u32 = 2;

/// Averages `factor × factor` blocks of an RGB image of `(w * factor) × (h * factor)` pixels.
pub(super) fn downsample(big: &[u8], w: u32, h: u32, factor: u32) -> Vec<u8> {
    let (w, h, f) = (w as usize, h as usize, factor as usize);
    let big_w = w * f;
    let mut out = vec![0u8; w * h * 3];
    let n = (f * f) as u32;
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let mut sum = 0u32;
                for dy in 0..f {
                    let row = (y * f + dy) * big_w;
                    for dx in 0..f {
                        sum += u32::from(big[(row + x * f + dx) * 3 + c]);
                    }
                }
                out[(y * w + x) * 3 + c] = ((sum + n / 2) / n) as u8;
            }
        }
    }
    out
}

/// Colours of an indexed PNG.
const PALETTE_SIZE: usize = 256;

/// An RGB image as palette indices: exact when it has at most [`PALETTE_SIZE`] colours;
/// otherwise the most used colours at 5 bits per channel (their mean colour) with every
/// other pixel mapped to the nearest of them. Figures are a few inks on white with their
/// anti-aliased edges, which such a palette holds without visible change; the SVG keeps
/// every detail.
pub(super) fn quantize(rgb: &[u8]) -> (Vec<u8>, Vec<u8>) {
    use std::collections::HashMap;
    let pixels = rgb.chunks_exact(3);
    let key = |p: &[u8]| (u32::from(p[0]) << 16) | (u32::from(p[1]) << 8) | u32::from(p[2]);
    let mut exact: HashMap<u32, u8> = HashMap::new();
    for p in pixels.clone() {
        let len = exact.len();
        if len > PALETTE_SIZE {
            break;
        }
        exact.entry(key(p)).or_insert(len as u8);
    }
    if exact.len() <= PALETTE_SIZE {
        let mut palette = vec![0u8; exact.len() * 3];
        for (&k, &i) in &exact {
            let i = usize::from(i) * 3;
            palette[i..i + 3].copy_from_slice(&[(k >> 16) as u8, (k >> 8) as u8, k as u8]);
        }
        let indices = pixels.map(|p| exact[&key(p)]).collect();
        return (palette, indices);
    }
    // Bins of 5 bits per channel: how many pixels fall in each, and its most frequent
    // exact colour (so that a pure ink stays exact).
    let mut histogram: HashMap<u32, u32> = HashMap::new();
    for p in pixels.clone() {
        *histogram.entry(key(p)).or_insert(0) += 1;
    }
    let bin_of =
        |k: u32| (((k >> 19) & 31) << 10 | ((k >> 11) & 31) << 5 | ((k >> 3) & 31)) as usize;
    let mut count = vec![0u32; 1 << 15];
    let mut best = vec![(0u32, 0u32); 1 << 15];
    for (&k, &n) in &histogram {
        let b = bin_of(k);
        count[b] += n;
        if (n, k) > best[b] {
            best[b] = (n, k);
        }
    }
    let mut used: Vec<usize> = (0..count.len()).filter(|&b| count[b] > 0).collect();
    used.sort_by(|&a, &b| count[b].cmp(&count[a]).then(a.cmp(&b)));
    used.truncate(PALETTE_SIZE);
    let colours: Vec<[u8; 3]> = used
        .iter()
        .map(|&b| {
            let k = best[b].1;
            [(k >> 16) as u8, (k >> 8) as u8, k as u8]
        })
        .collect();
    let bin = |p: &[u8]| bin_of(key(p));
    // Each bin's nearest palette colour, found once per bin.
    let mut nearest = vec![u16::MAX; 1 << 15];
    let indices = pixels
        .map(|p| {
            let b = bin(p);
            if nearest[b] == u16::MAX {
                let d = |c: &[u8; 3]| {
                    (0..3)
                        .map(|k| (i32::from(c[k]) - i32::from(p[k])).pow(2))
                        .sum::<i32>()
                };
                let best = (0..colours.len())
                    .min_by_key(|&i| d(&colours[i]))
                    .unwrap_or(0);
                nearest[b] = best as u16;
            }
            nearest[b] as u8
        })
        .collect();
    (colours.concat(), indices)
}

pub(super) fn encode_png(rgb: &[u8], width: u32, height: u32) -> Result<Vec<u8>, PlotError> {
    let (palette, indices) = quantize(rgb);
    let mut out = Vec::new();
    {
        let mut encoder = png::Encoder::new(&mut out, width, height);
        encoder.set_color(png::ColorType::Indexed);
        encoder.set_depth(png::BitDepth::Eight);
        encoder.set_palette(palette);
        encoder.set_compression(png::Compression::Best);
        encoder.set_filter(png::FilterType::NoFilter);
        // 144 dpi: the default size is meant to be shown at half its pixel size.
        encoder.set_pixel_dims(Some(png::PixelDimensions {
            xppu: 5669,
            yppu: 5669,
            unit: png::Unit::Meter,
        }));
        let mut writer = encoder
            .write_header()
            .map_err(|e| PlotError::Encode(e.to_string()))?;
        writer
            .write_image_data(&indices)
            .map_err(|e| PlotError::Encode(e.to_string()))?;
        writer
            .finish()
            .map_err(|e| PlotError::Encode(e.to_string()))?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn few_colours_are_kept_exactly_and_many_map_to_the_nearest() {
        let rgb = [255, 255, 255, 214, 39, 40, 255, 255, 255, 0, 0, 0];
        let (palette, idx) = quantize(&rgb);
        let back: Vec<u8> = idx
            .iter()
            .flat_map(|&i| palette[usize::from(i) * 3..usize::from(i) * 3 + 3].to_vec())
            .collect();
        assert_eq!(back, rgb);
        // A gradient of 4096 colours: each pixel gets the palette colour nearest to it, up
        // to the width of a 5-bit bin (8 per channel).
        let rgb: Vec<u8> = (0..4096u32)
            .flat_map(|i| {
                [
                    (i % 16 * 16) as u8,
                    (i / 16 % 16 * 16) as u8,
                    (i / 256 * 16) as u8,
                ]
            })
            .collect();
        let (palette, idx) = quantize(&rgb);
        assert!(palette.len() <= PALETTE_SIZE * 3);
        let dist = |c: &[u8], p: &[u8]| {
            f64::from(
                (0..3)
                    .map(|k| (i32::from(c[k]) - i32::from(p[k])).pow(2))
                    .sum::<i32>(),
            )
            .sqrt()
        };
        for (p, &i) in rgb.chunks_exact(3).zip(&idx) {
            let chosen = dist(&palette[usize::from(i) * 3..usize::from(i) * 3 + 3], p);
            let best = palette
                .chunks_exact(3)
                .map(|c| dist(c, p))
                .fold(f64::INFINITY, f64::min);
            assert!(
                chosen <= best + 8.0 * 3f64.sqrt(),
                "{p:?}: {chosen} vs {best}"
            );
        }
    }
}
