//! A planner that reads its plan from a file: for the simulator when no model is
//! configured.

use std::path::Path;

use serde_json::{Value, json};

use super::error::{AnswerError, PpcotError, Stage};
use super::perception::Perception;
use super::plan::{NavPlan, PlanLimits};
use super::planner::{NavPlanner, PlanOutcome};
use super::request::ImageInput;

/// Returns the same scripted plan for every instruction and image; no model is involved.
///
/// The plan file is `{"perception": <perception>, "steps": [<step>, ...]}` in the
/// shapes [`Perception::from_value`] and [`NavPlan::from_value`] read (so
/// [`ScriptedPlanner::to_json`] of an outcome, for instance from a real PP-CoT run, is a
/// valid plan file). It is validated against the same [`PlanLimits`] as a model's plan.
#[derive(Clone, Debug, PartialEq)]
pub struct ScriptedPlanner {
    outcome: PlanOutcome,
}

impl ScriptedPlanner {
    /// Parses a plan file's text.
    ///
    /// # Errors
    /// [`PpcotError::Answer`] (stage [`Stage::Perception`] or [`Stage::Planning`]) for a
    /// malformed or invalid file.
    pub fn from_json_str(text: &str, limits: &PlanLimits) -> Result<Self, PpcotError> {
        let value: Value = serde_json::from_str(text).map_err(|_| PpcotError::Answer {
            stage: Stage::Planning,
            source: AnswerError::NoJson,
        })?;
        let perception_value = value.get("perception").ok_or(PpcotError::Answer {
            stage: Stage::Perception,
            source: AnswerError::Schema {
                path: "perception".into(),
                expected: "the scene perception",
            },
        })?;
        let perception =
            Perception::from_value(perception_value, limits.max_landmarks).map_err(|source| {
                PpcotError::Answer {
                    stage: Stage::Perception,
                    source,
                }
            })?;
        let plan = NavPlan::from_value(&value, &perception, limits).map_err(|source| {
            PpcotError::Answer {
                stage: Stage::Planning,
                source,
            }
        })?;
        Ok(ScriptedPlanner {
            outcome: PlanOutcome { perception, plan },
        })
    }

    /// Reads a plan file.
    ///
    /// # Errors
    /// [`PpcotError::Io`], or as [`ScriptedPlanner::from_json_str`].
    pub fn from_path(path: impl AsRef<Path>, limits: &PlanLimits) -> Result<Self, PpcotError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| PpcotError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_json_str(&text, limits)
    }

    /// The plan file form of an outcome.
    #[must_use]
    pub fn to_json(outcome: &PlanOutcome) -> Value {
        json!({
            "perception": outcome.perception.to_json(),
            "steps": outcome.plan.to_json()["steps"],
        })
    }

    /// The scripted outcome.
    #[must_use]
    pub fn outcome(&self) -> &PlanOutcome {
        &self.outcome
    }
}

impl NavPlanner for ScriptedPlanner {
    fn plan(&self, _instruction: &str, _image: &ImageInput) -> Result<PlanOutcome, PpcotError> {
        Ok(self.outcome.clone())
    }
}
