// Entry point: one page, three views. `/` is the start page; `/plans/{id}/view`
// the viewer of one plan; `/sessions/{id}/view` a live fleet session. The
// start page turns into the plan viewer in place when it submits a plan, so the plan's stream (which keeps the plan alive) stays open.
import { token, setToken } from './api.js';
import { showStart } from './start.js';
import { showPlan } from './view.js';
import { showSession } from './session.js';

const input = document.getElementById('token');
input.value = token();
input.addEventListener('change', () => {
  setToken(input.value.trim());
  window.dispatchEvent(new Event('himap-token'));
});

const plan = location.pathname.match(/^\/plans\/([0-9a-fA-F-]{36})\/view\/?$/);
const session = location.pathname.match(/^\/sessions\/([0-9a-fA-F-]{36})\/view\/?$/);
if (plan) {
  showPlan(plan[1]);
} else if (session) {
  showSession(session[1]);
} else {
  showStart();
}
