//! Stage 1's result: the task target, candidate landmarks and free space, `P`.

use serde_json::{Map, Value, json};

use super::error::{AnswerError, shorten};
use super::extract::extract_json_matching;

/// The longest object name accepted, in characters.
pub const MAX_NAME_CHARS: usize = 64;
/// The longest free-space description kept, in characters (longer text is cut).
pub const MAX_FREE_SPACE_CHARS: usize = 512;

/// Keys under which the task target may be given.
const TARGET_KEYS: &[&str] = &["target", "task_target"];

/// A point in the global image, as fractions of its size: `x` from the left edge
/// (0) to the right edge (1), `y` from the top (0) to the bottom (1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImagePoint {
    /// Horizontal fraction, 0 = left edge, 1 = right edge.
    pub x: f64,
    /// Vertical fraction, 0 = top edge, 1 = bottom edge.
    pub y: f64,
}

impl ImagePoint {
    /// The bearing of the point under PP-CoT's robot-centric convention (the robot at the
    /// image's bottom centre, the vertical centre line its forward direction), rad,
    /// positive to the left: `atan2(0.5 - x, 1 - y)`.
    ///
    /// This reads the image as a map of the floor ahead; it is the approximation the
    /// planning prompt asks the model to reason in, and the fallback for a `turn_at`
    /// step that names its landmark but no angle. The sub-goal executor refines the turn
    /// by looking at the landmark.
    #[must_use]
    pub fn bearing_rad(&self) -> f64 {
        (0.5 - self.x).atan2(1.0 - self.y)
    }
}

/// A named object of the scene, with its position in the image when the model gave one.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneObject {
    /// The object's name (trimmed, white space collapsed, at most [`MAX_NAME_CHARS`]).
    pub name: String,
    /// Its centre in the image.
    pub position: Option<ImagePoint>,
}

/// The task-relevant scene representation `P` of stage 1.
#[derive(Clone, Debug, PartialEq)]
pub struct Perception {
    /// The task target (what the robot must reach to manipulate).
    pub target: SceneObject,
    /// Visible, distinguishable landmarks near potential route changes (distinct names).
    pub landmarks: Vec<SceneObject>,
    /// The model's description of the traversable space around the robot.
    pub free_space: String,
}

impl Perception {
    /// Parses a stage-1 model answer (think blocks, fences and prose tolerated).
    ///
    /// Accepted shape: `{"target": T, "landmarks": [T, ...], "free_space": S}` where `T`
    /// is a name string or `{"name": ..., "x": .., "y": ..}` (also `"position": [x, y]`
    /// or `"bbox": [x1, y1, x2, y2]`, whose centre is used). Coordinates are fractions of
    /// the image size; a point with a coordinate above 1 is read as per-mille (the 0-1000
    /// grid Qwen-VL grounds in). `free_space` may be a string or a list of strings.
    ///
    /// # Errors
    /// An [`AnswerError`] naming what is missing or out of range.
    pub fn parse_answer(answer: &str, max_landmarks: usize) -> Result<Self, AnswerError> {
        let value = extract_json_matching(answer, |v| {
            v.as_object()
                .is_some_and(|o| get_any(o, TARGET_KEYS).is_some())
        })?;
        Self::from_value(&value, max_landmarks)
    }

    /// Builds a perception from an already-extracted JSON value (see
    /// [`Perception::parse_answer`] for the shape).
    ///
    /// # Errors
    /// An [`AnswerError`] naming what is missing or out of range.
    pub fn from_value(value: &Value, max_landmarks: usize) -> Result<Self, AnswerError> {
        let obj = value.as_object().ok_or(AnswerError::Schema {
            path: "$".into(),
            expected: "a JSON object",
        })?;
        let target_value = get_any(obj, TARGET_KEYS).ok_or(AnswerError::Schema {
            path: "target".into(),
            expected: "the task target",
        })?;
        let target = scene_object(target_value, "target")?;
        let mut landmarks: Vec<SceneObject> = Vec::new();
        match get_any(obj, &["landmarks", "candidate_landmarks"]) {
            None | Some(Value::Null) => {}
            Some(Value::Array(items)) => {
                if items.len() > max_landmarks {
                    return Err(AnswerError::InvalidPerception {
                        reason: format!(
                            "{} landmarks, at most {max_landmarks} are allowed",
                            items.len()
                        ),
                    });
                }
                for (i, item) in items.iter().enumerate() {
                    let lm = scene_object(item, &format!("landmarks[{i}]"))?;
                    if landmarks.iter().any(|l| same_name(&l.name, &lm.name)) {
                        return Err(AnswerError::InvalidPerception {
                            reason: format!("landmark {:?} is listed twice", lm.name),
                        });
                    }
                    landmarks.push(lm);
                }
            }
            Some(_) => {
                return Err(AnswerError::Schema {
                    path: "landmarks".into(),
                    expected: "a list of landmarks",
                });
            }
        }
        let free_space = match get_any(obj, &["free_space", "surroundings", "local_surroundings"]) {
            None | Some(Value::Null) => String::new(),
            Some(Value::String(s)) => clean_text(s),
            Some(Value::Array(items)) => {
                let parts: Vec<String> = items
                    .iter()
                    .filter_map(Value::as_str)
                    .map(clean_text)
                    .collect();
                clean_text(&parts.join("; "))
            }
            Some(_) => {
                return Err(AnswerError::Schema {
                    path: "free_space".into(),
                    expected: "a description string",
                });
            }
        };
        Ok(Perception {
            target,
            landmarks,
            free_space,
        })
    }

    /// The canonical JSON form (the one passed on to stage 2 and written to plan files):
    /// `{"target": {...}, "landmarks": [...], "free_space": "..."}`, positions as
    /// fractions. [`Perception::from_value`] reads it back unchanged.
    #[must_use]
    pub fn to_json(&self) -> Value {
        json!({
            "target": object_json(&self.target),
            "landmarks": self.landmarks.iter().map(object_json).collect::<Vec<_>>(),
            "free_space": self.free_space,
        })
    }

    /// The landmark with this name (case-insensitive, white space and a leading "the"
    /// ignored).
    #[must_use]
    pub fn landmark(&self, name: &str) -> Option<&SceneObject> {
        self.landmarks.iter().find(|l| same_name(&l.name, name))
    }

    /// `true` if `name` names the task target (same matching as
    /// [`Perception::landmark`]).
    #[must_use]
    pub fn is_target(&self, name: &str) -> bool {
        same_name(&self.target.name, name)
    }
}

fn object_json(o: &SceneObject) -> Value {
    match o.position {
        Some(p) => json!({"name": o.name, "x": p.x, "y": p.y}),
        None => json!({"name": o.name}),
    }
}

/// The first present key among `keys`.
pub(crate) fn get_any<'a>(obj: &'a Map<String, Value>, keys: &[&str]) -> Option<&'a Value> {
    keys.iter().find_map(|k| obj.get(*k))
}

/// Replaces control characters by spaces, collapses white space, trims and cuts to
/// [`MAX_FREE_SPACE_CHARS`] (idempotent).
fn clean_text(s: &str) -> String {
    let no_control: String = s
        .chars()
        .map(|c| if c.is_control() { ' ' } else { c })
        .collect();
    let collapsed = no_control.split_whitespace().collect::<Vec<_>>().join(" ");
    let cut: String = collapsed.chars().take(MAX_FREE_SPACE_CHARS).collect();
    cut.trim_end().to_string()
}

/// A name made comparable: lower case, white space collapsed, a leading "the " dropped.
pub(crate) fn name_key(name: &str) -> String {
    let lower = name
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
        .to_lowercase();
    match lower.strip_prefix("the ") {
        Some(rest) => rest.to_string(),
        None => lower,
    }
}

pub(crate) fn same_name(a: &str, b: &str) -> bool {
    name_key(a) == name_key(b)
}

/// Validates and normalises a name.
fn clean_name(raw: &str, path: &str) -> Result<String, AnswerError> {
    let name = raw.split_whitespace().collect::<Vec<_>>().join(" ");
    if name.is_empty() {
        return Err(AnswerError::InvalidPerception {
            reason: format!("{path}: empty name"),
        });
    }
    if name.chars().count() > MAX_NAME_CHARS {
        return Err(AnswerError::InvalidPerception {
            reason: format!(
                "{path}: name {:?} is longer than {MAX_NAME_CHARS} characters",
                shorten(&name, MAX_NAME_CHARS)
            ),
        });
    }
    if name.chars().any(char::is_control) {
        return Err(AnswerError::InvalidPerception {
            reason: format!("{path}: name contains control characters"),
        });
    }
    Ok(name)
}

fn scene_object(value: &Value, path: &str) -> Result<SceneObject, AnswerError> {
    match value {
        Value::String(s) => Ok(SceneObject {
            name: clean_name(s, path)?,
            position: None,
        }),
        Value::Object(obj) => {
            let name = get_any(obj, &["name", "label", "object"])
                .and_then(Value::as_str)
                .ok_or(AnswerError::Schema {
                    path: format!("{path}.name"),
                    expected: "a name string",
                })?;
            let name = clean_name(name, path)?;
            let position = position_of(obj, path)?;
            Ok(SceneObject { name, position })
        }
        _ => Err(AnswerError::Schema {
            path: path.to_string(),
            expected: "a name or an object with a name",
        }),
    }
}

fn number(value: &Value, path: &str) -> Result<f64, AnswerError> {
    value.as_f64().ok_or(AnswerError::Schema {
        path: path.to_string(),
        expected: "a number",
    })
}

fn numbers(value: &Value, n: usize, path: &str) -> Result<Vec<f64>, AnswerError> {
    let items = value
        .as_array()
        .filter(|a| a.len() == n)
        .ok_or(AnswerError::Schema {
            path: path.to_string(),
            expected: if n == 2 { "[x, y]" } else { "[x1, y1, x2, y2]" },
        })?;
    items
        .iter()
        .enumerate()
        .map(|(i, v)| number(v, &format!("{path}[{i}]")))
        .collect()
}

fn position_of(obj: &Map<String, Value>, path: &str) -> Result<Option<ImagePoint>, AnswerError> {
    let raw = if let (Some(x), Some(y)) = (obj.get("x"), obj.get("y")) {
        Some((
            number(x, &format!("{path}.x"))?,
            number(y, &format!("{path}.y"))?,
        ))
    } else if let Some(p) = get_any(obj, &["position", "center", "centre", "point"]) {
        let v = numbers(p, 2, &format!("{path}.position"))?;
        Some((v[0], v[1]))
    } else if let Some(b) = get_any(obj, &["bbox", "bbox_2d", "box"]) {
        let v = numbers(b, 4, &format!("{path}.bbox"))?;
        Some(((v[0] + v[2]) / 2.0, (v[1] + v[3]) / 2.0))
    } else {
        None
    };
    let Some((x, y)) = raw else {
        return Ok(None);
    };
    let in_range = |v: f64, hi: f64| v.is_finite() && (0.0..=hi).contains(&v);
    let (x, y) = if in_range(x, 1.0) && in_range(y, 1.0) {
        (x, y)
    } else if in_range(x, 1000.0) && in_range(y, 1000.0) {
        (x / 1000.0, y / 1000.0)
    } else {
        return Err(AnswerError::InvalidPerception {
            reason: format!("{path}: position ({x}, {y}) is outside the image"),
        });
    };
    Ok(Some(ImagePoint { x, y }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_objects_strings_and_per_mille_points() {
        let p = Perception::parse_answer(
            r#"{"target": {"name": " top  drawer ", "bbox": [600, 300, 700, 500]},
                "landmarks": ["sofa", {"name": "lamp", "x": 0.25, "y": 0.5}],
                "free_space": ["floor ahead", "door on the right"]}"#,
            8,
        )
        .unwrap();
        assert_eq!(p.target.name, "top drawer");
        assert_eq!(p.target.position, Some(ImagePoint { x: 0.65, y: 0.4 }));
        assert_eq!(p.landmarks.len(), 2);
        assert_eq!(p.free_space, "floor ahead; door on the right");
        assert!(p.landmark("The Lamp").is_some());
        assert!(p.is_target("the top drawer"));
        assert_eq!(Perception::from_value(&p.to_json(), 8).unwrap(), p);
    }

    #[test]
    fn rejects_bad_perceptions() {
        assert!(matches!(
            Perception::parse_answer(r#"{"landmarks": []}"#, 8),
            Err(AnswerError::Schema { .. })
        ));
        assert!(matches!(
            Perception::parse_answer(r#"{"target": "a", "landmarks": ["b", "B"]}"#, 8),
            Err(AnswerError::InvalidPerception { .. })
        ));
        assert!(matches!(
            Perception::parse_answer(r#"{"target": {"name": "a", "x": -3, "y": 0}}"#, 8),
            Err(AnswerError::InvalidPerception { .. })
        ));
        assert!(matches!(
            Perception::parse_answer(r#"{"target": "a", "landmarks": ["b", "c", "d"]}"#, 2),
            Err(AnswerError::InvalidPerception { .. })
        ));
    }

    #[test]
    fn bearing_convention() {
        let ahead = ImagePoint { x: 0.5, y: 0.2 };
        assert!(ahead.bearing_rad().abs() < 1e-12);
        assert!(
            ImagePoint { x: 0.1, y: 0.5 }.bearing_rad() > 0.0,
            "left is positive"
        );
        assert!(ImagePoint { x: 0.9, y: 0.5 }.bearing_rad() < 0.0);
    }
}
