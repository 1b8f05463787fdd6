//! Finding the JSON inside what a real model emits.
//!
//! Tolerated around or inside the JSON: `<think>…</think>` blocks (also a lone closing
//! `</think>`, which chat templates that open the block in the prompt produce), Markdown
//! code fences, prose before and after, and trailing commas before `}` or `]`.

use super::error::AnswerError;

/// The longest answer the parser looks at, in bytes. A 256-token answer is a few KiB;
/// anything far beyond that is not a plan.
pub const MAX_ANSWER_BYTES: usize = 64 * 1024;

/// How many candidate start positions are tried before giving up (bounds the work on
/// adversarial text).
const MAX_CANDIDATES: usize = 64;

/// Extracts the first JSON value (object or array) from a model answer.
///
/// # Errors
/// [`AnswerError::TooLong`] past [`MAX_ANSWER_BYTES`], [`AnswerError::NoJson`] when no
/// candidate parses.
pub fn extract_json(answer: &str) -> Result<serde_json::Value, AnswerError> {
    extract_json_matching(answer, |_| true)
}

/// Extracts the first JSON value (object or array) from a model answer that `accept`
/// takes, skipping others (a `[1]` in the prose before a plan, say). When none is
/// accepted, the first JSON value found is returned, so the caller's schema check can
/// say what is wrong with it.
///
/// # Errors
/// As [`extract_json`].
pub fn extract_json_matching(
    answer: &str,
    accept: impl Fn(&serde_json::Value) -> bool,
) -> Result<serde_json::Value, AnswerError> {
    if answer.len() > MAX_ANSWER_BYTES {
        return Err(AnswerError::TooLong {
            len: answer.len(),
            max: MAX_ANSWER_BYTES,
        });
    }
    let text = strip_thinking(answer);
    let mut search = Search {
        accept: &accept,
        tried: 0,
        first_rejected: None,
    };
    // Fenced blocks first: that is where a model that adds prose puts its answer.
    for block in fenced_blocks(&text) {
        if let Some(value) = search.first_json_in(block) {
            return Ok(value);
        }
    }
    if let Some(value) = search.first_json_in(&text) {
        return Ok(value);
    }
    search.first_rejected.ok_or(AnswerError::NoJson)
}

/// Removes `<think>…</think>` blocks. Text before a lone `</think>` is reasoning too;
/// an unclosed `<think>` runs to the end of the answer.
fn strip_thinking(answer: &str) -> String {
    const OPEN: &str = "<think>";
    const CLOSE: &str = "</think>";
    let lower = answer.to_ascii_lowercase();
    // A closing tag with no opening tag before it: everything up to it is reasoning.
    let mut start = 0;
    if let Some(close) = lower.find(CLOSE)
        && !lower[..close].contains(OPEN)
    {
        start = close + CLOSE.len();
    }
    let mut out = String::with_capacity(answer.len() - start);
    let mut rest = start;
    while let Some(open_rel) = lower[rest..].find(OPEN) {
        let open = rest + open_rel;
        out.push_str(&answer[rest..open]);
        match lower[open..].find(CLOSE) {
            Some(close_rel) => rest = open + close_rel + CLOSE.len(),
            None => return out,
        }
    }
    out.push_str(&answer[rest..]);
    out
}

/// The contents of Markdown code fences (```json … ```), in order.
fn fenced_blocks(text: &str) -> Vec<&str> {
    let mut blocks = Vec::new();
    let mut rest = text;
    while let Some(open) = rest.find("```") {
        let after = &rest[open + 3..];
        // Skip the info string (`json`, `JSON`, …) up to the end of the line.
        let body_start = after.find('\n').map_or(after.len(), |i| i + 1);
        let body = &after[body_start..];
        match body.find("```") {
            Some(close) => {
                blocks.push(&body[..close]);
                rest = &body[close + 3..];
            }
            None => {
                blocks.push(body);
                break;
            }
        }
    }
    blocks
}

/// The state of one extraction: the acceptance test, the candidate budget spent, and
/// the first value that parsed but was not accepted.
struct Search<'a, F> {
    accept: &'a F,
    tried: usize,
    first_rejected: Option<serde_json::Value>,
}

impl<F: Fn(&serde_json::Value) -> bool> Search<'_, F> {
    /// Tries every `{` / `[` in `text` (up to the shared candidate budget) as the start
    /// of a balanced JSON value; returns the first accepted one that parses.
    fn first_json_in(&mut self, text: &str) -> Option<serde_json::Value> {
        for (start, c) in text.char_indices() {
            if c != '{' && c != '[' {
                continue;
            }
            if self.tried >= MAX_CANDIDATES {
                return None;
            }
            self.tried += 1;
            let Some(end) = balanced_end(&text[start..]) else {
                continue;
            };
            let candidate = remove_trailing_commas(&text[start..start + end]);
            let Ok(value) = serde_json::from_str::<serde_json::Value>(&candidate) else {
                continue;
            };
            if (self.accept)(&value) {
                return Some(value);
            }
            if self.first_rejected.is_none() {
                self.first_rejected = Some(value);
            }
        }
        None
    }
}

/// Length in bytes of the balanced bracket group that starts at `text[0]`, honouring
/// JSON strings and escapes; `None` if it never closes.
fn balanced_end(text: &str) -> Option<usize> {
    let mut depth = 0usize;
    let mut in_string = false;
    let mut escaped = false;
    for (i, c) in text.char_indices() {
        if in_string {
            if escaped {
                escaped = false;
            } else if c == '\\' {
                escaped = true;
            } else if c == '"' {
                in_string = false;
            }
            continue;
        }
        match c {
            '"' => in_string = true,
            '{' | '[' => depth += 1,
            '}' | ']' => {
                depth = depth.checked_sub(1)?;
                if depth == 0 {
                    return Some(i + 1);
                }
            }
            _ => {}
        }
    }
    None
}

/// Drops commas that are followed (after white space) by `}` or `]`, outside strings.
fn remove_trailing_commas(text: &str) -> String {
    let chars: Vec<char> = text.chars().collect();
    let mut out = String::with_capacity(text.len());
    let mut in_string = false;
    let mut escaped = false;
    for (i, &c) in chars.iter().enumerate() {
        if in_string {
            if escaped {
                escaped = false;
            } else if c == '\\' {
                escaped = true;
            } else if c == '"' {
                in_string = false;
            }
            out.push(c);
            continue;
        }
        if c == '"' {
            in_string = true;
        } else if c == ',' {
            let next = chars[i + 1..].iter().find(|n| !n.is_whitespace());
            if matches!(next, Some('}') | Some(']')) {
                continue;
            }
        }
        out.push(c);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn plain_object() {
        assert_eq!(extract_json(r#"{"a": 1}"#).unwrap(), json!({"a": 1}));
    }

    #[test]
    fn think_block_fence_prose_and_trailing_commas() {
        let answer = "<think>maybe {\"a\": 2} is it?</think>\nSure! Here is the plan:\n```json\n{\"a\": [1, 2,], }\n```\nGood luck.";
        assert_eq!(extract_json(answer).unwrap(), json!({"a": [1, 2]}));
    }

    #[test]
    fn lone_closing_think_tag() {
        let answer = "reasoning with {\"a\": 9}</think>{\"a\": 3}";
        assert_eq!(extract_json(answer).unwrap(), json!({"a": 3}));
    }

    #[test]
    fn unclosed_think_block_has_no_answer() {
        assert_eq!(
            extract_json("<think>{\"a\": 1} and then the budget ran out"),
            Err(AnswerError::NoJson)
        );
    }

    #[test]
    fn braces_inside_strings_do_not_confuse_balancing() {
        let answer = r#"note {not json} then {"s": "}{,]", "b": true,}"#;
        assert_eq!(
            extract_json(answer).unwrap(),
            json!({"s": "}{,]", "b": true})
        );
    }

    #[test]
    fn commas_inside_strings_are_kept() {
        assert_eq!(
            remove_trailing_commas(r#"{"s": ", }",}"#),
            r#"{"s": ", }"}"#.to_string()
        );
    }

    #[test]
    fn values_the_caller_rejects_are_skipped() {
        let answer = r#"See [1] and {"other": 1}, then {"steps": []}"#;
        let steps = extract_json_matching(answer, |v| v.get("steps").is_some()).unwrap();
        assert_eq!(steps, json!({"steps": []}));
        assert_eq!(extract_json(answer).unwrap(), json!([1]));
    }

    #[test]
    fn too_long_is_an_error() {
        let long = "x".repeat(MAX_ANSWER_BYTES + 1);
        assert!(matches!(
            extract_json(&long),
            Err(AnswerError::TooLong { .. })
        ));
    }
}
