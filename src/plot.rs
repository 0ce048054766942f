//! Figures: learning curves with labelled ± s.e.m. bands, and heatmap
//! panels with colour bars (the paper's Figure 2 layout). Drawn with
//! plotters, text in DejaVu Sans (embedded: no system fonts needed), saved
//! as PNG and as SVG beside it.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};
use std::io::BufWriter;
use std::path::Path;

/// The font family every text of a figure uses.
const FAMILY: &str = "sans-serif";
const INK: RGBColor = RGBColor(33, 33, 33);
const WALL: RGBColor = RGBColor(70, 70, 70);

fn fonts() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The crate's bytes are valid fonts; a failure would only lose text.
        let _ = register_font(FAMILY, FontStyle::Normal, dejavu::sans::regular());
        let _ = register_font(FAMILY, FontStyle::Bold, dejavu::sans::bold());
    });
}

fn font(size: u32) -> TextStyle<'static> {
    (FAMILY, size).into_font().color(&INK)
}

/// A figure, drawn when it is saved.
#[derive(Debug, Clone)]
pub struct Figure {
    width: u32,
    height: u32,
    kind: Kind,
}

#[derive(Debug, Clone)]
enum Kind {
    Lines {
        title: String,
        xlabel: String,
        ylabel: String,
        series: Vec<Series>,
    },
    Heatmaps {
        title: String,
        panels: Vec<Panel>,
        layout: HeatLayout,
    },
}

impl Figure {
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// The figure as RGB pixels, row-major.
    pub fn rgb(&self) -> std::io::Result<Vec<u8>> {
        fonts();
        let mut buf = vec![255u8; self.width as usize * self.height as usize * 3];
        {
            let root =
                BitMapBackend::with_buffer(&mut buf, (self.width, self.height)).into_drawing_area();
            self.draw(&root)?;
        }
        Ok(buf)
    }

    /// Writes the PNG at `png` and an SVG with the same stem beside it.
    pub fn save(&self, png: &Path) -> std::io::Result<()> {
        let buf = self.rgb()?;
        let file = std::fs::File::create(png)?;
        let mut enc = png::Encoder::new(BufWriter::new(file), self.width, self.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().map_err(std::io::Error::other)?;
        w.write_image_data(&buf).map_err(std::io::Error::other)?;
        w.finish().map_err(std::io::Error::other)?;
        let mut svg = String::new();
        {
            let root =
                SVGBackend::with_string(&mut svg, (self.width, self.height)).into_drawing_area();
            self.draw(&root)?;
        }
        std::fs::write(png.with_extension("svg"), svg)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> std::io::Result<()> {
        let r = match &self.kind {
            Kind::Lines {
                title,
                xlabel,
                ylabel,
                series,
            } => draw_lines(root, title, xlabel, ylabel, series),
            Kind::Heatmaps {
                title,
                panels,
                layout,
            } => draw_heatmaps(root, title, panels, layout),
        };
        r.and_then(|_| root.present())
            .map_err(|e| std::io::Error::other(format!("drawing a figure: {e}")))
    }
}

type Drawn<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

/// Viridis, from its published control points, linearly interpolated.
pub fn viridis(t: f64) -> [u8; 3] {
    const P: [[u8; 3]; 9] = [
        [68, 1, 84],
        [71, 44, 122],
        [59, 81, 139],
        [44, 113, 142],
        [33, 144, 141],
        [39, 173, 129],
        [92, 200, 99],
        [170, 220, 50],
        [253, 231, 37],
    ];
    let x = t.clamp(0.0, 1.0) * (P.len() - 1) as f64;
    let i = (x.floor() as usize).min(P.len() - 2);
    let f = x - i as f64;
    let mut c = [0u8; 3];
    for k in 0..3 {
        c[k] = (P[i][k] as f64 * (1.0 - f) + P[i + 1][k] as f64 * f).round() as u8;
    }
    c
}

/// Ticks at 1, 2 or 5 × 10^k covering [lo, hi], about `n` of them.
pub fn nice_ticks(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    if !(lo.is_finite() && hi.is_finite()) || hi <= lo {
        return vec![lo];
    }
    let raw = (hi - lo) / n.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    // The nice step nearest the raw one (in ratio).
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .min_by(|a, b| {
            let d = |s: f64| (s / raw).ln().abs();
            d(*a).total_cmp(&d(*b))
        })
        .unwrap_or(mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|k| k as f64 * step).collect()
}

/// A tick label with no more digits than the step needs.
fn tick_label(v: f64, step: f64) -> String {
    let digits = if step >= 1.0 {
        0
    } else {
        (-step.log10().floor()) as usize
    };
    let v = if v.abs() < step * 1e-9 { 0.0 } else { v };
    format!("{v:.digits$}")
}

/// Environment steps as 0, 400k, 1.6M.
fn steps_label(x: f64) -> String {
    let a = x.abs();
    let trim = |s: String| {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    };
    if a >= 1e6 {
        format!("{}M", trim(format!("{:.2}", x / 1e6)))
    } else if a >= 1e3 {
        format!("{}k", trim(format!("{:.1}", x / 1e3)))
    } else {
        format!("{x:.0}")
    }
}

/// Draws `text` with `_{..}` as subscripts (E_{5}, E_{32}, E_{λ}) at
/// the top-left `(x, y)`; returns the width drawn.
fn rich_text<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    text: &str,
    (x, y): (i32, i32),
    size: u32,
) -> Result<i32, DrawingAreaErrorKind<DB::ErrorType>> {
    let base = font(size);
    let sub = font(size * 3 / 4);
    let mut pieces: Vec<(String, bool)> = Vec::new();
    let mut chars = text.chars().peekable();
    let mut plain = String::new();
    while let Some(c) = chars.next() {
        if c == '_' && chars.peek() == Some(&'{') {
            pieces.push((std::mem::take(&mut plain), false));
            chars.next();
            let s: String = chars.by_ref().take_while(|&c| c != '}').collect();
            pieces.push((s, true));
        } else {
            plain.push(c);
        }
    }
    pieces.push((plain, false));
    let mut cx = x;
    for (s, is_sub) in pieces.iter().filter(|(s, _)| !s.is_empty()) {
        let (style, dy) = if *is_sub {
            (&sub, (size / 2) as i32)
        } else {
            (&base, 0)
        };
        area.draw(&Text::new(s.clone(), (cx, y + dy), style.clone()))?;
        let (w, _) = area.estimate_text_size(s, style)?;
        cx += w as i32;
    }
    Ok(cx - x)
}

// ---------------------------------------------------------------- curves

/// One curve: mean ± s.e.m. at each x.
#[derive(Debug, Clone)]
pub struct Series {
    pub name: String,
    pub xs: Vec<f64>,
    pub mean: Vec<f64>,
    pub sem: Vec<f64>,
}

/// Distinct colours (tab10).
pub const PALETTE: [[u8; 3]; 8] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [23, 190, 207],
];

/// A series' colour: the same name gets the same colour in every figure
/// (scratch always grey; pre-training variants and phases by kind), other
/// names take the palette in order.
pub fn colour_of(name: &str, index: usize) -> RGBColor {
    let n = name.to_lowercase();
    let fixed = if n.contains("scratch") {
        Some([110, 110, 110])
    } else if n.contains("achiev") {
        Some(PALETTE[1])
    } else if n.contains("maximis") || n == "e5" || n.starts_with("pretrain") {
        Some(PALETTE[0])
    } else if n.contains("discount") || n.starts_with("finetune") {
        Some(PALETTE[2])
    } else if n == "e1" {
        Some(PALETTE[4])
    } else if n == "e3" {
        Some(PALETTE[3])
    } else if n == "e32" {
        Some(PALETTE[5])
    } else {
        None
    };
    let [r, g, b] = fixed.unwrap_or(PALETTE[(index + 6) % PALETTE.len()]);
    RGBColor(r, g, b)
}

/// A learning-curve chart: lines over shaded ± s.e.m. bands, a legend that
/// names the band, gridlines and round ticks.
pub fn line_chart(title: &str, xlabel: &str, ylabel: &str, series: &[Series]) -> Figure {
    Figure {
        width: 900,
        height: 520,
        kind: Kind::Lines {
            title: title.into(),
            xlabel: xlabel.into(),
            ylabel: ylabel.into(),
            series: series.to_vec(),
        },
    }
}

fn draw_lines<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[Series],
) -> Drawn<DB> {
    root.fill(&WHITE)?;
    let xs = series.iter().flat_map(|s| s.xs.iter().copied());
    let (x0, mut x1) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
        (a.min(x), b.max(x))
    });
    let (x0, x1) = if x0.is_finite() {
        if x1 <= x0 {
            x1 = x0 + 1.0;
        }
        (x0, x1)
    } else {
        (0.0, 1.0)
    };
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
    let mut chart = ChartBuilder::on(root)
        .caption(title, (FAMILY, 19).into_font().color(&INK))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc(xlabel)
        .y_desc(ylabel)
        .x_labels(9)
        .y_labels(9)
        .x_label_formatter(&|x| steps_label(*x))
        .label_style(font(13))
        .axis_desc_style(font(14))
        .bold_line_style(RGBColor(218, 218, 218))
        .light_line_style(RGBColor(244, 244, 244))
        .max_light_lines(1)
        .axis_style(INK)
        .draw()?;
    let finite = |s: &Series| -> Vec<(usize, f64, f64, f64)> {
        (0..s.xs.len().min(s.mean.len()).min(s.sem.len()))
            .filter(|&k| s.xs[k].is_finite() && s.mean[k].is_finite() && s.sem[k].is_finite())
            .map(|k| (k, s.xs[k], s.mean[k], s.sem[k]))
            .collect()
    };
    let mut banded = false;
    for (i, s) in series.iter().enumerate() {
        let pts = finite(s);
        if pts.iter().any(|p| p.3 > 0.0) {
            banded = true;
            let c = colour_of(&s.name, i);
            let upper = pts.iter().map(|&(_, x, m, e)| (x, m + e));
            let lower = pts.iter().rev().map(|&(_, x, m, e)| (x, m - e));
            chart.draw_series(std::iter::once(Polygon::new(
                upper.chain(lower).collect::<Vec<_>>(),
                c.mix(0.18).filled(),
            )))?;
        }
    }
    for (i, s) in series.iter().enumerate() {
        let c = colour_of(&s.name, i);
        let pts = finite(s).into_iter().map(|(_, x, m, _)| (x, m));
        chart
            .draw_series(LineSeries::new(pts, c.stroke_width(2)))?
            .label(s.name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], c.stroke_width(3)));
    }
    if banded {
        chart
            .draw_series(std::iter::empty::<Polygon<(f64, f64)>>())?
            .label("shaded: ± s.e.m.")
            .legend(|(x, y)| {
                Rectangle::new(
                    [(x, y - 6), (x + 24, y + 6)],
                    RGBColor(90, 90, 90).mix(0.22).filled(),
                )
            });
    }
    if !series.is_empty() {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .label_font(font(13))
            .background_style(WHITE.mix(0.9))
            .border_style(RGBColor(190, 190, 190))
            .draw()?;
    }
    Ok(())
}

// --------------------------------------------------------------- heatmaps

/// One heatmap: grid values (None = wall), a title (`_{..}` is a
/// subscript), an optional marker cell.
#[derive(Debug, Clone)]
pub struct Panel {
    pub title: String,
    pub rows: usize,
    pub cols: usize,
    pub values: Vec<Option<f64>>,
    pub marker: Option<(usize, usize)>,
}

#[derive(Debug, Clone)]
struct HeatLayout {
    px: i32,
    pad: i32,
    top: i32,
    bar_w: i32,
    label_w: i32,
}

/// Panels side by side, each with its own colour bar, under a title.
pub fn heatmap_figure(title: &str, panels: &[Panel]) -> Figure {
    let max_dim = panels
        .iter()
        .map(|p| p.rows.max(p.cols))
        .max()
        .unwrap_or(1)
        .max(1);
    let layout = HeatLayout {
        px: (320 / max_dim).clamp(4, 24) as i32,
        pad: 22,
        top: 78,
        bar_w: 14,
        label_w: 46,
    };
    let l = &layout;
    let panel_w = |p: &Panel| p.cols as i32 * l.px + 8 + l.bar_w + l.label_w;
    let width = l.pad + panels.iter().map(|p| panel_w(p) + l.pad).sum::<i32>();
    let grid_h = panels
        .iter()
        .map(|p| p.rows as i32 * l.px)
        .max()
        .unwrap_or(0);
    let width = width.max(10 * title.chars().count() as i32 + 2 * l.pad);
    Figure {
        width: width as u32,
        height: (l.top + grid_h + l.pad) as u32,
        kind: Kind::Heatmaps {
            title: title.into(),
            panels: panels.to_vec(),
            layout,
        },
    }
}

fn draw_heatmaps<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    panels: &[Panel],
    l: &HeatLayout,
) -> Drawn<DB> {
    root.fill(&WHITE)?;
    rich_text(root, title, (l.pad, 14), 19)?;
    let mut x0 = l.pad;
    let y0 = l.top;
    for p in panels {
        rich_text(root, &p.title, (x0, l.top - 30), 16)?;
        let vals: Vec<f64> = p
            .values
            .iter()
            .flatten()
            .copied()
            .filter(|v| v.is_finite())
            .collect();
        let lo = vals.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = vals.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let span = if hi > lo { hi - lo } else { 1.0 };
        let px = l.px;
        for r in 0..p.rows {
            for c in 0..p.cols {
                let colour = match p.values.get(r * p.cols + c).copied().flatten() {
                    Some(v) if v.is_finite() => {
                        let [r, g, b] = viridis((v - lo) / span);
                        RGBColor(r, g, b)
                    }
                    _ => WALL,
                };
                let (cx, cy) = (x0 + c as i32 * px, y0 + r as i32 * px);
                root.draw(&Rectangle::new(
                    [(cx, cy), (cx + px, cy + px)],
                    colour.filled(),
                ))?;
            }
        }
        let (gw, gh) = (p.cols as i32 * px, p.rows as i32 * px);
        if let Some((r, c)) = p.marker {
            let (cx, cy) = (x0 + c as i32 * px, y0 + r as i32 * px);
            root.draw(&Rectangle::new(
                [(cx, cy), (cx + px - 1, cy + px - 1)],
                RED.stroke_width(2),
            ))?;
        }
        root.draw(&Rectangle::new([(x0, y0), (x0 + gw, y0 + gh)], INK))?;
        // The colour bar, with round ticks.
        let bx = x0 + gw + 8;
        for y in 0..gh {
            let t = 1.0 - y as f64 / (gh.max(2) - 1) as f64;
            let [r, g, b] = viridis(t);
            root.draw(&Rectangle::new(
                [(bx, y0 + y), (bx + l.bar_w, y0 + y + 1)],
                RGBColor(r, g, b).filled(),
            ))?;
        }
        root.draw(&Rectangle::new([(bx, y0), (bx + l.bar_w, y0 + gh)], INK))?;
        if vals.is_empty() {
            root.draw(&Text::new("n/a", (bx + l.bar_w + 4, y0), font(12)))?;
        } else {
            let ticks = if hi > lo {
                nice_ticks(lo, hi, (gh / 40).clamp(2, 6) as usize)
            } else {
                vec![lo]
            };
            let step = if ticks.len() > 1 {
                ticks[1] - ticks[0]
            } else {
                lo.abs().max(1.0) / 100.0
            };
            for t in ticks {
                let y = y0 + ((1.0 - (t - lo) / span) * (gh - 1) as f64).round() as i32;
                root.draw(&PathElement::new(
                    vec![(bx + l.bar_w, y), (bx + l.bar_w + 4, y)],
                    INK,
                ))?;
                root.draw(&Text::new(
                    tick_label(t, step),
                    (bx + l.bar_w + 6, y - 6),
                    font(12),
                ))?;
            }
        }
        x0 += gw + 8 + l.bar_w + l.label_w + l.pad;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(
            nice_ticks(0.0, 1.0, 5),
            vec![0.0, 0.2, 0.4, 0.6000000000000001, 0.8, 1.0]
        );
        let t = nice_ticks(0.13, 4.87, 4);
        assert_eq!(t, vec![1.0, 2.0, 3.0, 4.0]);
        assert_eq!(tick_label(0.6000000000000001, 0.2), "0.6");
        assert_eq!(steps_label(1_600_000.0), "1.6M");
        assert_eq!(steps_label(400_000.0), "400k");
    }

    #[test]
    fn a_chart_draws_its_series_colours() {
        let s = Series {
            name: "scratch".into(),
            xs: vec![0.0, 1.0, 2.0],
            mean: vec![0.0, 0.5, 1.0],
            sem: vec![0.1, 0.1, 0.1],
        };
        let fig = line_chart("t", "x", "y", &[s]);
        let px = fig.rgb().unwrap();
        let grey = px.chunks(3).filter(|c| c == &[110, 110, 110]).count();
        assert!(grey > 100, "the scratch line is drawn in grey ({grey} px)");
    }
}
