// A kept attempt beside its scenario's reference run (`/attempts/{id}`), from
// `GET /api/attempts/{id}/comparison`: the server replays the attempt's input log and runs the
// scenario's scripted operator on the same machine, seed and model, and overlays them on one
// 50 Hz grid. The page draws the tool's path in its vertical plane against the line through
// its ends (SVG), each plot over time (uPlot: the attempt, the reference, the desired force or
// the metric's bound), the time on task, and every metric of both side by side.

import uPlot from 'uplot';
import { api } from './api.js';
import { el } from './ui.js';

const ATTEMPT = '#d62728';
const REFERENCE = '#1f77b4';
const DESIRED = '#2ca02c';
const SVG = 'http://www.w3.org/2000/svg';

const percent = (share) => `${Math.round(share * 100)} %`;
const number = (v) => (typeof v === 'number' ? (Math.abs(v) >= 1000 ? v.toFixed(0) : v.toPrecision(3)) : '—');

function svg(tag, attributes = {}, ...children) {
  const node = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attributes)) node.setAttribute(k, String(v));
  node.append(...children);
  return node;
}

/**
 * The tool's path in its vertical plane, r right and z up on one scale (m): the attempt's
 * and the reference's, each with the line through its ends dashed.
 */
function pathPlot(path) {
  const all = [...path.attempt, ...path.reference];
  const width = 420;
  const height = 300;
  const pad = 36;
  if (!all.length) return el('p', {}, 'No path was driven.');
  let [r0, r1, z0, z1] = [Infinity, -Infinity, Infinity, -Infinity];
  for (const [r, z] of all) { r0 = Math.min(r0, r); r1 = Math.max(r1, r); z0 = Math.min(z0, z); z1 = Math.max(z1, z); }
  const span = Math.max(r1 - r0, z1 - z0, 0.05) * 1.1;
  const [rc, zc] = [(r0 + r1) / 2, (z0 + z1) / 2];
  const scale = Math.min(width - 2 * pad, height - 2 * pad) / span;
  const x = (r) => width / 2 + (r - rc) * scale;
  const y = (z) => height / 2 - (z - zc) * scale;
  const polyline = (points, colour, extra = {}) => svg('polyline', {
    points: points.map(([r, z]) => `${x(r).toFixed(1)},${y(z).toFixed(1)}`).join(' '),
    fill: 'none', stroke: colour, 'stroke-width': 2, ...extra,
  });
  const lines = [[path.attempt_line, ATTEMPT], [path.reference_line, REFERENCE]]
    .filter(([line]) => line)
    .map(([line, colour]) => polyline(line, colour, { 'stroke-dasharray': '6 4', 'stroke-width': 1 }));
  const label = (text, at, anchor = 'middle') => svg('text', { x: at[0], y: at[1], 'text-anchor': anchor, 'font-size': 11, fill: 'currentColor' }, text);
  return el('figure.path', { 'data-testid': 'attempt-path' },
    svg('svg', { viewBox: `0 0 ${width} ${height}`, width, height, role: 'img', 'aria-label': 'the tool path in its vertical plane' },
      svg('rect', { x: 0.5, y: 0.5, width: width - 1, height: height - 1, fill: 'none', stroke: '#d9dee5' }),
      ...lines,
      polyline(path.reference, REFERENCE, { 'data-series': 'reference' }),
      polyline(path.attempt, ATTEMPT, { 'data-series': 'attempt' }),
      label(`r ${r0.toFixed(2)}–${r1.toFixed(2)} m`, [width / 2, height - 8]),
      label(`z ${z0.toFixed(2)}–${z1.toFixed(2)} m`, [8, 16], 'start')),
    el('figcaption', {}, 'The tool\'s path (r, z), one scale: ',
      el('span', { style: `color:${ATTEMPT}` }, 'attempt'), ', ',
      el('span', { style: `color:${REFERENCE}` }, 'reference run'),
      lines.length ? '; dashed, the line through each path\'s ends' : ''));
}

/** One plot over time: the attempt, the reference run, and the desired values or a bound. */
function timePlot(container, plot) {
  const css = getComputedStyle(document.documentElement);
  const ink = css.getPropertyValue('--ink').trim() || '#1b2430';
  const line = css.getPropertyValue('--line').trim() || '#d9dee5';
  const axis = { stroke: ink, grid: { stroke: line, width: 1 }, ticks: { stroke: line, width: 1 } };
  const series = [{ label: 't (s)' },
    { label: 'attempt', stroke: ATTEMPT, width: 2 },
    { label: 'reference run', stroke: REFERENCE, width: 2 }];
  const data = [plot.t_s, plot.attempt, plot.reference];
  if (plot.desired) {
    series.push({ label: 'desired', stroke: DESIRED, width: 2, dash: [6, 4] });
    data.push(plot.desired);
  }
  if (typeof plot.limit === 'number') {
    series.push({ label: 'bound', stroke: '#888', width: 1, dash: [4, 4] });
    data.push(plot.t_s.map(() => plot.limit));
  }
  const chart = el('div.chart.comparison', { 'data-testid': 'attempt-plot', 'data-signal': plot.signal });
  container.append(chart);
  return new uPlot({
    title: `${plot.title} (${plot.unit})`,
    width: Math.max(chart.clientWidth - 10, 320),
    height: 200,
    legend: { live: false },
    scales: { x: { time: false } },
    axes: [{ label: 't (s)', size: 34, ...axis }, { size: 60, ...axis }],
    series,
  }, data, chart);
}

/**
 * @param {HTMLElement} main
 * @param {string} id the attempt's catalog id
 * @returns {Promise<() => void>} dispose
 */
export async function attemptView(main, id) {
  const page = el('section.panel.trainee', { 'data-testid': 'attempt-page' }, el('h2', {}, `Attempt ${id}`));
  main.append(page);
  const waiting = el('p', {}, 'Replaying the attempt beside the scenario\'s reference run…');
  page.append(waiting);
  let answer;
  try {
    answer = await api(`/api/attempts/${encodeURIComponent(id)}/comparison`);
  } catch (e) {
    waiting.replaceWith(el('p.error', {}, e.status === 404 ? `No attempt ${id} in this server's catalog.` : e.message));
    return () => page.remove();
  }
  const { comparison: c, metrics } = answer;
  const trainee = answer.trainee
    ? el('a', { href: `/trainees/${encodeURIComponent(answer.trainee)}`, 'data-link': true }, answer.trainee) : 'nobody';
  waiting.replaceWith(
    el('p', { 'data-testid': 'attempt-summary' }, `${answer.scenario} by `, trainee,
      `: ${percent(answer.score)} of its metrics passed${answer.passed ? ', passed' : ''}.`),
    el('p', { 'data-testid': 'attempt-time' },
      `Time on task: ${c.attempt_s.toFixed(1)} s driven of the scenario's ${c.duration_s.toFixed(1)} s; the reference run ${c.reference_s.toFixed(1)} s.`));
  const plots = el('div.comparisons');
  page.append(el('h3', {}, 'Beside the reference run'), pathPlot(c.path), plots);
  const charts = c.plots.map((p) => timePlot(plots, p));
  page.append(el('h3', {}, 'Metrics'),
    el('table.metrics', { 'data-testid': 'attempt-compared-metrics' },
      el('tr', {}, ['metric', 'bound', 'attempt', '', 'reference run', ''].map((h) => el('th', {}, h))),
      ...metrics.map((m) => {
        const bound = [m.min != null ? `≥ ${number(m.min)}` : null, m.max != null ? `≤ ${number(m.max)}` : null].filter(Boolean).join(', ');
        const verdict = (v) => (v ? (v.passed ? 'pass' : 'FAIL') : 'not scored live');
        return el('tr', { 'data-metric': m.name },
          el('td', {}, m.name), el('td', {}, bound),
          el('td.num', {}, number(m.attempt?.value)), el(`td.${m.attempt?.passed ? 'pass' : 'fail'}`, {}, verdict(m.attempt)),
          el('td.num', {}, number(m.reference.value)), el(`td.${m.reference.passed ? 'pass' : 'fail'}`, {}, verdict(m.reference)));
      })));
  return () => {
    for (const chart of charts) chart.destroy();
    page.remove();
  };
}
