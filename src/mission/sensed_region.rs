//! The floor the camera has seen, remembered in the odometry frame: the safety filter
//! keeps the base out of the rest.
//!
//! The floor is cut into square cells of [`CELL_M`]. A frame *sees* a cell when a point
//! of the cell's column between the obstacle heights (the lowest, the highest, two
//! between, and the one on the image's principal row) is in the image and nothing at
//! its pixel is more than a cell nearer: an obstacle standing in the column would then
//! be in the frame's depth cloud (or in the
//! [`ObstacleMemory`](super::obstacle_memory::ObstacleMemory) once it has left the view
//! below the camera). A cell in the image but hidden behind something nearer is unseen
//! again, whatever an earlier frame saw there (something may have appeared in front of
//! it). Everything else is unseen: beside and behind the camera, behind what it sees,
//! and farther than `range_m`.
//!
//! Seen cells are forgotten when older than `memory_s` or farther than `range_m` from
//! the base (coming back, the base must see them again). The seen cells next
//! to the footprint stay seen while the base stands beside them (nothing
//! is added that way: the base only ever stands where it has seen). At the first frame,
//! the floor within `clear_at_start_m` of the camera is taken as seen: a forward camera
//! cannot see beside its own body, and the operator places the robot with room around
//! it, as with any robot.
//!
//! The unseen cells next to a seen one within reach of the footprint (the frontier)
//! become point obstacles at their centres ([`SensedRegion::unseen_obstacles`]) that the
//! safety filter keeps at least half a cell away from the footprint: the footprint stays
//! out of every cell no recent frame has seen (exactly along the grid's axes, to within
//! 21 % of a cell's half-diagonal at its corners).

use std::collections::HashMap;

use tonav_control::{Footprint, Obstacle, nearest_point_indices};
use tonav_core::nalgebra::{Point3, Vector2, Vector3};
use tonav_core::{Pose3, TimeDelta, Timestamp};

use super::obstacle_memory::FrameView;

/// Side of a floor cell, m.
pub(crate) const CELL_M: f64 = 0.1;

/// At most this many unseen cells (the nearest to the footprint) constrain the safety
/// filter.
pub(crate) const UNSEEN_MAX_POINTS: usize = 16;

/// Heights tested per cell: this many, evenly from the lowest to the highest obstacle.
const COLUMN_SAMPLES: usize = 4;

/// A floor cell's indices: its corner is at `CELL_M` times them.
pub(crate) type Cell = (i64, i64);

/// The cell holding the floor point `xy`.
pub(crate) fn cell_of(xy: &Vector2<f64>) -> Cell {
    (
        (xy.x / CELL_M).floor() as i64,
        (xy.y / CELL_M).floor() as i64,
    )
}

/// The centre of `cell`, m.
pub(crate) fn centre_of(cell: Cell) -> Vector2<f64> {
    Vector2::new(
        (cell.0 as f64 + 0.5) * CELL_M,
        (cell.1 as f64 + 0.5) * CELL_M,
    )
}

/// The cells whose centres lie within `radius_m` of `xy`.
fn cells_within(xy: Vector2<f64>, radius_m: f64) -> impl Iterator<Item = Cell> {
    let (lo, hi) = (
        cell_of(&(xy - Vector2::repeat(radius_m))),
        cell_of(&(xy + Vector2::repeat(radius_m))),
    );
    (lo.0..=hi.0)
        .flat_map(move |i| (lo.1..=hi.1).map(move |j| (i, j)))
        .filter(move |&c| (centre_of(c) - xy).norm() <= radius_m)
}

/// When a cell was seen.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Seen {
    /// Around the start pose: never too old, forgotten only by range.
    AtStart,
    /// By a frame at this capture time (or the base stood beside it then).
    At(Timestamp),
}

/// See the module docs.
#[derive(Debug)]
pub(crate) struct SensedRegion {
    memory_s: f64,
    range_m: f64,
    heights_m: [f64; COLUMN_SAMPLES],
    footprint: Footprint,
    keep_band_m: f64,
    unseen_radius_m: f64,
    clear_at_start_m: f64,
    started: bool,
    cells: HashMap<Cell, Seen>,
}

/// What a [`SensedRegion`] is built from.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SensedRegionConfig {
    /// Seen cells are forgotten after this long, s (> 0).
    pub(crate) memory_s: f64,
    /// Seen cells farther than this from the base are forgotten, m.
    pub(crate) range_m: f64,
    /// The lowest and highest obstacle heights above the floor, m.
    pub(crate) heights_m: (f64, f64),
    /// The safety filter's margin, m.
    pub(crate) margin_m: f64,
    /// The floor within this of the camera at the first frame counts as seen, m.
    pub(crate) clear_at_start_m: f64,
}

impl SensedRegion {
    /// An empty region for `footprint` (base frame).
    pub(crate) fn new(config: &SensedRegionConfig, footprint: Footprint) -> Self {
        let (lo, hi) = config.heights_m;
        let step = (hi - lo) / (COLUMN_SAMPLES - 1) as f64;
        Self {
            memory_s: config.memory_s,
            range_m: config.range_m,
            heights_m: core::array::from_fn(|i| lo + step * i as f64),
            footprint,
            // The filter keeps the footprint `margin_m` from an unseen point of this
            // radius: together at least half a cell from the centre, so the footprint
            // stays out of the unseen cell; the seen cells that close stay seen.
            unseen_radius_m: (CELL_M / 2.0 - config.margin_m).max(0.0),
            keep_band_m: config.margin_m.max(CELL_M / 2.0) + CELL_M / 2.0,
            clear_at_start_m: config.clear_at_start_m,
            started: false,
            cells: HashMap::new(),
        }
    }

    /// Whether the cell holding the floor point `xy` (odometry frame) counts as seen.
    pub(crate) fn is_seen(&self, xy: &Vector2<f64>) -> bool {
        self.cells.contains_key(&cell_of(xy))
    }

    /// Takes a new frame captured at `now`, seen as `view`, with the base at
    /// `world_from_base` (odometry).
    pub(crate) fn update(&mut self, now: Timestamp, world_from_base: &Pose3, view: &FrameView<'_>) {
        let base_xy = world_from_base.translation.vector.xy();
        if !self.started {
            self.started = true;
            let camera_xy = view.world_from_camera.translation.vector.xy();
            for c in cells_within(camera_xy, self.clear_at_start_m) {
                self.cells.insert(c, Seen::AtStart);
            }
        }
        let (memory_s, range_m) = (self.memory_s, self.range_m);
        self.cells.retain(|&c, seen| {
            let young = match seen {
                Seen::AtStart => true,
                Seen::At(t) => {
                    now.checked_since(*t).map_or(0.0, TimeDelta::as_secs_f64) <= memory_s
                }
            };
            young && (centre_of(c) - base_xy).norm() <= range_m
        });
        let base_from_world = world_from_base.inverse();
        let fp_z = self.footprint.centre_m().z;
        let reach = self.footprint.turning_radius_m() + self.keep_band_m + CELL_M;
        for c in cells_within(base_xy, reach) {
            let xy = centre_of(c);
            let p = base_from_world * Point3::new(xy.x, xy.y, 0.0);
            let clearance = self
                .footprint
                .distance_to_point(&Point3::new(p.x, p.y, fp_z));
            match self.cells.get_mut(&c) {
                // Beside the base: stays seen while it stands there.
                Some(seen @ Seen::At(_)) if clearance <= self.keep_band_m => *seen = Seen::At(now),
                // Under the base: it drove there, so the floor is free.
                None if clearance <= 0.0 => {
                    self.cells.insert(c, Seen::At(now));
                }
                _ => {}
            }
        }
        let (lo, hi) = (self.heights_m[0], self.heights_m[COLUMN_SAMPLES - 1]);
        // The world's vertical in the camera frame: a column's points move along it.
        let up_camera = view
            .world_from_camera
            .inverse_transform_vector(&Vector3::z());
        for c in cells_within(base_xy, range_m) {
            let xy = centre_of(c);
            let on_floor = base_from_world * Point3::new(xy.x, xy.y, 0.0);
            let at = |z: f64| world_from_base * Point3::new(on_floor.x, on_floor.y, z);
            // The column's point on the image's principal row: in view whenever the
            // column is within the horizontal field of view, however near.
            let floor_camera = view.world_from_camera.inverse_transform_point(&at(0.0));
            let on_axis =
                (up_camera.y.abs() > 1e-9).then(|| (-floor_camera.y / up_camera.y).clamp(lo, hi));
            let (mut visible, mut hidden) = (false, false);
            for z in self.heights_m.iter().copied().chain(on_axis) {
                if let Some(s) = view.sight(&at(z)) {
                    if s.surface_depth_m >= s.point_depth_m - CELL_M {
                        visible = true;
                        break;
                    }
                    hidden = true;
                }
            }
            if visible {
                self.cells.insert(c, Seen::At(now));
            } else if hidden {
                // In view but behind something nearer: what was seen there before may
                // have changed (something appeared in front of it, or it is hiding).
                self.cells.remove(&c);
            }
        }
    }

    /// The unseen cells next to a seen one whose centres are within `influence_m` of the
    /// footprint, as point obstacles in the base frame (at the footprint's centre
    /// height), the nearest [`UNSEEN_MAX_POINTS`] first. Their radius is what the
    /// filter's margin lacks of half a cell: the footprint stays out of unseen cells.
    pub(crate) fn unseen_obstacles(
        &self,
        world_from_base: &Pose3,
        influence_m: f64,
    ) -> Vec<Obstacle> {
        let base_from_world = world_from_base.inverse();
        let fp_z = self.footprint.centre_m().z;
        let front_m = self.footprint.front_m();
        let mut frontier: Vec<Cell> = self
            .cells
            .keys()
            .flat_map(|&(i, j)| [(i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)])
            .filter(|c| !self.cells.contains_key(c))
            .collect();
        frontier.sort_unstable();
        frontier.dedup();
        let points: Vec<Point3<f64>> = frontier
            .into_iter()
            .map(|c| {
                let xy = centre_of(c);
                let p = base_from_world * Point3::new(xy.x, xy.y, 0.0);
                Point3::new(p.x, p.y, fp_z)
            })
            // Ahead of the body is where the camera looks.
            .filter(|p| p.x <= front_m)
            .collect();
        let r = self.unseen_radius_m;
        nearest_point_indices(&points, &self.footprint, influence_m, r, UNSEEN_MAX_POINTS)
            .into_iter()
            .filter_map(|i| Obstacle::unknown_point(&points[i], r).ok())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use tonav_control::{SafetyFilter, SafetyFilterConfig};
    use tonav_core::BaseTwist;
    use tonav_core::nalgebra::{Isometry3, Vector3};

    use super::super::perception::tests::{base_from_camera, with_uniform_view};
    use super::*;

    fn footprint() -> Footprint {
        Footprint::cuboid(
            &Isometry3::translation(0.0, 0.0, 0.2),
            Vector3::new(0.35, 0.2, 0.2),
        )
        .unwrap()
    }

    /// The test camera at the front of the footprint, 0.4 m up, looking along x.
    fn camera() -> Pose3 {
        Isometry3::translation(0.35, 0.0, 0.0) * base_from_camera()
    }

    fn region(clear_at_start_m: f64) -> SensedRegion {
        SensedRegion::new(
            &SensedRegionConfig {
                memory_s: 60.0,
                range_m: 1.5,
                heights_m: (0.05, 1.0),
                margin_m: 0.05,
                clear_at_start_m,
            },
            footprint(),
        )
    }

    fn planar(x: f64, y: f64, yaw: f64) -> Pose3 {
        Isometry3::new(Vector3::new(x, y, 0.0), Vector3::z() * yaw)
    }

    /// One frame of uniform `depth` (a wall facing the camera; NaN: no reading) at `ms`.
    fn see(region: &mut SensedRegion, ms: u64, world_from_base: &Pose3, depth: f32) {
        with_uniform_view(world_from_base * camera(), depth, |view| {
            region.update(Timestamp::from_millis(ms).unwrap(), world_from_base, view);
        });
    }

    fn seen(region: &SensedRegion, x: f64, y: f64) -> bool {
        region.is_seen(&Vector2::new(x, y))
    }

    #[test]
    fn the_view_the_start_and_the_floor_driven_over_are_seen_the_rest_is_not() {
        // (Points at cell centres: 0.1 m cells.)
        let mut r = region(1.0);
        see(&mut r, 0, &Isometry3::identity(), 8.0);
        // In the 56 deg view, however near the camera: seen.
        assert!(seen(&r, 1.25, 0.05) && seen(&r, 0.45, 0.05) && seen(&r, 1.35, 0.35));
        // Within 1 m of the camera at the start: seen; beside the view beyond it and
        // behind: not.
        assert!(seen(&r, -0.35, 0.35));
        assert!(!seen(&r, 0.45, 1.25) && !seen(&r, -0.85, 0.05));
        // No reading at all: nothing new is seen, but the base drove where it stands.
        let mut r = region(0.0);
        see(&mut r, 0, &Isometry3::identity(), f32::NAN);
        assert!(seen(&r, 0.05, 0.05) && seen(&r, 0.25, 0.15));
        assert!(!seen(&r, 0.55, 0.05) && !seen(&r, 0.05, 0.35));
    }

    #[test]
    fn the_unseen_floor_constrains_beside_and_behind_but_not_ahead() {
        let mut r = region(0.0);
        see(&mut r, 0, &Isometry3::identity(), f32::NAN);
        let unseen = r.unseen_obstacles(&Isometry3::identity(), 1.0);
        assert_eq!(unseen.len(), UNSEEN_MAX_POINTS);
        let mut filter = SafetyFilter::new(SafetyFilterConfig::default(), footprint()).unwrap();
        let dt = tonav_core::TimeDelta::from_millis(50);
        // Ahead is the camera's: forward passes unchanged.
        let ahead = BaseTwist::new(0.05, 0.0, 0.0);
        assert_eq!(filter.filter(&ahead, dt, &unseen).twist, ahead);
        // Sideways and turning into the unseen floor (cell centres 5 cm beside the body,
        // at the margin): held.
        for twist in [BaseTwist::new(0.0, 0.3, 0.0), BaseTwist::new(0.0, 0.0, 0.5)] {
            filter.reset();
            let out = filter.filter(&twist, dt, &unseen).twist;
            assert!(out.vy_m_s.abs() < 1e-6, "{twist:?} -> {out:?}");
            assert!(out.yaw_rate_rad_s.abs() < 1e-6, "{twist:?} -> {out:?}");
        }
        // Backwards: the cell centres behind are 10 cm away, 5 cm beyond the margin, so
        // at most alpha * 0.05 m/s towards them.
        filter.reset();
        let out = filter
            .filter(&BaseTwist::new(-0.3, 0.0, 0.0), dt, &unseen)
            .twist;
        let alpha = SafetyFilterConfig::default().alpha_1_s;
        assert!(out.vx_m_s >= -alpha * 0.05 - 1e-6, "{out:?}");
    }

    #[test]
    fn seen_floor_is_forgotten_when_old_or_far_but_not_under_the_base() {
        let mut r = region(0.0);
        see(&mut r, 0, &Isometry3::identity(), 8.0);
        assert!(seen(&r, 1.25, 0.05));
        // 61 s later, blind: the view is forgotten, the floor under the base is not.
        see(&mut r, 61_000, &Isometry3::identity(), f32::NAN);
        assert!(!seen(&r, 1.25, 0.05) && seen(&r, 0.05, 0.05));
        // 2 m away: the start is out of range.
        see(&mut r, 61_100, &planar(-2.0, 0.0, 0.0), f32::NAN);
        assert!(!seen(&r, 0.05, 0.05));
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]

        /// Whatever the base is asked to do and whatever the camera shows, the safety
        /// filter with the unseen floor never lets the footprint onto a cell the region
        /// had not seen, except ahead of its front (where the camera looks).
        #[test]
        fn the_base_never_moves_into_floor_it_has_not_seen(
            commands in proptest::collection::vec(
                ((-0.3f64..0.3, -0.3f64..0.3, -0.8f64..0.8), 1usize..30, 0.3f32..8.0),
                1..8,
            ),
            clear_at_start_m in 0.0f64..1.0,
        ) {
            let mut r = region(clear_at_start_m);
            let fp = footprint();
            let mut filter = SafetyFilter::new(SafetyFilterConfig::default(), fp).unwrap();
            let dt_s = 0.05;
            let dt = tonav_core::TimeDelta::from_millis(50);
            let (mut x, mut y, mut yaw) = (0.0f64, 0.0f64, 0.0f64);
            let mut ms = 0;
            for ((vx, vy, w), steps, depth) in commands {
                for _ in 0..steps {
                    let before = planar(x, y, yaw);
                    see(&mut r, ms, &before, depth);
                    let unseen = r.unseen_obstacles(&before, 1.5);
                    let u = filter.filter(&BaseTwist::new(vx, vy, w), dt, &unseen).twist;
                    let (s, c) = yaw.sin_cos();
                    x += (c * u.vx_m_s - s * u.vy_m_s) * dt_s;
                    y += (s * u.vx_m_s + c * u.vy_m_s) * dt_s;
                    yaw += u.yaw_rate_rad_s * dt_s;
                    ms += 50;
                    let after = planar(x, y, yaw);
                    // Every cell centre now under the footprint was seen, or lay ahead.
                    for cell in cells_within(Vector2::new(x, y), 0.5) {
                        let xy = centre_of(cell);
                        let at = |pose: &Pose3| {
                            let p = pose.inverse() * Point3::new(xy.x, xy.y, 0.0);
                            Point3::new(p.x, p.y, 0.2)
                        };
                        if fp.distance_to_point(&at(&after)) <= 0.0 && !r.cells.contains_key(&cell) {
                            proptest::prop_assert!(
                                at(&before).x > fp.front_m(),
                                "moved onto unseen cell {cell:?} from {before:?} to {after:?}"
                            );
                        }
                    }
                }
            }
        }
    }
}
