//! Stage 2's result: a validated, landmark-based navigation plan, `Y`.

use serde_json::{Map, Value, json};
use tonav_core::NavStep;

use super::error::{AnswerError, PlanError, PpcotError, shorten};
use super::extract::extract_json_matching;
use super::perception::{Perception, get_any};

/// Bounds every plan is checked against before anything is executed. The paper gives
/// none; the defaults are conservative indoor values (documented per field).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanLimits {
    /// Most steps in a plan. Default 12.
    pub max_steps: usize,
    /// Longest single forward step, m (forward steps lie in `[0, max_forward_m]`; the
    /// plan is made from a forward view, so it never drives backwards). Default 5 m.
    pub max_forward_m: f64,
    /// Longest total forward distance of a plan, m. Default 15 m.
    pub max_total_forward_m: f64,
    /// Largest turn or landmark bearing magnitude, rad. Default π.
    pub max_turn_rad: f64,
    /// Most landmarks a perception may list. Default 12.
    pub max_landmarks: usize,
}

impl Default for PlanLimits {
    fn default() -> Self {
        PlanLimits {
            max_steps: 12,
            max_forward_m: 5.0,
            max_total_forward_m: 15.0,
            max_turn_rad: core::f64::consts::PI,
            max_landmarks: 12,
        }
    }
}

impl PlanLimits {
    /// Checks that every limit is usable.
    ///
    /// # Errors
    /// [`PpcotError::Config`] naming the first bad field.
    pub fn validate(&self) -> Result<(), PpcotError> {
        let positive = |field: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(PpcotError::Config {
                    field,
                    reason: format!("must be finite and > 0, got {v}"),
                })
            }
        };
        if self.max_steps == 0 {
            return Err(PpcotError::Config {
                field: "limits.max_steps",
                reason: "must be at least 1".into(),
            });
        }
        positive("limits.max_forward_m", self.max_forward_m)?;
        positive("limits.max_total_forward_m", self.max_total_forward_m)?;
        positive("limits.max_turn_rad", self.max_turn_rad)?;
        Ok(())
    }
}

/// One step of a PP-CoT plan: a [`NavStep`] plus the names the model grounded it in.
#[derive(Clone, Debug, PartialEq)]
pub enum PlanStep {
    /// Drive straight ahead, m.
    Forward {
        /// Distance, m, in `[0, max_forward_m]`.
        metres: f64,
    },
    /// Turn in place by a relative angle, rad, positive left.
    Turn {
        /// Angle, rad.
        radians: f64,
    },
    /// Turn toward a landmark of the perception.
    TurnAt {
        /// The landmark's name, as the perception stage reported it.
        landmark: String,
        /// Its bearing when the step starts, rad, positive left (the model's angle, or
        /// [`ImagePoint::bearing_rad`](super::ImagePoint::bearing_rad) of the landmark's
        /// image position when the model gave no angle).
        bearing_rad: f64,
    },
    /// Hand over to the adaptive approach controller.
    Approach {
        /// The task target, as the perception stage reported it.
        target: String,
    },
    /// Stop the base.
    Stop,
}

impl PlanStep {
    /// The executable step for the sub-goal executor.
    #[must_use]
    pub fn nav_step(&self) -> NavStep {
        match self {
            PlanStep::Forward { metres } => NavStep::Forward { metres: *metres },
            PlanStep::Turn { radians } => NavStep::Turn { radians: *radians },
            PlanStep::TurnAt { bearing_rad, .. } => NavStep::TurnToward {
                bearing_rad: *bearing_rad,
            },
            PlanStep::Approach { .. } => NavStep::Approach,
            PlanStep::Stop => NavStep::Stop,
        }
    }

    /// The canonical JSON form of the step (angles in radians).
    #[must_use]
    pub fn to_json(&self) -> Value {
        match self {
            PlanStep::Forward { metres } => json!({"action": "forward", "metres": metres}),
            PlanStep::Turn { radians } => json!({"action": "turn", "radians": radians}),
            PlanStep::TurnAt {
                landmark,
                bearing_rad,
            } => json!({"action": "turn_at", "landmark": landmark, "radians": bearing_rad}),
            PlanStep::Approach { target } => json!({"action": "approach", "target": target}),
            PlanStep::Stop => json!({"action": "stop"}),
        }
    }
}

impl core::fmt::Display for PlanStep {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            PlanStep::Forward { metres } => write!(f, "forward {metres:.2} m"),
            PlanStep::Turn { radians } => write!(f, "turn {:.1} deg", radians.to_degrees()),
            PlanStep::TurnAt {
                landmark,
                bearing_rad,
            } => write!(
                f,
                "turn at {landmark:?} (bearing {:.1} deg)",
                bearing_rad.to_degrees()
            ),
            PlanStep::Approach { target } => write!(f, "approach {target:?}"),
            PlanStep::Stop => f.write_str("stop"),
        }
    }
}

/// A validated plan: every step finite and within [`PlanLimits`], every landmark known
/// to the perception, approach only to the task target, and an end in `Approach` (or
/// `Approach, Stop`) or `Stop`. Only a value of this type reaches the executor.
#[derive(Clone, Debug, PartialEq)]
pub struct NavPlan {
    steps: Vec<PlanStep>,
}

impl NavPlan {
    /// Validates `steps` against the perception and the limits; landmark and target
    /// names are replaced by the perception's spelling.
    ///
    /// # Errors
    /// A [`PlanError`] naming the first offending step.
    pub fn new(
        steps: Vec<PlanStep>,
        perception: &Perception,
        limits: &PlanLimits,
    ) -> Result<Self, PlanError> {
        if steps.is_empty() {
            return Err(PlanError::Empty);
        }
        if steps.len() > limits.max_steps {
            return Err(PlanError::TooManySteps {
                count: steps.len(),
                max: limits.max_steps,
            });
        }
        let last = steps.len() - 1;
        let mut total_m = 0.0;
        let mut out = Vec::with_capacity(steps.len());
        for (index, step) in steps.into_iter().enumerate() {
            // An earlier Stop, or an Approach followed by anything but a final Stop,
            // means this step comes after the end.
            if let Some(prev) = out.last() {
                let ended = match prev {
                    PlanStep::Stop => true,
                    PlanStep::Approach { .. } => !(matches!(step, PlanStep::Stop) && index == last),
                    _ => false,
                };
                if ended {
                    return Err(PlanError::StepAfterEnd { index });
                }
            }
            let step = match step {
                PlanStep::Forward { metres } => {
                    check(index, "metres", metres, 0.0, limits.max_forward_m)?;
                    total_m += metres;
                    if total_m > limits.max_total_forward_m {
                        return Err(PlanError::TotalDistance {
                            index,
                            total_m,
                            max_m: limits.max_total_forward_m,
                        });
                    }
                    PlanStep::Forward { metres }
                }
                PlanStep::Turn { radians } => {
                    let m = limits.max_turn_rad;
                    check(index, "radians", radians, -m, m)?;
                    PlanStep::Turn { radians }
                }
                PlanStep::TurnAt {
                    landmark,
                    bearing_rad,
                } => {
                    let m = limits.max_turn_rad;
                    check(index, "bearing_rad", bearing_rad, -m, m)?;
                    let known = perception.landmark(&landmark).ok_or_else(|| {
                        PlanError::UnknownLandmark {
                            index,
                            name: shorten(&landmark, 64),
                        }
                    })?;
                    PlanStep::TurnAt {
                        landmark: known.name.clone(),
                        bearing_rad,
                    }
                }
                PlanStep::Approach { target } => {
                    if !perception.is_target(&target) {
                        return Err(PlanError::WrongTarget {
                            index,
                            name: shorten(&target, 64),
                            expected: perception.target.name.clone(),
                        });
                    }
                    PlanStep::Approach {
                        target: perception.target.name.clone(),
                    }
                }
                PlanStep::Stop => PlanStep::Stop,
            };
            out.push(step);
        }
        match out.last() {
            Some(PlanStep::Approach { .. } | PlanStep::Stop) => Ok(NavPlan { steps: out }),
            _ => Err(PlanError::Unterminated { index: last }),
        }
    }

    /// Parses a stage-2 model answer (think blocks, fences, prose and trailing commas
    /// tolerated) and validates it.
    ///
    /// Accepted shape: `{"steps": [STEP, ...]}` (also under `"plan"` or
    /// `"sub_instructions"`, or a bare list) where each `STEP` is
    ///
    /// | action | fields |
    /// |---|---|
    /// | `"forward"` | `"metres"` (or `"meters"`, `"distance"`) |
    /// | `"turn"` | `"degrees"` or `"radians"`, positive left; optional `"direction": "left"/"right"` |
    /// | `"turn_at"` | `"landmark"`; angle as for `turn`, or none (then the landmark's image position gives the bearing) |
    /// | `"approach"` | `"target"` (optional; must be the task target) |
    /// | `"stop"` | — |
    ///
    /// given as `{"action": "forward", "metres": 1.5}` or in the compact form
    /// `{"forward": 1.5}`, `{"turn": -30}`, `{"turn_at": "sofa"}`,
    /// `{"approach": "drawer"}`, `{"stop": true}`.
    ///
    /// # Errors
    /// An [`AnswerError`]; plan rule violations are [`AnswerError::Plan`].
    pub fn parse_answer(
        answer: &str,
        perception: &Perception,
        limits: &PlanLimits,
    ) -> Result<Self, AnswerError> {
        // The plan object, or a bare list of steps (objects or action names).
        let value = extract_json_matching(answer, |v| match v {
            Value::Object(o) => get_any(o, STEPS_KEYS).is_some(),
            Value::Array(items) => items.iter().all(|i| i.is_object() || i.is_string()),
            _ => false,
        })?;
        Self::from_value(&value, perception, limits)
    }

    /// Builds a plan from an already-extracted JSON value (see
    /// [`NavPlan::parse_answer`] for the shape).
    ///
    /// # Errors
    /// As [`NavPlan::parse_answer`].
    pub fn from_value(
        value: &Value,
        perception: &Perception,
        limits: &PlanLimits,
    ) -> Result<Self, AnswerError> {
        let items =
            match value {
                Value::Array(items) => items,
                Value::Object(obj) => get_any(obj, STEPS_KEYS).and_then(Value::as_array).ok_or(
                    AnswerError::Schema {
                        path: "steps".into(),
                        expected: "a list of steps",
                    },
                )?,
                _ => {
                    return Err(AnswerError::Schema {
                        path: "$".into(),
                        expected: "an object with \"steps\" or a list of steps",
                    });
                }
            };
        if items.is_empty() {
            return Err(PlanError::Empty.into());
        }
        if items.len() > limits.max_steps {
            return Err(PlanError::TooManySteps {
                count: items.len(),
                max: limits.max_steps,
            }
            .into());
        }
        let steps = items
            .iter()
            .enumerate()
            .map(|(i, item)| parse_step(i, item, perception))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(NavPlan::new(steps, perception, limits)?)
    }

    /// The validated steps, in order.
    #[must_use]
    pub fn steps(&self) -> &[PlanStep] {
        &self.steps
    }

    /// The executable steps for the sub-goal executor.
    #[must_use]
    pub fn nav_steps(&self) -> Vec<NavStep> {
        self.steps.iter().map(PlanStep::nav_step).collect()
    }

    /// The canonical JSON form, `{"steps": [...]}`, angles in radians;
    /// [`NavPlan::from_value`] reads it back to the same plan.
    #[must_use]
    pub fn to_json(&self) -> Value {
        json!({"steps": self.steps.iter().map(PlanStep::to_json).collect::<Vec<_>>()})
    }
}

/// Keys under which the list of steps may be given.
const STEPS_KEYS: &[&str] = &[
    "steps",
    "plan",
    "sub_instructions",
    "instructions",
    "navigation",
];

fn check(index: usize, field: &'static str, v: f64, min: f64, max: f64) -> Result<(), PlanError> {
    if !v.is_finite() {
        return Err(PlanError::NotFinite { index, field });
    }
    if v < min || v > max {
        return Err(PlanError::OutOfBounds {
            index,
            field,
            value: v,
            min,
            max,
        });
    }
    Ok(())
}

#[derive(Clone, Copy)]
enum Action {
    Forward,
    Turn,
    TurnAt,
    Approach,
    Stop,
}

/// Action names in the order the compact form looks for them.
const ACTIONS: [(&str, Action); 13] = [
    ("forward", Action::Forward),
    ("move_forward", Action::Forward),
    ("go_forward", Action::Forward),
    ("turn_at", Action::TurnAt),
    ("turn_toward", Action::TurnAt),
    ("turn_towards", Action::TurnAt),
    ("turn", Action::Turn),
    ("rotate", Action::Turn),
    ("approach", Action::Approach),
    ("approach_target", Action::Approach),
    ("stop", Action::Stop),
    ("halt", Action::Stop),
    ("move", Action::Forward),
];

fn action_named(name: &str) -> Option<Action> {
    let key: String = name
        .trim()
        .to_lowercase()
        .chars()
        .map(|c| if c == '-' || c == ' ' { '_' } else { c })
        .collect();
    ACTIONS.iter().find(|(n, _)| *n == key).map(|(_, a)| *a)
}

fn parse_step(
    index: usize,
    item: &Value,
    perception: &Perception,
) -> Result<PlanStep, AnswerError> {
    let schema = |field: &str, expected: &'static str| AnswerError::Schema {
        path: format!("steps[{index}]{field}"),
        expected,
    };
    let obj = match item {
        Value::Object(obj) => obj,
        // A bare "stop" / "approach" string.
        Value::String(s) => {
            return match action_named(s) {
                Some(Action::Stop) => Ok(PlanStep::Stop),
                Some(Action::Approach) => Ok(PlanStep::Approach {
                    target: perception.target.name.clone(),
                }),
                _ => Err(PlanError::UnknownAction {
                    index,
                    action: shorten(s, 32),
                }
                .into()),
            };
        }
        _ => return Err(schema("", "a step object")),
    };
    // Explicit form: {"action": ...}; compact form: {"forward": 1.5}.
    let (action, main) = match get_any(obj, &["action", "type", "step", "command"]) {
        Some(Value::String(a)) => match action_named(a) {
            Some(action) => (action, None),
            None => {
                return Err(PlanError::UnknownAction {
                    index,
                    action: shorten(a, 32),
                }
                .into());
            }
        },
        Some(_) => return Err(schema(".action", "an action name")),
        None => {
            let found = ACTIONS
                .iter()
                .find_map(|(name, action)| obj.get(*name).map(|v| (*action, Some(v))));
            match found {
                Some(found) => found,
                None => {
                    let first = obj.keys().next().map_or("", String::as_str);
                    return Err(PlanError::UnknownAction {
                        index,
                        action: shorten(first, 32),
                    }
                    .into());
                }
            }
        }
    };
    match action {
        Action::Forward => {
            let v = main
                .filter(|v| !v.is_object())
                .or_else(|| get_any(obj, &["metres", "meters", "distance_m", "distance", "m"]))
                .ok_or(PlanError::MissingField {
                    index,
                    field: "metres",
                })?;
            let metres = read_number(v).ok_or_else(|| schema(".metres", "a number"))?;
            Ok(PlanStep::Forward { metres })
        }
        Action::Turn => {
            // `{"turn": "left", "degrees": 90}`: the compact value is the direction.
            let main_direction = main.and_then(Value::as_str).and_then(direction_sign);
            let angle = match main.filter(|v| !v.is_object() && main_direction.is_none()) {
                Some(v) => Some(
                    read_number(v)
                        .ok_or_else(|| schema(".degrees", "a number"))?
                        .to_radians(),
                ),
                None => read_angle(obj, index)?,
            };
            let radians = angle.ok_or(PlanError::MissingField {
                index,
                field: "degrees",
            })?;
            let radians = match main_direction {
                Some(sign) => sign * radians.abs(),
                None => apply_direction(obj, radians, index)?,
            };
            Ok(PlanStep::Turn { radians })
        }
        Action::TurnAt => {
            let landmark = main
                .and_then(Value::as_str)
                .or_else(|| {
                    get_any(obj, &["landmark", "at", "toward", "object"]).and_then(Value::as_str)
                })
                .ok_or(PlanError::MissingField {
                    index,
                    field: "landmark",
                })?;
            let known =
                perception
                    .landmark(landmark)
                    .ok_or_else(|| PlanError::UnknownLandmark {
                        index,
                        name: shorten(landmark, 64),
                    })?;
            let bearing_rad = match read_angle(obj, index)? {
                Some(a) => apply_direction(obj, a, index)?,
                None => known
                    .position
                    .map(|p| p.bearing_rad())
                    .ok_or(PlanError::MissingField {
                        index,
                        field: "degrees",
                    })?,
            };
            Ok(PlanStep::TurnAt {
                landmark: known.name.clone(),
                bearing_rad,
            })
        }
        Action::Approach => {
            let target = match main
                .and_then(Value::as_str)
                .or_else(|| get_any(obj, &["target", "object", "landmark"]).and_then(Value::as_str))
            {
                Some(t) => t.to_string(),
                None => perception.target.name.clone(),
            };
            Ok(PlanStep::Approach { target })
        }
        Action::Stop => Ok(PlanStep::Stop),
    }
}

/// A JSON number, or a string holding one (models sometimes quote numbers).
fn read_number(v: &Value) -> Option<f64> {
    match v {
        Value::Number(n) => n.as_f64(),
        Value::String(s) => s.trim().parse::<f64>().ok(),
        _ => None,
    }
}

/// The step's angle in radians: `radians` / `rad`, else `degrees` / `deg` / `angle`
/// (degrees); `None` when neither is present.
fn read_angle(obj: &Map<String, Value>, index: usize) -> Result<Option<f64>, AnswerError> {
    if let Some(v) = get_any(obj, &["radians", "rad", "angle_rad", "bearing_rad"]) {
        return read_number(v).map(Some).ok_or(AnswerError::Schema {
            path: format!("steps[{index}].radians"),
            expected: "a number",
        });
    }
    if let Some(v) = get_any(obj, &["degrees", "deg", "angle", "angle_deg"]) {
        return read_number(v)
            .map(|d| Some(d.to_radians()))
            .ok_or(AnswerError::Schema {
                path: format!("steps[{index}].degrees"),
                expected: "a number",
            });
    }
    Ok(None)
}

/// `+1` for a left (counter-clockwise) direction word, `-1` for a right one.
fn direction_sign(word: &str) -> Option<f64> {
    match word.trim().to_lowercase().as_str() {
        "left" | "counterclockwise" | "counter-clockwise" | "ccw" => Some(1.0),
        "right" | "clockwise" | "cw" => Some(-1.0),
        _ => None,
    }
}

/// Applies an optional `"direction": "left" | "right"` to the magnitude of `angle`.
fn apply_direction(obj: &Map<String, Value>, angle: f64, index: usize) -> Result<f64, AnswerError> {
    match obj.get("direction") {
        None | Some(Value::Null) => Ok(angle),
        Some(Value::String(d)) if direction_sign(d).is_some() => {
            Ok(direction_sign(d).unwrap_or(1.0) * angle.abs())
        }
        Some(_) => Err(AnswerError::Schema {
            path: format!("steps[{index}].direction"),
            expected: "\"left\" or \"right\"",
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ImagePoint, SceneObject};

    fn scene() -> Perception {
        Perception {
            target: SceneObject {
                name: "drawer".into(),
                position: Some(ImagePoint { x: 0.7, y: 0.3 }),
            },
            landmarks: vec![
                SceneObject {
                    name: "sofa".into(),
                    position: Some(ImagePoint { x: 0.2, y: 0.5 }),
                },
                SceneObject {
                    name: "Table".into(),
                    position: None,
                },
            ],
            free_space: String::new(),
        }
    }

    #[test]
    fn explicit_and_compact_forms() {
        let answer = r#"{"steps": [
            {"action": "forward", "metres": 1.5},
            {"action": "turn_at", "landmark": "the sofa"},
            {"turn": 30, "direction": "right"},
            {"turn_at": "table", "degrees": -10},
            {"approach": "Drawer"},
            "stop"
        ]}"#;
        let plan = NavPlan::parse_answer(answer, &scene(), &PlanLimits::default()).unwrap();
        let sofa = ImagePoint { x: 0.2, y: 0.5 }.bearing_rad();
        assert_eq!(
            plan.steps(),
            &[
                PlanStep::Forward { metres: 1.5 },
                PlanStep::TurnAt {
                    landmark: "sofa".into(),
                    bearing_rad: sofa
                },
                PlanStep::Turn {
                    radians: -30f64.to_radians()
                },
                PlanStep::TurnAt {
                    landmark: "Table".into(),
                    bearing_rad: -10f64.to_radians()
                },
                PlanStep::Approach {
                    target: "drawer".into()
                },
                PlanStep::Stop,
            ]
        );
        assert_eq!(
            plan.nav_steps()[1],
            NavStep::TurnToward { bearing_rad: sofa }
        );
        let back = NavPlan::from_value(&plan.to_json(), &scene(), &PlanLimits::default());
        assert_eq!(back.unwrap(), plan);
    }

    #[test]
    fn rule_violations_name_the_step() {
        let limits = PlanLimits::default();
        let err = |a: &str| NavPlan::parse_answer(a, &scene(), &limits).unwrap_err();
        assert_eq!(
            err(r#"[{"forward": 100}, "stop"]"#),
            AnswerError::Plan(PlanError::OutOfBounds {
                index: 0,
                field: "metres",
                value: 100.0,
                min: 0.0,
                max: 5.0
            })
        );
        assert!(matches!(
            err(r#"[{"forward": "NaN"}, "stop"]"#),
            AnswerError::Plan(PlanError::NotFinite { index: 0, .. })
        ));
        assert!(matches!(
            err(r#"[{"turn_at": "fridge"}, "stop"]"#),
            AnswerError::Plan(PlanError::UnknownLandmark { index: 0, .. })
        ));
        assert!(matches!(
            err(r#"[{"approach": "door"}]"#),
            AnswerError::Plan(PlanError::WrongTarget { index: 0, .. })
        ));
        assert!(matches!(
            err(r#"[{"forward": 1}]"#),
            AnswerError::Plan(PlanError::Unterminated { index: 0 })
        ));
        assert!(matches!(
            err(r#"["stop", {"forward": 1}, "stop"]"#),
            AnswerError::Plan(PlanError::StepAfterEnd { index: 1 })
        ));
        assert!(matches!(
            err(r#"[{"forward": 5}, {"forward": 5}, {"forward": 5}, {"forward": 5}, "stop"]"#),
            AnswerError::Plan(PlanError::TotalDistance { index: 3, .. })
        ));
        assert!(matches!(
            err(r#"[{"fly": 3}, "stop"]"#),
            AnswerError::Plan(PlanError::UnknownAction { index: 0, .. })
        ));
        assert!(matches!(
            err(r#"[{"turn_at": "table"}, "stop"]"#),
            AnswerError::Plan(PlanError::MissingField {
                index: 0,
                field: "degrees"
            })
        ));
        assert_eq!(err("[]"), AnswerError::Plan(PlanError::Empty));
    }
}
