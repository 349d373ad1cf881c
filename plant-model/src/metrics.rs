//! Metrics of a trajectory, with the one set of definitions used everywhere in hilrig.

use serde::{Deserialize, Serialize};

use crate::events::TIME_EPS_S;
use crate::math::{Quat, Vec3, attitude_error_deg, euler_zyx_deg, norm3};

/// The error band for [`Metrics::settle_time_s`] (degrees).
pub const SETTLE_BAND_DEG: f64 = 2.0;
/// Roll or pitch beyond this (degrees) is a crash.
pub const CRASH_TILT_DEG: f64 = 60.0;

/// Metrics from the onset to the end of a trial.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Largest geodesic attitude error `2·atan2(|r|, |r0|)` (degrees).
    pub peak_error_deg: f64,
    /// Time from the onset until the error stays within 2° to the end (s); `None` if it is
    /// outside the band at the last sample, or the trial crashed.
    pub settle_time_s: Option<f64>,
    /// `sqrt(Σ e² T / Σ T)` of the attitude error (degrees).
    pub rms_error_deg: f64,
    /// Control effort `Σ ‖τ‖² T` of the commanded torque (N²·m²·s).
    pub effort: f64,
    /// Largest `‖τ‖` commanded (N·m).
    pub max_torque_nm: f64,
    /// |roll| or |pitch| exceeded 60°, or the state went non-finite.
    pub crashed: bool,
    /// Time of the crash (s, trial time), if any.
    pub crash_time_s: Option<f64>,
    /// Total time with a saturated actuator (s).
    pub saturated_s: f64,
    /// Samples that counted (from the onset on, up to a crash).
    pub samples: u64,
}

/// Accumulates [`Metrics`] one control period at a time; O(1) memory.
#[derive(Debug, Clone, PartialEq)]
pub struct MetricsAccumulator {
    onset_s: f64,
    peak_error_deg: f64,
    sum_sq_error_dt: f64,
    sum_dt: f64,
    effort: f64,
    max_torque_nm: f64,
    saturated_s: f64,
    /// Onset-relative time of the first sample of the current in-band run.
    in_band_since_s: Option<f64>,
    crash_time_s: Option<f64>,
    samples: u64,
}

impl MetricsAccumulator {
    /// Metrics count samples with `time_s >= onset_s`; crashes count at any time.
    pub fn new(onset_s: f64) -> Self {
        Self {
            onset_s,
            peak_error_deg: 0.0,
            sum_sq_error_dt: 0.0,
            sum_dt: 0.0,
            effort: 0.0,
            max_torque_nm: 0.0,
            saturated_s: 0.0,
            in_band_since_s: None,
            crash_time_s: None,
            samples: 0,
        }
    }

    /// One period: the state `q`, `omega` at `time_s`, the torque the controller commanded
    /// for the period of length `dt_s` that starts there, and whether an actuator saturated.
    /// Ignored once the trial has crashed.
    pub fn push(
        &mut self,
        time_s: f64,
        q: Quat,
        omega: Vec3,
        commanded_torque_nm: Vec3,
        saturated: bool,
        dt_s: f64,
    ) {
        if self.crash_time_s.is_some() {
            return;
        }
        let finite = q.iter().chain(&omega).all(|x| x.is_finite());
        let [roll, pitch, _] = euler_zyx_deg(q);
        if !finite || roll.abs() > CRASH_TILT_DEG || pitch.abs() > CRASH_TILT_DEG {
            self.crash_time_s = Some(time_s);
            self.in_band_since_s = None;
            return;
        }
        if time_s + TIME_EPS_S < self.onset_s {
            return;
        }
        self.samples += 1;
        let error_deg = attitude_error_deg(q);
        self.peak_error_deg = self.peak_error_deg.max(error_deg);
        self.sum_sq_error_dt += error_deg * error_deg * dt_s;
        self.sum_dt += dt_s;
        let torque_norm = norm3(commanded_torque_nm);
        if torque_norm.is_finite() {
            self.effort += torque_norm * torque_norm * dt_s;
            self.max_torque_nm = self.max_torque_nm.max(torque_norm);
        } else {
            self.max_torque_nm = f64::INFINITY;
            self.effort = f64::INFINITY;
        }
        if saturated {
            self.saturated_s += dt_s;
        }
        if error_deg <= SETTLE_BAND_DEG {
            self.in_band_since_s
                .get_or_insert((time_s - self.onset_s).max(0.0));
        } else {
            self.in_band_since_s = None;
        }
    }

    /// Whether the trial has crashed (the engine stops it).
    pub fn crashed(&self) -> bool {
        self.crash_time_s.is_some()
    }

    /// The metrics so far.
    pub fn finish(&self) -> Metrics {
        let crashed = self.crashed();
        Metrics {
            peak_error_deg: self.peak_error_deg,
            settle_time_s: if crashed { None } else { self.in_band_since_s },
            rms_error_deg: if self.sum_dt > 0.0 {
                (self.sum_sq_error_dt / self.sum_dt).sqrt()
            } else {
                0.0
            },
            effort: self.effort,
            max_torque_nm: self.max_torque_nm,
            crashed,
            crash_time_s: self.crash_time_s,
            saturated_s: self.saturated_s,
            samples: self.samples,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{Q_HOVER, quat_from_axis_angle};
    use approx::assert_relative_eq;

    fn roll_q(deg: f64) -> Quat {
        quat_from_axis_angle([1.0, 0.0, 0.0], deg.to_radians())
    }

    #[test]
    fn exponential_decay_has_the_analytic_metrics() {
        // e(t) = 10° e^(−t) from the onset at 0.5 s, T = 1 ms, 5 s long.
        let dt = 1e-3;
        let onset = 0.5;
        let mut m = MetricsAccumulator::new(onset);
        for k in 0..5500 {
            let t = f64::from(k) * dt;
            let e = if t < onset {
                0.0
            } else {
                10.0 * (-(t - onset)).exp()
            };
            m.push(t, roll_q(e), [0.0; 3], [3e-3, 4e-3, 0.0], k % 2 == 0, dt);
        }
        let r = m.finish();
        assert_relative_eq!(r.peak_error_deg, 10.0, epsilon = 1e-9);
        // Stays below 2° from t − onset = ln 5 on (to one sample).
        let settle = r.settle_time_s.unwrap();
        assert!((settle - 5f64.ln()).abs() <= dt, "{settle}");
        // RMS of 10 e^(−t) over [0, 5]: sqrt(100 (1 − e^(−10)) / 2 / 5), left Riemann sum.
        let want = (100.0 * (1.0 - (-10f64).exp()) / 2.0 / 5.0).sqrt();
        assert_relative_eq!(r.rms_error_deg, want, max_relative = 2e-3);
        assert_relative_eq!(r.effort, 25e-6 * 5.0, max_relative = 1e-9);
        assert_relative_eq!(r.max_torque_nm, 5e-3, max_relative = 1e-12);
        assert_relative_eq!(r.saturated_s, 2.5, epsilon = 1e-9);
        assert_eq!(r.samples, 5000);
        assert!(!r.crashed);
    }

    #[test]
    fn leaving_the_band_resets_settling_and_ending_outside_means_none() {
        let mut m = MetricsAccumulator::new(0.0);
        for (k, e) in [5.0, 1.0, 1.0, 3.0, 1.0, 1.0].into_iter().enumerate() {
            m.push(k as f64 * 0.1, roll_q(e), [0.0; 3], [0.0; 3], false, 0.1);
        }
        assert_relative_eq!(m.finish().settle_time_s.unwrap(), 0.4, epsilon = 1e-12);
        m.push(0.6, roll_q(2.5), [0.0; 3], [0.0; 3], false, 0.1);
        assert_eq!(m.finish().settle_time_s, None);

        let mut always = MetricsAccumulator::new(1.0);
        always.push(1.0, Q_HOVER, [0.0; 3], [0.0; 3], false, 0.1);
        assert_eq!(always.finish().settle_time_s, Some(0.0));
    }

    #[test]
    fn crashes_on_tilt_or_non_finite_state_and_stops_counting() {
        let mut m = MetricsAccumulator::new(0.0);
        m.push(0.0, roll_q(59.0), [0.0; 3], [0.0; 3], false, 0.1);
        assert!(!m.crashed());
        m.push(
            0.1,
            quat_from_axis_angle([0.0, 1.0, 0.0], 61f64.to_radians()),
            [0.0; 3],
            [0.0; 3],
            false,
            0.1,
        );
        assert!(m.crashed());
        m.push(0.2, Q_HOVER, [0.0; 3], [0.0; 3], false, 0.1);
        let r = m.finish();
        assert_eq!(
            (r.crashed, r.crash_time_s, r.settle_time_s, r.samples),
            (true, Some(0.1), None, 1)
        );

        let mut m = MetricsAccumulator::new(0.0);
        m.push(0.0, Q_HOVER, [f64::NAN, 0.0, 0.0], [0.0; 3], false, 0.1);
        assert!(m.crashed());
        // A large yaw alone is no crash.
        let mut m = MetricsAccumulator::new(0.0);
        m.push(
            0.0,
            quat_from_axis_angle([0.0, 0.0, 1.0], 120f64.to_radians()),
            [0.0; 3],
            [0.0; 3],
            false,
            0.1,
        );
        assert!(!m.crashed());
    }
}
