//! `report.html`: one self-contained file (inline CSS, inline SVG drawn here, a few lines of
//! inline script that only sort the tables), so it can be mailed, archived beside the MCAP
//! files, or served by the dashboard as is. It reads the same without the script.
//!
//! Top to bottom: the batch, the summary (the winner per scenario and metric), the box plots'
//! choice (every controller, or all but one: CSS only), then per scenario its box plots (a
//! responsive grid of figures, each caption inside its own figure), its comparisons as one
//! sortable table (their sentences folded under it), its summaries and crash rates; at the end
//! every comparison with every statistic, the workers of a fleet and every trial.

use std::fmt::Write as _;

use super::plot;
use super::report::{BatchReport, ComparisonRow, METRICS};
use super::tables;
use super::winners::Winner;

const CSS: &str = r"*{box-sizing:border-box}
body{font:14px/1.45 system-ui,sans-serif;margin:0 auto;padding:1em 1.2em;max-width:80em;color:#222}
h1,h2,h3{font-weight:600}h1{overflow-wrap:anywhere}h2{border-bottom:1px solid #ccc;margin-top:2em}
code{overflow-wrap:anywhere}.scroll{overflow-x:auto;max-width:100%;margin:.5em 0 1em}
table{border-collapse:collapse}td,th{border:1px solid #ddd;padding:2px 7px;text-align:right;vertical-align:top}
th{background:#f4f4f4}td.l,th.l{text-align:left}.crashed{color:#b35900}.aborted,.queued,.running{color:#a00}
.sentence{margin:.2em 0 .2em 1em}.muted{color:#777}
th button{font:inherit;font-weight:600;border:0;background:none;padding:0;color:inherit;cursor:pointer;text-align:inherit}
th button::after{content:' \2195';color:#aaa}th[aria-sort=ascending] button::after{content:' \25b2';color:#222}
th[aria-sort=descending] button::after{content:' \25bc';color:#222}
.verdict.lower{color:#0a6b2a;font-weight:600}.verdict.none{color:#777}
table.summary td.win strong{color:#0a6b2a}table.summary td.nowin{color:#777}
.plots{display:grid;grid-template-columns:repeat(auto-fill,minmax(min(100%,21em),1fr));gap:1em;margin:.5em 0}
figure{margin:0;min-width:0;border:1px solid #e3e3e3;border-radius:4px;padding:.4em .5em}
figcaption{font-size:13px;font-weight:600;margin:0 0 .3em}figcaption .muted{font-weight:400}
figure svg{display:block;max-width:100%;height:auto;margin:0 auto}svg text{font:11px system-ui,sans-serif}
.v{display:none}.v-all{display:block}
.plot-choice{display:none;border:1px solid #ddd;border-radius:4px;margin:1em 0}.plot-choice label{display:inline-block;margin-right:1.2em}
@supports selector(:has(*)){.plot-choice{display:block}}
details{margin:.5em 0}";

/// Sort a `table.sortable` by the header clicked (again: the other way). A cell sorts by its
/// `data-v` if it has one, else by its text; numbers as numbers; empty cells and "—" last.
/// The report's one script (the sortable tables); a server that serves the report allows it by
/// its hash.
pub const SCRIPT: &str = r#"for (const t of document.querySelectorAll("table.sortable")) {
  const heads = [...t.tHead.rows[0].cells];
  heads.forEach((th, i) => {
    const b = document.createElement("button");
    b.type = "button";
    b.append(...th.childNodes);
    th.append(b);
    const val = (r) => {
      const c = r.cells[i];
      const s = c ? (c.dataset.v ?? c.textContent).trim() : "";
      if (s === "" || s === "—") return null;
      return Number.isFinite(Number(s)) ? Number(s) : s;
    };
    b.addEventListener("click", () => {
      const up = th.getAttribute("aria-sort") !== "ascending";
      for (const h of heads) h.removeAttribute("aria-sort");
      th.setAttribute("aria-sort", up ? "ascending" : "descending");
      const rows = [...t.tBodies[0].rows];
      rows.sort((r1, r2) => {
        const x = val(r1), y = val(r2);
        if (x === null || y === null) return (x === null) - (y === null);
        const d = typeof x === "number" && typeof y === "number" ? x - y
          : String(x).localeCompare(String(y), undefined, { numeric: true });
        return up ? d : -d;
      });
      t.tBodies[0].append(...rows);
    });
  });
}"#;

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

/// The batch and how its numbers were made.
fn intro(out: &mut String, report: &BatchReport) {
    let st = &report.status;
    let _ = write!(
        out,
        "<h1>Batch “{name}”</h1>\
         <p>Batch <code>{id}</code> on board <code>{board}</code>: {total} planned trials — {completed} completed, \
         {crashed} crashed, {aborted} aborted, {pending} pending; {reruns} interrupted attempt(s) flown again.</p>\
         <p class=muted>Per controller: n, mean with its 95 % percentile-bootstrap interval ({resamples} resamples, \
         seeded from batch seed {seed} and the names), median, SD, interquartile mean. Pairs: difference of \
         medians with its bootstrap interval, Welch's t, Mann–Whitney U, Cohen's d, Cliff's δ; the verdicts use the \
         Mann–Whitney p adjusted by Holm–Bonferroni over all {ncomp} comparisons of this report. Crashed trials \
         count in every metric; settle time counts only the trials that settled. A table whose headers are \
         buttons sorts by the one clicked.</p>",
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
}

/// One cell of the summary: the winner's name and how sure, or why there is none.
fn winner_cell(w: Option<&Winner>) -> String {
    let Some(w) = w else {
        return "<td class='l nowin'>—</td>".into();
    };
    match w.winner.as_deref() {
        Some(name) => {
            let rest = w.phrase.strip_prefix(name).unwrap_or(&w.phrase);
            let rest = rest.strip_prefix(':').unwrap_or(rest).trim();
            format!(
                "<td class='l win'><strong>{}</strong> <span class=muted>{}</span></td>",
                esc(name),
                esc(rest)
            )
        }
        None => format!("<td class='l nowin'>{}</td>", esc(&w.phrase)),
    }
}

/// The summary: per metric (rows) and scenario (columns), the winner and how sure.
fn summary_section(out: &mut String, report: &BatchReport) {
    let won = |c: &str| {
        report
            .winners
            .iter()
            .filter(|w| w.winner.as_deref() == Some(c))
            .count()
    };
    let open = report.winners.iter().filter(|w| w.winner.is_none()).count();
    let tally: Vec<String> = report
        .controllers
        .iter()
        .filter(|c| won(c) > 0)
        .map(|c| format!("{} wins {}", esc(c), won(c)))
        .collect();
    let total = report.winners.len();
    let headline = if tally.is_empty() {
        format!("No clear winner in any of the {total} scenario × metric pairs.")
    } else {
        format!(
            "<strong>{}</strong> of the {total} scenario × metric pairs; no clear winner in {open}.",
            tally.join(", ")
        )
    };
    let _ = write!(
        out,
        "<section id=summary><h2>Summary</h2><p>{headline}</p><p class=muted>Lower is better on every \
         metric. A winner is clearly lower than each other controller (Holm-adjusted Mann–Whitney \
         p &lt; {}); “p ≤” is the largest of those p, “|δ| ≥” the smallest of those effects \
         (Cliff's δ: 1 = every trial of one below every trial of the other).</p>",
        hilrig_stats::ALPHA
    );
    out.push_str("<div class=scroll><table class=summary><thead><tr><th class=l>metric</th>");
    for s in &report.scenarios {
        let _ = write!(out, "<th class=l>{}</th>", esc(s));
    }
    out.push_str("</tr></thead><tbody>");
    for m in &METRICS {
        let _ = write!(
            out,
            "<tr><td class=l>{}{}</td>",
            esc(m.label),
            tables::unit_note(m)
        );
        for s in &report.scenarios {
            let w = report
                .winners
                .iter()
                .find(|w| &w.scenario == s && w.metric == m.key);
            out.push_str(&winner_cell(w));
        }
        out.push_str("</tr>");
    }
    out.push_str("</tbody></table></div></section>");
}

/// The box plots' choice (every controller, or all but one), and the CSS that shows the chosen
/// plots: `:has()` on the checked radio, so it needs no script; a browser without `:has()`
/// shows every controller and hides the choice.
fn plot_choice(out: &mut String, report: &BatchReport) {
    if report.controllers.len() < 2 {
        return;
    }
    let far = plot::far_off_counts(report);
    let panels = report.scenarios.len() * METRICS.len();
    out.push_str(
        "<fieldset class=plot-choice><legend>Box plots show</legend><label><input type=radio \
         name=plots id=plots-all checked> every controller</label>",
    );
    let mut css = String::new();
    for (ci, c) in report.controllers.iter().enumerate() {
        let note = match far.get(ci) {
            Some(&n) if n > 0 => {
                format!(" <span class=muted>(far from the rest in {n} of {panels} panels)</span>")
            }
            _ => String::new(),
        };
        let _ = write!(
            out,
            "<label><input type=radio name=plots id=plots-x{ci}> all but {}{note}</label>",
            esc(c)
        );
        let _ = write!(
            css,
            "body:has(#plots-x{ci}:checked) .v-all{{display:none}}\
             body:has(#plots-x{ci}:checked) .v-x{ci}{{display:block}}"
        );
    }
    let _ = write!(
        out,
        "<p class=muted>Each panel's axis spans its own values; leaving out a controller far from the \
         others re-scales every panel to the rest.</p></fieldset><style>{css}</style>"
    );
}

/// One scenario: its box plots, its comparisons, its summaries and crash rates.
fn scenario_section(out: &mut String, report: &BatchReport, s: &str) {
    let _ = write!(out, "<h2>{}</h2><div class=plots>", esc(s));
    for (mi, m) in METRICS.iter().enumerate() {
        let _ = write!(
            out,
            "<figure><figcaption>{}{} <span class=muted>by controller, lower is better</span>\
             </figcaption>{}</figure>",
            esc(m.label),
            tables::unit_note(m),
            plot::panel_plots(report, s, mi, m)
        );
    }
    out.push_str("</div><h3>Comparisons</h3>");
    let rows: Vec<&ComparisonRow> = report
        .comparisons
        .iter()
        .filter(|r| r.scenario == s)
        .collect();
    tables::scenario_comparisons(out, &rows);
    out.push_str("<details><summary>The comparisons in words</summary>");
    for r in &rows {
        let _ = write!(out, "<p class=sentence>{}</p>", esc(&r.sentence));
    }
    out.push_str("</details><h3>Summaries</h3>");
    tables::summary_table(out, report, s);
    out.push_str("<h3>Crashes</h3>");
    tables::crash_table(out, report, s);
}

/// The whole page.
pub fn render(report: &BatchReport) -> String {
    let mut out = format!(
        "<!doctype html><html lang=en><head><meta charset=utf-8>\
         <meta name=viewport content='width=device-width, initial-scale=1'>\
         <title>hilrig batch {}</title><style>{CSS}</style></head><body>",
        esc(&report.name)
    );
    intro(&mut out, report);
    summary_section(&mut out, report);
    plot_choice(&mut out, report);
    for s in &report.scenarios {
        scenario_section(&mut out, report, s);
    }
    out.push_str("<h2>Every comparison</h2>");
    tables::comparison_table(&mut out, &report.comparisons);
    if !report.workers.is_empty() {
        tables::workers_section(&mut out, report);
    }
    out.push_str("<h2>Trials</h2>");
    tables::trial_table(&mut out, report);
    out.push_str("<script>");
    out.push_str(SCRIPT);
    out.push_str("</script></body></html>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_is_escaped() {
        assert_eq!(
            esc("<a href='x'>&\"</a>"),
            "&lt;a href=&#39;x&#39;&gt;&amp;&quot;&lt;/a&gt;"
        );
    }
}
