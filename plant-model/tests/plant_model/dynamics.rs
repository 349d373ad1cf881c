//! Physics checks of the plant against invariants and closed-form solutions.

// Index loops over axes read like the component equations they check.
#![allow(clippy::needless_range_loop)]

use approx::assert_relative_eq;
use plant_model::{
    ActuatorInput, ActuatorModel, Event, InitialAttitude, Plant, PlantConfig, Q_HOVER, Scenario,
    SensorParams, quat_mul, quat_norm, rotate_body_to_world,
};

fn config(actuator_model: ActuatorModel, scenario: Scenario) -> PlantConfig {
    PlantConfig {
        actuator_model,
        scenario,
        sensors: SensorParams::ideal(),
        ..PlantConfig::default()
    }
}

fn free_scenario(duration_s: f64, omega: [f64; 3]) -> Scenario {
    Scenario {
        duration_s,
        initial_omega_rad_s: omega,
        ..Scenario::default()
    }
}

#[test]
fn torque_free_body_conserves_energy_and_momentum() {
    // 10 s at 1 kHz, 10 substeps, a tumbling body with rate on all three axes (including the
    // unstable intermediate axis, so the motion is far from trivial).
    let omega0 = [2.0, -3.0, 1.5];
    let mut plant =
        Plant::new(config(ActuatorModel::Ideal, free_scenario(10.0, omega0)), 1).unwrap();
    let j = plant.config().vehicle.inertia_diag_kg_m2;
    let energy = |w: [f64; 3]| 0.5 * (j[0] * w[0] * w[0] + j[1] * w[1] * w[1] + j[2] * w[2] * w[2]);
    let momentum_world =
        |q, w: [f64; 3]| rotate_body_to_world(q, [j[0] * w[0], j[1] * w[1], j[2] * w[2]]);
    let e0 = energy(omega0);
    let l0 = momentum_world(Q_HOVER, omega0);
    let l0_norm = (l0[0] * l0[0] + l0[1] * l0[1] + l0[2] * l0[2]).sqrt();
    let mut worst_norm_error: f64 = 0.0;
    let mut largest_rate_change: f64 = 0.0;
    for _ in 0..10_000 {
        plant.step(ActuatorInput::Torque([0.0; 3]), 1e-3);
        worst_norm_error = worst_norm_error.max((quat_norm(plant.truth().q) - 1.0).abs());
        largest_rate_change =
            largest_rate_change.max((plant.truth().omega_rad_s[0] - omega0[0]).abs());
    }
    let t = plant.truth();
    assert_relative_eq!(t.time_s, 10.0, epsilon = 1e-9);
    assert_relative_eq!(energy(t.omega_rad_s), e0, max_relative = 1e-9);
    let l = momentum_world(t.q, t.omega_rad_s);
    let l_norm = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
    assert_relative_eq!(l_norm, l0_norm, max_relative = 1e-9);
    // The world-frame vector itself is fixed too, which also checks the kinematics.
    for i in 0..3 {
        assert_relative_eq!(l[i], l0[i], epsilon = 1e-9 * l0_norm);
    }
    assert!(worst_norm_error <= 1e-12, "{worst_norm_error}");
    // It really tumbled: the body rate is not constant.
    assert!(largest_rate_change > 0.5, "{largest_rate_change}");
}

#[test]
fn constant_torque_about_a_principal_axis_matches_the_analytic_solution() {
    // From rest, τ about axis i: Ω_i = τ t / J_i and the body turns by θ = τ t² / (2 J_i).
    for axis in 0..3 {
        let mut torque = [0.0; 3];
        torque[axis] = 2e-3;
        let scenario = Scenario {
            duration_s: 2.0,
            events: vec![Event::TorqueConstant {
                start_s: 0.0,
                duration_s: None,
                torque_body_nm: torque,
            }],
            ..Scenario::default()
        };
        let mut plant = Plant::new(config(ActuatorModel::Ideal, scenario), 1).unwrap();
        let j = plant.config().vehicle.inertia_diag_kg_m2[axis];
        for _ in 0..1000 {
            let info = plant.step(ActuatorInput::Torque([0.0; 3]), 1e-3);
            for i in 0..3 {
                assert_relative_eq!(
                    info.disturbance_torque_nm[i],
                    torque[i],
                    max_relative = 1e-14
                );
            }
        }
        let t_s = 1.0;
        let theta = 2e-3 * t_s * t_s / (2.0 * j);
        let mut pure = [0.0; 4];
        pure[0] = (0.5 * theta).cos();
        pure[axis + 1] = (0.5 * theta).sin();
        let want = quat_mul(Q_HOVER, pure);
        let truth = plant.truth();
        for k in 0..4 {
            assert_relative_eq!(truth.q[k], want[k], epsilon = 1e-9);
        }
        assert_relative_eq!(
            truth.omega_rad_s[axis],
            2e-3 * t_s / j,
            max_relative = 1e-12
        );
    }
}

#[test]
fn motor_step_response_has_the_configured_time_constant() {
    for tau in [0.02, 0.05] {
        let mut cfg = config(ActuatorModel::Realistic, free_scenario(1.0, [0.0; 3]));
        cfg.motors.time_constant_s = tau;
        let mut plant = Plant::new(cfg, 1).unwrap();
        let law = plant.config().pwm_law;
        let w0 = plant.hover_rpm();
        let w1 = w0 + 1000.0;
        let pwm = [law.pwm_from_rpm(w1); 4];
        let dt = 1e-3;
        let mut t = 0.0;
        while t < 3.0 * tau - 1e-12 {
            plant.step(ActuatorInput::Pwm(pwm), dt);
            t += dt;
            let want = w1 + (w0 - w1) * (-t / tau).exp();
            for w in plant.truth().rotor_rpm {
                assert_relative_eq!(w, want, max_relative = 1e-12);
            }
        }
        // At t = τ the rotor has covered 1 − 1/e of the step.
        let mut probe = Plant::new(plant.config().clone(), 1).unwrap();
        for _ in 0..(tau / dt).round() as usize {
            probe.step(ActuatorInput::Pwm(pwm), dt);
        }
        let covered = (probe.truth().rotor_rpm[0] - w0) / (w1 - w0);
        assert_relative_eq!(covered, 1.0 - (-1.0f64).exp(), epsilon = 1e-9);
    }
    // T = 0 is an ideal motor.
    let mut cfg = config(ActuatorModel::Realistic, free_scenario(1.0, [0.0; 3]));
    cfg.motors.time_constant_s = 0.0;
    let mut plant = Plant::new(cfg, 1).unwrap();
    let pwm = plant.config().pwm_law.pwm_from_rpm(13_000.0);
    plant.step(ActuatorInput::Pwm([pwm; 4]), 1e-3);
    assert_relative_eq!(plant.truth().rotor_rpm[2], 13_000.0, max_relative = 1e-12);
}

#[test]
fn rotor_limits_saturate_and_are_reported() {
    let mut plant = Plant::new(
        config(ActuatorModel::Realistic, free_scenario(1.0, [0.0; 3])),
        1,
    )
    .unwrap();
    let info = plant.step(
        ActuatorInput::Pwm([100.0, 0.0, plant.hover_pwm_pct(), plant.hover_pwm_pct()]),
        1e-3,
    );
    assert!(info.saturated);
    for _ in 0..2000 {
        plant.step(ActuatorInput::Pwm([100.0, 0.0, 17.0, 17.0]), 1e-3);
    }
    let rpm = plant.truth().rotor_rpm;
    assert_relative_eq!(rpm[0], plant.config().motors.rpm_max, max_relative = 1e-9);
    assert!(rpm[1].abs() < 1e-6);
    let info = plant.step(ActuatorInput::Pwm([plant.hover_pwm_pct(); 4]), 1e-3);
    assert!(!info.saturated);
    // A torque beyond the rotors' reach at hover thrust saturates too.
    let info = plant.step(ActuatorInput::Torque([0.5, 0.0, 0.0]), 1e-3);
    assert!(info.saturated);
}

#[test]
fn realistic_torque_input_reaches_the_commanded_torque_after_the_lag() {
    let mut plant = Plant::new(
        config(ActuatorModel::Realistic, free_scenario(1.0, [0.0; 3])),
        1,
    )
    .unwrap();
    let cmd = [0.01, -0.005, 1e-3];
    let mut info = plant.step(ActuatorInput::Torque(cmd), 1e-3);
    for _ in 0..600 {
        info = plant.step(ActuatorInput::Torque(cmd), 1e-3);
    }
    assert!(!info.saturated);
    for i in 0..3 {
        assert_relative_eq!(info.actuator_torque_nm[i], cmd[i], max_relative = 1e-4);
    }
    assert_relative_eq!(
        info.thrust_n,
        plant.config().vehicle.hover_thrust_n(),
        max_relative = 1e-4
    );
}

#[test]
fn paper_pulse_under_ideal_actuators_is_the_checkpoint_torque() {
    // The committed fixture's d_exp1_pair / d_exp2_pair (docs/controller.md §12–§13).
    let fixture: serde_json::Value = serde_json::from_str(include_str!(
        "../../../firmware/core/tests/fixtures/checkpoints.json"
    ))
    .unwrap();
    let pair = |name: &str| -> [f64; 3] {
        serde_json::from_value(fixture["parameters"][name].clone()).unwrap()
    };
    let cases = [
        ("paper-exp1", pair("d_exp1_pair")),
        ("paper-exp2", pair("d_exp2_pair")),
    ];
    for (preset, want) in cases {
        let mut plant = Plant::new(
            config(ActuatorModel::Ideal, Scenario::preset(preset).unwrap()),
            3,
        )
        .unwrap();
        let mut applied = Vec::new();
        for _ in 0..1000 {
            let info = plant.step(ActuatorInput::Torque([0.0; 3]), 1e-3);
            applied.push(info.disturbance_torque_nm);
        }
        // Periods starting at 0.500 … 0.599 s carry the pulse; 0.499 and 0.600 do not.
        assert_eq!(applied[499], [0.0; 3]);
        for d in &applied[500..600] {
            for i in 0..3 {
                assert_relative_eq!(d[i], want[i], epsilon = 1e-15, max_relative = 1e-9);
            }
        }
        assert_eq!(applied[600], [0.0; 3]);
        let second_pulse = applied[700] != [0.0; 3];
        assert_eq!(second_pulse, preset == "paper-exp1");
    }
}

#[test]
fn pwm_pulse_under_realistic_actuators_rolls_the_vehicle_positive() {
    let mut plant = Plant::new(
        config(
            ActuatorModel::Realistic,
            Scenario::preset("paper-exp2").unwrap(),
        ),
        3,
    )
    .unwrap();
    let hover = plant.hover_pwm_pct();
    let mut peak_roll_torque: f64 = 0.0;
    for _ in 0..700 {
        let info = plant.step(ActuatorInput::Pwm([hover; 4]), 1e-3);
        peak_roll_torque = peak_roll_torque.max(info.actuator_torque_nm[0]);
    }
    // 100 ms against a 20 ms lag: the torque nears, but never exceeds, the steady 1.41e-2 N·m.
    assert!(
        peak_roll_torque > 0.8 * 0.01409 && peak_roll_torque < 0.01409,
        "{peak_roll_torque}"
    );
    assert!(plant.truth().euler_deg[0] > 5.0);
}

#[test]
fn motor_loss_under_ideal_actuators_is_the_hover_torque_lost() {
    let scenario = Scenario {
        events: vec![Event::MotorLoss {
            motor: 4,
            start_s: 0.0,
            remaining_thrust_fraction: 0.0,
        }],
        ..Scenario::default()
    };
    let mut plant = Plant::new(config(ActuatorModel::Ideal, scenario), 1).unwrap();
    let info = plant.step(ActuatorInput::Torque([0.0; 3]), 1e-3);
    let v = plant.config().vehicle;
    let w_h2 = v.hover_rpm().powi(2);
    // Losing motor 4 removes its +lκ1 w_h² roll and +κ2 w_h² yaw contributions.
    assert_relative_eq!(
        info.disturbance_torque_nm[0],
        -v.arm_length_m * v.kappa1_n_per_rpm2 * w_h2,
        max_relative = 1e-12
    );
    assert_relative_eq!(
        info.disturbance_torque_nm[2],
        -v.kappa2_nm_per_rpm2 * w_h2,
        max_relative = 1e-12
    );
}

#[test]
fn held_vehicle_does_not_move_until_release() {
    let scenario = Scenario {
        hold_until_s: 0.5,
        initial_attitude: InitialAttitude::Random {
            max_angle_deg: 30.0,
        },
        initial_omega_rad_s: [0.0, 0.0, 0.3],
        events: vec![Event::TorqueStep {
            start_s: 0.0,
            torque_body_nm: [1e-2, 0.0, 0.0],
        }],
        ..Scenario::default()
    };
    let mut plant = Plant::new(config(ActuatorModel::Ideal, scenario), 5).unwrap();
    let q0 = plant.truth().q;
    assert!(q0[0] <= 0.0 && plant.attitude_error_deg() <= 30.0);
    for _ in 0..500 {
        assert!(plant.step(ActuatorInput::Torque([0.0; 3]), 1e-3).held);
    }
    assert_eq!(plant.truth().q, q0);
    assert_eq!(plant.truth().omega_rad_s, [0.0, 0.0, 0.3]);
    assert!(!plant.step(ActuatorInput::Torque([0.0; 3]), 1e-3).held);
    assert_ne!(plant.truth().q, q0);
}

#[test]
fn non_finite_commands_are_flagged_and_freeze_the_plant() {
    let mut plant = Plant::new(
        config(ActuatorModel::Ideal, free_scenario(1.0, [0.0; 3])),
        1,
    )
    .unwrap();
    assert!(!plant.step(ActuatorInput::Torque([0.0; 3]), 1e-3).non_finite);
    assert!(
        plant
            .step(ActuatorInput::Torque([f64::NAN, 0.0, 0.0]), 1e-3)
            .non_finite
    );
    let t = plant.time_s();
    assert!(plant.step(ActuatorInput::Torque([0.0; 3]), 1e-3).non_finite);
    assert_eq!(plant.time_s(), t);
}

#[test]
fn bad_configs_are_refused_with_the_field() {
    let mut cfg = PlantConfig::default();
    cfg.vehicle.inertia_diag_kg_m2[2] = 0.0;
    let err = Plant::new(cfg, 1).unwrap_err();
    assert_eq!(
        err.to_string(),
        "vehicle.inertia_diag_kg_m2[2]: must be > 0, got 0"
    );

    let mut cfg = PlantConfig::default();
    cfg.motors.rpm_max = 10_000.0;
    assert!(
        Plant::new(cfg, 1)
            .unwrap_err()
            .to_string()
            .contains("hover needs 12230.2 rpm")
    );

    let cfg = PlantConfig {
        substeps: 0,
        ..PlantConfig::default()
    };
    assert!(
        Plant::new(cfg, 1)
            .unwrap_err()
            .to_string()
            .starts_with("substeps")
    );

    let text = "actuator_model = \"ideal\"\nsubsteps = 4\n[motors]\ntime_constant_s = 0.03\n[scenario]\nname = \"x\"\nonset_s = 0.1\nduration_s = 1.0\n";
    let cfg = PlantConfig::from_toml_str(text).unwrap();
    assert_eq!(
        (cfg.actuator_model, cfg.substeps, cfg.motors.time_constant_s),
        (ActuatorModel::Ideal, 4, 0.03)
    );
    let err = PlantConfig::from_toml_str("[motors]\ntime_constant_s = -1.0\n").unwrap_err();
    assert_eq!(
        err.to_string(),
        "motors.time_constant_s: must be >= 0, got -1"
    );
}

#[test]
fn a_split_period_matches_a_whole_one_and_empty_steps_do_nothing() {
    // The engine splits a period when a late command takes effect part-way through.
    let cfg = config(
        ActuatorModel::Realistic,
        free_scenario(1.0, [0.4, -0.2, 0.1]),
    );
    let mut whole = Plant::new(cfg.clone(), 1).unwrap();
    let mut split = Plant::new(cfg, 1).unwrap();
    let pwm = ActuatorInput::Pwm([17.0, 17.6, 17.2, 17.9]);
    for _ in 0..200 {
        whole.step(pwm, 1e-3);
        split.step(pwm, 3e-4);
        split.step(pwm, 7e-4);
    }
    let (a, b) = (whole.truth(), split.truth());
    assert_relative_eq!(a.time_s, b.time_s, epsilon = 1e-12);
    for k in 0..4 {
        assert_relative_eq!(a.q[k], b.q[k], epsilon = 1e-10);
    }
    for k in 0..3 {
        assert_relative_eq!(a.omega_rad_s[k], b.omega_rad_s[k], epsilon = 1e-9);
    }
    let before = split.truth();
    for dt in [0.0, -1e-3, f64::NAN] {
        let info = split.step(pwm, dt);
        assert_eq!(info.actuator_torque_nm, [0.0; 3]);
    }
    assert_eq!(split.truth(), before);
}
