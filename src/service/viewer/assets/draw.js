// The canvas: the map and goals painted once into an offscreen canvas, then
// per frame that image, each robot's short trail, the robots (a disc, a
// square once on its goal, with a notch the way it faces in the rotation
// model) and, when cells are large enough, their ids.
// One canvas, no DOM node per cell or robot, so 800 robots on a 170x84
// warehouse stay smooth.

const FLOOR = 'rgb(244,244,241)';
const OBSTACLE = 'rgb(59,64,72)';
const TRAIL_STEPS = 6;
const LABEL_MIN_CELL_PX = 14;
const HEADING_INK = 'rgb(20,20,20)';
// Unit steps of LoRR's headings, 0 east, 1 south, 2 west, 3 north (y down).
const HEADING_STEPS = [[1, 0], [0, 1], [-1, 0], [0, -1]];
export const HEADING_LETTERS = 'ESWN';

// Agent i's colour: the same formula as the Rust renderer's
// (src/render/palette.rs): hue stepped by the golden angle, HSL 70 % / 48 %.
export function agentColour(i) {
  const hue = (i * 137.507764) % 360;
  const s = 0.7;
  const l = 0.48;
  const f = (n) => {
    const k = (n + hue / 30) % 12;
    const a = s * Math.min(l, 1 - l);
    return Math.round(255 * (l - a * Math.max(-1, Math.min(k - 3, 9 - k, 1))));
  };
  return [f(0), f(8), f(4)];
}

export class Renderer {
  // instance: GET /plans/{id}/instance's document.
  constructor(canvas, instance) {
    this.canvas = canvas;
    this.ctx = canvas.getContext('2d', { alpha: false });
    this.map = instance.map;
    this.agents = instance.agents;
    this.colours = this.agents.map((_, i) => `rgb(${agentColour(i).join(',')})`);
    // A session's robots have no fixed goal (`goal: null`): none is drawn.
    this.goals = new Int16Array(this.agents.flatMap((a) => (a.goal ? [a.goal.x, a.goal.y] : [-1, -1])));
    this.cell = 1; // CSS pixels per cell
    this.background = document.createElement('canvas');
    this.drawn = new Float32Array(2 * this.agents.length); // last drawn positions, in cells
    this.drawnTime = -1;
  }

  // Fits the map into a box of CSS pixels; repaints the background.
  fit(width, height) {
    const dpr = window.devicePixelRatio || 1;
    const fitted = Math.min(width / this.map.width, height / this.map.height);
    // Whole pixels per cell when there is room, so cell edges stay crisp.
    this.cell = fitted >= 2 ? Math.floor(fitted) : fitted;
    this.scale = this.cell * dpr;
    const w = Math.max(1, Math.round(this.map.width * this.scale));
    const h = Math.max(1, Math.round(this.map.height * this.scale));
    for (const c of [this.canvas, this.background]) {
      c.width = w;
      c.height = h;
    }
    this.canvas.style.width = `${w / dpr}px`;
    this.canvas.style.height = `${h / dpr}px`;
    // Centred in its box.
    this.canvas.style.left = `${Math.max(0, (width - w / dpr) / 2)}px`;
    this.canvas.style.top = `${Math.max(0, (height - h / dpr) / 2)}px`;
    this.ctx = this.canvas.getContext('2d', { alpha: false });
    this.paintBackground();
  }

  paintBackground() {
    const g = this.background.getContext('2d');
    g.setTransform(this.scale, 0, 0, this.scale, 0, 0);
    g.fillStyle = FLOOR;
    g.fillRect(0, 0, this.map.width, this.map.height);
    g.fillStyle = OBSTACLE;
    this.map.rows.forEach((row, y) => {
      // One rectangle per run of obstacles.
      for (let x = 0; x < row.length; x += 1) {
        if (row[x] !== '@') continue;
        const start = x;
        while (x < row.length && row[x] === '@') x += 1;
        g.fillRect(start, y, x - start, 1);
      }
    });
    g.lineWidth = Math.max(0.12, 1 / this.scale);
    this.agents.forEach((a, i) => {
      if (!a.goal) return;
      g.strokeStyle = this.colours[i];
      g.strokeRect(this.goals[2 * i] + 0.2, this.goals[2 * i + 1] + 0.2, 0.6, 0.6);
    });
  }

  // Draws the timeline at its play head.
  draw(timeline) {
    const ctx = this.ctx;
    const n = this.agents.length;
    const t = timeline.time;
    const i0 = Math.floor(t);
    const i1 = Math.min(timeline.last, i0 + 1);
    const f = t - i0;
    const a = timeline.positions[i0];
    const b = timeline.positions[i1];
    const home = timeline.atGoal[f < 0.5 ? i0 : i1];
    // The rotation model's headings (index into HEADING_STEPS), if any.
    const facing = timeline.headings ? timeline.headings[f < 0.5 ? i0 : i1] : null;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.drawImage(this.background, 0, 0);
    ctx.setTransform(this.scale, 0, 0, this.scale, 0, 0);
    for (let i = 0; i < n; i += 1) {
      this.drawn[2 * i] = a[2 * i] + (b[2 * i] - a[2 * i]) * f;
      this.drawn[2 * i + 1] = a[2 * i + 1] + (b[2 * i + 1] - a[2 * i + 1]) * f;
    }
    this.drawTrails(timeline, i0);
    for (let i = 0; i < n; i += 1) {
      const x = this.drawn[2 * i] + 0.5;
      const y = this.drawn[2 * i + 1] + 0.5;
      ctx.fillStyle = this.colours[i];
      if (home[i]) {
        ctx.fillRect(x - 0.42, y - 0.42, 0.84, 0.84);
      } else {
        ctx.beginPath();
        ctx.arc(x, y, 0.42, 0, 2 * Math.PI);
        ctx.fill();
      }
      if (facing && facing[i] < 4) this.drawHeading(x, y, facing[i]);
    }
    if (this.cell >= LABEL_MIN_CELL_PX) this.drawLabels();
    this.drawnTime = t;
  }

  // A dark notch from the robot's middle towards its edge, the way it faces.
  drawHeading(x, y, heading) {
    const ctx = this.ctx;
    const [dx, dy] = HEADING_STEPS[heading];
    ctx.fillStyle = HEADING_INK;
    ctx.beginPath();
    ctx.moveTo(x + 0.42 * dx, y + 0.42 * dy);
    ctx.lineTo(x + 0.16 * dx - 0.16 * dy, y + 0.16 * dy + 0.16 * dx);
    ctx.lineTo(x + 0.16 * dx + 0.16 * dy, y + 0.16 * dy - 0.16 * dx);
    ctx.closePath();
    ctx.fill();
  }

  // The last few cells of each robot that moved, faint, in its colour.
  drawTrails(timeline, i0) {
    const ctx = this.ctx;
    const from = Math.max(0, i0 - TRAIL_STEPS);
    if (from === i0) return;
    ctx.globalAlpha = 0.4;
    ctx.lineWidth = 0.16;
    ctx.lineJoin = 'round';
    const p0 = timeline.positions[from];
    for (let i = 0; i < this.agents.length; i += 1) {
      const x = this.drawn[2 * i];
      const y = this.drawn[2 * i + 1];
      if (p0[2 * i] === x && p0[2 * i + 1] === y) continue; // did not move lately
      ctx.beginPath();
      ctx.moveTo(p0[2 * i] + 0.5, p0[2 * i + 1] + 0.5);
      for (let s = from + 1; s <= i0; s += 1) {
        const p = timeline.positions[s];
        ctx.lineTo(p[2 * i] + 0.5, p[2 * i + 1] + 0.5);
      }
      ctx.lineTo(x + 0.5, y + 0.5);
      ctx.strokeStyle = this.colours[i];
      ctx.stroke();
    }
    ctx.globalAlpha = 1;
  }

  // Ids in device pixels (fonts do not scale well below one unit).
  drawLabels() {
    const ctx = this.ctx;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    const px = this.scale;
    ctx.font = `600 ${Math.round(px * 0.3)}px system-ui, sans-serif`;
    ctx.textAlign = 'center';
    ctx.textBaseline = 'middle';
    ctx.fillStyle = '#fff';
    for (let i = 0; i < this.agents.length; i += 1) {
      const x = (this.drawn[2 * i] + 0.5) * px;
      const y = (this.drawn[2 * i + 1] + 0.5) * px;
      ctx.fillText(this.agents[i].id, x, y, px * 0.8);
    }
  }

  // The agent drawn on cell (x, y), or -1.
  agentAt(x, y) {
    for (let i = 0; i < this.agents.length; i += 1) {
      if (Math.round(this.drawn[2 * i]) === x && Math.round(this.drawn[2 * i + 1]) === y) return i;
    }
    return -1;
  }
}
