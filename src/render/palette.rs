//! Colours: one per agent and the map's two. The viewer page computes the
//! same agent colours (`agentColour` in `src/service/viewer/assets/draw.js`),
//! so a robot has one colour in the browser, the SVG and the animation.

/// An sRGB colour.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rgb(pub u8, pub u8, pub u8);

impl Rgb {
    pub fn hex(self) -> String {
        format!("#{:02x}{:02x}{:02x}", self.0, self.1, self.2)
    }
}

pub const FLOOR: Rgb = Rgb(0xf4, 0xf4, 0xf1);
pub const OBSTACLE: Rgb = Rgb(0x3b, 0x40, 0x48);

/// The golden angle in degrees: successive agents land far apart on the hue
/// circle whatever their number, so neighbours in id order never look alike.
const GOLDEN_ANGLE: f64 = 137.507_764;
const SATURATION: f64 = 0.70;
const LIGHTNESS: f64 = 0.48;

/// Agent `i`'s colour: its hue steps around the circle by the golden angle,
/// at a saturation and lightness that stand out on both map colours.
pub fn agent(i: usize) -> Rgb {
    let hue = (i as f64 * GOLDEN_ANGLE) % 360.0;
    hsl(hue, SATURATION, LIGHTNESS)
}

/// HSL to sRGB (CSS Color 4's formula, which the browser applies to `hsl()`).
fn hsl(hue: f64, s: f64, l: f64) -> Rgb {
    let f = |n: f64| {
        let k = (n + hue / 30.0) % 12.0;
        let a = s * l.min(1.0 - l);
        let v = l - a * (k - 3.0).min(9.0 - k).clamp(-1.0, 1.0);
        (v * 255.0).round() as u8
    };
    Rgb(f(0.0), f(8.0), f(4.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hsl_matches_css_reference_points() {
        assert_eq!(hsl(0.0, 1.0, 0.5), Rgb(255, 0, 0));
        assert_eq!(hsl(120.0, 1.0, 0.5), Rgb(0, 255, 0));
        assert_eq!(hsl(240.0, 1.0, 0.25), Rgb(0, 0, 128));
        assert_eq!(hsl(60.0, 0.0, 0.5), Rgb(128, 128, 128));
    }

    #[test]
    fn agent_colours_differ_from_each_other_and_the_map() {
        let colours: Vec<Rgb> = (0..32).map(agent).collect();
        for (i, a) in colours.iter().enumerate() {
            assert_ne!(*a, FLOOR);
            assert_ne!(*a, OBSTACLE);
            for b in &colours[i + 1..] {
                assert_ne!(a, b);
            }
        }
    }
}
