//! ASCII map parsing: `#` wall, `.` free, `S` fixed start, `;` comment lines.

use std::path::Path;

/// Errors from reading a map; every variant names where the problem is.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum MapError {
    #[error("{source_name}: line {line}, column {column}: unexpected character {ch:?} (expected '#' wall, '.' free or 'S' start)")]
    UnknownChar {
        source_name: String,
        line: usize,
        column: usize,
        ch: char,
    },
    #[error("{source_name}: line {line}, column {column}: row has {found} cells but the first grid row has {expected} (maps must be rectangular)")]
    Ragged {
        source_name: String,
        line: usize,
        column: usize,
        found: usize,
        expected: usize,
    },
    #[error("{source_name}: line {line}, column {column}: map is empty (no grid lines, only comments or blank lines)")]
    Empty {
        source_name: String,
        line: usize,
        column: usize,
    },
    #[error("{source_name}: line {line}, column {column}: map has no free cell ('.' or 'S'); it is all walls")]
    NoFreeCell {
        source_name: String,
        line: usize,
        column: usize,
    },
    #[error("{source_name}: line {line}, column {column}: second start 'S' (the first is at line {first_line}, column {first_column})")]
    DuplicateStart {
        source_name: String,
        line: usize,
        column: usize,
        first_line: usize,
        first_column: usize,
    },
    #[error("{source_name}: cannot read map file: {message}")]
    Io {
        source_name: String,
        message: String,
    },
    #[error("unknown map {name:?}: not a built-in map ({builtins}) and no such file")]
    UnknownMap { name: String, builtins: String },
}

/// A rectangular grid of walls and free cells. Cells are (row, col), 0-based
/// over grid lines (comments not counted).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Map {
    /// Name shown in outputs (file stem or built-in name).
    pub name: String,
    pub rows: usize,
    pub cols: usize,
    /// Row-major, `true` = wall.
    pub walls: Vec<bool>,
    /// The `S` cell, if the map has one.
    pub start: Option<(usize, usize)>,
}

/// Built-in maps shipped in `launch_configs/maps/`, embedded so the binary
/// works from any directory.
pub const BUILTIN_MAPS: &[(&str, &str)] = &[
    ("open", include_str!("../../launch_configs/maps/open.txt")),
    (
        "four_rooms",
        include_str!("../../launch_configs/maps/four_rooms.txt"),
    ),
    ("large", include_str!("../../launch_configs/maps/large.txt")),
    ("paper", include_str!("../../launch_configs/maps/paper.txt")),
    ("small", include_str!("../../launch_configs/maps/small.txt")),
];

impl Map {
    /// Parses map text. `source_name` is used in error messages.
    pub fn parse(text: &str, source_name: &str) -> Result<Map, MapError> {
        let src = || source_name.to_string();
        let mut walls = Vec::new();
        let mut rows = 0usize;
        let mut cols = 0usize;
        let mut start: Option<(usize, usize, usize, usize)> = None; // (r, c, line, col)
        let mut first_line = None;
        let mut any_free = false;
        let mut last_line = 0;
        for (li, raw) in text.lines().enumerate() {
            let line_no = li + 1;
            last_line = line_no;
            let line = raw.trim_end_matches('\r');
            if line.starts_with(';') || line.trim().is_empty() {
                continue;
            }
            let cells: Vec<char> = line.trim_end().chars().collect();
            if first_line.is_none() {
                first_line = Some(line_no);
                cols = cells.len();
            } else if cells.len() != cols {
                return Err(MapError::Ragged {
                    source_name: src(),
                    line: line_no,
                    column: cells.len().min(cols) + 1,
                    found: cells.len(),
                    expected: cols,
                });
            }
            for (ci, ch) in cells.iter().enumerate() {
                match ch {
                    '#' => walls.push(true),
                    '.' => {
                        walls.push(false);
                        any_free = true;
                    }
                    'S' => {
                        if let Some((_, _, fl, fc)) = start {
                            return Err(MapError::DuplicateStart {
                                source_name: src(),
                                line: line_no,
                                column: ci + 1,
                                first_line: fl,
                                first_column: fc,
                            });
                        }
                        start = Some((rows, ci, line_no, ci + 1));
                        walls.push(false);
                        any_free = true;
                    }
                    other => {
                        return Err(MapError::UnknownChar {
                            source_name: src(),
                            line: line_no,
                            column: ci + 1,
                            ch: *other,
                        })
                    }
                }
            }
            rows += 1;
        }
        if rows == 0 || cols == 0 {
            return Err(MapError::Empty {
                source_name: src(),
                line: last_line.max(1),
                column: 1,
            });
        }
        if !any_free {
            return Err(MapError::NoFreeCell {
                source_name: src(),
                line: first_line.unwrap_or(1),
                column: 1,
            });
        }
        Ok(Map {
            name: source_name.to_string(),
            rows,
            cols,
            walls,
            start: start.map(|(r, c, _, _)| (r, c)),
        })
    }

    /// Loads a built-in map by name, or else a file by path.
    pub fn load(name_or_path: &str) -> Result<Map, MapError> {
        if let Some((name, text)) = BUILTIN_MAPS.iter().find(|(n, _)| *n == name_or_path) {
            return Map::parse(text, name);
        }
        let path = Path::new(name_or_path);
        if !path.exists() {
            return Err(MapError::UnknownMap {
                name: name_or_path.to_string(),
                builtins: BUILTIN_MAPS
                    .iter()
                    .map(|(n, _)| *n)
                    .collect::<Vec<_>>()
                    .join(", "),
            });
        }
        let text = std::fs::read_to_string(path).map_err(|e| MapError::Io {
            source_name: name_or_path.to_string(),
            message: e.to_string(),
        })?;
        let mut map = Map::parse(&text, name_or_path)?;
        map.name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| name_or_path.to_string());
        Ok(map)
    }

    /// True if (r, c) is inside the grid and free.
    pub fn is_free(&self, r: isize, c: isize) -> bool {
        r >= 0
            && c >= 0
            && (r as usize) < self.rows
            && (c as usize) < self.cols
            && !self.walls[r as usize * self.cols + c as usize]
    }

    /// Renders back to the ASCII format (without comments).
    pub fn to_ascii(&self) -> String {
        let mut s = String::new();
        for r in 0..self.rows {
            for c in 0..self.cols {
                let ch = if self.start == Some((r, c)) {
                    'S'
                } else if self.walls[r * self.cols + c] {
                    '#'
                } else {
                    '.'
                };
                s.push(ch);
            }
            s.push('\n');
        }
        s
    }
}
