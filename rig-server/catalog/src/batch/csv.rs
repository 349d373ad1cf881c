//! `report.csv`: every number of the report in one long ("tidy") table, so a spreadsheet or
//! pandas gets all of it with one `read_csv` and a pivot:
//!
//! `section,scenario,metric,controller,controller_b,trial_id,seed,statistic,value`
//!
//! - `summary`: one row per statistic of each controller × metric (n, mean, mean_ci_lo, ...).
//! - `crash_rate`: failures, trials, rate, wilson_lo, wilson_hi per controller.
//! - `comparison`: one row per statistic of each pair (controller − controller_b).
//! - `trial`: one row per metric of each attempt, and its status as `status` with an empty value.

use std::fmt::Write as _;

use super::report::{BatchReport, ComparisonRow, Group, TrialEntry};

/// Header line.
pub const HEADER: &str =
    "section,scenario,metric,controller,controller_b,trial_id,seed,statistic,value";

/// Quote a field if it needs it (RFC 4180).
fn field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

struct Row<'a> {
    section: &'a str,
    scenario: &'a str,
    metric: &'a str,
    a: &'a str,
    b: &'a str,
    trial_id: &'a str,
    seed: Option<u64>,
}

impl Row<'_> {
    fn push(&self, out: &mut String, statistic: &str, value: Option<f64>) {
        let value = value.map(|v| format!("{v}")).unwrap_or_default();
        let seed = self.seed.map(|s| s.to_string()).unwrap_or_default();
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{seed},{},{value}",
            self.section,
            field(self.scenario),
            self.metric,
            field(self.a),
            field(self.b),
            self.trial_id,
            field(statistic),
        );
    }
}

/// The whole file.
pub fn render(report: &BatchReport) -> String {
    let mut out = String::from(HEADER);
    out.push('\n');
    for g in &report.groups {
        group_rows(&mut out, g);
    }
    for r in &report.comparisons {
        comparison_rows(&mut out, r);
    }
    for t in &report.trials {
        trial_rows(&mut out, t);
    }
    out
}

/// A group's summary of each metric and its crash rate.
fn group_rows(out: &mut String, g: &Group) {
    for m in &g.metrics {
        let row = Row {
            section: "summary",
            scenario: &g.scenario,
            metric: m.metric,
            a: &g.controller,
            b: "",
            trial_id: "",
            seed: None,
        };
        row.push(out, "n_values", Some(m.values.len() as f64));
        if let Some(s) = &m.summary {
            for (name, v) in [
                ("mean", s.mean),
                ("mean_ci_lo", s.mean_ci.lo),
                ("mean_ci_hi", s.mean_ci.hi),
                ("median", s.median),
                ("std_dev", s.std_dev),
                ("iqm", s.iqm),
            ] {
                row.push(out, name, Some(v));
            }
            Row {
                seed: Some(s.mean_ci.seed),
                ..row
            }
            .push(out, "bootstrap_seed", None);
        }
    }
    if let Some(f) = &g.crash_rate {
        let row = Row {
            section: "crash_rate",
            scenario: &g.scenario,
            metric: "",
            a: &g.controller,
            b: "",
            trial_id: "",
            seed: None,
        };
        row.push(out, "failures", Some(f.failures as f64));
        row.push(out, "trials", Some(f.trials as f64));
        row.push(out, "rate", Some(f.rate));
        row.push(out, "wilson_lo", Some(f.wilson_lo));
        row.push(out, "wilson_hi", Some(f.wilson_hi));
    }
}

/// One comparison's statistics (none when it was not compared).
fn comparison_rows(out: &mut String, r: &ComparisonRow) {
    let Some(c) = &r.comparison else { return };
    let row = Row {
        section: "comparison",
        scenario: &r.scenario,
        metric: r.metric,
        a: &r.a,
        b: &r.b,
        trial_id: "",
        seed: None,
    };
    let d = &c.median_difference;
    for (name, v) in [
        ("n_a", Some(c.n_a as f64)),
        ("n_b", Some(c.n_b as f64)),
        ("median_a", Some(c.median_a)),
        ("median_b", Some(c.median_b)),
        ("median_difference", Some(d.estimate)),
        ("median_difference_ci_lo", Some(d.lo)),
        ("median_difference_ci_hi", Some(d.hi)),
        (
            "welch_mean_difference",
            c.welch.as_ref().map(|w| w.mean_difference),
        ),
        ("welch_t", c.welch.as_ref().map(|w| w.t)),
        ("welch_df", c.welch.as_ref().map(|w| w.df)),
        ("welch_p", c.welch.as_ref().map(|w| w.p_two_sided)),
        ("mann_whitney_u_a", Some(c.mann_whitney.u_a)),
        ("mann_whitney_p", Some(c.mann_whitney.p_two_sided)),
        ("p_holm", r.p_holm),
        ("cohens_d", c.cohens_d),
        ("cliffs_delta", Some(c.cliffs_delta)),
    ] {
        row.push(out, name, v);
    }
    Row {
        seed: Some(d.seed),
        ..row
    }
    .push(out, "bootstrap_seed", None);
}

/// A trial's status and metrics.
fn trial_rows(out: &mut String, t: &TrialEntry) {
    let row = Row {
        section: "trial",
        scenario: &t.scenario,
        metric: "",
        a: &t.controller,
        b: "",
        trial_id: &t.trial_id,
        seed: Some(t.seed),
    };
    row.push(out, &format!("status={}", t.status.name()), None);
    for (key, v) in &t.metrics {
        Row { metric: key, ..row }.push(out, "value", Some(*v));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_with_commas_or_quotes_are_quoted() {
        assert_eq!(field("plain"), "plain");
        assert_eq!(field("a,b"), "\"a,b\"");
        assert_eq!(field("say \"hi\""), "\"say \"\"hi\"\"\"");
    }
}
