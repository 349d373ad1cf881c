//! The profile's TOML: key names, omissions, provenance, round trip, and defaults on reading.

use crate::common::{Spec, make_log};
use hilrig_calibrate::stand::{parse_log, read_log, sha256_hex};
use hilrig_calibrate::{Calibration, Options, Profile, UserValues, calibrate};
use plant_model::{MotorParams, PwmLaw, VehicleParams};

fn options() -> Options {
    let mut o = Options::default();
    o.duty.pwm_period_us = Some(2500.0);
    o
}

fn continuous_calibration() -> Calibration {
    let log = parse_log(&make_log(&Spec::continuous(5)), "cont.csv").expect("parse");
    let user = UserValues {
        mass_kg: Some(0.412),
        arm_length_m: Some(0.09),
    };
    calibrate(&[log], None, &user, &options()).expect("calibrate")
}

#[test]
fn sha256_is_the_standard_one() {
    assert_eq!(
        sha256_hex(b"abc"),
        "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
    );
}

#[test]
fn toml_has_the_paper_symbols_as_keys() {
    let cal = continuous_calibration();
    let text = cal.profile.to_toml().unwrap();
    let value: toml::Table = toml::from_str(&text).unwrap();
    for key in [
        "kappa1_n_per_rpm2",
        "kappa2_nm_per_rpm2",
        "pwm_slope_pct_per_rpm",
        "pwm_intercept_pct",
        "rpm_min",
        "rpm_max",
        "motor_time_constant_s",
        "mass_kg",
        "arm_length_m",
    ] {
        assert!(
            value.get(key).is_some_and(|v| v.is_float()),
            "{key} in\n{text}"
        );
    }
    assert!(value.get("inertia_diag_kg_m2").is_none(), "not measured");
    assert_eq!(value["mass_kg"].as_float(), Some(0.412));
    assert_eq!(
        value["kappa1_n_per_rpm2"].as_float(),
        Some(cal.thrust.coefficient.value)
    );
    let prov = value["provenance"].as_table().unwrap();
    assert_eq!(prov["tool"].as_str(), Some("hilrig-calibrate"));
    assert_eq!(
        prov["tool_version"].as_str(),
        Some(env!("CARGO_PKG_VERSION"))
    );
    assert_eq!(prov["pwm_period_us"].as_float(), Some(2500.0));
    let input = &prov["inputs"].as_array().unwrap()[0];
    assert_eq!(input["file"].as_str(), Some("cont.csv"));
    assert_eq!(input["kind"].as_str(), Some("thrust-stand-log"));
    assert_eq!(
        input["sha256"].as_str(),
        Some(sha256_hex(make_log(&Spec::continuous(5)).as_bytes()).as_str())
    );
    let q = value["quality"].as_table().unwrap();
    let k1 = q["kappa1_n_per_rpm2"].as_table().unwrap();
    assert_eq!(
        k1["std_error"].as_float(),
        Some(cal.thrust.coefficient.std_error)
    );
    assert_eq!(k1["r_squared"].as_float(), Some(cal.thrust.r_squared));
    assert_eq!(k1["points"].as_integer(), Some(16));
    for key in [
        "kappa2_nm_per_rpm2",
        "pwm_slope_pct_per_rpm",
        "pwm_intercept_pct",
    ] {
        let t = q[key].as_table().unwrap();
        assert!(
            t.contains_key("std_error") && t.contains_key("r_squared"),
            "{key}"
        );
    }
    let tau = q["motor_time_constant_s"].as_table().unwrap();
    assert!(tau["resolution_limit_s"].as_float().unwrap() > 0.009);
    assert!(tau["spread_s"].as_float().unwrap() > 0.0);
    assert!(text.starts_with("# hilrig vehicle profile"));
}

#[test]
fn toml_round_trips_and_unknown_keys_are_refused() {
    let cal = continuous_calibration();
    let text = cal.profile.to_toml().unwrap();
    let back = Profile::from_toml_str(&text).unwrap();
    assert_eq!(back, cal.profile);
    let err = Profile::from_toml_str("kappa1 = 1e-9\n").unwrap_err();
    assert!(err.to_string().contains("kappa1"), "{err}");
}

#[test]
fn missing_keys_are_filled_from_plant_model_defaults() {
    // A step log: no time constant; no inertia; no mass or arm given.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("steps.csv");
    let text = make_log(&Spec {
        bom: true,
        ..Spec::steps(1)
    });
    std::fs::write(&path, &text).unwrap();
    let log = read_log(&path).unwrap();
    assert!(log.had_bom);
    assert_eq!(log.sha256, sha256_hex(text.as_bytes()));
    let cal = calibrate(&[log], None, &UserValues::default(), &options()).unwrap();
    let toml_text = cal.profile.to_toml().unwrap();
    for absent in [
        "motor_time_constant_s",
        "inertia_diag_kg_m2",
        "mass_kg",
        "arm_length_m",
    ] {
        assert!(!toml_text.contains(absent), "{absent} in\n{toml_text}");
    }
    let p = Profile::from_toml_str(&toml_text).unwrap();
    let v = p.vehicle_params();
    let d = VehicleParams::default();
    assert_eq!(v.inertia_diag_kg_m2, d.inertia_diag_kg_m2);
    assert_eq!(v.mass_kg, d.mass_kg);
    assert_eq!(v.arm_length_m, d.arm_length_m);
    assert_eq!(v.kappa1_n_per_rpm2, cal.thrust.coefficient.value);
    assert!(v.validate().is_ok());
    let law = p.pwm_law();
    assert_eq!(law.slope, cal.pwm.slope.value);
    assert!(law.validate().is_ok());
    let m = p.motor_params();
    assert_eq!(m.time_constant_s, MotorParams::default().time_constant_s);
    assert_eq!(m.rpm_max, cal.range.rpm_max);
    assert!(m.validate().is_ok());
    // An empty profile is all defaults.
    let empty = Profile::from_toml_str("").unwrap();
    assert_eq!(empty.vehicle_params(), VehicleParams::default());
    assert_eq!(empty.pwm_law(), PwmLaw::default());
    assert_eq!(empty.motor_params(), MotorParams::default());
}
