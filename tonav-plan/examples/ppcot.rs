//! Runs PP-CoT's two stages against an OpenAI-compatible server and prints the plan.
//!
//! ```sh
//! cargo run -p tonav-plan --example ppcot -- \
//!     --url http://127.0.0.1:8000/v1 --model Qwen/Qwen3-VL-8B-Instruct --style vllm \
//!     --image scene.jpg --instruction "close the drawer"
//! ```
//!
//! Options: `--key-env VAR` (environment variable holding the API key, default
//! `OPENAI_API_KEY`; unset sends none), `--style dashscope|vllm|standard` (how top-k
//! and thinking are sent, default dashscope), `--timeout-s N` (per attempt, default
//! 120), `--no-stream` (ask for one JSON answer instead of server-sent events),
//! `--record DIR` (write every exchange), `--replay DIR` (answer from a record
//! directory, no server needed), `--plan-file PATH` (write the outcome as a
//! `ScriptedPlanner` plan file).

use std::process::ExitCode;
use std::time::Duration;

use tonav_plan::{
    ChatBackend, EndpointConfig, ExtraFieldStyle, HttpBackend, ImageInput, NavPlanner, PlanLimits,
    PpCotPlanner, PpcotError, Recorder, Replay, RequestConfig, ScriptedPlanner,
};

#[derive(Default)]
struct Args {
    url: Option<String>,
    model: Option<String>,
    image: Option<String>,
    instruction: Option<String>,
    key_env: Option<String>,
    style: ExtraFieldStyle,
    timeout_s: Option<f64>,
    record: Option<String>,
    replay: Option<String>,
    plan_file: Option<String>,
    no_stream: bool,
}

const USAGE: &str = "usage: ppcot --url URL --model NAME --image PATH --instruction TEXT \
[--key-env VAR] [--style dashscope|vllm|standard] [--timeout-s N] [--no-stream] [--record DIR] \
[--replay DIR] [--plan-file PATH]";

fn parse_args() -> Result<Args, String> {
    let mut args = Args::default();
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        if flag == "--help" || flag == "-h" {
            return Err(USAGE.to_string());
        }
        if flag == "--no-stream" {
            args.no_stream = true;
            continue;
        }
        let value = it.next().ok_or(format!("{flag} needs a value\n{USAGE}"))?;
        match flag.as_str() {
            "--url" => args.url = Some(value),
            "--model" => args.model = Some(value),
            "--image" => args.image = Some(value),
            "--instruction" => args.instruction = Some(value),
            "--key-env" => args.key_env = Some(value),
            "--style" => {
                args.style = match value.as_str() {
                    "dashscope" => ExtraFieldStyle::DashScope,
                    "vllm" | "chat-template-kwargs" => ExtraFieldStyle::ChatTemplateKwargs,
                    "standard" => ExtraFieldStyle::Standard,
                    other => return Err(format!("unknown style {other:?}\n{USAGE}")),
                }
            }
            "--timeout-s" => {
                args.timeout_s = Some(
                    value
                        .parse()
                        .map_err(|_| format!("--timeout-s: not a number: {value:?}"))?,
                )
            }
            "--record" => args.record = Some(value),
            "--replay" => args.replay = Some(value),
            "--plan-file" => args.plan_file = Some(value),
            other => return Err(format!("unknown option {other:?}\n{USAGE}")),
        }
    }
    Ok(args)
}

fn run<B: ChatBackend>(backend: B, args: &Args) -> Result<(), Box<dyn std::error::Error>> {
    let mut request = RequestConfig::new(args.model.clone().ok_or("--model is required")?);
    request.extra_style = args.style;
    request.stream = !args.no_stream;
    let planner = PpCotPlanner::new(backend, request, PlanLimits::default())?;
    let image = ImageInput::from_path(args.image.as_deref().ok_or("--image is required")?)?;
    let instruction = args
        .instruction
        .as_deref()
        .ok_or("--instruction is required")?;
    let outcome = planner.plan(instruction, &image)?;
    let p = &outcome.perception;
    println!("target: {}", p.target.name);
    for l in &p.landmarks {
        println!("landmark: {}", l.name);
    }
    if !p.free_space.is_empty() {
        println!("free space: {}", p.free_space);
    }
    println!("plan:");
    for (i, step) in outcome.plan.steps().iter().enumerate() {
        println!("  {}. {step}", i + 1);
    }
    if let Some(path) = &args.plan_file {
        let text = serde_json::to_string_pretty(&ScriptedPlanner::to_json(&outcome))?;
        std::fs::write(path, text)?;
        println!("plan file written to {path}");
    }
    Ok(())
}

fn main() -> ExitCode {
    let args = match parse_args() {
        Ok(a) => a,
        Err(msg) => {
            eprintln!("{msg}");
            return ExitCode::from(2);
        }
    };
    let result = (|| -> Result<(), Box<dyn std::error::Error>> {
        if let Some(dir) = &args.replay {
            return run(Replay::new(dir), &args);
        }
        let url = args
            .url
            .clone()
            .ok_or("--url is required (or --replay DIR)")?;
        let mut endpoint = EndpointConfig::new(url);
        if let Some(var) = &args.key_env {
            endpoint.api_key_env = Some(var.clone());
        }
        if let Some(t) = args.timeout_s {
            endpoint.request_timeout =
                Duration::try_from_secs_f64(t).map_err(|_| PpcotError::Config {
                    field: "endpoint.request_timeout",
                    reason: format!("not a duration: {t}"),
                })?;
        }
        let http = HttpBackend::new(endpoint)?;
        match &args.record {
            Some(dir) => run(Recorder::new(http, dir)?, &args),
            None => run(http, &args),
        }
    })();
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("ppcot: {e}");
            ExitCode::FAILURE
        }
    }
}
