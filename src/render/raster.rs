//! Frames of the animation as RGB pixels: the map once, then per step the
//! goals and every robot on top. Squares and discs on a cell grid are all it
//! draws, so a few loops do it; encoding is the `png` crate's (`animation.rs`).

use super::palette::{self, Rgb};
use crate::core::grid::{Cell, Coord, Grid};

/// An RGB image, row-major, 3 bytes a pixel.
#[derive(Clone)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}

impl Image {
    fn filled(width: u32, height: u32, colour: Rgb) -> Image {
        let data = [colour.0, colour.1, colour.2].repeat(width as usize * height as usize);
        Image { width, height, data }
    }

    /// The colour at a pixel (None off the image).
    pub fn pixel(&self, x: u32, y: u32) -> Option<Rgb> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let i = 3 * (y as usize * self.width as usize + x as usize);
        Some(Rgb(self.data[i], self.data[i + 1], self.data[i + 2]))
    }

    fn put(&mut self, x: u32, y: u32, c: Rgb) {
        if x < self.width && y < self.height {
            let i = 3 * (y as usize * self.width as usize + x as usize);
            self.data[i..i + 3].copy_from_slice(&[c.0, c.1, c.2]);
        }
    }

    /// Pixels `[x0, x1) × [y0, y1)` for which `inside(dx, dy)` holds, with
    /// (dx, dy) the pixel centre's offset from the rectangle's centre.
    fn fill_where(&mut self, x0: u32, y0: u32, size: u32, c: Rgb, inside: impl Fn(f64, f64) -> bool) {
        let half = size as f64 / 2.0;
        for y in y0..y0 + size {
            for x in x0..x0 + size {
                if inside((x - x0) as f64 + 0.5 - half, (y - y0) as f64 + 0.5 - half) {
                    self.put(x, y, c);
                }
            }
        }
    }
}

/// Draws one plan's frames at `cell` pixels per cell.
pub struct Painter {
    cell: u32,
    background: Image,
    goals: Vec<Coord>,
}

impl Painter {
    pub fn new(grid: &Grid, goals: &[Coord], cell: u32) -> Painter {
        let mut background = Image::filled(grid.width() * cell, grid.height() * cell, palette::FLOOR);
        for c in (0..grid.num_cells() as u32).map(Cell).filter(|&c| !grid.is_passable(c)) {
            let at = grid.coord(c);
            background.fill_where(at.x as u32 * cell, at.y as u32 * cell, cell, palette::OBSTACLE, |_, _| true);
        }
        Painter { cell, background, goals: goals.to_vec() }
    }

    pub fn size(&self) -> (u32, u32) {
        (self.background.width, self.background.height)
    }

    /// The pixel at the centre of a cell, where its robot's colour is.
    pub fn centre(&self, at: Coord) -> (u32, u32) {
        (at.x as u32 * self.cell + self.cell / 2, at.y as u32 * self.cell + self.cell / 2)
    }

    /// The map, each goal as a square outline, each robot as a disc in its
    /// colour (a full square when it is on its goal, so arrivals stand out).
    pub fn frame(&self, positions: &[Coord]) -> Image {
        let mut img = self.background.clone();
        let s = self.cell as f64;
        for (a, g) in self.goals.iter().enumerate() {
            let (outer, inner) = (0.36 * s, 0.36 * s - (0.12 * s).max(1.0));
            let ring = |dx: f64, dy: f64| dx.abs().max(dy.abs()) <= outer && dx.abs().max(dy.abs()) > inner;
            img.fill_where(g.x as u32 * self.cell, g.y as u32 * self.cell, self.cell, palette::agent(a), ring);
        }
        for (a, (p, g)) in positions.iter().zip(&self.goals).enumerate() {
            let r = (0.42 * s).max(0.75);
            let on_goal = p == g;
            let body =
                |dx: f64, dy: f64| if on_goal { dx.abs().max(dy.abs()) <= r } else { dx * dx + dy * dy <= r * r };
            img.fill_where(p.x as u32 * self.cell, p.y as u32 * self.cell, self.cell, palette::agent(a), body);
        }
        img
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robots_cover_their_cell_centre_and_leave_other_cells_alone() {
        let grid = Grid::new(3, 2, vec![true, true, false, true, true, true]).unwrap();
        let goals = [Coord::new(1, 1)];
        let p = Painter::new(&grid, &goals, 8);
        assert_eq!(p.size(), (24, 16));
        let img = p.frame(&[Coord::new(0, 0)]);
        let (x, y) = p.centre(Coord::new(0, 0));
        assert_eq!(img.pixel(x, y), Some(palette::agent(0)));
        let (x, y) = p.centre(Coord::new(2, 0));
        assert_eq!(img.pixel(x, y), Some(palette::OBSTACLE));
        // The goal is an outline: its centre stays floor until the robot arrives.
        let (x, y) = p.centre(Coord::new(1, 1));
        assert_eq!(img.pixel(x, y), Some(palette::FLOOR));
        let home = p.frame(&[Coord::new(1, 1)]);
        assert_eq!(home.pixel(x, y), Some(palette::agent(0)));
        assert_eq!(home.pixel(1, 1), Some(palette::FLOOR));
    }
}
