// A session's view: the 3D twin, live plots, gauges, the event log, the connection and data
// age, the e-stop (always on screen), the operator's input and what the operator feels, the
// trainer's controls, and for a replay the timeline.

import { api, can } from './api.js';
import { SessionStream } from './foxglove.js';
import { Twin } from './twin.js';
import { StripChart } from './plots.js';
import { el, fmt, age, Gauge, describeState, forceUnit, stiffnessUnit, splitter, MARGIN_LEVELS } from './ui.js';
import { operatorPanel } from './panels/operator.js';
import { trainerPanel } from './panels/trainer.js';
import { attemptPanel } from './panels/attempt.js';
import { replayTimeline } from './panels/replay.js';
import { eventsPanel } from './panels/events.js';
import { liveTimeline, HISTORY_S } from './panels/history.js';

const AXES = ['x', 'y', 'z', 'rx', 'ry', 'rz'];
/** Frames older than this are shown as stale. */
const STALE_MS = 500;
const DEG = 180 / Math.PI;

/**
 * A profile `[[t, value], …]` at `t`: linear between its points, its first value before
 * them and its last after (the scenario metrics' `profile_at`).
 */
function profileAt(profile, t) {
  if (!profile.length) return null;
  if (t <= profile[0][0]) return profile[0][1];
  for (let k = 1; k < profile.length; k += 1) {
    const [[t0, v0], [t1, v1]] = [profile[k - 1], profile[k]];
    if (t < t1) return v0 + ((t - t0) / (t1 - t0)) * (v1 - v0);
  }
  return profile[profile.length - 1][1];
}

/** A world event of a tree (`grabbed`, `cut`, `bunched`, its detail "tree i, …") at `tS`, or null. */
function treeEventOf(kind, detail, tS) {
  const tree = /^tree (\d+)/.exec(detail || '');
  return tree && ['grabbed', 'cut', 'bunched'].includes(kind) ? { tS, kind, index: Number(tree[1]) } : null;
}

export async function sessionView(main, id, context, replay = null) {
  let info;
  try {
    info = await api(`/api/sessions/${encodeURIComponent(id)}`);
  } catch (e) {
    main.append(el('section.panel', {}, el('h2', {}, `Session ${id}`), el('p.error', { 'data-testid': 'session-error' }, e.message),
      el('a', { href: '/', 'data-link': true }, 'Back to the overview')));
    return () => {};
  }
  const role = context.me.role;
  const coordinates = info.coordinates || [];
  const handle = info.handle;
  const disposers = [];
  const live = {
    connected: false, lastFrameMs: NaN, unixTimeNs: NaN, timeS: NaN, attemptClockOffsetS: NaN, safety: null, faulted: false,
    joints: [], force: [], trueForce: [], stiffness: [], pose: [], gains: {}, bands: null, tipMarginM: NaN, leaseHeld: false, base: null, target: null,
    // What happened to the world's trees so far ({tS, kind, index}), and the latest joints' time.
    treeEvents: [], jointsTS: -Infinity,
  };
  window.__hydrotwin.live = live;

  // --- Layout -------------------------------------------------------------------------
  const stateBadge = el('span.state', { 'data-testid': 'state' }, 'connecting');
  const connection = el('span.connection', { 'data-testid': 'connection' }, 'connecting…');
  const dataAge = el('span.age', { 'data-testid': 'age' }, 'no data yet');
  const estop = el('button.estop', {
    'data-testid': 'estop',
    title: can.estop(role) ? 'Latch the e-stop: valves to neutral until reset and enabled again' : 'Sign in (supervisor, operator or trainer) to use the e-stop',
    disabled: !can.estop(role) || info.backend === 'replay',
    'aria-keyshortcuts': 'Escape',
  }, 'E-STOP', el('span.shortcut', {}, can.estop(role) && info.backend !== 'replay' ? 'Esc' : info.backend === 'replay' ? 'a replay' : 'sign in to use'));
  const messages = el('div.messages', { 'data-testid': 'messages' });
  const say = (text, level = 0) => {
    messages.prepend(el('div', { class: `message level${level}` }, `${new Date().toLocaleTimeString()} ${text}`));
    while (messages.childElementCount > 6) messages.lastChild.remove();
  };
  const twinBox = el('div.twin', { 'data-testid': 'twin' });
  // The twin's drawing quality: low (no multisampling, a quarter of the pixels) by default
  // where WebGL runs on the CPU; the choice is kept and takes effect on reload.
  const quality = el('button', {
    'data-testid': 'twin-quality',
    onclick: () => {
      try { localStorage.setItem('hydrotwin.twin-quality', twin.quality === 'high' ? 'low' : 'high'); } catch { /* not kept */ }
      window.location.reload();
    },
  });
  const presets = el('div.presets', {}, ['iso', 'side', 'top', 'operator'].map((p) => el('button', { 'data-testid': `camera-${p}`, onclick: () => twin.frame(p) }, p)), quality);
  const gauges = el('div.gauges');
  const side = el('div.side', { 'data-testid': 'side' });
  const plots = el('div.plots', { 'data-testid': 'plots' });
  // The control-room layout: twin over plots on the left, gauges and panels on the right,
  // above the fold at 1400×900; both dividers drag (or take arrow keys), sizes kept.
  const layout = el('div.session');
  const left = el('div.left', {}, el('div.view', {}, twinBox, presets),
    splitter(layout, { variable: '--twin-height', orientation: 'horizontal', min: 200, max: 900, initial: Math.max(260, Math.min(560, window.innerHeight - 560)), key: 'hydrotwin.twin-height', testid: 'split-twin', label: 'Resize the 3D view' }),
    plots);
  layout.append(left,
    splitter(layout, { variable: '--side-width', orientation: 'vertical', min: 280, max: 800, initial: 380, sign: -1, key: 'hydrotwin.side-width', testid: 'split-side', label: 'Resize the side panels' }),
    side);
  main.append(
    el('div.session-bar', {},
      el('h2', {}, `${info.id} · ${info.machine}`, info.scenario ? ` · ${info.scenario}` : '', ` · ${info.backend}`),
      stateBadge, connection, dataAge, estop),
    messages,
    layout);
  side.append(el('section.panel', {}, el('h3', {}, 'Gauges'), gauges));

  // --- Twin ---------------------------------------------------------------------------
  const twin = new Twin(twinBox);
  disposers.push(() => twin.dispose());
  window.__hydrotwin.twin = twin;
  quality.textContent = `${twin.quality} quality`;
  quality.title = twin.quality === 'high'
    ? 'Multisampled at the display\'s resolution. Switch to low: a quarter of the pixels, smoother on a CPU renderer'
    : 'A quarter of the pixels, no multisampling (smooth on a CPU renderer). Switch to high: sharper edges';
  twin.load(info.machine, info.scenario)
    .then(async () => {
      // A live session's trees as its event log says they are (what happened before this
      // page subscribed); a replay's come with its recording's /events.
      if (info.backend !== 'replay' && twin.trees.length && can.audit(role)) {
        const logged = await api(`/api/events?session=${encodeURIComponent(info.id)}&limit=10000`).then((r) => r.events).catch(() => []);
        const earlier = logged.map((e) => treeEventOf(e.action, e.detail, -Infinity)).filter(Boolean);
        live.treeEvents = [...earlier, ...live.treeEvents.filter((e) => !earlier.some((x) => x.kind === e.kind && x.index === e.index))];
      }
      twin.treesAfter(live.treeEvents);
    })
    .catch((e) => say(`twin: ${e.message}`, 2));

  // --- Gauges -------------------------------------------------------------------------
  // Each gauge says what it measures and what good is; coloured by those thresholds.
  const stiffnessGauge = new Gauge(gauges, 'joystick stiffness', {
    testid: 'gauge-stiffness', neutral: true,
    explain: 'How stiff the handle is, as a share of K_min…K_max: it rises with the contact force (stiffness feedback). Not good or bad: what the operator feels.',
  });
  const forceGauge = new Gauge(gauges, 'contact force', {
    testid: 'gauge-force',
    levels: { good: (n) => n < 20e3, warn: (n) => n < 35e3 },
    explain: 'The estimated force of the tool on what it touches. Good: below 20 kN; above 35 kN, ease off (full bar 40 kN).',
  });
  const tipGauge = new Gauge(gauges, 'tip-over margin', {
    testid: 'gauge-tip',
    levels: MARGIN_LEVELS.tipOver,
    explain: 'How far the centre of mass is inside the tipping line. Good: 0.6 m or more; below 0.3 m is an alarm (full bar 2 m).',
  });
  const stabilityGauge = new Gauge(gauges, 'stability margin (4.14)', {
    testid: 'gauge-stability',
    levels: MARGIN_LEVELS.stability,
    explain: 'Headroom of the joystick\'s K_max under the certificate B² − 4·M·K_max > 0 (4.14): how much stiffer it could be before force feedback may oscillate. Good: 10 % or more; negative: uncertified (an alarm).',
  });
  const timingGauge = new Gauge(gauges, 'loop period error p99', {
    testid: 'gauge-timing',
    levels: { good: (us) => us < 200, warn: (us) => us < 1000 },
    explain: 'How late the control loop\'s ticks are (99th percentile). Good: under 200 µs; 1 ms is a whole 1 kHz period.',
  });

  // --- Plots --------------------------------------------------------------------------
  // Live pages keep the timeline's minutes; a replay seeks on the server instead.
  const historyS = replay ? 20 : HISTORY_S;
  const forceCoordinates = coordinates.slice(0, 3);
  // A scenario's desired force (its attempt's targets, in attempt time) beside them while the
  // attempt runs: what the trainee follows.
  const targets = (info.attempt?.targets || []).filter((t) => forceCoordinates.includes(t.coordinate));
  const forceChart = new StripChart(plots, {
    historyS,
    title: targets.length ? 'Contact force, estimate vs true vs desired' : 'Contact force, estimate vs true',
    unit: 'kN, kN·m',
    scale: 1e-3,
    series: [...forceCoordinates.map((c) => ({ label: `${c} est (${forceUnit(c)})` })),
      ...forceCoordinates.map((c) => ({ label: `${c} true (${forceUnit(c)})`, dash: [6, 4] })),
      ...targets.map((t) => ({ label: `${t.coordinate} desired (${forceUnit(t.coordinate)})`, dash: [2, 3] }))],
  });
  const desiredAt = (tS) => targets.map((t) => {
    const offset = live.attemptClockOffsetS;
    return Number.isFinite(offset) ? profileAt(t.profile, tS - offset) : null;
  });
  const mapped = (handle?.axes || []).map((a) => ({ ...a, index: AXES.indexOf(a.axis) })).filter((a) => a.index >= 0);
  const stiffnessChart = new StripChart(plots, {
    historyS,
    title: 'Joystick stiffness', unit: 'N/m, N·m/rad',
    series: mapped.map((a) => ({ label: `${a.axis} → ${a.task} (${stiffnessUnit(a.index)})` })),
  });
  const poseChart = new StripChart(plots, {
    historyS,
    title: 'Joystick displacement', unit: '% of range',
    series: mapped.map((a) => ({ label: `${a.axis} → ${a.task}` })),
  });
  const jointsChart = new StripChart(plots, {
    historyS,
    title: 'Joint angles', unit: '°',
    series: Array.from({ length: coordinates.length }, (_, j) => ({ label: `joint ${j + 1}` })),
  });
  const pressureChart = new StripChart(plots, {
    historyS,
    title: 'Cylinder pressures, head and rod', unit: 'MPa', scale: 1e-6,
    series: [...Array.from({ length: coordinates.length }, (_, j) => ({ label: `j${j + 1} head` })),
      ...Array.from({ length: coordinates.length }, (_, j) => ({ label: `j${j + 1} rod`, dash: [6, 4] }))],
  });
  for (const chart of [forceChart, stiffnessChart, poseChart, jointsChart, pressureChart]) disposers.push(() => chart.dispose());
  window.__hydrotwin.charts = { force: forceChart, stiffness: stiffnessChart, pose: poseChart, joints: jointsChart, pressure: pressureChart };

  /** The live timeline (live pages), and whether the page shows live data (not scrubbed back). */
  let history = null;
  const following = () => !history?.viewing();

  const range = (index) => (index < 3 ? handle.translation_range_m : handle.rotation_range_rad);
  /**
   * The stiffest mapped axis's share of its K_min … K_max: the band /joystick/stiffness
   * carries (so a replay shows it as it was), else the parameters'.
   */
  const stiffnessShare = (r = live) => {
    let share = 0;
    for (const a of mapped) {
      const g = r.gains[a.axis];
      const [kMin, kMax] = r.bands?.[a.index] ?? [g?.kp_min, g?.kp_max];
      const k = r.stiffness[a.index];
      if (!Number.isFinite(k) || !(kMax > kMin)) continue;
      share = Math.max(share, (k - kMin) / (kMax - kMin));
    }
    return Math.max(0, Math.min(1, share));
  };

  /** The stability margin with the certificate's numbers of the tightest axis. */
  const stabilityText = (margin) => {
    if (!Number.isFinite(margin)) return '—';
    let tightest = null;
    for (const [axis, g] of Object.entries(live.gains)) {
      if (!(g.largest_certified_kp_max > 0) || !Number.isFinite(g.kp_max)) continue;
      const h = 1 - g.kp_max / g.largest_certified_kp_max;
      if (!tightest || h < tightest.h) tightest = { axis, h, g };
    }
    const numbers = tightest
      ? ` · ${tightest.axis}: K_max ${tightest.g.kp_max.toFixed(0)} of ${tightest.g.largest_certified_kp_max.toFixed(0)} certified`
      : '';
    return `${(100 * margin).toFixed(0)} % headroom${numbers}`;
  };

  // --- The operator's feel --------------------------------------------------------------
  const feel = el('div.feel', { 'data-testid': 'feel' });
  const feelRows = mapped.map((a) => {
    const marker = el('div.marker');
    const deadband = el('div.deadband');
    const notchLeft = el('div.notch');
    const notchRight = el('div.notch');
    const value = el('span.value', { 'data-testid': `feel-${a.axis}` }, '—');
    const bar = el('div.axis-bar', {}, deadband, notchLeft, notchRight, marker);
    const share = (v) => 50 + (50 * v) / range(a.index);
    const db = handle.deadband[a.index] || 0;
    deadband.style.left = `${share(-db)}%`;
    deadband.style.width = `${share(db) - share(-db)}%`;
    notchLeft.style.left = `${share(-db)}%`;
    notchRight.style.left = `${share(db)}%`;
    feel.append(el('div.feel-row', {}, el('span.label', {}, `${a.axis} → ${a.task}`), bar, value));
    return { a, marker, value, share };
  });
  const updateFeel = (r) => {
    for (const row of feelRows) {
      const p = r.pose[row.a.index];
      row.marker.style.left = `${Math.max(0, Math.min(100, row.share(Number.isFinite(p) ? p : 0)))}%`;
      row.value.textContent = fmt(r.stiffness[row.a.index], stiffnessUnit(row.a.index), row.a.index < 3 ? 0 : 2);
    }
  };

  // --- Stream -------------------------------------------------------------------------
  const stream = new SessionStream(id, {
    onState: (s) => {
      live.connected = s.connected;
      if (s.connected) {
        connection.textContent = 'connected';
        connection.className = 'connection ok';
        // The hub has no parameters: they are on the machine's own server.
        if (context.me.kind !== 'hub') stream.getParameters();
      } else {
        live.leaseHeld = false;
        connection.textContent = `disconnected (${s.closeCode}${s.reason ? `: ${s.reason}` : ''}), retrying in ${age(s.retryInMs)}`;
        connection.className = 'connection bad';
      }
    },
    onStatus: (level, message) => say(message, level),
    onParameters: (values) => {
      for (const { name, value } of values) {
        const m = name.match(/^joystick\.(\w+)\.(\w+)$/);
        if (m) (live.gains[m[1]] ||= {})[m[2]] = value;
      }
    },
    onMessage: (topic, value, tS, receivedMs) => {
      live.lastFrameMs = receivedMs;
      switch (topic) {
        case '/events': {
          // What happened to the world's trees, kept once each and in time order: a replay
          // that seeks sends again what it skipped, and one that seeks back (its clock goes
          // back) shows them as they were then.
          const event = treeEventOf(value.name, value.message, tS);
          if (event) {
            const known = live.treeEvents.some((e) => e.tS === event.tS && e.kind === event.kind && e.index === event.index);
            if (!known) {
              live.treeEvents.push(event);
              live.treeEvents.sort((a, b) => a.tS - b.tS);
              twin.treesAfter(live.treeEvents);
            }
          }
          break;
        }
        case '/machine/joints':
          live.joints = value.measured_rad || [];
          if (tS < live.jointsTS - 0.5 && live.treeEvents.length) {
            live.treeEvents = live.treeEvents.filter((e) => e.tS <= tS);
            twin.treesAfter(live.treeEvents);
          }
          live.jointsTS = tS;
          if (following()) twin.pose(live.joints);
          jointsChart.push(tS, live.joints.map((q) => (q === null ? null : q * DEG)));
          break;
        case '/machine/pressures': {
          const p = value.measured_pa || [];
          pressureChart.push(tS, [...p.map((x) => x?.[0]), ...p.map((x) => x?.[1])]);
          break;
        }
        case '/contact/estimate':
          live.force = value.force || [];
          if (following()) twin.setForce(live.force, live.joints[0]);
          break;
        case '/contact/true':
          // The last of a frame's force topics: plot the estimate beside the truth.
          live.trueForce = value.operator || [];
          forceChart.push(tS, [...forceCoordinates.map((_, k) => live.force[k]), ...forceCoordinates.map((_, k) => live.trueForce[k]), ...desiredAt(tS)]);
          break;
        case '/joystick/stiffness':
          live.stiffness = value.stiffness || [];
          live.bands = value.band || null;
          stiffnessChart.push(tS, mapped.map((a) => live.stiffness[a.index]));
          break;
        case '/joystick/state':
          live.pose = value.pose || [];
          poseChart.push(tS, mapped.map((a) => (100 * (live.pose[a.index] ?? NaN)) / range(a.index)));
          break;
        case '/control/command':
          live.target = value.target;
          if (following()) twin.setTarget(value.target);
          break;
        case '/control/mode':
          live.safety = value.safety;
          live.faulted = value.faulted;
          live.fallen = value.fallen === true;
          live.sensorFaults = value.sensor_faults || [];
          break;
        case '/loop/timing':
          live.timeS = value.time_s;
          live.unixTimeNs = value.unix_time_ns;
          live.timingP99Us = value.recent?.period_error_p99_us;
          break;
        case '/machine/tip':
          live.tipMarginM = value.tip_over_margin_m;
          live.trackLiftM = value.base?.track_lift_m;
          live.base = value.base;
          if (following()) twin.setBase(value.base);
          break;
        default:
          break;
      }
    },
  });
  disposers.push(() => stream.close());
  window.__hydrotwin.stream = stream;

  const call = async (service, request = {}) => {
    try {
      const answer = await stream.call(service, request);
      say(`${service}: ${answer?.message ?? 'ok'}`);
      return answer;
    } catch (e) {
      say(`${service}: ${e.message}`, 2);
      return null;
    }
  };
  estop.addEventListener('click', () => call('/session/estop'));
  // Esc e-stops from anywhere on the page (the button says so).
  const onEscape = (e) => {
    if (e.code === 'Escape' && !estop.disabled) {
      e.preventDefault();
      estop.click();
    }
  };
  window.addEventListener('keydown', onEscape);
  disposers.push(() => window.removeEventListener('keydown', onEscape));

  // --- Operator -----------------------------------------------------------------------
  // At the hub a session is watched and stopped, never driven: drive on its own server.
  const atHub = context.me.kind === 'hub';
  const leaseText = el('span', { 'data-testid': 'lease' }, info.operator ? `held by ${info.operator}` : 'free');
  if (!atHub) {
    disposers.push(operatorPanel(side, {
      info, role, live, stream, call, feel, leaseText, stiffnessShare, describe: () => describe(),
    }));
  } else {
    side.append(el('section.panel', { 'data-testid': 'at-hub' }, el('h3', {}, `Server ${info.server}`),
      el('p.hint', {}, 'Relayed by the site hub: watch and e-stop here; the operator drives on the machine\'s own server.'),
      el('div.row', {}, el('span.label', {}, 'operator'), leaseText)));
  }

  // --- The attempt (a scenario session), trainer, replay timeline, events -------------
  const attempt = info.attempt ? attemptPanel(side, info, { instruct: can.manage(role) && !atHub, say }) : null;
  if (attempt) disposers.push(attempt.dispose);
  if (can.manage(role) && info.backend !== 'replay' && !atHub) {
    disposers.push(trainerPanel(side, { id, info, call, say, navigate: context.navigate }));
  }
  if (replay) disposers.push(replayTimeline(left, plots, { id, role, replay, call }));
  else {
    // Live: scrub back through the last minutes, and return to live.
    history = liveTimeline(left, plots, (sample) => {
      const r = sample ? sample.reading : live;
      twin.pose(r.joints, true);
      twin.setForce(r.force, r.joints[0]);
      if (r.base) twin.setBase(r.base);
      if (r.target) twin.setTarget(r.target);
      for (const chart of Object.values(window.__hydrotwin.charts)) chart.view(sample ? sample.timeS : null);
    });
    window.__hydrotwin.history = history;
    disposers.push(() => history.dispose());
  }
  // The session's event log below the plots, full width (a table that wraps by words).
  disposers.push(eventsPanel(main, { id, role, limit: 50, title: 'Event log' }));

  // --- Refresh ------------------------------------------------------------------------
  let ended = false;
  const describe = async () => {
    try {
      info = await api(`/api/sessions/${encodeURIComponent(id)}`);
      ended = false;
      leaseText.textContent = info.operator ? (live.leaseHeld ? `held by you (${info.operator})` : `held by ${info.operator}`) : 'free';
      stabilityGauge.set(info.stability_margin, stabilityText(info.stability_margin), info.stability_margin);
      replay?.update?.(info.status);
      attempt?.update(info);
      const a = info.attempt;
      live.attemptClockOffsetS = a?.stage === 'running' && !a.paused ? a.clock_offset_s : NaN;
    } catch (e) {
      if (e.status === 404 && !ended) {
        ended = true;
        say('the session has ended', 1);
        stateBadge.textContent = 'ended';
        stateBadge.className = 'state stale';
      }
    }
  };
  const describeTimer = setInterval(describe, replay ? 500 : 1000);
  disposers.push(() => clearInterval(describeTimer));

  // Readouts, 10 times a second: state, data age, gauges, feel.
  const readouts = setInterval(() => {
    // The age of the newest frame on this browser's clock (no clock skew to the server).
    const staleMs = performance.now() - live.lastFrameMs;
    const stale = !(staleMs < STALE_MS);
    dataAge.textContent = Number.isFinite(live.lastFrameMs) ? `data ${age(staleMs)} old${stale ? ' — STALE' : ''}` : 'no data yet';
    dataAge.className = `age${stale ? ' stale' : ''}`;
    const s = ended ? { text: 'ended', cls: 'stale' }
      : stale && Number.isFinite(live.lastFrameMs) ? { text: `stale (${age(staleMs)})`, cls: 'stale' }
        : info.backend === 'replay' ? describeState(info.status, NaN)
          : describeState(live.safety ? { safety: live.safety, faulted: live.faulted, fallen: live.fallen } : null, NaN);
    const sensorFaults = stale ? [] : live.sensorFaults || [];
    stateBadge.textContent = sensorFaults.length ? `${s.text} · sensor fault: ${sensorFaults.join(', ')}` : s.text;
    stateBadge.className = `state ${sensorFaults.length ? 'faulted' : s.cls}`;
    // The gauges show what the timeline shows: live, or the moment scrubbed back to.
    history?.record(live);
    const r = history?.viewing()?.reading ?? live;
    const share = stiffnessShare(r);
    const k = Math.max(...mapped.filter((a) => a.index < 3).map((a) => r.stiffness[a.index]).filter(Number.isFinite));
    stiffnessGauge.set(share, `${fmt(k, 'N/m', 0)} (${(share * 100).toFixed(0)} % of K_min…K_max)`);
    const force = Math.hypot(...forceCoordinates.map((_, i) => r.force[i]).filter(Number.isFinite));
    forceGauge.set(force / 40e3, fmt(force / 1e3, 'kN', 2), force);
    const lift = Number.isFinite(r.trackLiftM) && r.trackLiftM > 0.005 ? ` · a track ${fmt(r.trackLiftM * 1000, 'mm', 0)} off the ground` : '';
    tipGauge.set(r.tipMarginM / 2, `${fmt(r.tipMarginM, 'm', 2)}${lift}`, r.tipMarginM);
    timingGauge.set((r.timingP99Us || 0) / 1000, fmt(r.timingP99Us, 'µs', 0), r.timingP99Us);
    updateFeel(r);
  }, 100);
  disposers.push(() => clearInterval(readouts));

  return () => {
    for (const d of disposers.reverse()) {
      try { d(); } catch (e) { console.warn(e); }
    }
    replay?.dispose?.();
  };
}

/** `/recordings/{id}`: a replay of the recording, started by a trainer (or joined). */
export async function replayView(main, recordingId, context) {
  let sessions = [];
  try {
    sessions = (await api('/api/sessions')).sessions;
  } catch (e) {
    main.append(el('p.error', {}, e.message));
    return () => {};
  }
  let session = sessions.find((s) => s.backend === 'replay' && String(s.recording) === String(recordingId));
  let started = false;
  if (!session) {
    if (!can.manage(context.me.role)) {
      main.append(el('section.panel', {}, el('h2', {}, `Recording ${recordingId}`),
        el('p', { 'data-testid': 'replay-needs-trainer' }, 'No replay of this recording is running. A trainer starts replays: sign in with the trainer token to replay it here with its timeline (play, pause, seek, speed).'),
        el('p', {}, 'Meanwhile: download the recording and open it in Foxglove (its 3D panel shows the machine and its world: /tf, /scene, /robot_description) or any MCAP reader.'),
        el('a', { href: `/api/recordings/${encodeURIComponent(recordingId)}/file`, 'data-testid': 'download' }, 'Download the .mcap')));
      return () => {};
    }
    try {
      session = await api(`/api/recordings/${encodeURIComponent(recordingId)}/replay`, { method: 'POST', body: {} });
      started = true;
    } catch (e) {
      main.append(el('section.panel', {}, el('h2', {}, `Recording ${recordingId}`), el('p.error', { 'data-testid': 'session-error' }, e.message)));
      return () => {};
    }
  }
  // A replay this page started ends with the page: on leaving the view, or the page itself
  // (a keep-alive request outlives the page).
  const end = () => {
    window.removeEventListener('pagehide', end);
    if (started) {
      started = false;
      fetch(`/api/sessions/${encodeURIComponent(session.id)}`, { method: 'DELETE', keepalive: true, credentials: 'same-origin' }).catch(() => {});
    }
  };
  window.addEventListener('pagehide', end);
  const replay = { recording: recordingId, playing: true, dispose: end };
  return sessionView(main, session.id, context, replay);
}
