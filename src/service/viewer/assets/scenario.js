// MovingAI text on the page: enough of the .map format to place random agents
// (the server parses and checks the map itself), the .scen rows, and random
// agents drawn with a seeded generator so a seed gives the same fleet again.

const PASSABLE = new Set(['.', 'G', 'S']);

// {width, height, free(x, y)} from a .map file's text; throws on a bad header.
export function parseMap(text) {
  const lines = text.split(/\r?\n/);
  let width = 0;
  let height = 0;
  let i = 0;
  for (; i < lines.length; i += 1) {
    const [key, value] = lines[i].trim().split(/\s+/);
    if (key === 'height') height = Number(value);
    else if (key === 'width') width = Number(value);
    else if (key === 'map') break;
  }
  if (i === lines.length) throw new Error('the map has no `map` line');
  if (!(width > 0 && height > 0)) throw new Error('the map header needs `height` and `width`');
  const rows = lines.slice(i + 1, i + 1 + height);
  if (rows.length < height) throw new Error(`the map says height ${height} but has ${rows.length} rows`);
  return { width, height, free: (x, y) => PASSABLE.has(rows[y][x]) };
}

// The first `count` rows (all when count is empty) of a .scen file as agents.
export function parseScenario(text, count) {
  const agents = [];
  for (const raw of text.split(/\r?\n/)) {
    const line = raw.trim();
    if (!line || line.startsWith('version')) continue;
    let cols = raw.split('\t');
    if (cols.length < 8) cols = line.split(/\s+/);
    const n = cols.slice(4, 8).map(Number);
    if (cols.length < 8 || n.some((v) => !Number.isInteger(v))) {
      throw new Error(`scenario row ${agents.length + 1} is not a MovingAI row: ${line.slice(0, 60)}`);
    }
    agents.push({ start: { x: n[0], y: n[1] }, goal: { x: n[2], y: n[3] } });
    if (count && agents.length === count) break;
  }
  if (!agents.length) throw new Error('the scenario has no rows');
  return agents;
}

// mulberry32: a small seeded generator (the page needs repeatable draws, not strong randomness).
function generator(seed) {
  let a = seed >>> 0;
  return () => {
    a = (a + 0x6d2b79f5) >>> 0;
    let t = a;
    t = Math.imul(t ^ (t >>> 15), t | 1);
    t ^= t + Math.imul(t ^ (t >>> 7), t | 61);
    return ((t ^ (t >>> 14)) >>> 0) / 4294967296;
  };
}

// The cells of the largest 4-connected free component: every goal drawn there
// is reachable from every start drawn there.
function largestComponent(map) {
  const seen = new Uint8Array(map.width * map.height);
  let best = [];
  for (let s = 0; s < seen.length; s += 1) {
    const sx = s % map.width;
    const sy = Math.floor(s / map.width);
    if (seen[s] || !map.free(sx, sy)) continue;
    const cells = [s];
    seen[s] = 1;
    for (let k = 0; k < cells.length; k += 1) {
      const c = cells[k];
      const x = c % map.width;
      const y = Math.floor(c / map.width);
      for (const [nx, ny] of [[x + 1, y], [x - 1, y], [x, y + 1], [x, y - 1]]) {
        const n = ny * map.width + nx;
        if (nx >= 0 && ny >= 0 && nx < map.width && ny < map.height && !seen[n] && map.free(nx, ny)) {
          seen[n] = 1;
          cells.push(n);
        }
      }
    }
    if (cells.length > best.length) best = cells;
  }
  return best;
}

// `count` agents with distinct starts and distinct goals in the largest component.
export function randomAgents(map, count, seed) {
  const cells = largestComponent(map);
  if (count > cells.length) throw new Error(`${count} agents do not fit in ${cells.length} connected free cells`);
  const next = generator(seed);
  const pick = () => {
    const pool = cells.slice();
    for (let i = 0; i < count; i += 1) {
      const j = i + Math.floor(next() * (pool.length - i));
      [pool[i], pool[j]] = [pool[j], pool[i]];
    }
    return pool.slice(0, count).map((c) => ({ x: c % map.width, y: Math.floor(c / map.width) }));
  };
  const starts = pick();
  const goals = pick();
  return starts.map((start, i) => ({ start, goal: goals[i] }));
}
