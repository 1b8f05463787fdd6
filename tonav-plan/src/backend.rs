//! What a planner talks to: a [`ChatBackend`], and the reply it gets.

use std::time::Duration;

use serde_json::Value;

use super::error::PpcotError;
use super::request::ChatRequest;

/// Why a request was retried.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum RetryCause {
    /// The server answered with this status (429 or 5xx).
    Status(u16),
    /// The connection was reset or closed before a full answer.
    ConnectionLost,
}

/// One retry that a request needed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RetryRecord {
    /// The attempt that failed (1-based).
    pub attempt: u32,
    /// Why it failed.
    pub cause: RetryCause,
    /// How long the client waited before the next attempt.
    pub wait: Duration,
}

/// The model's answer to one request.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct ChatReply {
    /// The answer text (`choices[0].message.content`; text parts joined).
    pub content: String,
    /// Separate reasoning text, when the server returns it (`reasoning_content` or
    /// `reasoning`). Never parsed as the answer.
    pub reasoning: Option<String>,
    /// `choices[0].finish_reason` (`"length"` means the answer was cut off).
    pub finish_reason: Option<String>,
    /// The retries this reply needed (empty for a replayed or first-try reply).
    pub retries: Vec<RetryRecord>,
}

impl ChatReply {
    /// Reads a chat-completions response body.
    ///
    /// # Errors
    /// [`PpcotError::MalformedResponse`] if it is not JSON or has no
    /// `choices[0].message`.
    pub fn from_response_body(body: &str) -> Result<Self, PpcotError> {
        let malformed = |reason: &str| PpcotError::MalformedResponse {
            reason: reason.to_string(),
        };
        let value: Value =
            serde_json::from_str(body).map_err(|e| malformed(&format!("not JSON ({e})")))?;
        let choice = value
            .get("choices")
            .and_then(Value::as_array)
            .and_then(|c| c.first())
            .ok_or_else(|| malformed("no choices[0]"))?;
        let message = choice
            .get("message")
            .and_then(Value::as_object)
            .ok_or_else(|| malformed("no choices[0].message"))?;
        let content = match message.get("content") {
            None | Some(Value::Null) => String::new(),
            Some(Value::String(s)) => s.clone(),
            // Content parts: [{"type": "text", "text": "..."}].
            Some(Value::Array(parts)) => parts
                .iter()
                .filter_map(|p| p.get("text").and_then(Value::as_str))
                .collect::<Vec<_>>()
                .join(""),
            Some(_) => return Err(malformed("choices[0].message.content is not text")),
        };
        let reasoning = ["reasoning_content", "reasoning"]
            .iter()
            .find_map(|k| message.get(*k).and_then(Value::as_str))
            .map(str::to_string);
        let finish_reason = choice
            .get("finish_reason")
            .and_then(Value::as_str)
            .map(str::to_string);
        Ok(ChatReply {
            content,
            reasoning,
            finish_reason,
            retries: Vec::new(),
        })
    }
}

impl ChatReply {
    /// Reads a streamed chat-completions response (server-sent events: `data: {chunk}`
    /// lines, ending with `data: [DONE]`): the `choices[0].delta` `content` and
    /// `reasoning_content` / `reasoning` pieces are concatenated.
    ///
    /// # Errors
    /// [`PpcotError::MalformedResponse`] if a data line is not JSON or no chunk has
    /// `choices`.
    pub fn from_event_stream(body: &str) -> Result<Self, PpcotError> {
        let mut reply = ChatReply::default();
        let mut reasoning = String::new();
        let mut chunks = 0usize;
        for line in body.lines() {
            let Some(data) = line.strip_prefix("data:") else {
                continue;
            };
            let data = data.trim();
            if data == "[DONE]" {
                break;
            }
            let chunk: Value =
                serde_json::from_str(data).map_err(|e| PpcotError::MalformedResponse {
                    reason: format!("event-stream chunk is not JSON ({e})"),
                })?;
            // Servers report failures after the headers as an error chunk.
            if let Some(error) = chunk.get("error") {
                let message = error
                    .get("message")
                    .and_then(Value::as_str)
                    .map_or_else(|| error.to_string(), str::to_string);
                return Err(PpcotError::MalformedResponse {
                    reason: format!(
                        "server error inside the event stream: {}",
                        super::error::shorten(&message, 300)
                    ),
                });
            }
            let Some(choice) = chunk
                .get("choices")
                .and_then(Value::as_array)
                .and_then(|c| c.first())
            else {
                continue;
            };
            chunks += 1;
            if let Some(delta) = choice.get("delta") {
                if let Some(c) = delta.get("content").and_then(Value::as_str) {
                    reply.content.push_str(c);
                }
                if let Some(r) = ["reasoning_content", "reasoning"]
                    .iter()
                    .find_map(|k| delta.get(*k).and_then(Value::as_str))
                {
                    reasoning.push_str(r);
                }
            }
            if let Some(f) = choice.get("finish_reason").and_then(Value::as_str) {
                reply.finish_reason = Some(f.to_string());
            }
        }
        if chunks == 0 {
            return Err(PpcotError::MalformedResponse {
                reason: "event stream without choices".into(),
            });
        }
        if !reasoning.is_empty() {
            reply.reasoning = Some(reasoning);
        }
        Ok(reply)
    }
}

/// Something that answers chat-completions requests: the HTTP client, a recorder
/// wrapped around another backend, or a replay of recorded exchanges.
pub trait ChatBackend {
    /// Sends one request and returns the model's reply.
    ///
    /// # Errors
    /// Whatever the backend can fail with (transport, status, replay misses).
    fn complete(&self, request: &ChatRequest) -> Result<ChatReply, PpcotError>;
}

impl<B: ChatBackend + ?Sized> ChatBackend for &B {
    fn complete(&self, request: &ChatRequest) -> Result<ChatReply, PpcotError> {
        (**self).complete(request)
    }
}

impl<B: ChatBackend + ?Sized> ChatBackend for Box<B> {
    fn complete(&self, request: &ChatRequest) -> Result<ChatReply, PpcotError> {
        (**self).complete(request)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_content_reasoning_and_parts() {
        let r = ChatReply::from_response_body(
            r#"{"choices":[{"message":{"content":[{"type":"text","text":"a"},{"type":"text","text":"b"}],
            "reasoning_content":"hmm"},"finish_reason":"stop"}]}"#,
        )
        .unwrap();
        assert_eq!(r.content, "ab");
        assert_eq!(r.reasoning.as_deref(), Some("hmm"));
        assert_eq!(r.finish_reason.as_deref(), Some("stop"));
        assert!(matches!(
            ChatReply::from_response_body("<html>"),
            Err(PpcotError::MalformedResponse { .. })
        ));
        assert!(matches!(
            ChatReply::from_response_body(r#"{"choices": []}"#),
            Err(PpcotError::MalformedResponse { .. })
        ));
    }

    #[test]
    fn reads_an_event_stream() {
        let body = "data: {\"choices\":[{\"delta\":{\"reasoning_content\":\"hm\"}}]}\n\n\
                    data: {\"choices\":[{\"delta\":{\"content\":\"{\\\"a\\\"\"}}]}\n\n\
                    : keep-alive\n\
                    data: {\"choices\":[{\"delta\":{\"content\":\": 1}\"},\"finish_reason\":\"stop\"}]}\n\n\
                    data: {\"choices\":[],\"usage\":{}}\n\n\
                    data: [DONE]\n\n";
        let r = ChatReply::from_event_stream(body).unwrap();
        assert_eq!(r.content, "{\"a\": 1}");
        assert_eq!(r.reasoning.as_deref(), Some("hm"));
        assert_eq!(r.finish_reason.as_deref(), Some("stop"));
        assert!(ChatReply::from_event_stream("data: nope\n").is_err());
        let err =
            ChatReply::from_event_stream("data: {\"error\": {\"message\": \"overloaded\"}}\n")
                .unwrap_err();
        assert!(err.to_string().contains("overloaded"));
        assert!(ChatReply::from_event_stream("").is_err());
    }
}
