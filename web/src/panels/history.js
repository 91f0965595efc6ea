// The live timeline: what the page shows over the last `HISTORY_S` seconds, kept at 10 Hz;
// scrub back to see the twin, the gauges and the plots as they were, and return to live.
// The state badge, the alarms and the e-stop always stay live.
// `liveTimeline(parent, before, onView)` → `{record(live), viewing(), dispose()}`: the session
// view records its live readings every 100 ms and shows `viewing()` (null when live).

import { el, fmt } from '../ui.js';

/** How far back the timeline reaches, s. */
export const HISTORY_S = 300;

/**
 * @param {HTMLElement} parent where the timeline goes
 * @param {HTMLElement} before the element it goes before
 * @param {(record: object|null) => void} onView called with the reading scrubbed to, or null
 *   on returning to live
 */
export function liveTimeline(parent, before, onView) {
  /** `{timeS, reading}`, oldest first: shallow copies of the session view's live readings. */
  const samples = [];
  let viewing = null;
  const slider = el('input', {
    type: 'range', min: '0', max: '0', step: '0.1', value: '0', 'data-testid': 'history-scrubber',
    'aria-label': `Scrub back through the last ${HISTORY_S / 60} minutes`,
  });
  const position = el('span', { 'data-testid': 'history-time' }, 'live');
  const back = el('button', { 'data-testid': 'history-live', disabled: true }, 'Back to live');
  const timeline = el('div.timeline.panel', { 'data-testid': 'history' },
    el('span', {}, `Last ${HISTORY_S / 60} min`), slider, position, back);
  parent.insertBefore(timeline, before);

  /** The newest sample at or before `timeS` (the oldest if none is). */
  const at = (timeS) => {
    let lo = 0;
    let hi = samples.length - 1;
    while (lo < hi) {
      const mid = (lo + hi + 1) >> 1;
      if (samples[mid].timeS <= timeS) lo = mid; else hi = mid - 1;
    }
    return samples[lo];
  };
  const show = () => {
    const newest = samples[samples.length - 1];
    if (!newest) return;
    slider.min = String(samples[0].timeS);
    slider.max = String(newest.timeS);
    if (!viewing) {
      slider.value = String(newest.timeS);
      position.textContent = 'live';
      timeline.dataset.live = 'true';
    } else {
      position.textContent = `${fmt(newest.timeS - viewing.timeS, 's', 1)} ago (t = ${fmt(viewing.timeS, 's', 1)})`;
      timeline.dataset.live = 'false';
    }
    back.disabled = !viewing;
  };
  slider.addEventListener('input', () => {
    const newest = samples[samples.length - 1];
    if (!newest) return;
    const t = Number(slider.value);
    // The end of the slider is live.
    viewing = t >= newest.timeS - 0.05 ? null : at(t);
    onView(viewing);
    show();
  });
  back.addEventListener('click', () => {
    viewing = null;
    onView(null);
    show();
  });
  return {
    /** Keeps a copy of `live` when its session time has advanced. */
    record(live) {
      if (!Number.isFinite(live.timeS)) return;
      const newest = samples[samples.length - 1];
      if (newest && live.timeS <= newest.timeS) {
        // A session restarted from 0 (or a clock that went back): a new history.
        if (live.timeS < newest.timeS - 1) samples.length = 0; else return;
      }
      samples.push({ timeS: live.timeS, reading: { ...live } });
      if (samples[0].timeS < live.timeS - HISTORY_S - 10) {
        samples.splice(0, samples.findIndex((s) => s.timeS >= live.timeS - HISTORY_S));
      }
      show();
    },
    /** The sample shown (`{timeS, reading}`), or null when live. */
    viewing: () => viewing,
    samples: () => samples.length,
    dispose() { timeline.remove(); },
  };
}
