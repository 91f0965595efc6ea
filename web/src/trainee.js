// A trainee's record (`/trainees/{name}`): every attempt at a scenario, oldest first, with
// its score (the share of the scenario's metrics within their bounds), incidents and
// recording (and a link to the attempt beside the reference run, `/attempts/{id}`); per
// scenario the attempts, passes, best, latest and trend; and the progress chart (uPlot):
// each scenario's score over its attempts.

import uPlot from 'uplot';
import { api } from './api.js';
import { el } from './ui.js';

const COLOURS = ['#1f77b4', '#d62728', '#2ca02c', '#ff7f0e', '#9467bd', '#8c564b', '#e377c2', '#17becf'];

const percent = (share) => `${Math.round(share * 100)} %`;
const when = (ms) => new Date(ms).toLocaleString([], { dateStyle: 'short', timeStyle: 'short' });

/**
 * The progress chart: x the attempt's number in the record (1 = the first), y each
 * scenario's score (%) at its attempts, a line through them.
 */
function progressChart(container, attempts, scenarios) {
  const xs = attempts.map((_, i) => i + 1);
  const series = scenarios.map((name) => attempts.map((a) => (a.scenario === name ? a.score * 100 : null)));
  const css = getComputedStyle(document.documentElement);
  const ink = css.getPropertyValue('--ink').trim() || '#1b2430';
  const line = css.getPropertyValue('--line').trim() || '#d9dee5';
  const axis = { stroke: ink, grid: { stroke: line, width: 1 }, ticks: { stroke: line, width: 1 } };
  const chart = el('div.chart.progress', { 'data-testid': 'progress-chart' });
  container.append(chart);
  const plot = new uPlot({
    title: 'Score per attempt (% of the scenario\'s metrics passed)',
    width: Math.max(container.clientWidth, 320),
    height: 220,
    cursor: { show: false },
    legend: { live: false },
    scales: { x: { time: false, range: [0.5, Math.max(xs.length, 1) + 0.5] }, y: { range: [0, 100] } },
    axes: [{ label: 'attempt', size: 36, ...axis, incrs: [1, 2, 5, 10, 20, 50] }, { label: '%', size: 44, ...axis }],
    series: [{ label: 'attempt' }, ...scenarios.map((name, i) => ({
      label: name, stroke: COLOURS[i % COLOURS.length], width: 2, spanGaps: true,
      points: { show: true, size: 7, fill: COLOURS[i % COLOURS.length] },
    }))],
  }, [xs, ...series], chart);
  return plot;
}

/**
 * @param {HTMLElement} main
 * @param {string} name the trainee
 * @returns {Promise<() => void>} dispose
 */
export async function traineeView(main, name) {
  const page = el('section.panel.trainee', { 'data-testid': 'trainee' }, el('h2', {}, `Trainee ${name}`));
  main.append(page);
  let record;
  try {
    record = await api(`/api/trainees/${encodeURIComponent(name)}`);
  } catch (e) {
    page.append(el('p.error', {}, e.status === 404 ? `No trainee ${name} in this server's catalog.` : e.message));
    return () => page.remove();
  }
  const { attempts, scenarios } = record;
  const names = Object.keys(scenarios);
  // The report (a PDF: the history and each scenario's latest attempt beside the reference
  // run); the sign-in cookie rides along with the download.
  page.append(el('p', {}, el('a', { href: `/api/trainees/${encodeURIComponent(name)}/report`, download: `report-${name}.pdf`, 'data-testid': 'trainee-report' },
    'Download the training report (PDF)')));
  page.append(el('p', { 'data-testid': 'trainee-summary' },
    attempts.length ? `${attempts.length} attempt${attempts.length === 1 ? '' : 's'} at ${names.length} scenario${names.length === 1 ? '' : 's'}; ${attempts.filter((a) => a.passed).length} passed.`
      : 'No attempts yet: a scenario session started for this trainee is scored as it is driven.'));
  if (record.curriculum) {
    const { name: curriculum, progress } = record.curriculum;
    page.append(el('h3', {}, `Curriculum ${curriculum}: ${progress.title}`),
      el('p', { 'data-testid': 'trainee-next' }, progress.done ? 'Every scenario passed.'
        : `Next: ${progress.next}${progress.stuck ? ' — stuck: no pass after several attempts' : ''}.`),
      el('ol.steps', { 'data-testid': 'trainee-curriculum' }, ...progress.steps.map((s) => el(`li.${s.state}`, { 'data-state': s.state },
        `${s.scenario} — ${s.state}${s.attempts ? `, ${s.attempts} attempt${s.attempts === 1 ? '' : 's'}, best ${percent(s.best_score)}` : ''} (passes at ${percent(s.pass_score)})`))));
  }
  let plot = null;
  if (attempts.length) {
    page.append(el('h3', {}, 'Progress'));
    plot = progressChart(page, attempts, names);
    page.append(el('h3', {}, 'Per scenario'),
      el('table.scenarios', { 'data-testid': 'trainee-scenarios' },
        el('tr', {}, ['scenario', 'attempts', 'passed', 'best', 'latest', 'trend'].map((h) => el('th', {}, h))),
        ...names.map((s) => {
          const v = scenarios[s];
          return el('tr', { 'data-scenario': s }, el('td', {}, s), el('td.num', {}, String(v.attempts)), el('td.num', {}, String(v.passed)),
            el('td.num', {}, v.best ? percent(v.best.score) : '—'), el('td.num', {}, v.latest ? percent(v.latest.score) : '—'), el('td', {}, v.trend));
        })),
      el('h3', {}, 'Attempts'),
      el('table.attempts', { 'data-testid': 'trainee-attempts' },
        el('tr', {}, ['#', 'when', 'scenario', 'driven', 'score', 'passed', 'incidents', 'recording'].map((h) => el('th', {}, h))),
        ...attempts.slice().reverse().map((a) => el(`tr.${a.passed ? 'pass' : 'fail'}`, { 'data-attempt': String(a.id) },
          el('td.num', {}, a.replayable
            ? el('a', { href: `/attempts/${a.id}`, 'data-link': true, title: 'beside the reference run' }, String(a.id)) : String(a.id)),
          el('td', {}, when(a.started_ms)), el('td', {}, a.scenario),
          el('td.num', {}, `${a.elapsed_s.toFixed(1)} s${a.completed ? '' : ' (ended early)'}`),
          el('td.num', {}, percent(a.score)), el('td', {}, a.passed ? 'yes' : 'no'),
          el('td', {}, a.incidents.length ? a.incidents.map((i) => i.kind.replaceAll('_', ' ')).join(', ') : 'none'),
          el('td', {}, typeof a.recording === 'number'
            ? el('a', { href: `/recordings/${a.recording}`, 'data-link': true }, `replay ${a.recording}`) : '—')))));
  }
  return () => {
    plot?.destroy();
    page.remove();
  };
}

/**
 * The class (`/class`): every trainee, their curriculum, the scenario they are at, whether
 * they are stuck, their attempts and latest score; each a link to their record.
 * @param {HTMLElement} main
 * @returns {Promise<() => void>} dispose
 */
export async function classView(main) {
  const page = el('section.panel.trainee', { 'data-testid': 'class' }, el('h2', {}, 'Class'));
  main.append(page);
  try {
    const { trainees, stuck_after: stuckAfter } = await api('/api/class');
    page.append(el('p', {}, `Stuck: ${stuckAfter} attempts or more at the scenario they are at, none passed.`),
      trainees.length ? el('table', { 'data-testid': 'class-trainees' },
        el('tr', {}, ['trainee', 'curriculum', 'at', 'attempts', 'latest', ''].map((h) => el('th', {}, h))),
        ...trainees.map((t) => el(`tr${t.stuck ? '.fail' : ''}`, { 'data-trainee': t.trainee },
          el('td', {}, el('a', { href: `/trainees/${encodeURIComponent(t.trainee)}`, 'data-link': true }, t.trainee)),
          el('td', {}, t.curriculum ?? '—'),
          el('td', {}, t.done ? 'done' : t.next ?? '—'),
          el('td.num', {}, String(t.attempts)),
          el('td', {}, t.latest ? `${t.latest.scenario} ${percent(t.latest.score)}` : '—'),
          el('td', {}, t.stuck ? 'STUCK' : ''))))
        : el('p', {}, 'No trainees yet.'));
  } catch (e) {
    page.append(el('p.error', {}, e.message));
  }
  return () => page.remove();
}
