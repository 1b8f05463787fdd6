//! The error types of PP-CoT: one for a whole planning call ([`PpcotError`]), one for a
//! model answer that cannot be used ([`AnswerError`]) and one for a plan that breaks a
//! rule ([`PlanError`]).

use std::path::PathBuf;
use std::time::Duration;

/// Which of the two model calls an error or a request belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Stage {
    /// Stage 1, task-conditioned scene perception: `P = f(I, T; p_per)`.
    Perception,
    /// Stage 2, perception-guided route planning: `Y = f(I, T, P; p_plan)`.
    Planning,
}

impl Stage {
    /// The stage's lower-case name (`"perception"`, `"planning"`), as used in records.
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            Stage::Perception => "perception",
            Stage::Planning => "planning",
        }
    }
}

impl core::fmt::Display for Stage {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// What went wrong at the transport level (below HTTP status codes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum TransportKind {
    /// The connection was reset, aborted or closed before a full answer (retried).
    ConnectionLost,
    /// No connection could be made (refused, no route, unknown host; not retried).
    Connect,
    /// TLS failed (not retried).
    Tls,
    /// The server spoke broken HTTP, or the answer exceeded the size limit (not retried).
    Protocol,
    /// Any other I/O error (not retried).
    Other,
}

impl core::fmt::Display for TransportKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            TransportKind::ConnectionLost => "connection lost",
            TransportKind::Connect => "cannot connect",
            TransportKind::Tls => "TLS failure",
            TransportKind::Protocol => "protocol error",
            TransportKind::Other => "I/O error",
        })
    }
}

/// Everything a PP-CoT planning call can fail with.
///
/// No variant ever holds the API key: server text that is quoted in an error has the
/// key replaced by `[redacted]` first.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PpcotError {
    /// A configuration value is out of its documented range.
    #[error("invalid configuration: {field}: {reason}")]
    Config {
        /// The field, e.g. `"sampling.temperature"`.
        field: &'static str,
        /// Why it was rejected, with the value.
        reason: String,
    },
    /// An input of the planning call (instruction, image) is unusable.
    #[error("invalid input: {what}: {reason}")]
    Input {
        /// Which input.
        what: &'static str,
        /// Why.
        reason: String,
    },
    /// The request did not get through (after `attempts` tries).
    #[error("request to {url} failed after {attempts} attempt(s): {kind}: {detail}")]
    Transport {
        /// The chat-completions URL.
        url: String,
        /// The class of failure.
        kind: TransportKind,
        /// The transport's own message.
        detail: String,
        /// How many attempts were made.
        attempts: u32,
    },
    /// An attempt ran past its timeout (timeouts are not retried: the stage budget is
    /// spent).
    #[error("request to {url} timed out after {timeout:?} (attempt {attempts})")]
    Timeout {
        /// The chat-completions URL.
        url: String,
        /// The per-attempt timeout that expired.
        timeout: Duration,
        /// How many attempts were made, the timed-out one included.
        attempts: u32,
    },
    /// The server answered with an HTTP error status (the last one, after retries).
    #[error("server answered HTTP {status} after {attempts} attempt(s): {body}")]
    Status {
        /// The HTTP status code.
        status: u16,
        /// The start of the answer body, key redacted.
        body: String,
        /// How many attempts were made.
        attempts: u32,
    },
    /// The HTTP answer is not a chat-completions response.
    #[error("malformed chat-completions response: {reason}")]
    MalformedResponse {
        /// What was missing or wrong.
        reason: String,
    },
    /// The model's answer of one stage cannot be used; nothing is executed from it.
    #[error("the model's {stage} answer is unusable: {source}")]
    Answer {
        /// The stage whose answer failed.
        stage: Stage,
        /// Why.
        #[source]
        source: AnswerError,
    },
    /// Replay mode found no recorded exchange for a request.
    #[error("no recorded exchange for request {hash:016x} in {dir}")]
    ReplayMissing {
        /// The request hash (FNV-1a 64 of the request body).
        hash: u64,
        /// The record directory.
        dir: PathBuf,
    },
    /// A record file is not what the recorder writes.
    #[error("record {path} is malformed: {reason}")]
    BadRecord {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        reason: String,
    },
    /// Reading or writing a file (image, record, plan file) failed.
    #[error("I/O on {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        #[source]
        source: std::io::Error,
    },
}

/// Why a model answer (or a plan file) could not be turned into a perception or a plan.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum AnswerError {
    /// The answer is longer than the parser accepts.
    #[error("answer is {len} bytes long, the limit is {max}")]
    TooLong {
        /// Length in bytes.
        len: usize,
        /// The limit.
        max: usize,
    },
    /// No JSON object (or array) could be found in the answer.
    #[error("no JSON found in the answer")]
    NoJson,
    /// No complete JSON in an answer the server cut off at the token limit
    /// (`finish_reason: "length"`): raise `max_answer_tokens` or ask for less.
    #[error("the answer was cut off at the token limit before its JSON was complete")]
    Truncated,
    /// The JSON does not have the documented shape.
    #[error("at {path}: expected {expected}")]
    Schema {
        /// Where, e.g. `steps[2].metres`.
        path: String,
        /// What was expected there.
        expected: &'static str,
    },
    /// The perception violates a limit (too many landmarks, a bad name, a position
    /// outside the image).
    #[error("invalid perception: {reason}")]
    InvalidPerception {
        /// What was wrong, with the value.
        reason: String,
    },
    /// The plan breaks a rule.
    #[error(transparent)]
    Plan(#[from] PlanError),
}

/// A plan that breaks one of the [`PlanLimits`](super::PlanLimits) rules; says which step
/// (zero-based) and why.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlanError {
    /// The plan has no step.
    #[error("the plan has no step")]
    Empty,
    /// More steps than allowed.
    #[error("the plan has {count} steps, at most {max} are allowed")]
    TooManySteps {
        /// Number of steps in the answer.
        count: usize,
        /// The limit.
        max: usize,
    },
    /// A step whose action is not one of the five known ones.
    #[error("step {index}: unknown action {action:?}")]
    UnknownAction {
        /// Zero-based step index.
        index: usize,
        /// The action as given (shortened).
        action: String,
    },
    /// A step that misses a field it needs.
    #[error("step {index}: missing {field}")]
    MissingField {
        /// Zero-based step index.
        index: usize,
        /// The field.
        field: &'static str,
    },
    /// A number that is NaN or infinite.
    #[error("step {index}: {field} is not finite")]
    NotFinite {
        /// Zero-based step index.
        index: usize,
        /// The field.
        field: &'static str,
    },
    /// A number outside its allowed range.
    #[error("step {index}: {field} = {value} is outside [{min}, {max}]")]
    OutOfBounds {
        /// Zero-based step index.
        index: usize,
        /// The field (`"metres"`, `"radians"`, `"bearing_rad"`).
        field: &'static str,
        /// The value (in SI units).
        value: f64,
        /// Lower bound.
        min: f64,
        /// Upper bound.
        max: f64,
    },
    /// The forward steps add up to more than allowed.
    #[error("step {index}: total forward distance {total_m} m exceeds {max_m} m")]
    TotalDistance {
        /// The step at which the limit was passed.
        index: usize,
        /// Running total, m.
        total_m: f64,
        /// The limit, m.
        max_m: f64,
    },
    /// A landmark that the perception stage did not report.
    #[error("step {index}: unknown landmark {name:?}")]
    UnknownLandmark {
        /// Zero-based step index.
        index: usize,
        /// The name as given (shortened).
        name: String,
    },
    /// An approach to something other than the task target.
    #[error("step {index}: approach target {name:?} is not the task target {expected:?}")]
    WrongTarget {
        /// Zero-based step index.
        index: usize,
        /// The name as given (shortened).
        name: String,
        /// The perceived task target.
        expected: String,
    },
    /// A step after the plan's end (`Stop`, or `Approach` other than before a final
    /// `Stop`).
    #[error("step {index}: comes after the end of the plan")]
    StepAfterEnd {
        /// Zero-based step index.
        index: usize,
    },
    /// The plan does not end in `Approach` or `Stop`.
    #[error("the plan must end with approach or stop (last step is {index})")]
    Unterminated {
        /// Index of the last step.
        index: usize,
    },
}

/// Shortens untrusted text quoted in an error to at most `max` characters.
pub(crate) fn shorten(text: &str, max: usize) -> String {
    let mut out: String = text.chars().take(max).collect();
    if text.chars().nth(max).is_some() {
        out.push('…');
    }
    out
}
