//! The schedule at run time: what acts at a given instant.

use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::events::{Event, ImuSensor, TIME_EPS_S};
use crate::math::{Vec3, add3, scale3};
use crate::sensors::{STANDARD_GRAVITY_M_S2, SensorFaults, rng_stream, streams};

/// A torque event reduced to what the per-substep loop needs.
#[derive(Debug, Clone, Copy)]
enum TorqueShape {
    Rect(Vec3),
    Ramp {
        torque_body_nm: Vec3,
        rise_s: f64,
    },
    Sine {
        amplitude_body_nm: Vec3,
        omega_rad_s: f64,
        phase_rad: f64,
    },
}

#[derive(Debug, Clone, Copy)]
struct TorqueEvent {
    start_s: f64,
    end_s: f64,
    shape: TorqueShape,
}

#[derive(Debug, Clone, Copy)]
struct TurbulenceState {
    start_s: f64,
    end_s: f64,
    rms_torque_body_nm: Vec3,
    correlation_time_s: f64,
    /// None until the process starts, and again after it ends.
    value_body_nm: Option<Vec3>,
}

#[inline]
fn within(t: f64, start: f64, end: f64) -> bool {
    t + TIME_EPS_S >= start && t + TIME_EPS_S < end
}

/// The validated schedule, split by what each event acts on.
#[derive(Debug, Clone)]
pub(crate) struct Disturbances {
    torques: Vec<TorqueEvent>,
    turbulence: Vec<TurbulenceState>,
    /// The remaining events (PWM, motor, sensor); evaluated once per period or sample.
    others: Vec<Event>,
    turbulence_rng: ChaCha8Rng,
}

impl Disturbances {
    pub fn new(events: &[Event], seed: u64) -> Self {
        let mut d = Self {
            torques: Vec::new(),
            turbulence: Vec::new(),
            others: Vec::new(),
            turbulence_rng: rng_stream(seed, streams::TURBULENCE),
        };
        for event in events {
            d.push(event);
        }
        d
    }

    /// Add one event (at the start, or while the trial flies: an injected disturbance).
    pub fn push(&mut self, event: &Event) {
        let (start_s, end_s) = event.window();
        let shape = match *event {
            Event::TorquePulse { torque_body_nm, .. }
            | Event::TorqueStep { torque_body_nm, .. }
            | Event::TorqueConstant { torque_body_nm, .. } => {
                Some(TorqueShape::Rect(torque_body_nm))
            }
            Event::TorqueRamp {
                torque_body_nm,
                duration_s,
                ..
            } => Some(TorqueShape::Ramp {
                torque_body_nm,
                rise_s: duration_s,
            }),
            Event::TorqueSine {
                amplitude_body_nm,
                frequency_hz,
                phase_rad,
                ..
            } => Some(TorqueShape::Sine {
                amplitude_body_nm,
                omega_rad_s: std::f64::consts::TAU * frequency_hz,
                phase_rad,
            }),
            _ => None,
        };
        if let Some(shape) = shape {
            self.torques.push(TorqueEvent {
                start_s,
                end_s,
                shape,
            });
        } else if let Event::Turbulence {
            rms_torque_body_nm,
            correlation_time_s,
            ..
        } = *event
        {
            self.turbulence.push(TurbulenceState {
                start_s,
                end_s,
                rms_torque_body_nm,
                correlation_time_s,
                value_body_nm: None,
            });
        } else {
            self.others.push(event.clone());
        }
    }

    /// Sum of the deterministic torque events at `t_s` (body, N·m).
    #[inline]
    pub fn scheduled_torque(&self, t_s: f64) -> Vec3 {
        let mut sum = [0.0; 3];
        for e in &self.torques {
            if !within(t_s, e.start_s, e.end_s) {
                continue;
            }
            let value = match e.shape {
                TorqueShape::Rect(torque) => torque,
                TorqueShape::Ramp {
                    torque_body_nm,
                    rise_s,
                } => scale3(torque_body_nm, ((t_s - e.start_s) / rise_s).clamp(0.0, 1.0)),
                TorqueShape::Sine {
                    amplitude_body_nm,
                    omega_rad_s,
                    phase_rad,
                } => scale3(
                    amplitude_body_nm,
                    (omega_rad_s * (t_s - e.start_s) + phase_rad).sin(),
                ),
            };
            sum = add3(sum, value);
        }
        sum
    }

    /// Advances the turbulence over a period `[t_s, t_s + dt_s)` and returns the torque
    /// held over it. Exact discretisation of the Gauss–Markov process, so its statistics do not
    /// depend on the control rate; it starts from its stationary distribution.
    pub fn turbulence_torque(&mut self, t_s: f64, dt_s: f64) -> Vec3 {
        let mut sum = [0.0; 3];
        for state in &mut self.turbulence {
            if !within(t_s, state.start_s, state.end_s) {
                state.value_body_nm = None;
                continue;
            }
            let rng = &mut self.turbulence_rng;
            let n: Vec3 = std::array::from_fn(|_| StandardNormal.sample(&mut *rng));
            let sigma = state.rms_torque_body_nm;
            let value = match state.value_body_nm {
                None => std::array::from_fn(|i| sigma[i] * n[i]),
                Some(x) => {
                    let a = (-dt_s / state.correlation_time_s).exp();
                    let b = (1.0 - a * a).sqrt();
                    std::array::from_fn(|i| a * x[i] + b * sigma[i] * n[i])
                }
            };
            state.value_body_nm = Some(value);
            sum = add3(sum, value);
        }
        sum
    }

    /// PWM offsets (duty percent, 0-based motors) at `t_s`.
    pub fn pwm_offsets(&self, t_s: f64) -> [f64; 4] {
        let mut out = [0.0; 4];
        for event in &self.others {
            if let Event::PwmOffset { offsets, .. } = event
                && event.active_at(t_s)
            {
                for o in offsets {
                    if let Some(slot) = out.get_mut(usize::from(o.motor).wrapping_sub(1)) {
                        *slot += o.delta_pct;
                    }
                }
            }
        }
        out
    }

    /// Thrust (and drag) effectiveness of each rotor at `t_s`; 1 = healthy.
    pub fn motor_effectiveness(&self, t_s: f64) -> [f64; 4] {
        let mut out = [1.0; 4];
        for event in &self.others {
            if let Event::MotorLoss {
                motor,
                remaining_thrust_fraction,
                ..
            } = *event
                && event.active_at(t_s)
                && let Some(slot) = out.get_mut(usize::from(motor).wrapping_sub(1))
            {
                *slot *= remaining_thrust_fraction;
            }
        }
        out
    }

    /// Sensor faults in force at `t_s`.
    pub fn sensor_faults(&self, t_s: f64) -> SensorFaults {
        let mut faults = SensorFaults::default();
        for event in &self.others {
            if !event.active_at(t_s) {
                continue;
            }
            match *event {
                Event::GyroBiasStep { bias_dps, .. } => {
                    faults.gyro_extra_bias_rad_s =
                        add3(faults.gyro_extra_bias_rad_s, bias_dps.map(f64::to_radians));
                }
                Event::NoiseBurst {
                    gyro_std_dps,
                    accel_std_mg,
                    ..
                } => {
                    // Independent bursts add in variance.
                    faults.gyro_burst_std_rad_s =
                        faults.gyro_burst_std_rad_s.hypot(gyro_std_dps.to_radians());
                    faults.accel_burst_std_m_s2 = faults
                        .accel_burst_std_m_s2
                        .hypot(accel_std_mg * 1e-3 * STANDARD_GRAVITY_M_S2);
                }
                Event::StuckAxis { sensor, axis, .. } => {
                    let triad = usize::from(sensor == ImuSensor::Accel);
                    faults.stuck[triad][axis.index()] = true;
                }
                _ => {}
            }
        }
        faults
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::events::{Axis, MotorOffset};
    use approx::assert_relative_eq;

    #[test]
    fn torque_shapes() {
        let d = Disturbances::new(
            &[
                Event::TorquePulse {
                    start_s: 1.0,
                    duration_s: 0.5,
                    torque_body_nm: [1.0, 0.0, 0.0],
                },
                Event::TorqueRamp {
                    start_s: 2.0,
                    duration_s: 1.0,
                    torque_body_nm: [0.0, 2.0, 0.0],
                },
                Event::TorqueSine {
                    start_s: 0.0,
                    duration_s: Some(1.0),
                    amplitude_body_nm: [0.0, 0.0, 3.0],
                    frequency_hz: 1.0,
                    phase_rad: 0.0,
                },
            ],
            1,
        );
        assert_eq!(d.scheduled_torque(0.99)[0], 0.0);
        assert_eq!(d.scheduled_torque(1.0)[0], 1.0);
        assert_eq!(d.scheduled_torque(1.5)[0], 0.0);
        assert_relative_eq!(d.scheduled_torque(2.25)[1], 0.5, epsilon = 1e-12);
        assert_eq!(d.scheduled_torque(5.0)[1], 2.0);
        assert_relative_eq!(d.scheduled_torque(0.25)[2], 3.0, epsilon = 1e-12);
        assert_eq!(d.scheduled_torque(1.25)[2], 0.0);
    }

    #[test]
    fn turbulence_has_the_configured_rms_and_correlation() {
        let sigma = 2e-3;
        let tc = 0.05;
        let mut d = Disturbances::new(
            &[Event::Turbulence {
                start_s: 0.0,
                duration_s: None,
                rms_torque_body_nm: [sigma, 0.0, 0.0],
                correlation_time_s: tc,
            }],
            9,
        );
        let dt = 1e-3;
        let xs: Vec<f64> = (0..200_000)
            .map(|k| d.turbulence_torque(f64::from(k) * dt, dt)[0])
            .collect();
        let n = xs.len() as f64;
        let var = xs.iter().map(|x| x * x).sum::<f64>() / n;
        // 200 s over a 0.05 s correlation time: ~2000 independent stretches, RMS within ~3 %.
        assert_relative_eq!(var.sqrt(), sigma, max_relative = 0.08);
        let lag = 50; // one correlation time: autocorrelation e^-1
        let cov = xs.windows(lag + 1).map(|w| w[0] * w[lag]).sum::<f64>() / (n - lag as f64);
        assert_relative_eq!(cov / var, (-1.0f64).exp(), epsilon = 0.08);
    }

    #[test]
    fn pwm_motor_and_sensor_events() {
        let d = Disturbances::new(
            &[
                Event::PwmOffset {
                    start_s: 0.5,
                    duration_s: 0.1,
                    offsets: vec![
                        MotorOffset {
                            motor: 4,
                            delta_pct: 0.4,
                        },
                        MotorOffset {
                            motor: 2,
                            delta_pct: -0.4,
                        },
                    ],
                },
                Event::MotorLoss {
                    motor: 3,
                    start_s: 1.0,
                    remaining_thrust_fraction: 0.25,
                },
                Event::StuckAxis {
                    sensor: ImuSensor::Accel,
                    axis: Axis::Z,
                    start_s: 1.0,
                    duration_s: Some(0.5),
                },
                Event::GyroBiasStep {
                    start_s: 2.0,
                    bias_dps: [1.0, 0.0, 0.0],
                },
            ],
            1,
        );
        assert_eq!(d.pwm_offsets(0.499), [0.0; 4]);
        assert_eq!(d.pwm_offsets(0.5), [0.0, -0.4, 0.0, 0.4]);
        assert_eq!(d.pwm_offsets(0.6), [0.0; 4]);
        assert_eq!(d.motor_effectiveness(0.9), [1.0; 4]);
        assert_eq!(d.motor_effectiveness(3.0), [1.0, 1.0, 0.25, 1.0]);
        assert!(d.sensor_faults(1.2).stuck[1][2]);
        assert!(!d.sensor_faults(1.6).stuck[1][2]);
        assert_relative_eq!(
            d.sensor_faults(2.0).gyro_extra_bias_rad_s[0],
            1f64.to_radians()
        );
    }
}
