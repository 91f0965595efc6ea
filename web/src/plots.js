// Live strip charts (uPlot): the last `windowS` seconds of session time, redrawn at most
// 10 times a second whatever the stream rate.

import uPlot from 'uplot';

const COLOURS = ['#d62728', '#1f77b4', '#2ca02c', '#ff7f0e', '#9467bd', '#8c564b', '#e377c2', '#17becf'];
const REDRAW_MS = 100;

/** The axes' ink and grid in the page's theme (uPlot draws on a canvas: no CSS variables). */
function themed() {
  const css = getComputedStyle(document.documentElement);
  const ink = css.getPropertyValue('--ink').trim() || '#1b2430';
  const line = css.getPropertyValue('--line').trim() || '#d9dee5';
  return { stroke: ink, grid: { stroke: line, width: 1 }, ticks: { stroke: line, width: 1 } };
}

export class StripChart {
  /**
   * @param {HTMLElement} container
   * @param {{title: string, unit: string, series: {label: string, dash?: number[]}[], windowS?: number, scale?: number}} options
   *   `scale` multiplies every value before plotting (e.g. 1e-3 for kN).
   */
  constructor(container, { title, unit, series, windowS = 20, scale = 1 }) {
    this.windowS = windowS;
    this.scale = scale;
    this.data = [[], ...series.map(() => [])];
    this.lastDraw = 0;
    this.element = document.createElement('div');
    this.element.className = 'chart';
    container.appendChild(this.element);
    this.plot = new uPlot({
      title: `${title} (${unit})`,
      width: 360,
      height: 160,
      legend: { live: false },
      cursor: { show: false },
      scales: { x: { time: false } },
      axes: [{ label: 's', size: 30, labelSize: 14, ...themed() }, { size: 56, ...themed() }],
      series: [{ label: 't (s)' }, ...series.map((s, i) => ({
        label: s.label, stroke: COLOURS[i % COLOURS.length], width: 1.5, dash: s.dash, spanGaps: false, points: { show: false },
      }))],
    }, this.data, this.element);
    this.resizeObserver = new ResizeObserver(() => {
      this.plot.setSize({ width: Math.max(this.element.clientWidth, 120), height: 160 });
    });
    this.resizeObserver.observe(this.element);
  }

  /** Appends a sample at session time `tS`; values may be null (a gap). */
  push(tS, values) {
    const [times, ...columns] = this.data;
    if (times.length && tS < times[times.length - 1]) this.clear(); // a replay seeked back
    times.push(tS);
    columns.forEach((column, i) => {
      const v = values[i];
      column.push(Number.isFinite(v) ? v * this.scale : null);
    });
    while (times.length && times[0] < tS - this.windowS) {
      times.shift();
      for (const column of columns) column.shift();
    }
    const now = performance.now();
    if (now - this.lastDraw >= REDRAW_MS) {
      this.lastDraw = now;
      this.plot.setData(this.data);
    }
  }

  clear() {
    for (const column of this.data) column.length = 0;
  }

  /** The newest plotted values (for tests and readouts). */
  latest() {
    return this.data.slice(1).map((column) => column[column.length - 1]);
  }

  dispose() {
    this.resizeObserver.disconnect();
    this.plot.destroy();
  }
}
