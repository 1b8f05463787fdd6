//! The per-joint "MIT mode" command that impedance-capable motor drivers take.

/// The per-joint impedance command `(p_des, v_des, kp, kd, t_ff)`: the motor driver
/// applies `tau = kp (p_des - q) + kd (v_des - qd) + t_ff`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct MitCommand {
    /// Desired position, rad.
    pub p_des_rad: f64,
    /// Desired velocity, rad/s.
    pub v_des_rad_s: f64,
    /// Position gain, N·m/rad.
    pub kp: f64,
    /// Velocity gain, N·m·s/rad.
    pub kd: f64,
    /// Feed-forward torque, N·m.
    pub t_ff_nm: f64,
}

impl MitCommand {
    /// The paper's Piper position gain, kp = 8 N·m/rad.
    pub const PAPER_KP: f64 = 8.0;
    /// The paper's Piper velocity gain, kd = 0.1 N·m·s/rad (0 is the position-only baseline).
    pub const PAPER_KD: f64 = 0.1;

    /// `true` if every field is finite.
    #[must_use]
    pub fn is_finite(&self) -> bool {
        self.p_des_rad.is_finite()
            && self.v_des_rad_s.is_finite()
            && self.kp.is_finite()
            && self.kd.is_finite()
            && self.t_ff_nm.is_finite()
    }

    /// The torque the driver applies at joint position `q_rad` and velocity `qd_rad_s`, N·m.
    #[must_use]
    pub fn torque_nm(&self, q_rad: f64, qd_rad_s: f64) -> f64 {
        self.kp * (self.p_des_rad - q_rad) + self.kd * (self.v_des_rad_s - qd_rad_s) + self.t_ff_nm
    }
}

/// The ranges a motor driver's MIT command accepts (its CAN encoding maps each field
/// linearly over such a range). Values outside them cannot be sent.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct MitRanges {
    /// Position range, rad.
    pub position_rad: (f64, f64),
    /// Velocity range, rad/s.
    pub velocity_rad_s: (f64, f64),
    /// Largest position gain, N·m/rad.
    pub kp_max: f64,
    /// Largest velocity gain, N·m·s/rad.
    pub kd_max: f64,
    /// Feed-forward torque range, N·m.
    pub torque_nm: (f64, f64),
}
