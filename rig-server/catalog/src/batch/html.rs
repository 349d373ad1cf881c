//! `report.html`: one self-contained file (inline CSS, inline SVG drawn here, no scripts), so it
//! can be mailed, archived beside the MCAP files, or served by the dashboard as is.

use std::fmt::Write as _;

use super::report::{BatchReport, ComparisonRow, Group, METRICS, Metric};

const CSS: &str = "body{font:14px/1.45 system-ui,sans-serif;margin:2em auto;max-width:72em;color:#222}
h1,h2,h3{font-weight:600}h2{border-bottom:1px solid #ccc;margin-top:2em}
table{border-collapse:collapse;margin:.5em 0 1em}td,th{border:1px solid #ddd;padding:2px 7px;text-align:right}
th{background:#f4f4f4}td.l,th.l{text-align:left}.crashed{color:#b35900}.aborted,.queued,.running{color:#a00}
.sentence{margin:.2em 0 .2em 1em}.plots{display:flex;flex-wrap:wrap;gap:1em}
figure{margin:0}figcaption{font-size:12px;color:#555}svg text{font:11px system-ui,sans-serif}
.muted{color:#777}";

/// Series colours, by controller index (colour-blind-safe Okabe–Ito palette).
const COLOURS: [&str; 8] = [
    "#0072b2", "#d55e00", "#009e73", "#cc79a7", "#e69f00", "#56b4e9", "#f0e442", "#000000",
];

/// Escape text for HTML content and attribute values.
pub fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// `x` to 4 significant digits (plain for tables; the sentences have their own rounding).
pub fn num(x: f64) -> String {
    if !x.is_finite() {
        return format!("{x}");
    }
    if x == 0.0 {
        return "0".into();
    }
    let magnitude = x.abs().log10().floor() as i32;
    if !(-4..6).contains(&magnitude) {
        return format!("{x:.3e}");
    }
    let decimals = (3 - magnitude).clamp(0, 8) as usize;
    format!("{x:.decimals$}")
}

/// Linear-interpolated quantile of sorted values (numpy's default).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let Some(last) = sorted.len().checked_sub(1) else {
        return f64::NAN;
    };
    let pos = q * last as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    let (Some(a), Some(b)) = (sorted.get(lo), sorted.get(hi)) else {
        return f64::NAN;
    };
    a + (b - a) * (pos - lo as f64)
}

/// Tick values covering [lo, hi] at a 1-2-5 step.
fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = (hi - lo).max(f64::EPSILON);
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let mut t = (lo / step).ceil() * step;
    let mut out = Vec::new();
    while t <= hi + step * 1e-9 && out.len() < 20 {
        out.push(t);
        t += step;
    }
    out
}

/// A box plot (quartiles, 1.5·IQR whiskers, every trial as a dot) of one metric in one scenario.
fn box_plot(report: &BatchReport, scenario: &str, mi: usize, m: &Metric) -> String {
    let series: Vec<(usize, &str, Vec<f64>)> = report
        .controllers
        .iter()
        .enumerate()
        .map(|(ci, c)| {
            let mut v = group(report, scenario, c)
                .and_then(|g| g.metrics.get(mi))
                .map(|s| s.values.clone())
                .unwrap_or_default();
            v.sort_by(f64::total_cmp);
            (ci, c.as_str(), v)
        })
        .collect();
    let all = series.iter().flat_map(|(_, _, v)| v.iter().copied());
    let (mut lo, mut hi) = all.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| {
        (l.min(x), h.max(x))
    });
    if !lo.is_finite() {
        return "<p class=muted>no values</p>".into();
    }
    if hi - lo < 1e-12 {
        lo -= 0.5 * lo.abs().max(1.0);
        hi += 0.5 * hi.abs().max(1.0);
    }
    let pad = 0.05 * (hi - lo);
    let (lo, hi) = (lo - pad, hi + pad);
    let (left, top, plot_h, col_w) = (58.0, 10.0, 180.0, 90.0);
    let width = left + col_w * series.len() as f64 + 10.0;
    let height = top + plot_h + 34.0;
    let y = |v: f64| top + plot_h * (1.0 - (v - lo) / (hi - lo));
    let mut s = String::new();
    let _ = write!(
        s,
        "<svg xmlns='http://www.w3.org/2000/svg' width='{width:.0}' height='{height:.0}' role='img' \
         aria-label='{} by controller'>",
        esc(m.label)
    );
    for t in ticks(lo, hi) {
        let _ = write!(
            s,
            "<line x1='{left}' x2='{:.1}' y1='{yy:.1}' y2='{yy:.1}' stroke='#eee'/>\
             <text x='{:.1}' y='{:.1}' text-anchor='end'>{}</text>",
            width - 10.0,
            left - 4.0,
            y(t) + 4.0,
            esc(&num(t)),
            yy = y(t)
        );
    }
    let _ = write!(
        s,
        "<line x1='{left}' x2='{left}' y1='{top}' y2='{:.1}' stroke='#999'/>",
        top + plot_h
    );
    for (ci, name, v) in &series {
        let colour = COLOURS[ci % COLOURS.len()];
        let cx = left + col_w * (*ci as f64 + 0.5);
        let _ = write!(
            s,
            "<text x='{cx:.1}' y='{:.1}' text-anchor='middle'>{}</text>",
            top + plot_h + 16.0,
            esc(name)
        );
        if v.is_empty() {
            continue;
        }
        let half = col_w * 0.28;
        draw_box(&mut s, v, cx, half, colour, &y);
    }
    s.push_str("</svg>");
    s
}

/// One controller's box (quartiles, whiskers at 1.5·IQR, the median) and every trial as a dot,
/// at `cx`, half a box `half` wide; `y` maps a value to the plot.
fn draw_box(s: &mut String, v: &[f64], cx: f64, half: f64, colour: &str, y: &dyn Fn(f64) -> f64) {
    let (q1, q2, q3) = (quantile(v, 0.25), quantile(v, 0.5), quantile(v, 0.75));
    let iqr = q3 - q1;
    let w_lo = v
        .iter()
        .copied()
        .find(|x| *x >= q1 - 1.5 * iqr)
        .unwrap_or(q1);
    let w_hi = v
        .iter()
        .rev()
        .copied()
        .find(|x| *x <= q3 + 1.5 * iqr)
        .unwrap_or(q3);
    let _ = write!(
        s,
        "<line x1='{cx:.1}' x2='{cx:.1}' y1='{:.1}' y2='{:.1}' stroke='{colour}'/>\
         <rect x='{:.1}' y='{:.1}' width='{:.1}' height='{:.1}' fill='{colour}' fill-opacity='0.15' stroke='{colour}'/>\
         <line x1='{:.1}' x2='{:.1}' y1='{:.1}' y2='{:.1}' stroke='{colour}' stroke-width='2'/>",
        y(w_lo),
        y(w_hi),
        cx - half,
        y(q3),
        2.0 * half,
        (y(q1) - y(q3)).max(0.5),
        cx - half,
        cx + half,
        y(q2),
        y(q2),
    );
    for (i, x) in v.iter().enumerate() {
        // Deterministic spread so equal values stay visible.
        let dx = ((i * 37) % 11) as f64 / 10.0 - 0.5;
        let _ = write!(
            s,
            "<circle cx='{:.1}' cy='{:.1}' r='2.2' fill='{colour}' fill-opacity='0.6'><title>{}</title></circle>",
            cx + dx * half * 0.8,
            y(*x),
            esc(&num(*x))
        );
    }
}

fn group<'a>(report: &'a BatchReport, scenario: &str, controller: &str) -> Option<&'a Group> {
    report
        .groups
        .iter()
        .find(|g| g.scenario == scenario && g.controller == controller)
}

fn summary_table(out: &mut String, report: &BatchReport, scenario: &str) {
    out.push_str(
        "<table><tr><th class=l>metric</th><th class=l>controller</th><th>n</th><th>mean</th>\
         <th>95 % CI of mean</th><th>median</th><th>SD</th><th>IQM</th></tr>",
    );
    for (mi, m) in METRICS.iter().enumerate() {
        for c in &report.controllers {
            let Some(ms) = group(report, scenario, c).and_then(|g| g.metrics.get(mi)) else {
                continue;
            };
            let _ = write!(
                out,
                "<tr><td class=l>{}{}</td><td class=l>{}</td>",
                esc(m.label),
                unit_note(m),
                esc(c)
            );
            match &ms.summary {
                Some(s) => {
                    let _ = write!(
                        out,
                        "<td>{}</td><td>{}</td><td>[{}, {}]</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                        s.n,
                        num(s.mean),
                        num(s.mean_ci.lo),
                        num(s.mean_ci.hi),
                        num(s.median),
                        num(s.std_dev),
                        num(s.iqm)
                    );
                }
                None => {
                    let _ = write!(
                        out,
                        "<td>{}</td><td colspan=5 class='l muted'>{}</td></tr>",
                        ms.values.len(),
                        esc(ms.note.as_deref().unwrap_or(""))
                    );
                }
            }
        }
    }
    out.push_str("</table>");
}

fn unit_note(m: &Metric) -> String {
    let u = m.unit.trim();
    if u.is_empty() {
        String::new()
    } else {
        format!(" ({})", esc(u))
    }
}

fn crash_table(out: &mut String, report: &BatchReport, scenario: &str) {
    out.push_str(
        "<table><tr><th class=l>controller</th><th>trials</th><th>crashed</th><th>rate</th>\
         <th>95 % Wilson interval</th></tr>",
    );
    for c in &report.controllers {
        let Some(g) = group(report, scenario, c) else {
            continue;
        };
        let _ = write!(out, "<tr><td class=l>{}</td><td>{}</td>", esc(c), g.trials);
        match &g.crash_rate {
            Some(f) => {
                let _ = write!(
                    out,
                    "<td>{}</td><td>{}</td><td>[{}, {}]</td></tr>",
                    f.failures,
                    num(f.rate),
                    num(f.wilson_lo),
                    num(f.wilson_hi)
                );
            }
            None => out.push_str("<td colspan=3 class='l muted'>no results</td></tr>"),
        }
    }
    out.push_str("</table>");
}

fn comparison_table(out: &mut String, rows: &[ComparisonRow]) {
    out.push_str(
        "<table><tr><th class=l>scenario</th><th class=l>metric</th><th class=l>a − b</th>\
         <th>median diff.</th><th>95 % CI</th><th>Welch t</th><th>Welch p</th><th>MWU U</th>\
         <th>MWU p</th><th>Holm p</th><th>Cohen's d</th><th>Cliff's δ</th></tr>",
    );
    let opt = |x: Option<f64>| x.map_or_else(|| "—".to_string(), num);
    for r in rows {
        let Some(c) = &r.comparison else { continue };
        let _ = write!(
            out,
            "<tr><td class=l>{}</td><td class=l>{}</td><td class=l>{} − {}</td><td>{}</td><td>[{}, {}]</td>\
             <td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            esc(&r.scenario),
            esc(r.metric),
            esc(&r.a),
            esc(&r.b),
            num(c.median_difference.estimate),
            num(c.median_difference.lo),
            num(c.median_difference.hi),
            opt(c.welch.as_ref().map(|w| w.t)),
            opt(c.welch.as_ref().map(|w| w.p_two_sided)),
            num(c.mann_whitney.u_a),
            num(c.mann_whitney.p_two_sided),
            opt(r.p_holm),
            opt(c.cohens_d),
            num(c.cliffs_delta),
        );
    }
    out.push_str("</table>");
}

fn trial_table(out: &mut String, report: &BatchReport) {
    out.push_str(
        "<table><tr><th class=l>trial (MCAP)</th><th class=l>controller</th><th class=l>scenario</th>\
         <th>seed</th><th>repeat</th><th>attempt</th><th class=l>status</th>",
    );
    for m in &METRICS {
        let _ = write!(out, "<th>{}{}</th>", esc(m.label), unit_note(m));
    }
    out.push_str("</tr>");
    for t in &report.trials {
        let id = esc(&t.trial_id);
        let link = match &t.mcap {
            Some(href) => format!("<a href='{}'>{id}</a>", esc(href)),
            None => id,
        };
        let status = t.status.name();
        let reason = t
            .abort_reason
            .as_deref()
            .map(|r| format!(" title='{}'", esc(r)))
            .unwrap_or_default();
        let _ = write!(
            out,
            "<tr><td class=l>{link}</td><td class=l>{}</td><td class=l>{}</td><td>{}</td><td>{}</td>\
             <td>{}</td><td class='l {status}'{reason}>{status}</td>",
            esc(&t.controller),
            esc(&t.scenario),
            t.seed,
            t.repeat,
            t.attempt
        );
        for m in &METRICS {
            let v = t.metrics.get(m.key).map_or_else(|| "—".into(), |v| num(*v));
            let _ = write!(out, "<td>{v}</td>");
        }
        out.push_str("</tr>");
    }
    out.push_str("</table>");
}

/// The whole page.
pub fn render(report: &BatchReport) -> String {
    let st = &report.status;
    let mut out = String::new();
    let _ = write!(
        out,
        "<!doctype html><html lang=en><head><meta charset=utf-8><title>hilrig batch {name}</title>\
         <style>{CSS}</style></head><body><h1>Batch “{name}”</h1>\
         <p>Batch <code>{id}</code> on board <code>{board}</code>: {total} planned trials — {completed} completed, \
         {crashed} crashed, {aborted} aborted, {pending} pending; {reruns} interrupted attempt(s) flown again.</p>\
         <p class=muted>Per controller: n, mean with its 95 % percentile-bootstrap interval ({resamples} resamples, \
         seeded from batch seed {seed} and the names), median, SD, interquartile mean. Pairs: difference of \
         medians with its bootstrap interval, Welch's t, Mann–Whitney U, Cohen's d, Cliff's δ; the verdicts use the \
         Mann–Whitney p adjusted by Holm–Bonferroni over all {ncomp} comparisons of this report. Crashed trials \
         count in every metric; settle time counts only the trials that settled.</p>",
        name = esc(&report.name),
        id = esc(&report.batch_id),
        board = esc(&report.board),
        total = st.total,
        completed = st.completed,
        crashed = st.crashed,
        aborted = st.aborted,
        pending = st.pending,
        reruns = st.reruns,
        resamples = report.resamples,
        seed = report.batch_seed,
        ncomp = report
            .comparisons
            .iter()
            .filter(|r| r.comparison.is_some())
            .count(),
    );
    for s in &report.scenarios {
        let _ = write!(out, "<h2>{}</h2><div class=plots>", esc(s));
        for (mi, m) in METRICS.iter().enumerate() {
            let _ = write!(
                out,
                "<figure>{}<figcaption>{}{}</figcaption></figure>",
                box_plot(report, s, mi, m),
                esc(m.label),
                unit_note(m)
            );
        }
        out.push_str("</div><h3>Comparisons</h3>");
        for r in report.comparisons.iter().filter(|r| &r.scenario == s) {
            let _ = write!(out, "<p class=sentence>{}</p>", esc(&r.sentence));
        }
        out.push_str("<h3>Summaries</h3>");
        summary_table(&mut out, report, s);
        out.push_str("<h3>Crashes</h3>");
        crash_table(&mut out, report, s);
    }
    out.push_str("<h2>Every comparison</h2>");
    comparison_table(&mut out, &report.comparisons);
    if !report.workers.is_empty() {
        workers_section(&mut out, report);
    }
    out.push_str("<h2>Trials</h2>");
    trial_table(&mut out, report);
    out.push_str("</body></html>\n");
    out
}

/// The fleet's workers: who flew how many, and whether the worker mattered.
fn workers_section(out: &mut String, report: &BatchReport) {
    out.push_str(
        "<h2>Workers</h2><table><tr><th>worker</th><th>attempts</th><th>completed</th>\
         <th>crashed</th><th>aborted</th></tr>",
    );
    for w in &report.workers {
        let _ = write!(
            out,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            esc(&w.worker),
            w.attempts,
            w.completed,
            w.crashed,
            w.aborted
        );
    }
    out.push_str("</table>");
    let differ: Vec<_> = report
        .worker_effects
        .iter()
        .filter(|e| e.p_holm < hilrig_stats::ALPHA)
        .collect();
    let _ = write!(
        out,
        "<p class=muted>Does the worker matter? Kruskal–Wallis across the workers for each \
         scenario, controller and metric ({} tests, Holm-adjusted): {}.</p>",
        report.worker_effects.len(),
        if differ.is_empty() {
            "no difference between the rigs".to_string()
        } else {
            format!("{} differ", differ.len())
        }
    );
    for e in differ {
        let _ = write!(out, "<p class=sentence>{}</p>", esc(&e.sentence));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate_like_numpy() {
        // numpy.percentile([1, 2, 3, 4], [25, 50, 75]) = [1.75, 2.5, 3.25]
        let v = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(quantile(&v, 0.25), 1.75);
        assert_eq!(quantile(&v, 0.5), 2.5);
        assert_eq!(quantile(&v, 0.75), 3.25);
    }

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(ticks(0.0, 10.0), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        let t = ticks(0.013, 0.087);
        assert!(
            t.len() >= 3 && t.iter().all(|x| (0.013..=0.087).contains(x)),
            "{t:?}"
        );
    }

    #[test]
    fn text_is_escaped() {
        assert_eq!(
            esc("<a href='x'>&\"</a>"),
            "&lt;a href=&#39;x&#39;&gt;&amp;&quot;&lt;/a&gt;"
        );
    }
}
