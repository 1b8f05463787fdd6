//! Record / replay: every exchange written to disk, keyed by request hash, so a run is
//! reproducible without a model.
//!
//! A record is `<dir>/<hash as 16 hex digits>.json`:
//! `{"format": "tonav-ppcot-record/1", "hash": "…", "stage": "perception",
//! "request": <the request body>, "reply": {"content", "reasoning", "finish_reason"}}`.
//! The request body never holds the API key (that travels only in the HTTP header),
//! and the HTTP client redacts the key from server text before it becomes a reply.

use std::path::{Path, PathBuf};

use serde_json::{Value, json};

use super::backend::{ChatBackend, ChatReply};
use super::error::PpcotError;
use super::request::ChatRequest;

/// The `format` tag of record files.
pub const RECORD_FORMAT: &str = "tonav-ppcot-record/1";

/// The record file of `request` in `dir`.
#[must_use]
pub fn record_path(dir: &Path, request: &ChatRequest) -> PathBuf {
    dir.join(format!("{:016x}.json", request.hash()))
}

/// A backend that passes requests to `inner` and writes each successful exchange to
/// its record directory.
#[derive(Debug)]
pub struct Recorder<B> {
    inner: B,
    dir: PathBuf,
}

impl<B> Recorder<B> {
    /// Records into `dir` (created if missing).
    ///
    /// # Errors
    /// [`PpcotError::Io`] if the directory cannot be created.
    pub fn new(inner: B, dir: impl Into<PathBuf>) -> Result<Self, PpcotError> {
        let dir = dir.into();
        std::fs::create_dir_all(&dir).map_err(|source| PpcotError::Io {
            path: dir.clone(),
            source,
        })?;
        Ok(Recorder { inner, dir })
    }

    /// The wrapped backend.
    pub fn into_inner(self) -> B {
        self.inner
    }
}

impl<B: ChatBackend> ChatBackend for Recorder<B> {
    fn complete(&self, request: &ChatRequest) -> Result<ChatReply, PpcotError> {
        let reply = self.inner.complete(request)?;
        let record = json!({
            "format": RECORD_FORMAT,
            "hash": format!("{:016x}", request.hash()),
            "stage": request.stage.as_str(),
            "request": request.body,
            "reply": {
                "content": reply.content,
                "reasoning": reply.reasoning,
                "finish_reason": reply.finish_reason,
            },
        });
        let path = record_path(&self.dir, request);
        let tmp = path.with_extension("json.tmp");
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| PpcotError::Io { path, source }
        };
        let text = serde_json::to_vec_pretty(&record).unwrap_or_default();
        std::fs::write(&tmp, text).map_err(io(&tmp))?;
        std::fs::rename(&tmp, &path).map_err(io(&path))?;
        Ok(reply)
    }
}

/// A backend that answers from a record directory; a request with no record is
/// [`PpcotError::ReplayMissing`].
#[derive(Clone, Debug)]
pub struct Replay {
    dir: PathBuf,
}

impl Replay {
    /// Replays from `dir`.
    #[must_use]
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Replay { dir: dir.into() }
    }
}

impl ChatBackend for Replay {
    fn complete(&self, request: &ChatRequest) -> Result<ChatReply, PpcotError> {
        let path = record_path(&self.dir, request);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(PpcotError::ReplayMissing {
                    hash: request.hash(),
                    dir: self.dir.clone(),
                });
            }
            Err(source) => return Err(PpcotError::Io { path, source }),
        };
        let bad = |reason: &str| PpcotError::BadRecord {
            path: path.clone(),
            reason: reason.to_string(),
        };
        let record: Value = serde_json::from_str(&text).map_err(|e| bad(&e.to_string()))?;
        if record.get("format").and_then(Value::as_str) != Some(RECORD_FORMAT) {
            return Err(bad("unknown format"));
        }
        if record.get("request") != Some(&request.body) {
            return Err(bad(
                "recorded request differs from this request (hash collision?)",
            ));
        }
        let reply = record.get("reply").ok_or_else(|| bad("no reply"))?;
        let text_field = |k: &str| reply.get(k).and_then(Value::as_str).map(str::to_string);
        Ok(ChatReply {
            content: text_field("content").ok_or_else(|| bad("no reply.content"))?,
            reasoning: text_field("reasoning"),
            finish_reason: text_field("finish_reason"),
            retries: Vec::new(),
        })
    }
}
