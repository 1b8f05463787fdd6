//! Configuration: the endpoint, sampling parameters (paper defaults), the extra request
//! fields and the retry policy.

use std::time::Duration;

use serde_json::{Map, Value};

use super::error::PpcotError;

/// Sampling parameters of both stages. Defaults are the paper's ("Implementation
/// Details"): temperature 0.5, top-k 20, seed 1234, answer at most 256 tokens, thinking
/// budget 2048 tokens.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SamplingConfig {
    /// Sampling temperature, in `[0, 2]`. Default 0.5. Sent as `temperature`.
    pub temperature: f64,
    /// Top-k sampling; `None` sends nothing. Default `Some(20)`. Sent as `top_k`
    /// (non-standard; not sent in [`ExtraFieldStyle::Standard`]).
    pub top_k: Option<u32>,
    /// Sampling seed; `None` sends nothing. Default `Some(1234)`. Sent as `seed`.
    pub seed: Option<u64>,
    /// Longest answer, tokens, > 0. Default 256. Sent as `max_tokens` (hosted APIs
    /// count the answer only); for [`ExtraFieldStyle::ChatTemplateKwargs`] servers, whose
    /// `max_tokens` also counts the reasoning, `max_tokens` is this plus the thinking
    /// budget.
    pub max_answer_tokens: u32,
    /// Thinking budget, tokens; `None` asks for no thinking. Default `Some(2048)`. How
    /// it is sent depends on the [`ExtraFieldStyle`].
    pub thinking_budget_tokens: Option<u32>,
}

impl Default for SamplingConfig {
    fn default() -> Self {
        SamplingConfig {
            temperature: 0.5,
            top_k: Some(20),
            seed: Some(1234),
            max_answer_tokens: 256,
            thinking_budget_tokens: Some(2048),
        }
    }
}

/// How the non-standard parameters (top-k, thinking) are spelled in the request body.
/// `seed`, `temperature` and `max_tokens` are standard chat-completions fields and are
/// always sent.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ExtraFieldStyle {
    /// Hosted Qwen (DashScope's OpenAI-compatible mode), the paper's model family:
    /// top-level `top_k`, `enable_thinking` and `thinking_budget`.
    #[default]
    DashScope,
    /// Local servers whose chat template takes the thinking switch (vLLM, SGLang,
    /// llama.cpp's server): top-level `top_k`, `chat_template_kwargs: {"enable_thinking"}`
    /// and `thinking_token_budget` (recent vLLM; servers that do not know a field ignore
    /// it). These servers count reasoning tokens in `max_tokens`, so it is sent as the
    /// answer length plus the thinking budget.
    ChatTemplateKwargs,
    /// Standard fields only (no `top_k`, no thinking fields), for strict servers.
    Standard,
}

/// What to send to the model in both stages.
#[derive(Clone, Debug, PartialEq)]
pub struct RequestConfig {
    /// The model name sent as `model` (e.g. the served name of a local vLLM model).
    pub model: String,
    /// Sampling parameters.
    pub sampling: SamplingConfig,
    /// How the non-standard fields are spelled.
    pub extra_style: ExtraFieldStyle,
    /// Ask for a streamed (server-sent events) answer, `stream: true`. Default `true`:
    /// most hosted Qwen thinking models answer only streamed, and every
    /// OpenAI-compatible server streams. The client reads the whole stream (or a plain
    /// JSON answer, whichever the server sends) before parsing, so nothing changes for
    /// the caller.
    pub stream: bool,
    /// Further top-level fields merged into every request body last (they override).
    pub extra_body: Map<String, Value>,
}

impl RequestConfig {
    /// A configuration for `model` with the paper's sampling parameters and DashScope's
    /// field names.
    #[must_use]
    pub fn new(model: impl Into<String>) -> Self {
        RequestConfig {
            model: model.into(),
            sampling: SamplingConfig::default(),
            extra_style: ExtraFieldStyle::default(),
            stream: true,
            extra_body: Map::new(),
        }
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`PpcotError::Config`] naming the first bad field.
    pub fn validate(&self) -> Result<(), PpcotError> {
        if self.model.trim().is_empty() {
            return Err(PpcotError::Config {
                field: "request.model",
                reason: "must not be empty".into(),
            });
        }
        let t = self.sampling.temperature;
        if !(t.is_finite() && (0.0..=2.0).contains(&t)) {
            return Err(PpcotError::Config {
                field: "request.sampling.temperature",
                reason: format!("must be in [0, 2], got {t}"),
            });
        }
        if self.sampling.max_answer_tokens == 0 {
            return Err(PpcotError::Config {
                field: "request.sampling.max_answer_tokens",
                reason: "must be > 0".into(),
            });
        }
        if self.sampling.top_k == Some(0) {
            return Err(PpcotError::Config {
                field: "request.sampling.top_k",
                reason: "must be > 0 (use None to send none)".into(),
            });
        }
        Ok(())
    }
}

/// Retries of one request: on HTTP 429, HTTP 5xx and lost connections; bounded in count
/// and in time. The wait before retry `n` (1-based) is
/// `min(initial_backoff * 2^(n-1), max_backoff)`, or the server's `Retry-After` (in
/// seconds) when that is longer; a retry whose wait would end past `max_elapsed` (from
/// the first attempt) is not made. No jitter: runs stay reproducible.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RetryPolicy {
    /// Most attempts, the first included, ≥ 1. Default 4.
    pub max_attempts: u32,
    /// Wait before the first retry. Default 1 s.
    pub initial_backoff: Duration,
    /// Longest exponential wait. Default 16 s.
    pub max_backoff: Duration,
    /// Time budget of all attempts of one request. Default 300 s.
    pub max_elapsed: Duration,
}

impl Default for RetryPolicy {
    fn default() -> Self {
        RetryPolicy {
            max_attempts: 4,
            initial_backoff: Duration::from_secs(1),
            max_backoff: Duration::from_secs(16),
            max_elapsed: Duration::from_secs(300),
        }
    }
}

impl RetryPolicy {
    /// The wait before retry number `retry` (1 = the first retry), given the server's
    /// `Retry-After`, if any.
    #[must_use]
    pub fn delay(&self, retry: u32, retry_after: Option<Duration>) -> Duration {
        let exp = 2u32.saturating_pow(retry.saturating_sub(1));
        let backoff = self
            .initial_backoff
            .checked_mul(exp)
            .unwrap_or(self.max_backoff)
            .min(self.max_backoff);
        match retry_after {
            Some(ra) => backoff.max(ra),
            None => backoff,
        }
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`PpcotError::Config`] naming the first bad field.
    pub fn validate(&self) -> Result<(), PpcotError> {
        if self.max_attempts == 0 {
            return Err(PpcotError::Config {
                field: "endpoint.retry.max_attempts",
                reason: "must be at least 1".into(),
            });
        }
        Ok(())
    }
}

/// Where and how to reach the chat-completions server.
#[derive(Clone, Debug, PartialEq)]
pub struct EndpointConfig {
    /// Base URL of the OpenAI-compatible API, e.g. `http://127.0.0.1:8000/v1`; requests
    /// go to `{base_url}/chat/completions`.
    pub base_url: String,
    /// Environment variable that holds the API key (sent as `Authorization: Bearer`);
    /// `None`, or a variable that is unset or empty, sends no key (local servers).
    /// Default `Some("OPENAI_API_KEY")`.
    pub api_key_env: Option<String>,
    /// Timeout of one attempt (connect, send, wait, read). Default 120 s, the paper's
    /// per-stage timeout.
    pub request_timeout: Duration,
    /// Retries.
    pub retry: RetryPolicy,
    /// Largest response body read, bytes. Default 4 MiB.
    pub max_response_bytes: u64,
}

impl EndpointConfig {
    /// An endpoint at `base_url` with the defaults.
    #[must_use]
    pub fn new(base_url: impl Into<String>) -> Self {
        EndpointConfig {
            base_url: base_url.into(),
            api_key_env: Some("OPENAI_API_KEY".into()),
            request_timeout: Duration::from_secs(120),
            retry: RetryPolicy::default(),
            max_response_bytes: 4 * 1024 * 1024,
        }
    }

    /// The chat-completions URL.
    #[must_use]
    pub fn chat_url(&self) -> String {
        format!("{}/chat/completions", self.base_url.trim_end_matches('/'))
    }

    /// Checks every field.
    ///
    /// # Errors
    /// [`PpcotError::Config`] naming the first bad field.
    pub fn validate(&self) -> Result<(), PpcotError> {
        let url = self.base_url.trim();
        if !(url.starts_with("http://") || url.starts_with("https://")) {
            return Err(PpcotError::Config {
                field: "endpoint.base_url",
                reason: format!("must start with http:// or https://, got {url:?}"),
            });
        }
        if self.request_timeout.is_zero() {
            return Err(PpcotError::Config {
                field: "endpoint.request_timeout",
                reason: "must be > 0".into(),
            });
        }
        if self.max_response_bytes == 0 {
            return Err(PpcotError::Config {
                field: "endpoint.max_response_bytes",
                reason: "must be > 0".into(),
            });
        }
        self.retry.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_caps_and_honours_retry_after() {
        let p = RetryPolicy {
            max_attempts: 10,
            initial_backoff: Duration::from_millis(100),
            max_backoff: Duration::from_millis(350),
            max_elapsed: Duration::from_secs(10),
        };
        assert_eq!(p.delay(1, None), Duration::from_millis(100));
        assert_eq!(p.delay(2, None), Duration::from_millis(200));
        assert_eq!(p.delay(3, None), Duration::from_millis(350));
        assert_eq!(p.delay(40, None), Duration::from_millis(350));
        assert_eq!(
            p.delay(1, Some(Duration::from_secs(2))),
            Duration::from_secs(2)
        );
        assert_eq!(
            p.delay(2, Some(Duration::from_millis(1))),
            Duration::from_millis(200)
        );
    }

    proptest::proptest! {
        /// Waits never shrink from one retry to the next, never exceed the larger of
        /// the cap and the server's Retry-After, and never undercut Retry-After.
        #[test]
        fn backoff_is_monotone_and_bounded(
            initial_ms in 0u64..10_000,
            cap_ms in 0u64..60_000,
            retry_after_s in proptest::option::of(0u64..120),
            retry in 1u32..100,
        ) {
            let p = RetryPolicy {
                max_attempts: 100,
                initial_backoff: Duration::from_millis(initial_ms),
                max_backoff: Duration::from_millis(cap_ms),
                max_elapsed: Duration::from_secs(600),
            };
            let ra = retry_after_s.map(Duration::from_secs);
            let now = p.delay(retry, ra);
            proptest::prop_assert!(p.delay(retry + 1, ra) >= now);
            proptest::prop_assert!(now <= p.max_backoff.max(ra.unwrap_or_default()));
            if let Some(ra) = ra {
                proptest::prop_assert!(now >= ra);
            }
        }
    }

    #[test]
    fn validation_names_the_field() {
        let mut r = RequestConfig::new("m");
        r.sampling.temperature = f64::NAN;
        assert!(matches!(
            r.validate(),
            Err(PpcotError::Config {
                field: "request.sampling.temperature",
                ..
            })
        ));
        let e = EndpointConfig::new("ftp://x");
        assert!(matches!(
            e.validate(),
            Err(PpcotError::Config {
                field: "endpoint.base_url",
                ..
            })
        ));
        assert!(
            EndpointConfig::new("http://127.0.0.1:1/v1")
                .validate()
                .is_ok()
        );
        assert_eq!(
            EndpointConfig::new("http://h/v1/").chat_url(),
            "http://h/v1/chat/completions"
        );
    }
}
