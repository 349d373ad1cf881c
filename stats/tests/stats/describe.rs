//! The report sentence.

use hilrig_stats::*;

const LABELS: Labels<'static> = Labels {
    a: "clf",
    b: "pid",
    metric: "peak error",
    scenario: "paper-exp1",
    unit: "°",
};

#[test]
fn clear_difference_reads_as_lower_with_all_numbers() {
    let clf = [3.1, 2.7, 4.0, 3.3, 2.9, 3.1, 5.2, 3.8, 2.5, 3.1, 4.4, 3.0];
    let pid = [58.2, 61.0, 55.3, 49.9, 63.4, 57.7, 60.1, 52.8, 59.0];
    let c = compare(&clf, &pid, &BootstrapConfig::with_seed(3)).unwrap();
    assert_eq!(c.cliffs_delta, -1.0);
    let ci = &c.median_difference;
    let text = describe_comparison(&LABELS, &c, 0.0012);
    let expected = format!(
        "clf has a lower peak error than pid in paper-exp1: median difference −55.1°, 95 % CI \
         [−{:.1}°, −{:.1}°], Holm-adjusted p = 0.0012 (Mann–Whitney U), Cliff's δ = −1.00.",
        -ci.lo, -ci.hi
    );
    assert_eq!(text, expected);
    assert_eq!(verdict(&c, 0.0012, ALPHA), Verdict::Lower);
    // Swapped groups: higher.
    let swapped = compare(&pid, &clf, &BootstrapConfig::with_seed(3)).unwrap();
    let labels = Labels {
        a: "pid",
        b: "clf",
        ..LABELS
    };
    let text = describe_comparison(&labels, &swapped, 0.0012);
    assert!(
        text.starts_with(
            "pid has a higher peak error than clf in paper-exp1: median difference 55.1°"
        ),
        "{text}"
    );
}

#[test]
fn adjusted_p_at_or_above_alpha_is_no_clear_difference() {
    let a = [1.0, 2.0, 3.0, 4.0, 5.0];
    let b = [1.5, 2.5, 3.5, 4.5, 9.0];
    let c = compare(&a, &b, &BootstrapConfig::with_seed(1)).unwrap();
    assert!(c.cliffs_delta < 0.0);
    // The decision uses the Holm-adjusted p passed in, not the raw one.
    assert_eq!(verdict(&c, 0.049, ALPHA), Verdict::Lower);
    assert_eq!(verdict(&c, 0.05, ALPHA), Verdict::NoClearDifference);
    let text = describe_comparison(&LABELS, &c, 0.2);
    assert!(
        text.starts_with("clf and pid show no clear difference in peak error in paper-exp1: median difference −0.500°"),
        "{text}"
    );
    assert!(text.contains("Holm-adjusted p = 0.20"), "{text}");
    let tiny = describe_comparison(&LABELS, &c, 1e-7);
    assert!(tiny.contains("Holm-adjusted p < 0.0001"), "{tiny}");
}
