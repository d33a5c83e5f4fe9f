// Entry point: one page, two views. `/` is the start page; `/plans/{id}/view`
// the viewer of one plan. The start page turns into the viewer in place when
// it submits a plan, so the plan's stream (which keeps the plan alive) stays open.
import { token, setToken } from './api.js';
import { showStart } from './start.js';
import { showPlan } from './view.js';

const input = document.getElementById('token');
input.value = token();
input.addEventListener('change', () => {
  setToken(input.value.trim());
  window.dispatchEvent(new Event('himap-token'));
});

const match = location.pathname.match(/^\/plans\/([0-9a-fA-F-]{36})\/view\/?$/);
if (match) {
  showPlan(match[1]);
} else {
  showStart();
}
