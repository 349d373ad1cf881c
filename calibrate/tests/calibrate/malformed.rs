//! Every malformed log is an error that names the file, the column (and the line) and what was
//! expected; and the header variants real logs come in are all read.

use crate::common::{
    HEADER_AFTER_THRUST, HEADER_BEFORE_THRUST, SMALL_MOTOR, Spec, header, make_log,
};
use hilrig_calibrate::stand::{EscUnit, ThrustUnit, parse_log, parse_log_with, read_log};
use hilrig_calibrate::{CalibrateError, LogError, Options, UserValues, calibrate};

fn good_log() -> String {
    make_log(&Spec::steps(1))
}

/// `good_log()` with line `line` (1-based) passed through `f`.
fn edit_line(line: usize, f: impl Fn(&str) -> String) -> String {
    good_log()
        .lines()
        .enumerate()
        .map(|(i, l)| if i + 1 == line { f(l) } else { l.to_owned() })
        .collect::<Vec<_>>()
        .join("\n")
}

/// Replace cell `col` (0-based) of line `line`.
fn edit_cell(line: usize, col: usize, value: &str) -> String {
    edit_line(line, |l| {
        let mut cells: Vec<&str> = l.split(',').collect();
        cells[col] = value;
        cells.join(",")
    })
}

fn err(text: &str) -> LogError {
    parse_log(text, "bad.csv").expect_err("must not parse")
}

#[test]
fn missing_thrust_column() {
    let text = edit_line(1, |h| h.replace("Thrust (gf)", "Load (gf)"));
    let e = err(&text);
    assert!(
        matches!(
            e,
            LogError::MissingColumn {
                column: "thrust",
                line: 1,
                ..
            }
        ),
        "{e:?}"
    );
    let msg = e.to_string();
    assert!(
        msg.starts_with(
            "bad.csv: line 1: no thrust column; expected a header cell like `Thrust (gf)`"
        ),
        "{msg}"
    );
    assert!(msg.contains("`Load (gf)`"), "lists what is there: {msg}");
}

#[test]
fn missing_esc_and_time_columns() {
    let text = edit_line(1, |h| h.replace("ESC signal (µs)", "Signal (µs)"));
    let msg = err(&text).to_string();
    assert!(
        msg.contains("no ESC signal column")
            && msg.contains("`ESC signal (µs)` (the pulse)")
            && msg.contains("`Throttle (%)` (the throttle)"),
        "{msg}"
    );
    let text = edit_line(1, |h| h.replace("Time (s)", "Clock (s)"));
    assert!(err(&text).to_string().contains("no time column"));
}

#[test]
fn missing_both_speed_columns() {
    let text = edit_line(1, |h| {
        h.replace("Motor Electrical Speed (RPM)", "eRPM (RPM)")
            .replace("Motor Optical Speed (RPM)", "oRPM (RPM)")
    });
    let msg = err(&text).to_string();
    assert!(msg.contains("no rotor speed column"), "{msg}");
    assert!(
        msg.contains("`Motor Optical Speed (RPM)` or `Motor Electrical Speed (RPM)`"),
        "{msg}"
    );
}

#[test]
fn unknown_thrust_unit() {
    let text = edit_line(1, |h| h.replace("Thrust (gf)", "Thrust (mN)"));
    let e = err(&text);
    assert_eq!(
        e.to_string(),
        "bad.csv: line 1, column `Thrust (mN)`: unknown unit `mN`; expected `gf`, `kgf`, `N`, \
         `lbf` or `ozf`"
    );
}

#[test]
fn unknown_units_of_other_columns() {
    let text = edit_line(1, |h| h.replace("Torque (N·m)", "Torque (kN·cm)"));
    let msg = err(&text).to_string();
    assert!(
        msg.contains("column `Torque (kN·cm)`: unknown unit `kN·cm`"),
        "{msg}"
    );
    assert!(msg.contains("`N·m`"), "{msg}");
    let text = edit_line(1, |h| h.replace("ESC signal (µs)", "ESC signal (PWM)"));
    assert_eq!(
        err(&text).to_string(),
        "bad.csv: line 1, column `ESC signal (PWM)`: unit `PWM` for the ESC signal, which is a \
         pulse (`µs`) or a throttle (`%`); give --esc-unit us or --esc-unit percent (`esc_unit`)"
    );
    let text = edit_line(1, |h| h.replace("Thrust (gf)", "Thrust"));
    assert!(err(&text).to_string().contains("unknown unit ``"));
}

#[test]
fn non_number_cell_names_its_line_and_column() {
    let text = edit_cell(5, 1, "15O0"); // a letter O
    let e = err(&text);
    assert_eq!(
        e,
        LogError::NotANumber {
            file: "bad.csv".into(),
            line: 5,
            column: "ESC signal (µs)".into(),
            cell: "15O0".into(),
            expected: "a decimal number such as 1520, -0.0042 or 1.7e-7",
        }
    );
    assert!(
        e.to_string()
            .starts_with("bad.csv: line 5, column `ESC signal (µs)`: `15O0` is not a number"),
        "{e}"
    );
    // Optional columns are checked too, and NaN is no number.
    let text = edit_cell(7, 8, "NaN");
    assert!(
        err(&text)
            .to_string()
            .contains("line 7, column `Torque (N·m)`: `NaN`")
    );
    let text = edit_cell(9, 13, "fast");
    assert!(
        err(&text)
            .to_string()
            .contains("line 9, column `Motor Optical Speed (RPM)`: `fast` is not a number")
    );
}

#[test]
fn empty_required_cell() {
    let text = edit_cell(4, 9, "");
    let e = err(&text);
    assert_eq!(
        e.to_string(),
        "bad.csv: line 4, column `Thrust (gf)`: empty cell; expected a number"
    );
}

#[test]
fn time_running_backwards() {
    let text = edit_cell(6, 0, "1.5");
    let msg = err(&text).to_string();
    assert!(
        msg.starts_with("bad.csv: line 6, column `Time (s)`: 1.5 runs backwards"),
        "{msg}"
    );
}

#[test]
fn too_few_rows() {
    let text: String = good_log()
        .lines()
        .take(3)
        .map(|l| format!("{l}\n"))
        .collect();
    assert_eq!(
        err(&text).to_string(),
        "bad.csv: 2 data row(s); expected at least 3"
    );
    let text = format!("{}\n", header("gf"));
    assert!(matches!(err(&text), LogError::TooFewRows { found: 0, .. }));
}

#[test]
fn empty_file() {
    for text in ["", "\u{feff}", "\n\n  \r\n"] {
        let e = err(text);
        assert_eq!(
            e,
            LogError::Empty {
                file: "bad.csv".into()
            }
        );
        assert!(
            e.to_string()
                .starts_with("bad.csv: the file is empty; expected a header line")
        );
    }
}

#[test]
fn duplicate_column() {
    let text = edit_line(1, |h| h.replace("Vibration (g)", "Thrust (N)"));
    let msg = err(&text).to_string();
    assert!(
        msg.contains("column `Thrust (N)` appears twice (columns 10 and 20)"),
        "{msg}"
    );
}

#[test]
fn unreadable_file() {
    let e = read_log("/nonexistent/dir/log.csv").unwrap_err();
    assert!(matches!(e, LogError::Io { .. }));
    assert!(
        e.to_string()
            .starts_with("/nonexistent/dir/log.csv: cannot read the file"),
        "{e}"
    );
}

#[test]
fn too_few_spinning_points_is_an_error_of_the_fit() {
    // Five rows, three of them stopped.
    let mut text = format!("{}\n", header("gf"));
    for (k, (esc, rpm)) in [
        (1000, 0.0),
        (1000, 0.0),
        (1500, 30_000.0),
        (1000, 0.0),
        (1600, 33_000.0),
    ]
    .iter()
    .enumerate()
    {
        text.push_str(&format!(
            "{},{esc},,,,0,0,1,-0.004,{},7.4,2,0,{rpm},,,,,,,,\n",
            k + 1,
            7.7e-10 * rpm * rpm / 9.806_65e-3
        ));
    }
    let log = parse_log(&text, "few.csv").unwrap();
    let mut options = Options::default();
    options.duty.pwm_period_us = Some(2500.0);
    let e = calibrate(&[log], None, &UserValues::default(), &options).unwrap_err();
    assert!(
        matches!(
            e,
            CalibrateError::TooFewPoints {
                found: 2,
                needed: 3,
                ..
            }
        ),
        "{e:?}"
    );
    let msg = e.to_string();
    assert!(
        msg.starts_with("few.csv: thrust = κ1 w²: 2 usable point(s); needs at least 3"),
        "{msg}"
    );
    assert!(
        msg.contains("3 row(s) rejected, 3 of them with rotor speed 0"),
        "{msg}"
    );
}

#[test]
fn bad_options_are_refused() {
    let log = parse_log(&good_log(), "ok.csv").unwrap();
    let mut options = Options::default();
    options.duty.pwm_period_us = Some(2500.0);
    options.poles = Some(7);
    let e = calibrate(
        std::slice::from_ref(&log),
        None,
        &UserValues::default(),
        &options,
    )
    .unwrap_err();
    assert!(
        e.to_string()
            .starts_with("option `poles` = 7: must be the motor's (even)"),
        "{e}"
    );
    options.poles = None;
    options.duty.pwm_period_us = Some(0.0);
    let e = calibrate(
        std::slice::from_ref(&log),
        None,
        &UserValues::default(),
        &options,
    )
    .unwrap_err();
    assert!(
        e.to_string().starts_with("option `pwm_period_us` = 0"),
        "{e}"
    );
    options.duty.pwm_period_us = Some(2500.0);
    let user = UserValues {
        mass_kg: Some(-0.3),
        arm_length_m: None,
    };
    let e = calibrate(&[log], None, &user, &options).unwrap_err();
    assert_eq!(e.to_string(), "option `mass_kg` = -0.3: must be positive");
}

#[test]
fn header_variants_are_read() {
    // `us` for µs, the Greek mu, `N.m`, columns in another order, extra and missing columns,
    // CRLF line ends, no trailing comma.
    let text = "Thrust (N),Motor Electrical Speed (RPM),Time (s),ESC signal (us),Torque (N.m),Extra (V)\r\n\
                0.2,16000,1,1100,-0.0013,1\r\n\
                0.5,25000,2,1300,-0.0031,1\r\n\
                0.9,33000,3,1500,-0.0054,1\r\n";
    let log = parse_log(text, "v.csv").unwrap();
    assert_eq!(log.thrust_unit, ThrustUnit::N);
    assert!(log.has_torque && !log.has_optical && log.has_electrical);
    assert_eq!(log.samples.len(), 3);
    assert_eq!(log.samples[1].esc, 1300.0);
    assert_eq!(log.samples[2].torque_nm, Some(-0.0054));
    assert_eq!(log.samples[0].line, 2);

    let greek = good_log().replace("ESC signal (µs)", "ESC signal (μs)");
    assert!(parse_log(&greek, "g.csv").is_ok());
    let nm = good_log().replace("Torque (N·m)", "Torque (Nm)");
    assert!(parse_log(&nm, "nm.csv").is_ok());
}

#[test]
fn a_stand_without_torque_gives_no_kappa2() {
    let text: String = good_log()
        .lines()
        .map(|l| {
            let mut cells: Vec<&str> = l.split(',').collect();
            cells.remove(8);
            format!("{}\n", cells.join(","))
        })
        .collect();
    assert!(!text.contains("Torque"));
    let log = parse_log(&text, "1520.csv").unwrap();
    assert!(!log.has_torque);
    let mut options = Options::default();
    options.duty.pwm_period_us = Some(SMALL_MOTOR.period_us);
    let cal = calibrate(&[log], None, &UserValues::default(), &options).unwrap();
    assert!(cal.torque.is_none());
    assert!(cal.profile.kappa2_nm_per_rpm2.is_none());
    assert!(cal.notes.iter().any(|n| n.contains("κ2 was not measured")));
}

#[test]
fn latin1_files_are_read() {
    let text = good_log().replace('\u{feff}', "");
    let bytes: Vec<u8> = text
        .chars()
        .map(|c| u8::try_from(u32::from(c)).expect("Latin-1 only"))
        .collect();
    assert!(bytes.contains(&0xB5) && std::str::from_utf8(&bytes).is_err());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("latin1.csv");
    std::fs::write(&path, &bytes).unwrap();
    let log = read_log(&path).unwrap();
    assert!(log.latin1);
    assert_eq!(log.samples.len(), 20);
    assert_eq!(log.sha256, hilrig_calibrate::stand::sha256_hex(&bytes));
}

#[test]
fn message_only_rows_are_skipped() {
    let width = format!("{HEADER_BEFORE_THRUST}Thrust (gf){HEADER_AFTER_THRUST}")
        .split(',')
        .count();
    let mut cells = vec![""; width];
    cells[width - 2] = "\"Tare done, starting\"";
    let text = edit_line(3, |l| format!("{l}\n{}", cells.join(",")));
    let log = parse_log(&text, "m.csv").unwrap();
    assert_eq!(log.samples.len(), 20);
    assert_eq!(log.samples[2].line, 5);
}

/// `good_log()` with its ESC column a throttle in %: `(pulse − 1000) / 10`.
fn throttle_log(header: &str) -> String {
    good_log()
        .lines()
        .enumerate()
        .map(|(i, l)| {
            let mut cells: Vec<String> = l.split(',').map(str::to_owned).collect();
            cells[1] = if i == 0 {
                header.to_owned()
            } else {
                let pulse: f64 = cells[1].parse().expect("a pulse");
                format!("{}", (pulse - 1000.0) / 10.0)
            };
            cells.join(",")
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// Cell `col` of line `line` of `text` replaced.
fn with_cell(text: &str, line: usize, col: usize, value: &str) -> String {
    text.lines()
        .enumerate()
        .map(|(i, l)| {
            let mut cells: Vec<&str> = l.split(',').collect();
            if i + 1 == line {
                cells[col] = value;
            }
            cells.join(",")
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn throttle_columns_are_read_in_percent() {
    for header in [
        "ESC signal (%)",
        "Throttle (%)",
        "ESC throttle (pct)",
        "ESC (percent)",
    ] {
        let log = parse_log(&throttle_log(header), "pct.csv").expect(header);
        assert_eq!(log.esc_unit, EscUnit::Percent, "{header}");
        assert_eq!(log.esc_header, header);
        assert_eq!(log.samples[1].esc, 10.0, "{header}: 1100 µs is 10 %");
    }
    assert_eq!(
        parse_log(&good_log(), "us.csv").unwrap().esc_unit,
        EscUnit::Us
    );
}

#[test]
fn a_throttle_outside_0_to_100_or_not_a_number_names_its_line_and_column() {
    let text = throttle_log("ESC signal (%)");
    let e = err(&with_cell(&text, 7, 1, "100.5"));
    assert_eq!(
        e.to_string(),
        "bad.csv: line 7, column `ESC signal (%)`: 100.5 % is outside 0–100; a throttle column \
         holds 0 (stop) to 100 (full throttle); if the column holds the pulse, its unit is `µs`"
    );
    let msg = err(&with_cell(&text, 4, 1, "-2")).to_string();
    assert!(
        msg.starts_with("bad.csv: line 4, column `ESC signal (%)`: -2 % is outside 0–100;"),
        "{msg}"
    );
    assert!(!msg.contains("`µs`"), "{msg}");
    for cell in ["NaN", "inf", "50%"] {
        let e = err(&with_cell(&text, 5, 1, cell));
        assert_eq!(
            e.to_string(),
            format!(
                "bad.csv: line 5, column `ESC signal (%)`: `{cell}` is not a number; expected a \
                 throttle in % from 0 to 100, such as 0, 37.5 or 100"
            )
        );
    }
    let e = err(&with_cell(&text, 6, 1, ""));
    assert_eq!(
        e.to_string(),
        "bad.csv: line 6, column `ESC signal (%)`: empty cell; expected a number"
    );
}

#[test]
fn an_esc_unit_the_header_does_not_say_is_refused_naming_the_flag() {
    let text = throttle_log("Throttle");
    let e = err(&text);
    assert_eq!(
        e.to_string(),
        "bad.csv: line 1, column `Throttle`: no unit for the ESC signal, which is a pulse \
         (`µs`) or a throttle (`%`); give --esc-unit us or --esc-unit percent (`esc_unit`)"
    );
    let log = parse_log_with(&text, "pct.csv", Some(EscUnit::Percent)).unwrap();
    assert_eq!(log.esc_unit, EscUnit::Percent);
    // The flag against the header is refused, naming both.
    let e = parse_log_with(&good_log(), "us.csv", Some(EscUnit::Percent)).unwrap_err();
    assert_eq!(
        e.to_string(),
        "us.csv: line 1, column `ESC signal (µs)`: the header names `µs`, but --esc-unit \
         percent (`esc_unit`) was given; drop --esc-unit, or give the unit the column holds"
    );
    // The flag is checked against the values it lets in.
    let e = parse_log_with(
        &good_log().replace("ESC signal (µs)", "ESC signal"),
        "x.csv",
        Some(EscUnit::Percent),
    )
    .unwrap_err();
    assert!(e.to_string().contains("1000 % is outside 0–100"), "{e}");
}

#[test]
fn two_esc_columns_in_different_units_are_refused_unless_one_is_chosen() {
    // The pulse in the `Servo 1 (µs)` slot renamed to a throttle column, in %.
    let text: String = good_log()
        .lines()
        .enumerate()
        .map(|(i, l)| {
            let mut cells: Vec<String> = l.split(',').map(str::to_owned).collect();
            cells[2] = if i == 0 {
                "Throttle (%)".to_owned()
            } else {
                let pulse: f64 = cells[1].parse().unwrap();
                format!("{}", (pulse - 1000.0) / 10.0)
            };
            cells.join(",") + "\n"
        })
        .collect();
    let e = err(&text);
    assert_eq!(
        e.to_string(),
        "bad.csv: line 1: columns `ESC signal (µs)` and `Throttle (%)` both hold the ESC \
         signal, in different units; give --esc-unit us or --esc-unit percent (`esc_unit`) to \
         say which to read"
    );
    let pct = parse_log_with(&text, "two.csv", Some(EscUnit::Percent)).unwrap();
    assert_eq!(
        (pct.esc_header.as_str(), pct.samples[2].esc),
        ("Throttle (%)", 15.0)
    );
    let us = parse_log_with(&text, "two.csv", Some(EscUnit::Us)).unwrap();
    assert_eq!(
        (us.esc_header.as_str(), us.samples[2].esc),
        ("ESC signal (µs)", 1150.0)
    );
}
