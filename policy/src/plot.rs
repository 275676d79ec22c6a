//! Small PNG charts with no plotting dependency: line charts for training curves (panels side
//! by side, each with its series in distinct colours, axes, and the y range printed at the
//! top-left and bottom-left corner) and grouped bar charts with interval whiskers for
//! evaluation results ([`write_bars`]), labelled in the 3×5 font of `astra-raster`.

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

/// Width of one character of [`Canvas::text`] (px).
const CHAR_W: i64 = (astra_raster::GLYPH_W as i64 + 1) * 2;

struct Canvas {
    w: usize,
    h: usize,
    px: Vec<u8>,
}

impl Canvas {
    /// The pixels as an `astra_raster` image (`None` only if `px` is not `3 · w · h` long).
    fn image(&mut self) -> Option<astra_raster::Image<'_>> {
        astra_raster::Image::new(&mut self.px, self.w, self.h)
    }

    fn set(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if let Some(mut image) = self.image() {
            image.set(x, y, c);
        }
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
        if let Some(mut image) = self.image() {
            image.text(x, y, s, 2, [0; 3]);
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
        h: H,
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

impl Canvas {
    /// Fills the rectangle between the corners (`x0`, `y0`) and (`x1`, `y1`), both included.
    fn rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: [u8; 3]) {
        let (w, h) = ((x1 - x0).unsigned_abs() + 1, (y1 - y0).unsigned_abs() + 1);
        if let Some(mut image) = self.image() {
            image.fill(x0.min(x1), y0.min(y1), w as usize, h as usize, c);
        }
    }
}

/// A grouped bar chart: for each group (a split) one bar per series (a result), its height a
/// percentage, with a whisker over its interval.
#[derive(Clone, Debug, Default)]
pub struct Bars {
    /// The groups' labels, left to right.
    pub groups: Vec<String>,
    /// The series (one bar in each group).
    pub series: Vec<BarSeries>,
}

/// One series of [`Bars`]: its label and, per group, its bar (`None`: none).
#[derive(Clone, Debug, Default)]
pub struct BarSeries {
    /// The legend's label.
    pub label: String,
    /// Per group.
    pub bars: Vec<Option<Bar>>,
}

/// A bar: its value and the interval of its whisker, in percent.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bar {
    /// Its height.
    pub value: f64,
    /// The whisker's bottom.
    pub lo: f64,
    /// The whisker's top.
    pub hi: f64,
}

/// Colours of the bars, one per series (repeating).
const PALETTE: [[u8; 3]; 8] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
];

/// Draws `bars` into a PNG at `path`: a y axis from 0 to 100 % with gridlines every 20, the
/// groups along x with their labels (capitals) under them, a bar per series with its interval
/// as a whisker, and a legend of the series' colours above. The picture is the same for the
/// same input.
pub fn write_bars(path: &Path, bars: &Bars) -> Result<(), PolicyError> {
    let series = bars.series.len().max(1) as i64;
    let longest = bars
        .groups
        .iter()
        .map(|g| g.chars().count())
        .max()
        .unwrap_or(1) as i64;
    let bar = 10i64;
    let group_w = (series * bar + 12).max((longest + 1) * CHAR_W);
    let (left, top) = (48i64, 24 + 16 * bars.series.len() as i64);
    let plot_h = 240i64;
    let w = (left + group_w * bars.groups.len().max(1) as i64 + 16) as usize;
    let h = (top + plot_h + 40) as usize;
    let mut cv = Canvas {
        w,
        h,
        px: vec![255; w * h * 3],
    };
    let bottom = top + plot_h;
    let y_of = |v: f64| bottom - (v.clamp(0.0, 100.0) / 100.0 * plot_h as f64).round() as i64;
    for g in (0..=100).step_by(20) {
        let y = y_of(g as f64);
        let shade = if g == 0 { [0; 3] } else { [225; 3] };
        cv.rect(left, y, w as i64 - 8, y, shade);
        cv.text(
            left - 8 - CHAR_W * g.to_string().len() as i64,
            y - 4,
            &g.to_string(),
        );
    }
    cv.rect(left, top, left, bottom, [0; 3]);
    for (k, BarSeries { label: name, .. }) in bars.series.iter().enumerate() {
        let y = 8 + 16 * k as i64;
        let c = PALETTE[k % PALETTE.len()];
        cv.rect(left, y, left + 10, y + 10, c);
        cv.text(left + 16, y + 1, &name.to_uppercase());
    }
    for (gi, label) in bars.groups.iter().enumerate() {
        let x0 = left + 8 + gi as i64 * group_w;
        for (k, s) in bars.series.iter().enumerate() {
            let Some(Some(Bar { value: v, lo, hi })) = s.bars.get(gi) else {
                continue;
            };
            let c = PALETTE[k % PALETTE.len()];
            let (bx0, bx1) = (x0 + k as i64 * bar, x0 + k as i64 * bar + bar - 3);
            if *v > 0.0 {
                cv.rect(bx0, y_of(*v), bx1, bottom - 1, c);
            }
            let mid = (bx0 + bx1) / 2;
            let (ylo, yhi) = (y_of(*lo), y_of(*hi));
            cv.rect(mid, yhi, mid, ylo, [0; 3]);
            cv.rect(mid - 2, yhi, mid + 2, yhi, [0; 3]);
            cv.rect(mid - 2, ylo, mid + 2, ylo, [0; 3]);
        }
        cv.text(x0, bottom + 10, &label.to_uppercase());
    }
    encode(path, w, h, &cv.px)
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

#[cfg(test)]
mod tests {
    use super::*;

    fn decode(path: &Path) -> (usize, usize, Vec<u8>) {
        let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size().unwrap()];
        let info = r.next_frame(&mut buf).unwrap();
        (info.width as usize, info.height as usize, buf)
    }

    fn bar(value: f64, lo: f64, hi: f64) -> Bar {
        Bar { value, lo, hi }
    }

    fn series(label: &str, bars: Vec<Option<Bar>>) -> BarSeries {
        BarSeries {
            label: label.into(),
            bars,
        }
    }

    /// Each bar fills its group's slot up to its value, in its series' colour, and stops there;
    /// a bar of 0 draws nothing but its whisker.
    #[test]
    fn bars_stand_as_high_as_their_values() {
        let path = std::env::temp_dir().join(format!("astra-bars-{}.png", std::process::id()));
        let bars = Bars {
            groups: vec!["seen_0".into(), "unseen_all".into()],
            series: vec![
                series(
                    "a",
                    vec![Some(bar(50.0, 40.0, 60.0)), Some(bar(0.0, 0.0, 5.0))],
                ),
                series("b", vec![Some(bar(90.0, 85.0, 95.0)), None]),
            ],
        };
        write_bars(&path, &bars).unwrap();
        let (w, h, px) = decode(&path);
        let at = |x: i64, y: i64| {
            let i = (y as usize * w + x as usize) * 3;
            [px[i], px[i + 1], px[i + 2]]
        };
        // The layout of write_bars: 2 series of 10 px bars, the plot 240 px high under a
        // legend of 2 lines.
        let (left, top, plot_h) = (48i64, 24 + 32, 240i64);
        let bottom = top + plot_h;
        let group_w = (2 * 10 + 12).max(11 * CHAR_W);
        assert_eq!((w as i64, h as i64), (left + 2 * group_w + 16, bottom + 40));
        let y = |v: f64| bottom - (v / 100.0 * plot_h as f64).round() as i64;
        let x0 = left + 8;
        // Series a, group 0: up to 50 %, not above (x off the whisker in the middle).
        assert_eq!(at(x0 + 1, y(25.0)), PALETTE[0]);
        assert_eq!(at(x0 + 1, y(50.0) + 1), PALETTE[0]);
        assert_eq!(at(x0 + 1, y(55.0)), [255; 3]);
        // Series b, group 0: up to 90 %.
        assert_eq!(at(x0 + 10 + 1, y(88.0)), PALETTE[1]);
        assert_eq!(at(x0 + 10 + 1, y(92.0)), [255; 3]);
        // The whisker of a: black from 40 % to 60 % in the bar's middle.
        let mid = x0 + 3;
        assert_eq!(at(mid, y(58.0)), [0; 3]);
        // Group 1: a's 0 % draws no bar; b has none.
        let x1 = x0 + group_w;
        assert_eq!(at(x1 + 1, y(1.0) - 1), [255; 3]);
        assert_eq!(at(x1 + 10 + 1, y(10.0)), [255; 3]);
        let _ = std::fs::remove_file(&path);
    }
}
