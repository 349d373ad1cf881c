// Thin wrappers around uPlot (the vendored global, loaded by its own classic script before the
// modules run): live strip charts and the trial figures.

export const AXIS_COLORS = ["#d62728", "#2ca02c", "#1f77b4"];
export const MOTOR_COLORS = ["#d62728", "#ff7f0e", "#2ca02c", "#1f77b4"];

export function chartWidth(el) {
  return Math.max(320, Math.floor(el.clientWidth || el.parentElement.clientWidth || 600) - 4);
}

function tick(v) {
  if (v === 0) return "0";
  const a = Math.abs(v);
  return a < 0.01 || a >= 1e5 ? v.toExponential(1) : String(+v.toPrecision(3));
}

function baseOpts(el, title, unit, series, height) {
  return {
    title,
    width: chartWidth(el),
    height: height || 170,
    scales: { x: { time: false } },
    legend: { live: true },
    cursor: { drag: { x: true, y: false } },
    axes: [
      { label: "t (s)", size: 36 },
      // Torques are ~1e-3 N·m: engineering notation keeps the ticks readable.
      { label: unit, size: 70, values: (u, splits) => splits.map(tick) },
    ],
    series: [{ label: "t (s)", value: (u, v) => (v == null ? "—" : v.toFixed(3)) }].concat(series),
  };
}

function lineSeries(labels, colors, dash) {
  return labels.map((label, i) => ({
    label,
    stroke: colors[i % colors.length],
    width: dash ? 1.2 : 1.5,
    dash: dash ? [6, 4] : undefined,
    spanGaps: false,
    value: (u, v) => (v == null ? "—" : Math.abs(v) < 0.01 && v !== 0 ? v.toExponential(2) : v.toFixed(3)),
  }));
}

// A strip chart fed one sample at a time; redraws at most once per animation frame.
export class StripChart {
  constructor(el, title, unit, labels, colors, maxPoints) {
    this.el = el;
    this.maxPoints = maxPoints || 3000;
    this.cols = labels.length + 1;
    this.data = Array.from({ length: this.cols }, () => []);
    this.plot = new uPlot(baseOpts(el, title, unit, lineSeries(labels, colors)), this.data, el);
    this.pending = false;
    this.count = 0;
  }
  clear() {
    this.data = Array.from({ length: this.cols }, () => []);
    this.count = 0;
    this.plot.setData(this.data);
  }
  push(t, values) {
    this.data[0].push(t);
    for (let i = 0; i < values.length; i++) this.data[i + 1].push(values[i]);
    if (this.data[0].length > this.maxPoints) for (const c of this.data) c.shift();
    this.count++;
    if (!this.pending) {
      this.pending = true;
      requestAnimationFrame(() => {
        this.pending = false;
        this.plot.setData(this.data);
      });
    }
  }
  resize() { this.plot.setSize({ width: chartWidth(this.el), height: this.plot.height }); }
}

// A static figure of one trial, optionally with a second trial overlaid (dashed).
export function figure(el, title, unit, labels, colors, main, overlay) {
  el.innerHTML = "";
  let data = [main.t].concat(main.ys);
  let series = lineSeries(labels.map((l) => `${l} (${main.name})`), colors);
  if (overlay) {
    // Two trials sample time differently: join onto one x axis with gaps elsewhere.
    data = uPlot.join([[main.t].concat(main.ys), [overlay.t].concat(overlay.ys)]);
    series = series.concat(lineSeries(labels.map((l) => `${l} (${overlay.name})`), colors, true));
    series.forEach((s) => (s.spanGaps = true));
  }
  const plot = new uPlot(baseOpts(el, title, unit, series, 220), data, el);
  el._plot = plot;
  return plot;
}
