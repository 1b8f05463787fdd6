//! The message contracts: how each message of the dataflows is laid out (arrow type,
//! length, metadata), with an encoder for what tonav nodes send and a decoder that
//! refuses, with a named [`Refusal`], what does not follow the contract. The crate's
//! README has the same tables.
//!
//! The camera frames follow the `dora-pyrealsense` hub node and the masks the
//! `dora-sam2` hub node, so that the mission node takes what they send unmodified.

use std::collections::BTreeMap;

use dora_node_api::arrow_v59::array::{Array, AsArray};
use dora_node_api::arrow_v59::datatypes::DataType;
use dora_node_api::{DoraArray, IntoArrow, MetadataParameters, Parameter};
use tonav_core::nalgebra::{Quaternion, Translation3, UnitQuaternion};
use tonav_core::{
    BaseTwist, CameraIntrinsics, JointState, JointVector, MitCommand, PIPER_ARM_JOINTS, Pose3,
    Timestamp,
};
use tonav_hw::{Odometry, RgbdFrame};

/// Input and output ids of the dataflows (the YAML files use the same).
pub mod ids {
    /// Colour frames.
    pub const IMAGE: &str = "image";
    /// Depth frames.
    pub const DEPTH: &str = "depth";
    /// Mask requests.
    pub const MASK_REQUEST: &str = "mask_request";
    /// Mask answers.
    pub const MASKS: &str = "masks";
    /// Base odometry.
    pub const ODOMETRY: &str = "odometry";
    /// Arm joint states.
    pub const JOINT_STATE: &str = "joint_state";
    /// Base velocity commands.
    pub const TWIST: &str = "twist";
    /// Arm commands.
    pub const JOINT_COMMAND: &str = "joint_command";
    /// Simulator: step to a time.
    pub const ADVANCE: &str = "advance";
    /// Simulator: the time now, with ground truth.
    pub const SIM_STATE: &str = "sim_state";
    /// Simulator: per-pixel instance ids, for the simulated segmenter.
    pub const INSTANCES: &str = "instances";
}

/// Metadata keys.
mod keys {
    pub(super) const TIMESTAMP: &str = "timestamp";
    pub(super) const ENCODING: &str = "encoding";
    pub(super) const WIDTH: &str = "width";
    pub(super) const HEIGHT: &str = "height";
    pub(super) const FOCAL_LENGTH: &str = "focal_length";
    pub(super) const RESOLUTION: &str = "resolution";
    pub(super) const INTRINSICS: &str = "intrinsics";
    pub(super) const IMAGE_ID: &str = "image_id";
    pub(super) const REQUEST: &str = "tonav_request";
    pub(super) const SENT_AT: &str = "tonav_sent_at";
    pub(super) const LATENCY: &str = "tonav_latency_s";
    pub(super) const LOST: &str = "tonav_lost";
    pub(super) const PRIMITIVE: &str = "primitive";
    pub(super) const MODE: &str = "mode";
    pub(super) const ENABLED: &str = "enabled";
    pub(super) const STEP: &str = "tonav_step";
    pub(super) const LAST_TWIST: &str = "tonav_last_twist";
    pub(super) const LAST_JOINT_COMMAND: &str = "tonav_last_joint_command";
    pub(super) const SEQ: &str = "tonav_seq";
    pub(super) const TASK_SUCCESS: &str = "task_success";
    pub(super) const WORLD_FROM_BASE: &str = "world_from_base";
    pub(super) const COLLISIONS: &str = "base_collisions";
}

/// The hub RealSense node zeroes depth beyond this many millimetres; the simulator's
/// encoder does the same, so the mission sees what it would on the robot.
pub const MAX_DEPTH_MM: u16 = 5000;

/// Why a message was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[non_exhaustive]
pub enum Refusal {
    /// The array's type is not the contract's (a `UInt16` image, say).
    WrongType,
    /// `encoding` is missing or not one the input takes.
    WrongEncoding,
    /// The array's length does not match the size (or the contract's fixed length).
    WrongSize,
    /// `timestamp` is missing, not an Integer, or negative.
    MissingStamp,
    /// `width` / `height` missing or not positive.
    MissingSize,
    /// No usable intrinsics (`intrinsics`, or `focal_length` with `resolution`).
    BadIntrinsics,
    /// A value is not finite (a NaN pose, say).
    NotFinite,
    /// A mask answer for no request the mission has outstanding.
    UnknownRequest,
    /// An `image` and a `depth` of different sizes for the same stamp.
    MismatchedFrame,
    /// `mode` of a joint command missing or unknown.
    WrongMode,
}

impl Refusal {
    /// The reason's snake_case name, as counted in the node's statistics.
    #[must_use]
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::WrongType => "wrong_type",
            Self::WrongEncoding => "wrong_encoding",
            Self::WrongSize => "wrong_size",
            Self::MissingStamp => "missing_stamp",
            Self::MissingSize => "missing_size",
            Self::BadIntrinsics => "bad_intrinsics",
            Self::NotFinite => "not_finite",
            Self::UnknownRequest => "unknown_request",
            Self::MismatchedFrame => "mismatched_frame",
            Self::WrongMode => "wrong_mode",
        }
    }
}

impl core::fmt::Display for Refusal {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A refused message: the reason and what was wrong.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("refused ({reason}): {detail}")]
pub struct Refused {
    /// The reason.
    pub reason: Refusal,
    /// What was wrong, for the log.
    pub detail: String,
}

impl Refused {
    fn new(reason: Refusal, detail: impl Into<String>) -> Self {
        Self {
            reason,
            detail: detail.into(),
        }
    }
}

/// Counts of refused messages per input and reason.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct RefusalCounts(BTreeMap<String, BTreeMap<&'static str, u64>>);

impl RefusalCounts {
    /// Counts one refusal of a message on `input`.
    pub fn count(&mut self, input: &str, reason: Refusal) {
        *self
            .0
            .entry(input.to_owned())
            .or_default()
            .entry(reason.as_str())
            .or_default() += 1;
    }

    /// Refusals on `input` for `reason`.
    #[must_use]
    pub fn get(&self, input: &str, reason: Refusal) -> u64 {
        self.0
            .get(input)
            .and_then(|m| m.get(reason.as_str()))
            .copied()
            .unwrap_or(0)
    }

    /// All refusals.
    #[must_use]
    pub fn total(&self) -> u64 {
        self.0.values().flat_map(BTreeMap::values).sum()
    }
}

fn integer(params: &MetadataParameters, key: &str) -> Option<i64> {
    match params.get(key) {
        Some(Parameter::Integer(v)) => Some(*v),
        _ => None,
    }
}

fn string<'a>(params: &'a MetadataParameters, key: &str) -> Option<&'a str> {
    match params.get(key) {
        Some(Parameter::String(v)) => Some(v.as_str()),
        _ => None,
    }
}

fn float(params: &MetadataParameters, key: &str) -> Option<f64> {
    match params.get(key) {
        Some(Parameter::Float(v)) => Some(*v),
        Some(Parameter::Integer(v)) => Some(*v as f64),
        _ => None,
    }
}

/// The `timestamp` key as a [`Timestamp`] (Integer, ns, >= 0).
///
/// # Errors
/// [`Refusal::MissingStamp`].
pub fn stamp_of(params: &MetadataParameters) -> Result<Timestamp, Refused> {
    match params.get(keys::TIMESTAMP) {
        Some(Parameter::Integer(ns)) if *ns >= 0 => Ok(Timestamp::from_nanos(*ns as u64)),
        Some(other) => Err(Refused::new(
            Refusal::MissingStamp,
            format!("timestamp must be a non-negative Integer (ns), got {other:?}"),
        )),
        None => Err(Refused::new(Refusal::MissingStamp, "no timestamp")),
    }
}

fn stamp_param(stamp: Timestamp) -> Parameter {
    Parameter::Integer(i64::try_from(stamp.as_nanos()).unwrap_or(i64::MAX))
}

fn size_of(params: &MetadataParameters) -> Result<(u32, u32), Refused> {
    let dim = |key| {
        integer(params, key)
            .and_then(|v| u32::try_from(v).ok())
            .filter(|v| *v > 0)
    };
    match (dim(keys::WIDTH), dim(keys::HEIGHT)) {
        (Some(w), Some(h)) => Ok((w, h)),
        _ => Err(Refused::new(
            Refusal::MissingSize,
            "width and height must be positive Integers",
        )),
    }
}

fn expect_len(len: usize, expected: usize, what: &str) -> Result<(), Refused> {
    if len == expected {
        Ok(())
    } else {
        Err(Refused::new(
            Refusal::WrongSize,
            format!("{what}: {len} values, expected {expected}"),
        ))
    }
}

fn primitive<'a, T>(data: &'a DoraArray, what: &str) -> Result<&'a [T], Refused>
where
    &'a [T]: TryFrom<&'a DoraArray>,
{
    <&[T]>::try_from(data).map_err(|_| {
        Refused::new(
            Refusal::WrongType,
            format!("{what}: got a {} array", data.type_name()),
        )
    })
}

fn finite(values: &[f64], what: &str) -> Result<(), Refused> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(Refused::new(
            Refusal::NotFinite,
            format!("{what}: not finite"),
        ))
    }
}

/// A colour frame as received: RGB, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct ColorFrame {
    /// Capture stamp.
    pub stamp: Timestamp,
    /// The intrinsics the metadata gave, if any.
    pub intrinsics: Option<CameraIntrinsics>,
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// RGB bytes (converted from `bgr8` when sent so).
    pub rgb: Vec<u8>,
}

/// A depth frame as received.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthFrame {
    /// Capture stamp.
    pub stamp: Timestamp,
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Depth, mm (0 = no reading).
    pub depth_mm: Vec<u16>,
}

fn intrinsics_of(params: &MetadataParameters, (w, h): (u32, u32)) -> Option<CameraIntrinsics> {
    let [fx, fy, cx, cy] = match params.get(keys::INTRINSICS) {
        Some(Parameter::ListFloat(v)) if v.len() == 4 => [v[0], v[1], v[2], v[3]],
        _ => match (params.get(keys::FOCAL_LENGTH), params.get(keys::RESOLUTION)) {
            (Some(Parameter::ListInt(f)), Some(Parameter::ListInt(c)))
                if f.len() == 2 && c.len() == 2 =>
            {
                [f[0] as f64, f[1] as f64, c[0] as f64, c[1] as f64]
            }
            _ => return None,
        },
    };
    CameraIntrinsics::new(fx, fy, cx, cy, w, h).ok()
}

/// Decodes an `image` message (the hub RealSense node's: `UInt8` H·W·3, `rgb8` or
/// `bgr8`).
///
/// # Errors
/// The [`Refusal`] naming what is wrong.
pub fn decode_image(data: &DoraArray, params: &MetadataParameters) -> Result<ColorFrame, Refused> {
    let stamp = stamp_of(params)?;
    let (width, height) = size_of(params)?;
    let bgr = match string(params, keys::ENCODING) {
        Some("rgb8") => false,
        Some("bgr8") => true,
        other => {
            return Err(Refused::new(
                Refusal::WrongEncoding,
                format!("image encoding {other:?}: rgb8 or bgr8 only"),
            ));
        }
    };
    let bytes: &[u8] = primitive(data, "image (UInt8)")?;
    expect_len(
        bytes.len(),
        width as usize * height as usize * 3,
        "image (H·W·3)",
    )?;
    let mut rgb = bytes.to_vec();
    if bgr {
        for px in rgb.chunks_exact_mut(3) {
            px.swap(0, 2);
        }
    }
    Ok(ColorFrame {
        stamp,
        intrinsics: intrinsics_of(params, (width, height)),
        width,
        height,
        rgb,
    })
}

/// Decodes a `depth` message (the hub RealSense node's: `UInt16` H·W, `mono16`, mm).
///
/// # Errors
/// The [`Refusal`] naming what is wrong.
pub fn decode_depth(data: &DoraArray, params: &MetadataParameters) -> Result<DepthFrame, Refused> {
    let stamp = stamp_of(params)?;
    let (width, height) = size_of(params)?;
    match string(params, keys::ENCODING) {
        Some("mono16") => {}
        other => {
            return Err(Refused::new(
                Refusal::WrongEncoding,
                format!("depth encoding {other:?}: mono16 (mm) only"),
            ));
        }
    }
    let mm: &[u16] = primitive(data, "depth (UInt16)")?;
    expect_len(mm.len(), width as usize * height as usize, "depth (H·W)")?;
    Ok(DepthFrame {
        stamp,
        width,
        height,
        depth_mm: mm.to_vec(),
    })
}

fn frame_params(frame: &RgbdFrame<'_>, encoding: &str) -> MetadataParameters {
    let i = frame.intrinsics;
    let (w, h) = i.size();
    let mut p = MetadataParameters::new();
    p.insert(keys::TIMESTAMP.into(), stamp_param(frame.stamp));
    p.insert(keys::ENCODING.into(), Parameter::String(encoding.into()));
    p.insert(keys::WIDTH.into(), Parameter::Integer(w.into()));
    p.insert(keys::HEIGHT.into(), Parameter::Integer(h.into()));
    // As the hub node sends them (truncated), and exactly.
    p.insert(
        keys::FOCAL_LENGTH.into(),
        Parameter::ListInt(vec![i.fx() as i64, i.fy() as i64]),
    );
    p.insert(
        keys::RESOLUTION.into(),
        Parameter::ListInt(vec![i.cx() as i64, i.cy() as i64]),
    );
    p.insert(
        keys::INTRINSICS.into(),
        Parameter::ListFloat(vec![i.fx(), i.fy(), i.cx(), i.cy()]),
    );
    p
}

/// Encodes a frame's colour as the hub RealSense node does (`rgb8`), with the exact
/// intrinsics beside its truncated ones.
#[must_use]
pub fn encode_image(frame: &RgbdFrame<'_>) -> (Vec<u8>, MetadataParameters) {
    (frame.color.data().to_vec(), frame_params(frame, "rgb8"))
}

/// Encodes a frame's depth as the hub RealSense node does: `mono16`, millimetres,
/// 0 for no reading and beyond [`MAX_DEPTH_MM`].
#[must_use]
pub fn encode_depth(frame: &RgbdFrame<'_>) -> (Vec<u16>, MetadataParameters) {
    let d = frame.depth;
    let n = d.width() as usize * d.height() as usize;
    let mm = (0..n)
        .map(|i| {
            d.depth_m(i)
                .map(|m| (m * 1000.0).round())
                .filter(|mm| *mm >= 1.0 && *mm <= f64::from(MAX_DEPTH_MM))
                .map_or(0, |mm| mm as u16)
        })
        .collect();
    (mm, frame_params(frame, "mono16"))
}

/// Encodes per-pixel instance ids (simulator → simulated segmenter).
#[must_use]
pub fn encode_instances(
    stamp: Timestamp,
    width: u32,
    height: u32,
    ids: &[u16],
) -> (Vec<u16>, MetadataParameters) {
    let mut p = MetadataParameters::new();
    p.insert(keys::TIMESTAMP.into(), stamp_param(stamp));
    p.insert(keys::WIDTH.into(), Parameter::Integer(width.into()));
    p.insert(keys::HEIGHT.into(), Parameter::Integer(height.into()));
    (ids.to_vec(), p)
}

/// Instance ids of one frame.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct InstanceFrame {
    /// Capture stamp.
    pub stamp: Timestamp,
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Ids, row-major (0 = nothing).
    pub ids: Vec<u16>,
}

/// Decodes an `instances` message.
///
/// # Errors
/// The [`Refusal`] naming what is wrong.
pub fn decode_instances(
    data: &DoraArray,
    params: &MetadataParameters,
) -> Result<InstanceFrame, Refused> {
    let stamp = stamp_of(params)?;
    let (width, height) = size_of(params)?;
    let ids: &[u16] = primitive(data, "instances (UInt16)")?;
    expect_len(
        ids.len(),
        width as usize * height as usize,
        "instances (H·W)",
    )?;
    Ok(InstanceFrame {
        stamp,
        width,
        height,
        ids: ids.to_vec(),
    })
}

/// One mask request.
#[derive(Clone, Debug, PartialEq)]
pub struct MaskRequest {
    /// The text query.
    pub query: String,
    /// The capture stamp of the frame to segment.
    pub captured_at: Timestamp,
    /// When the request was sent (mission clock), if given.
    pub sent_at: Option<Timestamp>,
    /// The request's id, if given.
    pub request: Option<u64>,
    /// The frame's width and height, px.
    pub size: (u32, u32),
}

/// Encodes a mask request.
#[must_use]
pub fn encode_mask_request(request: &MaskRequest) -> (String, MetadataParameters) {
    let mut p = MetadataParameters::new();
    p.insert(keys::TIMESTAMP.into(), stamp_param(request.captured_at));
    p.insert(keys::IMAGE_ID.into(), Parameter::String(ids::IMAGE.into()));
    p.insert(
        keys::WIDTH.into(),
        Parameter::Integer(request.size.0.into()),
    );
    p.insert(
        keys::HEIGHT.into(),
        Parameter::Integer(request.size.1.into()),
    );
    if let Some(id) = request.request {
        p.insert(
            keys::REQUEST.into(),
            Parameter::Integer(i64::try_from(id).unwrap_or(i64::MAX)),
        );
    }
    if let Some(t) = request.sent_at {
        p.insert(keys::SENT_AT.into(), stamp_param(t));
    }
    (request.query.clone(), p)
}

/// Decodes a mask request.
///
/// # Errors
/// The [`Refusal`] naming what is wrong.
pub fn decode_mask_request(
    data: &DoraArray,
    params: &MetadataParameters,
) -> Result<MaskRequest, Refused> {
    let captured_at = stamp_of(params)?;
    let size = size_of(params)?;
    let query = String::try_from(data).map_err(|_| {
        Refused::new(
            Refusal::WrongType,
            format!("mask_request: one Utf8 string, got {}", data.type_name()),
        )
    })?;
    Ok(MaskRequest {
        query,
        captured_at,
        sent_at: integer(params, keys::SENT_AT)
            .and_then(|v| u64::try_from(v).ok())
            .map(Timestamp::from_nanos),
        request: integer(params, keys::REQUEST).and_then(|v| u64::try_from(v).ok()),
        size,
    })
}

/// One answer to a mask request.
#[derive(Clone, Debug, PartialEq)]
pub struct MaskAnswer {
    /// The capture stamp of the frame the mask was computed on.
    pub captured_at: Timestamp,
    /// The request answered, if the answer names it.
    pub request: Option<u64>,
    /// Width and height, px.
    pub size: (u32, u32),
    /// The first mask, one byte per pixel (1 = target); `None`: not found.
    pub mask: Option<Vec<u8>>,
    /// Simulated segmenter only: the latency it drew, s.
    pub latency_s: Option<f64>,
    /// Simulated segmenter only: the request was lost (no answer would have come).
    pub lost: bool,
}

/// Decodes a `masks` message (the SAM2 hub node's: `Boolean` N·H·W, or `UInt8` 0/1).
///
/// # Errors
/// The [`Refusal`] naming what is wrong.
pub fn decode_masks(data: &DoraArray, params: &MetadataParameters) -> Result<MaskAnswer, Refused> {
    let captured_at = stamp_of(params)?;
    let size = size_of(params)?;
    let pixels = size.0 as usize * size.1 as usize;
    let array = data.as_array();
    let n = array.len();
    if !n.is_multiple_of(pixels) {
        return Err(Refused::new(
            Refusal::WrongSize,
            format!("masks: {n} values is not a multiple of H·W = {pixels}"),
        ));
    }
    let mask = match array.data_type() {
        DataType::Boolean => {
            let b = array.as_boolean();
            (n > 0).then(|| (0..pixels).map(|i| u8::from(b.value(i))).collect())
        }
        DataType::UInt8 => {
            let bytes: &[u8] = primitive(data, "masks (UInt8)")?;
            (n > 0).then(|| bytes[..pixels].iter().map(|&v| u8::from(v != 0)).collect())
        }
        other => {
            return Err(Refused::new(
                Refusal::WrongType,
                format!("masks: Boolean or UInt8, got {other}"),
            ));
        }
    };
    Ok(MaskAnswer {
        captured_at,
        request: integer(params, keys::REQUEST).and_then(|v| u64::try_from(v).ok()),
        size,
        mask,
        latency_s: float(params, keys::LATENCY),
        lost: matches!(params.get(keys::LOST), Some(Parameter::Bool(true))),
    })
}

/// Encodes a `masks` answer as the SAM2 hub node does (`Boolean`, one H·W mask, or
/// none for not found).
#[must_use]
pub fn encode_masks(answer: &MaskAnswer) -> (DoraArray, MetadataParameters) {
    let mut p = MetadataParameters::new();
    p.insert(keys::TIMESTAMP.into(), stamp_param(answer.captured_at));
    p.insert(keys::IMAGE_ID.into(), Parameter::String(ids::IMAGE.into()));
    p.insert(keys::WIDTH.into(), Parameter::Integer(answer.size.0.into()));
    p.insert(
        keys::HEIGHT.into(),
        Parameter::Integer(answer.size.1.into()),
    );
    p.insert(keys::PRIMITIVE.into(), Parameter::String("masks".into()));
    if let Some(id) = answer.request {
        p.insert(
            keys::REQUEST.into(),
            Parameter::Integer(i64::try_from(id).unwrap_or(i64::MAX)),
        );
    }
    if let Some(l) = answer.latency_s {
        p.insert(keys::LATENCY.into(), Parameter::Float(l));
    }
    if answer.lost {
        p.insert(keys::LOST.into(), Parameter::Bool(true));
    }
    let bits: Vec<bool> = answer
        .mask
        .as_ref()
        .map(|m| m.iter().map(|&v| v != 0).collect())
        .unwrap_or_default();
    (bits.into_arrow(), p)
}

fn stamped(stamp: Timestamp) -> MetadataParameters {
    let mut p = MetadataParameters::new();
    p.insert(keys::TIMESTAMP.into(), stamp_param(stamp));
    p
}

fn floats<'a>(data: &'a DoraArray, len: usize, what: &str) -> Result<&'a [f64], Refused> {
    let v: &[f64] = primitive(data, what)?;
    expect_len(v.len(), len, what)?;
    finite(v, what)?;
    Ok(v)
}

/// Encodes odometry: `[x, y, z, qx, qy, qz, qw, vx, vy, wz]`.
#[must_use]
pub fn encode_odometry(odometry: &Odometry) -> (Vec<f64>, MetadataParameters) {
    let t = odometry.world_from_base.translation.vector;
    let q = odometry.world_from_base.rotation.coords;
    let w = odometry.twist;
    (
        vec![
            t.x,
            t.y,
            t.z,
            q.x,
            q.y,
            q.z,
            q.w,
            w.vx_m_s,
            w.vy_m_s,
            w.yaw_rate_rad_s,
        ],
        stamped(odometry.stamp),
    )
}

fn pose_from(v: &[f64]) -> Result<Pose3, Refused> {
    let q = Quaternion::new(v[6], v[3], v[4], v[5]);
    let norm = q.norm();
    let unit = UnitQuaternion::try_new(q, 1e-9)
        .filter(|_| (norm - 1.0).abs() <= 1e-3)
        .ok_or_else(|| {
            Refused::new(
                Refusal::NotFinite,
                format!("quaternion norm {norm} is not 1"),
            )
        })?;
    Ok(Pose3::from_parts(Translation3::new(v[0], v[1], v[2]), unit))
}

/// Decodes odometry.
///
/// # Errors
/// The [`Refusal`] naming what is wrong.
pub fn decode_odometry(data: &DoraArray, params: &MetadataParameters) -> Result<Odometry, Refused> {
    let stamp = stamp_of(params)?;
    let v = floats(data, 10, "odometry (Float64 × 10)")?;
    Ok(Odometry {
        stamp,
        world_from_base: pose_from(v)?,
        twist: BaseTwist {
            vx_m_s: v[7],
            vy_m_s: v[8],
            yaw_rate_rad_s: v[9],
        },
    })
}

/// Encodes a joint state: `[q (rad), qd (rad/s), tau (N·m)]`, 6 each, with whether
/// every joint driver is enabled (metadata `enabled`).
#[must_use]
pub fn encode_joint_state(
    state: &JointState<PIPER_ARM_JOINTS>,
    enabled: bool,
) -> (Vec<f64>, MetadataParameters) {
    let mut v = Vec::with_capacity(3 * PIPER_ARM_JOINTS);
    v.extend(state.position_rad.iter());
    v.extend(state.velocity_rad_s.iter());
    v.extend(state.effort_nm.iter());
    let mut p = stamped(state.stamp);
    p.insert(keys::ENABLED.into(), Parameter::Bool(enabled));
    (v, p)
}

/// Whether a joint state says every joint driver is enabled (`false` when it does not
/// say).
#[must_use]
pub fn joints_enabled(params: &MetadataParameters) -> bool {
    matches!(params.get(keys::ENABLED), Some(Parameter::Bool(true)))
}

/// Decodes a joint state.
///
/// # Errors
/// The [`Refusal`] naming what is wrong.
pub fn decode_joint_state(
    data: &DoraArray,
    params: &MetadataParameters,
) -> Result<JointState<PIPER_ARM_JOINTS>, Refused> {
    let stamp = stamp_of(params)?;
    let n = PIPER_ARM_JOINTS;
    let v = floats(data, 3 * n, "joint_state (Float64 × 18)")?;
    Ok(JointState {
        stamp,
        position_rad: JointVector::from_column_slice(&v[..n]),
        velocity_rad_s: JointVector::from_column_slice(&v[n..2 * n]),
        effort_nm: JointVector::from_column_slice(&v[2 * n..]),
    })
}

/// Encodes a twist: `[vx, vy, wz]`.
#[must_use]
pub fn encode_twist(stamp: Timestamp, twist: &BaseTwist) -> (Vec<f64>, MetadataParameters) {
    (
        vec![twist.vx_m_s, twist.vy_m_s, twist.yaw_rate_rad_s],
        stamped(stamp),
    )
}

/// Decodes a twist.
///
/// # Errors
/// The [`Refusal`] naming what is wrong.
pub fn decode_twist(data: &DoraArray, params: &MetadataParameters) -> Result<BaseTwist, Refused> {
    stamp_of(params)?;
    let v = floats(data, 3, "twist (Float64 × 3)")?;
    Ok(BaseTwist {
        vx_m_s: v[0],
        vy_m_s: v[1],
        yaw_rate_rad_s: v[2],
    })
}

/// A command to the arm.
#[derive(Clone, Debug, PartialEq)]
pub enum JointCommand {
    /// MIT commands, one per joint.
    Mit([MitCommand; PIPER_ARM_JOINTS]),
    /// Joint positions, rad.
    Position(JointVector<PIPER_ARM_JOINTS>),
    /// Enable the joint drivers.
    Enable,
    /// Disable the joint drivers (they go limp).
    Disable,
}

/// Encodes an arm command (`mode` `mit`, `position`, `enable` or `disable`).
#[must_use]
pub fn encode_joint_command(
    stamp: Timestamp,
    command: &JointCommand,
) -> (Vec<f64>, MetadataParameters) {
    let mut p = stamped(stamp);
    let (mode, v) = match command {
        JointCommand::Mit(c) => (
            "mit",
            c.iter()
                .flat_map(|m| [m.p_des_rad, m.v_des_rad_s, m.kp, m.kd, m.t_ff_nm])
                .collect(),
        ),
        JointCommand::Position(q) => ("position", q.iter().copied().collect()),
        JointCommand::Enable => ("enable", Vec::new()),
        JointCommand::Disable => ("disable", Vec::new()),
    };
    p.insert(keys::MODE.into(), Parameter::String(mode.into()));
    (v, p)
}

/// Decodes an arm command.
///
/// # Errors
/// The [`Refusal`] naming what is wrong.
pub fn decode_joint_command(
    data: &DoraArray,
    params: &MetadataParameters,
) -> Result<JointCommand, Refused> {
    stamp_of(params)?;
    let n = PIPER_ARM_JOINTS;
    match string(params, keys::MODE) {
        Some("mit") => {
            let v = floats(data, 5 * n, "joint_command mit (Float64 × 30)")?;
            let mut c = [MitCommand {
                p_des_rad: 0.0,
                v_des_rad_s: 0.0,
                kp: 0.0,
                kd: 0.0,
                t_ff_nm: 0.0,
            }; PIPER_ARM_JOINTS];
            for (j, m) in c.iter_mut().enumerate() {
                let s = &v[5 * j..5 * j + 5];
                *m = MitCommand {
                    p_des_rad: s[0],
                    v_des_rad_s: s[1],
                    kp: s[2],
                    kd: s[3],
                    t_ff_nm: s[4],
                };
            }
            Ok(JointCommand::Mit(c))
        }
        Some("position") => {
            let v = floats(data, n, "joint_command position (Float64 × 6)")?;
            Ok(JointCommand::Position(JointVector::from_column_slice(v)))
        }
        Some("enable") => Ok(JointCommand::Enable),
        Some("disable") => Ok(JointCommand::Disable),
        other => Err(Refused::new(
            Refusal::WrongMode,
            format!("joint_command mode {other:?}: mit, position, enable or disable"),
        )),
    }
}

/// The simulator's state after a step: its time and the ground truth for the report.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimState {
    /// Simulated time now.
    pub now: Timestamp,
    /// Whether the task has succeeded.
    pub task_success: bool,
    /// The true base pose.
    pub world_from_base: Pose3,
    /// Base collisions so far.
    pub base_collisions: u64,
    /// The `advance` this answers.
    pub step: u64,
}

fn pose_list(p: &Pose3) -> Vec<f64> {
    let t = p.translation.vector;
    let q = p.rotation.coords;
    vec![t.x, t.y, t.z, q.x, q.y, q.z, q.w]
}

/// Encodes the simulator's state (the time as the payload, ground truth as metadata).
#[must_use]
pub fn encode_sim_state(state: &SimState) -> (u64, MetadataParameters) {
    let mut p = MetadataParameters::new();
    p.insert(
        keys::TASK_SUCCESS.into(),
        Parameter::Bool(state.task_success),
    );
    p.insert(
        keys::WORLD_FROM_BASE.into(),
        Parameter::ListFloat(pose_list(&state.world_from_base)),
    );
    p.insert(
        keys::COLLISIONS.into(),
        Parameter::Integer(i64::try_from(state.base_collisions).unwrap_or(i64::MAX)),
    );
    p.insert(
        keys::STEP.into(),
        Parameter::Integer(i64::try_from(state.step).unwrap_or(i64::MAX)),
    );
    (state.now.as_nanos(), p)
}

fn one_u64(data: &DoraArray, what: &str) -> Result<u64, Refused> {
    let v: &[u64] = primitive(data, what)?;
    expect_len(v.len(), 1, what)?;
    Ok(v[0])
}

/// Decodes the simulator's state.
///
/// # Errors
/// The [`Refusal`] naming what is wrong.
pub fn decode_sim_state(
    data: &DoraArray,
    params: &MetadataParameters,
) -> Result<SimState, Refused> {
    let now = Timestamp::from_nanos(one_u64(data, "sim_state (UInt64 × 1)")?);
    let world_from_base = match params.get(keys::WORLD_FROM_BASE) {
        Some(Parameter::ListFloat(v)) if v.len() == 7 => {
            finite(v, "world_from_base")?;
            pose_from(&[v[0], v[1], v[2], v[3], v[4], v[5], v[6]])?
        }
        _ => {
            return Err(Refused::new(
                Refusal::WrongSize,
                "sim_state: world_from_base must be 7 Floats",
            ));
        }
    };
    Ok(SimState {
        now,
        task_success: matches!(params.get(keys::TASK_SUCCESS), Some(Parameter::Bool(true))),
        world_from_base,
        base_collisions: integer(params, keys::COLLISIONS)
            .and_then(|v| u64::try_from(v).ok())
            .unwrap_or(0),
        step: integer(params, keys::STEP)
            .and_then(|v| u64::try_from(v).ok())
            .unwrap_or(0),
    })
}

/// A request to the simulator to step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Advance {
    /// Step the world to this time (it stops within one physics step of it).
    pub deadline: Timestamp,
    /// The request's number: the answer (`sim_state`) echoes it, and a repeated
    /// request is answered again without stepping.
    pub step: u64,
    /// The sequence number ([`command_seq`]) of the last `twist` the mission sent
    /// before it (0: none). dora orders messages within one input, not across inputs,
    /// so the simulator waits for it before it steps.
    pub last_twist: u64,
    /// The same for the last `joint_command`.
    pub last_joint_command: u64,
}

fn int_param(v: u64) -> Parameter {
    Parameter::Integer(i64::try_from(v).unwrap_or(i64::MAX))
}

fn count_param(params: &MetadataParameters, key: &str) -> u64 {
    integer(params, key)
        .and_then(|v| u64::try_from(v).ok())
        .unwrap_or(0)
}

/// Encodes an `advance`: the deadline as the payload (`UInt64`, ns), the step and the
/// last commands' sequence numbers as metadata.
#[must_use]
pub fn encode_advance(advance: &Advance) -> (u64, MetadataParameters) {
    let mut p = MetadataParameters::new();
    p.insert(keys::STEP.into(), int_param(advance.step));
    p.insert(keys::LAST_TWIST.into(), int_param(advance.last_twist));
    p.insert(
        keys::LAST_JOINT_COMMAND.into(),
        int_param(advance.last_joint_command),
    );
    (advance.deadline.as_nanos(), p)
}

/// Decodes an `advance` (a missing number reads as 0).
///
/// # Errors
/// [`Refusal::WrongType`] / [`Refusal::WrongSize`].
pub fn decode_advance(data: &DoraArray, params: &MetadataParameters) -> Result<Advance, Refused> {
    let deadline = one_u64(data, "advance (UInt64 × 1)").map(Timestamp::from_nanos)?;
    Ok(Advance {
        deadline,
        step: count_param(params, keys::STEP),
        last_twist: count_param(params, keys::LAST_TWIST),
        last_joint_command: count_param(params, keys::LAST_JOINT_COMMAND),
    })
}

/// A command's sequence number (`tonav_seq`; 0 when it has none): the mission numbers
/// its commands 1, 2, … across `twist` and `joint_command`.
#[must_use]
pub fn command_seq(params: &MetadataParameters) -> u64 {
    count_param(params, keys::SEQ)
}

/// Numbers a command (see [`command_seq`]).
pub fn set_command_seq(params: &mut MetadataParameters, seq: u64) {
    params.insert(keys::SEQ.into(), int_param(seq));
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use tonav_core::{DepthImage, RgbImage};

    fn pyrealsense_image_params(w: i64, h: i64, encoding: &str) -> MetadataParameters {
        // What dora-pyrealsense's main.py sends: ints arrive as Integer, lists of ints
        // as ListInt (the Python → Rust typing, checked against dora-rs 1.1).
        let mut p = MetadataParameters::new();
        p.insert("encoding".into(), Parameter::String(encoding.into()));
        p.insert("width".into(), Parameter::Integer(w));
        p.insert("height".into(), Parameter::Integer(h));
        p.insert("resolution".into(), Parameter::ListInt(vec![319, 239]));
        p.insert("focal_length".into(), Parameter::ListInt(vec![605, 604]));
        p.insert(
            "timestamp".into(),
            Parameter::Integer(1_766_400_000_123_456_789),
        );
        p
    }

    #[test]
    fn a_hub_realsense_frame_is_taken_as_it_is_sent() {
        let (w, h) = (4, 2);
        let mut bgr = vec![0_u8; 4 * 2 * 3];
        bgr[0] = 10; // B of the first pixel
        bgr[2] = 30; // R
        let image = decode_image(&bgr.into_arrow(), &pyrealsense_image_params(w, h, "bgr8"))
            .expect("image");
        assert_eq!(&image.rgb[..3], &[30, 0, 10]);
        assert_eq!(image.stamp.as_nanos(), 1_766_400_000_123_456_789);
        let i = image.intrinsics.expect("intrinsics");
        assert_eq!(
            (i.fx(), i.fy(), i.cx(), i.cy()),
            (605.0, 604.0, 319.0, 239.0)
        );
        let depth: Vec<u16> = vec![0, 1000, 5000, 1, 2, 3, 4, 5];
        let d = decode_depth(
            &depth.clone().into_arrow(),
            &pyrealsense_image_params(w, h, "mono16"),
        )
        .expect("depth");
        assert_eq!(d.depth_mm, depth);
    }

    #[test]
    fn malformed_frames_are_refused_with_their_reason() {
        let ok = pyrealsense_image_params(4, 2, "rgb8");
        let image = vec![0_u8; 24];
        let reason = |r: Result<ColorFrame, Refused>| r.map(|_| ()).unwrap_err().reason;
        let mut p = ok.clone();
        p.insert("encoding".into(), Parameter::String("jpeg".into()));
        assert_eq!(
            reason(decode_image(&image.clone().into_arrow(), &p)),
            Refusal::WrongEncoding
        );
        assert_eq!(
            reason(decode_image(&vec![0_u8; 23].into_arrow(), &ok)),
            Refusal::WrongSize
        );
        assert_eq!(
            reason(decode_image(&vec![0_u16; 24].into_arrow(), &ok)),
            Refusal::WrongType
        );
        let mut p = ok.clone();
        p.remove("timestamp");
        assert_eq!(
            reason(decode_image(&image.clone().into_arrow(), &p)),
            Refusal::MissingStamp
        );
        let mut p = ok.clone();
        p.insert("timestamp".into(), Parameter::Integer(-1));
        assert_eq!(
            reason(decode_image(&image.clone().into_arrow(), &p)),
            Refusal::MissingStamp
        );
        let mut p = ok;
        p.insert("width".into(), Parameter::Integer(0));
        assert_eq!(
            reason(decode_image(&image.into_arrow(), &p)),
            Refusal::MissingSize
        );
        // Depth in bytes (an 8-bit depth image) is not millimetres.
        let p = pyrealsense_image_params(4, 2, "mono16");
        assert_eq!(
            decode_depth(&vec![0_u8; 8].into_arrow(), &p)
                .unwrap_err()
                .reason,
            Refusal::WrongType
        );
    }

    #[test]
    fn a_sam2_answer_gives_its_first_mask_and_the_capture_stamp() {
        // dora-sam2: Boolean N·H·W, metadata = the boxes' metadata + image_id, width,
        // height, primitive.
        let (w, h) = (3_usize, 2_usize);
        let mut bits = vec![false; 2 * w * h];
        bits[1] = true; // first mask
        bits[w * h] = true; // second mask
        let mut p = MetadataParameters::new();
        p.insert("encoding".into(), Parameter::String("xyxy".into()));
        p.insert("image_id".into(), Parameter::String("image".into()));
        p.insert("width".into(), Parameter::Integer(3));
        p.insert("height".into(), Parameter::Integer(2));
        p.insert("primitive".into(), Parameter::String("masks".into()));
        p.insert("timestamp".into(), Parameter::Integer(42));
        p.insert("tonav_request".into(), Parameter::Integer(7));
        let a = decode_masks(&bits.into_arrow(), &p).expect("masks");
        assert_eq!(a.mask.as_deref(), Some(&[0, 1, 0, 0, 0, 0][..]));
        assert_eq!(a.captured_at.as_nanos(), 42);
        assert_eq!(a.request, Some(7));
        // No box: an empty array is "not found", not an error.
        let a = decode_masks(&Vec::<bool>::new().into_arrow(), &p).expect("empty");
        assert_eq!(a.mask, None);
        // Not a whole number of masks.
        assert_eq!(
            decode_masks(&vec![true; 5].into_arrow(), &p)
                .unwrap_err()
                .reason,
            Refusal::WrongSize
        );
        assert_eq!(
            decode_masks(&vec![1.0_f32; 6].into_arrow(), &p)
                .unwrap_err()
                .reason,
            Refusal::WrongType
        );
    }

    #[test]
    fn refusals_are_counted_per_input_and_reason() {
        let mut c = RefusalCounts::default();
        c.count("image", Refusal::WrongSize);
        c.count("image", Refusal::WrongSize);
        c.count("masks", Refusal::MissingStamp);
        assert_eq!(c.get("image", Refusal::WrongSize), 2);
        assert_eq!(c.get("depth", Refusal::WrongSize), 0);
        assert_eq!(c.total(), 3);
        assert_eq!(
            serde_json::to_string(&c).expect("json"),
            r#"{"image":{"wrong_size":2},"masks":{"missing_stamp":1}}"#
        );
    }

    fn finite_f64() -> impl Strategy<Value = f64> {
        -100.0..100.0_f64
    }

    proptest! {
        #[test]
        fn odometry_and_joint_states_round_trip(
            x in finite_f64(), y in finite_f64(), yaw in -3.1..3.1_f64,
            vx in finite_f64(), wz in finite_f64(), ns in 0..u64::MAX / 2,
            q in proptest::collection::vec(finite_f64(), 18),
        ) {
            let odo = Odometry {
                stamp: Timestamp::from_nanos(ns),
                world_from_base: Pose3::new(
                    tonav_core::nalgebra::Vector3::new(x, y, 0.1),
                    tonav_core::nalgebra::Vector3::new(0.0, 0.0, yaw),
                ),
                twist: BaseTwist { vx_m_s: vx, vy_m_s: 0.0, yaw_rate_rad_s: wz },
            };
            let (v, p) = encode_odometry(&odo);
            let back = decode_odometry(&v.into_arrow(), &p).expect("odometry");
            prop_assert_eq!(back.stamp, odo.stamp);
            prop_assert!((back.world_from_base.translation.vector
                - odo.world_from_base.translation.vector).norm() < 1e-12);
            prop_assert!(back.world_from_base.rotation.angle_to(&odo.world_from_base.rotation) < 1e-9);
            prop_assert_eq!(back.twist, odo.twist);

            let state = JointState {
                stamp: Timestamp::from_nanos(ns),
                position_rad: JointVector::from_column_slice(&q[..6]),
                velocity_rad_s: JointVector::from_column_slice(&q[6..12]),
                effort_nm: JointVector::from_column_slice(&q[12..]),
            };
            let (v, p) = encode_joint_state(&state, ns % 2 == 0);
            prop_assert_eq!(joints_enabled(&p), ns % 2 == 0);
            prop_assert_eq!(decode_joint_state(&v.into_arrow(), &p).expect("state"), state);
        }

        #[test]
        fn joint_commands_round_trip(v in proptest::collection::vec(finite_f64(), 30), ns in 0..u64::MAX / 2) {
            let mut c = [MitCommand { p_des_rad: 0.0, v_des_rad_s: 0.0, kp: 0.0, kd: 0.0, t_ff_nm: 0.0 }; 6];
            for (j, m) in c.iter_mut().enumerate() {
                *m = MitCommand { p_des_rad: v[5*j], v_des_rad_s: v[5*j+1], kp: v[5*j+2], kd: v[5*j+3], t_ff_nm: v[5*j+4] };
            }
            let stamp = Timestamp::from_nanos(ns);
            for cmd in [JointCommand::Mit(c), JointCommand::Position(JointVector::from_column_slice(&v[..6])), JointCommand::Enable, JointCommand::Disable] {
                let (data, p) = encode_joint_command(stamp, &cmd);
                prop_assert_eq!(decode_joint_command(&data.into_arrow(), &p).expect("command"), cmd);
            }
        }

        #[test]
        fn depth_encodes_as_the_hub_node_does(m in proptest::collection::vec(prop_oneof![0.0..8.0_f32, Just(f32::NAN)], 6)) {
            let rgb = vec![7_u8; 18];
            let frame = RgbdFrame {
                stamp: Timestamp::from_nanos(5),
                intrinsics: CameraIntrinsics::new(100.5, 100.5, 1.0, 0.5, 3, 2).expect("intrinsics"),
                color: RgbImage::new(3, 2, &rgb).expect("rgb"),
                depth: DepthImage::from_metres(3, 2, &m).expect("depth"),
            };
            let (mm, p) = encode_depth(&frame);
            let back = decode_depth(&mm.into_arrow(), &p).expect("depth");
            for (i, d) in back.depth_mm.iter().enumerate() {
                match frame.depth.depth_m(i) {
                    Some(x) if x * 1000.0 <= f64::from(MAX_DEPTH_MM) - 0.5 && x * 1000.0 >= 1.0 =>
                        prop_assert!((f64::from(*d) - x * 1000.0).abs() <= 0.5),
                    Some(x) if x * 1000.0 > f64::from(MAX_DEPTH_MM) + 0.5 || x * 1000.0 < 0.5 =>
                        prop_assert_eq!(*d, 0),
                    Some(_) => {}
                    None => prop_assert_eq!(*d, 0),
                }
            }
            let (rgb_out, p) = encode_image(&frame);
            let image = decode_image(&rgb_out.into_arrow(), &p).expect("image");
            prop_assert_eq!(image.intrinsics, Some(frame.intrinsics));
            prop_assert_eq!(image.rgb, rgb);
        }

        #[test]
        fn advances_and_command_numbers_round_trip(deadline in 0..u64::MAX / 2, step in 0..u64::MAX / 2, twist in 0..u64::MAX / 2, joint in 0..u64::MAX / 2) {
            let a = Advance { deadline: Timestamp::from_nanos(deadline), step, last_twist: twist, last_joint_command: joint };
            let (data, p) = encode_advance(&a);
            prop_assert_eq!(decode_advance(&data.into_arrow(), &p).expect("advance"), a);
            let (_, mut p) = encode_twist(Timestamp::from_nanos(deadline), &BaseTwist { vx_m_s: 0.0, vy_m_s: 0.0, yaw_rate_rad_s: 0.0 });
            prop_assert_eq!(command_seq(&p), 0);
            set_command_seq(&mut p, twist);
            prop_assert_eq!(command_seq(&p), twist);
        }

        #[test]
        fn mask_requests_and_answers_round_trip(bits in proptest::collection::vec(any::<bool>(), 12), id in 0..u64::MAX / 2, ns in 0..u64::MAX / 2) {
            let req = MaskRequest {
                query: "the drawer".into(),
                captured_at: Timestamp::from_nanos(ns),
                sent_at: Some(Timestamp::from_nanos(ns / 2)),
                request: Some(id),
                size: (4, 3),
            };
            let (q, p) = encode_mask_request(&req);
            prop_assert_eq!(decode_mask_request(&q.into_arrow(), &p).expect("request"), req);
            let answer = MaskAnswer {
                captured_at: Timestamp::from_nanos(ns),
                request: Some(id),
                size: (4, 3),
                mask: Some(bits.iter().map(|&b| u8::from(b)).collect()),
                latency_s: Some(0.1),
                lost: false,
            };
            let (data, p) = encode_masks(&answer);
            prop_assert_eq!(decode_masks(&data, &p).expect("answer"), answer);
        }
    }
}
