//! A minimally invasive safety filter on the commanded base twist (feature `qp`).
//!
//! Solves the small quadratic programme
//!
//! ```text
//! min_u  ||u - u_des||²          u = (vx, vy, yaw_rate) in the base frame
//! s.t.   lo_i <= u_i <= hi_i     velocity limits ∩ acceleration limits around the last output
//!        dh_k/dt >= -alpha h_k   one control-barrier constraint per nearby obstacle k
//! ```
//!
//! with `h_k = clearance_k - margin`, the clearance between the robot footprint and
//! obstacle `k` computed with parry3d (boxes, convex hulls, points of a depth cloud;
//! for space that is unknown rather than occupied, [`Obstacle::unknown_point`], `h_k`
//! is clamped at 0: no motion towards it within the margin, no push away from it).
//! With the unit normal `n` from the footprint towards the obstacle (base frame), a
//! footprint corner `r` moves with `(vx - w r_y, vy + w r_x)`, so its clearance along
//! `n` changes at `-n . v_r`, giving one linear row per corner,
//! `n_x vx + n_y vy + (n_y r_x - n_x r_y) w <= alpha h_r`, with `h_r` the corner's
//! clearance along `n` (`h` for the corners that touch first). Rows for every corner,
//! rather than for the single closest point, keep a face contact from being traded
//! against a yaw rate that would swing a corner into the obstacle. The QP is solved with
//! clarabel. If `u_des` already satisfies every constraint it is returned bit-exactly
//! without solving. If no twist within the acceleration limits meets the barrier rows,
//! the QP is solved again within the velocity limits alone (braking harder than the
//! limits, [`SafetyVerdict::BrakedBeyondLimits`]); if that is infeasible too, or the
//! solver does not report `Solved`, the output is a stop (zero twist) with the reason.
//!
//! Obstacles are given in the base frame at the time of the command (a depth cloud in
//! the camera frame goes through `base_from_camera` first, then
//! [`nearest_points_as_obstacles`]). parry3d works in
//! single precision: the conversion happens here, once per obstacle.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, SupportedConeT,
};
use nalgebra::{Point3, Vector3};
use parry3d::math::{Pose, Vector};
use parry3d::query::PointQuery;
use parry3d::shape::{Ball, ConvexPolyhedron, Cuboid, Shape};
use tonav_core::glam_interop::isometry_to_glam_f32;
use tonav_core::{BaseTwist, Pose3, TimeDelta};

use crate::ControlError;

fn to_parry_pose(iso: &Pose3) -> Pose {
    let (rotation, translation) = isometry_to_glam_f32(iso);
    Pose::from_parts(translation, rotation)
}

fn to_parry_point(p: &Point3<f64>) -> Vector {
    Vector::new(p.x as f32, p.y as f32, p.z as f32)
}

/// A box of half extents `half_extents_m` placed by `base_from_box`, validated and
/// converted to parry's single precision.
fn parry_box(
    base_from_box: &Pose3,
    half_extents_m: &Vector3<f64>,
) -> Result<(Cuboid, Pose), ControlError> {
    check_half_extents(half_extents_m)?;
    check_pose(base_from_box)?;
    let h = half_extents_m;
    let cuboid = Cuboid::new(Vector::new(h.x as f32, h.y as f32, h.z as f32));
    Ok((cuboid, to_parry_pose(base_from_box)))
}

/// The robot's collision footprint: a box in the base frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Footprint {
    cuboid: Cuboid,
    pose: Pose,
}

impl Footprint {
    /// A box of half extents `half_extents_m` (m) placed by `base_from_box`.
    ///
    /// # Errors
    /// [`ControlError::InvalidConfig`] for a half extent that is not finite and > 0 or a
    /// non-finite pose.
    pub fn cuboid(
        base_from_box: &Pose3,
        half_extents_m: Vector3<f64>,
    ) -> Result<Self, ControlError> {
        let (cuboid, pose) = parry_box(base_from_box, &half_extents_m)?;
        Ok(Self { cuboid, pose })
    }

    /// An assumed Unitree Go2-W body box: 0.76 × 0.44 × 0.40 m centred 0.20 m above the
    /// base origin. It pads the Go2's standing size (about 0.70 × 0.31 × 0.40 m) for the
    /// Go2-W's wheels and a few centimetres of margin; it has **not** been checked
    /// against a Go2-W specification. Measure the robot with its arms mounted and use
    /// [`Footprint::cuboid`]; an arm reaching beyond the body needs a larger box.
    #[must_use]
    pub fn go2w() -> Self {
        Self {
            cuboid: Cuboid::new(Vector::new(0.38, 0.22, 0.20)),
            pose: Pose::translation(0.0, 0.0, 0.20),
        }
    }

    /// The box's centre in the base frame, m.
    #[must_use]
    pub fn centre_m(&self) -> Point3<f64> {
        let t = self.pose.translation;
        Point3::new(f64::from(t.x), f64::from(t.y), f64::from(t.z))
    }

    /// How far ahead the box reaches: the largest `x` of its corners in the base frame, m.
    #[must_use]
    pub fn front_m(&self) -> f64 {
        self.corners()
            .iter()
            .map(|c| c[0])
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// The radius of the smallest vertical cylinder about the base origin that holds the
    /// box: how far the footprint reaches when the base turns in place, m.
    #[must_use]
    pub fn turning_radius_m(&self) -> f64 {
        self.corners()
            .iter()
            .map(|c| c[0].hypot(c[1]))
            .fold(0.0, f64::max)
    }

    /// The eight corners of the box in the base frame, m.
    fn corners(&self) -> [[f64; 3]; 8] {
        let h = self.cuboid.half_extents;
        core::array::from_fn(|i| {
            let local = Vector::new(
                if i & 1 == 0 { -h.x } else { h.x },
                if i & 2 == 0 { -h.y } else { h.y },
                if i & 4 == 0 { -h.z } else { h.z },
            );
            let p = self.pose.transform_point(local);
            [f64::from(p.x), f64::from(p.y), f64::from(p.z)]
        })
    }

    /// Clearance from the footprint to a point in the base frame, m (0 inside).
    #[must_use]
    pub fn distance_to_point(&self, p: &Point3<f64>) -> f64 {
        f64::from(
            self.cuboid
                .distance_to_point(&self.pose, to_parry_point(p), true),
        )
    }
}

#[derive(Clone, Debug, PartialEq)]
enum Geometry {
    Cuboid(Cuboid),
    Ball(Ball),
    Hull(ConvexPolyhedron),
}

/// An obstacle in the base frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Obstacle {
    geometry: Geometry,
    pose: Pose,
    /// Space that is unknown rather than occupied: the barrier is clamped at zero.
    unknown: bool,
}

impl Obstacle {
    /// A box of half extents `half_extents_m` (m) placed by `base_from_box`.
    ///
    /// # Errors
    /// [`ControlError::InvalidConfig`] for a half extent that is not finite and > 0 or a
    /// non-finite pose.
    pub fn cuboid(
        base_from_box: &Pose3,
        half_extents_m: Vector3<f64>,
    ) -> Result<Self, ControlError> {
        let (cuboid, pose) = parry_box(base_from_box, &half_extents_m)?;
        Ok(Self {
            geometry: Geometry::Cuboid(cuboid),
            pose,
            unknown: false,
        })
    }

    /// A ball of `radius_m` (m, >= 0; 0 is a point) at `position_m` in the base frame.
    ///
    /// # Errors
    /// [`ControlError::InvalidConfig`] for a non-finite position or a negative or
    /// non-finite radius.
    pub fn point(position_m: &Point3<f64>, radius_m: f64) -> Result<Self, ControlError> {
        if !(radius_m.is_finite() && radius_m >= 0.0) {
            return Err(ControlError::InvalidConfig {
                what: "obstacle point radius (m)",
                value: radius_m,
                why: "must be finite and >= 0",
            });
        }
        for v in position_m.iter() {
            if !v.is_finite() {
                return Err(ControlError::InvalidConfig {
                    what: "obstacle point position (m)",
                    value: *v,
                    why: "must be finite",
                });
            }
        }
        Ok(Self {
            geometry: Geometry::Ball(Ball::new(radius_m as f32)),
            pose: Pose::from_translation(to_parry_point(position_m)),
            unknown: false,
        })
    }

    /// A point of space that is unknown rather than occupied (floor the camera has not
    /// seen), with `radius_m` as in [`Obstacle::point`]: the footprint may not move
    /// towards it once within the margin, but is never pushed away from it (its barrier
    /// `h` is clamped at zero, so standing still always satisfies it).
    ///
    /// # Errors
    /// As [`Obstacle::point`].
    pub fn unknown_point(position_m: &Point3<f64>, radius_m: f64) -> Result<Self, ControlError> {
        Ok(Self {
            unknown: true,
            ..Self::point(position_m, radius_m)?
        })
    }

    /// The convex hull of `points_m` (base frame, m).
    ///
    /// # Errors
    /// [`ControlError::InvalidConfig`] for a non-finite point or a degenerate hull (fewer
    /// than four points not in one plane).
    pub fn convex_hull(points_m: &[Point3<f64>]) -> Result<Self, ControlError> {
        let mut pts = Vec::with_capacity(points_m.len());
        for p in points_m {
            for v in p.iter() {
                if !v.is_finite() {
                    return Err(ControlError::InvalidConfig {
                        what: "convex hull point (m)",
                        value: *v,
                        why: "must be finite",
                    });
                }
            }
            pts.push(to_parry_point(p));
        }
        let hull = ConvexPolyhedron::from_convex_hull(&pts).ok_or(ControlError::InvalidConfig {
            what: "convex hull point count",
            value: points_m.len() as f64,
            why: "points must span a volume",
        })?;
        Ok(Self {
            geometry: Geometry::Hull(hull),
            pose: Pose::IDENTITY,
            unknown: false,
        })
    }

    fn shape(&self) -> &dyn Shape {
        match &self.geometry {
            Geometry::Cuboid(c) => c,
            Geometry::Ball(b) => b,
            Geometry::Hull(h) => h,
        }
    }
}

/// The indices of the `max_count` points (base frame) closest to the footprint within
/// `influence_m` of it less `radius_m`, closest first (ties by index). Points that are
/// not finite are skipped. Cost: one parry3d point query per point plus a linear-time
/// selection, so subsample a full depth image first.
#[must_use]
pub fn nearest_point_indices(
    points_m: &[Point3<f64>],
    footprint: &Footprint,
    influence_m: f64,
    radius_m: f64,
    max_count: usize,
) -> Vec<usize> {
    let mut near: Vec<(f64, usize)> = points_m
        .iter()
        .enumerate()
        .filter(|(_, p)| p.iter().all(|v| v.is_finite()))
        .map(|(i, p)| (footprint.distance_to_point(p), i))
        .filter(|(d, _)| *d - radius_m <= influence_m)
        .collect();
    let order = |a: &(f64, usize), b: &(f64, usize)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
    if max_count < near.len() {
        // Linear-time selection of the closest `max_count`, then sort only those.
        near.select_nth_unstable_by(max_count, order);
        near.truncate(max_count);
    }
    near.sort_by(order);
    near.into_iter().map(|(_, i)| i).collect()
}

/// The `max_count` points of a depth cloud (base frame) closest to the footprint and
/// within `influence_m`, as point obstacles of radius `radius_m`, closest first
/// ([`nearest_point_indices`]).
///
/// # Errors
/// [`ControlError::InvalidConfig`] for a negative or non-finite radius.
pub fn nearest_points_as_obstacles(
    points_m: &[Point3<f64>],
    footprint: &Footprint,
    influence_m: f64,
    radius_m: f64,
    max_count: usize,
) -> Result<Vec<Obstacle>, ControlError> {
    nearest_point_indices(points_m, footprint, influence_m, radius_m, max_count)
        .into_iter()
        .map(|i| Obstacle::point(&points_m[i], radius_m))
        .collect()
}

/// Configuration of the [`SafetyFilter`], validated by [`SafetyFilterConfig::validate`].
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SafetyFilterConfig {
    /// Largest `|vx|`, m/s. Default 0.5.
    pub max_vx_m_s: f64,
    /// Largest `|vy|`, m/s. Default 0.3.
    pub max_vy_m_s: f64,
    /// Largest `|yaw_rate|`, rad/s. Default 0.8.
    pub max_yaw_rate_rad_s: f64,
    /// Largest change of `vx` and `vy` per second, m/s². Default 1.0.
    pub max_accel_m_s2: f64,
    /// Largest change of the yaw rate per second, rad/s². Default 2.0.
    pub max_yaw_accel_rad_s2: f64,
    /// Barrier gain `alpha`, 1/s. Default 1.5: at most `alpha h` of approach speed, so a
    /// base at 0.5 m/s needs `alpha v` = 0.75 m/s² of braking (< `max_accel_m_s2`),
    /// and one 220 Hz tick lets `h` shrink by at most `alpha dt` = 0.7%.
    pub alpha_1_s: f64,
    /// Clearance kept in reserve, m: `h = clearance - margin`. Default 0.05.
    pub margin_m: f64,
    /// Obstacles farther than this from the footprint do not constrain, m. Default 1.5.
    pub influence_m: f64,
    /// Longest interval the acceleration limits integrate over. Default 0.05 s.
    pub max_step: TimeDelta,
    /// Solve the QP even when `u_des` is already feasible (for testing the solver path).
    /// Default `false`.
    pub always_solve: bool,
}

impl Default for SafetyFilterConfig {
    fn default() -> Self {
        Self {
            max_vx_m_s: 0.5,
            max_vy_m_s: 0.3,
            max_yaw_rate_rad_s: 0.8,
            max_accel_m_s2: 1.0,
            max_yaw_accel_rad_s2: 2.0,
            alpha_1_s: 1.5,
            margin_m: 0.05,
            influence_m: 1.5,
            max_step: TimeDelta::from_millis(50),
            always_solve: false,
        }
    }
}

impl SafetyFilterConfig {
    /// Checks every field.
    ///
    /// # Errors
    /// [`ControlError::InvalidConfig`] naming the first bad field.
    pub fn validate(&self) -> Result<(), ControlError> {
        for (what, v) in [
            ("max_vx_m_s (m/s)", self.max_vx_m_s),
            ("max_vy_m_s (m/s)", self.max_vy_m_s),
            ("max_yaw_rate_rad_s (rad/s)", self.max_yaw_rate_rad_s),
            ("max_accel_m_s2 (m/s²)", self.max_accel_m_s2),
            ("max_yaw_accel_rad_s2 (rad/s²)", self.max_yaw_accel_rad_s2),
            ("alpha_1_s (1/s)", self.alpha_1_s),
            ("influence_m (m)", self.influence_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ControlError::InvalidConfig {
                    what,
                    value: v,
                    why: "must be finite and > 0",
                });
            }
        }
        if !(self.margin_m.is_finite() && self.margin_m >= 0.0) {
            return Err(ControlError::InvalidConfig {
                what: "margin_m (m)",
                value: self.margin_m,
                why: "must be finite and >= 0",
            });
        }
        if !self.max_step.is_positive() {
            return Err(ControlError::InvalidConfig {
                what: "max_step (s)",
                value: self.max_step.as_secs_f64(),
                why: "must be > 0",
            });
        }
        Ok(())
    }
}

/// Why the filter stopped the base.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[non_exhaustive]
pub enum StopReason {
    /// No twist within the velocity limits satisfies the barrier constraints (for
    /// example the base is already inside the margin on opposite sides).
    Infeasible,
    /// The solver ended without a usable solution.
    SolverFailed(SolverFailure),
    /// The solver reported a solution that violates a constraint by more than 1e-6.
    SolutionViolatesConstraints,
    /// The desired twist holds a NaN or an infinity.
    NonFiniteCommand,
    /// The interval since the last command is negative.
    NegativeInterval,
    /// The footprint-obstacle geometry pair is not supported by parry3d.
    UnsupportedGeometry,
    /// parry3d returned a non-finite clearance or normal (for example two shapes whose
    /// centres coincide).
    DegenerateGeometry,
}

/// How the QP solver failed (clarabel's statuses other than `Solved` and primal
/// infeasibility, which is [`StopReason::Infeasible`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[non_exhaustive]
pub enum SolverFailure {
    /// The solver rejected the problem data or settings.
    Setup,
    /// `Solved`, but the solution held a NaN or an infinity.
    NonFiniteSolution,
    /// Dual infeasible (or almost): the problem is unbounded, impossible for this QP.
    DualInfeasible,
    /// Only reduced accuracy was reached.
    AlmostSolved,
    /// The iteration limit was reached.
    MaxIterations,
    /// The time limit was reached.
    MaxTime,
    /// A numerical error.
    NumericalError,
    /// No progress.
    InsufficientProgress,
    /// Any other status (unsolved, stopped by a callback).
    Other,
}

/// What the filter did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum SafetyVerdict {
    /// `u_des` satisfied every constraint and is returned unchanged.
    Unchanged,
    /// The QP solution, closest to `u_des` within the constraints.
    Modified {
        /// Number of nearby obstacles that added barrier rows to the QP.
        barrier_constraints: usize,
    },
    /// No twist within the acceleration limits meets the barrier constraints (the base
    /// is moving too fast towards an obstacle to brake within them): the twist closest
    /// to `u_des` within the velocity limits and the barrier constraints, which brakes
    /// harder than `max_accel_m_s2` allows but less than the full stop it replaces.
    BrakedBeyondLimits {
        /// Number of nearby obstacles that added barrier rows to the QP.
        barrier_constraints: usize,
    },
    /// Zero twist, with the reason.
    Stopped(StopReason),
}

/// The filtered command.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SafetyOutput {
    /// The twist to send.
    pub twist: BaseTwist,
    /// What the filter did.
    pub verdict: SafetyVerdict,
    /// Smallest clearance minus margin over the nearby obstacles, m (`None`: none nearby).
    pub min_barrier_m: Option<f64>,
}

/// The QP safety filter. Allocates (clarabel builds its problem per solve); use it at
/// control rate on a thread that may allocate.
///
/// ```
/// use nalgebra::{Isometry3, Vector3};
/// use tonav_control::{Footprint, Obstacle, SafetyFilter, SafetyFilterConfig, SafetyVerdict};
/// use tonav_core::{BaseTwist, TimeDelta};
///
/// let mut filter = SafetyFilter::new(SafetyFilterConfig::default(), Footprint::go2w())?;
/// let dt = TimeDelta::from_millis(10);
/// let want = BaseTwist::new(0.005, 0.0, 0.0);
/// // Nothing nearby: the command passes unchanged.
/// let out = filter.filter(&want, dt, &[]);
/// assert_eq!(out.twist, want);
/// // A wall 5.5 cm in front of the body (front face at x = 0.38 m), 5 mm outside the
/// // 5 cm margin: the filter allows at most alpha h = 1.5 * 0.005 m/s.
/// let wall = Obstacle::cuboid(&Isometry3::translation(0.38 + 0.055 + 0.05, 0.0, 0.2), Vector3::new(0.05, 2.0, 1.0))?;
/// filter.reset();
/// let out = filter.filter(&BaseTwist::new(0.01, 0.0, 0.0), dt, &[wall]);
/// assert!(matches!(out.verdict, SafetyVerdict::Modified { barrier_constraints: 1 }));
/// assert!(out.twist.vx_m_s <= 1.5 * 0.005 + 1e-6);
/// # Ok::<(), tonav_control::ControlError>(())
/// ```
#[derive(Clone, Debug)]
pub struct SafetyFilter {
    config: SafetyFilterConfig,
    footprint: Footprint,
    last: BaseTwist,
}

/// One linear constraint row `a . u <= b`.
type Row = ([f64; 3], f64);

impl SafetyFilter {
    /// A filter whose last output is zero.
    ///
    /// # Errors
    /// [`ControlError::InvalidConfig`] for an invalid configuration.
    pub fn new(config: SafetyFilterConfig, footprint: Footprint) -> Result<Self, ControlError> {
        config.validate()?;
        Ok(Self {
            config,
            footprint,
            last: BaseTwist::ZERO,
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &SafetyFilterConfig {
        &self.config
    }

    /// The footprint.
    #[must_use]
    pub fn footprint(&self) -> &Footprint {
        &self.footprint
    }

    /// Forgets the last output (the acceleration limits start from standing still).
    pub fn reset(&mut self) {
        self.last = BaseTwist::ZERO;
    }

    /// The barrier rows for `obstacles`, the smallest `h` and the number of obstacles
    /// that contributed rows.
    fn barrier_rows(
        &self,
        obstacles: &[Obstacle],
        rows: &mut Vec<Row>,
    ) -> Result<(Option<f64>, usize), StopReason> {
        let c = &self.config;
        let mut min_h: Option<f64> = None;
        let mut nearby = 0;
        let corners = self.footprint.corners();
        for obstacle in obstacles {
            let contact = parry3d::query::contact(
                &self.footprint.pose,
                &self.footprint.cuboid,
                &obstacle.pose,
                obstacle.shape(),
                c.influence_m as f32,
            )
            .map_err(|_| StopReason::UnsupportedGeometry)?;
            let Some(contact) = contact else { continue };
            let h = f64::from(contact.dist) - c.margin_m;
            let h_rows = if obstacle.unknown { h.max(0.0) } else { h };
            let n = contact.normal1;
            let n = [f64::from(n.x), f64::from(n.y), f64::from(n.z)];
            if !h.is_finite() || n.iter().any(|v| !v.is_finite()) {
                return Err(StopReason::DegenerateGeometry);
            }
            // One row per footprint corner: the clearance of corner i along n is at least
            // `dist + (s_max - n . c_i)`. A single closest-point row would let a yaw rate
            // "pay" for forward speed when a face touches (rotating either way brings a
            // corner closer); the corner rows do not.
            let support = |k: &[f64; 3]| n[0] * k[0] + n[1] * k[1] + n[2] * k[2];
            let s_max = corners
                .iter()
                .map(support)
                .fold(f64::NEG_INFINITY, f64::max);
            for k in &corners {
                let h_k = h_rows + (s_max - support(k));
                if h_k > c.influence_m {
                    continue;
                }
                rows.push(([n[0], n[1], n[1] * k[0] - n[0] * k[1]], c.alpha_1_s * h_k));
            }
            min_h = Some(min_h.map_or(h, |m| m.min(h)));
            nearby += 1;
        }
        Ok((min_h, nearby))
    }

    /// Filters `desired` for the obstacles around the base, `dt` after the previous
    /// command. Never fails: problems become [`SafetyVerdict::Stopped`].
    pub fn filter(
        &mut self,
        desired: &BaseTwist,
        dt: TimeDelta,
        obstacles: &[Obstacle],
    ) -> SafetyOutput {
        let c = self.config;
        if !desired.is_finite() {
            return self.stop(StopReason::NonFiniteCommand, None);
        }
        if dt.is_negative() {
            return self.stop(StopReason::NegativeInterval, None);
        }
        let dt_s = dt.min(c.max_step).as_secs_f64();
        let last = [self.last.vx_m_s, self.last.vy_m_s, self.last.yaw_rate_rad_s];
        let vmax = [c.max_vx_m_s, c.max_vy_m_s, c.max_yaw_rate_rad_s];
        let amax = [c.max_accel_m_s2, c.max_accel_m_s2, c.max_yaw_accel_rad_s2];
        let mut lo = [0.0; 3];
        let mut hi = [0.0; 3];
        let mut rows: Vec<Row> = Vec::with_capacity(6 + 4 * obstacles.len());
        for i in 0..3 {
            hi[i] = vmax[i].min(last[i] + amax[i] * dt_s);
            lo[i] = (-vmax[i]).max(last[i] - amax[i] * dt_s);
            if lo[i].is_nan() || hi[i].is_nan() || lo[i] > hi[i] {
                return self.stop(StopReason::Infeasible, None);
            }
            let mut e = [0.0; 3];
            e[i] = 1.0;
            rows.push((e, hi[i]));
            e[i] = -1.0;
            rows.push((e, -lo[i]));
        }
        let (min_h, barriers) = match self.barrier_rows(obstacles, &mut rows) {
            Ok(v) => v,
            Err(reason) => return self.stop(reason, None),
        };
        // Drop barrier rows that no twist inside the box can violate (exact: the
        // maximum of a . u over the box is sum_i max(a_i lo_i, a_i hi_i)), and keep only
        // the tightest of rows with identical coefficients (corner pairs that differ in
        // height alone).
        let barrier_rows = rows[6..].to_vec();
        let mut kept = 6;
        for r in 6..rows.len() {
            let (a, b) = rows[r];
            let sup: f64 = (0..3).map(|i| (a[i] * lo[i]).max(a[i] * hi[i])).sum();
            if sup <= b {
                continue;
            }
            if let Some(twin) = rows[6..kept].iter_mut().find(|(a2, _)| *a2 == a) {
                twin.1 = twin.1.min(b);
                continue;
            }
            rows[kept] = (a, b);
            kept += 1;
        }
        rows.truncate(kept);
        let u_des = [desired.vx_m_s, desired.vy_m_s, desired.yaw_rate_rad_s];
        if !c.always_solve {
            if satisfies(&rows, &u_des, 0.0) {
                self.last = *desired;
                return SafetyOutput {
                    twist: *desired,
                    verdict: SafetyVerdict::Unchanged,
                    min_barrier_m: min_h,
                };
            }
            // The box projection minimises ||u - u_des||² over the box alone; if it also
            // meets every barrier row it is the QP's solution, exactly.
            let clamped: [f64; 3] = core::array::from_fn(|i| u_des[i].clamp(lo[i], hi[i]));
            if satisfies(&rows, &clamped, 0.0) {
                let twist = BaseTwist::new(clamped[0], clamped[1], clamped[2]);
                self.last = twist;
                return SafetyOutput {
                    twist,
                    verdict: SafetyVerdict::Modified {
                        barrier_constraints: barriers,
                    },
                    min_barrier_m: min_h,
                };
            }
        }
        match solve(&rows, &u_des) {
            Ok(u) => {
                let u = polish(&rows, &u_des, &u).unwrap_or(u);
                if !satisfies(&rows, &u, 1e-6) {
                    return self.stop(StopReason::SolutionViolatesConstraints, min_h);
                }
                // Clip the solver's interior-point rounding into the box.
                let twist = BaseTwist::new(
                    u[0].clamp(lo[0], hi[0]),
                    u[1].clamp(lo[1], hi[1]),
                    u[2].clamp(lo[2], hi[2]),
                );
                self.last = twist;
                SafetyOutput {
                    twist,
                    verdict: SafetyVerdict::Modified {
                        barrier_constraints: barriers,
                    },
                    min_barrier_m: min_h,
                }
            }
            Err(StopReason::Infeasible) => {
                self.brake_beyond_limits(&vmax, &barrier_rows, &u_des, barriers, min_h)
            }
            Err(reason) => self.stop(reason, min_h),
        }
    }

    /// The QP within the velocity limits alone (see [`SafetyVerdict::BrakedBeyondLimits`]).
    fn brake_beyond_limits(
        &mut self,
        vmax: &[f64; 3],
        barrier_rows: &[Row],
        u_des: &[f64; 3],
        barriers: usize,
        min_h: Option<f64>,
    ) -> SafetyOutput {
        let mut rows: Vec<Row> = Vec::with_capacity(6 + barrier_rows.len());
        for (i, v) in vmax.iter().enumerate() {
            let mut e = [0.0; 3];
            e[i] = 1.0;
            rows.push((e, *v));
            e[i] = -1.0;
            rows.push((e, *v));
        }
        rows.extend_from_slice(barrier_rows);
        let u = match solve(&rows, u_des) {
            Ok(u) => polish(&rows, u_des, &u).unwrap_or(u),
            Err(reason) => return self.stop(reason, min_h),
        };
        if !satisfies(&rows, &u, 1e-6) {
            return self.stop(StopReason::SolutionViolatesConstraints, min_h);
        }
        let twist = BaseTwist::new(
            u[0].clamp(-vmax[0], vmax[0]),
            u[1].clamp(-vmax[1], vmax[1]),
            u[2].clamp(-vmax[2], vmax[2]),
        );
        self.last = twist;
        SafetyOutput {
            twist,
            verdict: SafetyVerdict::BrakedBeyondLimits {
                barrier_constraints: barriers,
            },
            min_barrier_m: min_h,
        }
    }

    fn stop(&mut self, reason: StopReason, min_barrier_m: Option<f64>) -> SafetyOutput {
        self.last = BaseTwist::ZERO;
        SafetyOutput {
            twist: BaseTwist::ZERO,
            verdict: SafetyVerdict::Stopped(reason),
            min_barrier_m,
        }
    }
}

fn satisfies(rows: &[Row], u: &[f64; 3], tol: f64) -> bool {
    rows.iter()
        .all(|(a, b)| a[0] * u[0] + a[1] * u[1] + a[2] * u[2] <= b + tol)
}

/// Refines an interior-point solution to the exact optimum of its active set: the rows
/// within 1e-7 of their bound (linearly independent ones, at most three) are taken as
/// equalities and `u = u_des - A^T (A A^T)^-1 (A u_des - b)`. Accepted only if every
/// multiplier is non-negative and every row holds (KKT), so it can only improve on
/// the solver's answer, whose complementarity slack biases inactive-but-near rows by
/// about `mu / slack` (1e-5 m/s at 1 mm from a limit).
fn polish(rows: &[Row], u_des: &[f64; 3], u: &[f64; 3]) -> Option<[f64; 3]> {
    let dot = |a: &[f64; 3], b: &[f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let mut active: Vec<Row> = Vec::with_capacity(3);
    // Gram-Schmidt basis of the active rows taken so far, to skip dependent ones.
    let mut basis: Vec<[f64; 3]> = Vec::with_capacity(3);
    for &(a, b) in rows {
        if b - dot(&a, u) > 1e-7 || active.len() == 3 {
            continue;
        }
        let mut r = a;
        for e in &basis {
            let k = dot(&r, e);
            r = [r[0] - k * e[0], r[1] - k * e[1], r[2] - k * e[2]];
        }
        let norm = dot(&r, &r).sqrt();
        if norm < 1e-9 * dot(&a, &a).sqrt().max(1e-300) {
            continue;
        }
        basis.push([r[0] / norm, r[1] / norm, r[2] / norm]);
        active.push((a, b));
    }
    let k = active.len();
    if k == 0 {
        // Nothing active: the unconstrained optimum (nalgebra's LU cannot solve 0x0).
        return satisfies(rows, u_des, 1e-12).then_some(*u_des);
    }
    let gram = nalgebra::DMatrix::from_fn(k, k, |i, j| dot(&active[i].0, &active[j].0));
    let rhs = nalgebra::DVector::from_fn(k, |i, _| dot(&active[i].0, u_des) - active[i].1);
    let lambda = gram.lu().solve(&rhs)?;
    if lambda.iter().any(|l| !l.is_finite() || *l < -1e-12) {
        return None;
    }
    let mut out = *u_des;
    for (i, (a, _)) in active.iter().enumerate() {
        for c in 0..3 {
            out[c] -= a[c] * lambda[i];
        }
    }
    satisfies(rows, &out, 1e-12).then_some(out)
}

/// `min ||u - u_des||²` subject to `rows`, with clarabel: `P = 2 I`, `q = -2 u_des`,
/// `A u + s = b`, `s >= 0`.
fn solve(rows: &[Row], u_des: &[f64; 3]) -> Result<[f64; 3], StopReason> {
    let p = CscMatrix::new(3, 3, vec![0, 1, 2, 3], vec![0, 1, 2], vec![2.0; 3]);
    let q: Vec<f64> = u_des.iter().map(|v| -2.0 * v).collect();
    let m = rows.len();
    let mut colptr = Vec::with_capacity(4);
    let mut rowval = Vec::with_capacity(3 * m);
    let mut nzval = Vec::with_capacity(3 * m);
    colptr.push(0);
    for col in 0..3 {
        for (i, (a, _)) in rows.iter().enumerate() {
            if a[col] != 0.0 {
                rowval.push(i);
                nzval.push(a[col]);
            }
        }
        colptr.push(rowval.len());
    }
    let a = CscMatrix::new(m, 3, colptr, rowval, nzval);
    let b: Vec<f64> = rows.iter().map(|(_, b)| *b).collect();
    let cones: [SupportedConeT<f64>; 1] = [NonnegativeConeT(m)];
    let settings = DefaultSettings {
        verbose: false,
        ..DefaultSettings::default()
    };
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings)
        .map_err(|_| StopReason::SolverFailed(SolverFailure::Setup))?;
    solver.solve();
    let x = &solver.solution.x;
    match solver.solution.status {
        SolverStatus::Solved if x.len() == 3 && x.iter().all(|v| v.is_finite()) => {
            Ok([x[0], x[1], x[2]])
        }
        SolverStatus::Solved => Err(StopReason::SolverFailed(SolverFailure::NonFiniteSolution)),
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            Err(StopReason::Infeasible)
        }
        SolverStatus::DualInfeasible => {
            Err(StopReason::SolverFailed(SolverFailure::DualInfeasible))
        }
        SolverStatus::AlmostDualInfeasible => {
            Err(StopReason::SolverFailed(SolverFailure::DualInfeasible))
        }
        SolverStatus::AlmostSolved => Err(StopReason::SolverFailed(SolverFailure::AlmostSolved)),
        SolverStatus::MaxIterations => Err(StopReason::SolverFailed(SolverFailure::MaxIterations)),
        SolverStatus::MaxTime => Err(StopReason::SolverFailed(SolverFailure::MaxTime)),
        SolverStatus::NumericalError => {
            Err(StopReason::SolverFailed(SolverFailure::NumericalError))
        }
        SolverStatus::InsufficientProgress => Err(StopReason::SolverFailed(
            SolverFailure::InsufficientProgress,
        )),
        _ => Err(StopReason::SolverFailed(SolverFailure::Other)),
    }
}

fn check_half_extents(h: &Vector3<f64>) -> Result<(), ControlError> {
    for v in h.iter() {
        if !(v.is_finite() && *v > 0.0) {
            return Err(ControlError::InvalidConfig {
                what: "box half extent (m)",
                value: *v,
                why: "must be finite and > 0",
            });
        }
    }
    Ok(())
}

fn check_pose(p: &Pose3) -> Result<(), ControlError> {
    let t = p.translation.vector;
    let q = p.rotation.coords;
    for v in t.iter().chain(q.iter()) {
        if !v.is_finite() {
            return Err(ControlError::InvalidConfig {
                what: "pose component",
                value: *v,
                why: "must be finite",
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Isometry3;

    fn wall_ahead(gap_m: f64) -> Obstacle {
        Obstacle::cuboid(
            &Isometry3::translation(0.38 + gap_m + 0.05, 0.0, 0.2),
            Vector3::new(0.05, 2.0, 1.0),
        )
        .unwrap()
    }

    #[test]
    fn opposite_penetrations_are_infeasible() {
        let mut f = SafetyFilter::new(SafetyFilterConfig::default(), Footprint::go2w()).unwrap();
        let front = Obstacle::cuboid(
            &Isometry3::translation(0.40, 0.0, 0.2),
            Vector3::new(0.05, 2.0, 1.0),
        )
        .unwrap();
        let back = Obstacle::cuboid(
            &Isometry3::translation(-0.40, 0.0, 0.2),
            Vector3::new(0.05, 2.0, 1.0),
        )
        .unwrap();
        let out = f.filter(
            &BaseTwist::new(0.1, 0.0, 0.0),
            TimeDelta::from_millis(10),
            &[front, back],
        );
        assert_eq!(out.verdict, SafetyVerdict::Stopped(StopReason::Infeasible));
        assert!(out.twist.is_zero());
    }

    #[test]
    fn too_fast_to_brake_within_the_limits_brakes_harder() {
        let cfg = SafetyFilterConfig::default();
        let mut f = SafetyFilter::new(cfg, Footprint::go2w()).unwrap();
        // Ramp up to 0.5 m/s with nothing around.
        for _ in 0..100 {
            f.filter(
                &BaseTwist::new(0.5, 0.0, 0.0),
                TimeDelta::from_millis(10),
                &[],
            );
        }
        // A wall appears 6 cm away: alpha h = 1.5 * 0.01 = 0.015 m/s allowed, but braking
        // from 0.5 m/s at 1 m/s² in 10 ms only reaches 0.49 m/s: the filter brakes to
        // the barrier's bound at once instead of stopping.
        let out = f.filter(
            &BaseTwist::new(0.5, 0.0, 0.0),
            TimeDelta::from_millis(10),
            &[wall_ahead(0.06)],
        );
        assert_eq!(
            out.verdict,
            SafetyVerdict::BrakedBeyondLimits {
                barrier_constraints: 1
            }
        );
        assert!((out.twist.vx_m_s - 1.5 * 0.01).abs() < 1e-3, "{out:?}");
    }

    #[test]
    fn far_obstacles_do_not_constrain() {
        let mut f = SafetyFilter::new(SafetyFilterConfig::default(), Footprint::go2w()).unwrap();
        let out = f.filter(
            &BaseTwist::new(0.005, 0.0, 0.0),
            TimeDelta::from_millis(10),
            &[wall_ahead(3.0)],
        );
        assert_eq!(out.verdict, SafetyVerdict::Unchanged);
        assert_eq!(out.min_barrier_m, None);
    }

    #[test]
    fn rejects_non_finite_command_and_bad_geometry() {
        let mut f = SafetyFilter::new(SafetyFilterConfig::default(), Footprint::go2w()).unwrap();
        let out = f.filter(
            &BaseTwist::new(f64::NAN, 0.0, 0.0),
            TimeDelta::from_millis(10),
            &[],
        );
        assert_eq!(
            out.verdict,
            SafetyVerdict::Stopped(StopReason::NonFiniteCommand)
        );
        assert!(Obstacle::convex_hull(&[Point3::origin(); 3]).is_err());
        assert!(Obstacle::point(&Point3::origin(), -1.0).is_err());
        assert!(Obstacle::cuboid(&Isometry3::identity(), Vector3::new(0.0, 1.0, 1.0)).is_err());
    }

    #[test]
    fn an_obstacle_inside_the_footprint_never_passes_unchanged() {
        let mut f = SafetyFilter::new(SafetyFilterConfig::default(), Footprint::go2w()).unwrap();
        for p in [Point3::new(0.0, 0.0, 0.2), Point3::new(0.3, 0.1, 0.1)] {
            let inside = Obstacle::point(&p, 0.0).unwrap();
            f.reset();
            let out = f.filter(
                &BaseTwist::new(0.005, 0.0, 0.0),
                TimeDelta::from_millis(10),
                &[inside],
            );
            assert_ne!(out.verdict, SafetyVerdict::Unchanged, "{p:?}: {out:?}");
            assert!(out.min_barrier_m.is_none_or(|h| h < 0.0));
        }
    }

    #[test]
    fn point_cloud_selection_is_nearest_first() {
        let fp = Footprint::go2w();
        let pts = [
            Point3::new(2.0, 0.0, 0.2),
            Point3::new(0.6, 0.0, 0.2),
            Point3::new(f64::NAN, 0.0, 0.2),
            Point3::new(0.9, 0.0, 0.2),
            Point3::new(9.0, 0.0, 0.2),
        ];
        let obs = nearest_points_as_obstacles(&pts, &fp, 1.5, 0.02, 2).unwrap();
        assert_eq!(obs.len(), 2);
        assert_eq!(obs[0].pose.translation.x, 0.6);
        assert_eq!(obs[1].pose.translation.x, 0.9);
    }
}
