//! Figures: the PNG decodes at the asked size with plotted pixels in the line colours; the SVG
//! carries the panels' text; overlays and bad requests behave.
// Helpers outside #[test] fns are test code too; clippy.toml only exempts the fns.
#![allow(clippy::unwrap_used)]

use hilrig_archive::*;

fn archive(n: u64) -> TrialArchive {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("trial.mcap");
    crate::common::write_trial(&path, n, &RecorderOptions::default());
    read_trial(&path).unwrap()
}

fn decode_png(path: &std::path::Path) -> (u32, u32, Vec<[u8; 3]>) {
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    let pixels = buf[..info.buffer_size()]
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    (info.width, info.height, pixels)
}

#[test]
fn fig8_png_has_the_size_asked_and_the_three_line_colours() {
    let archive = archive(1_500);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("fig8.png");
    render_figure(&archive, FigureKind::Fig8, &path, 900, 1000).unwrap();
    let (w, h, pixels) = decode_png(&path);
    assert_eq!((w, h), (900, 1000));
    let white = pixels.iter().filter(|p| **p == [255, 255, 255]).count();
    let inked = pixels.len() - white;
    assert!(inked > pixels.len() / 50, "only {inked} non-white pixels");
    // The component colours (roll/x blue, pitch/y red, yaw/z green) are drawn in every third
    // of the image, i.e. in each panel.
    for colour in [[0x1f, 0x77, 0xb4], [0xd6, 0x27, 0x28], [0x2c, 0xa0, 0x2c]] {
        for third in 0..3 {
            let rows = (h as usize * third / 3)..(h as usize * (third + 1) / 3);
            let count = rows
                .flat_map(|y| (0..w as usize).map(move |x| y * w as usize + x))
                .filter(|&i| pixels[i] == colour)
                .count();
            assert!(
                count > 50,
                "colour {colour:?} in panel {third}: {count} pixels"
            );
        }
    }
}

#[test]
fn svg_output_names_the_panels_and_stays_small_for_a_long_trial() {
    let archive = archive(20_000);
    let svg = render_svg(
        &[&archive],
        FigureKind::Fig8,
        &FigureOptions::default(),
        800,
        900,
    )
    .unwrap();
    assert!(svg.starts_with("<svg"), "{}", &svg[..40.min(svg.len())]);
    for text in [
        "(a) Euler angles",
        "(b) angular velocities",
        "(c) commanded torques",
        "t-0042",
    ] {
        assert!(svg.contains(text), "missing {text}");
    }
    // 20,000 periods × 9 lines undecimated would be several MB.
    assert!(svg.len() < 1_500_000, "svg is {} bytes", svg.len());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("fig8.svg");
    render_figure(&archive, FigureKind::Fig8, &path, 800, 900).unwrap();
    assert!(
        std::fs::read_to_string(&path)
            .unwrap()
            .contains("(a) Euler angles")
    );
}

#[test]
fn overlay_of_two_trials_draws_more_than_either_alone() {
    let a = archive(1_000);
    let mut b = a.clone();
    b.metadata.trial_id = "t-0043".into();
    for p in &mut b.periods {
        p.truth.euler_deg = p.truth.euler_deg.map(|x| -2.0 * x);
    }
    let dir = tempfile::tempdir().unwrap();
    let inked = |archives: &[&TrialArchive], name: &str| {
        let path = dir.path().join(name);
        let options = FigureOptions {
            window_s: Some((-0.2, 0.6)),
            ..FigureOptions::default()
        };
        render_overlay(archives, FigureKind::Fig8, &options, &path, 700, 800).unwrap();
        let (_, _, pixels) = decode_png(&path);
        pixels.iter().filter(|p| **p != [255, 255, 255]).count()
    };
    let alone = inked(&[&a], "a.png");
    let both = inked(&[&a, &b], "ab.png");
    assert!(both > alone + 500, "overlay {both} vs single {alone}");
    let svg = render_svg(
        &[&a, &b],
        FigureKind::Fig8,
        &FigureOptions::default(),
        700,
        800,
    )
    .unwrap();
    assert!(svg.contains("t-0042 (solid) vs t-0043 (dashed)"));
}

#[test]
fn onset_is_the_disturbance_event() {
    let a = archive(400);
    // crate::common::events() marks the onset at 5.2 s; the disturbance flag also starts at k = 200.
    approx::assert_relative_eq!(onset_s(&a), 5.2, epsilon = 1e-12);
}

#[test]
fn bad_requests_are_errors_not_panics() {
    let a = archive(10);
    let dir = tempfile::tempdir().unwrap();
    let err = render_figure(&a, FigureKind::Fig8, &dir.path().join("x.jpg"), 100, 100);
    assert!(matches!(err, Err(FigureError::UnsupportedFormat { .. })));
    let err = render_figure(&a, FigureKind::Fig8, &dir.path().join("x.png"), 0, 100);
    assert!(matches!(err, Err(FigureError::BadSize { .. })));
    let mut empty = a.clone();
    empty.periods.clear();
    let err = render_figure(
        &empty,
        FigureKind::Fig8,
        &dir.path().join("x.png"),
        100,
        100,
    );
    assert!(matches!(err, Err(FigureError::NoPeriods)));
}
