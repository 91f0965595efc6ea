// Small DOM helpers, number formatting with units, gauges.

/** `el('div.card', {onclick}, child, …)`: an element with classes, attributes and children. */
export function el(spec, attributes = {}, ...children) {
  const [tag, ...classes] = spec.split('.');
  const node = document.createElement(tag || 'div');
  if (classes.length) node.className = classes.join(' ');
  for (const [key, value] of Object.entries(attributes || {})) {
    if (value === undefined || value === null || value === false) continue;
    if (key.startsWith('on')) node.addEventListener(key.slice(2), value);
    else if (key === 'text') node.textContent = value;
    else node.setAttribute(key, value === true ? '' : value);
  }
  for (const child of children.flat()) {
    if (child === null || child === undefined || child === false) continue;
    node.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return node;
}

/** `value` with `digits` decimals and its unit, or an em dash when it is not a number. */
export function fmt(value, unit, digits = 1) {
  if (typeof value !== 'number' || !Number.isFinite(value)) return `— ${unit}`;
  return `${value.toFixed(digits)} ${unit}`;
}

/** A duration in ms as "850 ms" or "12.3 s". */
export function age(ms) {
  if (!Number.isFinite(ms)) return '—';
  return ms < 1000 ? `${Math.max(0, Math.round(ms))} ms` : `${(ms / 1000).toFixed(1)} s`;
}

/** The unit of a task coordinate's force: torque for angles, force for lengths. */
export function forceUnit(coordinate) {
  return ['theta', 'bucket_angle', 'pitch', 'roll'].includes(coordinate) ? 'kN·m' : 'kN';
}

/** The unit of a handle axis's stiffness. */
export function stiffnessUnit(axisIndex) {
  return axisIndex < 3 ? 'N/m' : 'N·m/rad';
}

/** What good is for the margins, wherever they are shown (`{good, warn}` of the value). */
export const MARGIN_LEVELS = {
  /** The stability margin's K_max headroom under (4.14): 10 % or more good, negative uncertified. */
  stability: { good: (h) => h >= 0.1, warn: (h) => h >= 0 },
  /** The tip-over margin, m: 0.6 m or more good, below 0.3 m an alarm. */
  tipOver: { good: (m) => m >= 0.6, warn: (m) => m >= 0.3 },
};

/** `value` judged by `levels`: `good`, `warn`, `bad`, or '' when it is not a number. */
export function judge(levels, value) {
  if (!Number.isFinite(value)) return '';
  return levels.good(value) ? 'good' : levels.warn(value) ? 'warn' : 'bad';
}

/**
 * A horizontal gauge: label, a bar filled to `share` (0…1), the value with its unit, and
 * what it measures and what good is (`explain`: the tooltip and a legend under it). With
 * `levels` (`{good: (v) => bool, warn: (v) => bool}` of the value `set` is given) the bar
 * and the gauge are coloured by those thresholds (`good`, `warn`, else `bad`); without, it
 * is coloured green → red by its share (`dangerHigh`: high is bad) or, with `neutral`, not.
 */
export class Gauge {
  constructor(container, label, { testid, dangerHigh = true, explain = '', levels = null, neutral = false } = {}) {
    this.dangerHigh = dangerHigh;
    this.levels = levels;
    this.neutral = neutral;
    this.fill = el('div.fill');
    this.value = el('span.value', { 'data-testid': testid }, '—');
    this.element = el('div.gauge', { title: explain, 'data-testid': testid && `${testid}-gauge` },
      el('span.label', {}, label), el('div.bar', {}, this.fill), this.value,
      explain ? el('span.legend', { 'data-testid': testid && `${testid}-legend` }, explain) : null);
    container.append(this.element);
  }

  /** Shows `share` (0…1) and `text`; `value` is what `levels` judge. */
  set(share, text, value = NaN) {
    const s = Number.isFinite(share) ? Math.max(0, Math.min(1, share)) : 0;
    this.fill.style.width = `${(s * 100).toFixed(1)}%`;
    this.value.textContent = text;
    let level = '';
    if (this.levels) {
      level = judge(this.levels, value);
      this.fill.style.background = level ? `var(--${level === 'good' ? 'ok' : level})` : 'var(--muted)';
    } else if (this.neutral) {
      this.fill.style.background = 'var(--accent)';
    } else {
      const bad = this.dangerHigh ? s : 1 - s;
      this.fill.style.background = `hsl(${(120 * (1 - bad)).toFixed(0)} 70% 45%)`;
    }
    this.element.dataset.level = level;
  }
}

/** What a hardware session's machine reported or failed to do (`machine_fault` in the status). */
const MACHINE_FAULTS = {
  link_lost: 'machine link lost',
  machine_e_stop: "the machine's own e-stop",
  valves_unpowered: 'valves unpowered',
  restarted: 'the machine restarted',
};

/** Session state in words and a CSS class, saying "not recording" when its recording failed. */
export function describeState(status, staleMs) {
  const state = describeSafety(status, staleMs);
  if (status?.recording?.state === 'failed') {
    return { text: `${state.text} · not recording`, cls: state.cls, title: `recording failed: ${status.recording.error}` };
  }
  return state;
}

/** Session state in words and a CSS class: running, disabled, timed out, e-stopped (fallen over), faulted, stale. */
function describeSafety(status, staleMs) {
  if (!status) return { text: 'no data', cls: 'stale' };
  if (status.replay) return { text: `replay ${status.replay}`, cls: 'replay' };
  if (Number.isFinite(staleMs) && staleMs > 1000) return { text: `stale link (${age(staleMs)})`, cls: 'stale' };
  if (status.faulted) return { text: 'faulted', cls: 'faulted' };
  if (status.fallen) return { text: 'e-stopped: the machine fell over', cls: 'estopped' };
  switch (status.safety) {
    case 'e_stopped': return { text: 'e-stopped', cls: 'estopped' };
    case 'running': return { text: 'running', cls: 'running' };
    case 'timed_out': return { text: 'halted (no deadman)', cls: 'halted' };
    case 'stream_lost': return { text: 'halted: input lost, enable again', cls: 'halted' };
    case 'unstable': return { text: 'halted: force loop oscillated, enable again', cls: 'halted' };
    case 'machine_fault': return { text: `halted: ${MACHINE_FAULTS[status.machine_fault] ?? 'machine fault'}, enable again`, cls: 'faulted' };
    case 'disabled': return { text: 'disabled', cls: 'disabled' };
    default: return { text: String(status.safety ?? 'unknown'), cls: 'stale' };
  }
}

/**
 * A pane divider (`role="separator"`): dragging it, or its arrow keys when focused, sets the
 * CSS length `variable` on `target` within `min`…`max` px (from `initial`); `sign` −1 where
 * dragging right or down shrinks it. The size is kept in `localStorage` under `key`.
 */
export function splitter(target, { variable, orientation, min, max, initial, sign = 1, key, testid, label }) {
  const handle = el(`div.splitter.${orientation}`, {
    role: 'separator', tabindex: '0', 'aria-orientation': orientation, 'aria-label': label, title: `${label}: drag, or arrow keys`,
    'data-testid': testid, 'aria-valuemin': String(min), 'aria-valuemax': String(max),
  });
  const apply = (px) => {
    const size = Math.round(Math.max(min, Math.min(max, px)));
    target.style.setProperty(variable, `${size}px`);
    handle.setAttribute('aria-valuenow', String(size));
    try { localStorage.setItem(key, String(size)); } catch { /* private mode: not kept */ }
    return size;
  };
  const current = () => Number(handle.getAttribute('aria-valuenow'));
  let kept = NaN;
  try { kept = Number(localStorage.getItem(key) ?? NaN); } catch { /* private mode */ }
  apply(kept > 0 ? kept : initial);
  const along = (e) => (orientation === 'vertical' ? e.clientX : e.clientY);
  handle.addEventListener('pointerdown', (e) => {
    e.preventDefault();
    const from = along(e);
    const start = current();
    try { handle.setPointerCapture(e.pointerId); } catch { /* a pointer the page did not see go down */ }
    const move = (m) => apply(start + sign * (along(m) - from));
    const up = () => {
      handle.removeEventListener('pointermove', move);
      handle.removeEventListener('pointerup', up);
      handle.removeEventListener('pointercancel', up);
    };
    handle.addEventListener('pointermove', move);
    handle.addEventListener('pointerup', up);
    handle.addEventListener('pointercancel', up);
  });
  handle.addEventListener('keydown', (e) => {
    const step = e.shiftKey ? 50 : 10;
    const keys = orientation === 'vertical' ? { ArrowLeft: -1, ArrowRight: 1 } : { ArrowUp: -1, ArrowDown: 1 };
    if (!(e.key in keys)) return;
    e.preventDefault();
    apply(current() + sign * keys[e.key] * step);
  });
  return handle;
}
