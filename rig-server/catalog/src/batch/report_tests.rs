use super::*;
use rig_core::config::TrialConfig;

fn plan() -> Plan {
    Plan::from_toml(
        r#"
name = "t"
seeds = 6
[[controllers]]
controller = "clf"
[[controllers]]
controller = "pid"
[[scenarios]]
scenario = "paper-exp1"
"#,
    )
    .unwrap()
}

fn status(total: u64) -> BatchStatus {
    super::super::store::summarize_status("b1", "t".into(), "in-process".into(), 0, total, &[], 0)
}

/// clf's peak error is seed + 1°, pid's seed + 50°; pid crashes at seed 6; one aborted clf attempt.
fn attempts() -> Vec<BatchTrial> {
    let spec = TrialConfig::default().check().unwrap();
    let mut out = Vec::new();
    for seed in 1..=6u64 {
        for (ci, c) in ["clf", "pid"].into_iter().enumerate() {
            let slot = ((seed - 1) * 2) as u32 + ci as u32;
            let mut r = TrialReport::empty(&spec);
            r.peak_error_deg = seed as f64 + if c == "pid" { 50.0 } else { 1.0 };
            r.settle_time_s = (c == "clf").then_some(0.1 * seed as f64);
            r.peak_error_est_deg = Some(r.peak_error_deg / 2.0);
            r.rms_error_est_deg = Some(0.3 * seed as f64);
            r.settle_time_est_s = r.settle_time_s;
            let crashed = c == "pid" && seed == 6;
            let t = BatchTrial {
                trial_id: format!("t{slot}"),
                slot,
                attempt: 1,
                controller: c.into(),
                scenario: "paper-exp1".into(),
                seed,
                repeat: 0,
                status: Some(if crashed {
                    CatalogStatus::Crashed
                } else {
                    CatalogStatus::Completed
                }),
                abort_reason: None,
                report: Some(r.clone()),
                started_ms: Some(0),
                finished_ms: Some(1),
                worker: None,
            };
            if c == "clf" && seed == 2 {
                let mut aborted = t.clone();
                aborted.trial_id = format!("t{slot}-first");
                aborted.status = Some(CatalogStatus::Aborted);
                aborted.report = Some(TrialReport {
                    peak_error_deg: 1e6,
                    ..r
                });
                out.push(aborted);
            }
            out.push(t);
        }
    }
    out
}

#[test]
fn groups_and_comparisons_follow_the_plan() {
    let r = build(&plan(), status(12), &attempts(), &|id| {
        Some(format!("../trials/{id}.mcap"))
    });
    assert_eq!(r.groups.len(), 2);
    let clf = &r.groups[0];
    assert_eq!((clf.controller.as_str(), clf.trials), ("clf", 6));
    let peak = &clf.metrics[0];
    assert_eq!(
        peak.values,
        [2.0, 3.0, 4.0, 5.0, 6.0, 7.0],
        "the aborted attempt is not a result"
    );
    let s = peak.summary.as_ref().unwrap();
    assert_eq!((s.n, s.mean, s.median), (6, 4.5, 4.5));
    let pid = &r.groups[1];
    let crash = pid.crash_rate.as_ref().unwrap();
    assert_eq!((crash.failures, crash.trials), (1, 6));
    assert!(pid.metrics[1].summary.is_none(), "pid never settled");

    assert_eq!(r.comparisons.len(), METRICS.len());
    let c = &r.comparisons[0];
    assert_eq!(
        (c.a.as_str(), c.b.as_str(), c.metric),
        ("clf", "pid", "peak_error_deg")
    );
    let cmp = c.comparison.as_ref().unwrap();
    assert_eq!(cmp.cliffs_delta, -1.0);
    assert_eq!(cmp.median_difference.estimate, 4.5 - 53.5);
    assert_eq!(c.verdict, Some(Verdict::Lower));
    assert!(
        c.sentence
            .starts_with("clf has a lower peak error than pid in paper-exp1"),
        "{}",
        c.sentence
    );
    let settle = &r.comparisons[1];
    assert!(
        settle.comparison.is_none() && settle.sentence.contains("not compared"),
        "{}",
        settle.sentence
    );

    // Holm over every comparison that was made: p_holm ≥ p, and the smallest is m·p.
    let made: Vec<&ComparisonRow> = r
        .comparisons
        .iter()
        .filter(|c| c.comparison.is_some())
        .collect();
    let m = made.len() as f64;
    let min_p = made
        .iter()
        .map(|c| c.comparison.as_ref().unwrap().mann_whitney.p_two_sided)
        .fold(f64::INFINITY, f64::min);
    let min_holm = made
        .iter()
        .map(|c| c.p_holm.unwrap())
        .fold(f64::INFINITY, f64::min);
    assert!(
        (min_holm - (m * min_p).min(1.0)).abs() < 1e-12,
        "{min_holm} vs {m}·{min_p}"
    );

    assert_eq!(r.trials.len(), 13);
    assert_eq!(r.trials[0].mcap.as_deref(), Some("../trials/t0.mcap"));
    assert_eq!(r.trials[0].mcap_api, "/api/trials/t0/mcap");
}

#[test]
fn the_summary_names_the_winner_per_metric_from_the_verdicts() {
    let r = build(&plan(), status(12), &attempts(), &|_| None);
    assert_eq!(r.winners.len(), METRICS.len());
    let peak = &r.winners[0];
    assert_eq!(
        (peak.metric, peak.winner.as_deref()),
        ("peak_error_deg", Some("clf"))
    );
    assert_eq!(peak.p_holm_max, r.comparisons[0].p_holm);
    assert_eq!(peak.cliffs_delta_min, Some(1.0));
    let settle = &r.winners[1];
    assert_eq!(settle.winner, None, "pid never settled: not compared");
    for (w, c) in r.winners.iter().zip(&r.comparisons) {
        assert_eq!(w.metric, c.metric);
        let decided = matches!(c.verdict, Some(Verdict::Lower | Verdict::Higher));
        assert_eq!(w.winner.is_some(), decided, "{w:?} against {:?}", c.verdict);
    }
    let json = serde_json::to_value(&r).unwrap();
    assert_eq!(json["winners"][0]["winner"], "clf");
}

#[test]
fn the_report_is_reproducible_and_seeds_differ_per_summary() {
    let a = serde_json::to_string(&build(&plan(), status(12), &attempts(), &|_| None)).unwrap();
    let b = serde_json::to_string(&build(&plan(), status(12), &attempts(), &|_| None)).unwrap();
    assert_eq!(a, b);
    let r = build(&plan(), status(12), &attempts(), &|_| None);
    let seeds: std::collections::BTreeSet<u64> = r
        .groups
        .iter()
        .flat_map(|g| {
            g.metrics
                .iter()
                .filter_map(|m| m.summary.as_ref().map(|s| s.mean_ci.seed))
        })
        .collect();
    assert_eq!(
        seeds.len(),
        16,
        "2 groups × 9 metrics, minus pid's two settle times"
    );
    let mut other = plan();
    other.batch_seed = 2;
    let c = build(&other, status(12), &attempts(), &|_| None);
    assert_ne!(
        c.groups[0].metrics[0]
            .summary
            .as_ref()
            .unwrap()
            .mean_ci
            .seed,
        r.groups[0].metrics[0]
            .summary
            .as_ref()
            .unwrap()
            .mean_ci
            .seed
    );
}

#[test]
fn derived_seeds_are_fnv1a_and_separate_the_parts() {
    // FNV-1a 64 test vectors (Fowler–Noll–Vo reference test suite).
    assert_eq!(fnv1a(FNV_OFFSET, b"a"), 0xaf63_dc4c_8601_ec8c);
    assert_eq!(fnv1a(FNV_OFFSET, b"foobar"), 0x8594_4171_f739_67e8);
    let mut by_hand = fnv1a(FNV_OFFSET, &7u64.to_le_bytes());
    by_hand = fnv1a(by_hand, b"\0clf");
    assert_eq!(derived_seed(7, &["clf"]), by_hand);
    assert_ne!(derived_seed(1, &["a", "bc"]), derived_seed(1, &["ab", "c"]));
    assert_ne!(derived_seed(1, &["a"]), derived_seed(2, &["a"]));
}

#[test]
fn html_and_csv_carry_every_group() {
    let r = build(&plan(), status(12), &attempts(), &|id| {
        Some(format!("../trials/{id}.mcap"))
    });
    let html = super::super::html::render(&r);
    assert!(html.contains("href='../trials/t0.mcap'"));
    // One figure per metric, its caption inside it; each drawn with both controllers and
    // without each of them.
    assert_eq!(html.matches("<figure>").count(), METRICS.len());
    assert_eq!(html.matches("<figcaption>").count(), METRICS.len());
    // (pid never settled: without clf, its settle-time panels have no values to plot.)
    assert_eq!(
        html.matches("<svg").count() + html.matches("<p class=muted>no values</p>").count(),
        METRICS.len() * 3
    );
    assert_eq!(html.matches("<p class=muted>no values</p>").count(), 2);
    assert_eq!(html.matches("class='v v-x1'").count(), METRICS.len());
    assert!(html.contains("id=plots-x1> all but pid"));
    assert!(html.contains(&super::super::html::esc(&r.comparisons[0].sentence)));
    // The summary names the winner of the peak error; the comparisons are one sortable table
    // with a row per comparison, whose verdict names the lower controller.
    let summary =
        &html[html.find("<section id=summary>").unwrap()..html.find("</section>").unwrap()];
    assert!(
        summary.contains("<td class='l win'><strong>clf</strong>"),
        "{summary}"
    );
    assert!(
        summary.contains("not compared (too few trials)") || summary.contains("no clear winner")
    );
    let table = &html[html.find("<table class='sortable comparisons'>").unwrap()..];
    let table = &table[..table.find("</table>").unwrap()];
    assert_eq!(table.matches("<tr>").count(), 1 + r.comparisons.len());
    assert!(table.contains("<td class='l verdict lower'>clf lower</td>"));
    assert!(
        html.contains("<script>") && !html.contains("<script src"),
        "the script is inline"
    );
    let csv = super::super::csv::render(&r);
    assert!(
        csv.contains("summary,paper-exp1,peak_error_deg,clf,,,,mean,4.5\n"),
        "{csv}"
    );
    assert!(csv.contains("crash_rate,paper-exp1,,pid,,,,failures,1\n"));
    assert!(csv.contains("comparison,paper-exp1,peak_error_deg,clf,pid,,,median_difference,-49\n"));
}

/// 40 seeds of clf flown by two workers, alternately; `bias` is added to w1's peak error.
fn fleet_attempts(bias: f64) -> (Plan, Vec<BatchTrial>) {
    let spec = TrialConfig::default().check().unwrap();
    let mut plan = plan();
    plan.seeds = crate::batch::Seeds::Count(40);
    plan.controllers.truncate(1);
    let out = (1..=40u64)
        .map(|seed| {
            let worker = if seed % 2 == 0 { "w0" } else { "w1" };
            let mut r = TrialReport::empty(&spec);
            // The same spread of values for both workers, w1's shifted by `bias`.
            r.peak_error_deg = ((seed - 1) / 2) as f64 + if worker == "w1" { bias } else { 0.0 };
            BatchTrial {
                trial_id: format!("t{seed}"),
                slot: seed as u32 - 1,
                attempt: 1,
                controller: "clf".into(),
                scenario: "paper-exp1".into(),
                seed,
                repeat: 0,
                status: Some(CatalogStatus::Completed),
                abort_reason: None,
                report: Some(r),
                started_ms: Some(0),
                finished_ms: Some(1),
                worker: Some(worker.into()),
            }
        })
        .collect();
    (plan, out)
}

#[test]
fn a_fleet_report_counts_each_worker_and_finds_a_biased_one() {
    let (plan, fair) = fleet_attempts(0.0);
    let r = build(&plan, status(40), &fair, &|_| None);
    assert_eq!(r.workers.len(), 2);
    assert_eq!(
        (r.workers[0].worker.as_str(), r.workers[0].completed),
        ("w0", 20)
    );
    let peak = |r: &BatchReport| {
        r.worker_effects
            .iter()
            .find(|e| e.metric == "peak_error_deg")
            .cloned()
            .unwrap()
    };
    let e = peak(&r);
    assert_eq!(e.workers, 2);
    assert!(e.p_holm > 0.5, "identical rigs: {}", e.sentence);
    assert!(e.sentence.contains("no difference"), "{}", e.sentence);
    // One rig reads 15° high: the report says the worker matters.
    let (plan, biased) = fleet_attempts(15.0);
    let e = peak(&build(&plan, status(40), &biased, &|_| None));
    assert!(e.p_holm < 0.05, "{}", e.sentence);
    assert!(
        e.sentence.contains("differs between the rigs"),
        "{}",
        e.sentence
    );
    // A single rig's report has neither section.
    let local = build(
        &super::super::plan::Plan::paper(2),
        status(0),
        &attempts(),
        &|_| None,
    );
    assert!(local.workers.is_empty() && local.worker_effects.is_empty());
}
