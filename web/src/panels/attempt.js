// A scenario session's attempt: the scenario's task as it is driven, scored live by the
// scenario's own metrics (the server's `attempt` in the session's description). While it
// waits, what begins it; while it runs, how far it is and how each metric stands; at its end
// the verdict, each metric passed or not, the incidents and the trainee's record one click
// away. A trainer (`instruct`) pauses and resumes it, ends it, restarts the scenario and adds
// notes.
// `attemptPanel(parent, info, {instruct, say})` → `{update(info), dispose()}`.

import { api } from '../api.js';
import { el } from '../ui.js';

/** A metric's value in few digits (its unit is in its name: `_m`, `_n`, `_rad`, …). */
function value(v) {
  if (typeof v !== 'number' || !Number.isFinite(v)) return '—';
  const a = Math.abs(v);
  return a !== 0 && (a < 1e-3 || a >= 1e5) ? v.toExponential(2) : v.toPrecision(3);
}

/** What a metric must be: `≥ min`, `≤ max` or both. */
function bound(m) {
  const parts = [];
  if (typeof m.min === 'number') parts.push(`≥ ${value(m.min)}`);
  if (typeof m.max === 'number') parts.push(`≤ ${value(m.max)}`);
  return parts.join(', ');
}

/**
 * @param {HTMLElement} parent
 * @param {object} info the session's description
 * @param {{instruct: boolean, say: Function}} options `instruct`: the instructor's controls
 */
export function attemptPanel(parent, info, { instruct = false, say = () => {} } = {}) {
  const stage = el('p', { 'data-testid': 'attempt-stage' });
  const bar = el('progress', { max: '1', value: '0', 'data-testid': 'attempt-progress' });
  const metrics = el('tbody');
  const incidents = el('ul.incidents', { 'data-testid': 'attempt-incidents' });
  const record = el('p');
  const notes = el('ul.notes', { 'data-testid': 'attempt-notes' });
  const send = async (body) => {
    try {
      await api(`/api/sessions/${encodeURIComponent(info.id)}/attempt`, { method: 'POST', body });
    } catch (e) { say(`attempt: ${e.message}`, 2); }
  };
  const pause = el('button', { 'data-testid': 'attempt-pause', onclick: () => send({ action: pause.dataset.paused === '1' ? 'resume' : 'pause' }) }, 'Pause');
  const noteText = el('input', { type: 'text', maxlength: '2000', placeholder: 'a note on this attempt', 'data-testid': 'attempt-note-text' });
  const controls = instruct ? el('div.row.controls', {}, pause,
    el('button.danger', { 'data-testid': 'attempt-end', onclick: () => { if (window.confirm('End this attempt now? It is scored as it stands.')) send({ action: 'end' }); } }, 'End attempt'),
    el('button', { 'data-testid': 'attempt-restart', title: 'the machine and its world back at the scenario\'s start; a new attempt', onclick: () => { if (window.confirm('Restart the scenario? An attempt under way is kept as ended.')) send({ action: 'restart' }); } }, 'Restart scenario'),
    noteText,
    el('button', { 'data-testid': 'attempt-note', onclick: () => { if (noteText.value.trim()) { send({ action: 'note', text: noteText.value }); noteText.value = ''; } } }, 'Add note')) : null;
  const panel = el('section.panel.attempt', { 'data-testid': 'attempt' },
    el('h3', {}, `Attempt: ${info.attempt?.scenario ?? info.scenario}${info.trainee ? ` by ${info.trainee}` : ''}`),
    stage, bar, controls,
    el('table.metrics', { 'data-testid': 'attempt-metrics' },
      el('thead', {}, el('tr', {}, ['metric', 'now', 'must be', ''].map((h) => el('th', {}, h)))), metrics),
    el('h4', {}, 'Incidents'), incidents, el('h4', {}, 'Notes'), notes, record);
  parent.append(panel);

  const update = (described) => {
    const a = described?.attempt;
    if (!a) return;
    const duration = a.duration_s || 0;
    const elapsed = a.elapsed_s || 0;
    bar.value = duration > 0 ? Math.min(1, elapsed / duration) : 0;
    stage.textContent = a.stage === 'waiting'
      ? `Waiting: the attempt begins when the operator enables (${duration.toFixed(0)} s of the scenario's task).`
      : a.stage === 'running'
        ? `Running: ${elapsed.toFixed(1)} of ${duration.toFixed(1)} s.`
        : `Scored: ${a.passed ? 'passed' : 'not passed'} after ${elapsed.toFixed(1)} s.`;
    panel.dataset.stage = a.stage;
    if (a.paused && a.stage === 'running') stage.textContent = `Paused at ${elapsed.toFixed(1)} of ${duration.toFixed(1)} s: resume, then the operator enables.`;
    pause.dataset.paused = a.paused ? '1' : '0';
    pause.textContent = a.paused ? 'Resume' : 'Pause';
    // After its end only a restart is left (a new attempt at the scenario).
    if (controls) for (const b of controls.children) b.hidden = a.stage === 'scored' && b.dataset.testid !== 'attempt-restart';
    notes.replaceChildren(...((a.notes || []).length
      ? a.notes.map((n) => el('li', {}, `${typeof n.t_s === 'number' ? `${n.t_s.toFixed(1)} s` : 'after'} — ${n.by}: ${n.text}`))
      : [el('li.none', {}, 'None.')]));
    const rows = Object.entries(a.metrics || {}).map(([name, m]) => {
      const known = typeof m.value === 'number';
      const verdict = !known ? '—' : m.passed ? '✓' : '✗';
      return el(`tr.${!known ? 'unknown' : m.passed ? 'pass' : 'fail'}`, { 'data-metric': name },
        el('td', {}, name.replaceAll('_', ' ')), el('td.num', {}, value(m.value)), el('td', {}, bound(m)),
        el('td', { title: !known ? 'not reached yet' : m.passed ? 'within its bounds' : 'outside its bounds' }, verdict));
    });
    metrics.replaceChildren(...rows);
    const list = a.incidents || [];
    incidents.replaceChildren(...(list.length
      ? list.map((i) => el('li', {}, `${i.t_s.toFixed(2)} s — ${i.kind.replaceAll('_', ' ')}: ${i.detail}`))
      : [el('li.none', {}, 'None.')]));
    if (a.stage === 'scored' && info.trainee) {
      record.replaceChildren(el('a', { href: `/trainees/${encodeURIComponent(info.trainee)}`, 'data-link': true, 'data-testid': 'trainee-record' },
        `${info.trainee}'s record`), ...(typeof a.attempt === 'number' ? [' — ', el('a', { href: `/attempts/${a.attempt}`, 'data-link': true, 'data-testid': 'attempt-compare' },
        `attempt ${a.attempt} beside the reference run`)] : []));
    }
  };
  update(info);
  return { update, dispose: () => panel.remove() };
}
