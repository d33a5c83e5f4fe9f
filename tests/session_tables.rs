//! A lifelong session's goal tables and the work of its steps (issue 39):
//! distances stay exact on maps past `u16`, every table alive counts against
//! the session's bound (and the state says how many there are), the
//! session's heap stays within what its footprint estimates, and posts,
//! assignments and the first tables run within deadlines.
//!
//! The heap is measured by counting this thread's allocations (a session
//! runs on its caller's thread), so tests running beside each other do not
//! disturb the figures.

mod common;

use common::lifelong::lifelong_problem as problem;
use common::RandomLogits;
use himap::core::distance::bfs;
use himap::core::lifelong::replay;
use himap::core::{Cell, Grid};
use himap::planner::lifelong::{Session, SessionConfig, SessionFootprint, SessionOptions};
use himap::planner::Mode;
use himap::policy::BatchPolicy;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Arc;
use std::time::Instant;

/// The system allocator, counting per thread the bytes live, their peak, and
/// the live allocations of one watched size (a goal table's).
struct Counting;

thread_local! {
    static LIVE: std::cell::Cell<isize> = const { std::cell::Cell::new(0) };
    static PEAK: std::cell::Cell<isize> = const { std::cell::Cell::new(0) };
    static WATCH: std::cell::Cell<(usize, isize)> = const { std::cell::Cell::new((0, 0)) };
}

fn note(size: usize, sign: isize) {
    let _ = LIVE.try_with(|live| {
        let now = live.get() + sign * size as isize;
        live.set(now);
        let _ = PEAK.try_with(|peak| peak.set(peak.get().max(now)));
    });
    let _ = WATCH.try_with(|w| {
        let (watched, count) = w.get();
        if watched == size {
            w.set((watched, count + sign));
        }
    });
}

// SAFETY: every call goes straight to the system allocator; the counting
// touches only const-initialised thread-locals, which allocate nothing.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = System.alloc(layout);
        if !p.is_null() {
            note(layout.size(), 1);
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let p = System.alloc_zeroed(layout);
        if !p.is_null() {
            note(layout.size(), 1);
        }
        p
    }

    unsafe fn dealloc(&self, p: *mut u8, layout: Layout) {
        System.dealloc(p, layout);
        note(layout.size(), -1);
    }

    unsafe fn realloc(&self, p: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let q = System.realloc(p, layout, new_size);
        if !q.is_null() {
            note(layout.size(), -1);
            note(new_size, 1);
        }
        q
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// This thread's live heap bytes.
fn live() -> isize {
    LIVE.with(|l| l.get())
}

/// Starts a new peak from now; returns the live bytes now.
fn reset_peak() -> isize {
    let now = live();
    PEAK.with(|p| p.set(now));
    now
}

fn peak() -> isize {
    PEAK.with(|p| p.get())
}

/// Counts the live allocations of `size` bytes from now on (0 at first).
fn watch(size: usize) {
    WATCH.with(|w| w.set((size, 0)));
}

fn watched() -> isize {
    WATCH.with(|w| w.get().1)
}

/// A serpentine corridor: `corridors` rows of `width` cells, joined at
/// alternate ends by gaps in the walls between them. One path through
/// `corridors × width + corridors − 1` free cells.
fn serpentine(width: u32, corridors: u32) -> Grid {
    let height = 2 * corridors - 1;
    let passable = (0..height)
        .flat_map(|y| {
            (0..width).map(move |x| {
                let gap_x = if (y / 2) % 2 == 0 { width - 1 } else { 0 };
                y % 2 == 0 || x == gap_x
            })
        })
        .collect();
    Grid::new(width, height, passable).unwrap()
}

#[test]
fn cost_to_go_is_exact_past_u16_and_a_far_errand_draws_the_robot() {
    // 80 199 free cells; the far end is 80 198 steps from the start.
    let grid = Arc::new(serpentine(400, 200));
    let start = Cell(0);
    let from_start = bfs(&grid, start);
    let far = grid.passable_cells().max_by_key(|c| from_start[c.index()]).unwrap();
    assert_eq!(from_start[far.index()], 80_198);
    let options = SessionOptions { flow: None, ..SessionOptions::default() };
    let mut session = Session::new(grid.clone(), &[start], vec![vec![far]], 1, options).unwrap();
    session.prepare();
    let exact = bfs(&grid, far);
    for cell in grid.passable_cells() {
        assert_eq!(session.cost_to_go(0, cell), exact[cell.index()], "{cell:?}");
    }
    for t in 1..=30u32 {
        session.step(None).unwrap();
        assert_eq!(session.cost_to_go(0, session.positions()[0]), 80_198 - t, "a step nearer at every step");
    }
}

#[test]
fn tables_alive_stay_within_the_bound_and_robots_waiting_for_room_get_theirs() {
    // 24 robots, each task on its own cells, room for 6 tables: robots wait
    // for room, and every table alive (counted by its allocation) is one the
    // state reports.
    let (grid, starts, tasks) = problem(11, 40, 24, 600);
    let table = 2 * grid.free_count();
    let options = SessionOptions { table_cache_bytes: 6 * table, seed: 11, ..SessionOptions::default() };
    let mut session = Session::new(grid.clone(), &starts, tasks.clone(), 24, options).unwrap();
    // A table is one shared slice of u16: its allocation holds the two
    // reference counts, then the distances.
    let counts = Layout::new::<[usize; 2]>();
    let (shared, _) = counts.extend(Layout::array::<u16>(grid.free_count()).unwrap()).unwrap();
    watch(shared.pad_to_align().size());
    session.prepare();
    let mut finished_by = vec![0usize; 24];
    let mut most_waiting = 0;
    let mut steps_seconds = Vec::new();
    let mut positions = vec![session.positions().to_vec()];
    let mut assignments = vec![Vec::new(); 24];
    for (r, task) in session.initial_assignments() {
        assignments[r].push((0, Some(task)));
    }
    for _ in 0..600 {
        let report = session.step(None).unwrap();
        steps_seconds.push(report.seconds);
        let used = session.table_use();
        assert!(used.bytes <= 6 * table && used.cached <= 6, "{used:?}");
        assert_eq!(watched(), used.cached as isize, "the state counts every table alive ({used:?})");
        assert!(used.held <= used.cached);
        most_waiting = most_waiting.max(used.waiting);
        for &(r, _) in &report.finished {
            finished_by[r] += 1;
        }
        for &(r, task) in &report.assigned {
            assignments[r].push((report.t, Some(task)));
        }
        positions.push(session.positions().to_vec());
    }
    let seconds: f64 = steps_seconds.iter().sum();
    eprintln!(
        "600 steps of 24 robots, room for 6 tables: {:.1} us a step, {} tasks",
        seconds / 600.0 * 1e6,
        session.tasks_finished()
    );
    assert!(most_waiting > 0, "the bound made robots wait");
    assert!(finished_by.iter().all(|&k| k > 0), "every robot finished a task: {finished_by:?}");
    let run = himap::core::lifelong::LifelongRun {
        positions,
        headings: None,
        assignments,
        claimed_finished: session.tasks_finished(),
        claimed_errands: None,
    };
    let replayed = replay(&grid, &starts, &tasks, 24, &run).expect("a valid run");
    assert_eq!(replayed.finished.len(), session.tasks_finished());
}

#[test]
fn a_session_heap_stays_within_its_footprint() {
    // (map side, robots, tasks, shielded): the map, the robots, the tasks
    // and the policy's buffers each grown in turn.
    let cases = [
        (48, 40, 300, false),
        (96, 40, 300, false),
        (160, 40, 300, false),
        (96, 400, 300, false),
        (96, 1200, 1500, false),
        (160, 400, 300, false),
        (256, 400, 300, false),
        (96, 40, 12_000, false),
        (96, 400, 300, true),
    ];
    let mut misses = Vec::new();
    for (side, robots, tasks, shielded) in cases {
        let base = reset_peak();
        let (grid, starts, tasks) = problem(5, side, robots, tasks);
        let errands = tasks.iter().map(Vec::len).sum();
        let (options, mut policy) = if shielded {
            let policy = RandomLogits(ChaCha8Rng::seed_from_u64(5), 11);
            let config = SessionConfig { mode: Mode::Shielded, ..SessionConfig::default() };
            let options = config.options(policy.spec(), SessionOptions::default().table_cache_bytes).unwrap();
            (options, Some(policy))
        } else {
            (SessionOptions::default(), None)
        };
        let footprint = SessionFootprint::estimate(&grid, robots, errands, &options);
        // Every task open from the start, as the service opens them.
        let pool = tasks.len();
        let mut session = Session::new(grid.clone(), &starts, tasks, pool, options).unwrap();
        // The heap beside the tables: per phase, its peak less the tables
        // alive then (at most the larger of their figures at either end).
        let mut beside = peak() - base;
        let mut tables_before = session.table_use().bytes as isize;
        reset_peak();
        session.prepare();
        let mut tables_most = 0;
        for step in 0..=20 {
            let tables_after = session.table_use().bytes as isize;
            beside = beside.max(peak() - base - tables_before.max(tables_after));
            tables_most = tables_most.max(tables_after);
            tables_before = tables_after;
            if step < 20 {
                reset_peak();
                session.step(policy.as_mut().map(|p| p as &mut dyn BatchPolicy)).unwrap();
            }
        }
        let estimate = footprint.base_bytes() as isize;
        eprintln!(
            "side {side} robots {robots} errands {errands} shielded {shielded}: beside the tables {beside} B \
             (estimate {estimate}), tables {tables_most} B of {} reachable; per cell {:.1}, per robot {:.0}",
            footprint.tables_reachable * footprint.table_bytes,
            beside as f64 / grid.num_cells() as f64,
            beside as f64 / robots as f64,
        );
        if beside > estimate || estimate > 3 * beside {
            misses.push(format!(
                "side {side}, {robots} robots, {errands} errands: {beside} B measured, {estimate} B estimated"
            ));
        }
        assert!(tables_most as u64 <= footprint.tables_reachable * footprint.table_bytes);
        drop(session);
        drop(grid);
    }
    assert!(misses.is_empty(), "the estimate is under the heap, or over thrice it: {misses:#?}");
}

#[test]
fn posted_tasks_are_measured_by_the_steps_one_at_least_each() {
    // No time at all: the post searches nothing, and each step measures one.
    // Robots on far goals (parked: no time for tables) take no tasks, so the
    // open tasks stay as posted.
    let (grid, starts, _) = problem(3, 24, 4, 0);
    let options = SessionOptions { step_seconds: 0.0, flow: None, ..SessionOptions::default() };
    let mut session = Session::new(grid.clone(), &starts, Vec::new(), 0, options).unwrap();
    let cells: Vec<Cell> = grid.passable_cells().filter(|c| !starts.contains(c)).collect();
    let goals: Vec<(usize, Option<Cell>)> = (0..4).map(|r| (r, Some(cells[cells.len() - 1 - r]))).collect();
    session.set_goals(&goals).unwrap();
    let tasks: Vec<Vec<Cell>> = (0..5).map(|k| vec![cells[k * 7], cells[k * 11 + 3]]).collect();
    let ids = session.post_tasks(tasks).unwrap();
    assert_eq!((ids.len(), session.open_tasks(), session.tasks_unmeasured()), (5, 5, 5));
    for left in (0..5).rev() {
        session.step(None).unwrap();
        assert_eq!(session.tasks_unmeasured(), left, "one a step when the budget is spent");
        assert_eq!(session.open_tasks(), 5);
    }
}

#[test]
fn with_no_time_left_a_step_assigns_one_robot_and_the_next_step_goes_on_from_there() {
    // Zero budget: each step measures one posted task and serves one robot
    // (no table is computed, so robots keep what they take), in turn.
    let (grid, starts, _) = problem(9, 24, 6, 0);
    let options = SessionOptions { step_seconds: 0.0, flow: None, ..SessionOptions::default() };
    let mut session = Session::new(grid, &starts, Vec::new(), 0, options).unwrap();
    let posted = session.post_tasks((0..6).map(|k| vec![starts[(k + 1) % 6]]).collect()).unwrap();
    let mut assigned_at = vec![None; 6];
    for _ in 0..8 {
        let report = session.step(None).unwrap();
        assert!(report.assigned.len() <= 1, "one search a step: {:?}", report.assigned);
        for &(r, task) in &report.assigned {
            assert!(posted.contains(&task));
            assigned_at[r].get_or_insert(report.t);
        }
    }
    assert_eq!(assigned_at, [1, 2, 3, 4, 5, 6].map(Some));
}

#[test]
fn prepare_past_its_deadline_computes_nothing_and_the_steps_do_it() {
    let (grid, starts, tasks) = problem(4, 24, 8, 200);
    let session = |seed| {
        let options = SessionOptions { seed, ..SessionOptions::default() };
        Session::new(grid.clone(), &starts, tasks.clone(), 8, options).unwrap()
    };
    // Past its deadline, one task is measured and given, and no table or
    // guide computed; the steps do the rest within their budgets.
    let mut late = session(4);
    late.prepare_by(Some(Instant::now()));
    assert_eq!(late.initial_assignments().len(), 1);
    let used = late.table_use();
    assert_eq!((used.computed, used.waiting), (0, 1), "the robot with a task waits for its table");
    assert_eq!(late.guides_planned(), 0);
    let first = late.step(None).unwrap();
    assert!(first.assigned.len() >= 7, "the others take theirs at the first step's end");
    let second = late.step(None).unwrap();
    assert!(late.table_use().waiting <= second.assigned.len(), "and their tables at the next");
    // With time for all, prepare_by is prepare: the same run step for step.
    let (mut a, mut b) = (session(4), session(4));
    a.prepare();
    b.prepare_by(Some(Instant::now() + std::time::Duration::from_secs(60)));
    for _ in 0..50 {
        a.step(None).unwrap();
        b.step(None).unwrap();
        assert_eq!(a.positions(), b.positions());
    }
}
