//! Scenarios, presets and schedule validation.

use plant_model::{
    Axis, ConfigError, Event, ImuSensor, InitialAttitude, MotorOffset, PRESETS, Scenario,
    attitude_error_deg, quat_norm, random_attitude,
};

#[test]
fn presets_are_exactly_as_specified() {
    for name in PRESETS {
        let s = Scenario::preset(name).unwrap();
        s.validate().unwrap();
        assert_eq!(s.onset_s, 0.5, "{name}");
        assert_eq!(s.duration_s, 3.5, "{name}");
    }
    let e1 = Scenario::preset("paper-exp1").unwrap();
    let windows: Vec<_> = e1.events.iter().map(Event::window).collect();
    assert_eq!(windows.len(), 2);
    assert!((windows[0].0 - 0.5).abs() < 1e-12 && (windows[0].1 - 0.6).abs() < 1e-12);
    assert!((windows[1].0 - 0.7).abs() < 1e-12 && (windows[1].1 - 0.8).abs() < 1e-12);
    let Event::PwmOffset { offsets, .. } = &e1.events[0] else {
        panic!("{:?}", e1.events[0])
    };
    assert_eq!(
        offsets[0],
        MotorOffset {
            motor: 4,
            delta_pct: 0.4
        }
    );
    assert_eq!(
        offsets[1],
        MotorOffset {
            motor: 2,
            delta_pct: -0.4
        }
    );

    let e2 = Scenario::preset("paper-exp2").unwrap();
    let Event::PwmOffset {
        offsets,
        duration_s,
        ..
    } = &e2.events[0]
    else {
        panic!()
    };
    assert_eq!(
        (*duration_s, offsets[0].delta_pct, offsets[1].delta_pct),
        (0.1, 0.5, -0.5)
    );

    let c = Scenario::preset("const-torque").unwrap();
    assert_eq!(c.events[0].window(), (0.5, 2.5));

    let r = Scenario::preset("random-attitude").unwrap();
    assert!(r.events.is_empty());
    assert_eq!(r.hold_until_s, 0.5);
}

#[test]
fn unknown_preset_lists_the_known_ones() {
    let err = Scenario::preset("paper-exp3").unwrap_err();
    let text = err.to_string();
    for name in PRESETS {
        assert!(text.contains(name), "{text}");
    }
}

#[test]
fn random_attitude_is_bounded_deterministic_and_seed_dependent() {
    let mut angles = Vec::new();
    for seed in 0..200 {
        let q = random_attitude(seed, 30.0);
        assert!((quat_norm(q) - 1.0).abs() < 1e-12);
        assert!(q[0] <= 0.0);
        let a = attitude_error_deg(q);
        assert!(a <= 30.0 + 1e-9, "seed {seed}: {a}");
        assert_eq!(q, random_attitude(seed, 30.0));
        angles.push(a);
    }
    assert_ne!(random_attitude(1, 30.0), random_attitude(2, 30.0));
    // Uniform in [0, 30°]: the mean of 200 draws is 15 ± ~0.6 (1σ).
    let mean = angles.iter().sum::<f64>() / angles.len() as f64;
    assert!((mean - 15.0).abs() < 2.5, "{mean}");
}

fn with_events(events: Vec<Event>) -> Scenario {
    Scenario {
        events,
        ..Scenario::default()
    }
}

fn pwm(start_s: f64, duration_s: f64, motor: u8) -> Event {
    Event::PwmOffset {
        start_s,
        duration_s,
        offsets: vec![MotorOffset {
            motor,
            delta_pct: 0.3,
        }],
    }
}

#[test]
fn malformed_events_are_refused_by_name() {
    let pulse = |d: f64, t: f64| Event::TorquePulse {
        start_s: 1.0,
        duration_s: d,
        torque_body_nm: [t, 0.0, 0.0],
    };
    let ok = pulse(0.1, 1e-3);

    let err = with_events(vec![ok.clone(), pulse(-0.1, 1e-3)])
        .validate()
        .unwrap_err();
    assert_eq!(
        err.to_string(),
        "event 2 (torque-pulse): duration_s = -0.1 must be > 0"
    );

    let err = with_events(vec![pulse(0.1, f64::NAN)])
        .validate()
        .unwrap_err();
    assert_eq!(
        err.to_string(),
        "event 1 (torque-pulse): torque_body_nm[0] = NaN is not finite"
    );

    let err = with_events(vec![ok.clone(), ok.clone(), pwm(1.0, 0.1, 5)])
        .validate()
        .unwrap_err();
    assert_eq!(
        err.to_string(),
        "event 3 (pwm-offset): motor 5 is out of range 1..=4"
    );

    let loss = Event::MotorLoss {
        motor: 0,
        start_s: 1.0,
        remaining_thrust_fraction: 0.5,
    };
    assert!(
        with_events(vec![loss])
            .validate()
            .unwrap_err()
            .to_string()
            .contains("motor 0")
    );

    let late = Event::GyroBiasStep {
        start_s: 10.0,
        bias_dps: [1.0, 0.0, 0.0],
    };
    let err = with_events(vec![late]).validate().unwrap_err();
    assert!(
        err.to_string()
            .starts_with("event 1 (gyro-bias-step): starts at 10 s"),
        "{err}"
    );
}

#[test]
fn overlaps_are_refused_only_where_they_are_ambiguous() {
    // Same motor, overlapping windows.
    let err = with_events(vec![pwm(1.0, 0.2, 2), pwm(1.1, 0.2, 2)])
        .validate()
        .unwrap_err();
    assert_eq!(
        err.to_string(),
        "event 2 (pwm-offset): overlaps event 1 (pwm-offset) on the same motor 2"
    );
    // Touching windows and different motors are fine.
    with_events(vec![pwm(1.0, 0.2, 2), pwm(1.2, 0.2, 2), pwm(1.1, 0.2, 3)])
        .validate()
        .unwrap();
    // Torques add up, so they may overlap.
    let t = Event::TorqueStep {
        start_s: 1.0,
        torque_body_nm: [1e-3, 0.0, 0.0],
    };
    with_events(vec![t.clone(), t]).validate().unwrap();
    // The same stuck axis twice, open-ended.
    let stuck = Event::StuckAxis {
        sensor: ImuSensor::Gyro,
        axis: Axis::Y,
        start_s: 1.0,
        duration_s: None,
    };
    let err = with_events(vec![stuck.clone(), stuck])
        .validate()
        .unwrap_err();
    assert!(err.to_string().contains("gyro axis y"), "{err}");
}

#[test]
fn scenario_fields_are_checked() {
    let s = Scenario {
        duration_s: 0.2,
        ..Scenario::default()
    };
    assert!(
        s.validate()
            .unwrap_err()
            .to_string()
            .starts_with("scenario.duration_s")
    );
    let s = Scenario {
        initial_attitude: InitialAttitude::Quaternion([1.0, 1.0, 0.0, 0.0]),
        ..Scenario::default()
    };
    assert!(
        s.validate()
            .unwrap_err()
            .to_string()
            .starts_with("scenario.initial_attitude")
    );
}

#[test]
fn scenario_round_trips_through_toml() {
    let text = r#"
        name = "custom"
        onset_s = 0.5
        duration_s = 2.0
        initial_attitude = { random = { max_angle_deg = 10.0 } }

        [[events]]
        kind = "pwm-offset"
        start_s = 0.5
        duration_s = 0.1
        offsets = [{ motor = 4, delta_pct = 0.4 }, { motor = 2, delta_pct = -0.4 }]

        [[events]]
        kind = "stuck-axis"
        sensor = "accel"
        axis = "z"
        start_s = 1.0
    "#;
    let s = Scenario::from_toml_str(text).unwrap();
    assert_eq!(s.events.len(), 2);
    assert_eq!(
        s.initial_attitude,
        InitialAttitude::Random {
            max_angle_deg: 10.0
        }
    );
    let back = Scenario::from_toml_str(&toml::to_string(&s).unwrap()).unwrap();
    assert_eq!(back, s);
    for preset in PRESETS {
        let s = Scenario::preset(preset).unwrap();
        assert_eq!(
            Scenario::from_toml_str(&toml::to_string(&s).unwrap()).unwrap(),
            s
        );
    }

    let typo = text.replace("delta_pct = 0.4", "delta = 0.4");
    assert!(matches!(
        Scenario::from_toml_str(&typo),
        Err(ConfigError::Toml { .. })
    ));
    let bad = text.replace("motor = 4", "motor = 7");
    let err = Scenario::from_toml_str(&bad).unwrap_err();
    assert_eq!(
        err.to_string(),
        "event 1 (pwm-offset): motor 7 is out of range 1..=4"
    );
}

/// Every field in seconds is spelt `_s`; plans, schedules and vehicle files saved before that
/// spelt some of them `_secs`, and they still read the same. Both spellings at once are refused.
#[test]
fn schedules_saved_with_the_previous_secs_names_read_the_same() {
    let now = r#"
        name = "custom"
        onset_s = 0.5
        duration_s = 2.0
        hold_until_s = 0.25

        [[events]]
        kind = "torque-pulse"
        start_s = 0.5
        duration_s = 0.1
        torque_body_nm = [0.01, 0.0, 0.0]

        [[events]]
        kind = "turbulence"
        start_s = 1.0
        rms_torque_body_nm = [0.001, 0.001, 0.0]
        correlation_time_s = 0.2
    "#;
    let before = now
        .replace("onset_s =", "onset_secs =")
        .replace("duration_s =", "duration_secs =")
        .replace("hold_until_s =", "hold_until_secs =")
        .replace("start_s =", "start_secs =")
        .replace("correlation_time_s =", "correlation_time_secs =");
    assert_ne!(before, now);
    let s = Scenario::from_toml_str(now).unwrap();
    assert_eq!(s.hold_until_s, 0.25);
    assert_eq!(s.events.len(), 2);
    assert_eq!(Scenario::from_toml_str(&before).unwrap(), s);
    // What is written back uses the one spelling.
    let written = toml::to_string(&s).unwrap();
    assert!(!written.contains("_secs"), "{written}");

    let event: Event = serde_json::from_str(
        r#"{"kind": "torque-pulse", "start_secs": 0.5, "duration_secs": 0.1,
            "torque_body_nm": [0.01, 0.0, 0.0]}"#,
    )
    .unwrap();
    assert_eq!(event, s.events[0]);
    let both = serde_json::from_str::<Event>(
        r#"{"kind": "torque-pulse", "start_s": 0.5, "start_secs": 0.5, "duration_s": 0.1,
            "torque_body_nm": [0.01, 0.0, 0.0]}"#,
    );
    assert!(
        both.unwrap_err().to_string().contains("duplicate field"),
        "both spellings of one field must be refused"
    );
}

/// The motor's time constant and the plant's nominal period, likewise.
#[test]
fn motor_and_plant_files_with_the_previous_secs_names_read_the_same() {
    let motor = plant_model::MotorParams::default();
    let now = serde_json::to_string(&motor).unwrap();
    assert!(now.contains("\"time_constant_s\""), "{now}");
    let before = now.replace("\"time_constant_s\"", "\"time_constant_secs\"");
    assert_eq!(
        serde_json::from_str::<plant_model::MotorParams>(&before).unwrap(),
        motor
    );

    let plant = plant_model::PlantConfig::default();
    let now = serde_json::to_string(&plant).unwrap();
    assert!(now.contains("\"nominal_period_s\""), "{now}");
    let before = now.replace("\"nominal_period_s\"", "\"nominal_period_secs\"");
    assert_eq!(
        serde_json::from_str::<plant_model::PlantConfig>(&before).unwrap(),
        plant
    );
}
