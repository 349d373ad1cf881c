//! The report's summary: per scenario and metric, which controller wins (lower is better on
//! every metric of the report) and how sure the comparisons are, or that there is no clear
//! winner. Decided only from the comparisons' Holm-adjusted verdicts, so the summary never says
//! more than the table under it.

use serde::Serialize;

use hilrig_stats::Verdict;

use super::report::{ComparisonRow, Group, METRICS};

/// One scenario × metric of the summary.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Winner {
    /// Scenario label.
    pub scenario: String,
    /// Metric key.
    pub metric: &'static str,
    /// The controller clearly lower than every other one, if there is one.
    pub winner: Option<String>,
    /// The controllers no other one is clearly lower than, lowest median first: the winner
    /// alone, or those that share the lead.
    pub leaders: Vec<String>,
    /// The largest Holm-adjusted p among the winner's comparisons (with every other controller).
    pub p_holm_max: Option<f64>,
    /// The smallest |Cliff's δ| among the winner's comparisons.
    pub cliffs_delta_min: Option<f64>,
    /// One plain phrase: "clf: p ≤ 0.0012, |δ| ≥ 0.92 (large)" or "no clear winner …".
    pub phrase: String,
}

/// Words for |Cliff's δ| (Romano et al.'s thresholds, as commonly used with δ).
pub fn delta_magnitude(delta: f64) -> &'static str {
    let d = delta.abs();
    if d < 0.147 {
        "negligible"
    } else if d < 0.33 {
        "small"
    } else if d < 0.474 {
        "medium"
    } else {
        "large"
    }
}

/// The row's decided direction as (lower controller, higher controller), if it has one.
fn decided(r: &ComparisonRow) -> Option<(&str, &str)> {
    match r.verdict? {
        Verdict::Lower => Some((&r.a, &r.b)),
        Verdict::Higher => Some((&r.b, &r.a)),
        Verdict::NoClearDifference => None,
    }
}

/// The median of `controller`'s values of metric `mi` in `scenario` (for ordering the leaders).
fn median_of(groups: &[Group], scenario: &str, controller: &str, mi: usize) -> f64 {
    groups
        .iter()
        .find(|g| g.scenario == scenario && g.controller == controller)
        .and_then(|g| g.metrics.get(mi))
        .and_then(|m| m.summary.as_ref())
        .map_or(f64::INFINITY, |s| s.median)
}

/// The summary of one scenario and metric from its comparison rows.
fn decide(scenario: &str, mi: usize, rows: &[&ComparisonRow], groups: &[Group]) -> Winner {
    let metric = METRICS[mi].key;
    let compared: Vec<&ComparisonRow> = rows
        .iter()
        .copied()
        .filter(|r| r.comparison.is_some())
        .collect();
    let mut names: Vec<&str> = Vec::new();
    for r in &compared {
        for c in [r.a.as_str(), r.b.as_str()] {
            if !names.contains(&c) {
                names.push(c);
            }
        }
    }
    let beaten = |c: &str| {
        compared
            .iter()
            .any(|r| decided(r).is_some_and(|d| d.1 == c))
    };
    let mut leaders: Vec<&str> = names.iter().copied().filter(|c| !beaten(c)).collect();
    leaders.sort_by(|x, y| {
        median_of(groups, scenario, x, mi).total_cmp(&median_of(groups, scenario, y, mi))
    });
    let winner = match leaders.as_slice() {
        [w] if names
            .iter()
            .all(|c| c == w || compared.iter().any(|r| decided(r) == Some((*w, *c)))) =>
        {
            Some(*w)
        }
        _ => None,
    };
    let mut out = Winner {
        scenario: scenario.to_string(),
        metric,
        winner: winner.map(str::to_string),
        leaders: leaders.iter().map(|c| c.to_string()).collect(),
        p_holm_max: None,
        cliffs_delta_min: None,
        phrase: String::new(),
    };
    if let Some(w) = winner {
        let mine = compared.iter().filter(|r| r.a == w || r.b == w);
        for r in mine {
            let (Some(p), Some(c)) = (r.p_holm, &r.comparison) else {
                continue;
            };
            out.p_holm_max = Some(out.p_holm_max.map_or(p, |x: f64| x.max(p)));
            let d = c.cliffs_delta.abs();
            out.cliffs_delta_min = Some(out.cliffs_delta_min.map_or(d, |x: f64| x.min(d)));
        }
    }
    out.phrase = phrase(&out, &names, &compared);
    out
}

/// The summary's words for a decided [`Winner`] among `names`, the controllers compared.
fn phrase(w: &Winner, names: &[&str], rows: &[&ComparisonRow]) -> String {
    if names.len() < 2 {
        return "not compared (too few trials)".into();
    }
    if let (Some(name), Some(p), Some(d)) = (&w.winner, w.p_holm_max, w.cliffs_delta_min) {
        return format!(
            "{name}: Holm p ≤ {}, |Cliff's δ| ≥ {d:.2} ({})",
            super::html::num(p),
            delta_magnitude(d)
        );
    }
    if w.leaders.len() == names.len() {
        let p_min = rows
            .iter()
            .filter_map(|r| r.p_holm)
            .fold(f64::INFINITY, f64::min);
        return format!(
            "no clear winner (no pair differs: Holm p ≥ {})",
            super::html::num(p_min)
        );
    }
    let trailing: Vec<&str> = names
        .iter()
        .copied()
        .filter(|c| !w.leaders.iter().any(|l| l == c))
        .collect();
    let trail = match trailing.as_slice() {
        [one] => format!("{one} trails"),
        many => format!("{} trail", many.join(" and ")),
    };
    match w.leaders.as_slice() {
        [one] => format!(
            "no clear winner: {one} leads and {trail}, but {one} is not clearly lower than each"
        ),
        leaders => format!("no clear winner between {}; {trail}", leaders.join(" and ")),
    }
}

/// The summary of a report: one [`Winner`] per scenario × metric, scenario-major.
pub fn summarize(scenarios: &[String], rows: &[ComparisonRow], groups: &[Group]) -> Vec<Winner> {
    let mut out = Vec::new();
    for s in scenarios {
        for (mi, m) in METRICS.iter().enumerate() {
            let mine: Vec<&ComparisonRow> = rows
                .iter()
                .filter(|r| &r.scenario == s && r.metric == m.key)
                .collect();
            out.push(decide(s, mi, &mine, groups));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use hilrig_stats::BootstrapConfig;

    /// A compared row a − b with its verdict, Holm p and Cliff's δ as given.
    fn row(a: &str, b: &str, verdict: Verdict, p: f64, delta: f64) -> ComparisonRow {
        let mut c = hilrig_stats::compare(
            &[1.0, 2.0, 3.0],
            &[2.0, 3.0, 4.0],
            &BootstrapConfig::with_seed(1),
        )
        .unwrap();
        c.cliffs_delta = delta;
        ComparisonRow {
            scenario: "s".into(),
            metric: METRICS[0].key,
            a: a.into(),
            b: b.into(),
            comparison: Some(c),
            p_holm: Some(p),
            verdict: Some(verdict),
            sentence: String::new(),
        }
    }

    fn decide_rows(rows: &[ComparisonRow]) -> Winner {
        let refs: Vec<&ComparisonRow> = rows.iter().collect();
        decide("s", 0, &refs, &[])
    }

    #[test]
    fn a_controller_lower_than_each_other_wins_with_its_weakest_evidence() {
        let w = decide_rows(&[
            row("clf", "rho", Verdict::Lower, 0.01, -0.6),
            row("clf", "pid", Verdict::Lower, 0.002, -1.0),
            row("rho", "pid", Verdict::Lower, 0.003, -1.0),
        ]);
        assert_eq!(w.winner.as_deref(), Some("clf"));
        assert_eq!(w.leaders, ["clf"]);
        assert_eq!((w.p_holm_max, w.cliffs_delta_min), (Some(0.01), Some(0.6)));
        assert!(w.phrase.starts_with("clf: Holm p ≤ 0.01"), "{}", w.phrase);
        assert!(w.phrase.contains("(large)"), "{}", w.phrase);
        // b can win too: a higher than b.
        let w = decide_rows(&[row("clf", "pid", Verdict::Higher, 0.04, 0.3)]);
        assert_eq!(w.winner.as_deref(), Some("pid"));
        assert!(w.phrase.contains("(small)"), "{}", w.phrase);
    }

    #[test]
    fn no_clear_winner_when_the_tests_say_so() {
        let none = decide_rows(&[
            row("clf", "rho", Verdict::NoClearDifference, 0.4, -0.2),
            row("clf", "pid", Verdict::NoClearDifference, 0.2, -0.5),
            row("rho", "pid", Verdict::NoClearDifference, 1.0, 0.0),
        ]);
        assert_eq!(none.winner, None);
        assert_eq!(none.leaders.len(), 3);
        assert_eq!(
            none.phrase,
            "no clear winner (no pair differs: Holm p ≥ 0.2000)"
        );

        let tie = decide_rows(&[
            row("clf", "rho", Verdict::NoClearDifference, 0.4, -0.2),
            row("clf", "pid", Verdict::Lower, 0.01, -1.0),
            row("rho", "pid", Verdict::Lower, 0.01, -1.0),
        ]);
        assert_eq!((tie.winner.as_deref(), tie.p_holm_max), (None, None));
        assert_eq!(tie.leaders, ["clf", "rho"]);
        assert_eq!(
            tie.phrase,
            "no clear winner between clf and rho; pid trails"
        );

        // clf beats rho, rho beats pid, clf and pid undecided: clf leads but does not win.
        let gap = decide_rows(&[
            row("clf", "rho", Verdict::Lower, 0.01, -1.0),
            row("clf", "pid", Verdict::NoClearDifference, 0.3, -0.4),
            row("rho", "pid", Verdict::Lower, 0.01, -1.0),
        ]);
        assert_eq!(
            (gap.winner.as_deref(), gap.leaders.as_slice()),
            (None, &["clf".to_string()][..])
        );
        assert!(gap.phrase.contains("clf leads"), "{}", gap.phrase);

        let lonely = decide_rows(&[]);
        assert_eq!(lonely.phrase, "not compared (too few trials)");
    }

    #[test]
    fn cliffs_delta_words_follow_the_thresholds() {
        assert_eq!(delta_magnitude(0.1), "negligible");
        assert_eq!(delta_magnitude(-0.2), "small");
        assert_eq!(delta_magnitude(0.4), "medium");
        assert_eq!(delta_magnitude(-1.0), "large");
    }
}
