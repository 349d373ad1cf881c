//! `GET /api/presets`: what the trial form offers — scenario presets with their schedules, an
//! example of every disturbance event (serialised from the real type, so the page never drifts
//! from the schema), controller parameter schemas with the paper's defaults, and the choices.

use axum::Json;
use axum::extract::State;
use serde::Serialize;
use serde_json::{Value, json};

use plant_model::{Axis, Event, ImuSensor, MotorOffset, Scenario};

use rig_core::config::{Actuators, Choice as _, Estimator, RATE_HZ_RANGE, Rho, Sensors, Timing};

use super::state::Queue;

/// One scalar or 3-vector parameter of a controller.
#[derive(Debug, Serialize)]
pub struct ParamSchema {
    /// Dotted field in the trial configuration (`clf.alpha`).
    pub field: &'static str,
    /// Label (paper notation).
    pub label: &'static str,
    /// What it is.
    pub help: &'static str,
    /// `scalar`, `vec3`, `choice` or `pairs` (`NAME=VALUE, …`, a board controller's own).
    pub shape: &'static str,
    /// The paper's value.
    pub default: Value,
    /// Whether 0 is allowed (otherwise > 0).
    pub allow_zero: bool,
    /// For `choice`.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub options: Vec<&'static str>,
}

/// A controller and its parameters.
#[derive(Debug, Serialize)]
pub struct ControllerSchema {
    /// Name in the configuration.
    pub name: &'static str,
    /// What it is.
    pub label: &'static str,
    /// Parameters it reads.
    pub params: Vec<ParamSchema>,
}

/// An f32 gain as the decimal a person typed (0.26, not 0.25999999046325684).
fn gain(x: f32) -> Value {
    x.to_string()
        .parse::<f64>()
        .map_or(Value::Null, |v| json!(v))
}

fn gains3(v: [f32; 3]) -> Value {
    Value::Array(v.into_iter().map(gain).collect())
}

fn clf_params() -> Vec<ParamSchema> {
    let d = firmware_core::defaults::clf();
    let p = |field, label, help, shape, default: Value, allow_zero| ParamSchema {
        field,
        label,
        help,
        shape,
        default,
        allow_zero,
        options: Vec::new(),
    };
    vec![
        p(
            "clf.alpha",
            "α",
            "eq. (17) gain",
            "scalar",
            gain(d.alpha),
            false,
        ),
        p(
            "clf.beta",
            "β",
            "eq. (17) gain",
            "scalar",
            gain(d.beta),
            false,
        ),
        p(
            "clf.delta",
            "δ",
            "attenuation level of ρ⁻¹",
            "scalar",
            gain(d.delta),
            true,
        ),
        p(
            "clf.gamma",
            "Γ",
            "diag(Γ), eq. (17)",
            "vec3",
            gains3(d.gamma),
            false,
        ),
        p(
            "clf.lambda",
            "Λ",
            "diag(Λ), eq. (20); 0 turns adaptation off",
            "vec3",
            gains3(d.lambda),
            true,
        ),
        ParamSchema {
            options: Rho::names(),
            ..p(
                "clf.rho",
                "ρ⁻¹ form",
                "as printed in the paper, or grouped",
                "choice",
                json!(Rho::default().name()),
                false,
            )
        },
    ]
}

fn pid_params() -> Vec<ParamSchema> {
    let d = firmware_core::defaults::pid();
    let p = |field, label, help, default: [f32; 3]| ParamSchema {
        field,
        label,
        help,
        shape: "vec3",
        default: gains3(default),
        allow_zero: true,
        options: Vec::new(),
    };
    vec![
        p("pid.kp1", "K_P1", "inner (rate) loop P, eq. (25)", d.kp1),
        p("pid.ki1", "K_I1", "inner loop I", d.ki1),
        p("pid.kd1", "K_D1", "inner loop D", d.kd1),
        p("pid.kp2", "K_P2", "outer (angle) loop P", d.kp2),
        p("pid.ki2", "K_I2", "outer loop I", d.ki2),
    ]
}

/// The board's own controller's parameters: free `NAME=VALUE` pairs, checked against what
/// the board announces when the trial starts (protocol version 2), or a flight stack's.
fn board_params() -> ParamSchema {
    ParamSchema {
        field: "params",
        label: "Parameters",
        help: "NAME=VALUE, … On a hilrig board, the names it announces (protocol version 2): \
               unnamed ones get the board's defaults, and a name it lacks is refused with the \
               list it has. On a px4, mavlink or ardupilot board, the stack's own \
               (MC_ROLLRATE_P=0.2, ATC_RAT_RLL_P=0.2)",
        shape: "pairs",
        default: json!(""),
        allow_zero: true,
        options: Vec::new(),
    }
}

/// The controllers the form offers.
pub fn controllers() -> Vec<ControllerSchema> {
    let label = |k: protocol::ControllerKind| match k {
        protocol::ControllerKind::Clf => "CLF robust adaptive (eq. 5–7, 17–20)",
        protocol::ControllerKind::ClfNoAttenuation => "CLF without attenuation (ρ ≡ 0)",
        protocol::ControllerKind::Pid => "cascaded PID (eq. 23, gains eq. 25)",
        protocol::ControllerKind::Board => {
            "the board's own law (a board that offers one: exec:, qemu:ELF, serial)"
        }
    };
    protocol::ControllerKind::ALL
        .iter()
        .map(|&k| ControllerSchema {
            name: k.name(),
            label: label(k),
            params: match k {
                protocol::ControllerKind::Pid => pid_params(),
                // Its gains are the board's own: named as it announces them.
                protocol::ControllerKind::Board => vec![board_params()],
                _ => clf_params(),
            },
        })
        .collect()
}

fn description(name: &str) -> &'static str {
    match name {
        "paper-exp1" => "Experiment 1: ±0.4 % duty on motors 4/2, 100 ms on, 100 ms off, 100 ms on",
        "paper-exp2" => "Experiment 2: ±0.5 % duty on motors 4/2 for 100 ms",
        "const-torque" => "2e-3 N·m about roll for 2 s",
        "random-attitude" => "held at a seed-drawn attitude (≤ 30°) until the onset, then released",
        _ => "",
    }
}

/// One example of every event kind, as the schedule table's templates.
pub fn event_examples() -> Vec<Event> {
    vec![
        Event::TorquePulse {
            start_s: 0.5,
            duration_s: 0.1,
            torque_body_nm: [2e-3, 0.0, 0.0],
        },
        Event::TorqueStep {
            start_s: 0.5,
            torque_body_nm: [1e-3, 0.0, 0.0],
        },
        Event::TorqueConstant {
            start_s: 0.5,
            duration_s: Some(1.0),
            torque_body_nm: [1e-3, 0.0, 0.0],
        },
        Event::TorqueRamp {
            start_s: 0.5,
            duration_s: 0.5,
            torque_body_nm: [1e-3, 0.0, 0.0],
        },
        Event::TorqueSine {
            start_s: 0.5,
            duration_s: Some(1.0),
            amplitude_body_nm: [1e-3, 0.0, 0.0],
            frequency_hz: 2.0,
            phase_rad: 0.0,
        },
        Event::PwmOffset {
            start_s: 0.5,
            duration_s: 0.1,
            offsets: vec![
                MotorOffset {
                    motor: 4,
                    delta_pct: 0.4,
                },
                MotorOffset {
                    motor: 2,
                    delta_pct: -0.4,
                },
            ],
        },
        Event::Turbulence {
            start_s: 0.5,
            duration_s: None,
            rms_torque_body_nm: [5e-4, 5e-4, 2e-4],
            correlation_time_s: 0.2,
        },
        Event::MotorLoss {
            motor: 1,
            start_s: 0.5,
            remaining_thrust_fraction: 0.8,
        },
        Event::GyroBiasStep {
            start_s: 0.5,
            bias_dps: [2.0, 0.0, 0.0],
        },
        Event::NoiseBurst {
            start_s: 0.5,
            duration_s: 0.5,
            gyro_std_dps: 1.0,
            accel_std_mg: 10.0,
        },
        Event::StuckAxis {
            sensor: ImuSensor::Gyro,
            axis: Axis::X,
            start_s: 0.5,
            duration_s: Some(0.2),
        },
    ]
}

/// The whole document; `boards` are the boards a client may name on this rig.
pub fn document(boards: &[String]) -> Value {
    let scenarios: Vec<Value> = plant_model::PRESETS
        .iter()
        .filter_map(|name| {
            let s = Scenario::preset(name).ok()?;
            Some(json!({ "name": name, "description": description(name), "scenario": s }))
        })
        .collect();
    json!({
        "scenarios": scenarios,
        "blank_schedule": Scenario { name: "schedule".into(), ..Scenario::default() },
        "event_examples": event_examples(),
        "controllers": controllers(),
        // The choices and their defaults from their one definition (`rig_core::config`).
        "options": {
            "board": boards,
            "sensors": Sensors::names(),
            "actuators": Actuators::names(),
            "estimator": Estimator::names(),
            "timing": Timing::names(),
        },
        "defaults": {
            "board": "virtual",
            "controller": "clf",
            "scenario": "paper-exp1",
            "seed": 1,
            "rate_hz": 1000.0,
            "sensors": Sensors::default().name(),
            "actuators": Actuators::default().name(),
            "estimator": Estimator::default().name(),
        },
        "rate_hz_range": [RATE_HZ_RANGE.0, RATE_HZ_RANGE.1],
    })
}

/// The handler.
#[utoipa::path(get, path = "/api/presets", tag = "trials",
    responses((status = 200, description = "Scenarios, disturbance kinds with examples, controllers with their parameters, the boards allowed", body = Object)))]
pub async fn presets(State(queue): State<std::sync::Arc<Queue>>) -> Json<Value> {
    // What this rig's operator allows, so the form offers only boards that can fly.
    let boards: Vec<String> = queue
        .allowed_boards
        .entries()
        .iter()
        .map(ToString::to_string)
        .collect();
    Json(document(&boards))
}
