// Live strip charts (uPlot): a window of `windowS` seconds of session time, the newest or
// (`view(endS)`, the live timeline) one ending earlier within the `historyS` kept; redrawn at
// most 10 times a second whatever the stream rate.

import uPlot from 'uplot';

const COLOURS = ['#d62728', '#1f77b4', '#2ca02c', '#ff7f0e', '#9467bd', '#8c564b', '#e377c2', '#17becf'];
const REDRAW_MS = 100;
/** The plot's own height (the title and legend come on top): five fit above the fold at 1400×900. */
const CHART_HEIGHT_PX = 100;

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
   * @param {{title: string, unit: string, series: {label: string, dash?: number[]}[], windowS?: number, historyS?: number, scale?: number}} options
   *   `scale` multiplies every value before plotting (e.g. 1e-3 for kN).
   */
  constructor(container, { title, unit, series, windowS = 20, historyS = windowS, scale = 1 }) {
    this.windowS = windowS;
    this.historyS = Math.max(windowS, historyS);
    /** The shown window's end (session time, s), or null to follow the newest sample. */
    this.viewEndS = null;
    this.scale = scale;
    this.data = [[], ...series.map(() => [])];
    this.lastDraw = 0;
    this.element = document.createElement('div');
    this.element.className = 'chart';
    container.appendChild(this.element);
    this.element.title = `${title} (${unit})`;
    this.plot = new uPlot({
      title: `${title} (${unit}; t in s)`,
      width: 360,
      height: CHART_HEIGHT_PX,
      legend: { live: false },
      cursor: { show: false },
      scales: { x: { time: false } },
      axes: [{ size: 24, ...themed() }, { size: 48, ...themed() }],
      series: [{ label: 't (s)' }, ...series.map((s, i) => ({
        label: s.label, stroke: COLOURS[i % COLOURS.length], width: 1.5, dash: s.dash, spanGaps: false, points: { show: false },
      }))],
    }, this.data, this.element);
    this.resizeObserver = new ResizeObserver(() => {
      this.plot.setSize({ width: Math.max(this.element.clientWidth, 120), height: CHART_HEIGHT_PX });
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
    // What fell out of the history goes in batches of a few seconds (no shift per sample).
    if (times[0] < tS - this.historyS - 5) {
      let k = 0;
      while (times[k] < tS - this.historyS) k += 1;
      for (const column of this.data) column.splice(0, k);
    }
    const now = performance.now();
    if (now - this.lastDraw >= REDRAW_MS) {
      this.lastDraw = now;
      this.draw();
    }
  }

  /** Shows the window ending at session time `endS`, or (null) the newest. */
  view(endS) {
    this.viewEndS = Number.isFinite(endS) ? endS : null;
    this.draw();
  }

  /** The shown window `[from, to]`, session time, s. */
  shown() {
    return [this.plot.scales.x.min, this.plot.scales.x.max];
  }

  draw() {
    const times = this.data[0];
    const end = this.viewEndS ?? times[times.length - 1];
    if (!Number.isFinite(end)) return;
    this.plot.batch(() => {
      this.plot.setData(this.data, false);
      this.plot.setScale('x', { min: end - this.windowS, max: end });
    });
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
