//! The viewer's files, compiled into the binary (`include_str!`), so the
//! page works on a machine without internet and always matches its server.
//! One HTML page serves both views (the start page at `/`, a plan at
//! `/plans/{id}/view`): the start page submits a plan and turns into its
//! viewer in place, keeping the plan's stream (and so the plan) alive.
//!
//! | file | job |
//! |---|---|
//! | `app.html`, `style.css` | the page and its look |
//! | `app.js` | picks the view from the address |
//! | `api.js` | the bearer token and authenticated `fetch` |
//! | `sse.js` | reads `text/event-stream` from a `fetch` body; follows a plan, resuming with `Last-Event-ID` |
//! | `scenario.js` | MovingAI map and scenario text, random agents |
//! | `start.js` | the start page: the plan list and the submit form |
//! | `player.js` | the timeline: steps received, the play head, speed |
//! | `draw.js` | the canvas: map, goals, trails, robots, ids |
//! | `view.js` | the viewer: loads a plan, wires controls, exposes `window.__viewer` |

use std::sync::LazyLock;

/// One embedded file.
pub struct Asset {
    pub name: &'static str,
    pub content_type: &'static str,
    pub body: &'static str,
}

macro_rules! asset {
    ($name:literal, $type:expr) => {
        Asset { name: $name, content_type: $type, body: include_str!(concat!("assets/", $name)) }
    };
}

const JS: &str = "text/javascript; charset=utf-8";

/// Everything under `/viewer/` but `examples.json`.
pub const ASSETS: &[Asset] = &[
    asset!("style.css", "text/css; charset=utf-8"),
    asset!("app.js", JS),
    asset!("api.js", JS),
    asset!("sse.js", JS),
    asset!("scenario.js", JS),
    asset!("start.js", JS),
    asset!("player.js", JS),
    asset!("draw.js", JS),
    asset!("view.js", JS),
    asset!("session.js", JS),
];

/// The page of both views.
pub const PAGE: &str = include_str!("assets/app.html");

/// `examples.json`: the shipped example instance, which the start page
/// offers as its first choice. The files are copies of `examples/demo.*`
/// under `assets/` because the image build copies `src/` but not
/// `examples/`; `tests/api/view.rs` checks that the copies stay equal.
static EXAMPLES: LazyLock<String> = LazyLock::new(|| {
    serde_json::json!({"examples": [{
        "name": "demo",
        "title": "examples/demo (8x6, 3 agents)",
        "map": include_str!("assets/examples/demo.map"),
        "scen": include_str!("assets/examples/demo.scen"),
    }]})
    .to_string()
});

/// What the page may load: its own origin only, no inline script, nothing
/// from the internet, not framed by other sites.
pub const CONTENT_SECURITY_POLICY: &str = "default-src 'none'; script-src 'self'; style-src 'self'; \
     connect-src 'self'; img-src 'self' data:; base-uri 'none'; form-action 'none'; frame-ancestors 'none'";

/// The file named `name` under `/viewer/`: its content type and body.
pub fn asset(name: &str) -> Option<(&'static str, &'static str)> {
    if name == "examples.json" {
        return Some(("application/json", EXAMPLES.as_str()));
    }
    ASSETS.iter().find(|a| a.name == name).map(|a| (a.content_type, a.body))
}
