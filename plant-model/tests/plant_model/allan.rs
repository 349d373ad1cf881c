//! The IMU's white noise has the configured density, measured by the Allan deviation.

use approx::assert_relative_eq;
use plant_model::{
    ActuatorInput, ActuatorModel, Plant, PlantConfig, STANDARD_GRAVITY_M_S2, Scenario, SensorParams,
};

/// Non-overlapping Allan variance of `x` for clusters of `m` samples.
fn allan_variance(x: &[f64], m: usize) -> f64 {
    let means: Vec<f64> = x
        .chunks_exact(m)
        .map(|c| c.iter().sum::<f64>() / m as f64)
        .collect();
    let diffs: Vec<f64> = means.windows(2).map(|w| (w[1] - w[0]).powi(2)).collect();
    0.5 * diffs.iter().sum::<f64>() / diffs.len() as f64
}

#[test]
fn measured_noise_matches_the_configured_density() {
    // Small full scales so quantisation is far below the noise; no bias walk, so the Allan
    // deviation is N/√τ at every τ.
    let sensors = SensorParams {
        gyro_full_scale_dps: 250.0,
        accel_full_scale_g: 2.0,
        gyro_bias_walk_dps_per_sqrt_s: 0.0,
        accel_bias_walk_mg_per_sqrt_s: 0.0,
        ..SensorParams::realistic()
    };
    let scenario = Scenario {
        duration_s: 100.0,
        hold_until_s: 100.0,
        ..Scenario::default()
    };
    let config = PlantConfig {
        sensors,
        scenario,
        actuator_model: ActuatorModel::Ideal,
        ..PlantConfig::default()
    };
    let mut plant = Plant::new(config, 2024).unwrap();
    let dt = 1e-3;
    let n = 100_000;
    let mut gyro_x = Vec::with_capacity(n);
    let mut accel_z = Vec::with_capacity(n);
    for _ in 0..n {
        let s = plant.sample_imu();
        gyro_x.push(s.gyro_rad_s[0]);
        accel_z.push(s.accel_m_s2[2]);
        plant.step(ActuatorInput::Torque([0.0; 3]), dt);
    }
    let gyro_density = (2.8e-3f64).to_radians(); // rad/s/√Hz
    let accel_density = 70e-6 * STANDARD_GRAVITY_M_S2; // m/s²/√Hz
    for m in [1, 10, 100] {
        let tau = m as f64 * dt;
        // With n/m clusters the Allan variance is known to about sqrt(2/(n/m)): ≤ 4.5 % at m = 100.
        assert_relative_eq!(
            allan_variance(&gyro_x, m).sqrt(),
            gyro_density / tau.sqrt(),
            max_relative = 0.06
        );
        assert_relative_eq!(
            allan_variance(&accel_z, m).sqrt(),
            accel_density / tau.sqrt(),
            max_relative = 0.06
        );
    }
    // The mean carries the configured bias and scale error: level, accel z reads (1 + 0.002) g + 15 mg.
    let g = plant.config().vehicle.gravity_m_s2;
    let mean_z = accel_z.iter().sum::<f64>() / n as f64;
    assert_relative_eq!(
        mean_z,
        1.002 * g + 15e-3 * STANDARD_GRAVITY_M_S2,
        epsilon = 1e-4
    );
    let mean_x = gyro_x.iter().sum::<f64>() / n as f64;
    assert_relative_eq!(mean_x, 0.3f64.to_radians(), epsilon = 1e-5);
}
