// The viewer of one plan. A plan the page just submitted plays from its open
// POST stream; any other is loaded from GET /plans/{id} (the whole plan so
// far) and, while it runs, followed from the step after the last one held
// (Last-Event-ID). `window.__viewer` exposes what was drawn, for the browser
// test and the frame-rate measurement.
import { api, describe } from './api.js';
import { follow } from './sse.js';
import { Timeline } from './player.js';
import { Renderer } from './draw.js';

const $ = (id) => document.getElementById(id);

// accepted/stream: given when the start page submitted the plan.
export async function showPlan(planId, { accepted = null, stream = null } = {}) {
  $('view').hidden = false;
  $('where').textContent = `plan ${planId}`;
  const v = new Viewer(planId);
  window.__viewer = v.exposed();
  // A page that could not load its plan (a missing token, say) retries once a token is typed.
  window.addEventListener('himap-token', () => {
    if (v.state === 'failed') location.reload();
  });
  try {
    const instance = await (await api(`/plans/${planId}/instance`)).json();
    v.start(instance);
    if (stream) {
      v.source = 'stream';
      v.onEvent({ event: 'accepted', data: JSON.stringify(accepted) });
      await follow({ planId, stream, onEvent: (e) => v.onEvent(e), onConnect: (after) => v.resumed(after) });
      return;
    }
    const doc = await (await api(`/plans/${planId}`, { headers: { accept: 'application/json' } })).json();
    v.source = 'document';
    v.load(doc);
    if (doc.state === 'running') {
      const after = doc.steps.length ? doc.steps[doc.steps.length - 1].step : null;
      await follow({ planId, after, onEvent: (e) => v.onEvent(e), onConnect: (a) => v.resumed(a) });
    }
  } catch (error) {
    v.fail(describe(error));
  }
}

class Viewer {
  constructor(planId) {
    this.planId = planId;
    this.state = 'loading';
    this.source = null;
    this.resumedAfter = [];
    this.accepted = null;
    this.summary = null;
    this.error = null;
    this.timeline = null;
    this.renderer = null;
    this.dirty = true;
    this.frameTimes = null; // set while measuring
  }

  start(instance) {
    this.timeline = new Timeline(instance.agents.length);
    this.timeline.speed = Number($('speed').value);
    this.renderer = new Renderer($('canvas'), instance);
    const stage = $('stage');
    const fit = () => {
      this.renderer.fit(stage.clientWidth - 2, stage.clientHeight - 2);
      this.dirty = true;
    };
    new ResizeObserver(fit).observe(stage);
    fit();
    this.wireControls();
    let previous = null;
    const frame = (now) => {
      const seconds = previous === null ? 0 : (now - previous) / 1000;
      previous = now;
      if (this.timeline.advance(Math.min(seconds, 0.25))) this.dirty = true;
      if (this.dirty && this.timeline.last >= 0) {
        const began = performance.now();
        this.renderer.draw(this.timeline);
        this.dirty = false;
        if (this.frameTimes) this.frameTimes.push([now, performance.now() - began]);
        this.showCounter();
      }
      requestAnimationFrame(frame);
    };
    requestAnimationFrame(frame);
  }

  // A whole plan document (GET /plans/{id}).
  load(doc) {
    this.onAccepted(doc.accepted);
    doc.steps.forEach((s) => this.timeline.add(s));
    if (doc.summary) this.onDone(doc.summary);
    else if (doc.error) this.onError(doc.error);
    else this.setState('running');
    this.dirty = true;
  }

  onEvent(ev) {
    const data = JSON.parse(ev.data);
    if (ev.event === 'accepted') this.onAccepted(data);
    else if (ev.event === 'step') this.timeline.add(data);
    else if (ev.event === 'done') this.onDone(data);
    else if (ev.event === 'error') this.onError(data);
    this.dirty = true;
  }

  onAccepted(accepted) {
    this.accepted = accepted;
    this.setState('running');
    this.showFacts('Plan', [
      ['mode', accepted.mode],
      ['agents', accepted.agent_ids.length],
      ['step limit', accepted.step_limit],
      ['seed', accepted.seed],
    ]);
  }

  onDone(summary) {
    this.summary = summary;
    this.timeline.final = true;
    this.setState('done');
    const pct = (v) => `${(100 * v).toFixed(1)} %`;
    this.showFacts('Done', [
      ['outcome', summary.outcome],
      ['success rate', pct(summary.success_rate)],
      ['all agents home', summary.all_agents_success ? 'yes' : 'no'],
      ['makespan', summary.makespan ?? '-'],
      ['sum of costs', summary.sum_of_costs],
      ['steps', summary.steps],
      ['wall time', `${summary.wall_time_seconds.toFixed(3)} s`],
      ['mode', this.accepted ? this.accepted.mode : '-'],
      ['agents', summary.agents.length],
    ]);
  }

  // The bar above the map: a title and name/value pairs.
  showFacts(title, rows) {
    $('summary-title').textContent = title;
    $('summary-list').replaceChildren(...rows.flatMap(([k, val]) => {
      const dt = document.createElement('dt');
      const dd = document.createElement('dd');
      dt.textContent = k;
      dd.textContent = String(val);
      return [dt, dd];
    }));
  }

  onError(body) {
    this.error = body;
    if (this.timeline) this.timeline.final = true;
    this.setState('error');
    $('view-error').textContent = `The plan ended early: ${body.code}: ${body.message}`;
  }

  fail(message) {
    this.state = this.state === 'loading' ? 'failed' : this.state;
    $('view-error').textContent = message;
    $('status').textContent = 'failed';
    $('status').className = 'badge error';
  }

  resumed(after) {
    this.resumedAfter.push(after);
  }

  setState(state) {
    this.state = state;
    $('status').textContent = state;
    $('status').className = `badge ${state}`;
  }

  showCounter() {
    const t = this.timeline;
    $('counter').textContent = `step ${Math.floor(t.time)} / ${t.last}`;
    $('scrub').max = String(Math.max(0, t.last));
    $('scrub').value = String(Math.floor(t.time));
    $('play').textContent = t.playing ? 'Pause' : 'Play';
  }

  wireControls() {
    const t = this.timeline;
    const touch = () => {
      this.dirty = true;
    };
    $('play').onclick = () => { t.togglePlay(); touch(); };
    $('back').onclick = () => { t.stepBy(-1); touch(); };
    $('fwd').onclick = () => { t.stepBy(1); touch(); };
    $('speed').onchange = () => { t.speed = Number($('speed').value); };
    $('scrub').oninput = () => { t.playing = false; t.seek(Number($('scrub').value)); touch(); };
    window.addEventListener('keydown', (e) => {
      if (e.target instanceof HTMLInputElement || e.target instanceof HTMLSelectElement) return;
      if (e.key === ' ') { e.preventDefault(); $('play').click(); }
      if (e.key === 'ArrowLeft') $('back').click();
      if (e.key === 'ArrowRight') $('fwd').click();
    });
    const canvas = $('canvas');
    const tip = $('tip');
    canvas.addEventListener('mousemove', (e) => {
      const r = canvas.getBoundingClientRect();
      const x = Math.floor((e.clientX - r.left) / this.renderer.cell);
      const y = Math.floor((e.clientY - r.top) / this.renderer.cell);
      const i = this.renderer.agentAt(x, y);
      tip.hidden = i < 0;
      if (i < 0) return;
      const a = this.renderer.agents[i];
      const arrival = this.summary ? this.summary.agents[i].arrival_step : null;
      tip.textContent = `${a.id}  (${x},${y}) → goal (${a.goal.x},${a.goal.y})${arrival !== null ? `  home at step ${arrival}` : ''}`;
      tip.style.left = `${e.clientX - r.left + 12}px`;
      tip.style.top = `${e.clientY - r.top + 12}px`;
    });
    canvas.addEventListener('mouseleave', () => { tip.hidden = true; });
  }

  // Times `seconds` of playing from step 0: frames drawn per second
  // (requestAnimationFrame timestamps), the 95th-percentile frame interval,
  // and the mean time spent drawing one frame.
  measure(seconds, speed) {
    const t = this.timeline;
    t.speed = speed;
    t.time = 0;
    t.playing = true;
    this.frameTimes = [];
    return new Promise((resolve) => {
      setTimeout(() => {
        const f = this.frameTimes;
        this.frameTimes = null;
        const span = (f[f.length - 1][0] - f[0][0]) / 1000;
        const gaps = f.slice(1).map((x, i) => x[0] - f[i][0]).sort((p, q) => p - q);
        resolve({
          frames: f.length,
          seconds: span,
          fps: (f.length - 1) / span,
          p95_interval_ms: gaps[Math.floor(0.95 * (gaps.length - 1))],
          mean_draw_ms: f.reduce((s, x) => s + x[1], 0) / f.length,
          steps_played: t.time,
        });
      }, seconds * 1000);
    });
  }

  // Draws `frames` frames back to back at successive play-head times, each
  // read back one pixel so the canvas is really rasterised: milliseconds per
  // frame without the display's 60 Hz pacing (the headroom behind `measure`).
  drawCost(frames) {
    const t = this.timeline;
    const began = performance.now();
    for (let k = 0; k < frames; k += 1) {
      t.time = (k * 0.37) % Math.max(1, t.last);
      this.renderer.draw(t);
      this.renderer.ctx.getImageData(0, 0, 1, 1);
    }
    this.dirty = true;
    return (performance.now() - began) / frames;
  }

  exposed() {
    const v = this;
    return {
      get planId() { return v.planId; },
      get state() { return v.state; },
      get source() { return v.source; },
      get resumedAfter() { return v.resumedAfter.slice(); },
      get lastStep() { return v.timeline ? v.timeline.last : -1; },
      get drawnTime() { return v.renderer ? v.renderer.drawnTime : -1; },
      get error() { return v.error; },
      // Finished, and the last step is what is on the canvas.
      atEnd() {
        return (v.state === 'done' || v.state === 'error') && v.renderer !== null
          && v.renderer.drawnTime === v.timeline.last && !v.dirty;
      },
      drawnPositions() {
        return v.renderer ? Array.from({ length: v.renderer.agents.length },
          (_, i) => [v.renderer.drawn[2 * i], v.renderer.drawn[2 * i + 1]]) : [];
      },
      // Where cell (0, 0) starts on the page, and a cell's size, in CSS pixels.
      layout() {
        const r = $('canvas').getBoundingClientRect();
        return { left: r.left, top: r.top, cell: v.renderer.cell, width: v.renderer.map.width, height: v.renderer.map.height };
      },
      measure: (seconds, speed = 20) => v.measure(seconds, speed),
      drawCost: (frames) => v.drawCost(frames),
      pause() { v.timeline.playing = false; v.dirty = true; },
      seek(step) { v.timeline.playing = false; v.timeline.seek(step); v.dirty = true; },
    };
  }
}
