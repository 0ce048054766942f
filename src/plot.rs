//! Minimal raster plotting: heatmap panels with colour bars (the paper's
//! Figure 2 layout), text from an 8×8 bitmap font, PNG output.

use font8x8::legacy::BASIC_LEGACY;
use std::io::BufWriter;
use std::path::Path;

/// An RGB image, row-major.
#[derive(Debug, Clone)]
pub struct Image {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

pub const WHITE: [u8; 3] = [255, 255, 255];
pub const BLACK: [u8; 3] = [0, 0, 0];
pub const WALL: [u8; 3] = [60, 60, 60];

impl Image {
    pub fn new(width: usize, height: usize, bg: [u8; 3]) -> Image {
        let mut data = Vec::with_capacity(width * height * 3);
        for _ in 0..width * height {
            data.extend_from_slice(&bg);
        }
        Image {
            width,
            height,
            data,
        }
    }

    pub fn put(&mut self, x: usize, y: usize, c: [u8; 3]) {
        if x < self.width && y < self.height {
            let i = (y * self.width + x) * 3;
            self.data[i..i + 3].copy_from_slice(&c);
        }
    }

    pub fn fill(&mut self, x: usize, y: usize, w: usize, h: usize, c: [u8; 3]) {
        for yy in y..y + h {
            for xx in x..x + w {
                self.put(xx, yy, c);
            }
        }
    }

    pub fn rect(&mut self, x: usize, y: usize, w: usize, h: usize, c: [u8; 3]) {
        for xx in x..x + w {
            self.put(xx, y, c);
            self.put(xx, y + h - 1, c);
        }
        for yy in y..y + h {
            self.put(x, yy, c);
            self.put(x + w - 1, yy, c);
        }
    }

    /// Draws ASCII text at (x, y) with an integer scale; returns its width.
    pub fn text(&mut self, x: usize, y: usize, s: &str, scale: usize, c: [u8; 3]) -> usize {
        for (i, ch) in s.chars().enumerate() {
            let code = ch as usize;
            let glyph = if code < 128 {
                BASIC_LEGACY[code]
            } else {
                BASIC_LEGACY[b'?' as usize]
            };
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..8 {
                    if bits >> col & 1 == 1 {
                        self.fill(x + (i * 8 + col) * scale, y + row * scale, scale, scale, c);
                    }
                }
            }
        }
        text_width(s, scale)
    }

    /// Line segment (Bresenham), used by line charts.
    pub fn line(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: [u8; 3]) {
        let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
        let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
        let (mut x, mut y, mut err) = (x0, y0, dx + dy);
        loop {
            if x >= 0 && y >= 0 {
                self.put(x as usize, y as usize, c);
            }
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

    pub fn write_png(&self, path: &Path) -> std::io::Result<()> {
        let file = std::fs::File::create(path)?;
        let mut enc =
            png::Encoder::new(BufWriter::new(file), self.width as u32, self.height as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().map_err(std::io::Error::other)?;
        w.write_image_data(&self.data)
            .map_err(std::io::Error::other)?;
        Ok(())
    }
}

pub fn text_width(s: &str, scale: usize) -> usize {
    s.chars().count() * 8 * scale
}

/// Viridis, from its published control points, linearly interpolated.
pub fn viridis(t: f64) -> [u8; 3] {
    const P: [[u8; 3]; 10] = [
        [0x44, 0x01, 0x54],
        [0x48, 0x28, 0x78],
        [0x3E, 0x4A, 0x89],
        [0x31, 0x68, 0x8E],
        [0x26, 0x82, 0x8E],
        [0x1F, 0x9E, 0x89],
        [0x35, 0xB7, 0x79],
        [0x6D, 0xCD, 0x59],
        [0xB4, 0xDE, 0x2C],
        [0xFD, 0xE7, 0x25],
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (P.len() - 1) as f64;
    let i = (x.floor() as usize).min(P.len() - 2);
    let f = x - i as f64;
    let mut c = [0u8; 3];
    for k in 0..3 {
        c[k] = (P[i][k] as f64 * (1.0 - f) + P[i + 1][k] as f64 * f).round() as u8;
    }
    c
}

/// One heatmap: grid values (None = wall), a title, an optional marker cell.
#[derive(Debug, Clone)]
pub struct Panel {
    pub title: String,
    pub rows: usize,
    pub cols: usize,
    pub values: Vec<Option<f64>>,
    pub marker: Option<(usize, usize)>,
}

/// Formats a colour-bar label compactly.
fn label(v: f64) -> String {
    if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else if v.abs() >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// Panels side by side, each with its own colour bar, under a title.
pub fn heatmap_figure(title: &str, panels: &[Panel]) -> Image {
    let max_dim = panels
        .iter()
        .map(|p| p.rows.max(p.cols))
        .max()
        .unwrap_or(1)
        .max(1);
    let px = (320 / max_dim).clamp(4, 24);
    let bar_w = 14;
    let label_w = text_width("000.0", 1) + 6;
    let pad = 16;
    let title_h = 34;
    let sub_h = 18;
    let panel_ws: Vec<usize> = panels
        .iter()
        .map(|p| p.cols * px + 8 + bar_w + label_w)
        .collect();
    let grid_h = panels.iter().map(|p| p.rows * px).max().unwrap_or(0);
    let width = pad + panel_ws.iter().map(|w| w + pad).sum::<usize>();
    let width = width.max(text_width(title, 2) + 2 * pad);
    let height = title_h + sub_h + grid_h + pad * 2;
    let mut img = Image::new(width, height, WHITE);
    img.text(pad, 10, title, 2, BLACK);
    let mut x0 = pad;
    for (p, pw) in panels.iter().zip(&panel_ws) {
        let y0 = title_h + sub_h;
        img.text(x0, title_h, &p.title, 1, BLACK);
        let vals: Vec<f64> = p.values.iter().flatten().copied().collect();
        let lo = vals.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = vals.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let span = if hi > lo { hi - lo } else { 1.0 };
        for r in 0..p.rows {
            for c in 0..p.cols {
                let col = match p.values[r * p.cols + c] {
                    None => WALL,
                    Some(v) => viridis((v - lo) / span),
                };
                img.fill(x0 + c * px, y0 + r * px, px, px, col);
            }
        }
        if let Some((r, c)) = p.marker {
            img.rect(x0 + c * px, y0 + r * px, px, px, [255, 0, 0]);
            if px > 6 {
                img.rect(
                    x0 + c * px + 1,
                    y0 + r * px + 1,
                    px - 2,
                    px - 2,
                    [255, 0, 0],
                );
            }
        }
        img.rect(
            x0.saturating_sub(1),
            y0 - 1,
            p.cols * px + 2,
            p.rows * px + 2,
            BLACK,
        );
        // Colour bar.
        let bx = x0 + p.cols * px + 8;
        let bh = p.rows * px;
        for y in 0..bh {
            let t = 1.0 - y as f64 / (bh.max(2) - 1) as f64;
            img.fill(bx, y0 + y, bar_w, 1, viridis(t));
        }
        img.rect(bx, y0, bar_w, bh, BLACK);
        if vals.is_empty() {
            img.text(bx + bar_w + 3, y0, "n/a", 1, BLACK);
        } else {
            img.text(bx + bar_w + 3, y0, &label(hi), 1, BLACK);
            img.text(
                bx + bar_w + 3,
                y0 + bh.saturating_sub(8),
                &label(lo),
                1,
                BLACK,
            );
            if bh > 40 {
                img.text(
                    bx + bar_w + 3,
                    y0 + bh / 2 - 4,
                    &label((lo + hi) / 2.0),
                    1,
                    BLACK,
                );
            }
        }
        x0 += pw + pad;
    }
    img
}

/// One curve: mean ± s.e.m. at each x.
#[derive(Debug, Clone)]
pub struct Series {
    pub name: String,
    pub xs: Vec<f64>,
    pub mean: Vec<f64>,
    pub sem: Vec<f64>,
}

/// Distinct colours for up to 8 series (tab10-like).
pub const PALETTE: [[u8; 3]; 8] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
];

fn blend(a: [u8; 3], b: [u8; 3], t: f64) -> [u8; 3] {
    let mut c = [0u8; 3];
    for k in 0..3 {
        c[k] = (a[k] as f64 * (1.0 - t) + b[k] as f64 * t).round() as u8;
    }
    c
}

/// A learning-curve chart: lines with shaded ± s.e.m. bands, axes with
/// tick labels, a legend.
pub fn line_chart(title: &str, xlabel: &str, ylabel: &str, series: &[Series]) -> Image {
    let (w, h) = (820usize, 460usize);
    let (left, right, top, bottom) = (70usize, 230usize, 40usize, 50usize);
    let (pw, ph) = (w - left - right, h - top - bottom);
    let mut img = Image::new(w, h, WHITE);
    img.text(left, 12, title, 1, BLACK);
    let all_x = series.iter().flat_map(|s| s.xs.iter().copied());
    let (x0, x1) = all_x.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
        (a.min(x), b.max(x))
    });
    let ys = series
        .iter()
        .flat_map(|s| s.mean.iter().zip(&s.sem).flat_map(|(m, e)| [m - e, m + e]));
    let (mut y0, mut y1) = ys
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| {
            (a.min(y), b.max(y))
        });
    if !y0.is_finite() {
        (y0, y1) = (0.0, 1.0);
    }
    if y1 <= y0 {
        y1 = y0 + 1.0;
    }
    let pad = 0.05 * (y1 - y0);
    let (y0, y1) = (y0 - pad, y1 + pad);
    let x1 = if x1 > x0 { x1 } else { x0 + 1.0 };
    let px = |x: f64| left as f64 + (x - x0) / (x1 - x0) * pw as f64;
    let py = |y: f64| top as f64 + (1.0 - (y - y0) / (y1 - y0)) * ph as f64;
    // Bands first, then lines on top.
    for (si, s) in series.iter().enumerate() {
        let col = blend(PALETTE[si % 8], WHITE, 0.75);
        for k in 0..s.xs.len().saturating_sub(1) {
            let (xa, xb) = (px(s.xs[k]) as i64, px(s.xs[k + 1]) as i64);
            for x in xa..=xb {
                let t = if xb > xa {
                    (x - xa) as f64 / (xb - xa) as f64
                } else {
                    0.0
                };
                let m = s.mean[k] * (1.0 - t) + s.mean[k + 1] * t;
                let e = s.sem[k] * (1.0 - t) + s.sem[k + 1] * t;
                let (ya, yb) = (py(m + e) as i64, py(m - e) as i64);
                for y in ya..=yb {
                    if x >= 0 && y >= 0 {
                        img.put(x as usize, y as usize, col);
                    }
                }
            }
        }
    }
    for (si, s) in series.iter().enumerate() {
        let col = PALETTE[si % 8];
        for k in 0..s.xs.len().saturating_sub(1) {
            for d in 0..2 {
                img.line(
                    px(s.xs[k]) as i64,
                    py(s.mean[k]) as i64 + d,
                    px(s.xs[k + 1]) as i64,
                    py(s.mean[k + 1]) as i64 + d,
                    col,
                );
            }
        }
        let ly = top + 10 + si * 16;
        img.fill(left + pw + 14, ly, 18, 3, col);
        img.text(left + pw + 38, ly - 3, &s.name, 1, BLACK);
    }
    img.rect(left, top, pw + 1, ph + 1, BLACK);
    for i in 0..=4 {
        let fy = y0 + (y1 - y0) * i as f64 / 4.0;
        let yy = py(fy) as usize;
        img.fill(left - 4, yy, 4, 1, BLACK);
        let l = label(fy);
        img.text(
            left.saturating_sub(8 + text_width(&l, 1)),
            yy.saturating_sub(4),
            &l,
            1,
            BLACK,
        );
        let fx = x0 + (x1 - x0) * i as f64 / 4.0;
        let xx = px(fx) as usize;
        img.fill(xx, top + ph + 1, 1, 4, BLACK);
        let l = if fx.abs() >= 1e6 {
            format!("{:.1}M", fx / 1e6)
        } else if fx.abs() >= 1e3 {
            format!("{:.0}k", fx / 1e3)
        } else {
            format!("{fx:.0}")
        };
        img.text(
            xx.saturating_sub(text_width(&l, 1) / 2),
            top + ph + 10,
            &l,
            1,
            BLACK,
        );
    }
    img.text(
        left + pw / 2 - text_width(xlabel, 1) / 2,
        h - 18,
        xlabel,
        1,
        BLACK,
    );
    img.text(4, top - 14, ylabel, 1, BLACK);
    img
}
