//! The global image and the chat-completions request body of one stage.

use std::path::Path;

use base64::Engine as _;
use serde_json::{Map, Value, json};

use super::config::{ExtraFieldStyle, RequestConfig};
use super::error::{PpcotError, Stage};

/// The largest image accepted, bytes (before base64).
pub const MAX_IMAGE_BYTES: usize = 20 * 1024 * 1024;

/// The global observation `I`: an encoded image (PNG, JPEG or WebP) sent as a base64
/// data URL.
#[derive(Clone, PartialEq, Eq)]
pub struct ImageInput {
    mime: &'static str,
    bytes: Vec<u8>,
}

impl ImageInput {
    /// Wraps encoded image bytes; the type is read from the file signature.
    ///
    /// # Errors
    /// [`PpcotError::Input`] if the bytes are empty, too large or not PNG, JPEG or WebP.
    pub fn from_bytes(bytes: Vec<u8>) -> Result<Self, PpcotError> {
        if bytes.len() > MAX_IMAGE_BYTES {
            return Err(PpcotError::Input {
                what: "image",
                reason: format!("{} bytes, at most {MAX_IMAGE_BYTES}", bytes.len()),
            });
        }
        let mime = if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
            "image/png"
        } else if bytes.starts_with(&[0xFF, 0xD8, 0xFF]) {
            "image/jpeg"
        } else if bytes.len() >= 12 && &bytes[..4] == b"RIFF" && &bytes[8..12] == b"WEBP" {
            "image/webp"
        } else {
            return Err(PpcotError::Input {
                what: "image",
                reason: "not a PNG, JPEG or WebP file".into(),
            });
        };
        Ok(ImageInput { mime, bytes })
    }

    /// Reads an image file.
    ///
    /// # Errors
    /// [`PpcotError::Io`], or as [`ImageInput::from_bytes`].
    pub fn from_path(path: impl AsRef<Path>) -> Result<Self, PpcotError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| PpcotError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(bytes)
    }

    /// The MIME type (`image/png`, `image/jpeg`, `image/webp`).
    #[must_use]
    pub fn mime(&self) -> &'static str {
        self.mime
    }

    /// The encoded bytes.
    #[must_use]
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    /// `data:<mime>;base64,<data>`.
    #[must_use]
    pub fn data_url(&self) -> String {
        format!(
            "data:{};base64,{}",
            self.mime,
            base64::engine::general_purpose::STANDARD.encode(&self.bytes)
        )
    }
}

impl core::fmt::Debug for ImageInput {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ImageInput")
            .field("mime", &self.mime)
            .field("len", &self.bytes.len())
            .finish()
    }
}

/// One chat-completions request: the JSON body (which never holds the API key) and the
/// stage it belongs to.
#[derive(Clone, Debug, PartialEq)]
pub struct ChatRequest {
    /// The stage.
    pub stage: Stage,
    /// The JSON body POSTed to `/chat/completions`.
    pub body: Value,
}

impl ChatRequest {
    /// Builds the body of one stage: `model`, a system message, a user message with the
    /// image (`image_url` data URL) and the text, `temperature`, `max_tokens` (see
    /// [`SamplingConfig::max_answer_tokens`](super::SamplingConfig::max_answer_tokens)), `seed`,
    /// `stream`, the style's non-standard fields, then `extra_body`.
    #[must_use]
    pub fn new(
        stage: Stage,
        config: &RequestConfig,
        system: &str,
        user_text: &str,
        image: &ImageInput,
    ) -> Self {
        let s = &config.sampling;
        let mut body = Map::new();
        body.insert("model".into(), json!(config.model));
        body.insert(
            "messages".into(),
            json!([
                {"role": "system", "content": system},
                {"role": "user", "content": [
                    {"type": "image_url", "image_url": {"url": image.data_url()}},
                    {"type": "text", "text": user_text},
                ]},
            ]),
        );
        body.insert("temperature".into(), json!(s.temperature));
        let max_tokens = match (config.extra_style, s.thinking_budget_tokens) {
            (ExtraFieldStyle::ChatTemplateKwargs, Some(budget)) => {
                s.max_answer_tokens.saturating_add(budget)
            }
            _ => s.max_answer_tokens,
        };
        body.insert("max_tokens".into(), json!(max_tokens));
        body.insert("stream".into(), json!(config.stream));
        if let Some(seed) = s.seed {
            body.insert("seed".into(), json!(seed));
        }
        let thinking = s.thinking_budget_tokens;
        match config.extra_style {
            ExtraFieldStyle::DashScope => {
                if let Some(k) = s.top_k {
                    body.insert("top_k".into(), json!(k));
                }
                body.insert("enable_thinking".into(), json!(thinking.is_some()));
                if let Some(budget) = thinking {
                    body.insert("thinking_budget".into(), json!(budget));
                }
            }
            ExtraFieldStyle::ChatTemplateKwargs => {
                if let Some(k) = s.top_k {
                    body.insert("top_k".into(), json!(k));
                }
                body.insert(
                    "chat_template_kwargs".into(),
                    json!({"enable_thinking": thinking.is_some()}),
                );
                if let Some(budget) = thinking {
                    body.insert("thinking_token_budget".into(), json!(budget));
                }
            }
            ExtraFieldStyle::Standard => {}
        }
        for (k, v) in &config.extra_body {
            body.insert(k.clone(), v.clone());
        }
        ChatRequest {
            stage,
            body: Value::Object(body),
        }
    }

    /// The body as sent (compact JSON).
    #[must_use]
    pub fn body_bytes(&self) -> Vec<u8> {
        // Serialising a `Value` cannot fail (all keys are strings).
        serde_json::to_vec(&self.body).unwrap_or_default()
    }

    /// The request hash used by record / replay: FNV-1a 64 of [`ChatRequest::body_bytes`]
    /// (stable across runs, platforms and Rust versions; not a cryptographic hash).
    #[must_use]
    pub fn hash(&self) -> u64 {
        fnv1a64(&self.body_bytes())
    }
}

/// FNV-1a, 64 bit.
#[must_use]
pub(crate) fn fnv1a64(bytes: &[u8]) -> u64 {
    const OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
    const PRIME: u64 = 0x0000_0100_0000_01b3;
    bytes
        .iter()
        .fold(OFFSET, |h, &b| (h ^ u64::from(b)).wrapping_mul(PRIME))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv_reference_values() {
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    }

    proptest::proptest! {
        /// The data URL carries exactly the image bytes.
        #[test]
        fn data_url_round_trips(tail in proptest::collection::vec(proptest::num::u8::ANY, 0..300)) {
            let mut bytes = vec![0xFF, 0xD8, 0xFF];
            bytes.extend(tail);
            let img = ImageInput::from_bytes(bytes.clone()).unwrap();
            let url = img.data_url();
            let b64 = url.strip_prefix("data:image/jpeg;base64,").unwrap();
            let back = base64::engine::general_purpose::STANDARD.decode(b64).unwrap();
            proptest::prop_assert_eq!(back, bytes);
        }
    }

    #[test]
    fn image_types() {
        assert_eq!(
            ImageInput::from_bytes(b"\x89PNG\r\n\x1a\nxx".to_vec())
                .unwrap()
                .mime(),
            "image/png"
        );
        assert_eq!(
            ImageInput::from_bytes(vec![0xFF, 0xD8, 0xFF, 0])
                .unwrap()
                .mime(),
            "image/jpeg"
        );
        assert!(ImageInput::from_bytes(b"GIF89a".to_vec()).is_err());
        let img = ImageInput::from_bytes(vec![0xFF, 0xD8, 0xFF]).unwrap();
        assert_eq!(img.data_url(), "data:image/jpeg;base64,/9j/");
    }
}
