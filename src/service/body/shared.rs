//! The parts of a request body that plans and sessions share: a map, a
//! position on it, an id, each decoded from the [`json`] tree and checked
//! with an error naming its field.

use crate::core::formats::map::{parse_map, passable_char};
use crate::core::grid::Grid;
use crate::service::body::json::{self, At, Json};
use crate::service::error::ApiError;

/// Exactly one of the two forms.
#[derive(Debug)]
pub struct MapBody {
    /// A whole MovingAI `.map` file.
    pub movingai: Option<String>,
    /// Rows of `.` (free) and `@` (obstacle), top row first.
    pub rows: Option<Vec<String>>,
}

/// MovingAI coordinates: x is the column, y the row.
#[derive(Clone, Copy, Debug)]
pub struct CoordBody {
    pub x: i64,
    pub y: i64,
}

/// Longest accepted id (of an agent, a robot).
pub const MAX_ID_LEN: usize = 128;

// What each object is, in the schema's words, for the errors about it.
const MAP: &str = "a map, an object with `movingai` (a .map file's text) or `rows`";
const ROWS: &str = "an array of strings";
const POSITION: &str = "a position, an object with integers `x` and `y`";

pub fn map_body(value: &Json, at: &At) -> Result<MapBody, ApiError> {
    let o = json::object(value, at, MAP, &["movingai", "rows"])?;
    let movingai = o.optional("movingai").map(|(v, at)| json::string(v, &at).map(str::to_owned)).transpose()?;
    let rows = match o.optional("rows") {
        None => None,
        Some((v, at)) => Some(
            json::array(v, &at, ROWS)?
                .iter()
                .enumerate()
                .map(|(i, r)| json::string(r, &at.index(i)).map(str::to_owned))
                .collect::<Result<_, _>>()?,
        ),
    };
    Ok(MapBody { movingai, rows })
}

pub fn coord_body(value: &Json, at: &At) -> Result<CoordBody, ApiError> {
    let o = json::object(value, at, POSITION, &["x", "y"])?;
    let (x, x_at) = o.required("x")?;
    let (y, y_at) = o.required("y")?;
    Ok(CoordBody { x: json::integer(x, &x_at)?, y: json::integer(y, &y_at)? })
}

/// An id named by `field` (`code` and `what` for the error): 1 to
/// [`MAX_ID_LEN`] bytes, printable.
pub fn check_id<'a>(id: &'a str, field: impl Fn() -> String, code: &str, what: &str) -> Result<&'a str, ApiError> {
    if id.is_empty() || id.len() > MAX_ID_LEN {
        return Err(ApiError::unprocessable(code, field(), format!("{what} ids must be 1 to {MAX_ID_LEN} bytes long")));
    }
    if let Some(c) = id.chars().find(|&c| c.is_control() || matches!(c, '\u{2028}' | '\u{2029}')) {
        return Err(ApiError::unprocessable(
            code,
            field(),
            format!("{what} ids must be printable; this one holds U+{:04X}", c as u32),
        ));
    }
    Ok(id)
}

/// The map of a plan or a session, of side at most `max_side`.
pub fn parse_grid(map: MapBody, max_side: u32) -> Result<Grid, ApiError> {
    let too_large = |w: u64, h: u64, field: &str| {
        ApiError::unprocessable(
            "map_too_large",
            field,
            format!("the map is {w}x{h}; this server plans on maps of side at most {max_side}"),
        )
    };
    let max = max_side as u64;
    match (map.movingai, map.rows) {
        (Some(_), Some(_)) | (None, None) => Err(ApiError::unprocessable(
            "invalid_map",
            "map",
            "give the map as exactly one of `movingai` (a .map file's text) or `rows`",
        )),
        (Some(text), None) => {
            let grid = parse_map(&text).map_err(|e| {
                ApiError::unprocessable("invalid_map", "map.movingai", format!("the map does not parse: {e}"))
            })?;
            if grid.width() as u64 > max || grid.height() as u64 > max {
                return Err(too_large(grid.width() as u64, grid.height() as u64, "map.movingai"));
            }
            Ok(grid)
        }
        (None, Some(rows)) => {
            let height = rows.len() as u64;
            let width = rows.first().map_or(0, |r| r.chars().count()) as u64;
            if height == 0 || width == 0 {
                return Err(ApiError::unprocessable("invalid_map", "map.rows", "the map has no cells"));
            }
            if width > max || height > max {
                return Err(too_large(width, height, "map.rows"));
            }
            let mut passable = Vec::with_capacity((width * height) as usize);
            for (r, row) in rows.iter().enumerate() {
                let field = format!("map.rows[{r}]");
                if row.chars().count() as u64 != width {
                    return Err(ApiError::unprocessable(
                        "invalid_map",
                        field,
                        format!("row {r} has {} cells, row 0 has {width}", row.chars().count()),
                    ));
                }
                for (c, ch) in row.chars().enumerate() {
                    let p = passable_char(ch).ok_or_else(|| {
                        ApiError::unprocessable(
                            "invalid_map",
                            format!("map.rows[{r}]"),
                            format!("column {c}: `{ch}` is not a map character (free: . G S; blocked: @ O T W)"),
                        )
                    })?;
                    passable.push(p);
                }
            }
            Grid::new(width as u32, height as u32, passable)
                .map_err(|e| ApiError::unprocessable("invalid_map", "map.rows", e.to_string()))
        }
    }
}
