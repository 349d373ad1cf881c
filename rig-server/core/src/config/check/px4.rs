//! A px4 board's rules: PX4's sensor rate, motors not torques, its parameters by PX4 name (and
//! the rule for a flight stack's parameter names, which ArduPilot's share).

use std::collections::BTreeMap;

use super::{BoardSpec, Checker, Timing};

/// PX4 SITL's sensor rate (`IMU_INTEG_RATE` 250 Hz in its posix start-up): it answers one
/// `HIL_ACTUATOR_CONTROLS` per `HIL_SENSOR` only when its control loop runs once per sensor
/// sample.
pub(super) const PX4_RATE_HZ: f64 = 250.0;

/// At most this many flight-stack parameters in one trial.
pub(super) const MAX_PARAMS: usize = 200;

/// `rate_hz` of a px4 board: 250 Hz, its default.
pub(super) fn check_rate(c: &mut Checker, rate_hz: Option<f64>) -> f64 {
    let rate = rate_hz.unwrap_or(PX4_RATE_HZ);
    if rate != PX4_RATE_HZ {
        c.bad(
            "rate_hz",
            format!(
                "{rate} Hz: a px4 board runs at PX4's sensor rate, {PX4_RATE_HZ} Hz (its \
                 default here; PX4 answers one HIL_ACTUATOR_CONTROLS per HIL_SENSOR only there)"
            ),
        );
    }
    PX4_RATE_HZ
}

/// A px4 or mavlink board commands motors; a mavlink board (a real board) runs on its own
/// clock.
pub(super) fn check_rules(
    c: &mut Checker,
    board: &BoardSpec,
    timing: Timing,
    ideal_actuators: bool,
) {
    let kind = match board {
        BoardSpec::Px4 { .. } => "px4",
        BoardSpec::Mavlink { .. } => "mavlink",
        _ => return,
    };
    if ideal_actuators {
        c.bad(
            "actuators",
            format!("a {kind} board commands motors, not torques: realistic only"),
        );
    }
    if kind == "mavlink" && timing != Timing::RealTime {
        c.bad(
            "timing",
            "a mavlink board is a board in HITL mode on its own clock: realtime only",
        );
    }
}

/// The trial's `params` as PX4 parameters.
pub(super) fn check_params(
    c: &mut Checker,
    params: &BTreeMap<String, f64>,
) -> Vec<(String, String)> {
    stack_params(c, "PX4", "MC_ROLL_P", params, 0)
}

/// The trial's `params` as a flight stack's parameters (PX4's, ArduPilot's): `NAME = value`,
/// names of A–Z, 0–9 and `_`, at most 16, a letter first (`example` is one), finite values, at
/// most [`MAX_PARAMS`] with the `given` ones from elsewhere.
pub(super) fn stack_params(
    c: &mut Checker,
    stack: &str,
    example: &str,
    params: &BTreeMap<String, f64>,
    given: usize,
) -> Vec<(String, String)> {
    if params.len() + given > MAX_PARAMS {
        c.bad(
            "params",
            format!(
                "{} {stack} parameters; at most {MAX_PARAMS}",
                params.len() + given
            ),
        );
        return Vec::new();
    }
    let mut out = Vec::new();
    for (name, v) in params {
        let field = format!("params.{name}");
        let ok = !name.is_empty()
            && name.len() <= 16
            && name.starts_with(|ch: char| ch.is_ascii_uppercase())
            && name
                .bytes()
                .all(|b| b.is_ascii_uppercase() || b.is_ascii_digit() || b == b'_');
        if !ok {
            let article = a_or_an(stack);
            c.bad(
                &field,
                format!(
                    "{article} {stack} parameter name: 1 to 16 of A-Z, 0-9 and _, starting with a \
                     letter (e.g. {example})"
                ),
            );
        } else if !v.is_finite() {
            c.bad(&field, format!("{v} is not a finite number"));
        } else {
            out.push((name.clone(), v.to_string()));
        }
    }
    out
}

/// The indefinite article before `word` in a message ("an ardupilot board", "a PX4 …").
pub(super) fn a_or_an(word: &str) -> &'static str {
    if word.starts_with(['a', 'e', 'i', 'o', 'u', 'A', 'E', 'I', 'O', 'U']) {
        "an"
    } else {
        "a"
    }
}
