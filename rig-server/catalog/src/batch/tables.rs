//! The report's tables: per scenario the comparisons (sortable), the summaries and the crash
//! rates; the whole report's comparisons, its trials and, for a fleet, its workers. Each table
//! sits in a box of its own that scrolls sideways when the window is narrower than the table,
//! so the page itself never does.

use std::fmt::Write as _;

use hilrig_stats::Verdict;

use super::html::{esc, num};
use super::report::{BatchReport, ComparisonRow, Group, METRICS, Metric};
use super::winners::delta_magnitude;

/// Open a table in its scrolling box; `class` is the table's.
fn open_table(out: &mut String, class: &str, head: &str) {
    let _ = write!(
        out,
        "<div class=scroll><table class='{class}'><thead><tr>{head}</tr></thead><tbody>"
    );
}

fn close_table(out: &mut String) {
    out.push_str("</tbody></table></div>");
}

pub(super) fn group<'a>(
    report: &'a BatchReport,
    scenario: &str,
    controller: &str,
) -> Option<&'a Group> {
    report
        .groups
        .iter()
        .find(|g| g.scenario == scenario && g.controller == controller)
}

pub(super) fn summary_table(out: &mut String, report: &BatchReport, scenario: &str) {
    open_table(
        out,
        "",
        "<th class=l>metric</th><th class=l>controller</th><th>n</th><th>mean</th>\
         <th>95 % CI of mean</th><th>median</th><th>SD</th><th>IQM</th>",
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
    close_table(out);
}

pub(super) fn unit_note(m: &Metric) -> String {
    let u = m.unit.trim();
    if u.is_empty() {
        String::new()
    } else {
        format!(" ({})", esc(u))
    }
}

pub(super) fn crash_table(out: &mut String, report: &BatchReport, scenario: &str) {
    open_table(
        out,
        "",
        "<th class=l>controller</th><th>trials</th><th>crashed</th><th>rate</th>\
         <th>95 % Wilson interval</th>",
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
    close_table(out);
}

pub(super) fn comparison_table(out: &mut String, rows: &[ComparisonRow]) {
    open_table(
        out,
        "sortable all-comparisons",
        "<th class=l>scenario</th><th class=l>metric</th><th class=l>a − b</th>\
         <th>median diff.</th><th>95 % CI</th><th>Welch t</th><th>Welch p</th><th>MWU U</th>\
         <th>MWU p</th><th>Holm p</th><th>Cohen's d</th><th>Cliff's δ</th>",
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
    close_table(out);
}

pub(super) fn trial_table(out: &mut String, report: &BatchReport) {
    let mut head = String::from(
        "<th class=l>trial (MCAP)</th><th class=l>controller</th><th class=l>scenario</th>\
         <th>seed</th><th>repeat</th><th>attempt</th><th class=l>status</th>",
    );
    for m in &METRICS {
        let _ = write!(head, "<th>{}{}</th>", esc(m.label), unit_note(m));
    }
    open_table(out, "sortable trials", &head);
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
    close_table(out);
}

/// The fleet's workers: who flew how many, and whether the worker mattered.
pub(super) fn workers_section(out: &mut String, report: &BatchReport) {
    out.push_str("<h2>Workers</h2>");
    open_table(
        out,
        "",
        "<th>worker</th><th>attempts</th><th>completed</th><th>crashed</th><th>aborted</th>",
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
    close_table(out);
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

/// The verdict's words, naming the lower controller (lower is better on every metric).
fn verdict_words(r: &ComparisonRow) -> (&'static str, String) {
    match r.verdict {
        Some(Verdict::Lower) => ("lower", format!("{} lower", r.a)),
        Some(Verdict::Higher) => ("lower", format!("{} lower", r.b)),
        Some(Verdict::NoClearDifference) => ("none", "no clear difference".into()),
        None => ("none", "not compared".into()),
    }
}

/// One scenario's comparisons, one row per metric and pair: the difference of medians with its
/// interval, the Holm-adjusted p, Cliff's δ and the verdict. Each sortable cell carries its
/// number in `data-v`, so the page's script sorts by value, not by text.
pub(super) fn scenario_comparisons(out: &mut String, rows: &[&ComparisonRow]) {
    open_table(
        out,
        "sortable comparisons",
        "<th class=l>metric</th><th class=l>pair (a − b)</th>\
         <th>median difference [95 % CI]</th><th>Holm p</th><th>Cliff's δ</th>\
         <th class=l>verdict</th>",
    );
    for r in rows {
        let (mi, m) = METRICS
            .iter()
            .enumerate()
            .find(|(_, m)| m.key == r.metric)
            .unwrap_or((0, &METRICS[0]));
        let _ = write!(
            out,
            "<tr><td class=l data-v={mi}>{}{}</td><td class=l>{} − {}</td>",
            esc(m.label),
            unit_note(m),
            esc(&r.a),
            esc(&r.b)
        );
        match (&r.comparison, r.p_holm) {
            (Some(c), Some(p)) => {
                let d = &c.median_difference;
                let _ = write!(
                    out,
                    "<td data-v='{}'>{} <span class=muted>[{}, {}]</span></td><td data-v='{p}'>{}</td>\
                     <td data-v='{}'>{:.2} <span class=muted>{}</span></td>",
                    d.estimate,
                    num(d.estimate),
                    num(d.lo),
                    num(d.hi),
                    num(p),
                    c.cliffs_delta,
                    c.cliffs_delta,
                    delta_magnitude(c.cliffs_delta)
                );
            }
            _ => out.push_str("<td data-v=''>—</td><td data-v=''>—</td><td data-v=''>—</td>"),
        }
        let (class, words) = verdict_words(r);
        let title = if r.comparison.is_none() {
            format!(" title='{}'", esc(&r.sentence))
        } else {
            String::new()
        };
        let _ = write!(
            out,
            "<td class='l verdict {class}'{title}>{}</td></tr>",
            esc(&words)
        );
    }
    close_table(out);
}
