//! The Go2-W-like base: a planar body that follows twist commands with a first-order
//! response under velocity and acceleration limits, and dead-reckoning odometry that
//! drifts.

use tonav_core::nalgebra::{Translation3, UnitQuaternion, Vector3};
use tonav_core::{BaseTwist, Pose3, Timestamp};

use super::rng::SimRng;
use super::scenario::{BaseConfig, OdometryBias, OdometryConfig, PlanarPose};

/// A planar pose `(x, y, yaw)`, m and rad.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct Planar {
    pub(crate) x: f64,
    pub(crate) y: f64,
    pub(crate) yaw: f64,
}

impl Planar {
    pub(crate) fn from_pose(p: &PlanarPose) -> Self {
        Self {
            x: p.x_m,
            y: p.y_m,
            yaw: p.yaw_rad,
        }
    }

    /// Integrates a body-frame twist over `dt` (exact for constant twist).
    pub(crate) fn integrate(&self, t: &BaseTwist, dt: f64) -> Self {
        let w = t.yaw_rate_rad_s;
        let dyaw = w * dt;
        // Body-frame displacement of a constant-twist arc.
        let (s, c) = if dyaw.abs() < 1e-9 {
            (1.0 - dyaw * dyaw / 6.0, dyaw / 2.0)
        } else {
            (dyaw.sin() / dyaw, (1.0 - dyaw.cos()) / dyaw)
        };
        let dx = (t.vx_m_s * s - t.vy_m_s * c) * dt;
        let dy = (t.vx_m_s * c + t.vy_m_s * s) * dt;
        let (sy, cy) = self.yaw.sin_cos();
        Self {
            x: self.x + cy * dx - sy * dy,
            y: self.y + sy * dx + cy * dy,
            yaw: tonav_core::wrap_angle(self.yaw + dyaw),
        }
    }

    pub(crate) fn to_pose3(self) -> Pose3 {
        Pose3::from_parts(
            Translation3::new(self.x, self.y, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.yaw),
        )
    }
}

fn approach(current: f64, target: f64, tau_s: f64, max_accel: f64, dt: f64) -> f64 {
    let desired = if tau_s > 0.0 {
        current + (target - current) * (dt / tau_s).min(1.0)
    } else {
        target
    };
    let max_dv = max_accel * dt;
    current + (desired - current).clamp(-max_dv, max_dv)
}

/// The base's true state, its command and its odometry.
pub(crate) struct BaseModel {
    cfg: BaseConfig,
    odo: OdometryConfig,
    pub(crate) pose: Planar,
    pub(crate) twist: BaseTwist,
    command: BaseTwist,
    command_until: Option<Timestamp>,
    pub(crate) odom_pose: Planar,
    pub(crate) odom_twist: BaseTwist,
    pub(crate) collisions: u64,
}

impl BaseModel {
    pub(crate) fn new(cfg: &BaseConfig, odo: &OdometryConfig, start: &PlanarPose) -> Self {
        let pose = Planar::from_pose(start);
        Self {
            cfg: cfg.clone(),
            odo: odo.clone(),
            pose,
            twist: BaseTwist::ZERO,
            command: BaseTwist::ZERO,
            command_until: None,
            odom_pose: pose,
            odom_twist: BaseTwist::ZERO,
            collisions: 0,
        }
    }

    /// Accepts a command at `now`; it holds for the command timeout. Components are
    /// clamped to the velocity limits.
    pub(crate) fn command(&mut self, twist: &BaseTwist, now: Timestamp) {
        let c = &self.cfg;
        self.command = BaseTwist::new(
            twist.vx_m_s.clamp(-c.max_speed_m_s[0], c.max_speed_m_s[0]),
            twist.vy_m_s.clamp(-c.max_speed_m_s[1], c.max_speed_m_s[1]),
            twist
                .yaw_rate_rad_s
                .clamp(-c.max_yaw_rate_rad_s, c.max_yaw_rate_rad_s),
        );
        let hold = tonav_core::TimeDelta::from_nanos((c.command_timeout_s * 1e9) as i64);
        self.command_until = Some(now.saturating_add(hold));
    }

    /// The pose the base would reach after one step of `dt` at `now` (the world accepts
    /// or rejects it after a collision check), and the new true twist.
    pub(crate) fn propose(&self, now: Timestamp, dt: f64) -> (Planar, BaseTwist) {
        let target = match self.command_until {
            Some(until) if now < until => self.command,
            _ => BaseTwist::ZERO,
        };
        let c = &self.cfg;
        let tau = c.time_constant_s;
        let twist = BaseTwist::new(
            approach(
                self.twist.vx_m_s,
                target.vx_m_s,
                tau,
                c.max_accel_m_s2[0],
                dt,
            ),
            approach(
                self.twist.vy_m_s,
                target.vy_m_s,
                tau,
                c.max_accel_m_s2[1],
                dt,
            ),
            approach(
                self.twist.yaw_rate_rad_s,
                target.yaw_rate_rad_s,
                tau,
                c.max_yaw_accel_rad_s2,
                dt,
            ),
        );
        (self.pose.integrate(&twist, dt), twist)
    }

    /// Commits one step: the true pose and twist, and the odometry integrated from the
    /// measured (scaled, biased, noisy) twist.
    pub(crate) fn commit(
        &mut self,
        pose: Planar,
        twist: BaseTwist,
        dt: f64,
        rng: &mut SimRng,
        bias: Option<&OdometryBias>,
    ) {
        self.pose = pose;
        self.twist = twist;
        let o = &self.odo;
        let (bx, by, bw) = bias.map_or((0.0, 0.0, 0.0), |b| (b.vx_m_s, b.vy_m_s, b.yaw_rate_rad_s));
        let measured = BaseTwist::new(
            twist.vx_m_s * (1.0 + o.speed_scale_error) + bx + rng.gauss(o.speed_noise_m_s),
            twist.vy_m_s * (1.0 + o.speed_scale_error) + by + rng.gauss(o.speed_noise_m_s),
            twist.yaw_rate_rad_s * (1.0 + o.yaw_rate_scale_error)
                + bw
                + rng.gauss(o.yaw_rate_noise_rad_s),
        );
        self.odom_twist = measured;
        self.odom_pose = self.odom_pose.integrate(&measured, dt);
    }

    /// A collision: the base stays where it was and stops.
    pub(crate) fn collide(&mut self) {
        self.twist = BaseTwist::ZERO;
        self.collisions += 1;
    }

    pub(crate) fn config(&self) -> &BaseConfig {
        &self.cfg
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_twist_arc_is_exact() {
        // A full circle of radius 1 m comes back to the start.
        let t = BaseTwist::new(1.0, 0.0, 1.0);
        let mut p = Planar::default();
        let n = 1000;
        let dt = core::f64::consts::TAU / f64::from(n);
        for _ in 0..n {
            p = p.integrate(&t, dt);
        }
        assert!(p.x.abs() < 1e-9 && p.y.abs() < 1e-9, "{p:?}");
    }

    #[test]
    fn response_respects_limits_and_times_out() {
        let cfg = BaseConfig::default();
        let mut b = BaseModel::new(&cfg, &OdometryConfig::default(), &PlanarPose::default());
        let mut rng = SimRng::stream(1, 1);
        b.command(&BaseTwist::new(5.0, 0.0, 0.0), Timestamp::ZERO);
        let dt = 0.001;
        let mut now = Timestamp::ZERO;
        let mut last_v: f64 = 0.0;
        for _ in 0..3000 {
            let (p, t) = b.propose(now, dt);
            assert!(t.vx_m_s <= cfg.max_speed_m_s[0] + 1e-12);
            assert!((t.vx_m_s - last_v).abs() <= cfg.max_accel_m_s2[0] * dt + 1e-12);
            last_v = t.vx_m_s;
            b.commit(p, t, dt, &mut rng, None);
            now = now.saturating_add(tonav_core::TimeDelta::from_millis(1));
        }
        // The command held for 1 s, then the base stopped.
        assert!(b.twist.vx_m_s.abs() < 1e-6, "{:?}", b.twist);
        assert!(b.pose.x > 0.3 && b.pose.x < 1.0, "{:?}", b.pose);
    }
}
