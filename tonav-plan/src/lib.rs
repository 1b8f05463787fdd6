#![doc = include_str!("../README.md")]
//!
//! # How it works
//!
//! PP-CoT: Perception-Planning Chain-of-Thought navigation planning against any
//! OpenAI-compatible chat-completions endpoint.
//!
//! The paper's two model calls, each a chat-completions request with the global image
//! `I` (a base64 data URL) and the task instruction `T`:
//!
//! 1. **Perception** `P = f(I, T; p_per)` with [`PERCEPTION_PROMPT`]: the task target,
//!    candidate landmarks with image positions, and the free space, parsed into a
//!    [`Perception`].
//! 2. **Planning** `Y = f(I, T, P; p_plan)` with [`PLANNING_PROMPT`], stage 1's
//!    perception and the robot-centric convention (image bottom centre = robot, image
//!    centre line = forward): landmark-based sub-instructions, parsed into a
//!    [`NavPlan`] of [`PlanStep`]s (`Forward`, `Turn`, `TurnAt`, `Approach`, `Stop`)
//!    whose [`NavPlan::nav_steps`] are the [`tonav_core::NavStep`]s the sub-goal
//!    executor runs.
//!
//! The model's output is untrusted input: the parser tolerates what real models emit
//! (`<think>` blocks, code fences, prose, trailing commas) but every step is validated
//! against [`PlanLimits`] (finite, bounded distances and angles, known landmarks, the
//! task target, a bounded number of steps, an end in `Approach` or `Stop`). An invalid
//! plan is an [`AnswerError`] naming the step; no panic, nothing executed.
//!
//! Pieces:
//! - [`HttpBackend`]: blocking ureq client with bounded retries ([`RetryPolicy`]) on
//!   429 / 5xx / lost connections, a timeout per attempt, and an API key read from a
//!   configurable environment variable that is never logged, recorded or printed
//!   ([`ApiKey`]).
//! - [`Recorder`] / [`Replay`]: write every exchange to disk and answer from it by
//!   request hash, so a run is reproducible without a model.
//! - [`ScriptedPlanner`]: a plan file for the simulator when no model is configured.
//! - [`PpCotPlanner`]: the two stages over any [`ChatBackend`]; [`NavPlanner`] is the
//!   trait both planners implement.
//!
//! Pointing the planner at a server (a local vLLM here; for hosted Qwen use its
//! OpenAI-compatible base URL, [`ExtraFieldStyle::DashScope`] and the environment
//! variable that holds the key):
//!
//! ```no_run
//! use tonav_plan::{
//!     EndpointConfig, ExtraFieldStyle, HttpBackend, ImageInput, NavPlanner, PlanLimits,
//!     PpCotPlanner, Recorder, RequestConfig,
//! };
//!
//! let mut endpoint = EndpointConfig::new("http://127.0.0.1:8000/v1");
//! endpoint.api_key_env = None; // a local server without a key
//! let mut request = RequestConfig::new("Qwen/Qwen3-VL-8B-Instruct");
//! request.extra_style = ExtraFieldStyle::ChatTemplateKwargs;
//! // Record every exchange so the run can be replayed with `Replay::new("ppcot-records")`.
//! let backend = Recorder::new(HttpBackend::new(endpoint)?, "ppcot-records")?;
//! let planner = PpCotPlanner::new(backend, request, PlanLimits::default())?;
//! let outcome = planner.plan("close the drawer", &ImageInput::from_path("scene.jpg")?)?;
//! for step in outcome.plan.steps() {
//!     println!("{step}");
//! }
//! let for_the_executor = outcome.plan.nav_steps();
//! # let _ = for_the_executor;
//! # Ok::<(), tonav_plan::PpcotError>(())
//! ```
//!
//! Request fields: `model`, `messages`, `temperature` (0.5), `max_tokens` (256),
//! `seed` (1234), `stream` (default `true`; plain JSON answers are read too), plus per
//! [`ExtraFieldStyle`]: DashScope (hosted Qwen) `top_k` (20), `enable_thinking`,
//! `thinking_budget` (2048); vLLM / SGLang / llama.cpp `top_k`,
//! `chat_template_kwargs.enable_thinking`, `thinking_token_budget`, and `max_tokens`
//! 256 + 2048 (those servers count reasoning in `max_tokens`); or standard fields only.

mod backend;
mod config;
mod error;
mod extract;
mod http;
mod perception;
mod plan;
mod planner;
mod prompt;
mod record;
mod request;
mod scripted;
mod secret;

pub use backend::{ChatBackend, ChatReply, RetryCause, RetryRecord};
pub use config::{EndpointConfig, ExtraFieldStyle, RequestConfig, RetryPolicy, SamplingConfig};
pub use error::{AnswerError, PlanError, PpcotError, Stage, TransportKind};
pub use extract::{MAX_ANSWER_BYTES, extract_json, extract_json_matching};
pub use http::HttpBackend;
pub use perception::{ImagePoint, MAX_FREE_SPACE_CHARS, MAX_NAME_CHARS, Perception, SceneObject};
pub use plan::{NavPlan, PlanLimits, PlanStep};
pub use planner::{MAX_INSTRUCTION_CHARS, NavPlanner, PlanOutcome, PpCotPlanner};
pub use prompt::{
    PERCEPTION_PROMPT, PLANNING_PROMPT, SYSTEM_PROMPT, perception_text, planning_text,
};
pub use record::{RECORD_FORMAT, Recorder, Replay, record_path};
pub use request::{ChatRequest, ImageInput, MAX_IMAGE_BYTES};
pub use scripted::ScriptedPlanner;
pub use secret::ApiKey;

/// The shared vocabulary this crate builds on.
pub use tonav_core as core_types;
