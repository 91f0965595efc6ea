// The session's event log, refreshed every 2 s for those who may read it.
// `eventsPanel(parent, session)` → dispose.

import { api, can } from '../api.js';
import { el } from '../ui.js';

/**
 * @param {HTMLElement} parent where the panel goes
 * @param {{id: string, role: string}} session
 * @returns {() => void} dispose
 */
export function eventsPanel(parent, { id, role }) {
  const events = el('table.events', { 'data-testid': 'events' });
  const panel = el('section.panel', {}, el('h3', {}, 'Events'), can.audit(role) ? events : el('p.hint', {}, 'Sign in to read the event log.'));
  parent.append(panel);
  if (!can.audit(role)) return () => panel.remove();
  const refresh = async () => {
    try {
      const list = (await api(`/api/events?session=${encodeURIComponent(id)}&limit=15`)).events;
      events.replaceChildren(...list.map((e) => el('tr', {},
        el('td', {}, new Date(e.at_ms).toLocaleTimeString()), el('td', {}, `${e.role} ${e.principal}`),
        el('td', {}, e.action), el('td', {}, e.detail), el('td', {}, e.outcome))));
    } catch (e) {
      events.replaceChildren(el('tr', {}, el('td', {}, e.message)));
    }
  };
  refresh();
  const timer = setInterval(refresh, 2000);
  return () => {
    clearInterval(timer);
    panel.remove();
  };
}
