//! Moments of inertia from a bifilar (two-wire) pendulum.
//!
//! The vehicle hangs from two parallel vertical wires of length `L`, a distance `d` apart,
//! symmetric about the axis being measured, and twists about that axis with period `T`:
//!
//! ```text
//! J = m g d² T² / (16 π² L)
//! ```
//!
//! The uncertainty is propagated to first order from the inputs' standard uncertainties,
//! taken as independent: `σ_J² = Σ (∂J/∂xᵢ · σᵢ)²`, i.e.
//! `(σ_J/J)² = (σ_m/m)² + (σ_g/g)² + (2σ_d/d)² + (σ_L/L)² + (2σ_T/T)²`.
//!
//! Periods come from a small CSV, one measurement a row: `axis,period_s` with axis `x`, `y`,
//! `z` (or `roll`, `pitch`, `yaw`); an optional header row, `#` comments, a BOM and trailing
//! commas are accepted. Repeated rows for an axis give its period's spread: the period used is
//! their mean, with the standard error of the mean `s/√n` (combined in quadrature with an
//! optional per-measurement timing uncertainty).

use std::f64::consts::PI;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::BifilarError;
use crate::stand::sha256_hex;

/// A measured input: value and standard uncertainty (1σ), same unit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Measured {
    /// Value.
    pub value: f64,
    /// Standard uncertainty (1σ), ≥ 0.
    pub std: f64,
}

impl Measured {
    /// `value ± std`.
    pub fn new(value: f64, std: f64) -> Self {
        Self { value, std }
    }

    /// An exact value.
    pub fn exact(value: f64) -> Self {
        Self { value, std: 0.0 }
    }
}

/// The pendulum for one axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BifilarSetup {
    /// Suspended mass (vehicle and any fixture), kg.
    pub mass_kg: Measured,
    /// Distance between the wires, m.
    pub wire_separation_m: Measured,
    /// Wire length, m.
    pub wire_length_m: Measured,
    /// Local gravity, m/s². [`BifilarSetup::new`] takes 9.81 (the plant's), exact.
    pub gravity_m_s2: Measured,
}

impl BifilarSetup {
    /// A setup with g = 9.81 m/s² exactly.
    pub fn new(mass_kg: Measured, wire_separation_m: Measured, wire_length_m: Measured) -> Self {
        Self {
            mass_kg,
            wire_separation_m,
            wire_length_m,
            gravity_m_s2: Measured::exact(plant_model::VehicleParams::default().gravity_m_s2),
        }
    }
}

/// One axis's inertia with its propagated uncertainty.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BifilarInertia {
    /// J, kg·m².
    pub inertia_kg_m2: f64,
    /// σ_J, kg·m².
    pub std_kg_m2: f64,
    /// ∂J/∂(m, g, d, L, T).
    pub partials: [f64; 5],
    /// Each input's share of σ_J², in the same order (sums to 1 when σ_J > 0).
    pub variance_shares: [f64; 5],
}

/// The inputs in the order of [`BifilarInertia::partials`].
pub const INPUTS: [&str; 5] = [
    "mass",
    "gravity",
    "wire separation",
    "wire length",
    "period",
];

/// `m g d² T² / (16 π² L)`, no checks.
pub fn inertia_formula(m: f64, g: f64, d: f64, l: f64, t: f64) -> f64 {
    m * g * d * d * t * t / (16.0 * PI * PI * l)
}

fn check(what: &'static str, x: Measured) -> Result<(), BifilarError> {
    if !(x.value.is_finite() && x.value > 0.0) {
        return Err(BifilarError::NotPositive {
            what,
            value: x.value,
        });
    }
    if !(x.std.is_finite() && x.std >= 0.0) {
        return Err(BifilarError::BadUncertainty { what, value: x.std });
    }
    Ok(())
}

/// J of one axis from `setup` and the twist period, with first-order uncertainty.
pub fn inertia(setup: &BifilarSetup, period_s: Measured) -> Result<BifilarInertia, BifilarError> {
    let inputs = [
        setup.mass_kg,
        setup.gravity_m_s2,
        setup.wire_separation_m,
        setup.wire_length_m,
        period_s,
    ];
    for (what, x) in INPUTS.iter().zip(inputs) {
        check(what, x)?;
    }
    let [m, g, d, l, t] = inputs.map(|x| x.value);
    let j = inertia_formula(m, g, d, l, t);
    let partials = [j / m, j / g, 2.0 * j / d, -j / l, 2.0 * j / t];
    let terms: [f64; 5] = std::array::from_fn(|i| (partials[i] * inputs[i].std).powi(2));
    let var: f64 = terms.iter().sum();
    let variance_shares = terms.map(|v| if var > 0.0 { v / var } else { 0.0 });
    Ok(BifilarInertia {
        inertia_kg_m2: j,
        std_kg_m2: var.sqrt(),
        partials,
        variance_shares,
    })
}

/// The measured periods of one axis.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AxisPeriods {
    /// Each measurement, s.
    pub periods_s: Vec<f64>,
    /// Their lines in the file.
    pub lines: Vec<usize>,
}

impl AxisPeriods {
    /// Mean period, s.
    pub fn mean_s(&self) -> f64 {
        self.periods_s.iter().sum::<f64>() / self.periods_s.len() as f64
    }

    /// Sample standard deviation, s (0 for one measurement).
    pub fn std_s(&self) -> f64 {
        let n = self.periods_s.len();
        if n < 2 {
            return 0.0;
        }
        let m = self.mean_s();
        (self
            .periods_s
            .iter()
            .map(|p| (p - m) * (p - m))
            .sum::<f64>()
            / (n - 1) as f64)
            .sqrt()
    }

    /// The period used for J: mean ± sqrt(s²/n + timing²/n).
    pub fn period(&self, timing_std_s: f64) -> Measured {
        let n = self.periods_s.len() as f64;
        let s = self.std_s();
        Measured::new(
            self.mean_s(),
            ((s * s + timing_std_s * timing_std_s) / n).sqrt(),
        )
    }
}

/// A parsed period file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PeriodTable {
    /// The name it was read under.
    pub name: String,
    /// SHA-256 of its bytes.
    pub sha256: String,
    /// x, y, z; `None` for an axis with no rows.
    pub axes: [Option<AxisPeriods>; 3],
}

/// Reads a period file (module docs).
pub fn read_periods(path: impl AsRef<Path>) -> Result<PeriodTable, BifilarError> {
    let path = path.as_ref();
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| BifilarError::Io {
        file: name.clone(),
        reason: e.to_string(),
    })?;
    let text = String::from_utf8_lossy(&bytes);
    let mut table = parse_periods(&text, &name)?;
    table.sha256 = sha256_hex(&bytes);
    Ok(table)
}

/// Parses period rows held in memory.
pub fn parse_periods(text: &str, name: &str) -> Result<PeriodTable, BifilarError> {
    let sha256 = sha256_hex(text.as_bytes());
    let body = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut axes: [Option<AxisPeriods>; 3] = [None, None, None];
    let mut seen_data = false;
    for (i, raw) in body.lines().enumerate() {
        let line = i + 1;
        let content = raw.split('#').next().unwrap_or("").trim();
        if content.is_empty() {
            continue;
        }
        let cells: Vec<&str> = content.split(',').map(str::trim).collect();
        let cells: Vec<&str> = match cells.as_slice() {
            [rest @ .., ""] => rest.to_vec(),
            all => all.to_vec(),
        };
        let [axis, period] = cells.as_slice() else {
            return Err(BifilarError::BadRow {
                file: name.to_owned(),
                line,
                text: raw.trim().to_owned(),
            });
        };
        let axis_lc = axis.to_lowercase();
        if !seen_data && axis_lc == "axis" {
            continue; // header
        }
        seen_data = true;
        let index = match axis_lc.as_str() {
            "x" | "roll" => 0,
            "y" | "pitch" => 1,
            "z" | "yaw" => 2,
            _ => {
                return Err(BifilarError::UnknownAxis {
                    file: name.to_owned(),
                    line,
                    axis: (*axis).to_owned(),
                });
            }
        };
        let value = match period.parse::<f64>() {
            Ok(v) if v.is_finite() && v > 0.0 => v,
            _ => {
                return Err(BifilarError::BadPeriod {
                    file: name.to_owned(),
                    line,
                    cell: (*period).to_owned(),
                });
            }
        };
        let entry = axes[index].get_or_insert_with(|| AxisPeriods {
            periods_s: Vec::new(),
            lines: Vec::new(),
        });
        entry.periods_s.push(value);
        entry.lines.push(line);
    }
    if axes.iter().all(Option::is_none) {
        return Err(BifilarError::NoRows {
            file: name.to_owned(),
        });
    }
    Ok(PeriodTable {
        name: name.to_owned(),
        sha256,
        axes,
    })
}

/// One axis of an [`InertiaEstimate`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AxisInertia {
    /// The measurements.
    pub periods: AxisPeriods,
    /// The period used (mean ± its standard uncertainty).
    pub period_s: Measured,
    /// The setup used.
    pub setup: BifilarSetup,
    /// The result.
    pub inertia: BifilarInertia,
}

/// Inertia about body x, y, z from a period file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InertiaEstimate {
    /// The period file.
    pub source: String,
    /// Its SHA-256.
    pub sha256: String,
    /// x, y, z; `None` where the file has no rows for the axis.
    pub axes: [Option<AxisInertia>; 3],
}

impl InertiaEstimate {
    /// `diag(J)` when all three axes were measured.
    pub fn diag_kg_m2(&self) -> Option<[f64; 3]> {
        match &self.axes {
            [Some(x), Some(y), Some(z)] => Some([
                x.inertia.inertia_kg_m2,
                y.inertia.inertia_kg_m2,
                z.inertia.inertia_kg_m2,
            ]),
            _ => None,
        }
    }

    /// σ of `diag(J)` when all three axes were measured.
    pub fn diag_std_kg_m2(&self) -> Option<[f64; 3]> {
        match &self.axes {
            [Some(x), Some(y), Some(z)] => Some([
                x.inertia.std_kg_m2,
                y.inertia.std_kg_m2,
                z.inertia.std_kg_m2,
            ]),
            _ => None,
        }
    }
}

/// J per axis from `table`, with `setups[axis]` for x, y, z (the same setup thrice when the
/// pendulum does not change). `period_timing_std_s` is each measurement's timing uncertainty
/// (0 when only the spread of repeated measurements counts); an axis with one measurement
/// needs it.
pub fn inertia_from_periods(
    table: &PeriodTable,
    setups: &[BifilarSetup; 3],
    period_timing_std_s: f64,
) -> Result<InertiaEstimate, BifilarError> {
    if !(period_timing_std_s.is_finite() && period_timing_std_s >= 0.0) {
        return Err(BifilarError::BadUncertainty {
            what: "period timing",
            value: period_timing_std_s,
        });
    }
    let mut axes: [Option<AxisInertia>; 3] = [None, None, None];
    for (k, slot) in axes.iter_mut().enumerate() {
        let Some(periods) = &table.axes[k] else {
            continue;
        };
        if periods.periods_s.len() < 2 && period_timing_std_s == 0.0 {
            return Err(BifilarError::NoPeriodSpread {
                file: table.name.clone(),
                axis: ['x', 'y', 'z'][k],
            });
        }
        let period_s = periods.period(period_timing_std_s);
        let inertia = inertia(&setups[k], period_s)?;
        *slot = Some(AxisInertia {
            periods: periods.clone(),
            period_s,
            setup: setups[k],
            inertia,
        });
    }
    Ok(InertiaEstimate {
        source: table.name.clone(),
        sha256: table.sha256.clone(),
        axes,
    })
}
