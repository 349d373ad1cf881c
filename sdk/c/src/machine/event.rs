//! What the SDK tells the application, and the protocol's parameters laid out as the C
//! structs of `hilrig.h`.

use protocol::{ClfParams, EstimatorConfig, EstimatorMode, PidParams, RhoForm, VehicleParams};

use crate::types::*;

/// What the SDK tells the application, before it is laid out as `hilrig_event_t`.
#[derive(Clone, Copy)]
pub enum Event {
    Imu(hilrig_imu_t),
    State(hilrig_state_t),
    Arm,
    Disarm,
    EmergencyStop,
    EmergencyStopCleared,
    Reset,
    Failsafe(u16),
    NonFinite,
    SelectController(u8),
    SetClf(hilrig_clf_t),
    SetPid(hilrig_pid_t),
    SetVehicle(hilrig_vehicle_t),
    SetSensorScale(hilrig_sensor_scale_t),
    SetEstimator(hilrig_estimator_t),
    SetFailsafe(u16),
}

impl Event {
    pub fn to_c(self) -> hilrig_event_t {
        use hilrig_event_kind_t::*;
        let none = hilrig_event_data_t {
            imu: hilrig_imu_t {
                seq: 0,
                t_us: 0,
                gyro_counts: [0; 3],
                accel_counts: [0; 3],
                gyro_rad_s: [0.0; 3],
                accel_m_s2: [0.0; 3],
                dt_s: 0.0,
            },
        };
        let (kind, data) = match self {
            Self::Imu(imu) => (HILRIG_EVENT_IMU, hilrig_event_data_t { imu }),
            Self::State(state) => (HILRIG_EVENT_STATE, hilrig_event_data_t { state }),
            Self::Arm => (HILRIG_EVENT_ARM, none),
            Self::Disarm => (HILRIG_EVENT_DISARM, none),
            Self::EmergencyStop => (HILRIG_EVENT_EMERGENCY_STOP, none),
            Self::EmergencyStopCleared => (HILRIG_EVENT_EMERGENCY_STOP_CLEARED, none),
            Self::Reset => (HILRIG_EVENT_RESET, none),
            Self::Failsafe(timeout_ms) => (
                HILRIG_EVENT_FAILSAFE,
                hilrig_event_data_t {
                    failsafe: hilrig_failsafe_t { timeout_ms },
                },
            ),
            Self::NonFinite => (HILRIG_EVENT_NON_FINITE, none),
            Self::SelectController(controller) => (
                HILRIG_EVENT_SELECT_CONTROLLER,
                hilrig_event_data_t { controller },
            ),
            Self::SetClf(clf) => (HILRIG_EVENT_SET_CLF, hilrig_event_data_t { clf }),
            Self::SetPid(pid) => (HILRIG_EVENT_SET_PID, hilrig_event_data_t { pid }),
            Self::SetVehicle(vehicle) => {
                (HILRIG_EVENT_SET_VEHICLE, hilrig_event_data_t { vehicle })
            }
            Self::SetSensorScale(sensor_scale) => (
                HILRIG_EVENT_SET_SENSOR_SCALE,
                hilrig_event_data_t { sensor_scale },
            ),
            Self::SetEstimator(estimator) => (
                HILRIG_EVENT_SET_ESTIMATOR,
                hilrig_event_data_t { estimator },
            ),
            Self::SetFailsafe(timeout_ms) => (
                HILRIG_EVENT_SET_FAILSAFE,
                hilrig_event_data_t {
                    failsafe: hilrig_failsafe_t { timeout_ms },
                },
            ),
        };
        hilrig_event_t { kind, data }
    }
}

fn rho_index(r: RhoForm) -> u8 {
    match r {
        RhoForm::Printed => 0,
        RhoForm::Grouped => 1,
    }
}

fn estimator_index(m: EstimatorMode) -> u8 {
    match m {
        EstimatorMode::Madgwick => HILRIG_ESTIMATOR_IMU,
        EstimatorMode::Truth => HILRIG_ESTIMATOR_TRUTH,
    }
}

/// CLF gains as `hilrig_clf_t`.
pub(super) fn clf(p: &ClfParams) -> hilrig_clf_t {
    hilrig_clf_t {
        alpha: p.alpha,
        beta: p.beta,
        delta: p.delta,
        gamma: p.gamma,
        lambda: p.lambda,
        rho: rho_index(p.rho),
    }
}

/// PID gains as `hilrig_pid_t`.
pub(super) fn pid(p: &PidParams) -> hilrig_pid_t {
    hilrig_pid_t {
        kp1: p.kp1,
        ki1: p.ki1,
        kd1: p.kd1,
        kp2: p.kp2,
        ki2: p.ki2,
    }
}

/// The vehicle as `hilrig_vehicle_t`, with the stop point its PWM law gives.
pub(super) fn vehicle(v: &VehicleParams, pwm_stop: u16) -> hilrig_vehicle_t {
    hilrig_vehicle_t {
        inertia_kg_m2: v.inertia_kg_m2,
        mass_kg: v.mass_kg,
        arm_m: v.arm_m,
        kappa1: v.kappa1,
        kappa2: v.kappa2,
        rpm_min: v.rpm_min,
        rpm_max: v.rpm_max,
        pwm_slope: v.pwm_slope,
        pwm_intercept: v.pwm_intercept,
        pwm_stop,
    }
}

/// The estimator's configuration as `hilrig_estimator_t`.
pub(super) fn estimator(cfg: &EstimatorConfig) -> hilrig_estimator_t {
    hilrig_estimator_t {
        mode: estimator_index(cfg.mode),
        gain: cfg.gain,
    }
}
