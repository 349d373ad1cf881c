//! IMU synthesis: gyro and accelerometer as raw 16-bit counts.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::error::{ConfigError, each, finite, non_negative, positive};
use crate::math::Vec3;

/// Standard gravity: the accelerometer's "g" (its datasheet unit), not the vehicle's gravity.
pub const STANDARD_GRAVITY_M_S2: f64 = 9.806_65;

/// Gyro and accelerometer error model. `Default` is [`SensorParams::realistic`].
///
/// Each axis reads `(1 + scale_error)·truth + bias + bias_walk + white noise`, is quantised to a
/// signed 16-bit count of `full_scale / 32768` and clipped at full scale. White noise of density
/// `N` gives a per-sample standard deviation `N / sqrt(Δt)` for a sample interval `Δt`, so the
/// Allan deviation is `N / sqrt(τ)` whatever the control rate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorParams {
    /// Gyro full scale (dps); ±this maps to ±32768 counts.
    pub gyro_full_scale_dps: f64,
    /// Accelerometer full scale (g).
    pub accel_full_scale_g: f64,
    /// Gyro rate-noise spectral density (mdps/√Hz).
    pub gyro_noise_density_mdps_per_sqrt_hz: f64,
    /// Accelerometer noise spectral density (µg/√Hz).
    pub accel_noise_density_ug_per_sqrt_hz: f64,
    /// Constant gyro bias per axis (dps).
    pub gyro_bias_dps: Vec3,
    /// Constant accelerometer bias per axis (mg).
    pub accel_bias_mg: Vec3,
    /// Gyro bias random walk (dps/√s).
    pub gyro_bias_walk_dps_per_sqrt_s: f64,
    /// Accelerometer bias random walk (mg/√s).
    pub accel_bias_walk_mg_per_sqrt_s: f64,
    /// Gyro scale-factor error per axis (fraction; 0.005 = +0.5 %).
    pub gyro_scale_error: Vec3,
    /// Accelerometer scale-factor error per axis (fraction).
    pub accel_scale_error: Vec3,
}

impl Default for SensorParams {
    fn default() -> Self {
        Self::realistic()
    }
}

impl SensorParams {
    /// No noise, no bias, no scale error. Readings are still 16-bit counts (the wire carries
    /// counts); use the plant's truth output to bypass quantisation too.
    pub fn ideal() -> Self {
        Self {
            gyro_full_scale_dps: 2000.0,
            accel_full_scale_g: 16.0,
            gyro_noise_density_mdps_per_sqrt_hz: 0.0,
            accel_noise_density_ug_per_sqrt_hz: 0.0,
            gyro_bias_dps: [0.0; 3],
            accel_bias_mg: [0.0; 3],
            gyro_bias_walk_dps_per_sqrt_s: 0.0,
            accel_bias_walk_mg_per_sqrt_s: 0.0,
            gyro_scale_error: [0.0; 3],
            accel_scale_error: [0.0; 3],
        }
    }

    /// TDK InvenSense ICM-42688-P (datasheet DS-000347), typical values, low-noise mode:
    /// gyro noise 2.8 mdps/√Hz, accelerometer noise 70 µg/√Hz, zero-rate offset within the
    /// typical ±0.5 dps, zero-g offset within ±20 mg, sensitivity errors within ±0.5 %.
    /// The datasheet gives no bias random walk; the values used are the magnitudes of the
    /// rotors_simulator IMU defaults (ADIS16448: 3.9e-5 rad/s/√s, 6e-3 m/s²/√s).
    pub fn realistic() -> Self {
        Self {
            gyro_full_scale_dps: 2000.0,
            accel_full_scale_g: 16.0,
            gyro_noise_density_mdps_per_sqrt_hz: 2.8,
            accel_noise_density_ug_per_sqrt_hz: 70.0,
            gyro_bias_dps: [0.3, -0.2, 0.1],
            accel_bias_mg: [10.0, -8.0, 15.0],
            gyro_bias_walk_dps_per_sqrt_s: 2.2e-3,
            accel_bias_walk_mg_per_sqrt_s: 0.6,
            gyro_scale_error: [0.005, -0.003, 0.004],
            accel_scale_error: [-0.004, 0.005, 0.002],
        }
    }

    /// Checks full scales > 0 and finite, non-negative densities, finite biases.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("gyro_full_scale_dps", self.gyro_full_scale_dps)?;
        positive("accel_full_scale_g", self.accel_full_scale_g)?;
        non_negative(
            "gyro_noise_density_mdps_per_sqrt_hz",
            self.gyro_noise_density_mdps_per_sqrt_hz,
        )?;
        non_negative(
            "accel_noise_density_ug_per_sqrt_hz",
            self.accel_noise_density_ug_per_sqrt_hz,
        )?;
        each("gyro_bias_dps", self.gyro_bias_dps, finite)?;
        each("accel_bias_mg", self.accel_bias_mg, finite)?;
        non_negative(
            "gyro_bias_walk_dps_per_sqrt_s",
            self.gyro_bias_walk_dps_per_sqrt_s,
        )?;
        non_negative(
            "accel_bias_walk_mg_per_sqrt_s",
            self.accel_bias_walk_mg_per_sqrt_s,
        )?;
        for (field, errors) in [
            ("gyro_scale_error", self.gyro_scale_error),
            ("accel_scale_error", self.accel_scale_error),
        ] {
            for (i, e) in errors.into_iter().enumerate() {
                let field = format!("{field}[{i}]");
                finite(&field, e)?;
                if e <= -1.0 {
                    return Err(ConfigError::Invalid {
                        field,
                        reason: format!("{e} flips the axis"),
                    });
                }
            }
        }
        Ok(())
    }

    /// Size of one gyro count (rad/s).
    pub fn gyro_lsb_rad_s(&self) -> f64 {
        self.gyro_full_scale_dps.to_radians() / 32768.0
    }

    /// Size of one accelerometer count (m/s²).
    pub fn accel_lsb_m_s2(&self) -> f64 {
        self.accel_full_scale_g * STANDARD_GRAVITY_M_S2 / 32768.0
    }
}

/// One IMU reading: the raw counts the board receives, and the same counts in SI units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImuSample {
    /// Gyro, body axes, counts of `gyro_full_scale_dps / 32768`.
    pub gyro_counts: [i16; 3],
    /// Accelerometer (specific force), body axes, counts of `accel_full_scale_g / 32768`.
    pub accel_counts: [i16; 3],
    /// `gyro_counts` in rad/s.
    pub gyro_rad_s: Vec3,
    /// `accel_counts` in m/s².
    pub accel_m_s2: Vec3,
    /// Some gyro axis hit full scale.
    pub gyro_clipped: bool,
    /// Some accelerometer axis hit full scale.
    pub accel_clipped: bool,
}

/// Sensor faults in force at one instant, gathered from the schedule.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct SensorFaults {
    pub gyro_extra_bias_rad_s: Vec3,
    pub gyro_burst_std_rad_s: f64,
    pub accel_burst_std_m_s2: f64,
    /// `[gyro, accel][axis]`: output frozen at its value when the fault began.
    pub stuck: [[bool; 3]; 2],
}

/// One triad (gyro or accelerometer) in SI units.
#[derive(Debug, Clone)]
struct Triad {
    lsb: f64,
    noise_density: f64,
    bias: Vec3,
    walk_per_sqrt_s: f64,
    scale_error: Vec3,
    bias_walk: Vec3,
    held_counts: [Option<i16>; 3],
    rng: ChaCha8Rng,
}

/// The faults acting on one triad.
#[derive(Debug, Clone, Copy)]
struct TriadFault {
    extra_bias: Vec3,
    burst_std: f64,
    stuck: [bool; 3],
}

/// Time covered by a sample's white noise, and elapsed since the previous sample.
#[derive(Debug, Clone, Copy)]
struct Intervals {
    white_dt_s: f64,
    walk_dt_s: f64,
}

impl Triad {
    fn noisy(&self) -> bool {
        self.noise_density > 0.0 || self.walk_per_sqrt_s > 0.0
    }

    /// Returns counts, SI value and whether any axis clipped.
    fn sample(
        &mut self,
        truth: Vec3,
        fault: TriadFault,
        intervals: Intervals,
        burst_rng: &mut ChaCha8Rng,
    ) -> ([i16; 3], Vec3, bool) {
        let TriadFault {
            extra_bias,
            burst_std,
            stuck,
        } = fault;
        // Draws happen whenever the triad has any noise, so turning one noise term off does not
        // shift the other term's sequence; bursts use their own stream.
        let (white, walk) = if self.noisy() {
            let white: Vec3 = std::array::from_fn(|_| StandardNormal.sample(&mut self.rng));
            let walk: Vec3 = std::array::from_fn(|_| StandardNormal.sample(&mut self.rng));
            (white, walk)
        } else {
            ([0.0; 3], [0.0; 3])
        };
        let white_std = self.noise_density / intervals.white_dt_s.sqrt();
        let mut counts = [0i16; 3];
        let mut clipped = false;
        for axis in 0..3 {
            let mut value = (1.0 + self.scale_error[axis]) * truth[axis]
                + self.bias[axis]
                + self.bias_walk[axis]
                + extra_bias[axis]
                + white_std * white[axis];
            if burst_std > 0.0 {
                let n: f64 = StandardNormal.sample(burst_rng);
                value += burst_std * n;
            }
            let (c, clip) = quantise(value / self.lsb);
            clipped |= clip;
            counts[axis] = if stuck[axis] {
                *self.held_counts[axis].get_or_insert(c)
            } else {
                self.held_counts[axis] = None;
                c
            };
        }
        let walk_std = self.walk_per_sqrt_s * intervals.walk_dt_s.sqrt();
        for (bias, n) in self.bias_walk.iter_mut().zip(walk) {
            *bias += walk_std * n;
        }
        let si = std::array::from_fn(|i| f64::from(counts[i]) * self.lsb);
        (counts, si, clipped)
    }
}

/// Counts `x` rounds to, and whether it had to be clipped. NaN reads as 0 and counts as clipped:
/// a real ADC cannot emit NaN, but the plant must still say something happened.
fn quantise(x: f64) -> (i16, bool) {
    let r = x.round();
    if r.is_nan() {
        (0, true)
    } else if r >= 32767.0 {
        (i16::MAX, r > 32767.0)
    } else if r <= -32768.0 {
        (i16::MIN, r < -32768.0)
    } else {
        // In range and integral, so the cast is exact.
        (r as i16, false)
    }
}

/// The stateful IMU: biases that walk, RNG streams, stuck-axis memory.
#[derive(Debug, Clone)]
pub(crate) struct ImuModel {
    gyro: Triad,
    accel: Triad,
    burst_rng: ChaCha8Rng,
    last_sample_s: Option<f64>,
    nominal_period_s: f64,
}

/// RNG stream numbers: one per consumer so that enabling one does not change another.
pub(crate) mod streams {
    pub const GYRO: u64 = 1;
    pub const ACCEL: u64 = 2;
    pub const TURBULENCE: u64 = 3;
    pub const INITIAL_ATTITUDE: u64 = 4;
    pub const SENSOR_FAULTS: u64 = 5;
}

pub(crate) fn rng_stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

impl ImuModel {
    pub fn new(params: &SensorParams, seed: u64, nominal_period_s: f64) -> Self {
        let triad = |lsb: f64, density, bias: Vec3, walk, scale_error, stream| Triad {
            lsb,
            noise_density: density,
            bias,
            walk_per_sqrt_s: walk,
            scale_error,
            bias_walk: [0.0; 3],
            held_counts: [None; 3],
            rng: rng_stream(seed, stream),
        };
        let mg = STANDARD_GRAVITY_M_S2 * 1e-3;
        Self {
            gyro: triad(
                params.gyro_lsb_rad_s(),
                (params.gyro_noise_density_mdps_per_sqrt_hz * 1e-3).to_radians(),
                params.gyro_bias_dps.map(f64::to_radians),
                params.gyro_bias_walk_dps_per_sqrt_s.to_radians(),
                params.gyro_scale_error,
                streams::GYRO,
            ),
            accel: triad(
                params.accel_lsb_m_s2(),
                params.accel_noise_density_ug_per_sqrt_hz * 1e-3 * mg,
                params.accel_bias_mg.map(|b| b * mg),
                params.accel_bias_walk_mg_per_sqrt_s * mg,
                params.accel_scale_error,
                streams::ACCEL,
            ),
            burst_rng: rng_stream(seed, streams::SENSOR_FAULTS),
            last_sample_s: None,
            nominal_period_s,
        }
    }

    /// Samples at `time_s` for true body rate and specific force.
    pub fn sample(
        &mut self,
        time_s: f64,
        omega_body_rad_s: Vec3,
        specific_force_body_m_s2: Vec3,
        faults: &SensorFaults,
    ) -> ImuSample {
        let walk_dt = self.last_sample_s.map_or(0.0, |t| (time_s - t).max(0.0));
        // A sample's white noise is that of the interval it covers; the very first sample (or a
        // repeated one) uses the nominal control period.
        let white_dt = if walk_dt > 1e-9 {
            walk_dt
        } else {
            self.nominal_period_s
        };
        self.last_sample_s = Some(time_s);
        let intervals = Intervals {
            white_dt_s: white_dt,
            walk_dt_s: walk_dt,
        };
        let gyro_fault = TriadFault {
            extra_bias: faults.gyro_extra_bias_rad_s,
            burst_std: faults.gyro_burst_std_rad_s,
            stuck: faults.stuck[0],
        };
        let accel_fault = TriadFault {
            extra_bias: [0.0; 3],
            burst_std: faults.accel_burst_std_m_s2,
            stuck: faults.stuck[1],
        };
        let (gyro_counts, gyro_rad_s, gyro_clipped) =
            self.gyro
                .sample(omega_body_rad_s, gyro_fault, intervals, &mut self.burst_rng);
        let (accel_counts, accel_m_s2, accel_clipped) = self.accel.sample(
            specific_force_body_m_s2,
            accel_fault,
            intervals,
            &mut self.burst_rng,
        );
        ImuSample {
            gyro_counts,
            accel_counts,
            gyro_rad_s,
            accel_m_s2,
            gyro_clipped,
            accel_clipped,
        }
    }

    /// Current total gyro bias (constant + walk), rad/s: for tests and diagnostics.
    pub fn gyro_bias_rad_s(&self) -> Vec3 {
        crate::math::add3(self.gyro.bias, self.gyro.bias_walk)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn quantisation_and_clipping() {
        assert_eq!(quantise(0.49), (0, false));
        assert_eq!(quantise(-1.5), (-2, false));
        assert_eq!(quantise(32767.4), (32767, false));
        assert_eq!(quantise(40000.0), (32767, true));
        assert_eq!(quantise(-32768.0), (-32768, false));
        assert_eq!(quantise(-1e9), (-32768, true));
        assert_eq!(quantise(f64::NAN), (0, true));
    }

    #[test]
    fn ideal_sensor_reads_truth_to_one_count() {
        let p = SensorParams::ideal();
        let mut imu = ImuModel::new(&p, 7, 1e-3);
        let omega = [0.5, -1.25, 3.0];
        let f = [0.0, 0.0, 9.81];
        let s = imu.sample(0.0, omega, f, &SensorFaults::default());
        for i in 0..3 {
            assert!((s.gyro_rad_s[i] - omega[i]).abs() <= 0.5 * p.gyro_lsb_rad_s());
            assert!((s.accel_m_s2[i] - f[i]).abs() <= 0.5 * p.accel_lsb_m_s2());
        }
        // Level: +g on body z is 9.81 / (16 g / 32768) ≈ 2048.7 counts.
        assert_eq!(s.accel_counts, [0, 0, 2049]);
        // 16.384 counts per dps at 2000 dps full scale.
        assert_eq!(
            s.gyro_counts[0],
            (0.5f64.to_degrees() * 16.384).round() as i16
        );
    }

    #[test]
    fn saturation_at_full_scale() {
        let mut imu = ImuModel::new(&SensorParams::ideal(), 1, 1e-3);
        let s = imu.sample(
            0.0,
            [50.0, -50.0, 0.0],
            [0.0, 0.0, 200.0],
            &SensorFaults::default(),
        );
        assert_eq!(s.gyro_counts, [i16::MAX, i16::MIN, 0]);
        assert!(s.gyro_clipped && s.accel_clipped);
        assert_eq!(s.accel_counts[2], i16::MAX);
    }

    #[test]
    fn bias_and_scale_error_are_applied() {
        let p = SensorParams {
            gyro_full_scale_dps: 250.0,
            gyro_bias_dps: [1.0, 0.0, 0.0],
            gyro_scale_error: [0.0, 0.01, 0.0],
            ..SensorParams::ideal()
        };
        let mut imu = ImuModel::new(&p, 1, 1e-3);
        let s = imu.sample(0.0, [0.0, 2.0, 0.0], [0.0; 3], &SensorFaults::default());
        assert_relative_eq!(
            s.gyro_rad_s[0],
            1f64.to_radians(),
            epsilon = p.gyro_lsb_rad_s()
        );
        assert_relative_eq!(s.gyro_rad_s[1], 2.02, epsilon = p.gyro_lsb_rad_s());
    }

    #[test]
    fn bias_random_walk_has_the_configured_diffusion() {
        // No white noise: the total bias after T is N(0, K² T) per axis; pool axes and seeds.
        let p = SensorParams {
            gyro_bias_walk_dps_per_sqrt_s: 0.5,
            ..SensorParams::ideal()
        };
        let k = 0.5f64.to_radians();
        let (dt, steps) = (1e-2, 100); // T = 1 s
        let mut sum_sq = 0.0;
        let mut n = 0.0;
        for seed in 0..400 {
            let mut imu = ImuModel::new(&p, seed, dt);
            for i in 0..=steps {
                imu.sample(
                    f64::from(i) * dt,
                    [0.0; 3],
                    [0.0; 3],
                    &SensorFaults::default(),
                );
            }
            for b in imu.gyro_bias_rad_s() {
                sum_sq += b * b;
                n += 1.0;
            }
        }
        // 1200 samples of a chi-square variable: the variance estimate is within ~4 % (1σ).
        assert_relative_eq!(sum_sq / n, k * k * 1.0, max_relative = 0.15);
    }

    #[test]
    fn stuck_axis_holds_its_value_then_releases() {
        let mut imu = ImuModel::new(&SensorParams::ideal(), 1, 1e-3);
        let stuck = SensorFaults {
            stuck: [[false, true, false], [false; 3]],
            ..Default::default()
        };
        let a = imu.sample(0.0, [0.0, 1.0, 0.0], [0.0; 3], &stuck);
        let b = imu.sample(0.001, [0.0, 2.0, 1.0], [0.0; 3], &stuck);
        assert_eq!(a.gyro_counts[1], b.gyro_counts[1]);
        assert_ne!(a.gyro_counts[2], b.gyro_counts[2]);
        let c = imu.sample(0.002, [0.0, 2.0, 1.0], [0.0; 3], &SensorFaults::default());
        assert_ne!(c.gyro_counts[1], b.gyro_counts[1]);
    }

    #[test]
    fn validation_names_the_field() {
        let p = SensorParams {
            accel_full_scale_g: 0.0,
            ..SensorParams::realistic()
        };
        assert!(
            p.validate()
                .unwrap_err()
                .to_string()
                .starts_with("accel_full_scale_g")
        );
        let mut p = SensorParams::realistic();
        p.gyro_bias_dps[2] = f64::INFINITY;
        assert!(
            p.validate()
                .unwrap_err()
                .to_string()
                .starts_with("gyro_bias_dps[2]")
        );
        assert!(SensorParams::realistic().validate().is_ok());
        assert!(SensorParams::ideal().validate().is_ok());
    }
}
