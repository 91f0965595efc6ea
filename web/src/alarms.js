// The alarm banner, on every page: the active alarms of this server's sessions (or, at the
// hub, of the whole site) from GET /api/alarms, each with its session (a link), cause and
// since when; supervisors and trainers acknowledge them (POST /api/alarms/ack, logged). An
// acknowledged alarm stays listed, muted, until it clears.

import { api, can } from './api.js';
import { el } from './ui.js';

const REFRESH_MS = 1000;

/** What each kind of alarm is, in words. */
export const ALARM_WORDS = {
  e_stopped: 'E-STOPPED',
  halted: 'HALTED',
  faulted: 'FAULT',
  link_lost: 'LINK LOST',
  tip_over_margin_low: 'TIP-OVER MARGIN LOW',
  stability_uncertified: 'STABILITY UNCERTIFIED',
  recording_failed: 'NOT RECORDING',
  stale: 'STALE DATA',
  lost: 'SERVER LOST',
};

/** Alarms that mean the machine is stopped, faulted or unheard of (the rest are warnings). */
const STOPPING = ['e_stopped', 'halted', 'faulted', 'link_lost', 'lost', 'server_lost', 'stale'];

/** The worst of `alarms` (`{kind}`), for a tile's colour: `bad`, `warn`, or '' for none. */
export function attention(alarms) {
  if (alarms.some((a) => STOPPING.includes(a.kind))) return 'bad';
  return alarms.length ? 'warn' : '';
}

/** The banner: `element` to put under the header; `setRole(role)` when the user changes. */
export function alarmBanner() {
  const list = el('ul.alarms', { role: 'alert', 'aria-live': 'assertive', 'data-testid': 'alarms' });
  let role = 'anonymous';
  const item = (alarm) => {
    const ack = alarm.acknowledged_by
      ? el('span.hint', {}, `acknowledged by ${alarm.acknowledged_by}`)
      : can.acknowledge(role)
        ? el('button', {
          'data-testid': `ack-${alarm.kind}-${alarm.session}`,
          onclick: async () => {
            try {
              await api('/api/alarms/ack', { method: 'POST', body: { session: alarm.session, kind: alarm.kind } });
              refresh();
            } catch (e) {
              console.warn(`acknowledge: ${e.message}`);
            }
          },
        }, 'Acknowledge')
        : null;
    return el('li', { class: `alarm ${alarm.kind}${alarm.acknowledged_by ? ' acknowledged' : ''}`, 'data-testid': `alarm-${alarm.kind}-${alarm.session}` },
      el('strong', {}, ALARM_WORDS[alarm.kind] ?? alarm.kind), ' ',
      el('a', { href: `/sessions/${encodeURIComponent(alarm.session)}`, 'data-link': true }, alarm.session), ' ',
      el('span', {}, alarm.message), ' ',
      el('span.hint', {}, `since ${new Date(alarm.since_ms).toLocaleTimeString()}`), ' ', ack);
  };
  let shown = '';
  const refresh = async () => {
    try {
      const { alarms } = await api('/api/alarms');
      // Rebuilt only when something changed (a button being pressed stays where it is).
      const now = JSON.stringify([role, alarms]);
      if (now === shown) return;
      shown = now;
      list.replaceChildren(...alarms.map(item));
      list.hidden = alarms.length === 0;
    } catch {
      // Not signed in where watching needs a token, or the server is away: the page says so.
      list.hidden = true;
    }
  };
  refresh();
  setInterval(refresh, REFRESH_MS);
  return { element: list, setRole: (r) => { role = r; refresh(); } };
}
