//! ACT forward on the paper-size model (one 3x240x320 camera, 14-dim state and action,
//! chunk 30, dim 512, FFN 3200, 4 + 1 layers): ms per forward, FLOP count, GFLOP/s, for
//! each matrix kernel (`LoadOptions::kernel` forced: the packed AVX-512 kernel, the
//! packed AVX2 kernel, the packed NEON kernel, faer's matrix multiply for every
//! product) with f32 weights and, for the packed kernels, with bf16 weights
//! (`LoadOptions::weights`), on two threads and on one (`ActPolicy::set_threads`), and
//! the ratios AVX2 / AVX-512 (issue 21 target: at most 1.3), AVX2 / faer (target:
//! below one) and bf16 / f32 on each packed kernel. A kernel the CPU lacks prints
//! `n/a`. (Run it on the machine itself: under emulation, qemu for aarch64, the times
//! mean nothing.)
//!
//! The weights are the deterministic fixture weights (rebuilt into a LeRobot checkpoint
//! directory in the temp dir), the input the fixture's observation. The kernels are
//! timed in interleaved rounds, so that load from other processes on a shared machine
//! falls on all of them alike. The PyTorch / ONNX Runtime figures of issue 7 are quoted,
//! not measured here.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

#[path = "../tests/act_common/mod.rs"]
mod act_common;

use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use tonav_policy::act::{ActPolicy, KernelChoice, LoadOptions, Observation, WeightPrecision};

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

/// Wall ms of each of `n` forwards, and CPU ms per forward over them.
fn time_ms(policy: &mut ActPolicy, obs: &Observation<'_>, n: usize) -> (Vec<f64>, Option<f64>) {
    let cpu0 = cpu_seconds();
    let t: Vec<f64> = (0..n)
        .map(|_| {
            let start = Instant::now();
            std::hint::black_box(policy.predict(obs).unwrap().positions[0]);
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    let cpu = cpu0
        .zip(cpu_seconds())
        .map(|(a, b)| (b - a) * 1e3 / n as f64);
    (t, cpu)
}

/// Rounds of interleaved timing, and forwards per kernel per round, on 2 and 1 threads:
/// short turns, so that a burst of load from other processes falls on every kernel.
const ROUNDS: usize = 16;
const PER_ROUND: [usize; 2] = [2, 1];

/// One kernel's timings on (2, 1) threads: (median ms, best ms, CPU ms per forward).
type Timings = [(f64, f64, Option<f64>); 2];

/// A kernel and the precision of its packed weights.
type Config = (KernelChoice, WeightPrecision);

fn precision_name(w: WeightPrecision) -> &'static str {
    match w {
        WeightPrecision::Bf16 => "bf16",
        _ => "f32",
    }
}

fn ratio(a: Option<f64>, b: Option<f64>) -> String {
    a.zip(b)
        .map_or_else(|| "n/a".into(), |(a, b)| format!("{:.2}x", a / b))
}

fn bench(c: &mut Criterion) {
    let dir = act_common::checkpoint(
        act_common::FIXTURE_FULL,
        "bench",
        "model.safetensors.header.json",
        None,
        |_| {},
    );
    let r = act_common::reference(act_common::FIXTURE_FULL);
    let (state, img) = act_common::observation(&r);
    let images = [img.as_slice()];
    let obs = Observation {
        state: &state,
        env_state: &[],
        images: &images,
    };
    let load = || {
        std::fs::read_to_string("/proc/loadavg")
            .unwrap_or_default()
            .trim()
            .to_owned()
    };
    // Every kernel with f32 weights, then every packed one with bf16 weights.
    let configs = act_common::KERNELS
        .into_iter()
        .map(|k| (k, WeightPrecision::F32))
        .chain(
            act_common::KERNELS
                .into_iter()
                .filter(|&k| k != KernelChoice::Faer)
                .map(|k| (k, WeightPrecision::Bf16)),
        );
    let mut policies: Vec<(Config, Option<ActPolicy>)> = configs
        .map(|(kernel, weights)| {
            let mut options = LoadOptions::default();
            options.kernel = kernel;
            options.weights = weights;
            let policy = ActPolicy::load_with(&dir, &options).ok();
            if let Some(p) = &policy {
                assert_eq!((p.kernel(), p.weight_precision()), (kernel, weights));
            }
            ((kernel, weights), policy)
        })
        .collect();
    let flops = policies
        .iter()
        .find_map(|(_, p)| p.as_ref())
        .map_or(0.0, |p| p.flops_per_forward() as f64);
    let load_before = load();
    // Wall ms of every forward, per kernel and thread count; CPU ms per forward.
    let mut walls = vec![[Vec::new(), Vec::new()]; policies.len()];
    let mut cpus = vec![[Vec::new(), Vec::new()]; policies.len()];
    for (t, threads) in [2, 1].into_iter().enumerate() {
        for (_, policy) in &mut policies {
            if let Some(p) = policy {
                p.set_threads(threads).unwrap();
                assert_eq!(p.threads(), threads);
            }
        }
        for _ in 0..ROUNDS {
            for (i, (_, policy)) in policies.iter_mut().enumerate() {
                if let Some(p) = policy {
                    let (w, cpu) = time_ms(p, &obs, PER_ROUND[t]);
                    walls[i][t].extend(w);
                    cpus[i][t].extend(cpu);
                }
            }
        }
    }
    let load_after = load();
    let timings: Vec<Option<Timings>> = policies
        .iter()
        .enumerate()
        .map(|(i, (_, p))| {
            p.as_ref().map(|_| {
                core::array::from_fn(|t| {
                    let mut w = walls[i][t].clone();
                    w.sort_by(f64::total_cmp);
                    let cpu = (!cpus[i][t].is_empty())
                        .then(|| cpus[i][t].iter().sum::<f64>() / cpus[i][t].len() as f64);
                    (w[w.len() / 2], w[0], cpu)
                })
            })
        })
        .collect();
    println!(
        "act full-size forward: {:.3} GFLOP; median of {} forwards on 2 threads, {} on 1, \
         kernels interleaved; loadavg before {load_before}, after {load_after}",
        flops * 1e-9,
        ROUNDS * PER_ROUND[0],
        ROUNDS * PER_ROUND[1],
    );
    println!(
        "{:<11} | {:>9} {:>8} {:>9} {:>8} | {:>9} {:>8} {:>9} {:>8}",
        "kernel", "2t ms", "best", "CPU ms", "GFLOP/s", "1t ms", "best", "CPU ms", "GFLOP/s"
    );
    for (((kernel, weights), _), t) in policies.iter().zip(&timings) {
        let name = format!("{kernel:?} {}", precision_name(*weights));
        match t {
            Some(t) => {
                let cols: Vec<String> = t
                    .iter()
                    .map(|&(ms, best, cpu)| {
                        format!(
                            "{ms:>9.1} {best:>8.1} {:>9} {:>8.1}",
                            fmt_ms(cpu),
                            flops / ms * 1e-6
                        )
                    })
                    .collect();
                println!("{name:<11} | {} | {}", cols[0], cols[1]);
            }
            None => println!("{name:<11} | n/a: not on this CPU"),
        }
    }
    let median_of = |config: Config, t: usize| {
        policies
            .iter()
            .zip(&timings)
            .find(|((c, _), _)| *c == config)
            .and_then(|(_, tm)| tm.map(|tm| tm[t].0))
    };
    let median = |kernel: KernelChoice, t: usize| median_of((kernel, WeightPrecision::F32), t);
    let (avx512, avx2, faer) = (KernelChoice::Avx512, KernelChoice::Avx2, KernelChoice::Faer);
    println!(
        "ratios of medians: AVX2 / AVX-512 {} (2 threads), {} (1 thread), target <= 1.3x; \
         AVX2 / faer {} (2 threads), {} (1 thread), target < 1x; 1 thread / 2 threads \
         (AVX2) {}; issue 7 target 35 ms (ONNX Runtime), PyTorch eager 55-64 ms (quoted)",
        ratio(median(avx2, 0), median(avx512, 0)),
        ratio(median(avx2, 1), median(avx512, 1)),
        ratio(median(avx2, 0), median(faer, 0)),
        ratio(median(avx2, 1), median(faer, 1)),
        ratio(median(avx2, 1), median(avx2, 0)),
    );
    for kernel in [avx512, avx2, KernelChoice::Neon] {
        let bf16 = |t| median_of((kernel, WeightPrecision::Bf16), t);
        println!(
            "ratios of medians, bf16 / f32 weights, {kernel:?} kernel: {} (2 threads), {} \
             (1 thread)",
            ratio(bf16(0), median(kernel, 0)),
            ratio(bf16(1), median(kernel, 1)),
        );
    }
    drop(policies);
    let mut policy = ActPolicy::load(&dir).unwrap();
    policy.set_threads(2).unwrap();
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
