// Server-sent events read from a fetch() body (the WHATWG wire format: `event`,
// `data`, `id` fields, blank line ends an event, `:` comments), because
// EventSource cannot send the Authorization header. `follow` keeps a plan's
// or a session's stream going: on a dropped connection it reconnects with
// `Last-Event-ID` set to the last event id it saw, so the server resumes
// after that event.
import { api, ApiFailure } from './api.js';

// Async iterator of {event, data, id} from a text/event-stream response.
export async function* events(response) {
  const reader = response.body.pipeThrough(new TextDecoderStream()).getReader();
  let buffer = '';
  let name = '';
  let data = [];
  let id = null;
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return;
    buffer += value;
    let end;
    while ((end = buffer.indexOf('\n')) >= 0) {
      let line = buffer.slice(0, end);
      buffer = buffer.slice(end + 1);
      if (line.endsWith('\r')) line = line.slice(0, -1);
      if (line === '') {
        if (data.length) yield { event: name || 'message', data: data.join('\n'), id };
        name = '';
        data = [];
        id = null;
        continue;
      }
      if (line.startsWith(':')) continue;
      const colon = line.indexOf(':');
      const field = colon < 0 ? line : line.slice(0, colon);
      let v = colon < 0 ? '' : line.slice(colon + 1);
      if (v.startsWith(' ')) v = v.slice(1);
      if (field === 'data') data.push(v);
      else if (field === 'event') name = v;
      else if (field === 'id') id = v;
    }
  }
}

const MAX_RETRIES = 5;
const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

// Follows a stream to its final event: a plan's (`planId`: GET /plans/{id},
// final on `done` or `error`) or any other (`path`, and `isFinal(ev)` called
// after each event). `stream` is an already open iterator (the POST's), or
// null to open one; `after` is the last event id already held (null: none).
// Calls onEvent for each event and onConnect(lastEventId) for each GET it
// opens. Resolves after the final event.
export async function follow({
  planId = null,
  path = `/plans/${planId}`,
  isFinal = (ev) => ev.event === 'done' || ev.event === 'error',
  stream = null,
  after = null,
  onEvent,
  onConnect = () => {},
}) {
  let last = after;
  let failures = 0;
  for (;;) {
    try {
      if (!stream) {
        const headers = { accept: 'text/event-stream' };
        if (last !== null) headers['last-event-id'] = String(last);
        onConnect(last);
        stream = events(await api(path, { headers }));
      }
      for await (const ev of stream) {
        failures = 0;
        if (ev.id !== null) last = Number(ev.id);
        onEvent(ev);
        if (isFinal(ev)) return;
      }
    } catch (error) {
      // A refusal other than "busy" will not change on retry.
      if (error instanceof ApiFailure && error.status !== 503) throw error;
    }
    stream = null;
    failures += 1;
    if (failures > MAX_RETRIES) throw new Error(`lost the stream after ${MAX_RETRIES} reconnects`);
    await sleep(Math.min(4000, 250 * 2 ** failures));
  }
}
