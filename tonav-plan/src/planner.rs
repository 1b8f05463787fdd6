//! The two-stage PP-CoT planner, and the trait the mission pipeline plans through.

use super::backend::{ChatBackend, ChatReply};
use super::config::RequestConfig;
use super::error::{AnswerError, PpcotError, Stage};
use super::perception::Perception;
use super::plan::{NavPlan, PlanLimits};
use super::prompt::{SYSTEM_PROMPT, perception_text, planning_text};
use super::request::{ChatRequest, ImageInput};

/// The longest task instruction accepted, characters.
pub const MAX_INSTRUCTION_CHARS: usize = 1000;

/// What a planning call produces: the perception `P` and the validated plan `Y`.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanOutcome {
    /// Stage 1's scene representation.
    pub perception: Perception,
    /// Stage 2's validated plan.
    pub plan: NavPlan,
}

/// Something that turns an instruction and a global image into a plan: the model-backed
/// [`PpCotPlanner`] or the [`ScriptedPlanner`](super::ScriptedPlanner).
pub trait NavPlanner {
    /// Plans for `instruction` as seen in `image`.
    ///
    /// # Errors
    /// Any [`PpcotError`]; on error nothing may be executed.
    fn plan(&self, instruction: &str, image: &ImageInput) -> Result<PlanOutcome, PpcotError>;
}

/// PP-CoT: stage 1 `P = f(I, T; p_per)`, then stage 2 `Y = f(I, T, P; p_plan)`, each one
/// chat-completions request through a [`ChatBackend`].
#[derive(Debug)]
pub struct PpCotPlanner<B> {
    backend: B,
    request: RequestConfig,
    limits: PlanLimits,
}

impl<B: ChatBackend> PpCotPlanner<B> {
    /// A planner over `backend`.
    ///
    /// # Errors
    /// [`PpcotError::Config`] if `request` or `limits` is invalid.
    pub fn new(backend: B, request: RequestConfig, limits: PlanLimits) -> Result<Self, PpcotError> {
        request.validate()?;
        limits.validate()?;
        Ok(PpCotPlanner {
            backend,
            request,
            limits,
        })
    }

    /// The backend.
    pub fn backend(&self) -> &B {
        &self.backend
    }

    /// The request configuration.
    #[must_use]
    pub fn request_config(&self) -> &RequestConfig {
        &self.request
    }

    /// The plan limits.
    #[must_use]
    pub fn limits(&self) -> &PlanLimits {
        &self.limits
    }

    /// Stage 1's request.
    ///
    /// # Errors
    /// [`PpcotError::Input`] for an empty or over-long instruction.
    pub fn perception_request(
        &self,
        instruction: &str,
        image: &ImageInput,
    ) -> Result<ChatRequest, PpcotError> {
        let instruction = check_instruction(instruction)?;
        let text = perception_text(instruction, &self.limits);
        Ok(ChatRequest::new(
            Stage::Perception,
            &self.request,
            SYSTEM_PROMPT,
            &text,
            image,
        ))
    }

    /// Stage 2's request.
    ///
    /// # Errors
    /// As [`PpCotPlanner::perception_request`].
    pub fn planning_request(
        &self,
        instruction: &str,
        image: &ImageInput,
        perception: &Perception,
    ) -> Result<ChatRequest, PpcotError> {
        let instruction = check_instruction(instruction)?;
        let text = planning_text(instruction, perception, &self.limits);
        Ok(ChatRequest::new(
            Stage::Planning,
            &self.request,
            SYSTEM_PROMPT,
            &text,
            image,
        ))
    }

    /// Runs stage 1 only.
    ///
    /// # Errors
    /// Transport and status errors of the backend; [`PpcotError::Answer`] with
    /// [`Stage::Perception`] for an unusable answer.
    pub fn perceive(
        &self,
        instruction: &str,
        image: &ImageInput,
    ) -> Result<Perception, PpcotError> {
        let reply = self
            .backend
            .complete(&self.perception_request(instruction, image)?)?;
        Perception::parse_answer(&reply.content, self.limits.max_landmarks).map_err(|source| {
            PpcotError::Answer {
                stage: Stage::Perception,
                source: truncation(source, &reply),
            }
        })
    }

    /// Runs stage 2 only, on a given perception.
    ///
    /// # Errors
    /// Transport and status errors of the backend; [`PpcotError::Answer`] with
    /// [`Stage::Planning`] for an unusable or invalid plan.
    pub fn plan_route(
        &self,
        instruction: &str,
        image: &ImageInput,
        perception: &Perception,
    ) -> Result<NavPlan, PpcotError> {
        let reply =
            self.backend
                .complete(&self.planning_request(instruction, image, perception)?)?;
        NavPlan::parse_answer(&reply.content, perception, &self.limits).map_err(|source| {
            PpcotError::Answer {
                stage: Stage::Planning,
                source: truncation(source, &reply),
            }
        })
    }
}

impl<B: ChatBackend> NavPlanner for PpCotPlanner<B> {
    fn plan(&self, instruction: &str, image: &ImageInput) -> Result<PlanOutcome, PpcotError> {
        let perception = self.perceive(instruction, image)?;
        let plan = self.plan_route(instruction, image, &perception)?;
        Ok(PlanOutcome { perception, plan })
    }
}

/// A missing JSON in an answer cut off at the token limit is reported as such.
fn truncation(error: AnswerError, reply: &ChatReply) -> AnswerError {
    match error {
        AnswerError::NoJson if reply.finish_reason.as_deref() == Some("length") => {
            AnswerError::Truncated
        }
        other => other,
    }
}

fn check_instruction(instruction: &str) -> Result<&str, PpcotError> {
    let trimmed = instruction.trim();
    if trimmed.is_empty() {
        return Err(PpcotError::Input {
            what: "instruction",
            reason: "is empty".into(),
        });
    }
    let n = trimmed.chars().count();
    if n > MAX_INSTRUCTION_CHARS {
        return Err(PpcotError::Input {
            what: "instruction",
            reason: format!("{n} characters, at most {MAX_INSTRUCTION_CHARS}"),
        });
    }
    Ok(trimmed)
}
