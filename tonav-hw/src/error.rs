//! Error kinds shared by every hardware implementation (the embedded-hal pattern).
//!
//! Each driver has its own error type carrying whatever detail it has (a CAN id, a
//! raw status byte, an OS error). Generic code cannot match on all of those, so every
//! error type also implements [`Error`], whose [`Error::kind`] maps it onto the small,
//! shared [`ErrorKind`]. A pipeline reacts to the kind (retry on
//! [`ErrorKind::Timeout`], safe-stop on [`ErrorKind::Disconnected`]) without knowing
//! which driver it runs on.

/// What went wrong, coarsely, in terms generic code can act on.
///
/// New kinds may be added in minor releases; match with a wildcard arm.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The device did not answer in time (a frame, a reply, an enable acknowledgement).
    Timeout,
    /// The transport failed: a bus error, a full transmit queue, a malformed frame.
    Bus,
    /// The device reports a fault of its own (over-temperature, driver error, e-stop).
    Fault,
    /// A command needs the device to be enabled first.
    NotEnabled,
    /// A command value lies outside what the device or its wire format accepts, or is
    /// not finite.
    LimitExceeded,
    /// The device stopped talking (no feedback within the watchdog period) or the
    /// transport was closed.
    Disconnected,
    /// The device cannot do this at all (a base without lateral motion asked to strafe, a
    /// camera without depth): not a fault, and retrying will not help.
    Unsupported,
    /// Anything else; see the implementation's own error for details.
    Other,
}

impl ErrorKind {
    /// A short lowercase description of the kind.
    #[must_use]
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::Timeout => "timeout",
            Self::Bus => "bus error",
            Self::Fault => "device fault",
            Self::NotEnabled => "device not enabled",
            Self::LimitExceeded => "value out of limits",
            Self::Disconnected => "device disconnected",
            Self::Unsupported => "not supported by the device",
            Self::Other => "other error",
        }
    }
}

impl core::fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// An implementation's error type: `Debug` for logs, `Display` for the message a person
/// reads (what failed, in words), and its [`ErrorKind`] for generic code.
pub trait Error: core::fmt::Debug + core::fmt::Display {
    /// The coarse kind of this error.
    fn kind(&self) -> ErrorKind;
}

impl Error for ErrorKind {
    fn kind(&self) -> ErrorKind {
        *self
    }
}

/// For devices that cannot fail (a perfect simulator).
impl Error for core::convert::Infallible {
    fn kind(&self) -> ErrorKind {
        match *self {}
    }
}

/// Names the error type of a device; every device trait builds on it.
pub trait ErrorType {
    /// The device's error type.
    type Error: Error;
}

impl<T: ErrorType + ?Sized> ErrorType for &mut T {
    type Error = T::Error;
}
