//! MovingAI `.map` files.
//!
//! ```text
//! type octile
//! height H
//! width W
//! map
//! <H rows of W characters>
//! ```
//!
//! Passable: `.` (ground), `G` (ground), `S` (swamp, passable in MovingAI's
//! definition; a service point in LoRR's maps), `E` (LoRR's emitters). Blocked: `@` and `O` (out of bounds), `T` (trees), `W` (water).
//! Any other character is an error naming its line and column (both from 1).

use crate::core::grid::{Cell, Grid, GridError};
use thiserror::Error;

#[derive(Debug, Error, PartialEq, Eq)]
pub enum MapParseError {
    #[error("line {line}: expected `{expected}`, found `{found}`")]
    Header { line: usize, expected: &'static str, found: String },
    #[error("line {line}: `{found}` is not a valid {what}")]
    Number { line: usize, what: &'static str, found: String },
    #[error("line {line}, column {column}: `{found}` is not a map character (passable: . G S E; blocked: @ O T W)")]
    Character { line: usize, column: usize, found: char },
    #[error("line {line}: map row has {found} cells, the header says width {expected}")]
    RowWidth { line: usize, expected: usize, found: usize },
    #[error("the header says height {expected} but the file has {found} map rows")]
    RowCount { expected: usize, found: usize },
    #[error(transparent)]
    Grid(#[from] GridError),
}

/// Whether a map character is passable, or None if it is not a map character.
pub fn passable_char(c: char) -> Option<bool> {
    match c {
        '.' | 'G' | 'S' | 'E' => Some(true),
        '@' | 'O' | 'T' | 'W' => Some(false),
        _ => None,
    }
}

pub fn parse_map(text: &str) -> Result<Grid, MapParseError> {
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l.trim_end_matches('\r')));
    let mut next_header = |expected: &'static str| -> Result<(usize, String), MapParseError> {
        let (line, content) =
            lines.next().ok_or(MapParseError::Header { line: 0, expected, found: "end of file".into() })?;
        let mut words = content.split_whitespace();
        if words.next() != Some(expected) {
            return Err(MapParseError::Header { line, expected, found: content.to_string() });
        }
        Ok((line, words.collect::<Vec<_>>().join(" ")))
    };
    next_header("type")?;
    let (hl, height) = next_header("height")?;
    let (wl, width) = next_header("width")?;
    next_header("map")?;
    let number = |line, what, s: String| s.parse::<u32>().map_err(|_| MapParseError::Number { line, what, found: s });
    let height = number(hl, "height", height)?;
    let width = number(wl, "width", width)?;

    // Reserve what the header claims only up to what the text can hold (a
    // cell is at least one byte): a header alone must not allocate its claim.
    let claimed = (width as usize).saturating_mul(height as usize);
    let mut passable = Vec::with_capacity(claimed.min(text.len()));
    let mut rows = 0usize;
    for (line, content) in lines {
        if content.is_empty() && rows == height as usize {
            continue; // trailing blank lines
        }
        let mut cells = 0;
        for (i, ch) in content.chars().enumerate() {
            let p = passable_char(ch).ok_or(MapParseError::Character { line, column: i + 1, found: ch })?;
            passable.push(p);
            cells += 1;
        }
        if cells != width as usize {
            return Err(MapParseError::RowWidth { line, expected: width as usize, found: cells });
        }
        rows += 1;
    }
    if rows != height as usize {
        return Err(MapParseError::RowCount { expected: height as usize, found: rows });
    }
    Ok(Grid::new(width, height, passable)?)
}

/// Writes a grid as a MovingAI map: `.` for passable, `@` for blocked.
pub fn write_map(grid: &Grid) -> String {
    let mut out = format!("type octile\nheight {}\nwidth {}\nmap\n", grid.height(), grid.width());
    for row in 0..grid.height() {
        for col in 0..grid.width() {
            let c = Cell(row * grid.width() + col);
            out.push(if grid.is_passable(c) { '.' } else { '@' });
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMALL: &str = "type octile\nheight 2\nwidth 3\nmap\n.@G\nTS.\n";

    #[test]
    fn parses_passable_and_blocked_characters() {
        let g = parse_map(SMALL).unwrap();
        assert_eq!((g.width(), g.height()), (3, 2));
        let p: Vec<bool> = (0..6).map(|i| g.is_passable(Cell(i))).collect();
        assert_eq!(p, vec![true, false, true, false, true, true]);
    }

    #[test]
    fn round_trips() {
        let g = parse_map(SMALL).unwrap();
        assert_eq!(parse_map(&write_map(&g)).unwrap(), g);
    }

    #[test]
    fn accepts_crlf_and_trailing_blank_lines() {
        let text = SMALL.replace('\n', "\r\n") + "\r\n\r\n";
        assert!(parse_map(&text).is_ok());
    }

    #[test]
    fn names_line_and_column_of_a_bad_character() {
        let bad = "type octile\nheight 2\nwidth 3\nmap\n...\n.x.\n";
        assert_eq!(parse_map(bad), Err(MapParseError::Character { line: 6, column: 2, found: 'x' }));
    }

    #[test]
    fn rejects_bad_headers() {
        assert!(matches!(parse_map(""), Err(MapParseError::Header { expected: "type", .. })));
        let no_height = "type octile\nwidth 3\n";
        assert!(matches!(parse_map(no_height), Err(MapParseError::Header { line: 2, expected: "height", .. })));
        let bad_number = "type octile\nheight two\nwidth 3\nmap\n";
        assert!(matches!(parse_map(bad_number), Err(MapParseError::Number { line: 2, .. })));
    }

    #[test]
    fn rejects_rows_of_the_wrong_width_or_count() {
        let short = "type octile\nheight 2\nwidth 3\nmap\n...\n..\n";
        assert_eq!(parse_map(short), Err(MapParseError::RowWidth { line: 6, expected: 3, found: 2 }));
        let missing = "type octile\nheight 3\nwidth 3\nmap\n...\n...\n";
        assert_eq!(parse_map(missing), Err(MapParseError::RowCount { expected: 3, found: 2 }));
        let zero = "type octile\nheight 0\nwidth 0\nmap\n";
        assert!(matches!(parse_map(zero), Err(MapParseError::Grid(_))));
    }
}
