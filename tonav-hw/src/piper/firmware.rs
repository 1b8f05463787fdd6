//! The firmware version string (0x4AF) and the codec it selects.

use super::codec::MitCodec;

/// An arm firmware version `S-V<major>.<minor>-<patch>`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct FirmwareVersion {
    /// Major number.
    pub major: u16,
    /// Minor number.
    pub minor: u16,
    /// Patch number.
    pub patch: u16,
}

/// The firmware bands that change the MIT protocol (from AgileX's pyAgxArm docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum FirmwareBand {
    /// Up to S-V1.8-2: legacy MIT frame; the host pre-scales torque by `b * c`.
    UpTo1_8_2,
    /// S-V1.8-3 to S-V1.8-7: legacy MIT frame; the host pre-scales torque by `c`.
    V1_8_3To1_8_7,
    /// S-V1.8-8 and later: 12-bit torque, no checksum, MIT move mode 0x06.
    From1_8_8,
}

impl FirmwareVersion {
    /// A version from its numbers.
    #[must_use]
    pub const fn new(major: u16, minor: u16, patch: u16) -> Self {
        Self {
            major,
            minor,
            patch,
        }
    }

    /// Finds `S-V<digits>.<digits>-<digits>` in the concatenated 0x4AF chunks.
    ///
    /// Unlike the SDK, which keeps exactly 8 bytes after `S-V` (so `S-V1.8-10` would
    /// read as `S-V1.8-1`), every digit of the patch number is read.
    ///
    /// ```
    /// use tonav_hw::piper::FirmwareVersion;
    /// assert_eq!(FirmwareVersion::parse(b"xxS-V1.8-8abc"), Some(FirmwareVersion::new(1, 8, 8)));
    /// assert_eq!(FirmwareVersion::parse(b"S-V1.8-10"), Some(FirmwareVersion::new(1, 8, 10)));
    /// assert_eq!(FirmwareVersion::parse(b"no version"), None);
    /// ```
    #[must_use]
    pub fn parse(bytes: &[u8]) -> Option<Self> {
        Self::parse_inner(bytes).map(|(v, _)| v)
    }

    /// The version and whether it is complete: a byte follows its patch number (so no
    /// digit can follow), or the [`FIRMWARE_FIELD_LEN`]-byte field from `S-V` is in.
    fn parse_inner(bytes: &[u8]) -> Option<(Self, bool)> {
        let field = bytes.windows(3).position(|w| w == b"S-V")?;
        let start = field + 3;
        let mut rest = &bytes[start..];
        let mut number = |sep: Option<u8>| -> Option<u16> {
            let n = rest.iter().take_while(|b| b.is_ascii_digit()).count();
            if n == 0 || n > 4 {
                return None;
            }
            let mut v: u16 = 0;
            for b in &rest[..n] {
                v = v * 10 + u16::from(b - b'0');
            }
            rest = &rest[n..];
            if let Some(s) = sep {
                if rest.first() != Some(&s) {
                    return None;
                }
                rest = &rest[1..];
            }
            Some(v)
        };
        let major = number(Some(b'.'))?;
        let minor = number(Some(b'-'))?;
        let patch = number(None)?;
        // Complete once a byte follows the patch digits, or once the 8-byte field that
        // starts at `S-V` is in: piper_sdk's `GetPiperFirmwareVersion` returns exactly
        // those 8 bytes, and a reply may end with them (`S-V1.6-3` in one frame).
        let end = bytes.len() - rest.len();
        let complete = !rest.is_empty() || end - field >= FIRMWARE_FIELD_LEN;
        Some((Self::new(major, minor, patch), complete))
    }

    /// The protocol band of this version.
    #[must_use]
    pub fn band(&self) -> FirmwareBand {
        if *self >= Self::new(1, 8, 8) {
            FirmwareBand::From1_8_8
        } else if *self >= Self::new(1, 8, 3) {
            FirmwareBand::V1_8_3To1_8_7
        } else {
            FirmwareBand::UpTo1_8_2
        }
    }
}

impl core::fmt::Display for FirmwareVersion {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "S-V{}.{}-{}", self.major, self.minor, self.patch)
    }
}

impl FirmwareBand {
    /// The MIT frame layout of this band.
    #[must_use]
    pub const fn mit_codec(self) -> MitCodec {
        match self {
            Self::From1_8_8 => MitCodec::V188,
            _ => MitCodec::Legacy,
        }
    }
}

/// How physical feed-forward torque (N·m) becomes the wire value: `wire = t / divisor[j]`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct TorqueScaling {
    /// Per-joint divisor (finite, > 0).
    pub divisor: [f64; 6],
}

/// The Piper's SDK-side torque coefficient `c` of joints 4 to 6 (pyAgxArm docs, ≈ 0.813252).
pub const PIPER_TORQUE_C_J456: f64 = 0.813_252;
/// The master-controller coefficient `b` of joints 1 to 3 on firmware up to S-V1.8-2.
pub const PIPER_TORQUE_B_J123: f64 = 4.0;

impl TorqueScaling {
    /// No scaling: the wire carries the value as given (exactly what `piper_sdk` 0.6.2 does).
    pub const IDENTITY: Self = Self { divisor: [1.0; 6] };

    /// The pre-scaling AgileX's pyAgxArm documents for a firmware band (Piper model):
    /// `b * c` up to S-V1.8-2 (`b = 4` on J1 to J3, `c` ≈ 0.813252 on J4 to J6), `c` only
    /// from S-V1.8-3 on. Not verified on hardware by this crate.
    #[must_use]
    pub const fn piper(band: FirmwareBand) -> Self {
        let c = PIPER_TORQUE_C_J456;
        match band {
            FirmwareBand::UpTo1_8_2 => Self {
                divisor: [
                    PIPER_TORQUE_B_J123,
                    PIPER_TORQUE_B_J123,
                    PIPER_TORQUE_B_J123,
                    c,
                    c,
                    c,
                ],
            },
            _ => Self {
                divisor: [1.0, 1.0, 1.0, c, c, c],
            },
        }
    }

    /// `true` if every divisor is finite and positive.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.divisor.iter().all(|d| d.is_finite() && *d > 0.0)
    }
}

/// Length of the firmware version field that starts at `S-V`, bytes (piper_sdk reads
/// this many).
pub const FIRMWARE_FIELD_LEN: usize = 8;

/// Collects 0x4AF chunks (up to 64 bytes, no allocation) until a version parses.
#[derive(Clone, Debug)]
pub struct FirmwareAssembler {
    buf: [u8; 64],
    len: usize,
}

impl Default for FirmwareAssembler {
    fn default() -> Self {
        Self {
            buf: [0; 64],
            len: 0,
        }
    }
}

impl FirmwareAssembler {
    /// Appends a chunk (bytes beyond 64 in total are dropped) and returns the version
    /// once the bytes so far contain a complete one: its patch number followed by
    /// another byte (a later chunk cannot extend it), or the whole
    /// [`FIRMWARE_FIELD_LEN`]-byte field from `S-V` received, the bytes piper_sdk reads
    /// (so a reply that ends with the version, e.g. `S-V1.6-3` in one 8-byte frame,
    /// completes; a two-digit patch split exactly at the field's end is read as the SDK
    /// reads it).
    ///
    /// ```
    /// use tonav_hw::piper::{FirmwareAssembler, FirmwareVersion};
    /// let mut asm = FirmwareAssembler::default();
    /// assert_eq!(asm.push(b"S-V1.6-3"), Some(FirmwareVersion::new(1, 6, 3)));
    /// ```
    pub fn push(&mut self, chunk: &[u8]) -> Option<FirmwareVersion> {
        let n = chunk.len().min(self.buf.len() - self.len);
        self.buf[self.len..self.len + n].copy_from_slice(&chunk[..n]);
        self.len += n;
        match FirmwareVersion::parse_inner(&self.buf[..self.len]) {
            Some((v, true)) => Some(v),
            _ => None,
        }
    }

    /// The version parsed from the bytes so far, complete or not.
    #[must_use]
    pub fn version(&self) -> Option<FirmwareVersion> {
        FirmwareVersion::parse(&self.buf[..self.len])
    }

    /// Forgets everything collected.
    pub fn clear(&mut self) {
        self.len = 0;
    }
}
