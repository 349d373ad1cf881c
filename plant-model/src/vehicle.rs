//! Vehicle parameters (paper Table 1), the PWM law (eq. 22), the motor limits and the mixer: the
//! paper's '+' (eq. 21), or an X frame for boards that mix for one (Betaflight's `QUADX`).

use serde::{Deserialize, Serialize};

use crate::error::{ConfigError, each, finite, non_negative, positive};
use crate::math::Vec3;

/// Where the rotors sit, and so how their speeds make torque (body frame x forward, y left, z up).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Frame {
    /// The paper's '+' (eq. 21): motor 1 front (+x), 2 right (−y), 3 rear (−x), 4 left (+y) at
    /// the arm length; 1 and 3 spin counter-clockwise seen from above.
    #[default]
    Plus,
    /// An X frame in Betaflight's `QUADX` order: motor 1 rear right, 2 front right, 3 rear left,
    /// 4 front left, each at the arm length on a diagonal (so `l/√2` from both axes); 1 and 4
    /// spin counter-clockwise seen from above, 2 and 3 clockwise.
    X,
}

impl Frame {
    /// The paper's '+' (left out when a vehicle is written, so what was written before reads
    /// the same).
    pub fn is_plus(&self) -> bool {
        *self == Frame::Plus
    }
}

/// Rigid-body and rotor parameters. `Default` is the paper's Table 1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VehicleParams {
    /// Principal moments of inertia `diag(J)` about body x, y, z (kg·m²).
    pub inertia_diag_kg_m2: Vec3,
    /// Distance from the centre to each rotor axis, `l` (m).
    pub arm_length_m: f64,
    /// Mass `m` (kg); sets the hover thrust.
    pub mass_kg: f64,
    /// Thrust coefficient `κ1`: rotor thrust = κ1 w² (N/rpm²).
    pub kappa1_n_per_rpm2: f64,
    /// Drag-torque coefficient `κ2`: reaction torque = κ2 w² (N·m/rpm²).
    pub kappa2_nm_per_rpm2: f64,
    /// Gravity (m/s²). 9.81 reproduces the paper's hover speed of 12230.2 rpm.
    pub gravity_m_s2: f64,
    /// Where the rotors sit (default the paper's '+').
    #[serde(skip_serializing_if = "Frame::is_plus")]
    pub frame: Frame,
}

impl Default for VehicleParams {
    fn default() -> Self {
        Self {
            inertia_diag_kg_m2: [1.04e-3, 9.75e-4, 1.60e-3],
            arm_length_m: 0.115,
            mass_kg: 0.308,
            kappa1_n_per_rpm2: 5.05e-9,
            kappa2_nm_per_rpm2: 4.70e-11,
            gravity_m_s2: 9.81,
            frame: Frame::Plus,
        }
    }
}

impl VehicleParams {
    /// Parses a (possibly partial) TOML table; missing fields take Table 1 values, unknown ones
    /// are refused. The result is validated.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let params: Self = toml::from_str(text).map_err(|e| ConfigError::toml(&e))?;
        params.validate()?;
        Ok(params)
    }

    /// Checks that every number is finite and every physical constant positive.
    pub fn validate(&self) -> Result<(), ConfigError> {
        each("inertia_diag_kg_m2", self.inertia_diag_kg_m2, positive)?;
        positive("arm_length_m", self.arm_length_m)?;
        positive("mass_kg", self.mass_kg)?;
        positive("kappa1_n_per_rpm2", self.kappa1_n_per_rpm2)?;
        positive("kappa2_nm_per_rpm2", self.kappa2_nm_per_rpm2)?;
        positive("gravity_m_s2", self.gravity_m_s2)?;
        Ok(())
    }

    /// Rotor speed at which four rotors carry the weight: `sqrt(m g / 4κ1)` (rpm).
    pub fn hover_rpm(&self) -> f64 {
        (self.mass_kg * self.gravity_m_s2 / (4.0 * self.kappa1_n_per_rpm2)).sqrt()
    }

    /// Total thrust at hover, `m g` (N).
    pub fn hover_thrust_n(&self) -> f64 {
        self.mass_kg * self.gravity_m_s2
    }
}

/// The calibrated ESC law `Pw = slope·w + intercept` (eq. 22), duty in percent.
///
/// The paper prints slope 0.001008 and intercept 5.004; read as duty percent the hover speed
/// 12230.2 rpm is Pw ≈ 17.33 %. They are calibration constants of a given ESC, so a rig file may
/// override them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PwmLaw {
    /// %/rpm.
    pub slope: f64,
    /// % (the duty at which the rotor would stop).
    pub intercept: f64,
}

impl Default for PwmLaw {
    fn default() -> Self {
        Self {
            slope: 0.001008,
            intercept: 5.004,
        }
    }
}

impl PwmLaw {
    /// Checks slope > 0 and a finite intercept.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("slope", self.slope)?;
        finite("intercept", self.intercept)?;
        Ok(())
    }

    /// Duty (%) that commands `rpm`.
    #[inline]
    pub fn pwm_from_rpm(&self, rpm: f64) -> f64 {
        self.slope * rpm + self.intercept
    }

    /// Rotor speed (rpm) that a duty of `pwm_pct` commands: the inverse of eq. 22.
    #[inline]
    pub fn rpm_from_pwm(&self, pwm_pct: f64) -> f64 {
        (pwm_pct - self.intercept) / self.slope
    }
}

/// ESC/motor dynamics: first-order lag and speed limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotorParams {
    /// Time constant of the rotor-speed lag (s); 0 makes the rotor follow its command at once.
    ///
    /// Default 0.02 s: between the spin-up (0.0125 s) and spin-down (0.025 s) time constants of
    /// the first-order motor model in ETH's RotorS simulator (also Gazebo's
    /// `MulticopterMotorModel` defaults), used for vehicles of the paper's size class. A slower
    /// 0.05 s lag (AscTec Hummingbird, `k_m = 20 s⁻¹`) is a plausible upper bound; at 1 kHz it
    /// destabilises both CLF controllers, which is worth knowing, so the knob is per trial
    /// (`motor_time_constant_s`).
    #[serde(alias = "time_constant_secs")]
    pub time_constant_s: f64,
    /// Lowest rotor speed the ESC produces (rpm).
    pub rpm_min: f64,
    /// Highest rotor speed (rpm). Default 17300 ≈ √2 × hover: each rotor can give twice its hover
    /// thrust, and the largest roll torque at hover thrust is `2 l κ1 w_h²` ≈ 0.17 N·m.
    pub rpm_max: f64,
}

impl Default for MotorParams {
    fn default() -> Self {
        Self {
            time_constant_s: 0.02,
            rpm_min: 0.0,
            rpm_max: 17_300.0,
        }
    }
}

impl MotorParams {
    /// Checks a non-negative time constant and `0 <= rpm_min < rpm_max`, all finite.
    pub fn validate(&self) -> Result<(), ConfigError> {
        non_negative("time_constant_s", self.time_constant_s)?;
        non_negative("rpm_min", self.rpm_min)?;
        positive("rpm_max", self.rpm_max)?;
        if self.rpm_max <= self.rpm_min {
            return Err(ConfigError::Invalid {
                field: "rpm_max".into(),
                reason: format!(
                    "must exceed rpm_min = {}, got {}",
                    self.rpm_min, self.rpm_max
                ),
            });
        }
        Ok(())
    }
}

/// Thrust and body torque from the four rotor speeds: the '+' mixer of eq. 21, or the X frame's.
///
/// Motors are 0-based here (`w[0]` is motor 1 of the [`Frame`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mixer {
    kappa1: f64,
    /// `l κ1` for '+'; `(l/√2) κ1` for X, each rotor's distance from the axis it turns about.
    arm_kappa1: f64,
    kappa2: f64,
    frame: Frame,
}

impl Mixer {
    /// The mixer of `vehicle`.
    pub fn new(vehicle: &VehicleParams) -> Self {
        let arm = match vehicle.frame {
            Frame::Plus => vehicle.arm_length_m,
            Frame::X => vehicle.arm_length_m * std::f64::consts::FRAC_1_SQRT_2,
        };
        Self {
            kappa1: vehicle.kappa1_n_per_rpm2,
            arm_kappa1: arm * vehicle.kappa1_n_per_rpm2,
            kappa2: vehicle.kappa2_nm_per_rpm2,
            frame: vehicle.frame,
        }
    }

    /// '+', eq. (21): `fT = κ1 Σ w_i²`, `τ1 = lκ1(w4² − w2²)`, `τ2 = lκ1(w3² − w1²)`,
    /// `τ3 = κ2(−w1² + w2² − w3² + w4²)`. X: with `a = l/√2`, `τ1 = aκ1(−w1² − w2² + w3² + w4²)`
    /// (left pair up rolls right wing down), `τ2 = aκ1(w1² − w2² + w3² − w4²)` (rear pair up
    /// pitches nose down), `τ3 = κ2(−w1² + w2² + w3² − w4²)`. Input is `w_i²` (rpm²) scaled by
    /// each rotor's effectiveness.
    #[inline]
    pub fn thrust_torque(&self, w_sq: [f64; 4]) -> (f64, Vec3) {
        let [s1, s2, s3, s4] = w_sq;
        let thrust_n = self.kappa1 * (s1 + s2 + s3 + s4);
        let (ak, k2) = (self.arm_kappa1, self.kappa2);
        let torque_body_nm = match self.frame {
            Frame::Plus => [ak * (s4 - s2), ak * (s3 - s1), k2 * (-s1 + s2 - s3 + s4)],
            Frame::X => [
                ak * (-s1 - s2 + s3 + s4),
                ak * (s1 - s2 + s3 - s4),
                k2 * (-s1 + s2 + s3 - s4),
            ],
        };
        (thrust_n, torque_body_nm)
    }

    /// Body torque of rotor speeds `rpm`, each rotor scaled by `effectiveness` (1 = healthy).
    #[inline]
    pub fn torque_of_rpm(&self, rpm: [f64; 4], effectiveness: [f64; 4]) -> (f64, Vec3) {
        self.thrust_torque(std::array::from_fn(|i| effectiveness[i] * rpm[i] * rpm[i]))
    }

    /// The inverse of eq. (21): the `w_i²` that give `thrust_n` and `torque_body_nm` exactly.
    /// Entries may be negative when the request is out of the rotors' reach.
    pub fn inverse(&self, thrust_n: f64, torque_body_nm: Vec3) -> [f64; 4] {
        let a = thrust_n / self.kappa1;
        let b = torque_body_nm[0] / self.arm_kappa1;
        let c = torque_body_nm[1] / self.arm_kappa1;
        let d = torque_body_nm[2] / self.kappa2;
        if self.frame == Frame::X {
            // The X rows are orthogonal, each of squared length 4: the inverse is the transpose / 4.
            return [
                0.25 * (a - b + c - d),
                0.25 * (a - b - c + d),
                0.25 * (a + b + c + d),
                0.25 * (a + b - c - d),
            ];
        }
        let even = 0.5 * (a + d); // w2² + w4²
        let odd = 0.5 * (a - d); // w1² + w3²
        [
            0.5 * (odd - c),
            0.5 * (even - b),
            0.5 * (odd + c),
            0.5 * (even + b),
        ]
    }
}

/// Body torque that PWM offsets `delta_pwm_pct` (per motor, 0-based) produce about hover,
/// through eq. 22 and eq. 21: `mixer(w_h + ΔPw/slope) − mixer(w_h)`.
///
/// This is how the ideal actuator model turns the paper's pseudo-disturbance into a torque.
pub fn pwm_offset_torque_at_hover(
    vehicle: &VehicleParams,
    law: &PwmLaw,
    delta_pwm_pct: [f64; 4],
) -> Vec3 {
    let mixer = Mixer::new(vehicle);
    let w_h = vehicle.hover_rpm();
    let rpm = std::array::from_fn(|i| w_h + delta_pwm_pct[i] / law.slope);
    let (_, disturbed) = mixer.torque_of_rpm(rpm, [1.0; 4]);
    let (_, hover) = mixer.torque_of_rpm([w_h; 4], [1.0; 4]);
    crate::math::sub3(disturbed, hover)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// `"parameters"` of the committed checkpoint fixture (docs/controller.md §13).
    fn fixture_parameter<T: serde::de::DeserializeOwned>(name: &str) -> T {
        let text = include_str!("../../firmware/core/tests/fixtures/checkpoints.json");
        let fixture: serde_json::Value = serde_json::from_str(text).unwrap();
        serde_json::from_value(fixture["parameters"][name].clone())
            .unwrap_or_else(|e| panic!("fixture parameters.{name}: {e}"))
    }

    #[test]
    fn hover_matches_the_paper() {
        let v = VehicleParams::default();
        // The fixture's vehicle is Table 1's, and its "hover_rpm" is sqrt(m g / 4κ1).
        let inertia: Vec3 = fixture_parameter("J");
        assert_eq!(v.inertia_diag_kg_m2, inertia);
        let hover_rpm: f64 = fixture_parameter("hover_rpm");
        assert_relative_eq!(v.hover_rpm(), hover_rpm, max_relative = 1e-12);
        // docs/controller.md §4: hover is Pw ≈ 17.3 %.
        assert_relative_eq!(
            PwmLaw::default().pwm_from_rpm(v.hover_rpm()),
            17.332,
            epsilon = 1e-3
        );
    }

    #[test]
    fn pwm_law_round_trips() {
        let law = PwmLaw::default();
        for rpm in [0.0, 5000.0, 12230.2, 17300.0] {
            assert_relative_eq!(law.rpm_from_pwm(law.pwm_from_rpm(rpm)), rpm, epsilon = 1e-9);
        }
    }

    #[test]
    fn mixer_after_inverse_mixer_is_the_identity() {
        let v = VehicleParams::default();
        let mixer = Mixer::new(&v);
        let cases = [
            (v.hover_thrust_n(), [0.0, 0.0, 0.0]),
            (v.hover_thrust_n(), [0.0113, -0.02, 1.5e-3]),
            (1.7, [-0.1, 0.05, -4e-3]),
            (4.0, [0.17, 0.17, 0.01]),
        ];
        for (thrust, torque) in cases {
            let w_sq = mixer.inverse(thrust, torque);
            let (f, t) = mixer.thrust_torque(w_sq);
            assert_relative_eq!(f, thrust, max_relative = 1e-12);
            for i in 0..3 {
                assert_relative_eq!(t[i], torque[i], epsilon = 1e-15, max_relative = 1e-12);
            }
        }
        // And the other way round, from rotor speeds.
        let w_sq = [1.1e8, 1.6e8, 1.3e8, 1.9e8];
        let (f, t) = mixer.thrust_torque(w_sq);
        let back = mixer.inverse(f, t);
        for i in 0..4 {
            assert_relative_eq!(back[i], w_sq[i], max_relative = 1e-12);
        }
    }

    #[test]
    fn the_x_frames_mixer_inverts_and_each_pair_turns_the_way_its_place_says() {
        let v = VehicleParams {
            frame: Frame::X,
            ..VehicleParams::default()
        };
        let mixer = Mixer::new(&v);
        for (thrust, torque) in [(3.0, [0.0113, -0.02, 1.5e-3]), (1.7, [-0.1, 0.05, -4e-3])] {
            let (f, t) = mixer.thrust_torque(mixer.inverse(thrust, torque));
            assert_relative_eq!(f, thrust, max_relative = 1e-12);
            for i in 0..3 {
                assert_relative_eq!(t[i], torque[i], epsilon = 1e-15, max_relative = 1e-12);
            }
        }
        let h = 1.0e8;
        let push = |i: usize| {
            let mut s = [h; 4];
            s[i] += 1.0e7;
            mixer.thrust_torque(s).1
        };
        // 1 rear right, 2 front right, 3 rear left, 4 front left (x forward, y left, z up).
        let [rr, fr, rl, fl] = [push(0), push(1), push(2), push(3)];
        // A left rotor rolls the right wing down (+x), a right one the other way.
        assert!(rl[0] > 0.0 && fl[0] > 0.0 && rr[0] < 0.0 && fr[0] < 0.0);
        // A rear rotor pitches the nose down (+y about the left axis), a front one up.
        assert!(rr[1] > 0.0 && rl[1] > 0.0 && fr[1] < 0.0 && fl[1] < 0.0);
        // 1 and 4 spin counter-clockwise: their reaction turns the body clockwise (−z).
        assert!(rr[2] < 0.0 && fl[2] < 0.0 && fr[2] > 0.0 && rl[2] > 0.0);
        // Each rotor sits l/√2 from both axes.
        let lever = v.arm_length_m * std::f64::consts::FRAC_1_SQRT_2 * v.kappa1_n_per_rpm2 * 1.0e7;
        assert_relative_eq!(rl[0], lever, max_relative = 1e-12);
        assert_relative_eq!(rl[1], lever, max_relative = 1e-12);
        // The '+' frame is unchanged by the field, and neither writes it.
        let plus = Mixer::new(&VehicleParams::default());
        assert_eq!(plus.thrust_torque([h, h, h, h + 1.0e7]).1[1], 0.0);
        let text = toml::to_string(&VehicleParams::default()).unwrap();
        assert!(!text.contains("frame"), "{text}");
        assert!(toml::to_string(&v).unwrap().contains("frame = \"x\""));
        assert_eq!(
            VehicleParams::from_toml_str("frame = \"x\"").unwrap().frame,
            Frame::X
        );
    }

    #[test]
    fn largest_roll_torque_at_hover_thrust_is_about_0_17_nm() {
        // docs/controller.md §4: the most roll torque at hover thrust is 2lκ1w_h² ≈ 0.17 N·m —
        // motor 2 stopped, motor 4 at √2·w_h, motors 1 and 3 at hover.
        let v = VehicleParams::default();
        let m = MotorParams::default();
        let w_h = v.hover_rpm();
        let w4 = (2.0 * w_h * w_h).sqrt();
        assert!(w4 <= m.rpm_max, "rpm_max {} below √2·hover {w4}", m.rpm_max);
        let (f, t) = Mixer::new(&v).torque_of_rpm([w_h, m.rpm_min, w_h, w4], [1.0; 4]);
        assert_relative_eq!(f, v.hover_thrust_n(), max_relative = 1e-12);
        assert_relative_eq!(t[0], 0.17, epsilon = 0.005);
    }

    #[test]
    fn paper_pseudo_disturbance_as_hover_torque() {
        // The fixture's d_exp1_pair (ΔPw = +0.4 on motor 4, −0.4 on motor 2) and d_exp2_pair
        // (±0.5); d_exp1_single / d_exp2_single (+0.4 / +0.5 on motor 4 only); docs/controller.md
        // §12–§13.
        let v = VehicleParams::default();
        let law = PwmLaw::default();
        let cases = [
            ([0.0, -0.4, 0.0, 0.4], "d_exp1_pair"),
            ([0.0, -0.5, 0.0, 0.5], "d_exp2_pair"),
            ([0.0, 0.0, 0.0, 0.4], "d_exp1_single"),
            ([0.0, 0.0, 0.0, 0.5], "d_exp2_single"),
        ];
        for (offsets, name) in cases {
            let want: Vec3 = fixture_parameter(name);
            let got = pwm_offset_torque_at_hover(&v, &law, offsets);
            for i in 0..3 {
                assert!(
                    approx::relative_eq!(got[i], want[i], epsilon = 1e-15, max_relative = 1e-9),
                    "{name}[{i}]: {:e} against the fixture's {:e}",
                    got[i],
                    want[i]
                );
            }
        }
    }

    #[test]
    fn validation_names_the_field() {
        let mut v = VehicleParams::default();
        v.inertia_diag_kg_m2[1] = -1e-3;
        let err = v.validate().unwrap_err();
        assert_eq!(
            err,
            ConfigError::NotPositive {
                field: "inertia_diag_kg_m2[1]".into(),
                value: -1e-3
            }
        );
        let v = VehicleParams {
            kappa2_nm_per_rpm2: f64::NAN,
            ..VehicleParams::default()
        };
        assert!(
            v.validate()
                .unwrap_err()
                .to_string()
                .contains("kappa2_nm_per_rpm2")
        );

        let m = MotorParams {
            rpm_min: 9000.0,
            rpm_max: 8000.0,
            ..MotorParams::default()
        };
        assert!(m.validate().unwrap_err().to_string().starts_with("rpm_max"));
        let law = PwmLaw {
            slope: 0.0,
            ..PwmLaw::default()
        };
        assert!(law.validate().unwrap_err().to_string().starts_with("slope"));
    }

    #[test]
    fn toml_overrides_some_fields_and_refuses_unknown_ones() {
        let v =
            VehicleParams::from_toml_str("mass_kg = 0.5\ninertia_diag_kg_m2 = [1e-3, 1e-3, 2e-3]")
                .unwrap();
        assert_eq!(v.mass_kg, 0.5);
        assert_eq!(v.arm_length_m, 0.115);
        assert_eq!(v.inertia_diag_kg_m2, [1e-3, 1e-3, 2e-3]);
        assert_eq!(
            VehicleParams::from_toml_str("").unwrap(),
            VehicleParams::default()
        );

        let err = VehicleParams::from_toml_str("mass = 0.5").unwrap_err();
        assert!(matches!(err, ConfigError::Toml { .. }), "{err}");
        assert!(err.to_string().contains("mass"), "{err}");

        let err = VehicleParams::from_toml_str("arm_length_m = -0.1").unwrap_err();
        assert_eq!(
            err,
            ConfigError::NotPositive {
                field: "arm_length_m".into(),
                value: -0.1
            }
        );
    }
}
