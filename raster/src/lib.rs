//! Text on RGB images with no font dependency: a 3×5 pixel font (digits, capitals, and
//! `. , : ; - + = _ % / ( ) [ ] # ' !`; lower case draws as capitals, except `e`, which keeps
//! its own glyph for exponents such as `1.0e-3`), scaled by a whole factor, and filled
//! rectangles behind it. Used by the training-curve and bar charts (`astra-policy`'s `plot`)
//! and the overlays of episode GIFs (`astra-scenarios`' `gallery`).
//!
//! ```
//! use astra_raster::{Image, text_width};
//! let mut rgb = vec![255u8; 3 * 40 * 12];
//! let mut image = Image::new(&mut rgb, 40, 12).expect("40 x 12 RGB");
//! image.text(1, 1, "D3 OK", 2, [0, 0, 0]);
//! assert_eq!(text_width("D3 OK", 2), 40);
//! assert_eq!(image.pixel(1, 1), Some([0, 0, 0])); // the top-left of the D
//! ```

/// Glyph width (px at scale 1).
pub const GLYPH_W: usize = 3;
/// Glyph height (px at scale 1).
pub const GLYPH_H: usize = 5;

/// The 3×5 glyph of `c`, one row per 3-bit line (bit 2 the left column); `None` for a
/// character the font lacks (drawn as a space).
pub fn glyph(c: char) -> Option<[u8; 5]> {
    Some(match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        ',' => [0, 0, 0, 2, 4],
        ':' => [0, 2, 0, 2, 0],
        ';' => [0, 2, 0, 2, 4],
        '-' => [0, 0, 7, 0, 0],
        '+' => [0, 2, 7, 2, 0],
        '=' => [0, 7, 0, 7, 0],
        'e' => [0, 7, 7, 4, 7],
        '_' => [0, 0, 0, 0, 7],
        '%' => [5, 1, 2, 4, 5],
        '/' => [1, 1, 2, 4, 4],
        '(' => [1, 2, 2, 2, 1],
        ')' => [4, 2, 2, 2, 4],
        '[' => [3, 2, 2, 2, 3],
        ']' => [6, 2, 2, 2, 6],
        '#' => [5, 7, 5, 7, 5],
        '\'' => [2, 2, 0, 0, 0],
        '!' => [2, 2, 2, 0, 2],
        'A' => [2, 5, 7, 5, 5],
        'B' => [6, 5, 6, 5, 6],
        'C' => [3, 4, 4, 4, 3],
        'D' => [6, 5, 5, 5, 6],
        'E' => [7, 4, 6, 4, 7],
        'F' => [7, 4, 6, 4, 4],
        'G' => [3, 4, 5, 5, 3],
        'H' => [5, 5, 7, 5, 5],
        'I' => [7, 2, 2, 2, 7],
        'J' => [1, 1, 1, 5, 2],
        'K' => [5, 5, 6, 5, 5],
        'L' => [4, 4, 4, 4, 7],
        'M' => [5, 7, 7, 5, 5],
        'N' => [6, 5, 5, 5, 5],
        'O' => [2, 5, 5, 5, 2],
        'P' => [6, 5, 6, 4, 4],
        'Q' => [2, 5, 5, 6, 3],
        'R' => [6, 5, 6, 5, 5],
        'S' => [3, 4, 2, 1, 6],
        'T' => [7, 2, 2, 2, 2],
        'U' => [5, 5, 5, 5, 7],
        'V' => [5, 5, 5, 5, 2],
        'W' => [5, 5, 7, 7, 5],
        'X' => [5, 5, 2, 5, 5],
        'Y' => [5, 5, 2, 2, 2],
        'Z' => [7, 1, 2, 4, 7],
        _ => return None,
    })
}

/// The glyph [`Image::text`] draws for `c`: its own, else its capital's.
fn drawn(c: char) -> Option<[u8; 5]> {
    glyph(c).or_else(|| glyph(c.to_ascii_uppercase()))
}

/// The width (px) of `text` at `scale`: one glyph and one column of space per character.
pub fn text_width(text: &str, scale: usize) -> usize {
    text.chars().count() * (GLYPH_W + 1) * scale
}

/// A row-major RGB buffer to draw on (3 bytes per pixel); drawing past its edges is clipped.
pub struct Image<'a> {
    rgb: &'a mut [u8],
    width: usize,
    height: usize,
}

impl<'a> Image<'a> {
    /// `rgb` as a `width` × `height` image; `None` when its length is not `3 · width · height`.
    pub fn new(rgb: &'a mut [u8], width: usize, height: usize) -> Option<Self> {
        (rgb.len() == 3 * width * height).then_some(Self { rgb, width, height })
    }

    /// Width (px).
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height (px).
    pub fn height(&self) -> usize {
        self.height
    }

    /// The colour at (`x`, `y`), `None` outside.
    pub fn pixel(&self, x: usize, y: usize) -> Option<[u8; 3]> {
        (x < self.width && y < self.height).then(|| {
            let i = 3 * (y * self.width + x);
            [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
        })
    }

    /// Sets (`x`, `y`) to `color` when inside.
    pub fn set(&mut self, x: i64, y: i64, color: [u8; 3]) {
        if x < 0 || y < 0 || x as usize >= self.width || y as usize >= self.height {
            return;
        }
        let i = 3 * (y as usize * self.width + x as usize);
        self.rgb[i..i + 3].copy_from_slice(&color);
    }

    /// Fills the `w` × `h` rectangle whose top-left corner is (`x`, `y`).
    pub fn fill(&mut self, x: i64, y: i64, w: usize, h: usize, color: [u8; 3]) {
        for yy in y..y + h as i64 {
            for xx in x..x + w as i64 {
                self.set(xx, yy, color);
            }
        }
    }

    /// Draws `text` with its top-left corner at (`x`, `y`), each font pixel a `scale` ×
    /// `scale` square.
    pub fn text(&mut self, x: i64, y: i64, text: &str, scale: usize, color: [u8; 3]) {
        let s = scale.max(1) as i64;
        let advance = (GLYPH_W as i64 + 1) * s;
        for (k, ch) in text.chars().enumerate() {
            let Some(g) = drawn(ch) else {
                continue;
            };
            for (r, bits) in g.iter().enumerate() {
                for b in 0..GLYPH_W as i64 {
                    if bits >> (GLYPH_W as i64 - 1 - b) & 1 == 1 {
                        let (px, py) = (x + k as i64 * advance + b * s, y + r as i64 * s);
                        for oy in 0..s {
                            for ox in 0..s {
                                self.set(px + ox, py + oy, color);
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

    /// The drawn pixels of a glyph are exactly its bits, scaled, and nothing else is touched.
    #[test]
    fn text_draws_exactly_the_glyph_bits() {
        let (w, h) = (20, 12);
        let mut rgb = vec![255u8; 3 * w * h];
        let mut image = Image::new(&mut rgb, w, h).expect("size");
        image.text(2, 1, "7", 2, [0, 0, 0]);
        let g = glyph('7').expect("a glyph");
        for y in 0..h {
            for x in 0..w {
                let inside = (2..8).contains(&x) && (1..11).contains(&y);
                let on = inside && {
                    let (col, row) = ((x - 2) / 2, (y - 1) / 2);
                    g[row] >> (2 - col) & 1 == 1
                };
                let expected = if on { [0, 0, 0] } else { [255, 255, 255] };
                assert_eq!(image.pixel(x, y), Some(expected), "({x}, {y})");
            }
        }
    }

    #[test]
    fn lower_case_draws_as_capitals_except_e_and_unknown_characters_as_space() {
        let draw = |s: &str| {
            let mut rgb = vec![0u8; 3 * 16 * 5];
            Image::new(&mut rgb, 16, 5)
                .expect("size")
                .text(0, 0, s, 1, [9, 9, 9]);
            rgb
        };
        assert_eq!(draw("ab"), draw("AB"));
        assert_ne!(draw("e"), draw("E"));
        assert_eq!(draw("a\u{263a}b"), draw("a b"));
        assert_eq!(draw(" "), vec![0u8; 3 * 16 * 5]);
    }

    #[test]
    fn drawing_is_clipped_and_sizes_are_checked() {
        let mut rgb = vec![0u8; 3 * 4 * 4];
        assert!(Image::new(&mut rgb[..47], 4, 4).is_none());
        let mut image = Image::new(&mut rgb, 4, 4).expect("size");
        image.text(-3, -2, "88888", 3, [1, 2, 3]);
        image.fill(2, 2, 100, 100, [7, 7, 7]);
        assert_eq!(image.pixel(3, 3), Some([7, 7, 7]));
        assert_eq!(image.pixel(4, 0), None);
        assert_eq!(text_width("abc", 2), 24);
    }
}
