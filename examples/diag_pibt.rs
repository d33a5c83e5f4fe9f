//! Diagnostic: stepped PIBT (distance preference, swap on) on one instance:
//! success, sum of costs, makespan, and who is not home, with their last cells.
//! usage: diag_pibt MAP_STEM [STEPS] [X0,X1,Y0,Y1 window to draw]
use himap::core::formats::folder::load_instance;
use himap::solvers::pibt::Pibt;
use himap::solvers::preference::DistancePreference;
use std::path::Path;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let stem = &args[1];
    let steps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1170);
    let inst = load_instance(Path::new(&format!("{stem}.map")), Path::new(&format!("{stem}.scen")), None).unwrap();
    let mut p = Pibt::new(&inst);
    let passes: usize = std::env::var("GUIDE").ok().and_then(|s| s.parse().ok()).unwrap_or(0);
    let t_guide = std::time::Instant::now();
    let mut pref = if passes > 0 {
        let g = himap::solvers::guidance::Guidance::spread(
            &inst,
            inst.starts(),
            passes,
            &himap::solvers::Budget::seconds(60.0),
        )
        .unwrap();
        DistancePreference::guided(0, std::sync::Arc::new(g))
    } else {
        DistancePreference::new(0)
    };
    println!("guidance {passes} passes in {:?}", t_guide.elapsed());
    let mut at = inst.starts().to_vec();
    let g = inst.grid();
    let mut hist: Vec<Vec<himap::core::Cell>> = Vec::new();
    let mut arrived_at = vec![0usize; inst.num_agents()];
    let mut first_at = vec![usize::MAX; inst.num_agents()];
    let mut waits = 0usize;
    let mut displaced = (0usize, 0usize, 0usize);
    let t0 = std::time::Instant::now();
    for t in 1..=steps {
        let order = p.order();
        let next = p.step(&at, &order, &[], &mut pref).unwrap();
        p.update_priorities(&next);
        let (mut forced, mut optional, mut nobody) = (0usize, 0usize, 0usize);
        for k in 0..at.len() {
            let goal = inst.goals()[k];
            if at[k] == goal && next[k] != goal {
                match next.iter().position(|&c| c == goal) {
                    Some(e) => {
                        let d = inst.distances().of_agent(e);
                        let better = g.neighbors(at[e]).filter(|n| d[n.index()] < d[at[e].index()]).count();
                        if better > 1 {
                            optional += 1
                        } else {
                            forced += 1
                        }
                    }
                    None => nobody += 1,
                }
            }
        }
        displaced.0 += forced;
        displaced.1 += optional;
        displaced.2 += nobody;
        at = next;
        hist.push(at.clone());
        for a in 0..at.len() {
            if at[a] != inst.goals()[a] {
                arrived_at[a] = t;
                if hist.len() >= 2 && hist[hist.len() - 2][a] == at[a] {
                    waits += 1;
                }
            } else if first_at[a] == usize::MAX {
                first_at[a] = t;
            }
        }
        if at == inst.goals() {
            break;
        }
    }
    let first: usize = first_at.iter().filter(|&&f| f != usize::MAX).sum();
    println!("sum of first arrivals {first}, waits off goal {waits}, displaced (entrant had one shortest move, had two, nobody entered) {displaced:?}");
    let home = (0..at.len()).filter(|&a| at[a] == inst.goals()[a]).count();
    let soc: usize = arrived_at.iter().sum();
    let ms = arrived_at.iter().max().unwrap();
    println!(
        "home {home}/{} soc {soc} makespan {ms} lb {} swaps {} in {:?}",
        at.len(),
        inst.sum_of_distances(),
        p.swaps(),
        t0.elapsed()
    );
    if let Some(win) = args.get(3) {
        let v: Vec<i32> = win.split(',').map(|x| x.parse().unwrap()).collect();
        for y in v[2]..=v[3] {
            let mut line = String::new();
            for x in v[0]..=v[1] {
                let c = himap::core::Coord::new(x, y);
                let cell = g.cell(c);
                let s = match cell {
                    None => "  ####".to_string(),
                    Some(cell) => match at.iter().position(|&q| q == cell) {
                        Some(a) => {
                            let gc = g.coord(inst.goals()[a]);
                            format!(
                                "{:>3}{}",
                                a,
                                if gc.x < x {
                                    '<'
                                } else if gc.x > x {
                                    '>'
                                } else if gc == c {
                                    '*'
                                } else {
                                    '|'
                                }
                            )
                        }
                        None => "     .".to_string(),
                    },
                };
                line.push_str(&format!("{:>6}", s));
            }
            println!("y={y:3} {line}");
        }
    }
    for a in 0..at.len() {
        if at[a] != inst.goals()[a] {
            let deg = g.neighbors(at[a]).count();
            println!(
                "agent {a} at {:?} goal {:?} dist {} deg {} prio {:.2} last {:?}",
                g.coord(at[a]),
                g.coord(inst.goals()[a]),
                inst.distances().get(a, at[a]),
                deg,
                p.priorities()[a],
                hist.iter()
                    .rev()
                    .take(8)
                    .map(|c| {
                        let x = g.coord(c[a]);
                        (x.x, x.y)
                    })
                    .collect::<Vec<_>>()
            );
        }
    }
}
