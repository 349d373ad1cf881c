//! Synthetic thrust-stand logs in the RCbenchmark software's CSV format, generated from known
//! parameters with seeded noise.

#![allow(dead_code)]

use std::fmt::Write as _;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// The truth behind a synthetic log.
#[derive(Debug, Clone, Copy)]
pub struct Truth {
    /// N/rpm².
    pub kappa1: f64,
    /// N·m/rpm² (the logged torque is −κ2 w²: reaction torque, signed).
    pub kappa2: f64,
    /// %/rpm.
    pub pwm_slope: f64,
    /// %.
    pub pwm_intercept: f64,
    /// s.
    pub tau_s: f64,
    /// The PWM period the duty refers to, µs.
    pub period_us: f64,
    /// Below this pulse the ESC stops the motor, µs.
    pub stop_below_us: f64,
}

/// A small motor on a 65 mm prop: 16 800–43 000 rpm, 19–146 gf, 0.0015–0.0093 N·m, with the
/// ESC driven by 1000–2000 µs pulses at 400 Hz (duty 40–80 %).
pub const SMALL_MOTOR: Truth = Truth {
    kappa1: 7.74e-10,
    kappa2: 5.0e-12,
    pwm_slope: 1.374e-3,
    pwm_intercept: 20.92,
    tau_s: 0.030,
    period_us: 2500.0,
    stop_below_us: 1050.0,
};

impl Truth {
    /// Steady speed at pulse `esc_us`, rpm.
    pub fn rpm(&self, esc_us: f64) -> f64 {
        if esc_us < self.stop_below_us {
            return 0.0;
        }
        let duty = 100.0 * esc_us / self.period_us;
        ((duty - self.pwm_intercept) / self.pwm_slope).max(0.0)
    }
}

/// Noise standard deviations.
#[derive(Debug, Clone, Copy)]
pub struct Noise {
    /// N.
    pub thrust_n: f64,
    /// N·m.
    pub torque_nm: f64,
    /// Fraction of the speed.
    pub rpm_rel: f64,
}

pub const NOISE: Noise = Noise {
    thrust_n: 0.003,
    torque_nm: 5e-5,
    rpm_rel: 0.002,
};

/// Step or continuous.
#[derive(Debug, Clone, Copy)]
pub enum Form {
    /// `rows` rows per ESC step, `gap_s` apart.
    Steps { rows: usize, gap_s: f64 },
    /// A row every U(dt_s[0], dt_s[1]) s; each ESC level held `hold_s`.
    Continuous { dt_s: [f64; 2], hold_s: f64 },
}

/// Everything about one synthetic log.
#[derive(Debug, Clone)]
pub struct Spec {
    pub truth: Truth,
    pub noise: Noise,
    pub seed: u64,
    pub form: Form,
    /// `gf`, `kgf` or `N`.
    pub thrust_unit: &'static str,
    pub bom: bool,
    /// `false`: the optical column reads 0 and the electrical column holds w × poles/2.
    pub optical: bool,
    pub poles: u32,
    /// Torque cells in exponent notation.
    pub exponent_torque: bool,
    /// ESC levels in order, µs.
    pub levels: Vec<f64>,
}

/// 1000 µs (stopped), then 1100 … 2000 µs in 50 µs steps.
pub fn rising_levels() -> Vec<f64> {
    std::iter::once(1000.0)
        .chain((0..19).map(|k| 1100.0 + 50.0 * f64::from(k)))
        .collect()
}

/// Up and back down: 1000, 1100 … 2000 by 100, then 1900 … 1100 by 200, then 1000.
pub fn up_down_levels() -> Vec<f64> {
    let mut v = vec![1000.0];
    v.extend((0..11).map(|k| 1100.0 + 90.0 * f64::from(k)));
    v.extend((0..5).map(|k| 1900.0 - 180.0 * f64::from(k)));
    v.push(1000.0);
    v
}

impl Spec {
    pub fn steps(seed: u64) -> Self {
        Self {
            truth: SMALL_MOTOR,
            noise: NOISE,
            seed,
            form: Form::Steps {
                rows: 1,
                gap_s: 3.0,
            },
            thrust_unit: "gf",
            bom: false,
            optical: true,
            poles: 14,
            exponent_torque: false,
            levels: rising_levels(),
        }
    }

    pub fn continuous(seed: u64) -> Self {
        Self {
            form: Form::Continuous {
                dt_s: [0.020, 0.025],
                hold_s: 2.0,
            },
            levels: up_down_levels(),
            ..Self::steps(seed)
        }
    }
}

pub const HEADER_BEFORE_THRUST: &str = "Time (s),ESC signal (µs),Servo 1 (µs),Servo 2 (µs),Servo 3 (µs),AccX (g),AccY (g),AccZ (g),Torque (N·m),";
pub const HEADER_AFTER_THRUST: &str = ",Voltage (V),Current (A),Motor Electrical Speed (RPM),Motor Optical Speed (RPM),Electrical Power (W),Mechanical Power (W),Motor Efficiency (%),Propeller Mech. Efficiency (gf/W),Overall Efficiency (gf/W),Vibration (g),App message,";

pub fn header(thrust_unit: &str) -> String {
    format!("{HEADER_BEFORE_THRUST}Thrust ({thrust_unit}){HEADER_AFTER_THRUST}")
}

fn thrust_cell(unit: &str, newtons: f64) -> String {
    match unit {
        "gf" => format!("{:.3}", newtons / 9.806_65e-3),
        "kgf" => format!("{:.6}", newtons / 9.806_65),
        "N" => format!("{newtons:.5}"),
        other => panic!("unit {other}"),
    }
}

/// One data line as the software writes it (trailing comma included).
#[allow(clippy::too_many_arguments)]
fn row(
    out: &mut String,
    spec: &Spec,
    rng: &mut ChaCha8Rng,
    t: f64,
    esc: f64,
    w: f64,
    message: &str,
) {
    let n = spec.noise;
    let normal = |sd: f64| Normal::new(0.0, sd).expect("sd");
    let thrust = spec.truth.kappa1 * w * w + normal(n.thrust_n).sample(rng);
    let torque = -spec.truth.kappa2 * w * w + normal(n.torque_nm).sample(rng);
    let measured = if w > 0.0 {
        w * (1.0 + normal(n.rpm_rel).sample(rng))
    } else {
        0.0
    };
    let (electrical, optical) = if spec.optical {
        (measured * f64::from(spec.poles) / 2.0, measured)
    } else {
        (measured * f64::from(spec.poles) / 2.0, 0.0)
    };
    let torque_cell = if spec.exponent_torque {
        format!("{torque:.5e}")
    } else {
        format!("{torque:.6}")
    };
    let volts = 7.4 - 0.2 * w / 43_000.0;
    let amps = 0.1 + 4.0 * (w / 43_000.0).powi(3);
    let grams = thrust / 9.806_65e-3;
    let power = volts * amps;
    let mech = torque.abs() * w * std::f64::consts::TAU / 60.0;
    let _ = writeln!(
        out,
        "{t:.3},{esc:.0},,,,{:.3},{:.3},{:.3},{torque_cell},{},{volts:.3},{amps:.3},{electrical:.1},{optical:.1},{power:.3},{mech:.3},{:.2},{:.3},{:.3},{:.3},{message},",
        rng.random_range(-0.02..0.02),
        rng.random_range(-0.02..0.02),
        1.0 + rng.random_range(-0.02..0.02),
        thrust_cell(spec.thrust_unit, thrust),
        if power > 0.0 {
            100.0 * mech / power
        } else {
            0.0
        },
        if mech > 0.0 { grams / mech } else { 0.0 },
        if power > 0.0 { grams / power } else { 0.0 },
        rng.random_range(0.0..0.3),
    );
}

/// The log's text.
pub fn make_log(spec: &Spec) -> String {
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let mut out = String::new();
    if spec.bom {
        out.push('\u{feff}');
    }
    out.push_str(&header(spec.thrust_unit));
    out.push('\n');
    match spec.form {
        Form::Steps { rows, gap_s } => {
            let mut t = 0.0;
            for &esc in &spec.levels {
                let w = spec.truth.rpm(esc);
                for _ in 0..rows {
                    t += gap_s;
                    row(&mut out, spec, &mut rng, t, esc, w, "");
                }
            }
        }
        Form::Continuous { dt_s, hold_s } => {
            // First-order response to a piecewise-constant target, exact at every row.
            let mut t = 0.0;
            let mut w_at_switch = 0.0;
            let mut switch_t = 0.0;
            let mut level = 0;
            let end = hold_s * spec.levels.len() as f64;
            while t < end {
                let k = ((t / hold_s) as usize).min(spec.levels.len() - 1);
                let target_of = |k: usize| spec.truth.rpm(spec.levels[k]);
                while level < k {
                    // Advance the state to the next switch.
                    let ts = (level + 1) as f64 * hold_s;
                    let target = target_of(level);
                    w_at_switch = target
                        + (w_at_switch - target) * (-(ts - switch_t) / spec.truth.tau_s).exp();
                    switch_t = ts;
                    level += 1;
                }
                let target = target_of(level);
                let w =
                    target + (w_at_switch - target) * (-(t - switch_t) / spec.truth.tau_s).exp();
                let w = if w < 1.0 { 0.0 } else { w };
                let message = if t == 0.0 { "Script started" } else { "" };
                row(&mut out, spec, &mut rng, t, spec.levels[level], w, message);
                t += rng.random_range(dt_s[0]..dt_s[1]);
            }
        }
    }
    out
}
