//! Seeded perturbations of a scenario, for ablation studies: harder perception, a
//! misaligned hand-over, an obstacle on the approach path, faster and heavier contact.
//!
//! A [`Perturbation`] is applied to a [`Scenario`] before the world is built
//! ([`Perturbation::apply`]); it writes ordinary scenario fields (the segmenter's
//! latency, `faults.latency_spikes`, `faults.obstacles`, `faults.odometry_bias`, an extra
//! `turn` in `nav_plan`, the demonstration's waypoint times, the task object's
//! parameters), so the perturbed scenario is a plain scenario that can be printed and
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
    BoxSpec, LatencyDistribution, LatencySpike, NavStepSpec, ObstacleSpec, OdometryBias, Scenario,
    TaskKind,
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
/// uniform fraction of the remaining free length, shifted sideways by a uniform offset
/// in `[-max_lateral_offset_m, max_lateral_offset_m]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ApproachObstacle {
    /// Half extents (along the path, across it, up), m.
    pub half_extents_m: [f64; 3],
    /// Distance from the base front at the hand-over to the box's near face, at least, m.
    pub clear_of_front_m: f64,
    /// Largest sideways offset of the box's centre from the path, m.
    pub max_lateral_offset_m: f64,
    /// Half the base's length (its front is this far ahead of its centre), m.
    pub base_half_length_m: f64,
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
            max_lateral_offset_m: 0.05,
            base_half_length_m: 0.35,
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
            let far = (d + o.base_half_length_m - hx).max(near);
            let s = near + along_u * (far - near);
            let lateral = (2.0 * lateral_u - 1.0) * o.max_lateral_offset_m;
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
        for seed in 0..20 {
            let mut s = drawer();
            s.seed = seed;
            let o = ApproachObstacle::default();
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
            assert!(x + o.half_extents_m[0] <= 1.8 + 0.35 + 1e-9, "{b:?}");
            assert!((y - 0.5).abs() <= o.max_lateral_offset_m + 1e-9, "{b:?}");
            assert!((z - o.half_extents_m[2]).abs() < 1e-12);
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
