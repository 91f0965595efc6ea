// Operator input: keyboard, Gamepad API and an on-screen virtual stick, mixed into one
// handle state — pose x, y, z (m), rx, ry, rz (rad) within the handle's range, its rates,
// and the deadman — that the session's stream worker publishes on /joystick/input every
// 40 ms (the server halts the machine when the heartbeat is older than 100 ms, latched).
//
// Keys and sticks command task coordinates; the machine's axis map (the session's
// `handle.axes`) says which handle axis drives each one, and its sign.
//   W / S: reach out / in (r)            A / D: swing left / right (θ)
//   R / F: raise / lower (z)             Q / E: curl / open the tool (bucket angle, pitch)
//   Z / C: roll the head (roll)          hold Space: deadman
// Gamepad (read only through navigator.getGamepads(), every animation frame): left stick
// r and θ, right stick z and tool, hold LB or RB (buttons 4, 5) as deadman. Rumble through
// `vibrationActuator` follows the stiffness the operator would feel.

const AXES = ['x', 'y', 'z', 'rx', 'ry', 'rz'];
const KEYS = {
  KeyW: ['r', 1], KeyS: ['r', -1],
  KeyA: ['theta', 1], KeyD: ['theta', -1],
  KeyR: ['z', 1], KeyF: ['z', -1],
  KeyQ: ['tool', 1], KeyE: ['tool', -1],
  KeyZ: ['roll', 1], KeyC: ['roll', -1],
};
const TASKS = ['r', 'theta', 'z', 'tool', 'roll'];
/** Share of the range a held key deflects the handle to. */
const KEY_DEFLECTION = 0.9;
/** A held key moves the handle to its deflection in this long, s (no velocity steps). */
const KEY_RAMP_S = 0.15;
const GAMEPAD_DEADZONE = 0.08;

export class OperatorInput {
  /** @param {{translation_range_m: number, rotation_range_rad: number, deadband: number[], axes: {axis: string, task: string, full_scale_rate: number}[]}} handle */
  constructor(handle) {
    this.handle = handle;
    this.keys = new Set();
    this.keyDeflection = Object.fromEntries(TASKS.map((t) => [t, 0]));
    this.stick = Object.fromEntries(TASKS.map((t) => [t, 0]));
    this.stickDeadman = false;
    this.keyDeadman = false;
    this.pad = null; // {values: {task: -1..1}, deadman}
    this.pose = [0, 0, 0, 0, 0, 0];
    this.velocity = [0, 0, 0, 0, 0, 0];
    this.source = 'none';
    this.lastTick = performance.now();
    this.onKeyDown = (e) => this.key(e, true);
    this.onKeyUp = (e) => this.key(e, false);
    this.onBlur = () => { this.keys.clear(); this.keyDeadman = false; };
    window.addEventListener('keydown', this.onKeyDown);
    window.addEventListener('keyup', this.onKeyUp);
    window.addEventListener('blur', this.onBlur);
  }

  /** The handle axis and sign commanding `task` (`tool`: the bucket angle or head pitch). */
  mapping(task) {
    const names = task === 'tool' ? ['bucket_angle', 'pitch'] : [task];
    const m = this.handle.axes.find((a) => names.includes(a.task));
    return m ? { index: AXES.indexOf(m.axis), sign: Math.sign(m.full_scale_rate) || 1 } : null;
  }

  range(index) {
    return index < 3 ? this.handle.translation_range_m : this.handle.rotation_range_rad;
  }

  key(event, down) {
    if (event.target instanceof HTMLInputElement || event.target instanceof HTMLSelectElement) return;
    if (event.code === 'Space') {
      this.keyDeadman = down;
      event.preventDefault();
      return;
    }
    if (KEYS[event.code]) {
      if (down) this.keys.add(event.code); else this.keys.delete(event.code);
      event.preventDefault();
    }
  }

  /** The first connected pad, read through navigator.getGamepads() only. */
  readGamepad() {
    const pads = typeof navigator.getGamepads === 'function' ? navigator.getGamepads() : [];
    const pad = Array.from(pads || []).find((p) => p && p.connected);
    if (!pad) { this.pad = null; return null; }
    const axis = (i) => {
      const v = pad.axes[i] ?? 0;
      return Math.abs(v) < GAMEPAD_DEADZONE ? 0 : Math.max(-1, Math.min(1, v));
    };
    const pressed = (i) => !!pad.buttons[i] && (pad.buttons[i].pressed || pad.buttons[i].value > 0.5);
    this.pad = {
      gamepad: pad,
      values: { theta: -axis(0), r: -axis(1), tool: -axis(2), z: -axis(3), roll: 0 },
      deadman: pressed(4) || pressed(5),
    };
    return this.pad;
  }

  /** Advances one frame: mixes the sources into pose, velocity and deadman. */
  update() {
    const now = performance.now();
    const dt = Math.max((now - this.lastTick) / 1000, 1e-3);
    this.lastTick = now;
    this.readGamepad();
    const step = dt / KEY_RAMP_S;
    for (const task of TASKS) {
      let want = 0;
      for (const code of this.keys) if (KEYS[code][0] === task) want += KEYS[code][1] * KEY_DEFLECTION;
      want = Math.max(-1, Math.min(1, want));
      const d = this.keyDeflection[task];
      this.keyDeflection[task] = d + Math.max(-step, Math.min(step, want - d));
    }
    const pose = [0, 0, 0, 0, 0, 0];
    let source = 'none';
    for (const task of TASKS) {
      const m = this.mapping(task);
      if (!m) continue;
      const padValue = this.pad ? this.pad.values[task] : 0;
      const value = [this.keyDeflection[task], this.stick[task], padValue].reduce((a, b) => (Math.abs(b) > Math.abs(a) ? b : a), 0);
      if (value !== 0) {
        source = value === this.keyDeflection[task] ? 'keyboard' : value === this.stick[task] ? 'virtual stick' : 'gamepad';
      }
      pose[m.index] = m.sign * Math.max(-1, Math.min(1, value)) * this.range(m.index);
    }
    this.velocity = pose.map((p, i) => (p - this.pose[i]) / dt);
    this.pose = pose;
    this.source = source;
    return this.state();
  }

  get deadman() {
    return this.keyDeadman || this.stickDeadman || !!(this.pad && this.pad.deadman);
  }

  state() {
    return { pose: this.pose.slice(), velocity: this.velocity.slice(), deadman: this.deadman };
  }

  /** Rumble as the haptic stand-in: strong motor for stiffness share, weak for force share. */
  rumble(stiffnessShare, forceShare) {
    const actuator = this.pad?.gamepad?.vibrationActuator;
    if (!actuator || typeof actuator.playEffect !== 'function') return false;
    actuator.playEffect('dual-rumble', {
      duration: 120,
      strongMagnitude: Math.max(0, Math.min(1, stiffnessShare)),
      weakMagnitude: Math.max(0, Math.min(1, forceShare)),
    }).catch(() => {});
    return true;
  }

  /**
   * An on-screen stick in `element` for pointer and touch: dragging from the centre sets the
   * two tasks (horizontal, vertical) between −1 and 1; letting go re-centres it.
   */
  attachStick(element, horizontal, vertical) {
    const knob = element.querySelector('.knob');
    const set = (x, y) => {
      this.stick[horizontal] = x;
      this.stick[vertical] = y;
      if (knob) knob.style.transform = `translate(${x * 40}px, ${-y * 40}px)`;
    };
    const move = (e) => {
      const r = element.getBoundingClientRect();
      const x = ((e.clientX - r.left) / r.width) * 2 - 1;
      const y = -(((e.clientY - r.top) / r.height) * 2 - 1);
      set(Math.max(-1, Math.min(1, x)), Math.max(-1, Math.min(1, y)));
    };
    element.addEventListener('pointerdown', (e) => {
      element.setPointerCapture(e.pointerId);
      move(e);
      e.preventDefault();
    });
    element.addEventListener('pointermove', (e) => { if (element.hasPointerCapture(e.pointerId)) move(e); });
    const release = () => set(0, 0);
    element.addEventListener('pointerup', release);
    element.addEventListener('pointercancel', release);
  }

  /** A hold-to-drive button (pointer and touch). */
  attachDeadman(button) {
    const hold = (on) => (e) => {
      this.stickDeadman = on;
      button.classList.toggle('held', on);
      if (on) button.setPointerCapture(e.pointerId);
      e.preventDefault();
    };
    button.addEventListener('pointerdown', hold(true));
    button.addEventListener('pointerup', hold(false));
    button.addEventListener('pointercancel', hold(false));
  }

  dispose() {
    window.removeEventListener('keydown', this.onKeyDown);
    window.removeEventListener('keyup', this.onKeyUp);
    window.removeEventListener('blur', this.onBlur);
  }
}
