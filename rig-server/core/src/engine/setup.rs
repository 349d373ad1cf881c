//! Before the first period: what the board is told about the vehicle, its sensors, estimator
//! and controller, and the parameters of a board's own controller.

use plant_model::Plant;
use protocol::{Command, ControllerKind, EstimatorConfig};

use super::{ACK_TIMEOUT, BoardController, BoardParam};
use crate::config::TrialSpec;
use crate::session::{Session, SessionError};

/// The vehicle as the board should model it: the plant's own parameters, i.e. a board whose
/// calibration is right. (A mis-calibrated board is a trial of its own: change the plant.)
pub fn board_vehicle(c: &plant_model::PlantConfig) -> protocol::VehicleParams {
    let v = &c.vehicle;
    protocol::VehicleParams {
        inertia_kg_m2: v.inertia_diag_kg_m2.map(|x| x as f32),
        mass_kg: v.mass_kg as f32,
        arm_m: v.arm_length_m as f32,
        kappa1: v.kappa1_n_per_rpm2 as f32,
        kappa2: v.kappa2_nm_per_rpm2 as f32,
        rpm_min: c.motors.rpm_min as f32,
        rpm_max: c.motors.rpm_max as f32,
        pwm_slope: c.pwm_law.slope as f32,
        pwm_intercept: c.pwm_law.intercept as f32,
    }
}

/// Configure the board for `spec`. Its own emergency-stop latch is left as it is: only the
/// operator's release clears it, so a board latched by an e-stop refuses to arm and the trial
/// says why.
pub(super) fn configure(
    session: &mut Session<'_>,
    spec: &TrialSpec,
    plant: &Plant,
) -> Result<(), SessionError> {
    let s = &plant.config().sensors;
    let sensors = (
        s.gyro_full_scale_dps.round() as u16,
        s.accel_full_scale_g.round() as u8,
    );
    let cmds = [
        Command::Disarm,
        Command::SetVehicle(board_vehicle(plant.config())),
        Command::SetSensorScale(protocol::SensorScale {
            gyro_dps: sensors.0,
            accel_g: sensors.1,
        }),
        Command::SetEstimator(EstimatorConfig {
            mode: spec.estimator,
            gain: firmware_core::defaults::estimator().gain,
        }),
        Command::SetClf(spec.clf),
        Command::SetPid(spec.pid),
        Command::SelectController(spec.controller),
        Command::Reset,
    ];
    for c in cmds {
        session.command(c, ACK_TIMEOUT)?;
    }
    Ok(())
}

/// Why the board's own controller's parameters could not be set.
#[derive(Debug, thiserror::Error)]
pub(super) enum ParamsError {
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error(
        "the board speaks protocol version {0}, which cannot set its controller's parameters \
         (params need version 2); fly it without params"
    )]
    TooOld(u8),
    #[error("params.{name}: {message}")]
    Field { name: String, message: String },
}

/// Protocol version 2, `--controller board`: ask the board for its controller and parameters,
/// set each to the trial's value or the announced default (so a trial never inherits the last
/// one's), and read back what was set.
pub(super) fn set_board_params(
    session: &mut Session<'_>,
    spec: &TrialSpec,
) -> Result<Option<BoardController>, ParamsError> {
    if spec.controller != ControllerKind::Board {
        return Ok(None);
    }
    if session.version < 2 {
        return match spec.params.is_empty() {
            true => Ok(None),
            false => Err(ParamsError::TooOld(session.version)),
        };
    }
    let (info, announced) = crate::session::describe_board_controller(session, ACK_TIMEOUT)?;
    let described: Vec<BoardParam> = announced.iter().map(BoardParam::from_info).collect();
    let list = || {
        if described.is_empty() {
            "it announces none".to_string()
        } else {
            let all: Vec<String> = described.iter().map(BoardParam::describe).collect();
            format!("it has {}", all.join(", "))
        }
    };
    for name in spec.params.keys() {
        if !described.iter().any(|p| &p.name == name) {
            return Err(ParamsError::Field {
                name: name.clone(),
                message: format!(
                    "the board's controller {} has no such parameter; {}",
                    info.name,
                    list()
                ),
            });
        }
    }
    let mut params = Vec::with_capacity(described.len());
    for (p, wire) in described.iter().zip(&announced) {
        let value = spec.params.get(&p.name).copied().unwrap_or(p.default);
        if !(value.is_finite() && p.min <= value && value <= p.max) {
            return Err(ParamsError::Field {
                name: p.name.clone(),
                message: format!("{value} is outside the board's range for {}", p.describe()),
            });
        }
        session.command(
            Command::SetParam {
                index: wire.index,
                value,
            },
            ACK_TIMEOUT,
        )?;
        params.push(BoardParam { value, ..p.clone() });
    }
    Ok(Some(BoardController {
        name: info.name.to_string(),
        params,
    }))
}
