//! A hand-written SVG line chart (success rate against agent count, one line
//! per configuration, like the paper's figure). SVG text is all it takes, so no
//! plotting crate.

use crate::planner::eval::Summary;

const COLORS: [&str; 6] = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b"];

pub fn success_svg(summaries: &[Summary]) -> String {
    let (w, h) = (640.0, 420.0);
    let (left, right, top, bottom) = (64.0, 170.0, 30.0, 56.0);
    let (pw, ph) = (w - left - right, h - top - bottom);
    let mut configs: Vec<&str> = Vec::new();
    for s in summaries {
        if !configs.contains(&s.config.as_str()) {
            configs.push(&s.config);
        }
    }
    let mut xs: Vec<f64> = summaries.iter().map(|s| s.mean_agents).collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    // Agent counts double from folder to folder: a log₂ axis spaces them evenly.
    let lx = |a: f64| a.max(1.0).log2();
    let (x0, x1) = (xs.first().map_or(0.0, |&a| lx(a)), xs.last().map_or(1.0, |&a| lx(a)));
    let span = if x1 > x0 { x1 - x0 } else { 1.0 };
    let px = |a: f64| left + (lx(a) - x0) / span * pw;
    let py = |v: f64| top + (1.0 - v) * ph;
    let mut out = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
    );
    for i in 0..=5 {
        let v = i as f64 / 5.0;
        out += &format!(
            "<line x1=\"{left}\" x2=\"{}\" y1=\"{y}\" y2=\"{y}\" stroke=\"#ddd\"/><text x=\"{}\" y=\"{}\" text-anchor=\"end\">{:.0}%</text>\n",
            left + pw,
            left - 6.0,
            py(v) + 4.0,
            v * 100.0,
            y = py(v)
        );
    }
    for &a in &xs {
        out += &format!("<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{a:.0}</text>\n", px(a), top + ph + 18.0);
    }
    out += &format!(
        "<rect x=\"{left}\" y=\"{top}\" width=\"{pw}\" height=\"{ph}\" fill=\"none\" stroke=\"black\"/>\n<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">agents</text>\n<text x=\"16\" y=\"{}\" transform=\"rotate(-90 16 {})\" text-anchor=\"middle\">success (solid: agents, dashed: all agents)</text>\n",
        left + pw / 2.0,
        h - 14.0,
        top + ph / 2.0,
        top + ph / 2.0
    );
    for (i, c) in configs.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        // Solid: the paper's success rate; dashed: all-agents success.
        for (dash, metric) in [("", 0), ("6,4", 1)] {
            let mut pts: Vec<(f64, f64, f64)> = summaries
                .iter()
                .filter(|s| s.config == *c)
                .map(|s| {
                    let e = if metric == 0 { &s.success_rate } else { &s.all_agents_success };
                    (s.mean_agents, e.mean, e.ci95)
                })
                .collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            let path: Vec<String> = pts.iter().map(|&(a, v, _)| format!("{:.1},{:.1}", px(a), py(v))).collect();
            out += &format!(
                "<polyline fill=\"none\" stroke=\"{color}\" stroke-width=\"2\" stroke-dasharray=\"{dash}\" points=\"{}\"/>\n",
                path.join(" ")
            );
            for &(a, v, ci) in &pts {
                out += &format!(
                    "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"3\" fill=\"{color}\"/><line x1=\"{x:.1}\" x2=\"{x:.1}\" y1=\"{:.1}\" y2=\"{:.1}\" stroke=\"{color}\"/>\n",
                    px(a),
                    py(v),
                    py((v + ci).min(1.0)),
                    py((v - ci).max(0.0)),
                    x = px(a)
                );
            }
        }
        let ly = top + 14.0 + i as f64 * 18.0;
        out += &format!(
            "<line x1=\"{}\" x2=\"{}\" y1=\"{ly}\" y2=\"{ly}\" stroke=\"{color}\" stroke-width=\"2\"/><text x=\"{}\" y=\"{}\">{}</text>\n",
            left + pw + 12.0,
            left + pw + 32.0,
            left + pw + 38.0,
            ly + 4.0,
            escape(c)
        );
    }
    out + "</svg>\n"
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}
