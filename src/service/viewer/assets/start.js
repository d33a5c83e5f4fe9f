// The start page: the plans this server holds (GET /plans, refreshed every
// two seconds) and a form that submits a plan (POST /plan as an event
// stream). Once the plan is accepted the page becomes its viewer in place,
// reading on from the same stream.
import { api, describe } from './api.js';
import { events } from './sse.js';
import { parseMap, parseScenario, randomAgents } from './scenario.js';
import { showPlan } from './view.js';

const $ = (id) => document.getElementById(id);
const REFRESH_MS = 2000;
let examples = [];
let refresh = null;

// Page state for tests and people debugging: what was last submitted and listed.
const state = { ready: false, listed: [], listError: null, submitError: null };
window.__start = state;

export async function showStart() {
  $('start').hidden = false;
  $('where').textContent = location.host;
  $('plan-form').addEventListener('submit', (e) => {
    e.preventDefault();
    submit();
  });
  window.addEventListener('himap-token', listPlans);
  try {
    examples = (await (await fetch('/viewer/examples.json')).json()).examples;
  } catch (error) {
    examples = [];
  }
  $('example').replaceChildren(...examples.map((ex, i) => new Option(ex.title, String(i))));
  await listPlans();
  refresh = setInterval(listPlans, REFRESH_MS);
  state.ready = true;
}

async function listPlans() {
  try {
    const { plans } = await (await api('/plans')).json();
    state.listed = plans;
    state.listError = null;
    $('list-status').textContent = plans.length ? '' : 'No plans yet.';
    $('plans').tBodies[0].replaceChildren(...plans.map(row));
  } catch (error) {
    state.listError = describe(error);
    $('list-status').textContent = state.listError;
  }
}

function row(plan) {
  const tr = document.createElement('tr');
  const link = document.createElement('a');
  link.href = `/plans/${plan.plan_id}/view`;
  link.textContent = plan.plan_id.slice(0, 8);
  const cells = [link, plan.state, plan.mode, plan.agents, plan.steps, `${Math.round(plan.age_seconds)} s`];
  for (const [i, value] of cells.entries()) {
    const td = document.createElement('td');
    if (i === 0) td.className = 'id';
    td.append(value instanceof Node ? value : String(value));
    tr.append(td);
  }
  return tr;
}

const choice = (name) => document.querySelector(`input[name="${name}"]:checked`).value;
const number = (id) => ($(id).value.trim() === '' ? null : Number($(id).value));

// The POST /plan body the form describes; throws with a message for a person.
function body() {
  const fromExample = choice('map-source') === 'example';
  const example = examples[Number($('example').value)];
  if (fromExample && !example) throw new Error('no shipped example is available: paste a map');
  const mapText = fromExample ? example.map : $('map-text').value;
  if (!mapText.trim()) throw new Error('paste a MovingAI map first');
  let agents;
  switch (choice('agents-source')) {
    case 'scenario':
      if (!fromExample) throw new Error("the example's scenario goes with the example's map: pick random agents or paste a scenario");
      agents = parseScenario(example.scen, null);
      break;
    case 'random':
      agents = randomAgents(parseMap(mapText), number('random-count') || 1, number('random-seed') || 0);
      break;
    default:
      agents = parseScenario($('scen-text').value, number('scen-count'));
  }
  const options = {};
  if ($('mode').value) options.mode = $('mode').value;
  if (number('step-limit') !== null) options.step_limit = number('step-limit');
  return { map: { movingai: mapText }, agents, options };
}

async function submit() {
  $('form-error').textContent = '';
  state.submitError = null;
  $('submit').disabled = true;
  try {
    const response = await api('/plan', {
      method: 'POST',
      headers: { 'content-type': 'application/json', accept: 'text/event-stream' },
      body: JSON.stringify(body()),
    });
    const stream = events(response);
    const first = await stream.next();
    if (first.done || first.value.event !== 'accepted') throw new Error('the server did not accept the plan');
    const accepted = JSON.parse(first.value.data);
    clearInterval(refresh);
    history.pushState(null, '', `/plans/${accepted.plan_id}/view`);
    $('start').hidden = true;
    showPlan(accepted.plan_id, { accepted, stream });
  } catch (error) {
    state.submitError = describe(error);
    $('form-error').textContent = state.submitError;
  } finally {
    $('submit').disabled = false;
  }
}

// Going back from a viewer the form opened: a fresh start page (this drops
// the viewer's stream, which, as for any API client, lets its plan be
// cancelled if nobody else follows it).
window.addEventListener('popstate', () => location.reload());
