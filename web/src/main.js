// The hydrotwin console: one page that routes itself.
//   /                 the overview: every session as a live card, recordings, and (trainers)
//                     starting a simulated session
//   /sessions/{id}    a session: 3D twin, plots, gauges, events, e-stop, operator input,
//                     trainer controls
//   /recordings/{id}  a recording replayed (trainers start the replay; the view is the
//                     session view with a timeline)
// At the site hub (`/api/me` says `kind: "hub"`), `/` is the site overview (site.js) and a
// session's page is its telemetry relayed by the hub, with the e-stop over the bus.
// Signing in stores the token in an HttpOnly cookie (POST /api/sign-in); the role the server
// reports decides what the page offers, and the server checks every request again.

import { api, ApiError } from './api.js';
import { el } from './ui.js';
import { overview } from './overview.js';
import { siteOverview } from './site.js';
import { alarmBanner } from './alarms.js';
import { sessionView, replayView } from './session.js';
import { traineeView, classView } from './trainee.js';
import { attemptView } from './attempt.js';

const state = { me: null, dispose: null, alarms: null };
// The theme: dark by default, the header's button switches it, the choice kept here.
document.documentElement.dataset.theme = localStorage.getItem('hydrotwin-theme') || 'dark';
window.__hydrotwin = { ready: false, state };

async function whoAmI() {
  try {
    return await api('/api/me');
  } catch (e) {
    if (e instanceof ApiError && (e.status === 401 || e.status === 403)) return null;
    throw e;
  }
}

export function navigate(path) {
  if (path !== location.pathname) history.pushState({}, '', path);
  render();
}

function signInForm(message) {
  const token = el('input', { type: 'password', placeholder: 'token', autocomplete: 'current-password', 'data-testid': 'token', 'aria-label': 'token' });
  const error = el('span.error', { 'data-testid': 'sign-in-error' }, message || '');
  const form = el('form.sign-in', {
    onsubmit: async (e) => {
      e.preventDefault();
      error.textContent = '';
      try {
        state.me = await api('/api/sign-in', { method: 'POST', body: { token: token.value } });
        render();
      } catch (err) {
        error.textContent = `refused: ${err.message}`;
        token.select();
      }
    },
  }, token, el('button', { type: 'submit', 'data-testid': 'sign-in' }, 'Sign in'), rolesHelp(), error);
  return form;
}

/** What each role may do, and where the tokens are (api.js `can` mirrors the server's rules). */
export const ROLES = [
  ['watcher (no token)', 'watch every session live: the twin, plots, gauges and alarms'],
  ['supervisor', 'watch; e-stop any session; acknowledge alarms; take an operator\'s lease away; read the event log'],
  ['operator', 'watch; take a session\'s lease and drive it (keyboard, gamepad, on-screen stick); e-stop; read the event log'],
  ['trainer', 'watch; start and end sessions and scenarios, inject faults, replay recordings, set the gains; e-stop; acknowledge alarms; read the event log'],
];

/** "Which token?": where the tokens are and what each role may do. */
function rolesHelp() {
  return el('details.roles-help', { 'data-testid': 'roles-help' },
    el('summary', {}, 'Which token?'),
    el('div.roles-box', {},
      el('p', {}, 'The server printed one token per role when it first started, and keeps them in DATA_DIR/tokens.toml (readable by its owner only). Ask whoever runs it for the one your role needs.'),
      el('table', {}, ...ROLES.map(([role, may]) => el('tr', {}, el('th', {}, role), el('td', {}, may))))));
}

function header() {
  const me = state.me;
  const who = me && me.role !== 'anonymous'
    ? el('span.identity', { 'data-testid': 'identity' }, `${me.role} ${me.name}`, ' ',
      el('button', {
        'data-testid': 'sign-out',
        onclick: async () => {
          await api('/api/sign-out', { method: 'POST' }).catch(() => {});
          state.me = await whoAmI();
          render();
        },
      }, 'Sign out'))
    : el('span.identity', {}, me ? el('span', { 'data-testid': 'identity' }, 'watching (anonymous)') : null, signInForm());
  const theme = el('button.theme', {
    'data-testid': 'theme',
    title: 'Switch between the dark and the light theme',
    onclick: () => {
      const next = document.documentElement.dataset.theme === 'dark' ? 'light' : 'dark';
      document.documentElement.dataset.theme = next;
      localStorage.setItem('hydrotwin-theme', next);
      render();
    },
  }, document.documentElement.dataset.theme === 'dark' ? 'Light theme' : 'Dark theme');
  return el('header', {},
    el('a.brand', { href: '/', 'data-link': true }, 'hydrotwin'),
    el('nav', {}, el('a', { href: '/', 'data-link': true }, me && me.kind === 'hub' ? `Site ${me.site}` : 'Overview'),
      me && me.kind !== 'hub' && ['trainer', 'supervisor'].includes(me.role) ? el('a', { href: '/class', 'data-link': true, 'data-testid': 'nav-class' }, 'Class') : null),
    theme, who);
}

async function render() {
  if (state.dispose) {
    try { state.dispose(); } catch (e) { console.warn(e); }
    state.dispose = null;
  }
  const root = document.getElementById('app');
  if (!state.alarms) state.alarms = alarmBanner();
  state.alarms.setRole(state.me?.role ?? 'anonymous');
  root.replaceChildren(header(), state.alarms.element);
  const main = el('main');
  root.append(main);
  if (!state.me) {
    main.append(el('section.panel', {}, el('h2', {}, 'Sign in'),
      el('p', {}, 'This server needs a token to watch. The server printed one per role on its first start; they are in DATA_DIR/tokens.toml. With a token you may:'),
      el('table.roles', {}, ...ROLES.slice(1).map(([role, may]) => el('tr', {}, el('th', {}, role), el('td', {}, may))))));
    window.__hydrotwin.ready = true;
    return;
  }
  const path = location.pathname;
  let match;
  const context = { me: state.me, navigate };
  if ((match = path.match(/^\/sessions\/([^/]+)$/))) {
    state.dispose = await sessionView(main, decodeURIComponent(match[1]), context);
  } else if ((match = path.match(/^\/recordings\/([^/]+)$/))) {
    state.dispose = await replayView(main, decodeURIComponent(match[1]), context);
  } else if (path === '/class') {
    state.dispose = await classView(main);
  } else if ((match = path.match(/^\/trainees\/([^/]+)$/))) {
    state.dispose = await traineeView(main, decodeURIComponent(match[1]));
  } else if ((match = path.match(/^\/attempts\/(\d+)$/))) {
    state.dispose = await attemptView(main, match[1]);
  } else if (state.me.kind === 'hub') {
    state.dispose = await siteOverview(main, context);
  } else {
    state.dispose = await overview(main, context);
  }
  window.__hydrotwin.ready = true;
}

document.addEventListener('click', (e) => {
  const link = e.target.closest && e.target.closest('a[data-link]');
  if (link && !e.ctrlKey && !e.metaKey && !e.shiftKey && e.button === 0) {
    e.preventDefault();
    navigate(link.getAttribute('href'));
  }
});
window.addEventListener('popstate', render);

async function boot() {
  try {
    state.me = await whoAmI();
  } catch (e) {
    document.getElementById('app').replaceChildren(el('p.error', {}, `The server cannot be reached: ${e.message}`));
    return;
  }
  await render();
}

boot();
