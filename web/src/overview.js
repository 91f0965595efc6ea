// The supervisor overview: every session as a tile of a dense control-room grid (16 fit on a
// 1920×1080 screen: a live thumbnail from the server's renderer, machine, backend, operator,
// mode, state, stability and tip-over margins, its alarms in words; coloured by the worst),
// refreshed every second; the recordings; trainers start simulated sessions here.

import { api, can } from './api.js';
import { el, fmt, describeState, judge, MARGIN_LEVELS } from './ui.js';
import { eventsPanel } from './panels/events.js';
import { ALARM_WORDS, attention } from './alarms.js';

const REFRESH_MS = 1000;
/** A thumbnail is rendered by the server: each is renewed every 5 s, less often with more than 4. */
const thumbnailMs = (tiles) => 5000 * Math.max(1, Math.ceil(tiles / 4));

/** When each session's time last advanced, on this browser's clock: `id -> {timeS, atMs}`. */
const progress = new Map();

/** A tile's line `label value`, coloured by `levels` of `value` (good, warn, bad), explained by `title`. */
function reading(label, text, testid, { value = NaN, levels = null, title = '' } = {}) {
  const line = el('span.reading', { title }, el('span.label', {}, label), ' ', el('span', { 'data-testid': testid }, text));
  if (levels && Number.isFinite(value)) line.dataset.level = judge(levels, value);
  return line;
}

/**
 * A session's tile in the control-room grid: thumbnail, id and machine, state, operator,
 * mode, the stability and tip-over margins, and its alarms in words (or "no alarms").
 */
function tile(session, thumbnails, alarms, tiles) {
  const status = session.status || {};
  const seen = progress.get(session.id);
  const nowMs = performance.now();
  if (!seen || seen.timeS !== status.time_s) progress.set(session.id, { timeS: status.time_s, atMs: nowMs });
  // Stale: the session's time has not advanced for this long (a stopped loop or stream).
  const staleMs = seen && seen.timeS === status.time_s ? nowMs - seen.atMs : 0;
  const state = describeState(session.status, session.backend === 'replay' ? NaN : staleMs);
  let thumbnail = thumbnails.get(session.id);
  if (!thumbnail) {
    thumbnail = el('img.thumbnail', { alt: `${session.machine} ${session.id}`, width: 160, height: 90 });
    thumbnail.onerror = () => { thumbnail.classList.add('unavailable'); };
    thumbnail.dataset.loaded = '0';
    thumbnails.set(session.id, thumbnail);
  }
  const now = Date.now();
  if (now - Number(thumbnail.dataset.loaded) > thumbnailMs(tiles)) {
    thumbnail.dataset.loaded = String(now);
    thumbnail.src = `/api/sessions/${encodeURIComponent(session.id)}/snapshot.png?w=320&h=180&camera=iso&at=${now}`;
  }
  const margin = session.stability_margin;
  const attentionLevel = attention(alarms);
  return el('a.card', {
    href: `/sessions/${encodeURIComponent(session.id)}`, 'data-link': true, 'data-testid': `card-${session.id}`,
    'data-attention': attentionLevel || 'none',
  },
  thumbnail,
  el('div.card-body', {},
    el('div.card-title', {}, el('strong', {}, session.id), ' ', el('span.machine', {}, session.machine),
      el('span.state', { class: `state ${state.cls}`, 'data-testid': `state-${session.id}` }, state.text)),
    el('div.card-line', {}, `${session.backend}${session.scenario ? ` · ${session.scenario}` : ''} · ${session.control_mode} · ${session.reflection}`),
    el('div.card-line', {}, reading('operator', session.operator || (session.trainee ? `— (trainee ${session.trainee})` : '—'), `operator-${session.id}`)),
    el('div.card-line', {},
      reading('stability', Number.isFinite(margin) ? `${(margin * 100).toFixed(0)} %` : '—', `stability-${session.id}`, {
        value: margin, levels: MARGIN_LEVELS.stability,
        title: 'Stability margin: headroom of the joystick\'s K_max under the certificate (4.14). 10 % or more is good; negative is uncertified and may oscillate.',
      }),
      reading('tip-over', fmt(status.tip_over_margin_m, 'm', 2), `tip-${session.id}`, {
        value: status.tip_over_margin_m, levels: MARGIN_LEVELS.tipOver,
        title: 'Tip-over margin: how far the centre of mass is inside the tipping line. 0.6 m or more is good, below 0.3 m an alarm.',
      }),
      reading('t', fmt(status.time_s, 's', 0), `time-${session.id}`, { title: 'Session time' }))),
  el('ul.card-alarms', { 'data-testid': `card-alarms-${session.id}` },
    alarms.length
      ? alarms.map((a) => el('li', { class: a.acknowledged_by ? 'acknowledged' : '' }, `${ALARM_WORDS[a.kind] ?? a.kind}: ${a.message}`))
      : [el('li.quiet', {}, session.backend === 'replay' ? 'a replay' : 'no alarms')]));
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
  const summary = el('span.summary', { 'data-testid': 'attention' });
  const recordings = el('table.recordings', { 'data-testid': 'recordings' });
  const problem = el('p.error');
  main.append(el('section', {}, el('h2', {}, 'Sessions ', summary), problem, cards));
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
      const [{ sessions }, { alarms }] = await Promise.all([api('/api/sessions'), api('/api/alarms')]);
      const of = (id) => alarms.filter((a) => a.session === id);
      cards.replaceChildren(...(sessions.length ? sessions.map((s) => tile(s, thumbnails, of(s.id), sessions.length)) : [el('p', {}, 'No sessions are running.')]));
      const needing = sessions.filter((s) => of(s.id).length).length;
      summary.textContent = sessions.length ? `${sessions.length} · ${needing ? `${needing} need${needing === 1 ? 's' : ''} attention` : 'none needs attention'}` : '';
      summary.dataset.level = needing ? 'bad' : 'good';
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
