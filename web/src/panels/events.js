// The event log as a table: time, who, what and its outcome in words, newest first, the raw
// request one click away; filtered by kind and by session. One component for a session's
// page (its session fixed), the overview and the site hub (every session).
// `eventsPanel(parent, {id, role, limit, title})` → dispose.

import { api, can } from '../api.js';
import { el } from '../ui.js';

const REFRESH_MS = 2000;

/** What a service's name is in words. */
const SERVICES = {
  estop: 'e-stop', reset: 'reset', enable: 'enable', disable: 'disable', set_mode: 'set the control mode',
  set_reflection: 'set the force reflection', lease_acquire: 'take the operator lease',
  lease_release: 'give the operator lease back', lease_revoke: 'revoke the operator lease',
  inject_fault: 'inject a fault', replay: 'steer the replay', set_load_model: 'set the load model',
  head: 'work the felling head',
};

/** The request's JSON, or null. */
function parsed(detail) {
  try { return JSON.parse(detail); } catch { return null; }
}

/**
 * An event in words: `{kind, what}`. `kind` is what the filter offers: safety, lease,
 * session, connection, sign-in, parameters, alarm, machine, scenario, other.
 */
export function describeEvent(e) {
  const action = e.action || '';
  const session = e.session_id || e.session || '';
  const service = action.match(/^service \/session\/(\w+)$/);
  if (service) {
    const name = service[1];
    const kind = ['estop', 'reset', 'enable', 'disable'].includes(name) ? 'safety'
      : name.startsWith('lease') ? 'lease' : 'session';
    const request = parsed(e.detail);
    const args = request && Object.keys(request).length ? ` (${Object.entries(request).map(([k, v]) => `${k} ${v}`).join(', ')})` : '';
    return { kind, what: `called the service ${SERVICES[name] ?? name}${args}` };
  }
  if (action === 'POST /api/sessions') {
    const r = parsed(e.detail) || {};
    const world = r.scenario || (r.backend === 'replay' ? `recording ${r.recording}` : 'flat soil');
    const machine = r.machine || (r.backend === 'hardware' ? `the machine at ${r.address}` : 'the default machine');
    return { kind: 'session', what: `started ${session || 'a session'}: ${world}, ${machine}` };
  }
  if (action === 'DELETE /api/sessions') return { kind: 'session', what: `ended ${e.detail || session}` };
  if (action === 'POST /api/sign-in') return { kind: 'sign-in', what: 'signed in' };
  if (action === 'connect') return { kind: 'connection', what: 'connected (WebSocket)' };
  if (action === 'disconnect') return { kind: 'connection', what: 'disconnected' };
  if (action === 'advertise') return { kind: 'connection', what: `advertised the channel ${e.detail}` };
  if (action === 'setParameters') return { kind: 'parameters', what: 'set parameters' };
  if (action === 'POST /api/alarms/ack') return { kind: 'alarm', what: `acknowledged the alarm ${e.detail.replaceAll('_', ' ')}` };
  if (action.startsWith('site_') || action.startsWith('site ')) {
    const command = action.slice(5);
    return { kind: 'safety', what: `${command === 'estop' ? 'e-stop' : command} over the site bus` };
  }
  const scenario = action.match(/^POST \/api\/scenarios\/([^/]+)\/run$/);
  if (scenario) return { kind: 'scenario', what: `ran the scenario ${scenario[1]}` };
  const replay = action.match(/^POST \/api\/recordings\/([^/]+)\/replay$/);
  if (replay) return { kind: 'session', what: `replayed recording ${replay[1]}` };
  if (e.role === 'machine') return { kind: 'machine', what: action.replaceAll('_', ' ') };
  return { kind: 'other', what: action };
}

/** An outcome in words: `ok: started` → started; `refused: why` → refused: why. */
function outcomeOf(e) {
  const o = e.outcome || '';
  return o.startsWith('ok: ') ? o.slice(4) : o;
}

const KINDS = ['safety', 'lease', 'session', 'connection', 'sign-in', 'parameters', 'alarm', 'machine', 'scenario', 'other'];

/**
 * @param {HTMLElement} parent where the panel goes
 * @param {{id?: string, role: string, limit?: number, title?: string}} options `id`: one
 *   session's log; else every session's, with a session filter
 * @returns {() => void} dispose
 */
export function eventsPanel(parent, { id = null, role, limit = 200, title = 'Events' }) {
  const table = el('table.events', { 'data-testid': 'events' });
  const kind = el('select', { 'data-testid': 'events-kind', 'aria-label': 'kind of event' },
    el('option', { value: '' }, 'every kind'), ...KINDS.map((k) => el('option', { value: k }, k)));
  const session = el('select', { 'data-testid': 'events-session', 'aria-label': 'session', hidden: id !== null },
    el('option', { value: '' }, 'every session'));
  const filters = el('div.row', {}, kind, session);
  const panel = el('section.panel.event-log', {}, el('h3', {}, title),
    can.audit(role) ? [filters, table] : el('p.hint', {}, 'Sign in (supervisor, operator or trainer) to read the event log.'));
  parent.append(panel);
  if (!can.audit(role)) return () => panel.remove();
  let events = [];
  const render = () => {
    const shown = events
      .map((e) => ({ e, ...describeEvent(e), session: e.session_id || e.session || '' }))
      .filter((x) => (!kind.value || x.kind === kind.value) && (!session.value || x.session === session.value))
      .reverse();
    table.replaceChildren(el('tr', {}, ['time', 'who', 'what', 'outcome'].map((h) => el('th', {}, h))),
      ...shown.map(({ e, what, kind: k, session: s }) => el('tr', { class: `event ${k}${(e.outcome || '').startsWith('refused') ? ' refused' : ''}` },
        el('td.time', {}, new Date(e.at_ms).toLocaleTimeString()),
        el('td', {}, e.role === 'machine' ? `machine ${e.principal}` : `${e.role} ${e.principal}`, e.server ? el('div.hint', {}, `on ${e.server}`) : null),
        el('td', {}, id === null && s ? el('strong', {}, `${s}: `) : null, what,
          e.detail ? el('details', {}, el('summary', {}, 'request'), el('code', {}, e.detail)) : null),
        el('td', {}, outcomeOf(e)))));
  };
  const refresh = async () => {
    try {
      const query = id === null ? `limit=${limit}` : `session=${encodeURIComponent(id)}&limit=${limit}`;
      events = (await api(`/api/events?${query}`)).events;
      const sessions = [...new Set(events.map((e) => e.session_id || e.session).filter(Boolean))].sort();
      const chosen = session.value;
      session.replaceChildren(el('option', { value: '' }, 'every session'), ...sessions.map((s) => el('option', { value: s }, s)));
      session.value = sessions.includes(chosen) ? chosen : '';
      // An open "request" stays open: only rebuilt when no details element is open.
      if (!table.querySelector('details[open]')) render();
    } catch (e) {
      table.replaceChildren(el('tr', {}, el('td', {}, e.message)));
    }
  };
  kind.addEventListener('change', render);
  session.addEventListener('change', render);
  refresh();
  const timer = setInterval(refresh, REFRESH_MS);
  return () => {
    clearInterval(timer);
    panel.remove();
  };
}
