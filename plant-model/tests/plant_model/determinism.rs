//! Seeds: identical seeds give identical trials; streams do not leak into each other.

use plant_model::{
    ActuatorInput, Event, ImuSample, Plant, PlantConfig, Scenario, SensorParams, Truth,
};

fn turbulent(hold_until_s: f64, with_turbulence: bool) -> PlantConfig {
    let mut events = vec![Event::PwmOffset {
        start_s: 0.1,
        duration_s: 0.1,
        offsets: vec![plant_model::MotorOffset {
            motor: 1,
            delta_pct: 0.3,
        }],
    }];
    if with_turbulence {
        events.push(Event::Turbulence {
            start_s: 0.0,
            duration_s: None,
            rms_torque_body_nm: [2e-3, 2e-3, 5e-4],
            correlation_time_s: 0.05,
        });
    }
    let scenario = Scenario {
        duration_s: 1.0,
        hold_until_s,
        events,
        ..Scenario::default()
    };
    PlantConfig {
        scenario,
        sensors: SensorParams::realistic(),
        ..PlantConfig::default()
    }
}

fn run(config: PlantConfig, seed: u64, periods: usize) -> Vec<(ImuSample, Truth)> {
    let mut plant = Plant::new(config, seed).expect("valid config");
    let mut out = Vec::with_capacity(periods);
    for k in 0..periods {
        let imu = plant.sample_imu();
        // A crude rate damper, so the command depends on the (noisy) measurement.
        let pwm_roll = -2.0 * imu.gyro_rad_s[0];
        let hover = plant.hover_pwm_pct();
        plant.step(
            ActuatorInput::Pwm([hover, hover - pwm_roll, hover, hover + pwm_roll]),
            1e-3,
        );
        out.push((imu, plant.truth()));
        assert!(k < periods);
    }
    out
}

#[test]
fn identical_seeds_give_identical_trajectories() {
    let a = run(turbulent(0.0, true), 11, 800);
    let b = run(turbulent(0.0, true), 11, 800);
    assert_eq!(a, b);
    let c = run(turbulent(0.0, true), 12, 800);
    assert_ne!(a.last(), c.last());
}

#[test]
fn turbulence_does_not_change_the_sensor_noise() {
    // Clamped vehicle: the truth is the same with and without turbulence, so every IMU sample
    // must be too; the turbulence has its own stream.
    let with = run(turbulent(1.0, true), 3, 500);
    let without = run(turbulent(1.0, false), 3, 500);
    for ((imu_a, _), (imu_b, _)) in with.iter().zip(&without) {
        assert_eq!(imu_a, imu_b);
    }
}

#[test]
fn random_initial_attitude_depends_only_on_the_seed() {
    let base = Scenario::preset("random-attitude").unwrap();
    let q = |config: PlantConfig, seed| Plant::new(config, seed).unwrap().truth().q;
    let plain = PlantConfig {
        scenario: base.clone(),
        ..PlantConfig::default()
    };
    let mut other = plain.clone();
    other.sensors = SensorParams::ideal();
    other.scenario.events.push(Event::Turbulence {
        start_s: 0.0,
        duration_s: None,
        rms_torque_body_nm: [1e-3; 3],
        correlation_time_s: 0.1,
    });
    for seed in 1..=5 {
        assert_eq!(q(plain.clone(), seed), q(other.clone(), seed));
        assert_eq!(q(plain.clone(), seed), base.initial_attitude_for_seed(seed));
    }
    assert_ne!(q(plain.clone(), 1), q(plain, 2));
}
