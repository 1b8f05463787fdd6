//! [`PlaneFitter`]: the robust fit of the plane that supports a set of 3-D points (the
//! object's front face, back-projected from the depth pixels inside its mask).
//!
//! The fit, in four stages, all in place on the caller's slice (which it reorders) and
//! without allocation:
//!
//! 1. **Least squares** (PCA): the centroid `c` and the scatter
//!    `S = Σ (p_i - c)(p_i - c)^T`; the normal is the eigenvector of `S`'s smallest
//!    eigenvalue (3x3 symmetric eigen-decomposition). Coincident or collinear points
//!    (`sqrt(λ_mid / λ_max)` below [`PlaneFitConfig::min_spread_ratio`]) are refused.
//! 2. **Trimmed start** (concentration steps of least trimmed squares): starting from
//!    each of the three principal axes of the least-squares scatter as the normal
//!    (through the centroid), refit on the `h = ⌈f n⌉` points closest to the current
//!    plane ([`PlaneFitConfig::trimmed_start_fraction`] `f`, default 0.5) a few times;
//!    keep the plane with the smallest trimmed sum of squares. This moves the start off
//!    a least-squares plane dragged by outliers (background seen through the mask's
//!    edge, flying pixels): with a fifth of the points on a wall behind the face, the
//!    least-squares normal can even lie in the face.
//! 3. **Scale**: `σ = clamp(1.4826 · median_i |r_i|, floor, ceiling)` from the
//!    residuals `r_i = n · (p_i - c)` of all points to the trimmed plane (the
//!    normalised median absolute deviation; [`PlaneFitConfig::residual_floor_m`],
//!    [`PlaneFitConfig::max_scale_m`]). The ceiling is what makes "too many outliers"
//!    detectable: without it the scale would grow until half the points fit.
//! 4. **M-estimation** by iteratively reweighted least squares: weights
//!    `w_i = ψ(r_i / σ) / (r_i / σ)` of the [`RobustLoss`] (Tukey's biweight by
//!    default), the weighted centroid and scatter, its smallest eigenvector, until the
//!    normal turns by less than [`PlaneFitConfig::tolerance`] (rad).
//!
//! The result ([`PlaneFit`]) is oriented towards the camera: the normal points from the
//! surface to the camera centre, so the plane is `{x : n · x + d = 0}` with `d > 0` the
//! camera's distance to it. Inliers are the points within
//! [`PlaneFitConfig::inlier_threshold_sigmas`] `κ σ` of the plane.
//!
//! **Covariance of the normal.** With `e_1, e_2` the in-plane eigenvectors of the final
//! weighted scatter `S_w = Σ w_i d_i d_i^T` (`d_i = p_i - c`), `E = [e_1 e_2]`,
//! `A = E^T S_w E` and `B = E^T (Σ w_i² d_i d_i^T) E` (2x2), the first-order covariance
//! of the normal of a fit with fixed weights and independent residual noise of variance
//! `σ_r²` is
//!
//! `Σ_n = σ_r² E A^-1 B A^-1 E^T` (rad², rank 2, `Σ_n n = 0`),
//!
//! which for unit weights is the classical `σ_r² (e_1 e_1^T / λ_1 + e_2 e_2^T / λ_2)`.
//! `σ_r² = max(Σ_inliers r_i² / (n_in - 3), floor²)` is the residual variance of the
//! inliers (3 plane parameters).
//!
//! ```
//! use tonav_filter::core_types::nalgebra::{Point3, Vector3};
//! use tonav_filter::{PlaneFitConfig, PlaneFitter};
//!
//! // A drawer front 1.2 m ahead, turned 0.3 rad about the vertical (camera y) axis,
//! // sampled on a 16 x 16 grid, with 20% of the points on the wall 0.5 m behind it.
//! let (yaw, depth) = (0.3f64, 1.2);
//! let face_normal = Vector3::new(yaw.sin(), 0.0, -yaw.cos()); // towards the camera
//! let mut points = [Point3::origin(); 256];
//! for (i, p) in points.iter_mut().enumerate() {
//!     let (a, b) = ((i % 16) as f64 / 15.0 - 0.5, (i / 16) as f64 / 15.0 - 0.5);
//!     let on_face = Point3::new(0.4 * a * yaw.cos(), 0.3 * b, depth + 0.4 * a * yaw.sin());
//!     *p = if i % 5 == 0 { on_face + Vector3::z() * 0.5 } else { on_face };
//! }
//! let fitter = PlaneFitter::new(PlaneFitConfig::default()).unwrap();
//! let fit = fitter.fit(&mut points).unwrap(); // reorders `points`
//! assert!(fit.normal.dot(&face_normal) > 1.0 - 1e-9);
//! assert!((fit.distance_m - depth * yaw.cos()).abs() < 1e-9);
//! assert_eq!((fit.inliers, fit.points), (204, 256));
//! assert!(fit.converged);
//! ```

use core::cmp::Ordering;

use nalgebra::{Matrix2, Matrix3, Point3, RealField, SymmetricEigen, Unit, Vector3};

use crate::{FilterError, to_f64};

/// The loss whose weights the M-estimation uses, with its tuning constant in units of
/// the robust scale `σ`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum RobustLoss<T> {
    /// Huber's loss: quadratic within `k σ`, linear beyond; weights
    /// `min(1, k σ / |r|)`. Every point keeps some pull, growing with its distance in
    /// the scatter (`w r² = k σ |r|`): with gross one-sided outliers (background behind
    /// the face) it tilts the normal by several hundredths of a radian at 5-10%
    /// outliers, so it suits mild, symmetric contamination only. `k = 1.345` gives 95%
    /// efficiency on Gaussian residuals.
    Huber {
        /// The corner, in units of `σ` (> 0).
        k: T,
    },
    /// Tukey's biweight: weights `(1 - (r / (c σ))²)²` within `c σ`, zero beyond, so
    /// gross outliers have no pull at all. `c = 4.685` gives 95% efficiency on
    /// Gaussian residuals. The default.
    Tukey {
        /// The rejection point, in units of `σ` (> 0).
        c: T,
    },
}

impl<T: RealField + Copy> RobustLoss<T> {
    /// Huber's loss with `k = 1.345`.
    #[must_use]
    pub fn huber() -> Self {
        Self::Huber {
            k: nalgebra::convert(1.345),
        }
    }

    /// Tukey's biweight with `c = 4.685`.
    #[must_use]
    pub fn tukey() -> Self {
        Self::Tukey {
            c: nalgebra::convert(4.685),
        }
    }

    /// The tuning constant.
    fn constant(&self) -> T {
        match *self {
            Self::Huber { k } => k,
            Self::Tukey { c } => c,
        }
    }

    /// The weight of a residual `u` in units of `σ`.
    #[inline(always)]
    fn weight(&self, u: T) -> T {
        let a = u.abs();
        match *self {
            Self::Huber { k } => {
                if a <= k {
                    T::one()
                } else {
                    k / a
                }
            }
            Self::Tukey { c } => {
                if a < c {
                    let s = a / c;
                    let t = T::one() - s * s;
                    t * t
                } else {
                    T::zero()
                }
            }
        }
    }
}

impl<T: RealField + Copy> Default for RobustLoss<T> {
    fn default() -> Self {
        Self::tukey()
    }
}

/// Tunables of [`PlaneFitter`]; lengths in m, angles in rad. Validated once by
/// [`PlaneFitter::new`].
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PlaneFitConfig<T> {
    /// The M-estimator's loss. Default [`RobustLoss::tukey`] (`c = 4.685`).
    pub loss: RobustLoss<T>,
    /// Fewer points are refused ([`FilterError::TooFewPoints`]). Default 16; at least 3.
    pub min_points: usize,
    /// Fraction of the points (those closest to the plane) that the trimmed start keeps,
    /// in `(0, 1]`. Default `0.5` (the start survives up to half the points being
    /// outliers).
    pub trimmed_start_fraction: T,
    /// Concentration steps of the trimmed start (0: start from least squares). Default 5.
    pub trimmed_start_steps: usize,
    /// Most reweighting iterations. Default 20.
    pub max_iterations: usize,
    /// The iterations stop once the normal turns by less than this, rad (`>= 0`).
    /// Default `1e-9`.
    pub tolerance: T,
    /// Inliers lie within this many robust scales `σ` of the plane (> 0). Default 3.
    pub inlier_threshold_sigmas: T,
    /// Fits with a smaller inlier fraction are refused ([`FilterError::TooManyOutliers`]),
    /// in `[0, 1]`. Default `0.5`.
    pub min_inlier_fraction: T,
    /// Least ratio `sqrt(λ_mid / λ_max)` of the second to the largest principal spread
    /// of the (weighted) points, in `[0, 1)`; below, the points are taken as collinear
    /// ([`FilterError::DegenerateGeometry`]). Default `0.05`.
    pub min_spread_ratio: T,
    /// Least cosine between the normal and the line of sight to the centroid,
    /// `d / |c|`, in `[0, 1)`; below, the plane is seen edge-on and its side is not
    /// determined ([`FilterError::DegenerateGeometry`]). Default `0.05` (87°).
    pub min_view_cosine: T,
    /// Floor of the robust scale `σ` and of the residual standard deviation, m (> 0):
    /// keeps exactly planar data from giving zero weights to rounding errors. Default
    /// `1e-4` (0.1 mm, below any depth camera's noise).
    pub residual_floor_m: T,
    /// Ceiling of the robust scale `σ`, m (`>= residual_floor_m`): a face is flat to
    /// within the depth noise, so points further than `κ` ceilings from the plane are
    /// outliers however many there are. Default `0.03` (3 cm, the noise of a
    /// structured-light camera at about 2 m).
    pub max_scale_m: T,
}

impl<T: RealField + Copy> Default for PlaneFitConfig<T> {
    fn default() -> Self {
        Self {
            loss: RobustLoss::tukey(),
            min_points: 16,
            trimmed_start_fraction: nalgebra::convert(0.5),
            trimmed_start_steps: 5,
            max_iterations: 20,
            tolerance: nalgebra::convert(1e-9),
            inlier_threshold_sigmas: nalgebra::convert(3.0),
            min_inlier_fraction: nalgebra::convert(0.5),
            min_spread_ratio: nalgebra::convert(0.05),
            min_view_cosine: nalgebra::convert(0.05),
            residual_floor_m: nalgebra::convert(1e-4),
            max_scale_m: nalgebra::convert(0.03),
        }
    }
}

impl<T: RealField + Copy> PlaneFitConfig<T> {
    /// Checks every field.
    ///
    /// # Errors
    /// [`FilterError::NotFinite`] / [`FilterError::OutOfRange`] naming the bad field.
    pub fn validate(&self) -> Result<(), FilterError> {
        let zero = T::zero();
        let one = T::one();
        // (name, value, admissible, bound in words)
        let checks = [
            (
                "loss tuning constant",
                self.loss.constant(),
                self.loss.constant() > zero,
                "> 0",
            ),
            (
                "trimmed_start_fraction",
                self.trimmed_start_fraction,
                self.trimmed_start_fraction > zero && self.trimmed_start_fraction <= one,
                "in (0, 1]",
            ),
            ("tolerance", self.tolerance, self.tolerance >= zero, ">= 0"),
            (
                "inlier_threshold_sigmas",
                self.inlier_threshold_sigmas,
                self.inlier_threshold_sigmas > zero,
                "> 0",
            ),
            (
                "min_inlier_fraction",
                self.min_inlier_fraction,
                self.min_inlier_fraction >= zero && self.min_inlier_fraction <= one,
                "in [0, 1]",
            ),
            (
                "min_spread_ratio",
                self.min_spread_ratio,
                self.min_spread_ratio >= zero && self.min_spread_ratio < one,
                "in [0, 1)",
            ),
            (
                "min_view_cosine",
                self.min_view_cosine,
                self.min_view_cosine >= zero && self.min_view_cosine < one,
                "in [0, 1)",
            ),
            (
                "residual_floor_m",
                self.residual_floor_m,
                self.residual_floor_m > zero,
                "> 0",
            ),
            (
                "max_scale_m",
                self.max_scale_m,
                self.max_scale_m >= self.residual_floor_m,
                ">= residual_floor_m",
            ),
        ];
        for (what, value, ok, bound) in checks {
            if !value.is_finite() {
                return Err(FilterError::NotFinite {
                    what,
                    value: to_f64(value),
                });
            }
            if !ok {
                return Err(FilterError::OutOfRange {
                    what,
                    value: to_f64(value),
                    bound,
                });
            }
        }
        if self.min_points < 3 {
            return Err(FilterError::OutOfRange {
                what: "min_points",
                value: self.min_points as f64,
                bound: ">= 3",
            });
        }
        Ok(())
    }
}

/// A fitted plane `{x : n · x + d = 0}` in the camera frame of the points.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct PlaneFit<T: RealField + Copy> {
    /// The unit normal `n`, pointing from the surface towards the camera centre.
    pub normal: Unit<Vector3<T>>,
    /// `d`: the distance from the camera centre to the plane, m (> 0).
    pub distance_m: T,
    /// The (weighted) centroid of the points, on the plane, m.
    pub centroid_m: Point3<T>,
    /// Points within [`PlaneFitConfig::inlier_threshold_sigmas`] robust scales of the
    /// plane.
    pub inliers: usize,
    /// Points given.
    pub points: usize,
    /// The robust scale `σ` of the residuals (normalised MAD at the trimmed start,
    /// clamped to the floor and the ceiling), m.
    pub scale_m: T,
    /// The residual standard deviation of the inliers `σ_r`, m (floored).
    pub residual_std_m: T,
    /// Covariance of the normal direction, rad²: rank 2, `Σ_n n = 0` (see the
    /// [module docs](crate::plane_fit) for the formula).
    pub normal_covariance: Matrix3<T>,
    /// Reweighting iterations run.
    pub iterations: usize,
    /// Whether the iterations met [`PlaneFitConfig::tolerance`] (otherwise they stopped
    /// at [`PlaneFitConfig::max_iterations`]; the fit is still the last iterate).
    pub converged: bool,
}

impl<T: RealField + Copy> PlaneFit<T> {
    /// `inliers / points`.
    #[must_use]
    pub fn inlier_fraction(&self) -> T {
        if self.points == 0 {
            return T::zero();
        }
        nalgebra::convert::<f64, T>(self.inliers as f64 / self.points as f64)
    }

    /// The signed distance of `p` from the plane, m (positive on the camera's side).
    #[must_use]
    pub fn signed_distance_m(&self, p: &Point3<T>) -> T {
        self.normal.dot(&p.coords) + self.distance_m
    }
}

/// `x < min`, or either is NaN.
#[inline(always)]
fn below<T: RealField + Copy>(x: T, min: T) -> bool {
    !matches!(
        x.partial_cmp(&min),
        Some(Ordering::Greater | Ordering::Equal)
    )
}

/// A plane through `centroid` with the eigen-decomposition of its scatter, eigenvalues
/// ascending.
#[derive(Clone, Copy, Debug)]
struct Moments<T: RealField + Copy> {
    centroid: Vector3<T>,
    /// Eigenvectors: `[normal, mid, max]`.
    axes: [Vector3<T>; 3],
    /// Eigenvalues, ascending.
    values: [T; 3],
}

impl<T: RealField + Copy> Moments<T> {
    fn normal(&self) -> Vector3<T> {
        self.axes[0]
    }

    /// `sqrt(λ_mid / λ_max)` (0 for coincident points).
    fn spread_ratio(&self) -> T {
        if self.values[2] > T::zero() {
            (self.values[1].max(T::zero()) / self.values[2]).sqrt()
        } else {
            T::zero()
        }
    }
}

/// The weighted centroid and scatter of `points` (weights from `weight`, which must
/// give finite, non-negative values), accumulated in one pass about `shift` (a point
/// near the centroid, against cancellation), and their eigen-decomposition. `None` if
/// every weight is zero or the decomposition fails.
#[inline]
fn moments<T: RealField + Copy>(
    points: &[Point3<T>],
    shift: &Vector3<T>,
    mut weight: impl FnMut(&Vector3<T>) -> T,
) -> Option<Moments<T>> {
    let mut sum_w = T::zero();
    let mut sum_d = Vector3::zeros();
    let mut sum_dd = [T::zero(); 6];
    for p in points {
        let w = weight(&p.coords);
        if w <= T::zero() {
            continue;
        }
        let d = p.coords - shift;
        let wd = d * w;
        sum_w += w;
        sum_d += wd;
        sum_dd[0] += wd.x * d.x;
        sum_dd[1] += wd.x * d.y;
        sum_dd[2] += wd.x * d.z;
        sum_dd[3] += wd.y * d.y;
        sum_dd[4] += wd.y * d.z;
        sum_dd[5] += wd.z * d.z;
    }
    if sum_w <= T::zero() {
        return None;
    }
    let mean_d = sum_d / sum_w;
    // Σ w (d - m)(d - m)^T = Σ w d d^T - (Σ w) m m^T.
    let m = mean_d;
    let s = |k: usize, a: T, b: T| sum_dd[k] - sum_w * a * b;
    let (s00, s01, s02) = (s(0, m.x, m.x), s(1, m.x, m.y), s(2, m.x, m.z));
    let (s11, s12, s22) = (s(3, m.y, m.y), s(4, m.y, m.z), s(5, m.z, m.z));
    let scatter = Matrix3::new(s00, s01, s02, s01, s11, s12, s02, s12, s22);
    decompose(shift + mean_d, scatter)
}

/// The eigen-decomposition of a symmetric scatter, sorted ascending.
#[inline]
fn decompose<T: RealField + Copy>(centroid: Vector3<T>, scatter: Matrix3<T>) -> Option<Moments<T>> {
    let eigen = SymmetricEigen::try_new(scatter, T::default_epsilon(), 200)?;
    let v = eigen.eigenvalues;
    let mut order = [0usize, 1, 2];
    // Three elements: a fixed sorting network.
    let less = |a: usize, b: usize| v[a] < v[b];
    if less(order[1], order[0]) {
        order.swap(0, 1);
    }
    if less(order[2], order[1]) {
        order.swap(1, 2);
    }
    if less(order[1], order[0]) {
        order.swap(0, 1);
    }
    let axes = order.map(|i| eigen.eigenvectors.column(i).into_owned());
    let values = order.map(|i| v[i]);
    if !values.iter().all(|x| x.is_finite()) {
        return None;
    }
    Some(Moments {
        centroid,
        axes,
        values,
    })
}

/// The robust plane fitter (see the [module docs](crate::plane_fit)): a validated
/// [`PlaneFitConfig`]. Allocation-free; `no_std`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlaneFitter<T> {
    config: PlaneFitConfig<T>,
}

impl<T: RealField + Copy> PlaneFitter<T> {
    /// A fitter with a validated configuration.
    ///
    /// # Errors
    /// The errors of [`PlaneFitConfig::validate`].
    pub fn new(config: PlaneFitConfig<T>) -> Result<Self, FilterError> {
        config.validate()?;
        Ok(Self { config })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &PlaneFitConfig<T> {
        &self.config
    }

    /// Concentration steps from the plane through `centroid` with normal `normal`: the
    /// final plane and its trimmed sum of squares (the smallest eigenvalue of the kept
    /// points' scatter), or `None` if the first kept set is already degenerate.
    fn concentrate(
        &self,
        points: &mut [Point3<T>],
        h: usize,
        normal: Vector3<T>,
        centroid: Vector3<T>,
    ) -> Option<(Moments<T>, T)> {
        let cfg = &self.config;
        let (mut n, mut c) = (normal, centroid);
        let mut result = None;
        for _ in 0..cfg.trimmed_start_steps {
            points.select_nth_unstable_by(h - 1, |a, b| {
                let ra = n.dot(&(a.coords - c)).abs();
                let rb = n.dot(&(b.coords - c)).abs();
                ra.partial_cmp(&rb).unwrap_or(Ordering::Equal)
            });
            let Some(next) = moments(&points[..h], &c, |_| T::one()) else {
                break;
            };
            if below(next.spread_ratio(), cfg.min_spread_ratio) {
                // The closest points alone are collinear: keep the previous plane.
                break;
            }
            let turned = next.normal().cross(&n).norm();
            (n, c) = (next.normal(), next.centroid);
            result = Some((next, next.values[0].max(T::zero())));
            if turned <= cfg.tolerance {
                break;
            }
        }
        result
    }

    /// Fits the plane supporting `points` (camera frame, m), robustly (see the
    /// [module docs](crate::plane_fit)).
    ///
    /// The slice is used as scratch space: on return it holds the same points in
    /// another order. The result does not depend on the order given (up to rounding).
    ///
    /// # Errors
    /// [`FilterError::TooFewPoints`] below [`PlaneFitConfig::min_points`];
    /// [`FilterError::NotFinite`] for a non-finite coordinate;
    /// [`FilterError::DegenerateGeometry`] for coincident or collinear points, or a
    /// plane seen edge-on; [`FilterError::TooManyOutliers`] when the inlier fraction is
    /// below [`PlaneFitConfig::min_inlier_fraction`].
    pub fn fit(&self, points: &mut [Point3<T>]) -> Result<PlaneFit<T>, FilterError> {
        let cfg = &self.config;
        let n_points = points.len();
        if n_points < cfg.min_points {
            return Err(FilterError::TooFewPoints {
                what: "plane fit",
                got: n_points,
                min: cfg.min_points,
            });
        }
        // Finite input; the mean as the shift of the first accumulation.
        let mut sum = Vector3::zeros();
        for p in points.iter() {
            for value in p.coords.iter() {
                if !value.is_finite() {
                    return Err(FilterError::NotFinite {
                        what: "plane fit point (m)",
                        value: to_f64(*value),
                    });
                }
            }
            sum += p.coords;
        }
        let count: T = nalgebra::convert(n_points as f64);
        let mean = sum / count;
        let degenerate = |m: &Moments<T>| FilterError::DegenerateGeometry {
            what: "principal spread ratio sqrt(mid / max)",
            value: to_f64(m.spread_ratio()),
            min: to_f64(cfg.min_spread_ratio),
        };
        let all_zero_weight = FilterError::TooManyOutliers {
            inliers: 0,
            points: n_points,
            min_fraction: to_f64(cfg.min_inlier_fraction),
        };

        // 1. Least squares.
        let mut plane = moments(points, &mean, |_| T::one()).ok_or(all_zero_weight)?;
        if below(plane.spread_ratio(), cfg.min_spread_ratio) || plane.values[2] <= T::zero() {
            return Err(degenerate(&plane));
        }

        // 2. Trimmed start: from each principal axis of the least-squares scatter as a
        // start normal, refit on the `h` points closest to the plane a few times; keep
        // the plane with the smallest trimmed sum of squares.
        let h_float = (cfg.trimmed_start_fraction * count).ceil();
        let h = (to_f64(h_float) as usize).clamp(3, n_points);
        if h < n_points && cfg.trimmed_start_steps > 0 {
            let mut best: Option<(Moments<T>, T)> = None;
            for axis in plane.axes {
                let trimmed = self.concentrate(points, h, axis, plane.centroid);
                if let Some((m, score)) = trimmed
                    && best.is_none_or(|(_, s)| score < s)
                {
                    best = Some((m, score));
                }
            }
            if let Some((m, _)) = best {
                plane = m;
            }
        }

        // 3. Robust scale: the normalised MAD of all residuals to the trimmed plane.
        let floor = cfg.residual_floor_m;
        let scale = {
            let (n, c) = (plane.normal(), plane.centroid);
            let residual = |p: &Point3<T>| n.dot(&(p.coords - c)).abs();
            let mid = n_points / 2;
            let (_, median, _) = points.select_nth_unstable_by(mid, |a, b| {
                residual(a)
                    .partial_cmp(&residual(b))
                    .unwrap_or(Ordering::Equal)
            });
            let mad = residual(median);
            (mad * nalgebra::convert(1.482_602_218_505_602))
                .max(floor)
                .min(cfg.max_scale_m)
        };

        // 4. Iteratively reweighted least squares.
        let loss = cfg.loss;
        let inv_scale = T::one() / scale;
        let mut iterations = 0;
        let mut converged = false;
        while iterations < cfg.max_iterations {
            let (n, c) = (plane.normal(), plane.centroid);
            let next = moments(points, &c, |p| loss.weight(n.dot(&(p - c)) * inv_scale))
                .ok_or(all_zero_weight)?;
            iterations += 1;
            let turned = next.normal().cross(&n).norm();
            plane = next;
            if turned <= cfg.tolerance {
                converged = true;
                break;
            }
        }
        if cfg.max_iterations == 0 {
            converged = true;
        }

        // Final pass: residuals, inliers, and the scatters for the covariance.
        let (n0, c) = (plane.normal(), plane.centroid);
        let threshold = cfg.inlier_threshold_sigmas * scale;
        let mut inliers = 0usize;
        let mut sum_r2 = T::zero();
        let mut s_w = Matrix3::zeros();
        let mut s_w2 = Matrix3::zeros();
        for p in points.iter() {
            let d = p.coords - c;
            let r = n0.dot(&d);
            if r.abs() <= threshold {
                inliers += 1;
                sum_r2 += r * r;
            }
            let w = loss.weight(r * inv_scale);
            if w > T::zero() {
                let dd = d * d.transpose();
                s_w += dd * w;
                s_w2 += dd * (w * w);
            }
        }
        let fraction: T = nalgebra::convert(inliers as f64 / n_points as f64);
        if below(fraction, cfg.min_inlier_fraction) || inliers < 3 {
            return Err(FilterError::TooManyOutliers {
                inliers,
                points: n_points,
                min_fraction: to_f64(cfg.min_inlier_fraction),
            });
        }
        if below(plane.spread_ratio(), cfg.min_spread_ratio) {
            return Err(degenerate(&plane));
        }

        // Orientation: towards the camera centre (n · c < 0).
        let centroid_distance = c.norm();
        let mut n = n0;
        if n.dot(&c) > T::zero() {
            n = -n;
        }
        let distance_m = -n.dot(&c);
        let view_cosine = if centroid_distance > T::zero() {
            distance_m / centroid_distance
        } else {
            T::zero()
        };
        if below(view_cosine, cfg.min_view_cosine) {
            return Err(FilterError::DegenerateGeometry {
                what: "view cosine d / |centroid| (plane seen edge-on)",
                value: to_f64(view_cosine),
                min: to_f64(cfg.min_view_cosine),
            });
        }
        let normal = Unit::try_new(n, T::zero()).ok_or(degenerate(&plane))?;

        // Σ_n = σ_r² E A^-1 B A^-1 E^T.
        let dof: T = nalgebra::convert((inliers.saturating_sub(3)).max(1) as f64);
        let residual_var = (sum_r2 / dof).max(floor * floor);
        let (e1, e2) = (plane.axes[1], plane.axes[2]);
        let project = |m: &Matrix3<T>| {
            let (m1, m2) = (m * e1, m * e2);
            let off = (e1.dot(&m2) + e2.dot(&m1)) * nalgebra::convert::<f64, T>(0.5);
            Matrix2::new(e1.dot(&m1), off, off, e2.dot(&m2))
        };
        let a = project(&s_w);
        let b = project(&s_w2);
        let a_inv = a.try_inverse().ok_or(degenerate(&plane))?;
        let tangent: Matrix2<T> = a_inv * b * a_inv * residual_var;
        let tangent = (tangent + tangent.transpose()) * nalgebra::convert::<f64, T>(0.5);
        let basis = nalgebra::Matrix3x2::from_columns(&[e1, e2]);
        let cov: Matrix3<T> = basis * tangent * basis.transpose();
        let normal_covariance = (cov + cov.transpose()) * nalgebra::convert::<f64, T>(0.5);
        if !normal_covariance.iter().all(|x| x.is_finite()) {
            return Err(degenerate(&plane));
        }

        Ok(PlaneFit {
            normal,
            distance_m,
            centroid_m: Point3::from(c),
            inliers,
            points: n_points,
            scale_m: scale,
            residual_std_m: residual_var.sqrt(),
            normal_covariance,
            iterations,
            converged,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize, normal_tilt: f64, depth: f64) -> [Point3<f64>; 64] {
        let mut out = [Point3::origin(); 64];
        for (i, p) in out.iter_mut().enumerate().take(n) {
            let (a, b) = ((i % 8) as f64 / 7.0 - 0.5, (i / 8) as f64 / 7.0 - 0.5);
            *p = Point3::new(
                0.4 * a * normal_tilt.cos(),
                0.3 * b,
                depth + 0.4 * a * normal_tilt.sin(),
            );
        }
        out
    }

    #[test]
    fn exact_plane_is_recovered_and_oriented() {
        let fitter = PlaneFitter::new(PlaneFitConfig::default()).unwrap();
        let mut pts = grid(64, 0.2, 1.5);
        let fit = fitter.fit(&mut pts).unwrap();
        let expect = Vector3::new(0.2f64.sin(), 0.0, -0.2f64.cos());
        assert!((fit.normal.into_inner() - expect).norm() < 1e-12);
        assert!((fit.distance_m - 1.5 * 0.2f64.cos()).abs() < 1e-12);
        assert_eq!(fit.inliers, 64);
        assert!(fit.converged);
        // Noise-free: the residual std is the floor; the covariance is rank 2 about n.
        assert_eq!(fit.residual_std_m, 1e-4);
        assert!((fit.normal_covariance * fit.normal.into_inner()).norm() < 1e-20);
        for p in &pts {
            assert!(fit.signed_distance_m(p).abs() < 1e-12);
        }
    }

    #[test]
    fn degenerate_inputs_are_typed_errors() {
        let fitter = PlaneFitter::new(PlaneFitConfig::default()).unwrap();
        let mut few = grid(64, 0.0, 1.0);
        assert!(matches!(
            fitter.fit(&mut few[..10]),
            Err(FilterError::TooFewPoints {
                got: 10,
                min: 16,
                ..
            })
        ));
        let mut line = [Point3::origin(); 32];
        for (i, p) in line.iter_mut().enumerate() {
            *p = Point3::new(0.01 * i as f64, 0.02 * i as f64, 1.0);
        }
        assert!(matches!(
            fitter.fit(&mut line),
            Err(FilterError::DegenerateGeometry { .. })
        ));
        let mut same = [Point3::new(0.0, 0.0, 1.0); 32];
        assert!(matches!(
            fitter.fit(&mut same),
            Err(FilterError::DegenerateGeometry { .. })
        ));
        let mut nan = grid(64, 0.0, 1.0);
        nan[7].y = f64::NAN;
        assert!(matches!(
            fitter.fit(&mut nan),
            Err(FilterError::NotFinite { .. })
        ));
        // A plane through the camera centre: the floor y = 0 seen from its own height.
        let mut edge_on = [Point3::origin(); 64];
        for (i, p) in edge_on.iter_mut().enumerate() {
            *p = Point3::new((i % 8) as f64 * 0.1 - 0.35, 0.0, 1.0 + (i / 8) as f64 * 0.1);
        }
        assert!(matches!(
            fitter.fit(&mut edge_on),
            Err(FilterError::DegenerateGeometry { .. })
        ));
    }

    #[test]
    fn mostly_outliers_is_an_error() {
        // A deterministic scatter in a 1 m cube: no plane holds half of it within
        // three 3 cm scale ceilings.
        let mut cloud = [Point3::origin(); 64];
        let mut s = 0x2545_f491_4f6c_dd1du64;
        for p in cloud.iter_mut() {
            let mut u = || {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            };
            *p = Point3::new(u(), u(), 2.0 + u());
        }
        let fitter = PlaneFitter::new(PlaneFitConfig::default()).unwrap();
        assert!(matches!(
            fitter.fit(&mut cloud),
            Err(FilterError::TooManyOutliers { points: 64, .. })
        ));
    }

    #[test]
    fn config_errors_name_the_field() {
        let bad = PlaneFitConfig::<f64> {
            min_points: 2,
            ..PlaneFitConfig::default()
        };
        assert!(matches!(
            PlaneFitter::new(bad),
            Err(FilterError::OutOfRange {
                what: "min_points",
                ..
            })
        ));
        let bad = PlaneFitConfig::<f64> {
            loss: RobustLoss::Huber { k: f64::NAN },
            ..PlaneFitConfig::default()
        };
        assert!(matches!(
            PlaneFitter::new(bad),
            Err(FilterError::NotFinite {
                what: "loss tuning constant",
                ..
            })
        ));
        let bad = PlaneFitConfig::<f64> {
            trimmed_start_fraction: 0.0,
            ..PlaneFitConfig::default()
        };
        assert!(matches!(
            PlaneFitter::new(bad),
            Err(FilterError::OutOfRange {
                what: "trimmed_start_fraction",
                ..
            })
        ));
    }

    #[test]
    fn huber_and_tukey_weights() {
        let h = RobustLoss::<f64>::huber();
        assert_eq!(h.weight(1.0), 1.0);
        assert!((h.weight(-2.69) - 0.5).abs() < 1e-12);
        let t = RobustLoss::<f64>::tukey();
        assert_eq!(t.weight(0.0), 1.0);
        assert_eq!(t.weight(4.685), 0.0);
        assert!(t.weight(2.0) > 0.0 && t.weight(2.0) < 1.0);
    }
}
