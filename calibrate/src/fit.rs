//! Ordinary least squares by QR factorisation (nalgebra), with standard errors, Student-t 95 %
//! intervals, R² and residuals.
//!
//! Standard errors are the larger of the classical estimate `σ̂²(XᵀX)⁻¹` and the HC3
//! heteroscedasticity-consistent one `(XᵀX)⁻¹ Xᵀ diag(eᵢ²/(1 − hᵢᵢ)²) X (XᵀX)⁻¹`: on a stand
//! the error grows with speed (the speed sensor's error is proportional to w and enters w²
//! twice; vibration grows with speed), and then the classical estimate is too small for the
//! fits through the origin, which lean on the fastest points (its intervals covered κ1 in
//! 85–90 % of synthetic runs, the larger of the two in 92–97 %).
//!
//! The design matrix's columns are scaled to unit largest magnitude before the factorisation
//! (w² reaches 10⁹ rpm²), `X = QR`, `β = R⁻¹Qᵀy`, and the classical covariance is `σ̂² R⁻¹R⁻ᵀ` with
//! `σ̂² = RSS / (n − p)`: the normal equations are never formed. R² is `1 − RSS/TSS` with TSS
//! taken about the mean of y, for the fits through the origin too (the uncentred form would
//! flatter them).

use nalgebra::{DMatrix, DVector};
use serde::Serialize;
use statrs::distribution::{ContinuousCDF, StudentsT};

use crate::error::CalibrateError;

/// A fitted number with its quality.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Estimate {
    /// The estimate.
    pub value: f64,
    /// Its standard error: the larger of [`Estimate::std_error_classical`] and
    /// [`Estimate::std_error_hc3`].
    pub std_error: f64,
    /// The 95 % interval `value ± t(0.975, dof)·std_error`.
    pub ci95: [f64; 2],
    /// The classical OLS standard error, `σ̂ √[(XᵀX)⁻¹]ᵢᵢ` (exact for errors of equal
    /// variance).
    pub std_error_classical: f64,
    /// The HC3 heteroscedasticity-consistent standard error (for errors that grow with speed).
    pub std_error_hc3: f64,
}

impl Estimate {
    /// Whether `x` lies in the 95 % interval.
    pub fn covers(&self, x: f64) -> bool {
        self.ci95[0] <= x && x <= self.ci95[1]
    }

    /// Half the interval's width relative to the value.
    pub fn relative_half_width(&self) -> f64 {
        0.5 * (self.ci95[1] - self.ci95[0]) / self.value.abs()
    }
}

/// `y = k·x`, fitted through the origin.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProportionalFit {
    /// What was fitted, e.g. "thrust = κ1 w²".
    pub what: &'static str,
    /// `k`.
    pub coefficient: Estimate,
    /// `1 − RSS/TSS`, TSS about the mean.
    pub r_squared: f64,
    /// `σ̂`, the residuals' standard deviation (n − 1 degrees of freedom).
    pub residual_std: f64,
    /// Degrees of freedom, n − 1.
    pub dof: usize,
    /// Regressor per point.
    pub x: Vec<f64>,
    /// Response per point.
    pub y: Vec<f64>,
    /// `y − k·x` per point.
    pub residuals: Vec<f64>,
}

/// `y = slope·x + intercept`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LineFit {
    /// What was fitted.
    pub what: &'static str,
    /// The slope.
    pub slope: Estimate,
    /// The intercept.
    pub intercept: Estimate,
    /// Covariance of slope and intercept.
    pub covariance: f64,
    /// `1 − RSS/TSS`.
    pub r_squared: f64,
    /// `σ̂` (n − 2 degrees of freedom).
    pub residual_std: f64,
    /// Degrees of freedom, n − 2.
    pub dof: usize,
    /// Regressor per point.
    pub x: Vec<f64>,
    /// Response per point.
    pub y: Vec<f64>,
    /// `y − (slope·x + intercept)` per point.
    pub residuals: Vec<f64>,
}

impl Estimate {
    /// The estimate of `k·θ + c` for this estimate of `θ`: value and interval carried, the
    /// standard errors scaled by |k|.
    pub fn mapped(&self, k: f64, c: f64) -> Self {
        let [a, b] = [k * self.ci95[0] + c, k * self.ci95[1] + c];
        Self {
            value: k * self.value + c,
            std_error: k.abs() * self.std_error,
            ci95: [a.min(b), a.max(b)],
            std_error_classical: k.abs() * self.std_error_classical,
            std_error_hc3: k.abs() * self.std_error_hc3,
        }
    }
}

impl LineFit {
    /// The fit of `k·y + c` on the same `x`, without refitting: least squares (OLS and HC3
    /// alike) commutes with a straight-line change of the response's unit, so this is what
    /// fitting the converted points gives, and R² is unchanged.
    pub fn mapped(&self, what: &'static str, k: f64, c: f64) -> Self {
        Self {
            what,
            slope: self.slope.mapped(k, 0.0),
            intercept: self.intercept.mapped(k, c),
            covariance: k * k * self.covariance,
            r_squared: self.r_squared,
            residual_std: k.abs() * self.residual_std,
            dof: self.dof,
            x: self.x.clone(),
            y: self.y.iter().map(|y| k * y + c).collect(),
            residuals: self.residuals.iter().map(|e| k * e).collect(),
        }
    }
}

/// The solution of one least-squares problem.
#[derive(Debug, Clone)]
pub(crate) struct Solution {
    pub beta: Vec<f64>,
    pub cov: DMatrix<f64>,
    pub cov_hc3: DMatrix<f64>,
    pub residuals: Vec<f64>,
    pub rss: f64,
    pub dof: usize,
}

/// Solves `min ‖Xβ − y‖` by QR. `X` is n×p with n > p.
pub(crate) fn least_squares(
    what: &'static str,
    mut x: DMatrix<f64>,
    y: &[f64],
) -> Result<Solution, CalibrateError> {
    let degenerate = |reason: String| CalibrateError::Degenerate { what, reason };
    let (n, p) = x.shape();
    if n <= p || y.len() != n {
        return Err(degenerate(format!("{n} point(s) for {p} parameter(s)")));
    }
    if !x.iter().chain(y).all(|v| v.is_finite()) {
        return Err(degenerate("a value is not finite".into()));
    }
    let mut scales = Vec::with_capacity(p);
    for j in 0..p {
        let s = x.column(j).amax();
        if s == 0.0 {
            return Err(degenerate(format!("regressor {} is all zero", j + 1)));
        }
        x.column_mut(j).scale_mut(1.0 / s);
        scales.push(s);
    }
    let yv = DVector::from_column_slice(y);
    let qr = x.clone().qr();
    let r = qr.r();
    let diag_max = (0..p).map(|j| r[(j, j)].abs()).fold(0.0, f64::max);
    if (0..p).any(|j| r[(j, j)].abs() <= 1e-10 * diag_max) {
        return Err(degenerate(
            "the regressors are collinear (all points at one speed?)".into(),
        ));
    }
    let qty = qr.q().transpose() * &yv;
    let beta_s = r
        .solve_upper_triangular(&qty)
        .ok_or_else(|| degenerate("R is singular".into()))?;
    let r_inv = r
        .solve_upper_triangular(&DMatrix::identity(p, p))
        .ok_or_else(|| degenerate("R is singular".into()))?;
    let fitted = &x * &beta_s;
    let residuals: Vec<f64> = (0..n).map(|i| y[i] - fitted[i]).collect();
    let rss: f64 = residuals.iter().map(|e| e * e).sum();
    let dof = n - p;
    let sigma2 = rss / dof as f64;
    let mut cov = &r_inv * r_inv.transpose() * sigma2;
    // HC3: R⁻¹ Qᵀ diag(eᵢ² / (1 − hᵢᵢ)²) Q R⁻ᵀ, with the leverages hᵢᵢ = ‖Qᵢ‖².
    let q = qr.q();
    let mut weighted = q.clone();
    for (i, e) in residuals.iter().enumerate() {
        let h = q.row(i).norm_squared();
        let w = e / (1.0 - h).max(1e-12);
        weighted.row_mut(i).scale_mut(w * w);
    }
    let meat = q.transpose() * weighted;
    let mut cov_hc3 = &r_inv * meat * r_inv.transpose();
    for i in 0..p {
        for j in 0..p {
            cov[(i, j)] /= scales[i] * scales[j];
            cov_hc3[(i, j)] /= scales[i] * scales[j];
        }
    }
    let beta = (0..p).map(|j| beta_s[j] / scales[j]).collect();
    Ok(Solution {
        beta,
        cov,
        cov_hc3,
        residuals,
        rss,
        dof,
    })
}

/// The two-sided 95 % Student-t quantile for `dof` degrees of freedom.
pub fn t95(dof: usize) -> f64 {
    StudentsT::new(0.0, 1.0, dof.max(1) as f64).map_or(1.96, |t| t.inverse_cdf(0.975))
}

/// The estimate of parameter `i` of `s`.
fn estimate(s: &Solution, i: usize) -> Estimate {
    let classical = s.cov[(i, i)].max(0.0).sqrt();
    let hc3 = s.cov_hc3[(i, i)].max(0.0).sqrt();
    let std_error = classical.max(hc3);
    let value = s.beta[i];
    let half = t95(s.dof) * std_error;
    Estimate {
        value,
        std_error,
        ci95: [value - half, value + half],
        std_error_classical: classical,
        std_error_hc3: hc3,
    }
}

fn r_squared(y: &[f64], rss: f64) -> f64 {
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    let tss: f64 = y.iter().map(|v| (v - mean) * (v - mean)).sum();
    if tss > 0.0 { 1.0 - rss / tss } else { f64::NAN }
}

/// Fewest points for [`fit_proportional`].
pub const MIN_POINTS_PROPORTIONAL: usize = 3;
/// Fewest points for [`fit_line`].
pub const MIN_POINTS_LINE: usize = 4;

/// Fits `y = k·x` through the origin. Needs [`MIN_POINTS_PROPORTIONAL`] points (checked by
/// the caller, which can name the file; here fewer is [`CalibrateError::Degenerate`]).
pub fn fit_proportional(
    what: &'static str,
    x: &[f64],
    y: &[f64],
) -> Result<ProportionalFit, CalibrateError> {
    let design = DMatrix::from_column_slice(x.len(), 1, x);
    let s = least_squares(what, design, y)?;
    Ok(ProportionalFit {
        what,
        coefficient: estimate(&s, 0),
        r_squared: r_squared(y, s.rss),
        residual_std: (s.rss / s.dof as f64).sqrt(),
        dof: s.dof,
        x: x.to_vec(),
        y: y.to_vec(),
        residuals: s.residuals,
    })
}

/// Fits `y = slope·x + intercept`.
pub fn fit_line(what: &'static str, x: &[f64], y: &[f64]) -> Result<LineFit, CalibrateError> {
    let n = x.len();
    let design = DMatrix::from_fn(n, 2, |i, j| if j == 0 { x[i] } else { 1.0 });
    let s = least_squares(what, design, y)?;
    Ok(LineFit {
        what,
        slope: estimate(&s, 0),
        intercept: estimate(&s, 1),
        covariance: s.cov[(0, 1)],
        r_squared: r_squared(y, s.rss),
        residual_std: (s.rss / s.dof as f64).sqrt(),
        dof: s.dof,
        x: x.to_vec(),
        y: y.to_vec(),
        residuals: s.residuals,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_exact_line_is_recovered_with_zero_error() {
        let x = [1.0e4, 2.0e4, 3.0e4, 4.0e4];
        let y: Vec<f64> = x.iter().map(|w| 1.5e-3 * w + 20.0).collect();
        let f = fit_line("line", &x, &y).unwrap();
        assert!((f.slope.value - 1.5e-3).abs() < 1e-15);
        assert!((f.intercept.value - 20.0).abs() < 1e-9);
        assert!(f.slope.std_error < 1e-12);
        assert!((f.r_squared - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_textbook_case_matches_hand_arithmetic() {
        // y = 2x + noise: x = 1..5, y = [2.1, 3.9, 6.2, 7.8, 10.1].
        // Sxx = 10, slope = Σ(x−3)(y−ȳ)/Sxx = 19.9/10 = 1.99, ȳ = 6.02, intercept = 6.02 − 3·1.99 = 0.05.
        let x = [1.0, 2.0, 3.0, 4.0, 5.0];
        let y = [2.1, 3.9, 6.2, 7.8, 10.1];
        let f = fit_line("line", &x, &y).unwrap();
        assert!((f.slope.value - 1.99).abs() < 1e-12);
        assert!((f.intercept.value - 0.05).abs() < 1e-12);
        let rss: f64 = f.residuals.iter().map(|e| e * e).sum();
        let se_slope = (rss / 3.0 / 10.0).sqrt();
        assert!((f.slope.std_error_classical - se_slope).abs() < 1e-12);
        // HC3 by hand: leverages hᵢ = 1/n + (xᵢ − x̄)²/Sxx, slope weights (xᵢ − x̄)/Sxx.
        let hc3: f64 = x
            .iter()
            .zip(&f.residuals)
            .map(|(xi, e)| {
                let h = 0.2 + (xi - 3.0) * (xi - 3.0) / 10.0;
                ((xi - 3.0) / 10.0 * e / (1.0 - h)).powi(2)
            })
            .sum::<f64>()
            .sqrt();
        assert!(
            (f.slope.std_error_hc3 - hc3).abs() < 1e-12,
            "{} vs {hc3}",
            f.slope.std_error_hc3
        );
        assert!((f.slope.std_error - se_slope.max(hc3)).abs() < 1e-12);
        // t(0.975, 3) = 3.182446
        assert!((t95(3) - 3.182_446_305).abs() < 1e-6);
    }

    #[test]
    fn a_mapped_line_is_the_fit_of_the_mapped_points() {
        let x = [1.0e4, 1.7e4, 2.2e4, 3.1e4, 3.9e4, 4.3e4];
        let y = [1020.0, 1190.0, 1330.0, 1570.0, 1800.0, 1890.0];
        let f = fit_line("pulse", &x, &y).unwrap();
        for (k, c) in [(0.04, 0.0), (0.02, -15.0), (-0.5, 3.0)] {
            let y2: Vec<f64> = y.iter().map(|v| k * v + c).collect();
            let direct = fit_line("duty", &x, &y2).unwrap();
            let m = f.mapped("duty", k, c);
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs().max(1e-12);
            for (got, want) in [
                (m.slope.value, direct.slope.value),
                (m.intercept.value, direct.intercept.value),
                (m.slope.std_error, direct.slope.std_error),
                (m.intercept.std_error, direct.intercept.std_error),
                (m.slope.std_error_hc3, direct.slope.std_error_hc3),
                (m.intercept.ci95[0], direct.intercept.ci95[0]),
                (m.intercept.ci95[1], direct.intercept.ci95[1]),
                (m.covariance, direct.covariance),
                (m.r_squared, direct.r_squared),
                (m.residual_std, direct.residual_std),
            ] {
                assert!(close(got, want), "k {k}, c {c}: {got} vs {want}");
            }
            assert!(
                m.residuals
                    .iter()
                    .zip(&direct.residuals)
                    .all(|(a, b)| (a - b).abs() < 1e-9)
            );
        }
    }

    #[test]
    fn one_speed_is_degenerate() {
        let err = fit_line("pwm", &[5.0; 5], &[1.0, 2.0, 3.0, 4.0, 5.0]).unwrap_err();
        assert!(err.to_string().contains("collinear"), "{err}");
    }
}
