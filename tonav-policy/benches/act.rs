//! ACT forward on the paper-size model (one 3x240x320 camera, 14-dim state and action,
//! chunk 30, dim 512, FFN 3200, 4 + 1 layers): ms per forward, FLOP count, GFLOP/s.
//!
//! The weights are the deterministic fixture weights (rebuilt into a LeRobot checkpoint
//! directory in the temp dir), the input the fixture's observation. Two baselines run in
//! the same process: the same forward with every product on faer's row-major path
//! (`LoadOptions::pack_weights = false`, what CPUs without AVX-512F run), and on the
//! calling thread alone (`ActPolicy::set_threads(1)`); the printed ratios are the gains
//! from the packed AVX-512 kernel and from the worker thread. The PyTorch / ONNX Runtime
//! figures of issue 7 are quoted, not measured here.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

#[path = "../tests/act_common/mod.rs"]
mod act_common;

use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use tonav_policy::act::{ActPolicy, LoadOptions, Observation};

/// User + system CPU time of this process so far, s (Linux `/proc/self/stat`, in clock
/// ticks of 1/100 s); `None` elsewhere. Less sensitive than wall time to other
/// processes competing for the cores.
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let fields: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

fn fmt_ms(ms: Option<f64>) -> String {
    ms.map_or_else(|| "n/a".into(), |v| format!("{v:.1}"))
}

/// Median and best wall ms of `n` forwards, and CPU ms per forward over them.
fn time_ms(policy: &mut ActPolicy, obs: &Observation<'_>, n: usize) -> (f64, f64, Option<f64>) {
    let cpu0 = cpu_seconds();
    let mut t: Vec<f64> = (0..n)
        .map(|_| {
            let start = Instant::now();
            std::hint::black_box(policy.predict(obs).unwrap().positions[0]);
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    let cpu = cpu0
        .zip(cpu_seconds())
        .map(|(a, b)| (b - a) * 1e3 / n as f64);
    t.sort_by(f64::total_cmp);
    (t[n / 2], t[0], cpu)
}

fn bench(c: &mut Criterion) {
    let dir = act_common::checkpoint(
        act_common::FIXTURE_FULL,
        "bench",
        "model.safetensors.header.json",
        None,
        |_| {},
    );
    let mut policy = ActPolicy::load(&dir).unwrap();
    let r = act_common::reference(act_common::FIXTURE_FULL);
    let (state, img) = act_common::observation(&r);
    let images = [img.as_slice()];
    let obs = Observation {
        state: &state,
        images: &images,
    };
    let flops = policy.flops_per_forward() as f64;
    let load = || {
        std::fs::read_to_string("/proc/loadavg")
            .unwrap_or_default()
            .trim()
            .to_owned()
    };
    let load_before = load();
    policy.set_threads(2).unwrap();
    let threads = policy.threads();
    let (ms, best, cpu) = time_ms(&mut policy, &obs, 31);
    policy.set_threads(1).unwrap();
    let (ms_1t, best_1t, cpu_1t) = time_ms(&mut policy, &obs, 15);
    policy.set_threads(2).unwrap();
    let mut options = LoadOptions::default();
    options.pack_weights = false;
    let mut faer_only = ActPolicy::load_with(&dir, &options).unwrap();
    faer_only.set_threads(threads).unwrap();
    let (ms_faer, best_faer, cpu_faer) = time_ms(&mut faer_only, &obs, 31);
    drop(faer_only);
    println!(
        "act full-size forward: {:.3} GFLOP; {threads} threads: median {ms:.1} ms of 31 = \
         {:.1} GFLOP/s, best {best:.1} ms (CPU {} ms/forward); baseline faer only, \
         {threads} threads: median {ms_faer:.1} ms of 31 = {:.1} GFLOP/s, best \
         {best_faer:.1} ms (CPU {} ms/forward), ratio {:.2}x; baseline 1 thread: median \
         {ms_1t:.1} ms of 15 = {:.1} GFLOP/s, best {best_1t:.1} ms (CPU {} ms/forward), \
         ratio {:.2}x; loadavg before {load_before}, after {}; \
         issue 7 target 35 ms (ONNX Runtime), PyTorch eager 55-64 ms (quoted)",
        flops * 1e-9,
        flops / ms * 1e-6,
        fmt_ms(cpu),
        flops / ms_faer * 1e-6,
        fmt_ms(cpu_faer),
        ms_faer / ms,
        flops / ms_1t * 1e-6,
        fmt_ms(cpu_1t),
        ms_1t / ms,
        load(),
    );
    c.bench_function("act_forward_full_size", |b| {
        b.iter(|| std::hint::black_box(policy.predict(&obs).unwrap().positions[0]));
    });
    std::fs::remove_dir_all(dir).unwrap();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10).measurement_time(Duration::from_secs(5));
    targets = bench
}
criterion_main!(benches);
