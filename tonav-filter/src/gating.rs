//! Chi-square gating of innovations by their normalised innovation squared (NIS).

use crate::FilterError;

/// What the gate decided about one measurement.
///
/// The NIS is `y^T S^-1 y` (dimensionless) for the innovation `y` and its covariance
/// `S`; for a consistent filter it follows a chi-square law with 3 degrees of freedom.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[must_use = "a rejected measurement was not fused: check the outcome"]
pub enum GateOutcome<T> {
    /// The measurement was fused; `nis` is its normalised innovation squared.
    Accepted {
        /// Normalised innovation squared (dimensionless).
        nis: T,
    },
    /// The NIS exceeded the gate; nothing in the estimator changed.
    Rejected {
        /// Normalised innovation squared (dimensionless).
        nis: T,
    },
    /// The estimator had no target (or the measurement predates every fused one, see
    /// [`DelayMode::Replay`](crate::DelayMode::Replay)) and (re)started the track from
    /// this measurement; there is no prior to compute a NIS against.
    Initialised,
}

impl<T: Copy> GateOutcome<T> {
    /// `true` unless the gate rejected the measurement.
    #[must_use]
    pub fn is_fused(&self) -> bool {
        !matches!(self, Self::Rejected { .. })
    }

    /// The NIS, if one was computed.
    #[must_use]
    pub fn nis(&self) -> Option<T> {
        match *self {
            Self::Accepted { nis } | Self::Rejected { nis } => Some(nis),
            Self::Initialised => None,
        }
    }
}

/// Cumulative distribution function of the chi-square law with 3 degrees of freedom:
/// `F(x) = erf(sqrt(x/2)) - sqrt(2x/pi) exp(-x/2)`, `0` for `x <= 0`.
#[must_use]
pub fn chi_square_3_cdf(x: f64) -> f64 {
    if x <= 0.0 || x.is_nan() {
        return 0.0;
    }
    let cdf = libm::erf(libm::sqrt(x / 2.0))
        - libm::sqrt(2.0 * x / core::f64::consts::PI) * libm::exp(-x / 2.0);
    cdf.clamp(0.0, 1.0)
}

/// The `probability` quantile of the chi-square law with 3 degrees of freedom: the NIS
/// threshold below which a consistent 3-D measurement falls with that probability
/// (e.g. `0.95 -> 7.8147`, `0.99 -> 11.3449`, `0.999 -> 16.2662`).
///
/// # Errors
/// [`FilterError::OutOfRange`] unless `0 < probability < 1` (and at most `1 - 1e-12`).
pub fn chi_square_3_quantile(probability: f64) -> Result<f64, FilterError> {
    if !(probability > 0.0 && probability <= 1.0 - 1e-12) {
        return Err(FilterError::OutOfRange {
            what: "gate probability",
            value: probability,
            bound: "in (0, 1 - 1e-12]",
        });
    }
    // The CDF is increasing; bracket, then bisect to full precision.
    let mut hi = 16.0;
    while chi_square_3_cdf(hi) < probability {
        hi *= 2.0;
    }
    let mut lo = 0.0;
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if chi_square_3_cdf(mid) < probability {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-15 * hi {
            break;
        }
    }
    Ok(0.5 * (lo + hi))
}

/// Cumulative distribution function of the chi-square law with 2 degrees of freedom:
/// `F(x) = 1 - exp(-x/2)`, `0` for `x <= 0` (the NIS law of a direction measured in a
/// tangent plane, as [`FaceNormalKf`](crate::FaceNormalKf) fuses).
#[must_use]
pub fn chi_square_2_cdf(x: f64) -> f64 {
    if x <= 0.0 || x.is_nan() {
        return 0.0;
    }
    (-libm::expm1(-x / 2.0)).clamp(0.0, 1.0)
}

/// The `probability` quantile of the chi-square law with 2 degrees of freedom,
/// `-2 ln(1 - probability)` (e.g. `0.95 -> 5.9915`, `0.999 -> 13.8155`).
///
/// # Errors
/// [`FilterError::OutOfRange`] unless `0 < probability < 1` (and at most `1 - 1e-12`).
pub fn chi_square_2_quantile(probability: f64) -> Result<f64, FilterError> {
    if !(probability > 0.0 && probability <= 1.0 - 1e-12) {
        return Err(FilterError::OutOfRange {
            what: "gate probability",
            value: probability,
            bound: "in (0, 1 - 1e-12]",
        });
    }
    Ok(-2.0 * libm::log1p(-probability))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_match_tables() {
        // Values from standard chi-square tables (scipy.stats.chi2.ppf(p, 3)).
        for (p, x) in [
            (0.5, 2.365_973_884_375_338),
            (0.95, 7.814_727_903_251_178),
            (0.99, 11.344_866_730_144_373),
            (0.999, 16.266_236_196_238_14),
            (0.025, 0.215_795_282_623_233_3),
            (0.975, 9.348_403_604_496_148),
        ] {
            let q = chi_square_3_quantile(p).unwrap();
            assert!((q - x).abs() < 1e-9 * x, "p = {p}: {q} vs {x}");
        }
    }

    proptest::proptest! {
        /// The quantile inverts the CDF, and both are monotone.
        #[test]
        fn quantile_inverts_the_cdf(p in 1e-6..0.999_999f64, dp in 1e-6..1e-3f64) {
            let x = chi_square_3_quantile(p).unwrap();
            proptest::prop_assert!((chi_square_3_cdf(x) - p).abs() < 1e-12);
            let q = (p + dp).min(0.999_999_9);
            proptest::prop_assert!(chi_square_3_quantile(q).unwrap() > x);
        }
    }

    #[test]
    fn invalid_probabilities_are_errors() {
        for p in [0.0, 1.0, -0.1, 1.5, f64::NAN] {
            assert!(chi_square_3_quantile(p).is_err(), "{p}");
            assert!(chi_square_2_quantile(p).is_err(), "{p}");
        }
    }

    #[test]
    fn two_dof_quantiles_match_tables() {
        // scipy.stats.chi2.ppf(p, 2).
        for (p, x) in [
            (0.5, 1.386_294_361_119_890_6),
            (0.95, 5.991_464_547_107_979),
            (0.99, 9.210_340_371_976_181),
            (0.999, 13.815_510_557_964_274),
        ] {
            let q = chi_square_2_quantile(p).unwrap();
            assert!((q - x).abs() < 1e-12 * x, "p = {p}: {q} vs {x}");
            assert!((chi_square_2_cdf(q) - p).abs() < 1e-14);
        }
    }
}
