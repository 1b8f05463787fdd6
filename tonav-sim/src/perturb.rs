//! Seeded perturbations of a scenario, for ablation studies: harder perception, a
//! misaligned hand-over, a hand-over off the object's normal, an obstacle on the approach
//! path, faster and heavier contact.
//!
//! A [`Perturbation`] is applied to a [`Scenario`] before the world is built
//! ([`Perturbation::apply`]); it writes ordinary scenario fields (the segmenter's
//! latency, `faults.latency_spikes`, `faults.obstacles`, `faults.odometry_bias`, an extra
//! `turn` in `nav_plan`, `robot.start` and the plan from its `approach` on, the
//! demonstration's waypoint times, the task object's parameters), so the perturbed scenario is a plain scenario that can be printed and
//! replayed. Every random choice is drawn from the scenario's seed on a stream of its
//! own, in a fixed order: the same seed gives the same perturbed scenario.
//!
//! ```
//! use tonav_sim::{Scenario, perturb::{ApproachObstacle, Perturbation}};
//! let mut sc = Scenario::from_file(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/drawer.toml"))?;
//! let p = Perturbation {
//!     approach_obstacle: Some(ApproachObstacle::default()),
//!     ..Perturbation::default()
//! };
//! let before = sc.faults.obstacles.len();
//! p.apply(&mut sc)?;
//! assert_eq!(sc.faults.obstacles.len(), before + 1);
//! # Ok::<(), tonav_sim::SimError>(())
//! ```

use tonav_core::NavStep;

use super::SimError;
use super::rng::SimRng;
use super::scenario::{
    BoxSpec, LatencyDistribution, LatencySpike, NavStepSpec, ObstacleSpec, OdometryBias,
    PlanarPose, Scenario, TaskKind,
};

/// The random stream of the perturbations (distinct from the devices' streams).
const PERTURB_STREAM: u64 = 0x5045_5254_5552_4231;

/// Random latency spikes: `count` windows of `duration_s` each, starting uniformly in
/// `[window_s[0], window_s[1]]`, during which every request waits `extra_s` longer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RandomLatencySpikes {
    /// Number of spikes.
    pub count: usize,
    /// Earliest and latest start, s of simulated time.
    pub window_s: [f64; 2],
    /// Duration of each spike, s.
    pub duration_s: f64,
    /// Latency added during a spike, s.
    pub extra_s: f64,
}

/// A box on the approach path, between where the scripted plan hands over and the
/// manipulation-ready pose.
///
/// The plan's end pose is dead-reckoned from `robot.start` through the `forward` and
/// `turn` steps before `approach`. The box's centre lies on the line from there to the
/// ready pose, `clear_of_front_m` beyond the base's front at the hand-over plus a
/// uniform fraction of the remaining free length (up to `clear_of_ready_m` before the
/// base's front at the ready pose), shifted sideways by an offset of random sign and a
/// magnitude uniform in `[min_lateral_offset_m, max_lateral_offset_m]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ApproachObstacle {
    /// Half extents (along the path, across it, up), m.
    pub half_extents_m: [f64; 3],
    /// Distance from the base front at the hand-over to the box's near face, at least, m.
    pub clear_of_front_m: f64,
    /// Smallest sideways offset of the box's centre from the path, m (a box beside the
    /// camera's line of sight that the base's body still hits: the camera keeps the
    /// target in view).
    pub min_lateral_offset_m: f64,
    /// Largest sideways offset of the box's centre from the path, m.
    pub max_lateral_offset_m: f64,
    /// Half the base's length (its front is this far ahead of its centre), m.
    pub base_half_length_m: f64,
    /// Distance from the box's far face to the base front at the ready pose, at least,
    /// m (0: the box may stand where the base's front will be; a larger value leaves
    /// room to come back to the path behind the box). Where the path is too short for
    /// both clearances, `clear_of_front_m` wins.
    pub clear_of_ready_m: f64,
}

impl Default for ApproachObstacle {
    /// A 0.12 x 0.12 x 1.0 m post (a coat stand, a floor lamp's pole), at least 0.3 m
    /// ahead of the base at the hand-over, up to 5 cm off the path; a 0.35 m base half
    /// length. Tall and on the camera's axis, so the base's level camera sees it down to
    /// contact: a lower box drops out of the image's bottom once it is within
    /// `(camera height - box height) / tan(vertical half field of view)` of the camera
    /// (0.23 m for a 0.4 m box under the default camera) and the depth-cloud safety
    /// filter, which keeps no map, then no longer holds the base back.
    fn default() -> Self {
        Self {
            half_extents_m: [0.06, 0.06, 0.5],
            clear_of_front_m: 0.3,
            min_lateral_offset_m: 0.0,
            max_lateral_offset_m: 0.05,
            base_half_length_m: 0.35,
            clear_of_ready_m: 0.0,
        }
    }
}

/// A hand-over off the object's face normal: the robot starts where the approach would
/// take over, seen from the object's face at an angle off its normal, and the plan is cut
/// to its `approach` step and what follows.
///
/// The face point is where the manipulation-ready pose's forward axis meets the task
/// object (the ready pose plus its distance to `task.pose` along its heading). The start
/// lies on the ray from the face point at an angle of random sign and a magnitude uniform
/// in `angle_rad` off the normal, at the unperturbed hand-over's distance from the face
/// point plus `extra_distance_m` (shortened where needed to keep the base `wall_margin_m` inside the walls, to at
/// least `min_distance_m`), then shifted across the ray by a uniform offset in
/// `[-max_aside_m, max_aside_m]`; it faces the face point. Where the drawn side leaves
/// no room even at `min_distance_m`, the start is mirrored to the other side.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OffNormalHandover {
    /// Smallest and largest angle off the normal, rad.
    pub angle_rad: [f64; 2],
    /// Largest sideways shift of the start across the ray, m.
    pub max_aside_m: f64,
    /// Smallest distance between the base centre and any wall, m.
    pub wall_margin_m: f64,
    /// Smallest distance from the face point, m.
    pub min_distance_m: f64,
    /// Start this much farther from the face point than the unperturbed hand-over (as
    /// far as the walls allow), m.
    pub extra_distance_m: f64,
}

impl Default for OffNormalHandover {
    /// 15–45° off the normal, up to 0.3 m aside, 0.5 m from the walls, at least 1 m from
    /// the face.
    fn default() -> Self {
        Self {
            angle_rad: [15f64.to_radians(), 45f64.to_radians()],
            max_aside_m: 0.3,
            wall_margin_m: 0.5,
            min_distance_m: 1.0,
            extra_distance_m: 0.0,
        }
    }
}

impl OffNormalHandover {
    /// The start pose for the draws `sign` (±1), `angle_u` and `aside_u` (uniform in
    /// [0, 1)).
    fn start(&self, scenario: &Scenario, sign: f64, angle_u: f64, aside_u: f64) -> PlanarPose {
        let r = scenario.manipulation.ready_pose;
        let (cr, sr) = (r.yaw_rad.cos(), r.yaw_rad.sin());
        let t = scenario.task.pose;
        let to_face = (t.x_m - r.x_m) * cr + (t.y_m - r.y_m) * sr;
        let (fx, fy) = (r.x_m + to_face * cr, r.y_m + to_face * sr);
        let (hx, hy, _) = plan_end(scenario);
        let [lo, hi] = self.angle_rad;
        let aside = (2.0 * aside_u - 1.0) * self.max_aside_m;
        let [sx, sy] = scenario.room.size_m;
        let inside = |(x, y): (f64, f64)| {
            x.abs() <= sx / 2.0 - self.wall_margin_m && y.abs() <= sy / 2.0 - self.wall_margin_m
        };
        let start = |sign: f64| {
            let off = sign * (lo + angle_u * (hi - lo));
            // The unit vector from the face point back towards the robot.
            let (ux, uy) = (-(r.yaw_rad + off).cos(), -(r.yaw_rad + off).sin());
            let at = |d: f64| {
                (
                    fx + d * ux - sign * aside * uy,
                    fy + d * uy + sign * aside * ux,
                )
            };
            let mut d = ((hx - fx).hypot(hy - fy) + self.extra_distance_m).max(self.min_distance_m);
            while d > self.min_distance_m && !inside(at(d)) {
                d = (d - 0.02).max(self.min_distance_m);
            }
            at(d)
        };
        // Where the drawn side has no room even at the least distance, the other side.
        let (x, y) = Some(start(sign))
            .filter(|&p| inside(p))
            .unwrap_or_else(|| start(-sign));
        PlanarPose {
            x_m: x,
            y_m: y,
            yaw_rad: (fy - y).atan2(fx - x),
        }
    }
}

/// Perturbations to apply to a scenario. `None` / `false` leaves that part alone, so
/// [`Perturbation::default`] changes nothing.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Perturbation {
    /// Replace the segmenter's latency distribution.
    pub latency: Option<LatencyDistribution>,
    /// Add random latency spikes.
    pub latency_spikes: Option<RandomLatencySpikes>,
    /// Insert a turn of random sign and a magnitude uniform in `[min, max]` rad just
    /// before the plan's `approach` step: the coarse navigation hands over misaligned
    /// and the approach must turn toward the target while its observations are late.
    pub handover_heading_error_rad: Option<[f64; 2]>,
    /// A constant odometry yaw-rate bias of random sign and this magnitude from the
    /// start, rad/s (replaces any configured bias).
    pub odometry_yaw_rate_bias_rad_s: Option<f64>,
    /// A box on the approach path.
    pub approach_obstacle: Option<ApproachObstacle>,
    /// Start at a hand-over off the object's normal (replaces `robot.start` and the
    /// plan's steps before `approach`; the obstacle is then placed on the line from this
    /// start, the heading error's turn is inserted after).
    pub off_normal_handover: Option<OffNormalHandover>,
    /// Play the demonstration this many times faster (its waypoint times divided by it).
    pub demo_speed_factor: Option<f64>,
    /// Multiply the task object's resistance by this: the drawer's mass and slide
    /// friction and damping, the lamp switch's spring, the lid's mass and hinge damping.
    pub object_resistance_factor: Option<f64>,
}

/// The base pose after the plan's steps before `approach`, dead-reckoned: `(x, y, yaw)`.
fn plan_end(scenario: &Scenario) -> (f64, f64, f64) {
    let s = scenario.robot.start;
    let (mut x, mut y, mut yaw) = (s.x_m, s.y_m, s.yaw_rad);
    for step in scenario.nav_plan() {
        match step {
            NavStep::Forward { metres } => {
                x += metres * yaw.cos();
                y += metres * yaw.sin();
            }
            NavStep::Turn { radians } => yaw += radians,
            NavStep::TurnToward { bearing_rad } => yaw += bearing_rad,
            NavStep::Approach | NavStep::Stop => break,
            _ => {}
        }
    }
    (x, y, yaw)
}

impl Perturbation {
    /// `true` if this changes nothing.
    #[must_use]
    pub fn is_none(&self) -> bool {
        *self == Self::default()
    }

    /// Applies the perturbations to `scenario`, drawing from its seed, and validates
    /// the result.
    ///
    /// # Errors
    /// [`SimError::InvalidScenario`] if the perturbed scenario is invalid (for example
    /// a negative latency), naming the field.
    pub fn apply(&self, scenario: &mut Scenario) -> Result<(), SimError> {
        let mut rng = SimRng::stream(scenario.seed, PERTURB_STREAM);
        // Fixed draw order, whichever parts are enabled.
        let spike_starts: Vec<f64> = (0..self.latency_spikes.map_or(0, |s| s.count))
            .map(|_| rng.uniform())
            .collect();
        let heading_sign = if rng.chance(0.5) { 1.0 } else { -1.0 };
        let heading_u = rng.uniform();
        let bias_sign = if rng.chance(0.5) { 1.0 } else { -1.0 };
        let along_u = rng.uniform();
        let lateral_u = rng.uniform();
        let off_sign = if rng.chance(0.5) { 1.0 } else { -1.0 };
        let off_angle_u = rng.uniform();
        let off_aside_u = rng.uniform();

        if let Some(l) = self.latency {
            scenario.segmenter.latency = l;
        }
        if let Some(s) = self.latency_spikes {
            for u in spike_starts {
                scenario.faults.latency_spikes.push(LatencySpike {
                    start_s: s.window_s[0] + u * (s.window_s[1] - s.window_s[0]),
                    duration_s: s.duration_s,
                    extra_s: s.extra_s,
                });
            }
        }
        if let Some(bias) = self.odometry_yaw_rate_bias_rad_s {
            scenario.faults.odometry_bias = Some(OdometryBias {
                start_s: 0.0,
                vx_m_s: 0.0,
                vy_m_s: 0.0,
                yaw_rate_rad_s: bias_sign * bias,
            });
        }
        // The obstacle is placed from the unperturbed plan (the inserted turn below is
        // in place: it moves the heading, not the hand-over point).
        if let Some(o) = self.off_normal_handover {
            scenario.robot.start = o.start(scenario, off_sign, off_angle_u, off_aside_u);
            if let Some(i) = scenario
                .nav_plan
                .iter()
                .position(|s| matches!(s, NavStepSpec::Approach {}))
            {
                scenario.nav_plan.drain(..i);
            }
        }
        if let Some(o) = self.approach_obstacle {
            let (x0, y0, _) = plan_end(scenario);
            let r = scenario.manipulation.ready_pose;
            let (dx, dy) = (r.x_m - x0, r.y_m - y0);
            let d = dx.hypot(dy);
            let (ux, uy) = if d > 1e-9 {
                (dx / d, dy / d)
            } else {
                let yaw = r.yaw_rad;
                (yaw.cos(), yaw.sin())
            };
            let [hx, hy, hz] = o.half_extents_m;
            // From just clear of the base front at the hand-over to the base front at
            // the ready pose (the box cannot be passed without leaving the path).
            let near = o.base_half_length_m + o.clear_of_front_m + hx;
            let far = (d + o.base_half_length_m - hx - o.clear_of_ready_m).max(near);
            let s = near + along_u * (far - near);
            let signed = 2.0 * lateral_u - 1.0;
            let lateral = signed.signum()
                * (o.min_lateral_offset_m
                    + signed.abs() * (o.max_lateral_offset_m - o.min_lateral_offset_m));
            scenario.faults.obstacles.push(ObstacleSpec {
                shape: BoxSpec {
                    name: "approach obstacle".to_owned(),
                    center_m: [x0 + s * ux - lateral * uy, y0 + s * uy + lateral * ux, hz],
                    half_extents_m: [hx, hy, hz],
                    yaw_rad: uy.atan2(ux),
                    color: [0.8, 0.25, 0.2],
                },
                appear_s: 0.0,
            });
        }
        if let Some([lo, hi]) = self.handover_heading_error_rad {
            let turn = heading_sign * (lo + heading_u * (hi - lo));
            if let Some(i) = scenario
                .nav_plan
                .iter()
                .position(|s| matches!(s, NavStepSpec::Approach {}))
            {
                scenario
                    .nav_plan
                    .insert(i, NavStepSpec::Turn { radians: turn });
            }
        }
        if let Some(f) = self.demo_speed_factor {
            if !(f.is_finite() && f > 0.0) {
                return Err(SimError::invalid(
                    "perturbation.demo_speed_factor",
                    format!("must be finite and > 0, got {f}"),
                ));
            }
            for w in &mut scenario.manipulation.waypoints {
                w.t_s /= f;
            }
        }
        if let Some(k) = self.object_resistance_factor {
            if !(k.is_finite() && k > 0.0) {
                return Err(SimError::invalid(
                    "perturbation.object_resistance_factor",
                    format!("must be finite and > 0, got {k}"),
                ));
            }
            let t = &mut scenario.task;
            match t.kind {
                TaskKind::Drawer => {
                    t.drawer.mass_kg *= k;
                    t.drawer.friction_n *= k;
                    t.drawer.damping_n_s_m *= k;
                }
                TaskKind::Lamp => t.lamp.spring_n_m *= k,
                TaskKind::ToiletLid => {
                    t.toilet_lid.mass_kg *= k;
                    t.toilet_lid.hinge_damping_nm_s_rad *= k;
                }
            }
        }
        scenario.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drawer() -> Scenario {
        Scenario::from_file(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/scenarios/drawer.toml"
        ))
        .unwrap()
    }

    #[test]
    fn default_changes_nothing() {
        let mut s = drawer();
        let before = s.clone();
        Perturbation::default().apply(&mut s).unwrap();
        assert_eq!(s, before);
    }

    #[test]
    fn same_seed_same_scenario_other_seed_other_draws() {
        let p = Perturbation {
            latency_spikes: Some(RandomLatencySpikes {
                count: 2,
                window_s: [5.0, 15.0],
                duration_s: 1.0,
                extra_s: 0.4,
            }),
            handover_heading_error_rad: Some([0.2, 0.3]),
            approach_obstacle: Some(ApproachObstacle::default()),
            ..Perturbation::default()
        };
        let (mut a, mut b, mut c) = (drawer(), drawer(), drawer());
        c.seed = 99;
        p.apply(&mut a).unwrap();
        p.apply(&mut b).unwrap();
        p.apply(&mut c).unwrap();
        assert_eq!(a, b);
        assert_ne!(a.faults, c.faults);
        assert_eq!(a.faults.latency_spikes.len(), 2);
        for l in &a.faults.latency_spikes {
            assert!((5.0..=15.0).contains(&l.start_s), "{l:?}");
        }
        // One extra turn, right before the approach, within the bounds.
        assert_eq!(a.nav_plan.len(), drawer().nav_plan.len() + 1);
        let i = a
            .nav_plan
            .iter()
            .position(|s| matches!(s, NavStepSpec::Approach {}))
            .unwrap();
        let NavStepSpec::Turn { radians } = a.nav_plan[i - 1] else {
            panic!("{:?}", a.nav_plan);
        };
        assert!((0.2..=0.3).contains(&radians.abs()), "{radians}");
    }

    #[test]
    fn the_obstacle_lies_between_the_hand_over_and_the_ready_pose() {
        // The drawer plan hands over at (0.5, 0.5) facing +x; ready at (1.8, 0.5).
        let beside = ApproachObstacle {
            clear_of_front_m: 0.1,
            clear_of_ready_m: 0.5,
            min_lateral_offset_m: 0.15,
            max_lateral_offset_m: 0.22,
            ..ApproachObstacle::default()
        };
        for (seed, o) in (0..40).map(|k| {
            (
                k,
                if k < 20 {
                    ApproachObstacle::default()
                } else {
                    beside
                },
            )
        }) {
            let mut s = drawer();
            s.seed = seed;
            Perturbation {
                approach_obstacle: Some(o),
                ..Perturbation::default()
            }
            .apply(&mut s)
            .unwrap();
            let b = &s.faults.obstacles.last().unwrap().shape;
            let [x, y, z] = b.center_m;
            let near_face = x - o.half_extents_m[0];
            assert!(near_face >= 0.5 + 0.35 + o.clear_of_front_m - 1e-9, "{b:?}");
            assert!(
                x + o.half_extents_m[0] <= 1.8 + 0.35 - o.clear_of_ready_m + 1e-9,
                "{b:?}"
            );
            let lateral = (y - 0.5).abs();
            assert!(lateral <= o.max_lateral_offset_m + 1e-9, "{b:?}");
            assert!(lateral >= o.min_lateral_offset_m - 1e-9, "{b:?}");
            assert!((z - o.half_extents_m[2]).abs() < 1e-12);
        }
    }

    #[test]
    fn the_off_normal_hand_over_starts_off_the_normal_facing_the_face_inside_the_room() {
        let o = OffNormalHandover::default();
        let p = Perturbation {
            off_normal_handover: Some(o),
            ..Perturbation::default()
        };
        for name in ["drawer", "lamp", "toilet_lid"] {
            let base = Scenario::from_file(format!(
                "{}/scenarios/{name}.toml",
                env!("CARGO_MANIFEST_DIR")
            ))
            .unwrap();
            let r = base.manipulation.ready_pose;
            let mut sides = [0; 2];
            for seed in 0..40 {
                let mut s = base.clone();
                s.seed = seed;
                p.apply(&mut s).unwrap();
                assert!(matches!(s.nav_plan[0], NavStepSpec::Approach {}), "{name}");
                let h = s.robot.start;
                let [sx, sy] = s.room.size_m;
                assert!(
                    h.x_m.abs() <= sx / 2.0 - o.wall_margin_m + 1e-9,
                    "{name} {h:?}"
                );
                assert!(
                    h.y_m.abs() <= sy / 2.0 - o.wall_margin_m + 1e-9,
                    "{name} {h:?}"
                );
                // The face point: on the ready pose's forward axis, level with the task
                // pose. The start faces it, from off its normal by the drawn angle give
                // or take the aside shift.
                let (c, sn) = (r.yaw_rad.cos(), r.yaw_rad.sin());
                let t = s.task.pose;
                let along = (t.x_m - r.x_m) * c + (t.y_m - r.y_m) * sn;
                let (fx, fy) = (r.x_m + along * c, r.y_m + along * sn);
                let (dx, dy) = (h.x_m - fx, h.y_m - fy);
                let facing = (-dy).atan2(-dx);
                assert!((facing - h.yaw_rad).sin().abs() < 1e-9, "{name}: {h:?}");
                let (back, across) = (-(dx * c + dy * sn), -dx * sn + dy * c);
                assert!(back > 0.0, "{name}: in front of the face, {h:?}");
                let angle = across.atan2(back);
                let slack = (o.max_aside_m / o.min_distance_m).asin();
                assert!(
                    angle.abs() >= o.angle_rad[0] - slack && angle.abs() <= o.angle_rad[1] + slack,
                    "{name}: {} deg",
                    angle.to_degrees()
                );
                sides[usize::from(angle > 0.0)] += 1;
            }
            assert!(
                sides[0] > 5 && sides[1] > 5,
                "{name}: both sides, {sides:?}"
            );
        }
    }

    #[test]
    fn demo_and_object_factors_scale_the_right_fields() {
        let mut s = drawer();
        let base = s.clone();
        Perturbation {
            demo_speed_factor: Some(2.0),
            object_resistance_factor: Some(3.0),
            ..Perturbation::default()
        }
        .apply(&mut s)
        .unwrap();
        let last = base.manipulation.waypoints.last().unwrap().t_s;
        assert_eq!(s.manipulation.waypoints.last().unwrap().t_s, last / 2.0);
        assert_eq!(s.task.drawer.friction_n, base.task.drawer.friction_n * 3.0);
        assert_eq!(s.task.drawer.mass_kg, base.task.drawer.mass_kg * 3.0);
        let bad = Perturbation {
            demo_speed_factor: Some(0.0),
            ..Perturbation::default()
        };
        let err = bad.apply(&mut drawer()).unwrap_err().to_string();
        assert!(err.contains("demo_speed_factor"), "{err}");
    }
}
