//! The SVG of a plan: the map, every agent's path as one polyline in its
//! colour, its start (a disc) and its goal (a square outline). One SVG user
//! unit is one cell, so a path's points are cell centres (`x + 0.5`, `y + 0.5`).
//! SVG is text, so no crate: the elements are few and fixed.

use super::palette::{self, Rgb};
use crate::core::grid::{Cell, Coord, Grid};
use crate::core::{Instance, Solution};
use std::fmt::Write;

/// Pixels per cell of the SVG's nominal size (it scales freely).
const NOMINAL_CELL_PX: u32 = 12;

/// The whole document. `solution` has one path per agent of `instance`
/// (checked by the caller).
pub fn plan_svg(instance: &Instance, solution: &Solution) -> String {
    let grid = instance.grid();
    let (w, h) = (grid.width(), grid.height());
    let mut out = String::new();
    // `write!` into a String cannot fail; the results are ignored on purpose.
    let _ = writeln!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{}" height="{}" viewBox="0 0 {w} {h}" shape-rendering="crispEdges">"#,
        w * NOMINAL_CELL_PX,
        h * NOMINAL_CELL_PX,
    );
    let _ = writeln!(out, r#"<rect class="floor" width="{w}" height="{h}" fill="{}"/>"#, palette::FLOOR.hex());
    write_obstacles(&mut out, grid);
    let _ = writeln!(
        out,
        r#"<g class="paths" fill="none" stroke-width="0.18" stroke-linejoin="round" stroke-linecap="round" shape-rendering="geometricPrecision">"#
    );
    for (a, path) in solution.paths().iter().enumerate() {
        let points: Vec<String> = path_points(path).iter().map(|c| format!("{}.5,{}.5", c.x, c.y)).collect();
        let _ = writeln!(
            out,
            r#"<polyline class="path" data-agent="{a}" stroke="{}" points="{}"><title>agent {a}</title></polyline>"#,
            palette::agent(a).hex(),
            points.join(" ")
        );
    }
    out.push_str("</g>\n");
    write_markers(&mut out, "starts", grid, instance.starts(), |x, y, c| {
        format!(r#"<circle cx="{x}.5" cy="{y}.5" r="0.32" fill="{}"/>"#, c.hex())
    });
    write_markers(&mut out, "goals", grid, instance.goals(), |x, y, c| {
        format!(
            r#"<rect x="{x}.2" y="{y}.2" width="0.6" height="0.6" fill="none" stroke="{}" stroke-width="0.12"/>"#,
            c.hex()
        )
    });
    out.push_str("</svg>\n");
    out
}

/// A path without its repeated cells (waits): what the polyline draws.
pub fn path_points(path: &[Coord]) -> Vec<Coord> {
    let mut points: Vec<Coord> = Vec::with_capacity(path.len());
    for &c in path {
        if points.last() != Some(&c) {
            points.push(c);
        }
    }
    points
}

/// Obstacles as one rectangle per horizontal run, so a warehouse's shelves
/// cost a few hundred elements rather than one per cell.
fn write_obstacles(out: &mut String, grid: &Grid) {
    let _ = writeln!(out, r#"<g class="obstacles" fill="{}">"#, palette::OBSTACLE.hex());
    for y in 0..grid.height() {
        let mut x = 0;
        while x < grid.width() {
            let blocked = |x: u32| !grid.is_passable(Cell(y * grid.width() + x));
            if !blocked(x) {
                x += 1;
                continue;
            }
            let start = x;
            while x < grid.width() && blocked(x) {
                x += 1;
            }
            let _ = writeln!(out, r#"<rect x="{start}" y="{y}" width="{}" height="1"/>"#, x - start);
        }
    }
    out.push_str("</g>\n");
}

fn write_markers(
    out: &mut String,
    class: &str,
    grid: &Grid,
    cells: &[Cell],
    element: impl Fn(i32, i32, Rgb) -> String,
) {
    let _ = writeln!(out, r#"<g class="{class}">"#);
    for (a, &cell) in cells.iter().enumerate() {
        let c = grid.coord(cell);
        out.push_str(&element(c.x, c.y, palette::agent(a)));
        out.push('\n');
    }
    out.push_str("</g>\n");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn waits_are_dropped_from_the_drawn_points() {
        let p = [Coord::new(0, 0), Coord::new(0, 0), Coord::new(1, 0), Coord::new(1, 0), Coord::new(1, 1)];
        assert_eq!(path_points(&p), vec![Coord::new(0, 0), Coord::new(1, 0), Coord::new(1, 1)]);
    }
}
