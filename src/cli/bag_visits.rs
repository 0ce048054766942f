//! `empower bag visits BAG`: where each phase's agent went, from the
//! recorded transitions — a heatmap per phase beside the empowerment map
//! (the Figure-2 layout), the mean empowerment of the visited states over
//! each phase, and the counts as CSV.

use anyhow::{bail, Context, Result};
use empower::msgs::{EmpowermentMap, GridMap, Message, TransitionBatch};
use empower::plot::{heatmap_figure, line_chart, Panel, Series};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Points per curve of mean visited empowerment.
const CURVE_POINTS: u64 = 60;

/// What the transitions of one phase visited.
#[derive(Debug, Default)]
pub struct PhaseVisits {
    /// Visits per state (state order of the map's free cells).
    pub counts: Vec<u64>,
    /// (transitions of the phase so far, mean empowerment of their states)
    /// per recorded batch.
    pub curve: Vec<(u64, f64)>,
    pub transitions: u64,
}

/// The map, the empowerment and each phase's visits of a bag.
pub struct Visits {
    pub map: GridMap,
    pub empowerment: Option<EmpowermentMap>,
    /// In order of first appearance.
    pub phases: Vec<(String, PhaseVisits)>,
}

/// Reads the raw transitions (each recorded once; the rewarded topic
/// repeats them) of the bag's own run.
pub fn read(bags: &[PathBuf]) -> Result<Visits> {
    let mut map: Option<GridMap> = None;
    let mut emp: Option<EmpowermentMap> = None;
    let mut batches: Vec<TransitionBatch> = Vec::new();
    let mut bad = 0u64;
    super::bag_files::stream(bags, |m| {
        if m.ros_type == GridMap::ros_type() && map.is_none() {
            map = GridMap::decode(&m.data).ok();
        } else if m.ros_type == EmpowermentMap::ros_type() && emp.is_none() {
            emp = EmpowermentMap::decode(&m.data).ok();
        } else if m.ros_type == TransitionBatch::ros_type() && m.topic.ends_with("/transitions/raw")
        {
            match TransitionBatch::decode(&m.data) {
                Ok(b) => batches.push(b),
                Err(_) => bad += 1,
            }
        }
    })?;
    let map = map.with_context(|| {
        format!(
            "{}: no GridMap message (the reward node publishes it)",
            bags[0].display()
        )
    })?;
    if bad > 0 {
        eprintln!("warning: {bad} transition batches could not be decoded and are skipped");
    }
    // State s is the s-th free cell in row-major order.
    let free = map.walls.iter().filter(|&&w| w == 0).count();
    if map.walls.len() != map.rows as usize * map.cols as usize {
        bail!(
            "GridMap: {} walls for {}x{} cells",
            map.walls.len(),
            map.rows,
            map.cols
        );
    }
    let run = map.header.run_id.clone();
    let values = emp
        .as_ref()
        .filter(|e| e.values.len() == free)
        .map(|e| e.values.clone());
    let mut phases: Vec<(String, PhaseVisits)> = Vec::new();
    let mut foreign = 0u64;
    for b in &batches {
        if b.header.run_id != run {
            foreign += 1;
            continue;
        }
        let i = match phases.iter().position(|(p, _)| *p == b.phase) {
            Some(i) => i,
            None => {
                phases.push((
                    b.phase.clone(),
                    PhaseVisits {
                        counts: vec![0; free],
                        ..Default::default()
                    },
                ));
                phases.len() - 1
            }
        };
        let v = &mut phases[i].1;
        let (mut sum, mut n) = (0.0, 0u64);
        for &s in &b.states {
            let s = s as usize;
            if s < free {
                v.counts[s] += 1;
                if let Some(e) = &values {
                    sum += e[s];
                    n += 1;
                }
            }
        }
        v.transitions += b.states.len() as u64;
        if n > 0 {
            v.curve.push((v.transitions, sum / n as f64));
        }
    }
    if foreign > 0 {
        eprintln!("note: {foreign} transition batches of other runs are not counted");
    }
    Ok(Visits {
        map,
        empowerment: emp,
        phases,
    })
}

/// `bag visits`: PNG heatmaps, the visited-empowerment curve and CSV.
pub fn visits(bags: &[PathBuf], out: Option<PathBuf>) -> Result<()> {
    let v = read(bags)?;
    if v.phases.is_empty() {
        bail!("{}: no transitions recorded", bags[0].display());
    }
    let out = out.unwrap_or_else(|| default_out(&bags[0]));
    let (rows, cols) = (v.map.rows as usize, v.map.cols as usize);
    let cells: Vec<(usize, usize)> = (0..rows * cols)
        .filter(|&i| v.map.walls[i] == 0)
        .map(|i| (i / cols, i % cols))
        .collect();
    let grid = |vals: &[f64]| {
        let mut g = vec![None; rows * cols];
        for (s, &(r, c)) in cells.iter().enumerate() {
            g[r * cols + c] = Some(vals[s]);
        }
        g
    };
    let values = v
        .empowerment
        .as_ref()
        .filter(|e| e.values.len() == cells.len());
    let mut panels = Vec::new();
    if let Some(e) = values {
        let what = if e.kind == EmpowermentMap::KIND_DISCOUNTED {
            "E_{λ}".to_string()
        } else {
            format!("E_{{{}}}", e.horizon)
        };
        panels.push(Panel {
            title: format!("{what} ({})", e.units),
            rows,
            cols,
            values: grid(&e.values),
            marker: None,
        });
    }
    println!(
        "{:<12} {:>12} {:>14} {:>22}",
        "phase", "transitions", "cells visited", "mean E of the visits"
    );
    let mut csv = String::from("phase,row,col,visits,empowerment\n");
    let mut curves = Vec::new();
    for (phase, p) in &v.phases {
        // log10(1 + visits): a few dominant cells would wash out the rest.
        let logv: Vec<f64> = p.counts.iter().map(|&c| (1.0 + c as f64).log10()).collect();
        panels.push(Panel {
            title: format!("{phase}: log_{{10}}(1 + visits)"),
            rows,
            cols,
            values: grid(&logv),
            marker: None,
        });
        for (s, &(r, c)) in cells.iter().enumerate() {
            let e = values.map_or(String::new(), |e| e.values[s].to_string());
            csv.push_str(&format!("{phase},{r},{c},{},{e}\n", p.counts[s]));
        }
        let visited = p.counts.iter().filter(|&&c| c > 0).count();
        let mean_e = values.map(|e| {
            let n: u64 = p.counts.iter().sum();
            let s: f64 = p
                .counts
                .iter()
                .zip(&e.values)
                .map(|(&c, x)| c as f64 * x)
                .sum();
            s / n.max(1) as f64
        });
        println!(
            "{phase:<12} {:>12} {:>14} {:>22}",
            p.transitions,
            format!("{visited}/{}", cells.len()),
            mean_e.map_or("n/a".into(), |m| format!("{m:.3}"))
        );
        if !p.curve.is_empty() {
            curves.push(downsample(phase, &p.curve));
        }
    }
    let title = format!("where the agent went: '{}'", v.map.name);
    heatmap_figure(&title, &panels)
        .save(&out)
        .with_context(|| format!("writing {}", out.display()))?;
    let csv_path = out.with_extension("csv");
    std::fs::write(&csv_path, csv).with_context(|| format!("writing {}", csv_path.display()))?;
    println!("{}\n{}", out.display(), csv_path.display());
    if !curves.is_empty() {
        let units = values.map_or("", |e| e.units.as_str());
        let path = out.with_file_name(format!(
            "{}_empowerment.png",
            out.file_stem().unwrap_or_default().to_string_lossy()
        ));
        line_chart(
            "mean empowerment of the visited states",
            "transitions of the phase",
            &format!("empowerment ({units})"),
            &curves,
        )
        .save(&path)
        .with_context(|| format!("writing {}", path.display()))?;
        println!("{}", path.display());
    }
    Ok(())
}

fn default_out(bag: &Path) -> PathBuf {
    if bag.is_dir() {
        bag.join("visits.png")
    } else {
        bag.with_extension("visits.png")
    }
}

/// The curve averaged into at most `CURVE_POINTS` equal spans of the phase
/// (batches are small; one point each would be noise).
fn downsample(phase: &str, curve: &[(u64, f64)]) -> Series {
    let total = curve.last().map_or(1, |c| c.0).max(1);
    let span = total.div_ceil(CURVE_POINTS).max(1);
    let mut buckets: BTreeMap<u64, (f64, u64)> = BTreeMap::new();
    for &(x, m) in curve {
        let b = buckets.entry((x - 1) / span).or_default();
        b.0 += m;
        b.1 += 1;
    }
    let (xs, mean): (Vec<f64>, Vec<f64>) = buckets
        .iter()
        .map(|(&k, &(s, n))| (((k + 1) * span).min(total) as f64, s / n as f64))
        .unzip();
    Series {
        name: phase.to_string(),
        sem: vec![0.0; xs.len()],
        xs,
        mean,
    }
}
