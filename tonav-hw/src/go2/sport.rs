//! The Go2 "sport" service: API ids, request building, twist limits.
//!
//! API ids are those of Unitree SDK 2's `go2/sport/sport_api.hpp` (api version
//! 1.0.0.1). `Move` carries `{"x": vx, "y": vy, "z": vyaw}` and is sent without a reply;
//! one `Move` holds for about 1 s, so it is streamed. The other commands take no
//! argument; like Unitree's Python SDK they carry the empty JSON object `{}` and ask
//! for a reply (which this driver does not wait for).

use alloc::{format, string::String, vec::Vec};

use tonav_core::BaseTwist;

use super::msg::{Request, RequestHeader, RequestIdentity, RequestLease, RequestPolicy};

/// Sport API ids (`ROBOT_SPORT_API_ID_*`).
pub mod api_id {
    /// Motors go limp (passive damping): the safe state after a fault.
    pub const DAMP: i64 = 1001;
    /// Stand with balance control, ready to walk.
    pub const BALANCE_STAND: i64 = 1002;
    /// Stop the current motion, keep standing.
    pub const STOP_MOVE: i64 = 1003;
    /// Stand up (joints locked).
    pub const STAND_UP: i64 = 1004;
    /// Lie down.
    pub const STAND_DOWN: i64 = 1005;
    /// Recover to standing from a fall or lying down.
    pub const RECOVERY_STAND: i64 = 1006;
    /// Velocity command `{"x": vx, "y": vy, "z": vyaw}`.
    pub const MOVE: i64 = 1008;

    /// The SDK's name of `id` (`"Move"`, `"StopMove"`, ...), `None` for an id this
    /// driver does not send.
    #[must_use]
    pub const fn name(id: i64) -> Option<&'static str> {
        Some(match id {
            DAMP => "Damp",
            BALANCE_STAND => "BalanceStand",
            STOP_MOVE => "StopMove",
            STAND_UP => "StandUp",
            STAND_DOWN => "StandDown",
            RECOVERY_STAND => "RecoveryStand",
            MOVE => "Move",
            _ => return None,
        })
    }
}

/// One sport-service command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SportCommand {
    /// [`api_id::DAMP`].
    Damp,
    /// [`api_id::BALANCE_STAND`].
    BalanceStand,
    /// [`api_id::STOP_MOVE`].
    StopMove,
    /// [`api_id::STAND_UP`].
    StandUp,
    /// [`api_id::STAND_DOWN`].
    StandDown,
    /// [`api_id::RECOVERY_STAND`].
    RecoveryStand,
    /// [`api_id::MOVE`] with a body-frame twist (m/s, m/s, rad/s); validate it first
    /// with [`TwistLimits::check`].
    Move(BaseTwist),
}

impl SportCommand {
    /// The API id.
    #[must_use]
    pub const fn api_id(&self) -> i64 {
        match self {
            Self::Damp => api_id::DAMP,
            Self::BalanceStand => api_id::BALANCE_STAND,
            Self::StopMove => api_id::STOP_MOVE,
            Self::StandUp => api_id::STAND_UP,
            Self::StandDown => api_id::STAND_DOWN,
            Self::RecoveryStand => api_id::RECOVERY_STAND,
            Self::Move(_) => api_id::MOVE,
        }
    }

    /// The JSON parameter: `{"x":vx,"y":vy,"z":vyaw}` for `Move` (shortest
    /// round-trip decimal of each `f64`, never an exponent), `{}` otherwise.
    ///
    /// A non-finite component would not be JSON; it is written as `0` (callers check
    /// limits before, see [`TwistLimits::check`]).
    #[must_use]
    pub fn parameter(&self) -> String {
        fn num(v: f64) -> f64 {
            if v.is_finite() { v } else { 0.0 }
        }
        match self {
            Self::Move(t) => format!(
                "{{\"x\":{},\"y\":{},\"z\":{}}}",
                num(t.vx_m_s),
                num(t.vy_m_s),
                num(t.yaw_rate_rad_s)
            ),
            _ => String::from("{}"),
        }
    }

    /// Whether the service is asked not to reply (`Move` only, as in the SDKs).
    #[must_use]
    pub const fn noreply(&self) -> bool {
        matches!(self, Self::Move(_))
    }

    /// The request message with the given request id (lease 0, priority 0).
    #[must_use]
    pub fn to_request(&self, request_id: i64) -> Request {
        Request {
            header: RequestHeader {
                identity: RequestIdentity {
                    id: request_id,
                    api_id: self.api_id(),
                },
                lease: RequestLease { id: 0 },
                policy: RequestPolicy {
                    priority: 0,
                    noreply: self.noreply(),
                },
            },
            parameter: self.parameter(),
            binary: Vec::new(),
        }
    }
}

/// Which twist component was out of range.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TwistComponent {
    /// Forward speed `vx_m_s`.
    Forward,
    /// Lateral speed `vy_m_s`.
    Lateral,
    /// Yaw rate `yaw_rate_rad_s`.
    YawRate,
}

/// Why a twist was refused.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum TwistError {
    /// A component is NaN or infinite.
    #[error("twist component {component:?} is not finite ({value})")]
    NotFinite {
        /// Which one.
        component: TwistComponent,
        /// Its value.
        value: f64,
    },
    /// A component's magnitude exceeds its limit.
    #[error("twist component {component:?} = {value} exceeds the limit ±{limit}")]
    OutOfLimits {
        /// Which one.
        component: TwistComponent,
        /// Its value (m/s or rad/s).
        value: f64,
        /// The limit it exceeds (m/s or rad/s).
        limit: f64,
    },
}

/// Symmetric bounds on commanded twists, checked before anything is sent.
///
/// The defaults are conservative for a base that carries arms, well inside the Go2's
/// documented `Move` range (vx −2.5…3.8 m/s, vy ±1.0 m/s, vyaw ±4 rad/s).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TwistLimits {
    /// Largest |forward speed|, m/s. Default 1.0.
    pub max_vx_m_s: f64,
    /// Largest |lateral speed|, m/s. Default 0.5.
    pub max_vy_m_s: f64,
    /// Largest |yaw rate|, rad/s. Default 1.5.
    pub max_yaw_rate_rad_s: f64,
}

impl Default for TwistLimits {
    fn default() -> Self {
        Self {
            max_vx_m_s: 1.0,
            max_vy_m_s: 0.5,
            max_yaw_rate_rad_s: 1.5,
        }
    }
}

impl TwistLimits {
    /// `Ok` if every component is finite and within its limit.
    ///
    /// # Errors
    /// The first offending component, in the order forward, lateral, yaw rate.
    pub fn check(&self, twist: &BaseTwist) -> Result<(), TwistError> {
        let parts = [
            (TwistComponent::Forward, twist.vx_m_s, self.max_vx_m_s),
            (TwistComponent::Lateral, twist.vy_m_s, self.max_vy_m_s),
            (
                TwistComponent::YawRate,
                twist.yaw_rate_rad_s,
                self.max_yaw_rate_rad_s,
            ),
        ];
        for (component, value, limit) in parts {
            if !value.is_finite() {
                return Err(TwistError::NotFinite { component, value });
            }
            if value.abs() > limit {
                return Err(TwistError::OutOfLimits {
                    component,
                    value,
                    limit,
                });
            }
        }
        Ok(())
    }

    /// `true` if every limit is finite and positive.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        [self.max_vx_m_s, self.max_vy_m_s, self.max_yaw_rate_rad_s]
            .iter()
            .all(|v| v.is_finite() && *v > 0.0)
    }
}

/// Parses a `Move` parameter `{"x":..,"y":..,"z":..}` as this driver writes it (for
/// tests and robot-side simulators). Returns `None` for anything else.
#[must_use]
pub fn parse_move_parameter(parameter: &str) -> Option<BaseTwist> {
    let inner = parameter.trim().strip_prefix('{')?.strip_suffix('}')?;
    let mut out = [None; 3];
    for part in inner.split(',') {
        let (key, value) = part.split_once(':')?;
        let value: f64 = value.trim().parse().ok()?;
        let slot = match key.trim() {
            "\"x\"" => 0,
            "\"y\"" => 1,
            "\"z\"" => 2,
            _ => return None,
        };
        *out.get_mut(slot)? = Some(value);
    }
    Some(BaseTwist::new(out[0]?, out[1]?, out[2]?))
}
