//! The mission's perception front end: the depth of recent frames kept until the
//! segmenter answers for them, the depth-cloud obstacles for the safety filter (with the
//! [`ObstacleMemory`] of those that left the view), and a late mask turned into the
//! estimator's observation of the target and, when the approach aligns with the face,
//! into a robust plane fit of the face's normal.
//!
//! It owns no device and no estimator: the mission loop hands it each frame and each
//! answer, fuses what it returns and counts the outcomes.

use std::collections::VecDeque;

use tonav_control::{Footprint, Obstacle, nearest_points_as_obstacles};
use tonav_core::nalgebra::{Point2, Point3, Vector2, Vector3};
use tonav_core::{
    CameraIntrinsics, DepthImage, DepthRange, Mask, MaskObservation, Pose3, Timestamp,
};
use tonav_filter::{
    FilterError, NormalObservation, PlaneFit, PlaneFitConfig, PlaneFitter, PointObservation,
};
use tonav_hw::RgbdFrame;

use super::obstacle_memory::{FrameView, ObstacleMemory};
use super::sensed_region::{SensedRegion, SensedRegionConfig};
use super::{MissionError, PerceptionSettings};

/// The latest camera frames' depth, kept until the segmenter answers for them.
pub(crate) const DEPTH_FRAMES: usize = 24;

/// At most this many of a mask's depth pixels go into its plane fit (a regular
/// subsample of the mask): the fit's cost grows with them, its accuracy barely.
pub(crate) const MAX_PLANE_POINTS: usize = 256;

/// Remembered obstacle points within the safety margin and this much more of the
/// footprint do not age while the base stands beside them, m (the base stops at the
/// margin: a band to back away in).
pub(crate) const KEEP_BEYOND_MARGIN_M: f64 = 0.1;

/// What the safety filter needs from the front end.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ObstacleSetup {
    /// The filter's footprint (base frame).
    pub(crate) footprint: Footprint,
    /// Obstacles farther than this from the footprint are not kept, m.
    pub(crate) influence_m: f64,
    /// The filter's margin, m.
    pub(crate) margin_m: f64,
    /// The floor the camera has seen (for the detour planner).
    pub(crate) sensed: SensedRegionConfig,
    /// The floor no recent frame has seen is kept as obstacles too.
    pub(crate) unseen_is_obstacle: bool,
}

/// What a camera frame was.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum FrameOutcome {
    /// The camera returned the frame it returned before (no new exposure).
    Repeated,
    /// A new frame: its depth is kept and the obstacle cloud is updated; `submit` says
    /// whether to send it to the segmenter (every `segment_every_frames`-th frame).
    New {
        /// Send it to the segmenter.
        submit: bool,
    },
}

/// Why a segmenter answer gave no observation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Unusable {
    /// The segmenter did not find the target.
    NoMask,
    /// The answer is for a frame no longer (or never) kept.
    FrameGone,
    /// The mask has no valid depth, or gives no finite observation.
    NoDepth,
}

/// The target seen in one late mask.
#[derive(Clone, Copy, Debug)]
pub(crate) struct TargetSighting {
    /// The observation for the estimator, stamped with the frame's capture time.
    pub(crate) observation: PointObservation<f64>,
    /// The mask's point in the camera frame, m.
    pub(crate) point_camera_m: [f64; 3],
    /// The face normal of the mask's depth (a front end built with a plane fit only):
    /// `Some(Ok)` a fit, `Some(Err)` none (too few points, not planar, seen edge-on).
    pub(crate) normal: Option<Result<NormalObservation<f64>, FilterError>>,
    /// The centroid of the face's plane fit in the odometry frame (through the camera's
    /// odometry pose at capture), m; `None` without a fit or when the mask reaches the
    /// image's left or right edge (the face is wider than the view, and what is left of
    /// it follows the camera rather than the face).
    pub(crate) face_centre_odom: Option<Point3<f64>>,
}

/// See the module docs.
pub(crate) struct PerceptionFrontEnd {
    settings: PerceptionSettings,
    range: DepthRange,
    intrinsics: CameraIntrinsics,
    base_from_camera: Pose3,
    footprint: Footprint,
    influence_m: f64,
    last_frame: Option<Timestamp>,
    frames_seen: u64,
    /// Capture time, the camera's odometry pose then, and the depth, m.
    depth_ring: VecDeque<(Timestamp, Pose3, Vec<f32>)>,
    scratch: Vec<f32>,
    obstacles: Vec<Obstacle>,
    /// The newest cloud and the remembered points, odometry frame.
    points_odom: Vec<Point3<f64>>,
    clearance_m: f64,
    memory: ObstacleMemory,
    sensed: SensedRegion,
    unseen_is_obstacle: bool,
    plane_fitter: Option<PlaneFitter<f64>>,
    plane_points: Vec<Point3<f64>>,
}

impl PerceptionFrontEnd {
    /// A front end for a camera with `intrinsics` mounted at `base_from_camera`, keeping
    /// the obstacles `safety` asks for. With `plane_fit`, each sighting also carries the
    /// plane fit of its mask's depth.
    ///
    /// # Errors
    /// [`MissionError::Config`] for a bad depth range or plane-fit configuration.
    pub(crate) fn new(
        settings: &PerceptionSettings,
        intrinsics: CameraIntrinsics,
        base_from_camera: Pose3,
        safety: ObstacleSetup,
        plane_fit: Option<PlaneFitConfig<f64>>,
    ) -> Result<Self, MissionError> {
        let ObstacleSetup {
            footprint,
            influence_m,
            margin_m,
            sensed,
            unseen_is_obstacle,
        } = safety;
        let range = DepthRange::new(settings.min_depth_m, settings.max_depth_m)
            .map_err(|e| MissionError::config("perception.min_depth_m", e.to_string()))?;
        let plane_fitter = plane_fit
            .map(PlaneFitter::new)
            .transpose()
            .map_err(|e| MissionError::config("approach.alignment (plane fit)", e.to_string()))?;
        let (w, h) = intrinsics.size();
        Ok(Self {
            settings: settings.clone(),
            range,
            intrinsics,
            base_from_camera,
            footprint,
            influence_m,
            last_frame: None,
            frames_seen: 0,
            depth_ring: VecDeque::with_capacity(DEPTH_FRAMES),
            scratch: vec![0.0; (w as usize) * (h as usize)],
            obstacles: Vec::new(),
            points_odom: Vec::new(),
            clearance_m: f64::INFINITY,
            memory: ObstacleMemory::new(
                settings.obstacle_memory_s,
                settings.obstacle_memory_range_m,
            )
            .keeping_near(footprint, margin_m + KEEP_BEYOND_MARGIN_M),
            sensed: SensedRegion::new(&sensed, footprint),
            unseen_is_obstacle,
            plane_points: Vec::with_capacity(if plane_fitter.is_some() {
                MAX_PLANE_POINTS
            } else {
                0
            }),
            plane_fitter,
        })
    }

    /// The obstacles near the footprint (base frame): the newest frame's depth cloud, the
    /// remembered points that left the view and, with `unseen_is_obstacle`, the unseen
    /// floor next to the seen.
    pub(crate) fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }

    /// The safety filter's footprint (base frame).
    pub(crate) fn footprint(&self) -> &Footprint {
        &self.footprint
    }

    /// The newest frame's depth cloud and the remembered points, odometry frame, m.
    pub(crate) fn obstacle_points_odom(&self) -> &[Point3<f64>] {
        &self.points_odom
    }

    /// Whether the floor at `xy` (odometry frame) has been seen.
    pub(crate) fn floor_seen(&self, xy: &Vector2<f64>) -> bool {
        self.sensed.is_seen(xy)
    }

    /// Smallest clearance from the footprint to the newest depth cloud and the remembered
    /// points, m (infinite: no point in range).
    pub(crate) fn clearance_m(&self) -> f64 {
        self.clearance_m
    }

    /// Takes a camera frame, seen from a base at `world_from_base` (odometry): a new one
    /// has its depth kept (the oldest of [`DEPTH_FRAMES`] dropped) and the obstacle cloud
    /// rebuilt from it and the memory.
    pub(crate) fn on_frame(
        &mut self,
        frame: &RgbdFrame<'_>,
        world_from_base: &Pose3,
    ) -> FrameOutcome {
        if self.last_frame == Some(frame.stamp) {
            return FrameOutcome::Repeated;
        }
        self.last_frame = Some(frame.stamp);
        self.frames_seen += 1;
        let (w, h) = frame.intrinsics.size();
        let n = (w as usize) * (h as usize);
        let mut depth = if self.depth_ring.len() >= DEPTH_FRAMES {
            self.depth_ring
                .pop_front()
                .map(|(_, _, b)| b)
                .unwrap_or_default()
        } else {
            Vec::with_capacity(n)
        };
        depth.clear();
        depth.extend((0..n).map(|i| frame.depth.depth_m(i).map_or(f32::NAN, |d| d as f32)));
        let cloud = self.obstacle_points(&frame.intrinsics, &depth);
        let world_from_camera = world_from_base * self.base_from_camera;
        let view = FrameView {
            intrinsics: &frame.intrinsics,
            depth_m: &depth,
            range: &self.range,
            world_from_camera,
        };
        let mut points = self
            .memory
            .update(frame.stamp, world_from_base, &view, &cloud);
        self.points_odom.clear();
        self.points_odom
            .extend(points.iter().map(|p| world_from_base * p));
        // Anything between the obstacle heights can hit the base, whatever part of it
        // the camera saw (a pitched-up camera sees a post's top only): a column, at the
        // footprint's height.
        let z = self.footprint.centre_m().z;
        for p in &mut points {
            p.z = z;
        }
        let radius = self.settings.obstacle_radius_m;
        self.clearance_m = points
            .iter()
            .map(|q| self.footprint.distance_to_point(q) - radius)
            .fold(f64::INFINITY, f64::min);
        self.obstacles = nearest_points_as_obstacles(
            &points,
            &self.footprint,
            self.influence_m,
            radius,
            self.settings.obstacle_max_points,
        )
        .unwrap_or_default();
        self.sensed.update(frame.stamp, world_from_base, &view);
        if self.unseen_is_obstacle {
            self.obstacles.extend(
                self.sensed
                    .unseen_obstacles(world_from_base, self.influence_m),
            );
        }
        self.depth_ring
            .push_back((frame.stamp, world_from_camera, depth));
        let every = u64::from(self.settings.segment_every_frames.max(1));
        FrameOutcome::New {
            submit: self.frames_seen.is_multiple_of(every),
        }
    }

    /// The depth pixels (every `obstacle_stride_px`-th) in range and between the
    /// obstacle heights, in the base frame.
    fn obstacle_points(&self, intrinsics: &CameraIntrinsics, depth: &[f32]) -> Vec<Point3<f64>> {
        let p = &self.settings;
        let (w, h) = intrinsics.size();
        let stride = p.obstacle_stride_px.max(1) as usize;
        let mut points = Vec::new();
        for v in (0..h as usize).step_by(stride) {
            for u in (0..w as usize).step_by(stride) {
                let d = f64::from(depth[v * w as usize + u]);
                if !self.range.contains(d) {
                    continue;
                }
                let Some(pc) = intrinsics.back_project(&Point2::new(u as f64, v as f64), d) else {
                    continue;
                };
                let pb = self.base_from_camera * pc;
                if pb.z >= p.obstacle_min_height_m && pb.z <= p.obstacle_max_height_m {
                    points.push(pb);
                }
            }
        }
        points
    }

    /// The target observation from a mask of the frame captured at `captured_at`, with
    /// that frame's kept depth and the configured pixel and depth noise.
    pub(crate) fn sighting(
        &mut self,
        captured_at: Timestamp,
        mask: Option<&Mask<'_>>,
    ) -> Result<TargetSighting, Unusable> {
        let mask = mask.ok_or(Unusable::NoMask)?;
        let (_, world_from_camera, depth) = self
            .depth_ring
            .iter()
            .find(|(t, _, _)| *t == captured_at)
            .ok_or(Unusable::FrameGone)?;
        let world_from_camera = *world_from_camera;
        let (w, h) = self.intrinsics.size();
        let depth = DepthImage::from_metres(w, h, depth).map_err(|_| Unusable::NoDepth)?;
        let obs = MaskObservation::from_mask(
            mask,
            &depth,
            &self.intrinsics,
            &self.range,
            &mut self.scratch,
        )
        .map_err(|_| Unusable::NoDepth)?;
        let p = &self.settings;
        let depth_std = p.depth_std_m + p.depth_std_per_m * obs.depth_m;
        let observation = PointObservation::from_mask(
            captured_at,
            &obs,
            &self.intrinsics,
            p.pixel_std_px,
            depth_std,
        )
        .map_err(|_| Unusable::NoDepth)?;
        let c = obs.point_camera;
        let cut_at_the_sides = reaches_the_sides(mask);
        let mut face_centre_odom = None;
        let small = mask.count() < MAX_PLANE_POINTS;
        let normal = self.plane_fitter.as_ref().map(|fitter| {
            let region = if small {
                Region::Around(bounding_box(mask))
            } else {
                Region::Mask(mask)
            };
            region_points(
                &region,
                &depth,
                &self.intrinsics,
                &self.range,
                &mut self.plane_points,
            );
            let fit = fitter.fit(&mut self.plane_points)?;
            // A small part's supporting plane has its centre elsewhere: the normal line
            // then passes through the tracked target itself.
            if !cut_at_the_sides && !small {
                let band_m = fitter.config().inlier_threshold_sigmas * fit.scale_m;
                face_centre_odom =
                    area_centroid(&self.plane_points, &fit, band_m).map(|c| world_from_camera * c);
            }
            NormalObservation::from_plane_fit(captured_at, &fit)
        });
        Ok(TargetSighting {
            observation,
            point_camera_m: [c.x, c.y, c.z],
            normal,
            face_centre_odom,
        })
    }
}

/// The centroid of the face's area: the points within `band_m` of the plane, each
/// weighted by the area its pixel covers on the plane (`z³ / (f² d)` for a plane at
/// distance `d`, with `z` the depth along the optical axis: `∝ z³`), so that the near part of a face seen at an angle, which
/// takes more pixels, does not pull the centre towards it.
fn area_centroid(points: &[Point3<f64>], fit: &PlaneFit<f64>, band_m: f64) -> Option<Point3<f64>> {
    let (sum, weight) = points
        .iter()
        .filter(|p| fit.signed_distance_m(p).abs() <= band_m)
        .fold((Vector3::zeros(), 0.0), |(sum, weight), p| {
            let w = p.z * p.z * p.z;
            (sum + p.coords * w, weight + w)
        });
    (weight > 0.0).then(|| Point3::from(sum / weight))
}

/// Whether `mask` has a pixel within 2 % of the image's width (at least 3 px) of its left
/// or right edge: a segmenter's mask of an object cut by the image's edge may stop a
/// pixel or two short of it (the simulated one erodes some masks by up to 2 px).
fn reaches_the_sides(mask: &Mask<'_>) -> bool {
    let w = mask.width() as usize;
    let margin = (w / 50).max(3).min(w / 2);
    w > 0
        && mask.data().chunks_exact(w).any(|row| {
            row[..margin].iter().any(|&b| b != 0) || row[w - margin..].iter().any(|&b| b != 0)
        })
}

/// The pixels a plane fit takes.
enum Region<'m, 'a> {
    /// The mask's own pixels.
    Mask(&'m Mask<'a>),
    /// Every pixel of a small mask's bounding box grown by its own size on each side
    /// (`[u0, v0, u1, v1]`, inclusive, before growing): the surface the part sits on (a
    /// switch on a lamp's front), whose plane a few pixels of a protruding part cannot
    /// give (seen at an angle, its side shows more than its front).
    Around([usize; 4]),
}

/// The mask's bounding box `[u0, v0, u1, v1]` (inclusive); the whole image for an empty
/// mask.
fn bounding_box(mask: &Mask<'_>) -> [usize; 4] {
    let w = mask.width() as usize;
    let h = mask.height() as usize;
    let mut b = [w, h, 0, 0];
    for (i, _) in mask.data().iter().enumerate().filter(|&(_, &bit)| bit != 0) {
        let (u, v) = (i % w, i / w);
        b = [b[0].min(u), b[1].min(v), b[2].max(u), b[3].max(v)];
    }
    if b[0] > b[2] {
        return [0, 0, w.saturating_sub(1), h.saturating_sub(1)];
    }
    b
}

/// The camera-frame points of `region`'s pixels with depth in `range`, at most
/// [`MAX_PLANE_POINTS`] of them (every `k`-th pixel in both directions, `k` from the
/// region's size), into `points`.
fn region_points(
    region: &Region<'_, '_>,
    depth: &DepthImage<'_>,
    intrinsics: &CameraIntrinsics,
    range: &DepthRange,
    points: &mut Vec<Point3<f64>>,
) {
    points.clear();
    let (w, h) = intrinsics.size();
    let (w, h) = (w as usize, h as usize);
    // The pixels of the region: the mask's, or a box `[a, c] x [b, d]`.
    let (mask, [a, b, c, d], count) = match region {
        Region::Mask(mask) => (Some(mask.data()), [0, 0, w - 1, h - 1], mask.count()),
        Region::Around([u0, v0, u1, v1]) => {
            let (du, dv) = (u1 - u0 + 1, v1 - v0 + 1);
            let (a, b) = (u0.saturating_sub(du), v0.saturating_sub(dv));
            let (c, d) = ((u1 + du).min(w - 1), (v1 + dv).min(h - 1));
            (None, [a, b, c, d], (c - a + 1) * (d - b + 1))
        }
    };
    // A stride k keeps about count / k² of the pixels.
    let ratio = count as f64 / MAX_PLANE_POINTS as f64;
    let stride = (ratio.sqrt().ceil() as usize).max(1);
    for v in (b..=d).step_by(stride) {
        for u in (a..=c).step_by(stride) {
            if points.len() >= MAX_PLANE_POINTS || mask.is_some_and(|m| m[v * w + u] == 0) {
                continue;
            }
            let Some(d) = depth.depth_m(v * w + u).filter(|d| range.contains(*d)) else {
                continue;
            };
            if let Some(p) = intrinsics.back_project(&Point2::new(u as f64, v as f64), d) {
                points.push(p);
            }
        }
    }
}

#[cfg(test)]
pub(super) mod tests {
    use tonav_core::nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
    use tonav_core::{DepthImage, RgbImage};

    use super::*;

    /// The test camera's image size, px.
    pub(in crate::mission) const W: u32 = 32;
    pub(in crate::mission) const H: u32 = 24;

    /// A small test camera (60 deg wide).
    pub(in crate::mission) fn intrinsics() -> CameraIntrinsics {
        CameraIntrinsics::new(30.0, 30.0, 16.0, 12.0, W, H).unwrap()
    }

    /// Runs `f` on a view of the test camera at `world_from_camera` whose every pixel
    /// reads `depth` (a wall facing the camera; NaN: no reading), valid from 0.1 to 8 m.
    pub(in crate::mission) fn with_uniform_view<T>(
        world_from_camera: Pose3,
        depth: f32,
        f: impl FnOnce(&FrameView<'_>) -> T,
    ) -> T {
        let k = intrinsics();
        let range = DepthRange::new(0.1, 8.0).unwrap();
        let depth_m = vec![depth; (W * H) as usize];
        f(&FrameView {
            intrinsics: &k,
            depth_m: &depth_m,
            range: &range,
            world_from_camera,
        })
    }

    fn test_sensed() -> SensedRegionConfig {
        SensedRegionConfig {
            memory_s: 60.0,
            range_m: 2.5,
            heights_m: (0.05, 1.0),
            margin_m: 0.05,
            clear_at_start_m: 1.0,
        }
    }

    /// A camera looking along the base's x axis (optical z = base x) from 0.4 m height.
    pub(in crate::mission) fn base_from_camera() -> Pose3 {
        let r = UnitQuaternion::from_basis_unchecked(&[-Vector3::y(), -Vector3::z(), Vector3::x()]);
        Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.4), r)
    }

    fn front_end(segment_every_frames: u32) -> PerceptionFrontEnd {
        let settings = PerceptionSettings {
            segment_every_frames,
            ..PerceptionSettings::default()
        };
        let footprint = Footprint::cuboid(
            &Isometry3::translation(0.0, 0.0, 0.2),
            Vector3::new(0.35, 0.2, 0.2),
        )
        .unwrap();
        PerceptionFrontEnd::new(
            &settings,
            intrinsics(),
            base_from_camera(),
            ObstacleSetup {
                footprint,
                influence_m: 1.0,
                margin_m: 0.05,
                sensed: test_sensed(),
                unseen_is_obstacle: false,
            },
            Some(PlaneFitConfig::default()),
        )
        .unwrap()
    }

    fn frame<'a>(stamp_ms: u64, depth: &'a [f32], color: &'a [u8]) -> RgbdFrame<'a> {
        RgbdFrame {
            stamp: Timestamp::from_millis(stamp_ms).unwrap(),
            intrinsics: intrinsics(),
            color: RgbImage::new(W, H, color).unwrap(),
            depth: DepthImage::from_metres(W, H, depth).unwrap(),
        }
    }

    #[test]
    fn what_is_seen_only_above_the_footprint_is_a_column_to_it() {
        let mut fe = front_end(1);
        let color = vec![0u8; (W * H * 3) as usize];
        // A wall 1.0 m ahead seen only in the top rows (0.67-0.8 m up, above the
        // footprint's 0.4 m top): its clearance is the horizontal one.
        let depth: Vec<f32> = (0..W * H)
            .map(|i| if i / W < 6 { 1.0 } else { f32::NAN })
            .collect();
        fe.on_frame(&frame(0, &depth, &color), &Pose3::identity());
        let expected = 1.0 - 0.35 - PerceptionSettings::default().obstacle_radius_m;
        assert!(
            (fe.clearance_m() - expected).abs() < 1e-6,
            "{}",
            fe.clearance_m()
        );
    }

    #[test]
    fn a_wall_ahead_is_an_obstacle_at_its_distance() {
        let mut fe = front_end(1);
        let color = vec![0u8; (W * H * 3) as usize];
        let far = vec![f32::NAN; (W * H) as usize];
        assert_eq!(
            fe.on_frame(&frame(0, &far, &color), &Pose3::identity()),
            FrameOutcome::New { submit: true }
        );
        assert!(fe.obstacles().is_empty() && fe.clearance_m().is_infinite());
        // A wall 1.0 m ahead of the camera: 1.0 - 0.35 m (half length) from the footprint.
        let wall = vec![1.0f32; (W * H) as usize];
        fe.on_frame(&frame(33, &wall, &color), &Pose3::identity());
        let expected = 1.0 - 0.35 - PerceptionSettings::default().obstacle_radius_m;
        assert!(
            (fe.clearance_m() - expected).abs() < 1e-6,
            "{}",
            fe.clearance_m()
        );
        assert!(!fe.obstacles().is_empty());
        // The wall gone (the frame sees 3 m deep where it was): not remembered.
        fe.on_frame(
            &frame(66, &vec![3.0f32; (W * H) as usize], &color),
            &Pose3::identity(),
        );
        let behind = 3.0 - 0.35 - PerceptionSettings::default().obstacle_radius_m;
        assert!(
            (fe.clearance_m() - behind).abs() < 1e-6,
            "{}",
            fe.clearance_m()
        );
        fe.on_frame(&frame(99, &wall, &color), &Pose3::identity());
        // The same exposure again is not a new frame.
        assert_eq!(
            fe.on_frame(&frame(99, &wall, &color), &Pose3::identity()),
            FrameOutcome::Repeated
        );
    }

    #[test]
    fn a_wall_the_frame_no_longer_measures_is_still_an_obstacle() {
        let mut fe = front_end(1);
        let color = vec![0u8; (W * H * 3) as usize];
        let wall = vec![0.5f32; (W * H) as usize];
        fe.on_frame(&frame(0, &wall, &color), &Pose3::identity());
        let seen = fe.clearance_m();
        // 0.1 m closer, and the frame has no valid depth (a dropout, or nearer than
        // min_depth_m on a camera mounted farther back).
        let none = vec![f32::NAN; (W * H) as usize];
        let closer = Isometry3::translation(0.1, 0.0, 0.0);
        fe.on_frame(&frame(33, &none, &color), &closer);
        let expected = seen - 0.1;
        assert!(
            (fe.clearance_m() - expected).abs() < 1e-6,
            "{} vs {expected}",
            fe.clearance_m()
        );
    }

    #[test]
    fn a_masks_depth_gives_the_faces_normal_towards_the_camera() {
        let mut fe = front_end(1);
        let color = vec![0u8; (W * H * 3) as usize];
        // A face 1.5 m ahead turned 0.3 rad about the camera's y axis; behind the mask's
        // left columns, a wall 0.6 m further (the background seen past the face's edge).
        let yaw = 0.3f64;
        let n = Vector3::new(yaw.sin(), 0.0, -yaw.cos());
        let p0 = Vector3::new(0.0, 0.0, 1.5);
        let k = intrinsics();
        let mut depth = vec![f32::NAN; (W * H) as usize];
        for v in 0..H {
            for u in 0..W {
                let ray = k
                    .back_project(&Point2::new(f64::from(u), f64::from(v)), 1.0)
                    .unwrap()
                    .coords;
                let z = n.dot(&p0) / n.dot(&ray);
                depth[(v * W + u) as usize] = (if u < 8 { z + 0.6 } else { z }) as f32;
            }
        }
        fe.on_frame(&frame(0, &depth, &color), &Pose3::identity());
        let bits: Vec<u8> = (0..W * H)
            .map(|i| u8::from((6..26).contains(&(i % W))))
            .collect();
        let mask = Mask::new(W, H, &bits).unwrap();
        let s = fe
            .sighting(Timestamp::from_millis(0).unwrap(), Some(&mask))
            .unwrap();
        let obs = s.normal.expect("a front end with a plane fit").unwrap();
        assert!(
            obs.normal.angle(&Unit::try_new(n, 1e-9).unwrap()) < 1e-3,
            "{:?}",
            obs.normal
        );
        // A front end without a plane fit gives no normal.
        let mut plain = PerceptionFrontEnd::new(
            &PerceptionSettings::default(),
            intrinsics(),
            base_from_camera(),
            ObstacleSetup {
                footprint: Footprint::cuboid(&Isometry3::identity(), Vector3::new(0.3, 0.2, 0.2))
                    .unwrap(),
                influence_m: 1.0,
                margin_m: 0.05,
                sensed: test_sensed(),
                unseen_is_obstacle: false,
            },
            None,
        )
        .unwrap();
        plain.on_frame(&frame(0, &depth, &color), &Pose3::identity());
        let s = plain
            .sighting(Timestamp::from_millis(0).unwrap(), Some(&mask))
            .unwrap();
        assert!(s.normal.is_none());
    }

    #[test]
    fn the_faces_centre_is_its_area_centroid_not_its_pixels_mean() {
        // A 0.6 x 0.4 m face 1.2 m ahead, turned 0.6 rad about the camera's y axis, seen
        // by a 640 x 480 camera: its near half takes more pixels than its far half.
        let k = CameraIntrinsics::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap();
        let yaw = 0.6f64;
        let (n, along) = (
            Vector3::new(yaw.sin(), 0.0, -yaw.cos()),
            Vector3::new(yaw.cos(), 0.0, yaw.sin()),
        );
        let centre = Point3::new(0.1, 0.05, 1.2);
        let mut points = Vec::new();
        for v in (0..480).step_by(4) {
            for u in (0..640).step_by(4) {
                let ray = k
                    .back_project(&Point2::new(f64::from(u), f64::from(v)), 1.0)
                    .unwrap()
                    .coords;
                let p = Point3::from(ray * (n.dot(&centre.coords) / n.dot(&ray)));
                let d = p - centre;
                if d.dot(&along).abs() <= 0.3 && d.y.abs() <= 0.2 {
                    points.push(p);
                }
            }
        }
        let mean = points.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / points.len() as f64;
        let fit = PlaneFitter::new(PlaneFitConfig::default())
            .unwrap()
            .fit(&mut points)
            .unwrap();
        let c = area_centroid(&points, &fit, 0.01).unwrap();
        assert!((c - centre).norm() < 0.005, "area centroid {c:?}");
        assert!((mean - centre.coords).norm() > 0.02, "pixel mean {mean:?}");
        // Points off the plane are left out.
        points.push(Point3::new(0.1, 0.05, 0.6));
        assert!((area_centroid(&points, &fit, 0.01).unwrap() - c).norm() < 1e-12);
        assert_eq!(area_centroid(&points[..0], &fit, 0.01), None);
    }

    #[test]
    fn a_small_parts_normal_is_its_supporting_surfaces() {
        // A wall 1.2 m ahead turned 0.4 rad; on it a 4 x 4 px part whose visible pixels
        // lie on a face turned the other way (the side of a protruding switch).
        let mut fe = front_end(1);
        let color = vec![0u8; (W * H * 3) as usize];
        let k = intrinsics();
        let plane = |yaw: f64, z0: f64, u: u32, v: u32| {
            let n = Vector3::new(yaw.sin(), 0.0, -yaw.cos());
            let ray = k
                .back_project(&Point2::new(f64::from(u), f64::from(v)), 1.0)
                .unwrap()
                .coords;
            n.dot(&Vector3::new(0.0, 0.0, z0)) / n.dot(&ray)
        };
        let part = |u: u32, v: u32| (14..18).contains(&u) && (10..14).contains(&v);
        let mut depth = vec![f32::NAN; (W * H) as usize];
        for v in 0..H {
            for u in 0..W {
                let z = if part(u, v) {
                    plane(-0.9, 1.15, u, v)
                } else {
                    plane(0.4, 1.2, u, v)
                };
                depth[(v * W + u) as usize] = z as f32;
            }
        }
        fe.on_frame(&frame(0, &depth, &color), &Pose3::identity());
        let bits: Vec<u8> = (0..W * H).map(|i| u8::from(part(i % W, i / W))).collect();
        let mask = Mask::new(W, H, &bits).unwrap();
        let s = fe
            .sighting(Timestamp::from_millis(0).unwrap(), Some(&mask))
            .unwrap();
        let wall = Unit::try_new(Vector3::new(0.4f64.sin(), 0.0, -0.4f64.cos()), 1e-9).unwrap();
        let obs = s.normal.unwrap().unwrap();
        assert!(obs.normal.angle(&wall) < 1e-3, "{:?}", obs.normal);
        // Its centre is not the wall's: the normal line goes through the target.
        assert_eq!(s.face_centre_odom, None);
        assert_eq!(bounding_box(&mask), [14, 10, 17, 13]);
    }

    #[test]
    fn a_mask_within_three_pixels_of_the_left_or_right_edge_reaches_the_sides() {
        let at = |column: u32, row: u32| {
            let mut bits = vec![0u8; (W * H) as usize];
            bits[(row * W + column) as usize] = 1;
            reaches_the_sides(&Mask::new(W, H, &bits).unwrap())
        };
        assert!(at(0, 5) && at(2, 23) && at(W - 1, 0) && at(W - 3, 12));
        assert!(!at(3, 5) && !at(W - 4, 5) && !at(16, 0));
    }

    #[test]
    fn every_nth_frame_is_submitted() {
        let mut fe = front_end(3);
        let color = vec![0u8; (W * H * 3) as usize];
        let depth = vec![2.0f32; (W * H) as usize];
        let submitted: Vec<bool> = (0..6)
            .map(
                |i| match fe.on_frame(&frame(i * 33, &depth, &color), &Pose3::identity()) {
                    FrameOutcome::New { submit } => submit,
                    FrameOutcome::Repeated => panic!("frame {i} repeated"),
                },
            )
            .collect();
        assert_eq!(submitted, [false, false, true, false, false, true]);
    }

    #[test]
    fn a_late_mask_uses_its_own_frames_depth_until_the_frame_is_dropped() {
        let mut fe = front_end(1);
        let color = vec![0u8; (W * H * 3) as usize];
        for i in 0..3 {
            let depth = vec![1.0 + i as f32; (W * H) as usize];
            fe.on_frame(&frame(i * 33, &depth, &color), &Pose3::identity());
        }
        let mut bits = vec![0u8; (W * H) as usize];
        for v in 10..14 {
            for u in 14..18 {
                bits[(v * W + u) as usize] = 1;
            }
        }
        let mask = Mask::new(W, H, &bits).unwrap();
        // The answer for the frame at 33 ms sees that frame's depth (2 m), not the newest.
        let at = Timestamp::from_millis(33).unwrap();
        let s = fe.sighting(at, Some(&mask)).unwrap();
        assert!(
            (s.point_camera_m[2] - 2.0).abs() < 1e-6,
            "{:?}",
            s.point_camera_m
        );
        assert_eq!(s.observation.capture, at);
        assert_eq!(fe.sighting(at, None).unwrap_err(), Unusable::NoMask);
        // After DEPTH_FRAMES newer frames, the frame's depth is gone.
        let depth = vec![1.0f32; (W * H) as usize];
        for i in 3..(3 + DEPTH_FRAMES as u64) {
            fe.on_frame(&frame(i * 33, &depth, &color), &Pose3::identity());
        }
        assert_eq!(
            fe.sighting(at, Some(&mask)).unwrap_err(),
            Unusable::FrameGone
        );
        // A mask on a frame without valid depth gives nothing.
        let none = vec![f32::NAN; (W * H) as usize];
        fe.on_frame(&frame(10_000, &none, &color), &Pose3::identity());
        let at = Timestamp::from_millis(10_000).unwrap();
        assert_eq!(fe.sighting(at, Some(&mask)).unwrap_err(), Unusable::NoDepth);
    }
}
