//! A vehicle profile: the calibrated numbers of one quadrotor (what `rig-server calibrate`
//! writes), applied to the plant and, through `SetVehicle`, to the board — so the controller's
//! mixer and the simulated vehicle come from the same numbers. What a profile leaves out keeps
//! the paper's Table 1 value.

use serde::{Deserialize, Serialize};

use plant_model::{MotorParams, PwmLaw, VehicleParams};

use crate::config::FieldError;

/// A profile as written (TOML file, `vehicle` table of a trial or plan, JSON in the API).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleProfile {
    /// A name for the record (the file's stem when read with `--vehicle`).
    pub name: Option<String>,
    /// Thrust coefficient κ1: thrust = κ1 w², N/rpm².
    pub kappa1_n_per_rpm2: Option<f64>,
    /// Reaction-torque coefficient κ2: |τ| = κ2 w², N·m/rpm².
    pub kappa2_nm_per_rpm2: Option<f64>,
    /// PWM law Pw = a·w + b: a, %/rpm.
    pub pwm_slope_pct_per_rpm: Option<f64>,
    /// PWM law: b, %.
    pub pwm_intercept_pct: Option<f64>,
    /// Lowest usable rotor speed, rpm.
    pub rpm_min: Option<f64>,
    /// Highest usable rotor speed, rpm.
    pub rpm_max: Option<f64>,
    /// ESC + rotor first-order time constant, s.
    pub motor_time_constant_s: Option<f64>,
    /// diag(J) about body x, y, z, kg·m².
    pub inertia_diag_kg_m2: Option<[f64; 3]>,
    /// Mass, kg.
    pub mass_kg: Option<f64>,
    /// Centre to rotor axis, m.
    pub arm_length_m: Option<f64>,
    /// Where the rotors sit: `"plus"` (the paper's, the default) or `"x"` (Betaflight's `QUADX`
    /// order: 1 rear right, 2 front right, 3 rear left, 4 front left), flown by Betaflight
    /// boards only (the rig's own controllers mix for '+').
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame: Option<plant_model::Frame>,
    /// Where the numbers came from (input files and their hashes, tool version); kept as is.
    pub provenance: Option<serde_json::Value>,
    /// How good each fit is (standard errors, R²); kept as is.
    pub quality: Option<serde_json::Value>,
}

/// A profile, checked and filled from Table 1.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Vehicle {
    /// The rigid body and rotor coefficients.
    pub params: VehicleParams,
    /// The ESC law.
    pub pwm_law: PwmLaw,
    /// The rotor speed range (and lag, if the profile gives one).
    pub motors: MotorParams,
    /// Whether the profile set the lag (a trial's own `motor_time_constant_s` still wins).
    pub sets_time_constant: bool,
    /// The profile as given, for the archive's metadata.
    pub profile: VehicleProfile,
}

impl VehicleProfile {
    /// Parse a profile file's text.
    pub fn from_toml(text: &str) -> Result<Self, String> {
        toml::from_str(text).map_err(|e| e.to_string())
    }

    /// Check every value; errors name `prefix` + the key (`vehicle.kappa1_n_per_rpm2`).
    pub fn check(&self, prefix: &str) -> Result<Vehicle, Vec<FieldError>> {
        let mut c = Errors {
            prefix,
            errs: Vec::new(),
        };
        let params = self.check_rigid_body(&mut c);
        let pwm_law = self.check_pwm_law(&mut c);
        let motors = self.check_motors(&mut c);
        if !c.errs.is_empty() {
            return Err(c.errs);
        }
        let hover = params.hover_rpm();
        if hover >= motors.rpm_max {
            return Err(vec![FieldError {
                field: format!("{prefix}rpm_max"),
                message: format!(
                    "the vehicle cannot hover: it needs {hover:.0} rpm per rotor (m g / 4 κ1), \
                     above rpm_max = {}",
                    motors.rpm_max
                ),
            }]);
        }
        Ok(Vehicle {
            params,
            pwm_law,
            motors,
            sets_time_constant: self.motor_time_constant_s.is_some(),
            profile: self.clone(),
        })
    }

    /// κ1, κ2, mass, arm length, the inertia diagonal; Table 1 where unset.
    fn check_rigid_body(&self, c: &mut Errors<'_>) -> VehicleParams {
        let d = VehicleParams::default();
        let mut params = VehicleParams {
            kappa1_n_per_rpm2: c.positive(
                "kappa1_n_per_rpm2",
                self.kappa1_n_per_rpm2,
                d.kappa1_n_per_rpm2,
            ),
            kappa2_nm_per_rpm2: c.positive(
                "kappa2_nm_per_rpm2",
                self.kappa2_nm_per_rpm2,
                d.kappa2_nm_per_rpm2,
            ),
            mass_kg: c.positive("mass_kg", self.mass_kg, d.mass_kg),
            arm_length_m: c.positive("arm_length_m", self.arm_length_m, d.arm_length_m),
            frame: self.frame.unwrap_or_default(),
            ..d
        };
        if let Some(j) = self.inertia_diag_kg_m2 {
            let mut all_good = true;
            let max = largest("inertia_diag_kg_m2");
            for (axis, x) in ["x", "y", "z"].iter().zip(j) {
                if !(x.is_finite() && x > 0.0 && x <= max) {
                    all_good = false;
                    let message =
                        format!("J{axis} = {x} must be a finite number > 0 and at most {max}");
                    c.bad("inertia_diag_kg_m2", message);
                }
            }
            if all_good {
                params.inertia_diag_kg_m2 = j;
            }
        }
        params
    }

    /// The PWM law's slope and intercept.
    fn check_pwm_law(&self, c: &mut Errors<'_>) -> PwmLaw {
        let dl = PwmLaw::default();
        let slope = c.positive(
            "pwm_slope_pct_per_rpm",
            self.pwm_slope_pct_per_rpm,
            dl.slope,
        );
        let intercept = match self.pwm_intercept_pct {
            None => dl.intercept,
            Some(x) if x.is_finite() && x.abs() < 100.0 => x,
            Some(x) => {
                c.bad("pwm_intercept_pct", format!("{x} % is outside (−100, 100)"));
                dl.intercept
            }
        };
        PwmLaw { slope, intercept }
    }

    /// The rotors' speed range and the ESC + rotor lag.
    fn check_motors(&self, c: &mut Errors<'_>) -> MotorParams {
        let dm = MotorParams::default();
        let rpm_max = c.positive("rpm_max", self.rpm_max, dm.rpm_max);
        let rpm_min = match self.rpm_min {
            None => dm.rpm_min,
            Some(x) if x.is_finite() && x >= 0.0 && x < rpm_max => x,
            Some(x) => {
                let message = format!("{x} must be ≥ 0 and below rpm_max = {rpm_max}");
                c.bad("rpm_min", message);
                dm.rpm_min
            }
        };
        let time_constant_s = match self.motor_time_constant_s {
            None => dm.time_constant_s,
            Some(x) if x.is_finite() && (0.0..=1.0).contains(&x) => x,
            Some(x) => {
                c.bad(
                    "motor_time_constant_s",
                    format!("{x} s is outside [0, 1] s"),
                );
                dm.time_constant_s
            }
        };
        MotorParams {
            time_constant_s,
            rpm_min,
            rpm_max,
        }
    }
}

/// A profile's field errors, each named `prefix` + key.
struct Errors<'p> {
    prefix: &'p str,
    errs: Vec<FieldError>,
}

impl Errors<'_> {
    fn bad(&mut self, key: &str, message: String) {
        self.errs.push(FieldError {
            field: format!("{}{key}", self.prefix),
            message,
        });
    }

    /// `v` when finite, > 0 and at most [`largest`], else an error and the default; the
    /// default when unset.
    fn positive(&mut self, key: &str, v: Option<f64>, default: f64) -> f64 {
        let max = largest(key);
        match v {
            None => default,
            Some(x) if x.is_finite() && x > 0.0 && x <= max => x,
            Some(x) if x.is_finite() && x > max => {
                self.bad(
                    key,
                    format!("{x} is over {max}, more than any bench vehicle (a typo?)"),
                );
                default
            }
            Some(x) => {
                self.bad(key, format!("{x} must be a finite number > 0"));
                default
            }
        }
    }
}

/// The largest value a profile's positive quantity may take: about a thousand times Table 1's
/// vehicle (0.308 kg, κ1 5.05e-9 N/rpm², J ~1e-3 kg·m²), beyond which a number is a typo, not a
/// vehicle on a bench; unbounded for the rest.
fn largest(key: &str) -> f64 {
    match key {
        "kappa1_n_per_rpm2" => 1e-5,
        "kappa2_nm_per_rpm2" => 1e-7,
        "mass_kg" => 100.0,
        "arm_length_m" => 5.0,
        "inertia_diag_kg_m2" => 10.0,
        "rpm_max" => 200_000.0,
        _ => f64::INFINITY,
    }
}

/// A profile given as a table, or as the TOML text of a profile file.
pub fn table_or_toml<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<Option<VehicleProfile>, D::Error> {
    use serde::de::Error as _;
    match Option::<serde_json::Value>::deserialize(d)? {
        None | Some(serde_json::Value::Null) => Ok(None),
        Some(serde_json::Value::String(text)) => VehicleProfile::from_toml(&text)
            .map(Some)
            .map_err(|e| D::Error::custom(format!("the vehicle profile's TOML: {e}"))),
        Some(v @ serde_json::Value::Object(_)) => serde_json::from_value(v)
            .map(Some)
            .map_err(D::Error::custom),
        Some(other) => Err(D::Error::custom(format!(
            "a vehicle profile is a table or its TOML text, not {other}"
        ))),
    }
}

impl Vehicle {
    /// Apply to a plant configuration.
    pub fn apply(&self, c: &mut plant_model::PlantConfig) {
        c.vehicle = self.params;
        c.pwm_law = self.pwm_law;
        c.motors = self.motors;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_profile_is_table_1() {
        let v = VehicleProfile::default().check("vehicle.").unwrap();
        assert_eq!(v.params, VehicleParams::default());
        assert_eq!(v.pwm_law, PwmLaw::default());
        assert_eq!(v.motors, MotorParams::default());
        assert!(!v.sets_time_constant);
    }

    #[test]
    fn a_calibrated_profile_sets_plant_and_names_bad_keys() {
        let text = r#"
            name = "bench-quad"
            kappa1_n_per_rpm2 = 6.0e-9
            kappa2_nm_per_rpm2 = 5.0e-11
            pwm_slope_pct_per_rpm = 0.0011
            pwm_intercept_pct = 4.0
            rpm_min = 1500.0
            rpm_max = 20000.0
            motor_time_constant_s = 0.035
            inertia_diag_kg_m2 = [1.1e-3, 1.0e-3, 1.7e-3]
            [provenance]
            files = ["a.csv"]
            [quality]
            kappa1_r2 = 0.998
        "#;
        let p = VehicleProfile::from_toml(text).unwrap();
        let v = p.check("vehicle.").unwrap();
        assert_eq!(v.params.kappa1_n_per_rpm2, 6.0e-9);
        assert_eq!(v.params.inertia_diag_kg_m2, [1.1e-3, 1.0e-3, 1.7e-3]);
        assert_eq!(v.pwm_law.slope, 0.0011);
        assert_eq!(v.motors.rpm_min, 1500.0);
        assert!(v.sets_time_constant);
        let mut c = plant_model::PlantConfig::default();
        v.apply(&mut c);
        assert_eq!(c.motors.time_constant_s, 0.035);

        let bad = VehicleProfile {
            kappa1_n_per_rpm2: Some(-1.0),
            rpm_min: Some(30_000.0),
            inertia_diag_kg_m2: Some([1e-3, f64::NAN, 1e-3]),
            ..VehicleProfile::default()
        };
        let e = bad.check("vehicle.").unwrap_err();
        let fields: Vec<&str> = e.iter().map(|f| f.field.as_str()).collect();
        assert_eq!(
            fields,
            [
                "vehicle.kappa1_n_per_rpm2",
                "vehicle.inertia_diag_kg_m2",
                "vehicle.rpm_min"
            ]
        );
        // In a trial: as a table, or as a profile file's text (the page's file picker).
        let t: crate::config::TrialConfig =
            serde_json::from_value(serde_json::json!({"vehicle": text})).unwrap();
        assert_eq!(t.vehicle.as_ref().unwrap().kappa1_n_per_rpm2, Some(6.0e-9));
        let t: crate::config::TrialConfig = toml::from_str("[vehicle]\nmass_kg = 0.4\n").unwrap();
        assert_eq!(t.vehicle.unwrap().mass_kg, Some(0.4));
        let e = serde_json::from_value::<crate::config::TrialConfig>(
            serde_json::json!({"vehicle": {"kapa1_n_per_rpm2": 1.0}}),
        )
        .unwrap_err();
        assert!(e.to_string().contains("kapa1"), "{e}");
        let unknown = VehicleProfile::from_toml("kapa1_n_per_rpm2 = 1e-9\n").unwrap_err();
        assert!(unknown.contains("kapa1"), "{unknown}");
        // A vehicle that cannot hover inside its rotor range is refused.
        let heavy = VehicleProfile {
            mass_kg: Some(5.0),
            ..VehicleProfile::default()
        };
        assert!(
            heavy.check("vehicle.").unwrap_err()[0]
                .message
                .contains("cannot hover")
        );
    }
}
