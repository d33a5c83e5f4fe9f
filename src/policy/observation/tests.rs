use super::*;
use crate::core::distance::GoalDistances;
use crate::core::grid::Coord;
use crate::core::grid::Grid;

fn grid(rows: &[&str]) -> Grid {
    let h = rows.len() as u32;
    let w = rows[0].len() as u32;
    let passable = rows.iter().flat_map(|r| r.chars().map(|c| c != '@')).collect();
    Grid::new(w, h, passable).unwrap()
}

fn cell(g: &Grid, row: i32, col: i32) -> Cell {
    g.cell(Coord::new(col, row)).unwrap()
}

/// The set cells of one channel as (view row, view col), sorted.
fn ones(b: &ObservationBatch, row: usize, ch: usize) -> Vec<(usize, usize)> {
    let v = b.view();
    let mut out = Vec::new();
    for r in 0..v {
        for c in 0..v {
            if b.at(row, ch, r, c) == 1.0 {
                out.push((r, c));
            }
        }
    }
    out
}

fn encode(g: &Grid, view: usize, pos: &[Cell], goals: &[Cell], obst: &[bool], agents: &[usize]) -> ObservationBatch {
    encode_as(ObservationKind::Paper, g, view, pos, goals, obst, agents)
}

fn encode_as(
    kind: ObservationKind,
    g: &Grid,
    view: usize,
    pos: &[Cell],
    goals: &[Cell],
    obst: &[bool],
    agents: &[usize],
) -> ObservationBatch {
    let spec = ObservationSpec::new(kind, view).unwrap();
    let mut enc = Encoder::new(spec).unwrap();
    let mut b = ObservationBatch::new(spec);
    let targets = GoalDistances::new(g, goals);
    let world = World { targets: &targets, positions: pos, drawn_as_obstacles: obst };
    enc.encode(&world, agents, &mut b);
    b
}

/// 5x5 open grid, view 9 centred on (2,2): the view covers map rows/cols
/// -2..=6, so view index = map index + 2 and rows/cols 0,1,7,8 are off the map.
#[test]
fn view9_off_map_cells_and_obstacles_and_own_goal() {
    let g = grid(&[".....", ".@...", ".....", "...@.", "....."]);
    let pos = [cell(&g, 2, 2)];
    let goals = [cell(&g, 0, 4)];
    let b = encode(&g, 9, &pos, &goals, &[], &[0]);
    let mut expected = Vec::new();
    for r in 0..9usize {
        for c in 0..9usize {
            let off = !(2..7).contains(&r) || !(2..7).contains(&c);
            if off || (r, c) == (3, 3) || (r, c) == (5, 5) {
                expected.push((r, c));
            }
        }
    }
    assert_eq!(ones(&b, 0, CH_OBSTACLES), expected);
    assert_eq!(ones(&b, 0, CH_POSITIONS), vec![(4, 4)]);
    assert_eq!(ones(&b, 0, CH_OWN_GOAL), vec![(2, 6)]);
    assert!(ones(&b, 0, CH_OTHER_GOALS).is_empty());
    // d = (-2, +2): unit (-1/√2, 1/√2), length 2√2.
    let s = std::f32::consts::FRAC_1_SQRT_2;
    let v = b.vector(0);
    assert!((v[0] + s).abs() < 1e-6 && (v[1] - s).abs() < 1e-6 && (v[2] - 2.0 * 2f32.sqrt()).abs() < 1e-5);
}

/// 15x15 open grid, view 11 (half 5). Agent 0 at (7,7); agent 1 visible at
/// (9,10) with its goal far outside at (0,14) → clamped to view (0,10);
/// agent 2 outside the view at (14,0) with its goal inside at (8,8): not
/// drawn (only visible agents' goals are); agent 3 visible at (6,3) with goal
/// (13,1) → view (11→10, -1→0) = (10,0).
#[test]
fn view11_other_goals_are_clamped_and_only_visible_agents_count() {
    let g = grid(&["..............."; 15]);
    let pos = [cell(&g, 7, 7), cell(&g, 9, 10), cell(&g, 14, 0), cell(&g, 6, 3)];
    let goals = [cell(&g, 7, 7), cell(&g, 0, 14), cell(&g, 8, 8), cell(&g, 13, 1)];
    let b = encode(&g, 11, &pos, &goals, &[], &[0, 1]);
    assert_eq!(b.rows(), 2);
    assert_eq!(ones(&b, 0, CH_POSITIONS), vec![(4, 1), (5, 5), (7, 8)]);
    assert_eq!(ones(&b, 0, CH_OTHER_GOALS), vec![(0, 10), (10, 0)]);
    assert_eq!(ones(&b, 0, CH_OWN_GOAL), vec![(5, 5)]);
    assert!(ones(&b, 0, CH_OBSTACLES).is_empty());
    assert_eq!(b.vector(0), &[0.0, 0.0, 0.0]);
    // Agent 1 at (9,10): view rows 4..=14 map, cols 5..=15 (col 15 off the map).
    let off: Vec<(usize, usize)> = (0..11).map(|r| (r, 10)).collect();
    assert_eq!(ones(&b, 1, CH_OBSTACLES), off);
    // Its own goal (0,14) is outside; agent 0 (goal (7,7) → view (3,2)) is visible.
    assert!(ones(&b, 1, CH_OWN_GOAL).is_empty());
    assert_eq!(ones(&b, 1, CH_OTHER_GOALS), vec![(3, 2)]);
    assert_eq!(ones(&b, 1, CH_POSITIONS), vec![(3, 2), (5, 5)]);
}

#[test]
fn finished_agents_are_drawn_only_as_obstacles() {
    let g = grid(&["....."; 5]);
    let pos = [cell(&g, 2, 2), cell(&g, 2, 3), cell(&g, 0, 0)];
    let goals = [cell(&g, 4, 4), cell(&g, 2, 3), cell(&g, 1, 0)];
    let with = encode(&g, 9, &pos, &goals, &[false, true, false], &[0]);
    assert!(with.at(0, CH_OBSTACLES, 4, 5) == 1.0);
    assert_eq!(ones(&with, 0, CH_POSITIONS), vec![(2, 2), (4, 4)]);
    assert_eq!(ones(&with, 0, CH_OTHER_GOALS), vec![(3, 2)]);
    let without = encode(&g, 9, &pos, &goals, &[], &[0]);
    assert!(without.at(0, CH_OBSTACLES, 4, 5) == 0.0);
    assert_eq!(ones(&without, 0, CH_POSITIONS), vec![(2, 2), (4, 4), (4, 5)]);
    assert_eq!(ones(&without, 0, CH_OTHER_GOALS), vec![(3, 2), (4, 5)]);
}

#[test]
fn reuses_its_buffer_and_rejects_even_views() {
    assert_eq!(ObservationSpec::paper(8).unwrap_err(), ObservationError::BadView(8));
    let bad = ObservationSpec { kind: ObservationKind::Paper, view: 8 };
    assert_eq!(Encoder::new(bad).unwrap_err(), ObservationError::BadView(8));
    let g = grid(&["....."; 5]);
    let pos = [cell(&g, 0, 0), cell(&g, 4, 4)];
    let goals = [cell(&g, 4, 4), cell(&g, 0, 0)];
    let spec = ObservationSpec::paper(9).unwrap();
    let mut enc = Encoder::new(spec).unwrap();
    let mut b = ObservationBatch::new(spec);
    let targets = GoalDistances::new(&g, &goals);
    let world = World { targets: &targets, positions: &pos, drawn_as_obstacles: &[] };
    enc.encode(&world, &[0, 1], &mut b);
    let first = b.maps().to_vec();
    let capacity = b.maps.capacity();
    b.clear(spec);
    enc.encode(&world, &[0, 1], &mut b);
    assert_eq!(b.maps(), &first[..]);
    assert_eq!(b.maps.capacity(), capacity);
}

/// The shorter-move channels follow BFS distance around a wall, not the
/// straight line: on this map the agent at (0,0) must go down to reach
/// (0,2) behind the wall, although its goal is to the right.
///
/// ```text
/// . @ G
/// . @ .
/// . . .
/// ```
#[test]
fn cost_to_go_channels_mark_the_moves_that_shorten_the_path() {
    let g = grid(&[".@.", ".@.", "..."]);
    let pos = [cell(&g, 0, 0)];
    let goals = [cell(&g, 0, 2)];
    let b = encode_as(ObservationKind::CostToGo, &g, 9, &pos, &goals, &[], &[0]);
    assert_eq!(b.map_len(), COST_TO_GO_CHANNELS * 81);
    // The paper's channels are unchanged by the variant.
    let paper = encode(&g, 9, &pos, &goals, &[], &[0]);
    assert_eq!(&b.map(0)[..CHANNELS * 81], paper.map(0));
    // View index = map index + 4. Moves in Action::MOVES order: down, right, up, left.
    let [down, right, up, left] = [0, 1, 2, 3].map(|k| ones(&b, 0, CH_SHORTER_MOVES + k));
    // Down along the left column, right along the bottom row, up the right column.
    assert_eq!(down, vec![(4, 4), (5, 4)]);
    assert_eq!(right, vec![(6, 4), (6, 5)]);
    assert_eq!(up, vec![(5, 6), (6, 6)]);
    // Nothing moves left, and the goal itself has no shorter move.
    assert!(left.is_empty());
    assert_eq!(b.at(0, CH_SHORTER_MOVES + 2, 4, 6), 0.0);
}

/// The others'-moves channels mark, at each other agent's cell, the moves
/// that shorten *its* path; an agent on its goal and one drawn as an
/// obstacle mark none, and the observer's own moves are not among them.
#[test]
fn traffic_channels_mark_the_moves_others_want() {
    let g = grid(&["....."; 5]);
    // 0 observes from (2,2); 1 at (2,3) heads for (0,4): up or right;
    // 2 sits on its goal (1,2); 3 at (3,2) is finished, drawn as an obstacle.
    let pos = [cell(&g, 2, 2), cell(&g, 2, 3), cell(&g, 1, 2), cell(&g, 3, 2)];
    let goals = [cell(&g, 4, 0), cell(&g, 0, 4), cell(&g, 1, 2), cell(&g, 0, 0)];
    let obst = [false, false, false, true];
    let b = encode_as(ObservationKind::Traffic, &g, 9, &pos, &goals, &obst, &[0]);
    assert_eq!(b.map_len(), TRAFFIC_CHANNELS * 81);
    let c2g = encode_as(ObservationKind::CostToGo, &g, 9, &pos, &goals, &obst, &[0]);
    assert_eq!(&b.map(0)[..COST_TO_GO_CHANNELS * 81], c2g.map(0));
    // View index = map index + 2. Moves: down, right, up, left.
    let [down, right, up, left] = [0, 1, 2, 3].map(|k| ones(&b, 0, CH_OTHERS_MOVES + k));
    assert!(down.is_empty() && left.is_empty());
    assert_eq!(right, vec![(4, 5)]);
    assert_eq!(up, vec![(4, 5)]);
    assert_eq!(move_channel(CH_OTHERS_MOVES + 2), Some((CH_OTHERS_MOVES, 2)));
    assert_eq!(move_channel(CH_SHORTER_MOVES), Some((CH_SHORTER_MOVES, 0)));
    assert_eq!(move_channel(CH_OBSTACLES), None);
    assert!(ObservationKind::Traffic.extends(ObservationKind::CostToGo));
    assert!(!ObservationKind::CostToGo.extends(ObservationKind::Traffic));
}

#[test]
fn the_kind_names_round_trip() {
    for kind in [ObservationKind::Paper, ObservationKind::CostToGo, ObservationKind::Traffic] {
        assert_eq!(kind.as_str().parse::<ObservationKind>().unwrap(), kind);
        let json = serde_json::to_string(&kind).unwrap();
        assert_eq!(json, format!("\"{kind}\""));
    }
    assert!("dhc".parse::<ObservationKind>().is_err());
}
