//! The one check of a trial's settings, section by section; each bad value is named by its
//! field (`clf.gamma`, `link_faults.drop_pct`) with what is allowed, all at once.

use std::collections::BTreeMap;

use protocol::{ClfParams, ControllerKind, EstimatorMode, PidParams, RhoForm};

use super::{
    Actuators, BoardSpec, ConfigErrors, Estimator, FieldError, LinkFaults, MAX_EVENTS,
    RATE_HZ_RANGE, Rho, SensorPreset, Sensors, Timing, TrialConfig, TrialSpec,
};

mod px4;
mod stacks;
use stacks::{check_ardupilot_rules, check_betaflight_rules};

struct Checker(Vec<FieldError>);

impl Checker {
    fn bad(&mut self, field: &str, message: impl Into<String>) {
        self.0.push(FieldError {
            field: field.into(),
            message: message.into(),
        });
    }

    fn choice<T: Copy>(
        &mut self,
        field: &str,
        value: Option<&str>,
        default: T,
        options: &[(&str, T)],
    ) -> T {
        let Some(v) = value else { return default };
        if let Some((_, t)) = options.iter().find(|(name, _)| *name == v) {
            return *t;
        }
        let names: Vec<&str> = options.iter().map(|(n, _)| *n).collect();
        self.bad(field, format!("{v:?} is not one of {}", names.join(", ")));
        default
    }

    fn positive3(
        &mut self,
        field: &str,
        v: Option<[f32; 3]>,
        default: [f32; 3],
        allow_zero: bool,
    ) -> [f32; 3] {
        let Some(v) = v else { return default };
        if v.iter()
            .all(|x| x.is_finite() && (*x > 0.0 || (allow_zero && *x == 0.0)))
        {
            v
        } else {
            let what = if allow_zero {
                "finite and ≥ 0"
            } else {
                "finite and > 0"
            };
            self.bad(field, format!("{v:?}: every element must be {what}"));
            default
        }
    }

    fn positive(&mut self, field: &str, v: Option<f32>, default: f32, allow_zero: bool) -> f32 {
        self.positive3(field, v.map(|x| [x; 3]), [default; 3], allow_zero)[0]
    }
}

/// The board section, checked: which board, which controller on it.
struct Flyer {
    board: BoardSpec,
    controller: ControllerKind,
}

/// The plant section, checked.
struct PlantChoice {
    sensors: SensorPreset,
    ideal_actuators: bool,
    estimator: EstimatorMode,
}

/// The timing section, checked.
struct Pacing {
    timing: Timing,
    poll_idle: bool,
}

impl TrialConfig {
    /// Check every field; all errors at once.
    pub fn check(&self) -> Result<TrialSpec, ConfigErrors> {
        let mut c = Checker(Vec::new());
        let Flyer { board, controller } = self.check_board(&mut c);
        let clf = self.check_clf(&mut c);
        let pid = self.check_pid(&mut c);
        let (scenario_name, scenario) = self.check_scenario(&mut c);
        let rate_hz = self.check_rate(&mut c, &board);
        let duration_s = self.check_duration(&mut c, scenario.duration_s);
        let plant = self.check_plant(&mut c);
        let pacing = self.check_timing(&mut c, &board);
        let link_faults = self.check_link_faults(&mut c);
        check_betaflight_rules(&mut c, &board, pacing.timing, plant.ideal_actuators);
        check_ardupilot_rules(&mut c, &board, plant.ideal_actuators);
        px4::check_rules(&mut c, &board, pacing.timing, plant.ideal_actuators);
        let (board, params) = match board {
            BoardSpec::Px4 { bin, frame, .. } => {
                let params = px4::check_params(&mut c, &self.params);
                (BoardSpec::Px4 { bin, params, frame }, BTreeMap::new())
            }
            BoardSpec::Mavlink { address, frame, .. } => {
                let params = px4::check_params(&mut c, &self.params);
                let board = BoardSpec::Mavlink {
                    address,
                    params,
                    frame,
                };
                (board, BTreeMap::new())
            }
            BoardSpec::Ardupilot { bin, frame, .. } => {
                let params = ardupilot_params(&mut c, &self.params, &self.ardupilot_params);
                (BoardSpec::Ardupilot { bin, params, frame }, BTreeMap::new())
            }
            other => {
                if !self.ardupilot_params.is_empty() {
                    c.bad(
                        "ardupilot_params",
                        format!("only for an ardupilot:ARDUCOPTER_SITL board, not {other}"),
                    );
                }
                (other, check_params(&mut c, &self.params, controller))
            }
        };
        let mut board = board;
        let vehicle = self.check_vehicle(&mut c);
        check_frame(&mut c, &mut board, vehicle.as_ref());
        if !c.0.is_empty() {
            return Err(ConfigErrors(c.0));
        }
        Ok(TrialSpec {
            board,
            controller,
            clf,
            pid,
            params,
            scenario_name,
            scenario,
            seed: self.seed.unwrap_or(1),
            rate_hz,
            duration_s,
            sensors: plant.sensors,
            ideal_actuators: plant.ideal_actuators,
            estimator: plant.estimator,
            motor_time_constant_s: self.motor_time_constant_s,
            timing: pacing.timing,
            pin_cpu: self.pin_cpu,
            poll_idle: pacing.poll_idle,
            link_faults,
            vehicle,
        })
    }

    /// `board`, `controller`, `betaflight_cli`: a betaflight board flies its own controller.
    fn check_board(&self, c: &mut Checker) -> Flyer {
        let board = match self.board.as_deref().map(BoardSpec::parse) {
            None => BoardSpec::Virtual,
            Some(Ok(b)) => b,
            Some(Err(e)) => {
                c.bad("board", e);
                BoardSpec::Virtual
            }
        };
        let controllers: Vec<(&str, ControllerKind)> =
            ControllerKind::ALL.iter().map(|k| (k.name(), *k)).collect();
        let stack = match board {
            BoardSpec::Betaflight { .. } => Some(("betaflight", "Betaflight")),
            BoardSpec::Px4 { .. } => Some(("px4", "PX4")),
            BoardSpec::Mavlink { .. } => Some(("mavlink", "PX4")),
            BoardSpec::Ardupilot { .. } => Some(("ardupilot", "ArduPilot")),
            _ => None,
        };
        let default = if stack.is_some() {
            ControllerKind::Board
        } else {
            ControllerKind::Clf
        };
        let controller = c.choice(
            "controller",
            self.controller.as_deref(),
            default,
            &controllers,
        );
        if let Some((kind, stack)) = stack
            && controller != ControllerKind::Board
        {
            let article = px4::a_or_an(kind);
            c.bad(
                "controller",
                format!(
                    "{}: {article} {kind} board flies {stack}'s own controller; use board \
                     (the default for it)",
                    controller.name()
                ),
            );
        }
        let board = check_betaflight_cli(c, board, &self.betaflight_cli);
        Flyer { board, controller }
    }

    /// `clf.*`: the paper's gains where unset.
    fn check_clf(&self, c: &mut Checker) -> ClfParams {
        let d = firmware_core::defaults::clf();
        ClfParams {
            alpha: c.positive("clf.alpha", self.clf.alpha, d.alpha, false),
            beta: c.positive("clf.beta", self.clf.beta, d.beta, false),
            delta: c.positive("clf.delta", self.clf.delta, d.delta, true),
            gamma: c.positive3("clf.gamma", self.clf.gamma, d.gamma, false),
            lambda: c.positive3("clf.lambda", self.clf.lambda, d.lambda, true),
            rho: match self.clf.rho {
                None => d.rho,
                Some(Rho::Printed) => RhoForm::Printed,
                Some(Rho::Grouped) => RhoForm::Grouped,
            },
        }
    }

    /// `pid.*`: eq. 25 where unset.
    fn check_pid(&self, c: &mut Checker) -> PidParams {
        let p = firmware_core::defaults::pid();
        PidParams {
            kp1: c.positive3("pid.kp1", self.pid.kp1, p.kp1, true),
            ki1: c.positive3("pid.ki1", self.pid.ki1, p.ki1, true),
            kd1: c.positive3("pid.kd1", self.pid.kd1, p.kd1, true),
            kp2: c.positive3("pid.kp2", self.pid.kp2, p.kp2, true),
            ki2: c.positive3("pid.ki2", self.pid.ki2, p.ki2, true),
        }
    }

    /// `scenario` or `schedule` (not both): the preset, or a valid schedule of bounded size.
    fn check_scenario(&self, c: &mut Checker) -> (String, plant_model::Scenario) {
        match (&self.scenario, &self.schedule) {
            (Some(_), Some(_)) => {
                c.bad(
                    "schedule",
                    "give either scenario (a preset) or schedule, not both",
                );
                default_scenario()
            }
            (_, Some(s)) if s.events.len() > MAX_EVENTS => {
                let n = s.events.len();
                let message = format!("{n} events; a schedule holds at most {MAX_EVENTS}");
                c.bad("schedule.events", message);
                default_scenario()
            }
            (_, Some(s)) => match s.validate() {
                Ok(()) => ("schedule".to_string(), s.clone()),
                Err(e) => {
                    c.bad("schedule", e.to_string());
                    default_scenario()
                }
            },
            (Some(name), None) => match plant_model::Scenario::preset(name) {
                Ok(s) => (name.clone(), s),
                Err(e) => {
                    c.bad("scenario", e.to_string());
                    default_scenario()
                }
            },
            (None, None) => default_scenario(),
        }
    }

    /// `rate_hz`, within [`RATE_HZ_RANGE`] (a px4 board's: PX4's sensor rate, its default).
    fn check_rate(&self, c: &mut Checker, board: &BoardSpec) -> f64 {
        match board {
            BoardSpec::Px4 { .. } => return px4::check_rate(c, self.rate_hz),
            BoardSpec::Mavlink { .. } if self.rate_hz.is_none() => return px4::PX4_RATE_HZ,
            _ => {}
        }
        let rate_hz = self.rate_hz.unwrap_or(1000.0);
        if !(rate_hz.is_finite() && (RATE_HZ_RANGE.0..=RATE_HZ_RANGE.1).contains(&rate_hz)) {
            let (lo, hi) = RATE_HZ_RANGE;
            c.bad("rate_hz", format!("{rate_hz} is outside {lo}–{hi} Hz"));
        }
        rate_hz
    }

    /// `duration_s`: the scenario's where unset, at most an hour.
    fn check_duration(&self, c: &mut Checker, scenario_s: f64) -> f64 {
        let duration_s = self.duration_s.unwrap_or(scenario_s);
        if !(duration_s.is_finite() && duration_s > 0.0 && duration_s <= 3600.0) {
            let message = format!("{duration_s} s is outside (0, 3600] s");
            c.bad("duration_s", message);
        }
        duration_s
    }

    /// `sensors`, `actuators`, `estimator`, `motor_time_constant_s`.
    fn check_plant(&self, c: &mut Checker) -> PlantChoice {
        let sensors = match self.sensors.unwrap_or_default() {
            Sensors::Ideal => SensorPreset::Ideal,
            Sensors::Realistic => SensorPreset::Realistic,
        };
        let ideal_actuators = self.actuators.unwrap_or_default() == Actuators::Ideal;
        let estimator = match self.estimator.unwrap_or_default() {
            Estimator::Madgwick => EstimatorMode::Madgwick,
            Estimator::Truth => EstimatorMode::Truth,
        };
        if let Some(tau) = self.motor_time_constant_s
            && !(tau.is_finite() && (0.0..=1.0).contains(&tau))
        {
            let message = format!("{tau} s is outside [0, 1] s");
            c.bad("motor_time_constant_s", message);
        }
        PlantChoice {
            sensors,
            ideal_actuators,
            estimator,
        }
    }

    /// `timing` (the board's default where unset), `poll_idle`, `pin_cpu`.
    fn check_timing(&self, c: &mut Checker, board: &BoardSpec) -> Pacing {
        let timing = self.timing.unwrap_or_else(|| board.default_timing());
        // Lockstep gains 2–3× from it; in real time on the CI VM it halves the median round trip
        // but raises missed replies (~0.5 % → ~0.8 %, the host preempting vCPUs that never
        // idle), so there it is the user's call.
        let poll_idle = self
            .poll_idle
            .unwrap_or(timing == Timing::Lockstep && *board != BoardSpec::InProcess);
        if let Some(cpu) = self.pin_cpu {
            let cpus = std::thread::available_parallelism().map_or(1, usize::from);
            if timing != Timing::Lockstep {
                c.bad(
                    "pin_cpu",
                    "only for lockstep trials: in real time the rig's spinning thread would \
                     starve a board on its CPU",
                );
            } else if matches!(board, BoardSpec::Qemu | BoardSpec::QemuElf { .. }) {
                c.bad(
                    "pin_cpu",
                    "not with the qemu board: QEMU's I/O and vCPU threads need a CPU each \
                     (3× slower on one)",
                );
            } else if cpu >= cpus {
                let message = format!(
                    "CPU {cpu} does not exist here: this machine has CPUs 0–{}",
                    cpus - 1
                );
                c.bad("pin_cpu", message);
            }
        }
        Pacing { timing, poll_idle }
    }

    /// `link_faults.*`: percentages and microseconds in range, drop + corrupt ≤ 100 %.
    fn check_link_faults(&self, c: &mut Checker) -> LinkFaults {
        let f = self.link_faults.resolve();
        for (name, v, max) in [
            ("link_faults.drop_pct", f.drop_pct, 100.0),
            ("link_faults.corrupt_pct", f.corrupt_pct, 100.0),
            ("link_faults.delay_us", f.delay_us, 1e6),
            ("link_faults.jitter_us", f.jitter_us, 1e6),
        ] {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                c.bad(name, format!("{v} is outside [0, {max}]"));
            }
        }
        if f.drop_pct + f.corrupt_pct > 100.0 {
            c.bad("link_faults", "drop_pct + corrupt_pct exceeds 100");
        }
        f
    }

    /// `vehicle.*`: the profile's own checks, its fields prefixed.
    fn check_vehicle(&self, c: &mut Checker) -> Option<crate::vehicle::Vehicle> {
        match self.vehicle.as_ref()?.check("vehicle.") {
            Ok(v) => Some(v),
            Err(errs) => {
                c.0.extend(errs);
                None
            }
        }
    }
}

/// An X frame is flown by a board that mixes for one: Betaflight (its bridge sets `QUADX`). The
/// rig's own controllers, on every other board, mix for the paper's '+'.
fn check_frame(c: &mut Checker, board: &mut BoardSpec, vehicle: Option<&crate::vehicle::Vehicle>) {
    let x = vehicle.is_some_and(|v| v.params.frame == plant_model::Frame::X);
    if let BoardSpec::Betaflight { frame, .. }
    | BoardSpec::Px4 { frame, .. }
    | BoardSpec::Mavlink { frame, .. }
    | BoardSpec::Ardupilot { frame, .. } = board
    {
        *frame = vehicle.map_or(plant_model::Frame::Plus, |v| v.params.frame);
    } else if x {
        c.bad(
            "vehicle.frame",
            format!(
                "\"x\" is flown by betaflight, px4 and ardupilot boards only (they mix for it); \
                 the rig's own controllers on {board} mix for the paper's '+' (\"plus\")"
            ),
        );
    }
}

/// An ardupilot board's parameters: the trial's `params` by ArduPilot name, and the lines of
/// `ardupilot_params` (`NAME=VALUE`, the older spelling, still read) before them. A name given
/// in both is an error.
fn ardupilot_params(
    c: &mut Checker,
    params: &BTreeMap<String, f64>,
    lines: &[String],
) -> Vec<(String, String)> {
    if lines.len() > px4::MAX_PARAMS {
        c.bad(
            "ardupilot_params",
            format!("{} parameters; at most {}", lines.len(), px4::MAX_PARAMS),
        );
        return Vec::new();
    }
    let mut out = Vec::new();
    let mut from_lines: BTreeMap<String, usize> = BTreeMap::new();
    for (i, line) in lines.iter().enumerate() {
        let parsed = line.split_once('=').and_then(|(name, value)| {
            let (name, value) = (name.trim(), value.trim());
            ((1..=16).contains(&name.len())
                && name
                    .chars()
                    .all(|ch| ch.is_ascii_uppercase() || ch.is_ascii_digit() || ch == '_')
                && value.parse::<f64>().is_ok_and(f64::is_finite))
            .then(|| (name.to_string(), value.to_string()))
        });
        match parsed {
            Some((name, value)) => {
                from_lines.insert(name.clone(), i);
                out.push((name, value));
            }
            None => c.bad(
                &format!("ardupilot_params[{i}]"),
                format!(
                    "{:?}: NAME=VALUE, a name of 1 to 16 upper-case letters, digits and _ and a \
                     finite number",
                    clip(line)
                ),
            ),
        }
    }
    for name in params.keys() {
        if let Some(i) = from_lines.get(name) {
            c.bad(
                &format!("params.{name}"),
                format!("also set by ardupilot_params[{i}]; give it once, in params"),
            );
        }
    }
    out.extend(px4::stack_params(
        c,
        "ArduPilot",
        "ATC_RAT_RLL_P",
        params,
        lines.len(),
    ));
    out
}

/// At most 40 characters of `s`, for quoting it back.
fn clip(s: &str) -> String {
    if s.chars().count() <= 40 {
        s.to_string()
    } else {
        s.chars().take(37).chain("...".chars()).collect()
    }
}

/// Longest Betaflight CLI line, and most lines, a trial may give.
const BETAFLIGHT_CLI_MAX: (usize, usize) = (200, 200);

/// A `betaflight:` board with the trial's CLI lines; lines for any other board are an error.
fn check_betaflight_cli(c: &mut Checker, board: BoardSpec, lines: &[String]) -> BoardSpec {
    match board {
        BoardSpec::Betaflight { elf, frame, .. } => {
            if lines.len() > BETAFLIGHT_CLI_MAX.1 {
                c.bad(
                    "betaflight_cli",
                    format!("{} lines; at most {}", lines.len(), BETAFLIGHT_CLI_MAX.1),
                );
            }
            for (i, line) in lines.iter().enumerate() {
                let field = format!("betaflight_cli[{i}]");
                let word = line.split_whitespace().next().unwrap_or("");
                if line.trim().is_empty() {
                    c.bad(&field, "an empty line");
                } else if line.len() > BETAFLIGHT_CLI_MAX.0 || line.contains(['\n', '\r', '\0']) {
                    c.bad(
                        &field,
                        format!(
                            "one Betaflight CLI command of at most {} characters, without \
                             line breaks",
                            BETAFLIGHT_CLI_MAX.0
                        ),
                    );
                } else if ["save", "exit", "defaults", "bl", "dfu", "msc"]
                    .contains(&word.to_ascii_lowercase().as_str())
                {
                    c.bad(
                        &field,
                        format!(
                            "{word:?} is the rig's to give (it saves last); allowed: set, \
                                 mixer, aux, rateprofile, profile, feature, map and the like"
                        ),
                    );
                }
            }
            BoardSpec::Betaflight {
                elf,
                cli: lines.to_vec(),
                frame,
            }
        }
        other => {
            if !lines.is_empty() {
                c.bad(
                    "betaflight_cli",
                    format!("only for a betaflight:SITL_ELF board, not {other}"),
                );
            }
            other
        }
    }
}

/// Names and values of a board controller's parameters; their ranges are the board's, checked
/// when it has announced them.
fn check_params(
    c: &mut Checker,
    params: &BTreeMap<String, f64>,
    controller: ControllerKind,
) -> BTreeMap<String, f32> {
    let mut out = BTreeMap::new();
    if params.is_empty() {
        return out;
    }
    if controller != ControllerKind::Board {
        c.bad(
            "params",
            format!(
                "parameters are for the board's own controller (controller = \"board\"), not \
                 {}: its gains are set in [clf] and [pid]",
                controller.name()
            ),
        );
        return out;
    }
    if params.len() > usize::from(u8::MAX) {
        c.bad(
            "params",
            format!("{} parameters; a board announces at most 255", params.len()),
        );
        return out;
    }
    for (name, v) in params {
        let field = format!("params.{name}");
        let name_ok = !name.is_empty()
            && name.len() <= protocol::NAME_MAX
            && name
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-' || b == b'.');
        if !name_ok {
            c.bad(
                &field,
                format!(
                    "a parameter name is 1–{} letters, digits, '_', '-' or '.'",
                    protocol::NAME_MAX
                ),
            );
        } else if !(v.is_finite() && v.abs() <= f64::from(f32::MAX)) {
            c.bad(&field, format!("{v} is not a finite 32-bit float"));
        } else {
            out.insert(name.clone(), *v as f32);
        }
    }
    out
}

fn default_scenario() -> (String, plant_model::Scenario) {
    let name = "paper-exp1";
    match plant_model::Scenario::preset(name) {
        Ok(s) => (name.into(), s),
        Err(_) => (name.into(), plant_model::Scenario::default()),
    }
}
