// The trainer's panel: inject a sensor fault, end the session, the trainee's last scores.
// `trainerPanel(parent, session)` → dispose.

import { api } from '../api.js';
import { el, fmt } from '../ui.js';

/**
 * @param {HTMLElement} parent where the panel goes
 * @param {{id: string, info: object, call: Function, say: Function, navigate: Function}} session
 * @returns {() => void} dispose
 */
export function trainerPanel(parent, { id, info, call, say, navigate }) {
  const coordinates = info.coordinates || [];
  const channels = [];
  for (let j = 0; j < coordinates.length; j += 1) channels.push(`joint:${j}`, `pressure:${j}:head`, `pressure:${j}:rod`);
  const channel = el('select', { 'data-testid': 'fault-channel' }, channels.map((c) => el('option', { value: c }, c)));
  const kind = el('select', { 'data-testid': 'fault-kind' }, ['stuck', 'nan', 'dropout', 'spike'].map((k) => el('option', { value: k }, k)));
  const amplitude = el('input', { type: 'number', step: 'any', value: '0.2', 'data-testid': 'fault-amplitude', title: 'spike amplitude (rad or Pa)' });
  const duration = el('input', { type: 'number', step: 'any', min: '0.1', max: '600', value: '2', 'data-testid': 'fault-duration' });
  const scores = el('div.scores', { 'data-testid': 'scores' });
  const panel = el('section.panel.trainer', {}, el('h3', {}, 'Trainer'),
    el('div.row', {}, el('label', {}, 'channel ', channel), el('label', {}, 'kind ', kind)),
    el('div.row', {}, el('label', {}, 'amplitude ', amplitude, ' rad or Pa'), el('label', {}, 'for ', duration, ' s')),
    el('div.row', {},
      el('button', {
        'data-testid': 'inject-fault',
        onclick: () => call('/session/inject_fault', { channel: channel.value, kind: kind.value, amplitude: Number(amplitude.value), duration_s: Number(duration.value) }),
      }, 'Inject fault'),
      el('button.danger', {
        'data-testid': 'end-session',
        onclick: async () => {
          if (!window.confirm(`End session ${id}? Its recording is closed and catalogued.`)) return;
          try {
            await api(`/api/sessions/${encodeURIComponent(id)}`, { method: 'DELETE' });
            navigate('/');
          } catch (e) { say(`end: ${e.message}`, 2); }
        },
      }, 'End the session')),
    el('h4', {}, `Scores${info.trainee ? ` of ${info.trainee}` : ''}`), scores,
    info.trainee ? el('a', { href: `/trainees/${encodeURIComponent(info.trainee)}`, 'data-link': true, 'data-testid': 'trainer-trainee-record' }, `${info.trainee}'s record and progress`) : null);
  parent.append(panel);
  if (info.trainee) {
    api(`/api/trainees/${encodeURIComponent(info.trainee)}/scores`).then(({ scores: list }) => {
      scores.replaceChildren(list.length
        ? el('table', {}, el('tr', {}, ['scenario', 'metric', 'value', 'passed'].map((h) => el('th', {}, h))),
          ...list.slice(-20).map((s) => el('tr', {}, el('td', {}, s.scenario), el('td', {}, s.metric), el('td', {}, fmt(s.value, '', 3)), el('td', {}, s.passed ? 'yes' : 'no'))))
        : el('p', {}, 'No scores yet.'));
    }).catch((e) => scores.replaceChildren(el('p.error', {}, e.message)));
  } else {
    scores.append(el('p', {}, 'No trainee named for this session.'));
  }
  return () => panel.remove();
}
