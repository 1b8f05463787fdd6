//! Loads a LeRobot ACT checkpoint directory (`pretrained_model/`), runs one forward and
//! prints the chunk.
//!
//! ```sh
//! cargo run --release -p tonav-policy --features act --example act -- path/to/pretrained_model
//! cargo run --release -p tonav-policy --features act --example act -- path/to/pretrained_model \
//!     --check reference.json [--tolerance 1e-4]
//! ```
//!
//! Without `--check` the observation is synthetic (mid-grey images, zero state). With
//! `--check FILE` it is the one in `FILE`, a reference chunk written by PyTorch
//! (`python/lerobot_policy_act_velocity/scripts/reference_chunk.py`: `state`, `images`
//! by camera key as flat CHW values in [0, 1], `positions` and `velocities` as
//! `[step][action]` in raw units, `velocities` null without a velocity head); the
//! largest absolute differences are printed and the exit status is 1 when either is
//! above the tolerance (default 1e-4).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use serde_json::Value;
use tonav_policy::act::{ActPolicy, ChunkPrediction, Observation};

/// The command line: the checkpoint, and optionally a reference to check against.
struct Args {
    dir: PathBuf,
    check: Option<PathBuf>,
    tolerance: f64,
}

fn parse_args() -> Result<Args, String> {
    let mut args = std::env::args_os().skip(1);
    let mut dir = None;
    let mut check = None;
    let mut tolerance = 1e-4;
    while let Some(arg) = args.next() {
        match arg.to_str() {
            Some("--check") => {
                check = Some(PathBuf::from(args.next().ok_or("--check needs a file")?));
            }
            Some("--tolerance") => {
                let t = args.next().ok_or("--tolerance needs a value")?;
                tolerance = t
                    .to_str()
                    .and_then(|t| t.parse::<f64>().ok())
                    .filter(|t| t.is_finite() && *t >= 0.0)
                    .ok_or_else(|| format!("--tolerance {}: not a number >= 0", t.display()))?;
            }
            _ if dir.is_none() => dir = Some(PathBuf::from(arg)),
            _ => return Err(format!("unexpected argument {}", arg.display())),
        }
    }
    Ok(Args {
        dir: dir.ok_or("missing the checkpoint directory")?,
        check,
        tolerance,
    })
}

/// A reference observation and its expected chunk.
struct Reference {
    state: Vec<f32>,
    env_state: Vec<f32>,
    images: Vec<Vec<f32>>,
    positions: Vec<f32>,
    velocities: Option<Vec<f32>>,
}

fn floats(v: &Value, what: &str) -> Result<Vec<f32>, String> {
    let flat: Vec<&Value> = match v.as_array() {
        Some(rows) if rows.iter().all(Value::is_array) => rows
            .iter()
            .flat_map(|r| r.as_array().into_iter().flatten())
            .collect(),
        Some(values) => values.iter().collect(),
        None => return Err(format!("`{what}` is not an array")),
    };
    flat.iter()
        .map(|x| x.as_f64().map(|x| x as f32))
        .collect::<Option<Vec<_>>>()
        .ok_or_else(|| format!("`{what}` holds a value that is not a number"))
}

fn read_reference(path: &PathBuf, policy: &ActPolicy) -> Result<Reference, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let v: Value = serde_json::from_str(&text)
        .map_err(|e| format!("{}: invalid JSON: {e}", path.display()))?;
    let images = policy
        .config()
        .cameras
        .iter()
        .map(|c| floats(&v["images"][&c.key], &format!("images.{}", c.key)))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Reference {
        state: floats(&v["state"], "state")?,
        env_state: match &v["env_state"] {
            Value::Null => Vec::new(),
            other => floats(other, "env_state")?,
        },
        images,
        positions: floats(&v["positions"], "positions")?,
        velocities: match &v["velocities"] {
            Value::Null => None,
            other => Some(floats(other, "velocities")?),
        },
    })
}

/// Largest `|a - b|`, or an error if the lengths differ.
fn max_abs_diff(a: &[f32], b: &[f32], what: &str) -> Result<f64, String> {
    if a.len() != b.len() {
        return Err(format!(
            "{what}: the reference has {} values, the policy {}",
            b.len(),
            a.len()
        ));
    }
    Ok(a.iter()
        .zip(b)
        .map(|(x, y)| f64::from((x - y).abs()))
        .fold(0.0, f64::max))
}

fn check(out: &ChunkPrediction<'_>, reference: &Reference, tolerance: f64) -> Result<(), String> {
    let dp = max_abs_diff(out.positions, &reference.positions, "positions")?;
    println!("positions: max |rust - reference| = {dp:.3e}");
    let dv = match &reference.velocities {
        Some(v) => {
            let dv = max_abs_diff(out.velocities, v, "velocities")?;
            println!("velocities: max |rust - reference| = {dv:.3e}");
            dv
        }
        None => 0.0,
    };
    if dp > tolerance || dv > tolerance {
        return Err(format!("above the tolerance {tolerance:e}"));
    }
    println!("parity within {tolerance:e}");
    Ok(())
}

fn run(args: &Args) -> Result<(), String> {
    let start = Instant::now();
    let mut policy = ActPolicy::load(&args.dir)
        .map_err(|e| format!("cannot load {}: {e}", args.dir.display()))?;
    let cfg = policy.config().clone();
    println!(
        "loaded in {:.2} s: state {}, action {}, chunk {}, cameras {:?}, environment state {:?}, velocities: {:?}, other outputs {:?}, {:.2} GFLOP/forward",
        start.elapsed().as_secs_f64(),
        cfg.state_dim,
        cfg.action_dim,
        cfg.chunk_size,
        cfg.cameras
            .iter()
            .map(|c| format!("{} {}x{}", c.key, c.height, c.width))
            .collect::<Vec<_>>(),
        cfg.env_state_dim,
        policy.velocity_source(),
        cfg.extra_outputs,
        policy.flops_per_forward() as f64 * 1e-9,
    );
    let reference = args
        .check
        .as_ref()
        .map(|path| read_reference(path, &policy))
        .transpose()?;
    let (state, env_state, images) = match &reference {
        Some(r) => (r.state.clone(), r.env_state.clone(), r.images.clone()),
        None => (
            vec![0.0_f32; cfg.state_dim],
            vec![0.5_f32; cfg.env_state_dim.unwrap_or(0)],
            cfg.cameras
                .iter()
                .map(|c| vec![0.5; 3 * c.height * c.width])
                .collect(),
        ),
    };
    let refs: Vec<&[f32]> = images.iter().map(Vec::as_slice).collect();
    let threads = policy.threads();
    let start = Instant::now();
    let out = policy
        .predict(&Observation {
            state: &state,
            env_state: &env_state,
            images: &refs,
        })
        .map_err(|e| format!("forward failed: {e}"))?;
    println!(
        "forward: {:.1} ms on {threads} thread(s)",
        start.elapsed().as_secs_f64() * 1e3,
    );
    if let Some(reference) = &reference {
        return check(&out, reference, args.tolerance);
    }
    for step in 0..out.steps {
        let row = step * out.action_dim..(step + 1) * out.action_dim;
        println!("step {step:2}: q {:?}", &out.positions[row.clone()]);
        println!("         qd {:?}", &out.velocities[row]);
    }
    Ok(())
}

fn main() -> ExitCode {
    let result = parse_args()
        .map_err(|e| {
            format!("{e}\nusage: act <checkpoint directory> [--check FILE [--tolerance T]]")
        })
        .and_then(|args| run(&args));
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{e}");
            ExitCode::FAILURE
        }
    }
}
