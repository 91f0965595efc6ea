// A replay's timeline: the scrubber, play / pause and speed (trainers), the position.
// `replayTimeline(parent, before, session)` → dispose; it sets `replay.update(status)`,
// which the session view calls with each status it reads.

import { api, can } from '../api.js';
import { el, fmt } from '../ui.js';

/**
 * @param {HTMLElement} parent where the timeline goes
 * @param {HTMLElement} before the element it goes before
 * @param {{id: string, role: string, replay: object, call: Function}} session
 * @returns {() => void} dispose
 */
export function replayTimeline(parent, before, { id, role, replay, call }) {
  const slider = el('input', { type: 'range', min: '0', max: '1', step: '0.01', value: '0', 'data-testid': 'replay-scrubber' });
  const position = el('span', { 'data-testid': 'replay-time' }, '—');
  const play = el('button', {
    'data-testid': 'replay-play',
    onclick: async () => {
      // Act on the replay's state now, not as last polled.
      try { replay.update((await api(`/api/sessions/${encodeURIComponent(id)}`)).status); } catch { /* as last polled */ }
      if (replay.ended) await call('/session/replay', { action: 'seek', t_s: 0 });
      await call('/session/replay', { action: replay.playing && !replay.ended ? 'pause' : 'play' });
    },
  }, 'Pause');
  const speed = el('select', { 'data-testid': 'replay-speed', onchange: () => call('/session/replay', { action: 'speed', speed: Number(speed.value) }) },
    ['0.25', '0.5', '1', '2', '4', '10'].map((s) => el('option', { value: s, selected: s === '1' }, `${s}×`)));
  let dragging = false;
  slider.addEventListener('input', () => { dragging = true; });
  slider.addEventListener('change', () => {
    dragging = false;
    call('/session/replay', { action: 'seek', t_s: Number(slider.value) });
  });
  const controls = can.manage(role) ? [play, speed] : [el('span.hint', {}, 'Trainers control the replay.')];
  if (!can.manage(role)) slider.disabled = true;
  const timeline = el('div.timeline.panel', {}, el('span', {}, `Recording ${replay.recording}`), slider, position, ...controls);
  parent.insertBefore(timeline, before);
  replay.update = (status) => {
    if (!status || !status.replay) return;
    replay.playing = status.replay === 'playing';
    replay.ended = status.replay === 'ended';
    play.textContent = replay.ended ? 'From the start' : replay.playing ? 'Pause' : 'Play';
    slider.max = String(status.duration_s || 1);
    if (!dragging) slider.value = String(status.time_s || 0);
    position.textContent = `${fmt(status.time_s, 's', 1)} of ${fmt(status.duration_s, 's', 1)} · ${status.replay} · ${status.speed}×`;
  };
  return () => {
    replay.update = () => {};
    timeline.remove();
  };
}
