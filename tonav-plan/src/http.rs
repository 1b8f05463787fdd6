//! The blocking HTTP client for OpenAI-compatible chat-completions servers.

use std::sync::Arc;
use std::time::{Duration, Instant};

use super::backend::{ChatBackend, ChatReply, RetryCause, RetryRecord};
use super::config::EndpointConfig;
use super::error::{PpcotError, TransportKind, shorten};
use super::request::ChatRequest;
use super::secret::ApiKey;

/// How much of an error body is quoted in [`PpcotError::Status`], characters.
const ERROR_BODY_CHARS: usize = 300;

/// A [`ChatBackend`] that POSTs to `{base_url}/chat/completions` over HTTP(S) with
/// ureq (blocking; no async runtime), retrying per the [`RetryPolicy`](super::RetryPolicy).
///
/// TLS is rustls with the ring provider and the Mozilla roots (webpki-roots). A proxy
/// from the environment (`HTTPS_PROXY`, `ALL_PROXY`, honouring `NO_PROXY`) is used,
/// except for loopback base URLs. Its `Debug` never shows the key.
pub struct HttpBackend {
    config: EndpointConfig,
    url: String,
    api_key: Option<ApiKey>,
    agent: ureq::Agent,
}

impl core::fmt::Debug for HttpBackend {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("HttpBackend")
            .field("url", &self.url)
            .field("api_key", &self.api_key)
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl HttpBackend {
    /// A client for `config`, with the API key read from `config.api_key_env`.
    ///
    /// # Errors
    /// [`PpcotError::Config`] for an invalid configuration or key.
    pub fn new(config: EndpointConfig) -> Result<Self, PpcotError> {
        let key = match &config.api_key_env {
            Some(var) => ApiKey::from_env(var)?,
            None => None,
        };
        Self::with_api_key(config, key)
    }

    /// A client for `config` with an explicit key (`None`: send no key).
    ///
    /// # Errors
    /// [`PpcotError::Config`] for an invalid configuration.
    pub fn with_api_key(
        config: EndpointConfig,
        api_key: Option<ApiKey>,
    ) -> Result<Self, PpcotError> {
        config.validate()?;
        let url = config.chat_url();
        let proxy = if is_loopback(&config.base_url) {
            None
        } else {
            ureq::Proxy::try_from_env()
        };
        // ring rather than aws-lc-rs keeps the build to a plain C compiler; rustls marks
        // it deprecated only because it lacks post-quantum key exchange (X25519 / P-256
        // are still used).
        #[allow(deprecated)]
        let provider = Arc::new(rustls::crypto::ring::default_provider());
        let tls = ureq::tls::TlsConfig::builder()
            .provider(ureq::tls::TlsProvider::Rustls)
            .root_certs(ureq::tls::RootCerts::WebPki)
            .unversioned_rustls_crypto_provider(provider)
            .build();
        let agent = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .timeout_global(Some(config.request_timeout))
            .max_redirects(0)
            .user_agent(concat!("tonav-policy/", env!("CARGO_PKG_VERSION")))
            .proxy(proxy)
            .tls_config(tls)
            .build()
            .new_agent();
        Ok(HttpBackend {
            config,
            url,
            api_key,
            agent,
        })
    }

    /// The chat-completions URL requests go to.
    #[must_use]
    pub fn url(&self) -> &str {
        &self.url
    }

    fn scrub(&self, text: &str) -> String {
        match &self.api_key {
            Some(k) => k.scrub(text),
            None => text.to_string(),
        }
    }

    /// One attempt.
    fn attempt(&self, body: &[u8]) -> Result<ChatReply, Failure> {
        let mut req = self
            .agent
            .post(&self.url)
            .header("Content-Type", "application/json")
            .header("Accept", "application/json");
        if let Some(key) = &self.api_key {
            req = req.header("Authorization", key.bearer());
        }
        let mut resp = req.send(body).map_err(|e| self.failure(&e))?;
        let status = resp.status().as_u16();
        let event_stream = resp
            .headers()
            .get("content-type")
            .and_then(|v| v.to_str().ok())
            .is_some_and(|v| v.trim_start().starts_with("text/event-stream"));
        let retry_after = resp
            .headers()
            .get("retry-after")
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.trim().parse::<u64>().ok())
            .map(Duration::from_secs);
        let text = resp
            .body_mut()
            .with_config()
            .limit(self.config.max_response_bytes)
            .lossy_utf8(true)
            .read_to_string()
            .map_err(|e| self.failure(&e))?;
        let text = self.scrub(&text);
        if !(200..300).contains(&status) {
            return Err(Failure::Status {
                status,
                retry_after,
                body: shorten(&text, ERROR_BODY_CHARS),
            });
        }
        if event_stream || text.trim_start().starts_with("data:") {
            ChatReply::from_event_stream(&text).map_err(Failure::Final)
        } else {
            ChatReply::from_response_body(&text).map_err(Failure::Final)
        }
    }

    fn failure(&self, e: &ureq::Error) -> Failure {
        use std::io::ErrorKind as K;
        let detail = self.scrub(&e.to_string());
        let kind = match e {
            ureq::Error::Timeout(_) => return Failure::Timeout,
            // rustls reports handshake failures as I/O errors wrapping its own error.
            ureq::Error::Io(io)
                if io
                    .get_ref()
                    .is_some_and(|inner| inner.downcast_ref::<rustls::Error>().is_some()) =>
            {
                TransportKind::Tls
            }
            ureq::Error::Io(io) => match io.kind() {
                K::TimedOut | K::WouldBlock => return Failure::Timeout,
                K::ConnectionReset | K::ConnectionAborted | K::BrokenPipe | K::UnexpectedEof => {
                    TransportKind::ConnectionLost
                }
                K::ConnectionRefused | K::NotConnected | K::AddrNotAvailable => {
                    TransportKind::Connect
                }
                _ => TransportKind::Other,
            },
            ureq::Error::HostNotFound | ureq::Error::ConnectionFailed => TransportKind::Connect,
            ureq::Error::Protocol(_) => TransportKind::Protocol,
            ureq::Error::Tls(_) | ureq::Error::Rustls(_) => TransportKind::Tls,
            ureq::Error::BodyExceedsLimit(_) | ureq::Error::Http(_) => TransportKind::Protocol,
            _ => TransportKind::Other,
        };
        Failure::Transport { kind, detail }
    }
}

/// Why one attempt failed.
enum Failure {
    Status {
        status: u16,
        retry_after: Option<Duration>,
        body: String,
    },
    Transport {
        kind: TransportKind,
        detail: String,
    },
    Timeout,
    /// Not retried, returned as is.
    Final(PpcotError),
}

impl Failure {
    fn retry_cause(&self) -> Option<(RetryCause, Option<Duration>)> {
        match self {
            Failure::Status {
                status,
                retry_after,
                ..
            } if *status == 429 || (500..600).contains(status) => {
                Some((RetryCause::Status(*status), *retry_after))
            }
            Failure::Transport {
                kind: TransportKind::ConnectionLost,
                ..
            } => Some((RetryCause::ConnectionLost, None)),
            _ => None,
        }
    }

    fn into_error(self, url: &str, timeout: Duration, attempts: u32) -> PpcotError {
        match self {
            Failure::Status { status, body, .. } => PpcotError::Status {
                status,
                body,
                attempts,
            },
            Failure::Transport { kind, detail } => PpcotError::Transport {
                url: url.to_string(),
                kind,
                detail,
                attempts,
            },
            Failure::Timeout => PpcotError::Timeout {
                url: url.to_string(),
                timeout,
                attempts,
            },
            Failure::Final(e) => e,
        }
    }
}

impl ChatBackend for HttpBackend {
    fn complete(&self, request: &ChatRequest) -> Result<ChatReply, PpcotError> {
        let body = request.body_bytes();
        let policy = self.config.retry;
        let start = Instant::now();
        let mut retries = Vec::new();
        let mut attempt = 1;
        loop {
            let failure = match self.attempt(&body) {
                Ok(mut reply) => {
                    reply.retries = retries;
                    return Ok(reply);
                }
                Err(f) => f,
            };
            let give_up =
                |f: Failure| f.into_error(&self.url, self.config.request_timeout, attempt);
            let Some((cause, retry_after)) = failure.retry_cause() else {
                return Err(give_up(failure));
            };
            if attempt >= policy.max_attempts {
                return Err(give_up(failure));
            }
            let wait = policy.delay(attempt, retry_after);
            if start.elapsed() + wait > policy.max_elapsed {
                return Err(give_up(failure));
            }
            std::thread::sleep(wait);
            retries.push(RetryRecord {
                attempt,
                cause,
                wait,
            });
            attempt += 1;
        }
    }
}

/// `true` for `http(s)://localhost…`, `127.x.x.x` and `[::1]` base URLs.
fn is_loopback(base_url: &str) -> bool {
    let rest = base_url
        .trim()
        .trim_start_matches("https://")
        .trim_start_matches("http://");
    rest.starts_with("localhost") || rest.starts_with("127.") || rest.starts_with("[::1]")
}
