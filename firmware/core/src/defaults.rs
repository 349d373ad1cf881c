//! What a board boots with: the paper's values (Table 1, eq. 22, eq. 25, Experiment 1).
//!
//! The rig's trial configuration starts from these, so they are public and `const`.

use protocol::{
    ClfParams, ControllerKind, EstimatorConfig, EstimatorMode, PidParams, RhoForm, SensorScale,
    VehicleParams,
};

/// Standard gravity as the paper uses it (hover 12 230.2 rpm needs g = 9.81), m/s².
pub const GRAVITY_M_S2: f32 = 9.81;

/// Link timeout after which an armed board disarms, ms.
pub const FAILSAFE_TIMEOUT_MS: u16 = 50;

/// The controller a board boots with.
pub const CONTROLLER: ControllerKind = ControllerKind::Clf;

/// Experiment 1's CLF controller: δ = 0.12, α = β = 0.26, Γ = diag(30, 30, 50), Λ = 0.5·I
/// (eq. 17–20), ρ⁻¹ as printed.
pub const fn clf() -> ClfParams {
    ClfParams {
        alpha: 0.26,
        beta: 0.26,
        delta: 0.12,
        gamma: [30.0, 30.0, 50.0],
        lambda: [0.5, 0.5, 0.5],
        rho: RhoForm::Printed,
    }
}

/// eq. (25) in SI units, the second "K_I1" of each axis read as K_I2 (docs/controller.md §12).
pub const fn pid() -> PidParams {
    PidParams {
        kp1: [1e-3, 1e-3, 1.5e-3],
        ki1: [3e-5, 3e-5, 4e-5],
        kd1: [1e-7, 1e-7, 1e-7],
        kp2: [2.0, 2.0, 2.0],
        ki2: [1e-3, 1e-3, 1e-3],
    }
}

/// Table 1 of the paper, rotor limits 0–20 000 rpm, and the PWM law of eq. 22 read as % duty.
pub const fn vehicle() -> VehicleParams {
    VehicleParams {
        inertia_kg_m2: [1.04e-3, 9.75e-4, 1.60e-3],
        mass_kg: 0.308,
        arm_m: 0.115,
        kappa1: 5.05e-9,
        kappa2: 4.70e-11,
        rpm_min: 0.0,
        rpm_max: 20_000.0,
        pwm_slope: 0.001008,
        pwm_intercept: 5.004,
    }
}

/// ±2000 °/s and ±16 g at ±32768 counts.
pub const fn sensor_scale() -> SensorScale {
    SensorScale {
        gyro_dps: 2000,
        accel_g: 16,
    }
}

/// Madgwick with β = 0.1 rad/s: corrects a tilt error at about 6 °/s and tolerates a gyro bias
/// of that order, while a 1 m/s² transient acceleration moves the estimate by well under 1°
/// in the tens of milliseconds it lasts.
pub const fn estimator() -> EstimatorConfig {
    EstimatorConfig {
        mode: EstimatorMode::Madgwick,
        gain: 0.1,
    }
}
