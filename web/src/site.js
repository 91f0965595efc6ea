// The site overview, at the hub (`hydrotwin hub`; the site's alarms are the page's banner,
// alarms.js): every server
// and every session of the site as a live card with its server, state (live or lost) and
// alerts, an E-STOP per session that goes over the bus, the site's event log and its score
// book (from JetStream). Refreshed every second; the sessions' own pages are the session
// view, its telemetry relayed by the hub.

import { api, can } from './api.js';
import { el, fmt, describeState } from './ui.js';
import { eventsPanel } from './panels/events.js';
import { ALARM_WORDS, attention } from './alarms.js';

const REFRESH_MS = 1000;
const LOG_MS = 3000;

function sessionCard(session, role, say) {
  const status = session.status || {};
  const lost = session.state === 'lost';
  const state = lost ? { text: `lost (${(session.age_ms / 1000).toFixed(1)} s)`, cls: 'stale' } : describeState(status, NaN);
  const stop = el('button.danger', {
    'data-testid': `estop-${session.id}`,
    disabled: !can.estop(role) || lost,
    title: can.estop(role) ? 'E-stop this machine over the site bus' : 'Sign in (supervisor, operator or trainer) to stop a machine',
    onclick: async (e) => {
      e.preventDefault();
      e.stopPropagation();
      try {
        const answer = await api(`/api/sessions/${encodeURIComponent(session.id)}/estop`, { method: 'POST' });
        say(`${session.id}: e-stop acknowledged in ${answer.answered_ms.toFixed(0)} ms`);
      } catch (err) {
        say(`${session.id}: e-stop failed: ${err.message}`, true);
      }
    },
  }, 'E-STOP');
  const words = (a) => `${ALARM_WORDS[a.kind] ?? a.kind.replaceAll('_', ' ')}${a.message ? `: ${a.message}` : ''}`;

  return el('a.card.no-thumbnail', {
    href: `/sessions/${encodeURIComponent(session.id)}`, 'data-link': true, 'data-testid': `card-${session.id}`,
    'data-attention': lost ? 'bad' : attention(session.alerts) || 'none',
  },
  el('div.card-body', {},
    el('div.card-title', {}, el('strong', {}, session.id), ' ', el('span.machine', {}, session.machine),
      el('span', { class: `state ${state.cls}`, 'data-testid': `state-${session.id}` }, state.text), stop),
    el('div.card-line', {}, el('span.reading', {}, el('span.label', {}, 'server'), ' ', el('span', { 'data-testid': `server-${session.id}` }, session.server)),
      `${session.backend}${session.scenario ? ` · ${session.scenario}` : ''} · ${session.control_mode} · ${session.reflection}`),
    el('div.card-line', {}, el('span.reading', {}, el('span.label', {}, 'operator'), ' ', session.operator || (session.trainee ? `— (trainee ${session.trainee})` : '—'))),
    el('div.card-line', {},
      el('span.reading', {}, el('span.label', {}, 'tip-over'), ' ', el('span', { 'data-testid': `tip-${session.id}` }, fmt(status.tip_over_margin_m, 'm', 2))),
      el('span.reading', {}, el('span.label', {}, 't'), ' ', el('span', { 'data-testid': `time-${session.id}` }, fmt(status.time_s, 's', 1))))),
  el('ul.card-alarms', { 'data-testid': `alerts-${session.id}` },
    session.alerts.length ? session.alerts.map((a) => el('li', {}, words(a))) : [el('li.quiet', {}, 'no alarms')]));
}

/** The score book's table: newest first, one row per metric. */
function scoreRows(sets) {
  const rows = [];
  for (const set of sets.slice().reverse()) {
    for (const [scenario, metric, value, passed] of set.scores) {
      rows.push(el('tr', {}, el('td', {}, new Date(set.at_ms).toLocaleString()), el('td', {}, set.server_name),
        el('td', {}, set.trainee ?? '—'), el('td', {}, scenario), el('td', {}, metric),
        el('td', {}, Number.isFinite(value) ? value.toPrecision(4) : '—'), el('td', {}, passed ? 'pass' : 'fail')));
    }
  }
  return [el('tr', {}, ['when', 'server', 'trainee', 'scenario', 'metric', 'value', ''].map((h) => el('th', {}, h))), ...rows];
}

export async function siteOverview(main, context) {
  const role = context.me.role;
  const bus = el('span', { 'data-testid': 'bus' }, '');
  const servers = el('table.recordings', { 'data-testid': 'servers' });
  const cards = el('div.cards', { 'data-testid': 'cards' });
  const problem = el('p.error', { 'data-testid': 'site-problem' });
  const said = el('p.hint', { 'data-testid': 'said' });
  const scores = el('table.recordings', { 'data-testid': 'site-scores' });
  const say = (text, bad = false) => { said.textContent = text; said.className = bad ? 'error' : 'hint'; };
  main.append(
    el('section', {}, el('h2', {}, `Site ${context.me.site}`, ' ', bus), problem, said),
    el('section', {}, el('h2', {}, 'Servers'), servers),
    el('section', {}, el('h2', {}, 'Sessions'), cards));
  const disposeEvents = eventsPanel(main, { role, title: 'Site event log' });
  if (can.audit(role)) main.append(el('section', {}, el('h2', {}, 'Scores'), scores));
  let stopped = false;
  const refresh = async () => {
    try {
      const site = await api('/api/sessions');
      bus.textContent = `· bus ${site.bus}`;
      bus.className = site.bus === 'connected' ? 'connection ok' : 'connection bad';
      servers.replaceChildren(el('tr', {}, ['server', 'state', 'sessions', 'last heard'].map((h) => el('th', {}, h))),
        ...site.servers.map((s) => el('tr', { 'data-testid': `server-${s.name}` }, el('td', {}, s.name),
          el('td', {}, el('span', { class: `state ${s.state === 'live' ? 'running' : 'stale'}` }, s.state)),
          el('td', {}, s.sessions.join(', ') || '—'), el('td', {}, `${(s.age_ms / 1000).toFixed(1)} s ago`))));
      cards.replaceChildren(...(site.sessions.length ? site.sessions.map((s) => sessionCard(s, role, say)) : [el('p', {}, 'No session of the site has been heard yet.')]));
      problem.textContent = '';
    } catch (e) {
      problem.textContent = `site: ${e.message}`;
    }
  };
  const refreshLog = async () => {
    if (!can.audit(role)) return;
    try {
      scores.replaceChildren(...scoreRows((await api('/api/scores?limit=20')).scores));
    } catch (e) {
      scores.replaceChildren(el('tr', {}, el('td', {}, `scores: ${e.message}`)));
    }
  };
  await refresh();
  await refreshLog();
  const timer = setInterval(() => { if (!stopped) refresh(); }, REFRESH_MS);
  const slowTimer = setInterval(() => { if (!stopped) refreshLog(); }, LOG_MS);
  return () => {
    stopped = true;
    clearInterval(timer);
    clearInterval(slowTimer);
    disposeEvents();
  };
}
