//! The ray-cast RGB-D renderer: one ray per pixel into the rapier scene.

use rapier3d::prelude::*;
use tonav_core::nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use tonav_core::{CameraIntrinsics, Pose3};

use super::SimError;
use super::convert::to_rapier;
use super::rng::SimRng;
use super::scenario::CameraConfig;

/// One segmentable thing in the world: instance id `index + 1` (0 is "nothing").
#[derive(Clone, Debug, PartialEq)]
pub struct Instance {
    /// Name ("drawer", "cabinet", "wall", …).
    pub name: String,
    /// Words a segmenter query may use for it.
    pub labels: Vec<String>,
    /// Surface colour, linear RGB in `[0, 1]`.
    pub color: [f32; 3],
    /// Colour when the lamp is on, if this is the lamp's bulb.
    pub lit_color: Option<[f32; 3]>,
}

/// The camera's mount and optics.
#[derive(Clone, Debug)]
pub(crate) struct CameraModel {
    pub(crate) intrinsics: CameraIntrinsics,
    pub(crate) base_from_camera: Pose3,
    pub(crate) max_depth_m: f64,
    pub(crate) depth_noise_per_m: f64,
    pub(crate) frame_interval_ns: u64,
    /// Ray directions in the camera frame, scaled to unit `z` (so the time of impact
    /// is the depth along the optical axis).
    rays: Vec<Vector3<f64>>,
}

impl CameraConfig {
    /// The camera's intrinsics: the focal lengths, and the principal point (the image
    /// centre unless `principal_px` is set).
    ///
    /// # Errors
    /// [`SimError::InvalidScenario`] for focal lengths or a size the intrinsics refuse.
    pub fn intrinsics(&self) -> Result<CameraIntrinsics, SimError> {
        let (w, h) = (self.width, self.height);
        let [cx, cy] = self
            .principal_px
            .unwrap_or([(f64::from(w) - 1.0) / 2.0, (f64::from(h) - 1.0) / 2.0]);
        CameraIntrinsics::new(self.focal_px[0], self.focal_px[1], cx, cy, w, h)
            .map_err(|e| SimError::invalid("robot.camera", e.to_string()))
    }

    /// The camera's mount, `p_base = base_from_camera * p_camera`: the optical frame
    /// (x right, y down, z forward) at `position_m` in the base frame (x forward, y
    /// left, z up), tilted down by `pitch_down_rad` about the base's y axis.
    #[must_use]
    pub fn base_from_camera(&self) -> Pose3 {
        let optical = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
        let optical =
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(optical));
        let tilt = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), self.pitch_down_rad);
        let [px, py, pz] = self.position_m;
        Pose3::from_parts(Translation3::new(px, py, pz), tilt * optical)
    }
}

/// The buffers of one rendered frame.
#[derive(Clone, Debug, Default)]
pub(crate) struct FrameBuffers {
    pub(crate) color: Vec<u8>,
    pub(crate) depth_m: Vec<f32>,
    pub(crate) ids: Vec<u16>,
}

impl CameraModel {
    pub(crate) fn new(cfg: &CameraConfig) -> Result<Self, SimError> {
        let (w, h) = (cfg.width, cfg.height);
        let intrinsics = cfg.intrinsics()?;
        let (cx, cy) = (intrinsics.cx(), intrinsics.cy());
        let base_from_camera = cfg.base_from_camera();
        let mut rays = Vec::with_capacity(w as usize * h as usize);
        for v in 0..h {
            for u in 0..w {
                rays.push(Vector3::new(
                    (f64::from(u) - cx) / cfg.focal_px[0],
                    (f64::from(v) - cy) / cfg.focal_px[1],
                    1.0,
                ));
            }
        }
        Ok(Self {
            intrinsics,
            base_from_camera,
            max_depth_m: cfg.max_depth_m,
            depth_noise_per_m: cfg.depth_noise_per_m,
            frame_interval_ns: (1e9 / cfg.rate_hz).round() as u64,
            rays,
        })
    }

    /// Renders the scene seen from `world_from_camera` into `out`, ignoring the colliders
    /// of `exclude` (the base's own body).
    ///
    /// The floor (`floor`, the plane z = 0) is intersected analytically; every other
    /// enabled collider is culled per 8 x 8 pixel tile against the tile's view frustum,
    /// then each ray is tested against its tile's survivors (bounding box first, then
    /// the exact shape).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn render(
        &self,
        physics: &PhysicsWorld,
        world_from_camera: &Pose3,
        exclude: RigidBodyHandle,
        floor: (ColliderHandle, u16),
        instances: &[Instance],
        lamp_on: bool,
        rng: &mut SimRng,
        out: &mut FrameBuffers,
    ) {
        let (w, h) = self.intrinsics.size();
        let (w, h) = (w as usize, h as usize);
        let n = w * h;
        out.color.resize(3 * n, 0);
        out.depth_m.resize(n, 0.0);
        out.ids.resize(n, 0);
        let pose = to_rapier(world_from_camera);
        let origin = pose.translation;
        let rot = pose.rotation;
        let max_toi = self.max_depth_m as f32;
        let dir_of = |u: f64, v: f64| {
            let d = Vector::new(
                ((u - self.intrinsics.cx()) / self.intrinsics.fx()) as f32,
                ((v - self.intrinsics.cy()) / self.intrinsics.fy()) as f32,
                1.0,
            );
            rot * d
        };
        // Candidates: every enabled collider but the floor and the base's own.
        let forward = rot * Vector::Z;
        let mut candidates: Vec<Candidate<'_>> = Vec::new();
        for (handle, c) in physics.colliders.iter() {
            if !c.is_enabled() || handle == floor.0 || c.parent() == Some(exclude) {
                continue;
            }
            let aabb = c.compute_aabb();
            let center = (aabb.mins + aabb.maxs) * 0.5;
            let half = (aabb.maxs - aabb.mins) * 0.5;
            // Behind the camera or beyond the depth range: skip.
            let ahead = forward.dot(center - origin) + forward.abs().dot(half);
            let near = forward.dot(center - origin) - forward.abs().dot(half);
            if ahead <= 0.0 || near > max_toi {
                continue;
            }
            let p = *c.position();
            candidates.push(Candidate {
                shape: c.shape(),
                cuboid: c.shape().as_cuboid().map(|b| b.half_extents),
                pose: p,
                inv: p.inverse(),
                id: u16::try_from(c.user_data).unwrap_or(0),
                mins: aabb.mins,
                maxs: aabb.maxs,
                center,
                half,
            });
        }
        // Unit vector toward the light (above, slightly ahead and to the left).
        let light = Vector::new(0.3008, 0.2005, 0.9324);
        let mut tile_list: Vec<usize> = Vec::with_capacity(candidates.len());
        const TILE: usize = 8;
        for v0 in (0..h).step_by(TILE) {
            let v1 = (v0 + TILE).min(h) - 1;
            for u0 in (0..w).step_by(TILE) {
                let u1 = (u0 + TILE).min(w) - 1;
                // The tile's frustum: planes through the optical centre and its corners.
                let (ua, ub) = (u0 as f64 - 0.5, u1 as f64 + 0.5);
                let (va, vb) = (v0 as f64 - 0.5, v1 as f64 + 0.5);
                let corners = [
                    dir_of(ua, va),
                    dir_of(ub, va),
                    dir_of(ub, vb),
                    dir_of(ua, vb),
                ];
                let mid = dir_of(0.5 * (ua + ub), 0.5 * (va + vb));
                let mut planes = [Vector::ZERO; 4];
                for k in 0..4 {
                    let nrm = corners[k].cross(corners[(k + 1) % 4]);
                    planes[k] = if nrm.dot(mid) < 0.0 { -nrm } else { nrm };
                }
                tile_list.clear();
                for (i, c) in candidates.iter().enumerate() {
                    let rel = c.center - origin;
                    let outside = planes
                        .iter()
                        .any(|nrm| nrm.dot(rel) + nrm.abs().dot(c.half) < 0.0);
                    if !outside {
                        tile_list.push(i);
                    }
                }
                for v in v0..=v1 {
                    for u in u0..=u1 {
                        let i = v * w + u;
                        let d = self.rays[i];
                        let dir = rot * Vector::new(d.x as f32, d.y as f32, d.z as f32);
                        let inv_dir = Vector::ONE / dir;
                        let mut best_t = max_toi;
                        let mut best: Option<(u16, Vector)> = None;
                        if dir.z < 0.0 {
                            let t = -origin.z / dir.z;
                            if t < best_t {
                                best_t = t;
                                best = Some((floor.1, Vector::Z));
                            }
                        }
                        let ray = Ray::new(origin, dir);
                        for &k in &tile_list {
                            let c = &candidates[k];
                            if !slab(origin, inv_dir, c.mins, c.maxs, best_t) {
                                continue;
                            }
                            let local = ray.transform_by(&c.inv);
                            let hit = match c.cuboid {
                                Some(half) => ray_box_local(local.origin, local.dir, half, best_t),
                                None => c
                                    .shape
                                    .cast_local_ray_and_get_normal(&local, best_t, true)
                                    .map(|hit| (hit.time_of_impact, hit.normal)),
                            };
                            if let Some((t, normal)) = hit
                                && t < best_t
                            {
                                best_t = t;
                                best = Some((c.id, c.pose.rotation * normal));
                            }
                        }
                        let (depth, id, shade) = match best {
                            Some((id, nrm)) => {
                                (f64::from(best_t), id, 0.35 + 0.65 * nrm.dot(light).abs())
                            }
                            None => (0.0, 0, 0.0),
                        };
                        let depth = if depth > 0.0 && self.depth_noise_per_m > 0.0 {
                            (depth + rng.gauss(self.depth_noise_per_m * depth)).max(0.0)
                        } else {
                            depth
                        };
                        out.depth_m[i] = depth as f32;
                        out.ids[i] = id;
                        let rgb = match id
                            .checked_sub(1)
                            .and_then(|k| instances.get(usize::from(k)))
                        {
                            Some(inst) => match (lamp_on, inst.lit_color) {
                                (true, Some(lit)) => to_u8(lit, 1.0),
                                _ => to_u8(inst.color, shade),
                            },
                            None => [0; 3],
                        };
                        out.color[3 * i..3 * i + 3].copy_from_slice(&rgb);
                    }
                }
            }
        }
    }
}

/// A collider prepared for one frame.
struct Candidate<'a> {
    shape: &'a dyn Shape,
    /// Half extents if the shape is a box (intersected inline, the common case).
    cuboid: Option<Vector>,
    pose: Pose,
    inv: Pose,
    id: u16,
    mins: Vector,
    maxs: Vector,
    center: Vector,
    half: Vector,
}

/// Exact ray / box intersection in the box's frame (solid: a ray starting inside hits
/// at 0): the time of impact and the outward normal of the face hit.
fn ray_box_local(o: Vector, d: Vector, half: Vector, max_t: f32) -> Option<(f32, Vector)> {
    let inv = Vector::ONE / d;
    let t1 = (-half - o) * inv;
    let t2 = (half - o) * inv;
    let near = t1.min(t2);
    let tmin = near.max_element();
    let tmax = t1.max(t2).min_element();
    if tmax < tmin.max(0.0) || tmin > max_t {
        return None;
    }
    if tmin < 0.0 {
        return Some((0.0, -d.normalize_or_zero()));
    }
    let normal = if near.x >= near.y && near.x >= near.z {
        Vector::new(-d.x.signum(), 0.0, 0.0)
    } else if near.y >= near.z {
        Vector::new(0.0, -d.y.signum(), 0.0)
    } else {
        Vector::new(0.0, 0.0, -d.z.signum())
    };
    Some((tmin, normal))
}

/// Ray / box slab test: does the ray hit the box before `max_t`?
fn slab(origin: Vector, inv_dir: Vector, mins: Vector, maxs: Vector, max_t: f32) -> bool {
    let t1 = (mins - origin) * inv_dir;
    let t2 = (maxs - origin) * inv_dir;
    let tmin = t1.min(t2).max_element().max(0.0);
    let tmax = t1.max(t2).min_element().min(max_t);
    tmin <= tmax
}

fn to_u8(c: [f32; 3], shade: f32) -> [u8; 3] {
    c.map(|x| ((x * shade).clamp(0.0, 1.0) * 255.0).round() as u8)
}
