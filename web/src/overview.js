// The supervisor overview: every session as a card (machine, backend, operator, mode, state,
// stability and tip-over margins, a live thumbnail from the server's renderer), refreshed
// every second; the recordings; trainers start simulated sessions here.

import { api, can } from './api.js';
import { el, fmt, age, describeState } from './ui.js';
import { eventsPanel } from './panels/events.js';

const REFRESH_MS = 1000;
const THUMBNAIL_MS = 5000;

/** When each session's time last advanced, on this browser's clock: `id -> {timeS, atMs}`. */
const progress = new Map();

/** `row` coloured by `level(value)` (good, warn, bad) and explained by `title`. */
function judged(row, value, level, title) {
  row.title = title;
  if (Number.isFinite(value)) row.dataset.level = level(value);
  return row;
}

function card(session, thumbnails) {
  const status = session.status || {};
  const seen = progress.get(session.id);
  const nowMs = performance.now();
  if (!seen || seen.timeS !== status.time_s) progress.set(session.id, { timeS: status.time_s, atMs: nowMs });
  // Stale: the session's time has not advanced for this long (a stopped loop or stream).
  const staleMs = seen && seen.timeS === status.time_s ? nowMs - seen.atMs : 0;
  const state = describeState(session.status, session.backend === 'replay' ? NaN : staleMs);
  let thumbnail = thumbnails.get(session.id);
  if (!thumbnail) {
    thumbnail = el('img.thumbnail', { alt: `${session.machine} ${session.id}`, width: 320, height: 180 });
    thumbnail.onerror = () => { thumbnail.classList.add('unavailable'); };
    thumbnail.dataset.loaded = '0';
    thumbnails.set(session.id, thumbnail);
  }
  const now = Date.now();
  if (now - Number(thumbnail.dataset.loaded) > THUMBNAIL_MS) {
    thumbnail.dataset.loaded = String(now);
    thumbnail.src = `/api/sessions/${encodeURIComponent(session.id)}/snapshot.png?w=320&h=180&camera=iso&at=${now}`;
  }
  const row = (label, value, testid) => el('div.row', {}, el('span.label', {}, label), el('span', { 'data-testid': testid }, value));
  return el('a.card', { href: `/sessions/${encodeURIComponent(session.id)}`, 'data-link': true, 'data-testid': `card-${session.id}` },
    thumbnail,
    el('div.card-title', {}, el('strong', {}, session.id), ' ', session.machine),
    el('span.state', { class: `state ${state.cls}`, 'data-testid': `state-${session.id}` }, state.text),
    row('backend', session.backend + (session.scenario ? ` · ${session.scenario}` : '')),
    row('operator', session.operator || (session.trainee ? `— (trainee ${session.trainee})` : '—')),
    row('mode', `${session.control_mode} · ${session.reflection}`),
    judged(row('stability margin', Number.isFinite(session.stability_margin) ? `${(session.stability_margin * 100).toFixed(0)} % K_max headroom${session.stability_margin < 0 ? ' (uncertified)' : ''}` : '—', `stability-${session.id}`),
      session.stability_margin, (h) => (h >= 0.1 ? 'good' : h >= 0 ? 'warn' : 'bad'),
      'Headroom of the joystick\'s K_max under the certificate (4.14): positive is certified, negative may oscillate.'),
    judged(row('tip-over margin', fmt(status.tip_over_margin_m, 'm', 2), `tip-${session.id}`),
      status.tip_over_margin_m, (m) => (m >= 0.6 ? 'good' : m >= 0.3 ? 'warn' : 'bad'),
      'How far the centre of mass is inside the tipping line: 0.6 m or more is good, below 0.3 m an alarm.'),
    row('session time', fmt(status.time_s, 's', 1), `time-${session.id}`),
    row('data age', session.backend === 'replay' ? 'replay' : staleMs > 1000 ? age(staleMs) : 'fresh'));
}

function startForm(library, context) {
  const machine = el('select', { 'data-testid': 'new-machine' }, library.machines.map((m) => el('option', { value: m }, m)));
  const scenario = el('select', { 'data-testid': 'new-scenario' });
  const fillScenarios = () => {
    scenario.replaceChildren(el('option', { value: '' }, '(flat soil)'),
      ...library.scenarios.filter((s) => s.machine === machine.value).map((s) => el('option', { value: s.name }, `${s.name}: ${s.title}`)));
  };
  machine.addEventListener('change', fillScenarios);
  fillScenarios();
  const mode = el('select', { 'data-testid': 'new-mode' }, ['rate', 'position'].map((m) => el('option', { value: m }, m)));
  const reflection = el('select', { 'data-testid': 'new-reflection' },
    ['stiffness', 'none', 'direct', 'coordinating', 'transparent-rate', 'impedance'].map((m) => el('option', { value: m }, m)));
  const trainee = el('input', { placeholder: 'trainee', 'data-testid': 'new-trainee' });
  const message = el('span.error');
  return el('form.panel', {
    onsubmit: async (e) => {
      e.preventDefault();
      message.textContent = '';
      const spec = { backend: 'sim', machine: machine.value, control_mode: mode.value, reflection: reflection.value };
      if (scenario.value) spec.scenario = scenario.value;
      if (trainee.value.trim()) spec.trainee = trainee.value.trim();
      try {
        const session = await api('/api/sessions', { method: 'POST', body: spec });
        context.navigate(`/sessions/${encodeURIComponent(session.id)}`);
      } catch (err) {
        message.textContent = err.message;
      }
    },
  }, el('h2', {}, 'Start a simulated session'),
  el('label', {}, 'machine ', machine), el('label', {}, 'scenario ', scenario),
  el('label', {}, 'control ', mode), el('label', {}, 'reflection ', reflection),
  el('label', {}, 'trainee ', trainee),
  el('button', { type: 'submit', 'data-testid': 'new-start' }, 'Start'), message);
}

export async function overview(main, context) {
  const cards = el('div.cards', { 'data-testid': 'cards' });
  const recordings = el('table.recordings', { 'data-testid': 'recordings' });
  const problem = el('p.error');
  main.append(el('section', {}, el('h2', {}, 'Sessions'), problem, cards));
  if (can.manage(context.me.role)) {
    try {
      main.append(startForm(await api('/api/library'), context));
    } catch (e) {
      problem.textContent = e.message;
    }
  }
  main.append(el('section', {}, el('h2', {}, 'Recordings'), recordings));
  const disposeEvents = eventsPanel(main, { role: context.me.role, title: 'Event log' });
  const thumbnails = new Map();
  let stopped = false;
  const refresh = async () => {
    try {
      const { sessions } = await api('/api/sessions');
      cards.replaceChildren(...(sessions.length ? sessions.map((s) => card(s, thumbnails)) : [el('p', {}, 'No sessions are running.')]));
      problem.textContent = '';
    } catch (e) {
      problem.textContent = `sessions: ${e.message}`;
    }
  };
  const refreshRecordings = async () => {
    try {
      const list = (await api('/api/recordings')).recordings;
      recordings.replaceChildren(
        el('tr', {}, ['id', 'machine', 'session', 'started', 'length', 'messages', ''].map((h) => el('th', {}, h))),
        ...list.map((r) => el('tr', {},
          el('td', {}, el('a', { href: `/recordings/${r.id}`, 'data-link': true }, String(r.id))),
          el('td', {}, r.machine), el('td', {}, r.session),
          el('td', {}, new Date(r.started_ms).toLocaleString()),
          el('td', {}, r.ended_ms ? fmt((r.ended_ms - r.started_ms) / 1000, 's', 0) : 'recording'),
          el('td', {}, r.messages ?? '—'),
          el('td', {}, el('a', { href: r.download }, 'download .mcap')))));
    } catch (e) {
      recordings.replaceChildren(el('tr', {}, el('td', {}, `recordings: ${e.message}`)));
    }
  };
  await refresh();
  await refreshRecordings();
  const timer = setInterval(() => { if (!stopped) refresh(); }, REFRESH_MS);
  const slowTimer = setInterval(() => { if (!stopped) refreshRecordings(); }, 10 * REFRESH_MS);
  return () => {
    stopped = true;
    clearInterval(timer);
    clearInterval(slowTimer);
    disposeEvents();
  };
}
