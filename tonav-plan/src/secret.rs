//! The API key: held in memory only, never printed, serialised or recorded.

use super::error::PpcotError;

/// An API key for the chat-completions server.
///
/// Its `Debug` prints `ApiKey(<redacted>)`; it has no `Display` and no serialisation,
/// and the crate only ever puts it into the `Authorization` header. Server text quoted
/// in errors has the key replaced by `[redacted]`.
#[derive(Clone, PartialEq, Eq)]
pub struct ApiKey(String);

impl ApiKey {
    /// Wraps a key.
    ///
    /// # Errors
    /// [`PpcotError::Config`] (`"api_key"`) if it is empty or holds white space or
    /// control characters (which would break, or inject into, the HTTP header). The error
    /// does not contain the key.
    pub fn new(key: impl Into<String>) -> Result<Self, PpcotError> {
        let key = key.into();
        if key.is_empty() || key.chars().any(|c| c.is_whitespace() || c.is_control()) {
            return Err(PpcotError::Config {
                field: "api_key",
                reason: "must be non-empty, without white space or control characters".into(),
            });
        }
        Ok(ApiKey(key))
    }

    /// Reads the key from the environment variable `var`: `Ok(None)` if it is unset or
    /// empty.
    ///
    /// # Errors
    /// As [`ApiKey::new`], and when the variable is not valid Unicode.
    pub fn from_env(var: &str) -> Result<Option<Self>, PpcotError> {
        match std::env::var(var) {
            Ok(v) if v.is_empty() => Ok(None),
            Ok(v) => ApiKey::new(v).map(Some),
            Err(std::env::VarError::NotPresent) => Ok(None),
            Err(std::env::VarError::NotUnicode(_)) => Err(PpcotError::Config {
                field: "api_key",
                reason: format!("environment variable {var} is not valid Unicode"),
            }),
        }
    }

    /// The `Authorization` header value.
    pub(crate) fn bearer(&self) -> String {
        format!("Bearer {}", self.0)
    }

    /// `text` with every occurrence of the key replaced by `[redacted]`.
    pub(crate) fn scrub(&self, text: &str) -> String {
        text.replace(&self.0, "[redacted]")
    }
}

impl core::fmt::Debug for ApiKey {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("ApiKey(<redacted>)")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn debug_and_scrub_hide_the_key() {
        let key = ApiKey::new("sk-secret-123").unwrap();
        assert_eq!(format!("{key:?}"), "ApiKey(<redacted>)");
        assert_eq!(key.scrub("echo sk-secret-123!"), "echo [redacted]!");
        assert!(ApiKey::new("a b").is_err());
        assert!(ApiKey::new("a\r\nX-Evil: 1").is_err());
        let err = ApiKey::new("bad key").unwrap_err().to_string();
        assert!(!err.contains("bad key"));
        assert_eq!(
            ApiKey::from_env("TONAV_PPCOT_TEST_SURELY_UNSET_VAR").unwrap(),
            None
        );
    }

    proptest::proptest! {
        /// However often and wherever the key occurs in server text, scrubbing removes
        /// every occurrence (keys of the usual alphabet, at least 9 characters).
        #[test]
        fn scrubbed_text_never_contains_the_key(
            key in "[A-Za-z0-9_-]{9,40}",
            parts in proptest::collection::vec("\\PC{0,20}", 1..6),
        ) {
            let k = ApiKey::new(key.clone()).unwrap();
            let text = parts.join(&key);
            proptest::prop_assert!(!k.scrub(&text).contains(&key));
            let shown = format!("{k:?}");
            proptest::prop_assert!(!shown.contains(&key));
        }
    }
}
