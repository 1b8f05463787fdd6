//! Obstacles that left the camera's view, remembered in the odometry frame.
//!
//! The safety filter sees only what the forward camera sees. An obstacle lower than the
//! camera's view leaves the image before the base reaches it (a 0.3 m box leaves the
//! simulator's level camera's view ~0.8 m ahead of the base), and one beside the path
//! leaves it when the base turns. The memory keeps every depth point of the cloud, one
//! per [`VOXEL_M`] cell, in the odometry frame, and hands back those the newest frame
//! did not see again, in the base frame, with that frame's cloud.
//!
//! A remembered point is forgotten when a frame *sees past it*: it projects onto the
//! image and the frame's depth at its pixel is valid and more than
//! [`SEEN_PAST_TOLERANCE_M`] beyond it (whatever was there has gone). A point out of the
//! image, behind the camera, occluded by something nearer, or at a pixel without valid
//! depth (a dropout, or nearer than the sensor's minimum range) is kept, until it is
//! older than `memory_s` or farther than `range_m` from the base. A point within
//! `keep_m` of the footprint ([`ObstacleMemory::keeping_near`]) does not age while the
//! base stands beside it: forgetting it would let the base drive into it. At most
//! [`MEMORY_POINTS`] are kept, the newest first.

use std::collections::{HashMap, HashSet};

use tonav_control::Footprint;
use tonav_core::nalgebra::Point3;
use tonav_core::{CameraIntrinsics, DepthRange, Pose3, TimeDelta, Timestamp};

/// At most this many remembered points (the newest kept).
pub(crate) const MEMORY_POINTS: usize = 4096;

/// The memory keeps one point per cube of this side, m (the newest seen in it).
pub(crate) const VOXEL_M: f64 = 0.05;

/// A frame sees past a point when its depth at the point's pixel is more than this
/// beyond the point's depth, m: larger than the depth step between neighbouring pixels
/// on a surface seen at a grazing angle (2.6 cm per row for a box top 0.2 m below the
/// simulator's camera at 0.85 m).
pub(crate) const SEEN_PAST_TOLERANCE_M: f64 = 0.1;

/// What a frame's depth looks like to the memory.
pub(crate) struct FrameView<'a> {
    /// The frame's intrinsics.
    pub(crate) intrinsics: &'a CameraIntrinsics,
    /// The frame's depth, m, row-major (`NaN` where invalid).
    pub(crate) depth_m: &'a [f32],
    /// The valid depth range.
    pub(crate) range: &'a DepthRange,
    /// The camera's pose in the odometry frame at the frame's capture.
    pub(crate) world_from_camera: Pose3,
}

/// What a frame shows in the direction of a point.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Sight {
    /// The point's depth along the optical axis, m.
    pub(crate) point_depth_m: f64,
    /// The frame's valid depth at the point's pixel, m.
    pub(crate) surface_depth_m: f64,
}

impl FrameView<'_> {
    /// What the frame shows towards `world_point`; `None` when the point projects
    /// outside the image or behind the camera, or its pixel has no valid depth.
    pub(crate) fn sight(&self, world_point: &Point3<f64>) -> Option<Sight> {
        let pc = self.world_from_camera.inverse_transform_point(world_point);
        let uv = self.intrinsics.project(&pc)?;
        if !self.intrinsics.contains(&uv) {
            return None;
        }
        let (w, h) = self.intrinsics.size();
        let u = (uv.x.round().max(0.0) as usize).min(w as usize - 1);
        let v = (uv.y.round().max(0.0) as usize).min(h as usize - 1);
        let d = f64::from(self.depth_m[v * w as usize + u]);
        self.range.contains(d).then_some(Sight {
            point_depth_m: pc.z,
            surface_depth_m: d,
        })
    }

    /// Whether this frame sees past `world_point` (it is gone).
    fn sees_past(&self, world_point: &Point3<f64>) -> bool {
        self.sight(world_point)
            .is_some_and(|s| s.surface_depth_m > s.point_depth_m + SEEN_PAST_TOLERANCE_M)
    }
}

type Voxel = (i64, i64, i64);

fn voxel_of(p: &Point3<f64>) -> Voxel {
    let cell = |x: f64| (x / VOXEL_M).floor() as i64;
    (cell(p.x), cell(p.y), cell(p.z))
}

/// See the module docs.
#[derive(Debug)]
pub(crate) struct ObstacleMemory {
    memory_s: f64,
    range_m: f64,
    /// Per cell: the point (odometry frame) and when it was last seen (or the base last
    /// stood beside it).
    cells: HashMap<Voxel, (Timestamp, Point3<f64>)>,
    /// Points this close to the footprint do not age, m.
    keep_near: Option<(Footprint, f64)>,
}

impl ObstacleMemory {
    /// A memory keeping points for `memory_s` seconds within `range_m` of the base
    /// (`memory_s == 0`: remembers nothing).
    pub(crate) fn new(memory_s: f64, range_m: f64) -> Self {
        Self {
            memory_s,
            range_m,
            cells: HashMap::new(),
            keep_near: None,
        }
    }

    /// The memory, but points within `keep_m` of `footprint` (base frame) do not age.
    pub(crate) fn keeping_near(self, footprint: Footprint, keep_m: f64) -> Self {
        Self {
            keep_near: Some((footprint, keep_m)),
            ..self
        }
    }

    /// How many points are remembered (those of the newest cloud included).
    #[cfg(test)]
    pub(crate) fn len(&self) -> usize {
        self.cells.len()
    }

    /// Takes a new frame's cloud (`cloud_base`, base frame, base at `world_from_base`)
    /// captured at `now` and seen as `view`; returns the cloud followed by the
    /// remembered points it did not see again, in the base frame.
    pub(crate) fn update(
        &mut self,
        now: Timestamp,
        world_from_base: &Pose3,
        view: &FrameView<'_>,
        cloud_base: &[Point3<f64>],
    ) -> Vec<Point3<f64>> {
        let mut points = cloud_base.to_vec();
        if self.memory_s <= 0.0 {
            return points;
        }
        let base_xy = world_from_base.translation.vector.xy();
        let base_from_world = world_from_base.inverse();
        if let Some((footprint, keep_m)) = &self.keep_near {
            for (seen, p) in self.cells.values_mut() {
                if footprint.distance_to_point(&(base_from_world * *p)) <= *keep_m {
                    *seen = now;
                }
            }
        }
        let (memory_s, range_m) = (self.memory_s, self.range_m);
        self.cells.retain(|_, (seen, p)| {
            let age = now.checked_since(*seen).map_or(0.0, TimeDelta::as_secs_f64);
            age <= memory_s && (p.coords.xy() - base_xy).norm() <= range_m && !view.sees_past(p)
        });
        let mut in_cloud = HashSet::with_capacity(cloud_base.len());
        for p in cloud_base {
            let w = world_from_base * p;
            if (w.coords.xy() - base_xy).norm() <= range_m {
                let voxel = voxel_of(&w);
                self.cells.insert(voxel, (now, w));
                in_cloud.insert(voxel);
            }
        }
        if self.cells.len() > MEMORY_POINTS {
            let mut by_age: Vec<(Timestamp, Voxel)> =
                self.cells.iter().map(|(k, (t, _))| (*t, *k)).collect();
            // Newest first; the oldest beyond the bound are forgotten.
            by_age.sort_unstable_by_key(|&(seen, _)| std::cmp::Reverse(seen));
            for (_, k) in &by_age[MEMORY_POINTS..] {
                self.cells.remove(k);
            }
        }
        points.extend(
            self.cells
                .iter()
                .filter(|(voxel, _)| !in_cloud.contains(*voxel))
                .map(|(_, (_, p))| base_from_world * p),
        );
        points
    }
}

#[cfg(test)]
mod tests {
    use tonav_core::nalgebra::Isometry3;

    use super::super::perception::tests::{base_from_camera, with_uniform_view};
    use super::*;

    fn at(x: f64) -> Pose3 {
        Isometry3::translation(x, 0.0, 0.0)
    }

    fn t(ms: u64) -> Timestamp {
        Timestamp::from_millis(ms).unwrap()
    }

    /// Runs one frame with uniform `depth` seen from a base at `x`.
    fn frame(
        memory: &mut ObstacleMemory,
        ms: u64,
        x: f64,
        depth: f32,
        cloud: &[Point3<f64>],
    ) -> Vec<Point3<f64>> {
        with_uniform_view(at(x) * base_from_camera(), depth, |view| {
            memory.update(t(ms), &at(x), view, cloud)
        })
    }

    /// A low point 0.6 m ahead, on the floor band (0.1 m high).
    fn low_point() -> Point3<f64> {
        Point3::new(0.6, 0.0, 0.1)
    }

    #[test]
    fn a_point_beside_a_standing_base_does_not_age_until_the_base_leaves() {
        let footprint = tonav_control::Footprint::cuboid(
            &Isometry3::translation(0.0, 0.0, 0.2),
            tonav_core::nalgebra::Vector3::new(0.35, 0.2, 0.2),
        )
        .unwrap();
        // 10 cm ahead of the footprint's front, below the camera's view.
        let post = Point3::new(0.45, 0.0, 0.1);
        let mut plain = ObstacleMemory::new(1.0, 1.5);
        let mut kept = ObstacleMemory::new(1.0, 1.5).keeping_near(footprint, 0.15);
        for m in [&mut plain, &mut kept] {
            frame(m, 0, 0.0, f32::NAN, &[post]);
        }
        // 5 s standing in front of it: forgotten by age alone, kept beside the base.
        assert!(frame(&mut plain, 5_000, 0.0, f32::NAN, &[]).is_empty());
        assert_eq!(frame(&mut kept, 5_000, 0.0, f32::NAN, &[]).len(), 1);
        // Backed away 0.5 m it ages again from when the base stood beside it.
        assert_eq!(frame(&mut kept, 5_500, -0.5, f32::NAN, &[]).len(), 1);
        assert!(frame(&mut kept, 6_100, -0.5, f32::NAN, &[]).is_empty());
    }

    #[test]
    fn a_point_that_leaves_the_view_is_remembered_where_it_was() {
        let mut m = ObstacleMemory::new(10.0, 1.5);
        // Seen at 0.6 m ahead (its depth 0.6 m at its pixel): the cloud, nothing more.
        assert_eq!(frame(&mut m, 0, 0.0, 0.6, &[low_point()]), [low_point()]);
        // 0.4 m later it is below the image (0.2 m ahead, 0.3 m under the camera).
        let back = frame(&mut m, 1000, 0.4, f32::NAN, &[]);
        assert_eq!(back.len(), 1);
        assert!(
            (back[0] - Point3::new(0.2, 0.0, 0.1)).norm() < 1e-9,
            "{back:?}"
        );
    }

    #[test]
    fn a_point_seen_past_is_forgotten() {
        let mut m = ObstacleMemory::new(10.0, 1.5);
        let far = Point3::new(1.0, 0.0, 0.4);
        frame(&mut m, 0, 0.0, 1.0, &[far]);
        // Occluded by something nearer: remembered.
        assert_eq!(frame(&mut m, 33, 0.0, 0.5, &[]).len(), 1);
        // Seen again at its depth, but not sampled into the cloud: still remembered.
        assert_eq!(frame(&mut m, 66, 0.0, 1.05, &[]).len(), 1);
        // Then the frame sees 3 m deep behind its pixel: it was not there any more.
        assert!(frame(&mut m, 99, 0.0, 3.0, &[]).is_empty());
        assert_eq!(m.len(), 0);
    }

    #[test]
    fn a_point_seen_again_is_kept_once() {
        let mut m = ObstacleMemory::new(10.0, 1.5);
        let p = Point3::new(1.0, 0.0, 0.4);
        for i in 0..10 {
            assert_eq!(frame(&mut m, i * 33, 0.0, 1.0, &[p]), [p]);
        }
        assert_eq!(m.len(), 1);
    }

    #[test]
    fn old_and_distant_points_are_forgotten_and_zero_seconds_remembers_nothing() {
        let mut m = ObstacleMemory::new(1.0, 1.5);
        frame(&mut m, 0, 0.0, 0.6, &[low_point()]);
        assert_eq!(frame(&mut m, 500, 0.4, f32::NAN, &[]).len(), 1);
        assert!(frame(&mut m, 1_100, 0.4, f32::NAN, &[]).is_empty());

        let mut m = ObstacleMemory::new(10.0, 1.5);
        frame(&mut m, 0, 0.0, 0.6, &[low_point()]);
        assert_eq!(frame(&mut m, 500, 0.4, f32::NAN, &[]).len(), 1);
        // Backed away 2 m: farther than the range.
        assert!(frame(&mut m, 600, -2.0, f32::NAN, &[]).is_empty());

        let mut m = ObstacleMemory::new(0.0, 1.5);
        frame(&mut m, 0, 0.0, 0.6, &[low_point()]);
        assert!(frame(&mut m, 500, 0.4, f32::NAN, &[]).is_empty());
        assert_eq!(m.len(), 0);
    }

    proptest::proptest! {
        /// Whatever the clouds and motion, the memory holds at most MEMORY_POINTS, each
        /// within the range of the base and never older than memory_s.
        #[test]
        fn the_memory_stays_bounded_in_size_age_and_range(
            steps in proptest::collection::vec(
                (-0.3f64..0.3, 0.0f32..3.0, proptest::collection::vec(
                    (-1.5f64..1.5, -1.5f64..1.5, 0.0f64..1.0), 0..400)),
                1..30,
            ),
        ) {
            let (memory_s, range_m) = (0.5, 1.0);
            let mut m = ObstacleMemory::new(memory_s, range_m);
            let mut x = 0.0;
            for (i, (dx, depth, cloud)) in steps.iter().enumerate() {
                x += dx;
                let cloud: Vec<_> = cloud.iter().map(|&(a, b, c)| Point3::new(a, b, c)).collect();
                let back = frame(&mut m, i as u64 * 100, x, *depth, &cloud);
                // The cloud comes back first, unchanged.
                proptest::prop_assert_eq!(&back[..cloud.len()], &cloud[..]);
                proptest::prop_assert!(m.len() <= MEMORY_POINTS);
                for p in &back[cloud.len()..] {
                    proptest::prop_assert!(p.coords.xy().norm() <= range_m + 1e-9, "{p:?}");
                }
                for (seen, _) in m.cells.values() {
                    let age = t(i as u64 * 100).checked_since(*seen).unwrap().as_secs_f64();
                    proptest::prop_assert!(age <= memory_s + 1e-9);
                }
            }
        }
    }
}
