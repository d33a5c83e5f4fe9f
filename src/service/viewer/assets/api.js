// Talking to the API with the bearer token. A browser cannot attach a header
// to a page load or to an EventSource, so the page keeps the token the user
// typed (in this tab's sessionStorage) and sends it on every fetch().

const KEY = 'himap.token';

export function token() {
  return sessionStorage.getItem(KEY) || '';
}

export function setToken(value) {
  if (value) sessionStorage.setItem(KEY, value);
  else sessionStorage.removeItem(KEY);
}

// A non-2xx answer: the API's {code, message, field} body when it sent one.
export class ApiFailure extends Error {
  constructor(status, body) {
    super(body && body.message ? body.message : `HTTP ${status}`);
    this.status = status;
    this.code = body ? body.code : null;
    this.field = body ? body.field : null;
  }
}

// fetch() with the token; resolves to the response when it is 2xx.
export async function api(path, { method = 'GET', headers = {}, body, signal } = {}) {
  const all = { ...headers };
  const t = token();
  if (t) all.authorization = `Bearer ${t}`;
  const response = await fetch(path, { method, headers: all, body, signal, cache: 'no-store' });
  if (!response.ok) {
    let parsed = null;
    try { parsed = await response.json(); } catch (_) { /* not the contract body */ }
    throw new ApiFailure(response.status, parsed);
  }
  return response;
}

// One line for a person.
export function describe(error) {
  if (error instanceof ApiFailure) {
    if (error.status === 401) return 'This server needs a bearer token: enter it at the top right, then try again.';
    const field = error.field ? ` (${error.field})` : '';
    return `${error.status} ${error.code || ''}: ${error.message}${field}`;
  }
  return String(error && error.message ? error.message : error);
}
