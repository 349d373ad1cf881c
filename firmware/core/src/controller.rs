//! The seam between the board and a control law: attitude estimate and body rates in, body
//! torque out. The paper's three controllers are laws behind it ([`ClfLaw`], [`PidLaw`]); a
//! user's own law implements [`Controller`] and rides in the board's fourth slot
//! ([`protocol::ControllerKind::Board`]), with the same estimator, mixer, failsafe and link
//! rules around it (`firmware/examples/controller-template` is one, as a crate of its own).

use crate::clf::{Attenuation, ClfController, ClfGains};
use crate::pid::{Pid, PidGains};
use crate::{Real, Vec3};

/// What a control law sees each period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlInput<T> {
    /// Attitude, unit quaternion `(r0, r)` body → world, in the hemisphere `r0 ≤ 0` (the
    /// paper's convention: level is `q* = (−1, 0, 0, 0)`).
    pub q: [T; 4],
    /// Body rates, rad/s.
    pub omega_rad_s: Vec3<T>,
    /// Time since the previous period, s; `None` on a first sample (no integration, no
    /// derivative).
    pub dt_s: Option<T>,
    /// The vehicle's principal inertia, kg·m² (from the host's `SetVehicle`).
    pub inertia_kg_m2: Vec3<T>,
}

/// What a control law commands each period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput<T> {
    /// Body torque, N·m, before the mixer clamps anything.
    pub torque_nm: Vec3<T>,
    /// The law's disturbance estimate, N·m (zero for laws without one); telemetry only.
    pub dhat_nm: Vec3<T>,
}

/// One parameter of a law, as the board announces it (protocol version 2,
/// `protocol::ParamInfo`): the host sets it by name (`--param NAME=VALUE`), the board checks
/// the value against `min..=max` before the law sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamSpec {
    /// Lower case, digits and `_`, at most `protocol::NAME_MAX` bytes.
    pub name: &'static str,
    /// Unit (`rad/s`), empty when dimensionless; at most `protocol::UNIT_MAX` bytes.
    pub unit: &'static str,
    /// Smallest accepted value.
    pub min: f32,
    /// Largest accepted value.
    pub max: f32,
    /// The value the law starts with.
    pub default: f32,
}

impl ParamSpec {
    /// Whether `value` is finite and in `min..=max`.
    pub fn accepts(&self, value: f32) -> bool {
        value.is_finite() && self.min <= value && value <= self.max
    }
}

/// A control law.
pub trait Controller<T: Real> {
    /// Whether the board offers this law (in its `Hello`) as `ControllerKind::Board`. Only
    /// [`NoController`] says no.
    const OFFERED: bool = true;

    /// Its name, as the board announces it (at most `protocol::NAME_MAX` bytes).
    const NAME: &'static str = "board";

    /// Its parameters, in index order (at most 255). The board answers `DescribeParam` and
    /// checks `SetParam` from this list; [`Controller::set_param`] only ever sees an index in
    /// it and a value its spec accepts.
    const PARAMS: &'static [ParamSpec] = &[];

    /// The current value of parameter `index` (of [`Controller::PARAMS`]).
    fn param(&self, index: usize) -> f32 {
        Self::PARAMS.get(index).map_or(0.0, |p| p.default)
    }

    /// Set parameter `index` to `value` (already checked against its spec).
    fn set_param(&mut self, index: usize, value: f32) {
        let _ = (index, value);
    }

    /// Forget integrators and adaptive estimates: called on arming, on `Reset`, when the law is
    /// selected and after a non-finite number.
    fn reset(&mut self);

    /// One control period.
    fn step(&mut self, input: &ControlInput<T>) -> ControlOutput<T>;
}

/// No law of the board's own: the board offers the paper's three controllers only.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NoController;

impl<T: Real> Controller<T> for NoController {
    const OFFERED: bool = false;

    fn reset(&mut self) {}

    fn step(&mut self, _input: &ControlInput<T>) -> ControlOutput<T> {
        ControlOutput {
            torque_nm: [T::zero(); 3],
            dhat_nm: [T::zero(); 3],
        }
    }
}

/// The CLF-based robust adaptive controller (eq. 5–7, 17–20) with its gains, with or without
/// disturbance attenuation (`clf` and `clf-no-attenuation`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClfLaw<T> {
    /// The state d̂.
    pub state: ClfController<T>,
    /// The gains.
    pub gains: ClfGains<T>,
    /// `false`: ρ ≡ 0 (the variant without attenuation).
    pub attenuate: bool,
}

impl<T: Real> Controller<T> for ClfLaw<T> {
    fn reset(&mut self) {
        self.state.reset();
    }

    fn step(&mut self, x: &ControlInput<T>) -> ControlOutput<T> {
        let attenuation = if self.attenuate {
            self.gains.rho
        } else {
            Attenuation::Off
        };
        let (torque_nm, _) = self.state.step(
            &self.gains,
            attenuation,
            x.inertia_kg_m2,
            x.q,
            x.omega_rad_s,
            x.dt_s,
        );
        ControlOutput {
            torque_nm,
            dhat_nm: self.state.dhat_nm(),
        }
    }
}

/// The cascaded PID (eq. 23) with its gains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidLaw<T> {
    /// Its integrators.
    pub state: Pid<T>,
    /// The gains.
    pub gains: PidGains<T>,
}

impl<T: Real> Controller<T> for PidLaw<T> {
    fn reset(&mut self) {
        self.state.reset();
    }

    fn step(&mut self, x: &ControlInput<T>) -> ControlOutput<T> {
        ControlOutput {
            torque_nm: self.state.step(&self.gains, x.q, x.omega_rad_s, x.dt_s),
            dhat_nm: [T::zero(); 3],
        }
    }
}
