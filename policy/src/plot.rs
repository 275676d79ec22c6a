//! A small PNG line chart for training curves (no plotting dependency): panels side by side,
//! each with its series in distinct colours, axes, and the y range printed at the top-left and
//! bottom-left corner in a built-in 3×5 digit font.

use std::path::Path;

use crate::PolicyError;

/// One line: its colour and `(x, y)` points.
#[derive(Clone, Debug)]
pub struct Series {
    /// RGB.
    pub color: [u8; 3],
    /// Points in data units.
    pub points: Vec<(f64, f64)>,
}

/// One panel.
#[derive(Clone, Debug, Default)]
pub struct Panel {
    /// The lines.
    pub series: Vec<Series>,
}

const W: usize = 420;
const H: usize = 300;
const PAD: usize = 28;

/// 3×5 glyphs of `0-9 . - e`, one row per 3-bit line.
fn glyph(c: char) -> Option<[u8; 5]> {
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
        '-' => [0, 0, 7, 0, 0],
        'e' => [0, 7, 7, 4, 7],
        _ => return None,
    })
}

struct Canvas {
    w: usize,
    px: Vec<u8>,
}

impl Canvas {
    fn set(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x < 0 || y < 0 || x as usize >= self.w || y as usize >= H {
            return;
        }
        let i = (y as usize * self.w + x as usize) * 3;
        self.px[i..i + 3].copy_from_slice(&c);
    }

    fn line(&mut self, (x0, y0): (i64, i64), (x1, y1): (i64, i64), c: [u8; 3]) {
        let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
        let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
        let (mut x, mut y, mut err) = (x0, y0, dx + dy);
        loop {
            self.set(x, y, c);
            self.set(x, y + 1, c);
            if x == x1 && y == y1 {
                break;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x += sx;
            }
            if e2 <= dx {
                err += dx;
                y += sy;
            }
        }
    }

    fn text(&mut self, x: i64, y: i64, s: &str) {
        for (k, ch) in s.chars().enumerate() {
            if let Some(g) = glyph(ch) {
                for (r, bits) in g.iter().enumerate() {
                    for b in 0..3 {
                        if bits >> (2 - b) & 1 == 1 {
                            for (ox, oy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                                self.set(
                                    x + k as i64 * 8 + b * 2 + ox,
                                    y + r as i64 * 2 + oy,
                                    [0; 3],
                                );
                            }
                        }
                    }
                }
            }
        }
    }
}

fn label(v: f64) -> String {
    if v.abs() >= 1000.0 || (v != 0.0 && v.abs() < 0.01) {
        format!("{v:.1e}")
    } else {
        format!("{v:.3}")
    }
}

/// Draws the panels side by side into a PNG at `path`.
pub fn write_png(path: &Path, panels: &[Panel]) -> Result<(), PolicyError> {
    let w = W * panels.len().max(1);
    let mut cv = Canvas {
        w,
        px: vec![255; w * H * 3],
    };
    for (pi, panel) in panels.iter().enumerate() {
        let ox = (pi * W) as i64;
        let pts = panel
            .series
            .iter()
            .flat_map(|s| s.points.iter())
            .filter(|p| p.0.is_finite() && p.1.is_finite());
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for &(x, y) in pts {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        if x0 > x1 {
            continue;
        }
        if x1 - x0 < 1e-12 {
            x1 = x0 + 1.0;
        }
        if y1 - y0 < 1e-12 {
            y1 = y0 + 1.0;
        }
        let (l, r, t, b) = (
            ox + PAD as i64 + 20,
            ox + (W - PAD) as i64,
            PAD as i64,
            (H - PAD) as i64,
        );
        cv.line((l, t), (l, b), [0; 3]);
        cv.line((l, b), (r, b), [0; 3]);
        cv.text(ox + 4, t - 16, &label(y1));
        cv.text(ox + 4, b + 8, &label(y0));
        let map = |(x, y): (f64, f64)| -> (i64, i64) {
            (
                l + ((x - x0) / (x1 - x0) * (r - l) as f64) as i64,
                b - ((y - y0) / (y1 - y0) * (b - t) as f64) as i64,
            )
        };
        for s in &panel.series {
            let mut prev: Option<(i64, i64)> = None;
            for &p in s
                .points
                .iter()
                .filter(|p| p.0.is_finite() && p.1.is_finite())
            {
                let q = map(p);
                if let Some(pq) = prev {
                    cv.line(pq, q, s.color);
                } else {
                    cv.set(q.0, q.1, s.color);
                }
                prev = Some(q);
            }
        }
    }
    encode(path, w, H, &cv.px)
}

/// Writes an RGB image (`px`: `w * h * 3` bytes) as a PNG, atomically.
fn encode(path: &Path, w: usize, h: usize, px: &[u8]) -> Result<(), PolicyError> {
    let io = |e: png::EncodingError| PolicyError::Io(format!("{}: {e}", path.display()));
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, w as u32, h as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header().map_err(io)?;
        wr.write_image_data(px).map_err(io)?;
    }
    crate::checkpoint::write_atomic(path, &bytes)
}

/// Draws the decoding (left) and encoding (right) matrices of `layout` like the paper's
/// figure: row = output token, column = input token; dark = masked, light = attended, green =
/// entries trajectory attention adds over causal attention, blue = a query's row; grey lines
/// separate segments.
pub fn write_mask_png(path: &Path, layout: &crate::mask::Layout) -> Result<(), PolicyError> {
    use crate::config::Attention;
    use crate::mask::TokenKind;
    let causal = crate::mask::Layout {
        attention: Attention::Causal,
        ..*layout
    };
    let mats = [
        (layout.decoding(), causal.decoding(), layout.tokens(true)),
        (layout.encoding(), causal.encoding(), layout.tokens(false)),
    ];
    let n_max = mats[0].0.n.max(1);
    let cell = (720 / n_max).clamp(2, 14);
    let gap = 16;
    let w = mats.iter().map(|m| m.0.n * cell).sum::<usize>() + 3 * gap;
    let h = n_max * cell + 2 * gap;
    let mut px = vec![255u8; w * h * 3];
    let mut put = |x: usize, y: usize, c: [u8; 3]| {
        if x < w && y < h {
            let i = (y * w + x) * 3;
            px[i..i + 3].copy_from_slice(&c);
        }
    };
    let mut ox = gap;
    for (m, c, toks) in &mats {
        let seg = |t: &crate::mask::Token| (t.kind, t.step);
        for (i, ti) in toks.iter().enumerate() {
            for j in 0..m.n {
                let colour = if !m.get(i, j) {
                    [55, 55, 65]
                } else if ti.kind == TokenKind::Query {
                    [140, 180, 235]
                } else if !c.get(i, j) {
                    [120, 200, 120]
                } else {
                    [235, 235, 235]
                };
                for dy in 0..cell {
                    for dx in 0..cell {
                        let edge = cell >= 4 && (dx == cell - 1 || dy == cell - 1);
                        put(
                            ox + j * cell + dx,
                            gap + i * cell + dy,
                            if edge { [200, 200, 200] } else { colour },
                        );
                    }
                }
            }
        }
        // Segment boundaries.
        for k in 1..m.n {
            if seg(&toks[k]) != seg(&toks[k - 1]) {
                for t in 0..m.n * cell {
                    put(ox + k * cell, gap + t, [120, 120, 120]);
                    put(ox + t, gap + k * cell, [120, 120, 120]);
                }
            }
        }
        ox += m.n * cell + gap;
    }
    encode(path, w, h, &px)
}
