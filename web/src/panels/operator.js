// The operator's panel: the lease, enable / disable / reset, modes, the on-screen sticks and
// deadman, the input read and published every 40 ms, the gamepad's rumble, and what the
// operator feels. Drivers get all of it; everyone else the lease's holder and the feel.
// `operatorPanel(parent, session)` → dispose.

import { can } from '../api.js';
import { OperatorInput } from '../input.js';
import { el } from '../ui.js';

/** Interval between reads of the operator's input, ms. */
const READ_MS = 40;

/**
 * @param {HTMLElement} parent where the panel goes
 * @param {{info: object, role: string, live: object, stream: object, call: Function,
 *   feel: HTMLElement, leaseText: HTMLElement, stiffnessShare: () => number,
 *   describe: () => Promise<void>}} session
 * @returns {() => void} dispose
 */
export function operatorPanel(parent, { info, role, live, stream, call, feel, leaseText, stiffnessShare, describe }) {
  const handle = info.handle;
  const disposers = [];
  if (can.drive(role) && handle && info.backend !== 'replay') {
    const input = new OperatorInput(handle);
    disposers.push(() => input.dispose());
    window.__hydrotwin.input = input;
    const lease = el('button', {
      'data-testid': 'lease-acquire',
      onclick: async () => {
        if (live.leaseHeld) {
          if (await call('/session/lease_release')) live.leaseHeld = false;
        } else if (await call('/session/lease_acquire')) {
          live.leaseHeld = true;
        }
        // Who holds it now, at once rather than at the next refresh.
        await describe();
      },
    }, 'Take the lease');
    // The lease is the server's: it is gone when the connection drops.
    const showLease = setInterval(() => {
      lease.textContent = live.leaseHeld ? 'Release the lease' : 'Take the lease';
    }, 100);
    disposers.push(() => clearInterval(showLease));
    const leftStick = el('div.stick', { 'data-testid': 'stick-left', title: 'swing (left/right), reach (up/down)' }, el('div.knob'));
    const rightStick = el('div.stick', { 'data-testid': 'stick-right', title: 'tool (left/right), height (up/down)' }, el('div.knob'));
    const deadman = el('button.deadman', { 'data-testid': 'deadman', title: 'hold to drive (or hold Space, or LB/RB on a gamepad)' }, 'hold to drive');
    input.attachStick(leftStick, 'theta', 'r');
    input.attachStick(rightStick, 'tool', 'z');
    input.attachDeadman(deadman);
    const mode = el('select', { 'data-testid': 'control-mode', onchange: () => call('/session/set_mode', { mode: mode.value }) },
      ['rate', 'position'].map((m) => el('option', { value: m, selected: m === info.control_mode }, m)));
    const reflection = el('select', { 'data-testid': 'reflection', onchange: () => call('/session/set_reflection', { reflection: reflection.value }) },
      ['stiffness', 'none', 'direct', 'coordinating', 'transparent-rate', 'impedance'].map((m) => el('option', { value: m, selected: m === info.reflection }, m)));
    const source = el('span', { 'data-testid': 'input-source' }, 'none');
    parent.append(el('section.panel.operator', {},
      el('h3', {}, 'Operator'),
      el('div.row', {}, 'lease: ', leaseText, ' ', lease),
      el('div.row', {},
        el('button', { 'data-testid': 'enable', onclick: () => call('/session/enable') }, 'Enable'),
        el('button', { 'data-testid': 'disable', onclick: () => call('/session/disable') }, 'Disable'),
        el('button', { 'data-testid': 'reset', onclick: () => call('/session/reset') }, 'Reset e-stop')),
      el('div.row', {}, el('label', {}, 'control ', mode), el('label', {}, 'reflection ', reflection)),
      // The felling head (a simulated feller-buncher among trees): grab, saw, release.
      info.backend === 'sim' && info.machine.startsWith('feller-buncher')
        ? el('div.row', { 'data-testid': 'head' }, 'head: ',
          ...[['grab', 'Grab'], ['saw_on', 'Saw'], ['saw_off', 'Stop saw'], ['release', 'Release']].map(([action, label]) =>
            el('button', { 'data-testid': `head-${action}`, onclick: () => call('/session/head', { action }) }, label)))
        : null,
      el('div.sticks', {}, leftStick, deadman, rightStick),
      el('div.row.hint', {}, 'Keys: W/S reach, A/D swing, R/F height, Q/E tool, Z/C roll; hold Space as deadman. Input: ', source),
      el('h4', {}, 'What you feel (stiffness; shaded: deadband, ticks: detent notch)'), feel));
    // The stream's worker publishes the newest of these every 40 ms while the lease is held
    // (and the deadman released once the page has not read its input for 100 ms).
    const read = () => stream.setInput(input.update(), live.leaseHeld);
    const reader = setInterval(read, READ_MS);
    disposers.push(() => clearInterval(reader));
    let frame;
    const poll = () => {
      read();
      source.textContent = `${input.source}${input.deadman ? ', deadman held' : ''}${input.pad ? ` · gamepad ${input.pad.gamepad.id}` : ''}`;
      frame = requestAnimationFrame(poll);
    };
    poll();
    disposers.push(() => cancelAnimationFrame(frame));
    // Haptic stand-in: rumble with the stiffness and the force, ten times a second.
    const rumble = setInterval(() => {
      const force = Math.hypot(...live.force.slice(0, 3).map((f) => (Number.isFinite(f) ? f : 0)));
      input.rumble(stiffnessShare(), Math.min(force / 40e3, 1));
    }, 100);
    disposers.push(() => clearInterval(rumble));
  } else {
    parent.append(el('section.panel.operator', {}, el('h3', {}, 'Operator'), el('div.row', {}, 'lease: ', leaseText),
      el('p.hint', {}, info.backend === 'replay' ? 'A replay cannot be driven.' : 'Sign in as an operator to drive.'), feel));
  }

  return () => {
    for (const d of disposers.reverse()) {
      try { d(); } catch (e) { console.warn(e); }
    }
  };
}
