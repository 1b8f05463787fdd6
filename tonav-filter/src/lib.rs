#![doc = include_str!("../README.md")]
#![cfg_attr(not(feature = "std"), no_std)]
// no_std discipline: core / alloc wherever they suffice.
#![warn(clippy::std_instead_of_core, clippy::std_instead_of_alloc)]
#![warn(clippy::alloc_instead_of_core)]
#![cfg_attr(docsrs, feature(doc_cfg))]

mod config;
mod ego_motion;
mod error;
pub mod face_normal;
mod gating;
mod gaussian;
mod history;
mod observation;
pub mod plane_fit;
mod unit_sphere;

pub use config::{DelayMode, FilterConfig};
pub use ego_motion::{EgoMotionKf, EstimatorSnapshot, Health};
pub use error::FilterError;
pub use face_normal::{FaceNormalConfig, FaceNormalHealth, FaceNormalKf, NormalObservation};
pub use gating::{
    GateOutcome, chi_square_2_cdf, chi_square_2_quantile, chi_square_3_cdf, chi_square_3_quantile,
};
pub use observation::PointObservation;
pub use plane_fit::{PlaneFit, PlaneFitConfig, PlaneFitter, RobustLoss};

/// The shared vocabulary this crate builds on.
pub use tonav_core as core_types;

/// `x` as `f64` (exact for `f32` and `f64`).
#[inline(always)]
pub(crate) fn to_f64<T: nalgebra::RealField + Copy>(x: T) -> f64 {
    x.to_subset().unwrap_or(f64::NAN)
}
