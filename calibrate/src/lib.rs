#![doc = include_str!("../README.md")]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod bifilar;
mod calibration;
pub mod duty;
pub mod error;
pub mod fit;
pub mod profile;
pub mod report;
pub mod select;
pub mod stand;
mod svg;
pub mod tau;

pub use calibration::{
    Calibration, LogAnalysis, Options, RotorRange, SteadyPoint, UserValues, analyse_log, calibrate,
};
pub use error::{BifilarError, CalibrateError, LogError};
pub use profile::Profile;
