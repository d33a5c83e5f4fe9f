// The timeline of a plan: the steps received so far and the play head. The
// play head is a fractional step, so robots glide between cells; it never
// runs past the newest step, so a live plan plays as fast as it arrives.

export class Timeline {
  constructor(agents) {
    this.agents = agents;
    this.positions = []; // per step: Int16Array [x0, y0, x1, y1, ...]
    this.atGoal = []; // per step: Uint8Array
    this.final = false; // done or error received
    this.time = 0;
    this.playing = true;
    this.speed = 10; // steps per second
  }

  get last() {
    return this.positions.length - 1;
  }

  // A `step` event's data (steps arrive in order; a repeat is ignored).
  add(step) {
    if (step.step !== this.positions.length) return;
    const p = new Int16Array(2 * this.agents);
    step.positions.forEach((c, i) => {
      p[2 * i] = c.x;
      p[2 * i + 1] = c.y;
    });
    this.positions.push(p);
    this.atGoal.push(Uint8Array.from(step.at_goal, (b) => (b ? 1 : 0)));
  }

  // Moves the play head by `seconds` of playing; true when it moved.
  advance(seconds) {
    if (!this.playing || this.last < 0) return false;
    const before = this.time;
    this.time = Math.min(this.last, this.time + seconds * this.speed);
    // A finished plan stops at its end; a live one waits there for more steps.
    if (this.final && this.time >= this.last) this.playing = false;
    return this.time !== before;
  }

  togglePlay() {
    if (!this.playing && this.final && this.time >= this.last) this.time = 0;
    this.playing = !this.playing;
  }

  // One whole step back or forth (pauses).
  stepBy(delta) {
    this.playing = false;
    const base = delta > 0 ? Math.floor(this.time) : Math.ceil(this.time);
    this.seek(base + delta);
  }

  seek(step) {
    this.time = Math.max(0, Math.min(this.last, step));
  }
}
