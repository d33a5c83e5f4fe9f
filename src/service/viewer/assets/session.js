// The viewer of a live fleet session (`/sessions/{id}/view`): the map from
// GET /sessions/{id}/map, then the session's event stream. A `snapshot`
// sets every robot; each `step` (and `reported`, a position report's moves)
// moves the robots it lists. On a dropped connection it reconnects with
// `Last-Event-ID`, so the server sends the events it missed (or a fresh
// snapshot when it has fallen out of the window). In the rotation model both carry headings, drawn as notches.
// `window.__session` exposes what was drawn, for the browser test.
import { api, describe } from './api.js';
import { follow } from './sse.js';
import { Renderer, HEADING_LETTERS } from './draw.js';

const $ = (id) => document.getElementById(id);

export async function showSession(sessionId) {
  $('session').hidden = false;
  $('where').textContent = `session ${sessionId}`;
  const v = new SessionView(sessionId);
  window.__session = v.exposed();
  window.addEventListener('himap-token', () => {
    if (v.state === 'failed') location.reload();
  });
  try {
    v.map = await (await api(`/sessions/${sessionId}/map`)).json();
    await follow({
      path: `/sessions/${sessionId}/events`,
      // An ended session's stream may end with its snapshot alone.
      isFinal: () => v.state === 'ended',
      onEvent: (ev) => v.onEvent(ev),
    });
  } catch (error) {
    v.fail(describe(error));
  }
}

class SessionView {
  constructor(sessionId) {
    this.sessionId = sessionId;
    this.state = 'loading';
    this.map = null;
    this.ids = [];
    this.index = new Map();
    this.renderer = null;
    // What the renderer draws: one configuration, no history (no trails).
    this.frame = { time: 0, last: 0, positions: [new Int16Array(0)], atGoal: [new Uint8Array(0)], headings: null };
    this.t = 0;
    this.steps = 0;
    this.snapshots = 0;
    this.tasksDone = 0;
    this.endedReason = null;
    this.dirty = false;
  }

  onEvent(ev) {
    const d = JSON.parse(ev.data);
    if (ev.event === 'snapshot') this.onSnapshot(d);
    else if (ev.event === 'step') this.onStep(d);
    else if (ev.event === 'reported') this.place(d.moved);
    else if (ev.event === 'task_done') this.tasksDone += 1;
    else if (ev.event === 'paused') this.setState('paused');
    else if (ev.event === 'resumed') this.setState('running');
    else if (ev.event === 'ended') this.onEnded(d.reason);
    this.show();
  }

  onSnapshot(d) {
    this.snapshots += 1;
    const ids = d.robots.map((r) => r.id);
    if (!this.renderer || ids.join('\n') !== this.ids.join('\n')) this.begin(ids);
    const p = this.frame.positions[0];
    const rotating = d.robots.some((r) => r.heading !== undefined);
    this.frame.headings = rotating ? [new Uint8Array(ids.length)] : null;
    d.robots.forEach((r, i) => {
      p[2 * i] = r.x;
      p[2 * i + 1] = r.y;
      if (rotating) this.frame.headings[0][i] = HEADING_LETTERS.indexOf(r.heading);
    });
    this.t = d.t;
    this.tasksDone = d.tasks.done;
    if (d.status === 'ended') this.onEnded(d.ended_reason);
    else this.setState(d.status);
  }

  onStep(d) {
    this.place(d.moved);
    this.t = d.t;
    this.steps += 1;
  }

  // Puts the robots an event lists where it says (a step's or a report's).
  place(m) {
    const p = this.frame.positions[0];
    for (let k = 0; k < m.robots.length; k += 1) {
      const i = this.index.get(m.robots[k]);
      p[2 * i] = m.x[k];
      p[2 * i + 1] = m.y[k];
      if (m.heading && this.frame.headings) this.frame.headings[0][i] = HEADING_LETTERS.indexOf(m.heading[k]);
    }
  }

  onEnded(reason) {
    this.endedReason = reason;
    this.setState('ended');
  }

  // The robots are known (the first snapshot): the canvas and its frame loop.
  begin(ids) {
    this.ids = ids;
    this.index = new Map(ids.map((id, i) => [id, i]));
    this.frame.positions[0] = new Int16Array(2 * ids.length);
    this.frame.atGoal[0] = new Uint8Array(ids.length);
    this.renderer = new Renderer($('session-canvas'), { map: this.map, agents: ids.map((id) => ({ id, goal: null })) });
    const stage = $('session-stage');
    const fit = () => {
      this.renderer.fit(stage.clientWidth - 2, stage.clientHeight - 2);
      this.dirty = true;
    };
    new ResizeObserver(fit).observe(stage);
    fit();
    const frame = () => {
      if (this.dirty) {
        this.renderer.draw(this.frame);
        this.drawnT = this.t;
        this.dirty = false;
      }
      requestAnimationFrame(frame);
    };
    requestAnimationFrame(frame);
  }

  show() {
    this.dirty = true;
    $('session-counter').textContent = `step ${this.t}`;
    $('session-facts').textContent = `${this.ids.length} robots · ${this.tasksDone} tasks done`
      + (this.endedReason ? ` · ended: ${this.endedReason}` : '');
  }

  setState(state) {
    this.state = state;
    $('session-status').textContent = state;
    $('session-status').className = `badge ${state === 'ended' ? 'done' : state}`;
  }

  fail(message) {
    this.state = 'failed';
    $('session-error').textContent = message;
    $('session-status').textContent = 'failed';
    $('session-status').className = 'badge error';
  }

  exposed() {
    const v = this;
    return {
      get state() { return v.state; },
      get t() { return v.t; },
      get steps() { return v.steps; },
      get snapshots() { return v.snapshots; },
      get tasksDone() { return v.tasksDone; },
      get endedReason() { return v.endedReason; },
      // The step on the canvas now (undefined before the first draw).
      get drawnT() { return v.dirty ? undefined : v.drawnT; },
      // Every robot as drawn: [id, x, y, heading letter or null].
      drawn() {
        const h = v.frame.headings ? v.frame.headings[0] : null;
        return v.ids.map((id, i) => [id, v.renderer.drawn[2 * i], v.renderer.drawn[2 * i + 1],
          h ? HEADING_LETTERS[h[i]] : null]);
      },
      layout() {
        const r = $('session-canvas').getBoundingClientRect();
        return { left: r.left, top: r.top, cell: v.renderer.cell, width: v.map.width, height: v.map.height };
      },
    };
  }
}
