#!/usr/bin/env python3
"""Generated lifelong problems in the LoRR 2024 layout, for tuning session
planning without touching the shared test problems.

    scripts/gen-lifelong.py OUT_DIR --layout warehouse|sortation|random \
        --rows R --cols C --robots N [--tasks K] [--seed S]
        [--errands layout|uniform] [--reveal R]

warehouse: blocks of shelves (2 rows deep) separated by one-cell aisles,
inside a three-cell ring road, with drop-off stations along the left and
right ends; each task picks at a cell beside a shelf, then drops at a
station. sortation: an open floor of single-cell chutes on a lattice, with
induction stations on the left and right ends; each task loads at a
station, then drops beside a chute. random: a fifth of the cells blocked
at random (pockets and dead ends, as on the benchmark's random maps), the
largest connected part kept; each task has two errands anywhere on it.
Robots start on distinct free cells. `--errands uniform` replaces the
layout's errands by one errand a task, uniform over the free cells (POGEMA's
lifelong goals); `--reveal 1` reveals one task per robot. The kit's greedy
rule then gives each free robot the nearest open task: all robots choose
among all the first tasks, and robots that finish in the same step share
out the tasks revealed in it. Trips are shorter than POGEMA's, which hands
each agent its own next random goal.
Writes NAME.map, NAME.agents, NAME.tasks and NAME.json (NAME from the
layout, size and robots).
"""
import argparse
import json
import os
import random

VERSION = "# version for LoRR 2024"


def warehouse(rows, cols):
    grid = [["." for _ in range(cols)] for _ in range(rows)]
    ring = 3
    # Shelf blocks: 2 rows deep, 6 cells wide, with 1-cell aisles between.
    r = ring
    while r + 2 <= rows - ring:
        c = ring + 2
        while c + 6 <= cols - ring - 2:
            for dr in range(2):
                for dc in range(6):
                    grid[r + dr][c + dc] = "@"
            c += 7
        r += 3
    picks = [(y, x) for y in range(rows) for x in range(cols) if grid[y][x] == "."
             and any(0 <= y + dy < rows and grid[y + dy][x] == "@" for dy in (-1, 1))]
    stations = [(y, x) for y in range(ring, rows - ring, 2) for x in (0, cols - 1)]
    return grid, lambda rng: [rng.choice(picks), rng.choice(stations)]


def sortation(rows, cols):
    grid = [["." for _ in range(cols)] for _ in range(rows)]
    chutes = []
    for y in range(3, rows - 3, 2):
        for x in range(5, cols - 5, 2):
            grid[y][x] = "@"
            chutes.append((y, x))
    beside = [(y, x + 1) for (y, x) in chutes]
    stations = [(y, x) for y in range(1, rows - 1, 2) for x in (0, cols - 1)]
    return grid, lambda rng: [rng.choice(stations), rng.choice(beside)]


def random_floor(rows, cols, seed):
    """Obstacles on a fifth of the cells at random, like the benchmark's
    random maps (dead-end pockets included); only the largest connected
    part stays free. Each task: two errands anywhere on it."""
    rng = random.Random(seed ^ 0x5EED)
    grid = [["@" if rng.random() < 0.2 else "." for _ in range(cols)] for _ in range(rows)]
    part, best = {}, []
    for y0 in range(rows):
        for x0 in range(cols):
            if grid[y0][x0] != "." or (y0, x0) in part:
                continue
            todo, cells = [(y0, x0)], []
            part[(y0, x0)] = True
            while todo:
                y, x = todo.pop()
                cells.append((y, x))
                for n in ((y + 1, x), (y - 1, x), (y, x + 1), (y, x - 1)):
                    if 0 <= n[0] < rows and 0 <= n[1] < cols and grid[n[0]][n[1]] == "." and n not in part:
                        part[n] = True
                        todo.append(n)
            if len(cells) > len(best):
                best = cells
    keep = set(best)
    for y in range(rows):
        for x in range(cols):
            if (y, x) not in keep:
                grid[y][x] = "@"
    return grid, lambda rng: [rng.choice(best), rng.choice(best)]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--layout", choices=["warehouse", "sortation", "random"], required=True)
    ap.add_argument("--rows", type=int, required=True)
    ap.add_argument("--cols", type=int, required=True)
    ap.add_argument("--robots", type=int, required=True)
    ap.add_argument("--tasks", type=int, default=100000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--errands", choices=["layout", "uniform"], default="layout")
    ap.add_argument("--reveal", type=float, default=1.5)
    a = ap.parse_args()
    rng = random.Random(a.seed)
    if a.layout == "random":
        grid, task = random_floor(a.rows, a.cols, a.seed)
    else:
        grid, task = (warehouse if a.layout == "warehouse" else sortation)(a.rows, a.cols)
    errands = "" if a.errands == "layout" else f"_{a.errands}"
    name = f"gen_{a.layout}{errands}_{a.rows}x{a.cols}_{a.robots}_s{a.seed}"
    os.makedirs(a.out, exist_ok=True)
    loc = lambda yx: yx[0] * a.cols + yx[1]
    with open(os.path.join(a.out, name + ".map"), "w") as f:
        f.write(f"type octile\nheight {a.rows}\nwidth {a.cols}\nmap\n")
        f.write("".join("".join(row) + "\n" for row in grid))
    free = [(y, x) for y in range(a.rows) for x in range(a.cols) if grid[y][x] == "."]
    if a.errands == "uniform":
        task = lambda rng: [rng.choice(free)]
    if a.robots > len(free):
        raise SystemExit(f"{a.robots} robots on {len(free)} free cells")
    with open(os.path.join(a.out, name + ".agents"), "w") as f:
        f.write(f"{VERSION}\n{a.robots}\n")
        f.write("".join(f"{loc(c)}\n" for c in rng.sample(free, a.robots)))
    with open(os.path.join(a.out, name + ".tasks"), "w") as f:
        f.write(f"{VERSION}\n{a.tasks}\n")
        for _ in range(a.tasks):
            f.write(",".join(str(loc(c)) for c in task(rng)) + "\n")
    problem = {"mapFile": name + ".map", "agentFile": name + ".agents", "teamSize": a.robots,
               "taskFile": name + ".tasks", "numTasksReveal": a.reveal, "version": "2024 LoRR"}
    with open(os.path.join(a.out, name + ".json"), "w") as f:
        json.dump(problem, f, indent=4)
    print(os.path.join(a.out, name + ".json"))


if __name__ == "__main__":
    main()
