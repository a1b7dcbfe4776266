//! The operator's HUD: a few lines of text (fps, particles, phase timings, pattern, the
//! latest error) rasterised on the CPU with an 8×8 bitmap font into an overlay image that
//! the tone-map pass lays over the frame. Toggled with H in the window.

use font8x8::BASIC_UNICODE;

/// Pixel scale of the 8×8 glyphs, line height in glyph pixels.
const LINE: u32 = 10;

/// Draws `lines` into `rgba` (width × height RGBA8, transparent where there is no text):
/// white glyphs on a translucent dark box, top-left, `scale` screen pixels per font pixel.
/// Characters outside ASCII are drawn as '?'; text past the edge is cut.
pub fn rasterize(lines: &[String], width: u32, height: u32, scale: u32, rgba: &mut Vec<u8>) {
    rgba.clear();
    rgba.resize((width * height * 4) as usize, 0);
    let scale = scale.max(1);
    let cols = lines.iter().map(|l| l.chars().count()).max().unwrap_or(0) as u32;
    let box_w = ((cols * 8 + 8) * scale).min(width);
    let box_h = ((lines.len() as u32 * LINE + 6) * scale).min(height);
    for y in 0..box_h {
        for x in 0..box_w {
            let i = ((y * width + x) * 4) as usize;
            rgba[i..i + 4].copy_from_slice(&[0, 0, 0, 150]);
        }
    }
    for (row, line) in lines.iter().enumerate() {
        for (col, ch) in line.chars().enumerate() {
            let code = if ch.is_ascii() {
                ch as usize
            } else {
                '?' as usize
            };
            let glyph = BASIC_UNICODE[code].1;
            for (gy, bits) in glyph.iter().enumerate() {
                for gx in 0..8u32 {
                    if bits & (1 << gx) == 0 {
                        continue;
                    }
                    let x0 = (4 + col as u32 * 8 + gx) * scale;
                    let y0 = (4 + row as u32 * LINE + gy as u32) * scale;
                    for dy in 0..scale {
                        for dx in 0..scale {
                            let (x, y) = (x0 + dx, y0 + dy);
                            if x < width && y < height {
                                let i = ((y * width + x) * 4) as usize;
                                rgba[i..i + 4].copy_from_slice(&[230, 240, 255, 255]);
                            }
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_is_drawn_where_it_should_be() {
        let mut px = Vec::new();
        rasterize(&["HI".to_string()], 64, 32, 1, &mut px);
        let at = |x: u32, y: u32| px[((y * 64 + x) * 4 + 3) as usize];
        // 'H' has its left stem in glyph column 0 or 1 from row 0; the box is translucent.
        let glyph_on = (4..12).any(|x| (4..12).any(|y| at(x, y) == 255));
        assert!(glyph_on, "glyph pixels drawn");
        assert_eq!(at(2, 2), 150, "translucent box around the text");
        assert_eq!(at(60, 30), 0, "transparent beyond the box");
        // Non-ASCII does not panic; text past the edge is cut.
        rasterize(&["ρ0 ".repeat(40)], 16, 8, 3, &mut px);
        assert_eq!(px.len(), 16 * 8 * 4);
    }
}
