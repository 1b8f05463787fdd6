//! Counts heap allocations of `ActPolicy::predict` after load (buffers are sized at load
//! by a forward on zeros), on one thread and on two (the policy's own worker thread; the
//! counting allocator sees every thread of the process), with each packed kernel this CPU
//! has (AVX-512, AVX2, NEON; forced), with f32 and with bf16 weights, and, on x86-64,
//! with every product on faer's row-major path; post-norm ReLU and pre-norm GELU
//! transformers, and a camera-free checkpoint with an environment state. (On aarch64 faer's matrix multiply, the `gemm` crate's, allocates its
//! packing buffers on every product: `KernelChoice::Faer` is not counted there, and the
//! NEON kernel, which runs every product of the forward, is.)
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod act_common;

use tonav_policy::act::{ActPolicy, KernelChoice, LoadOptions, Observation, WeightPrecision};

/// Allocations of `FORWARDS` forwards after load and one more forward.
fn allocations(
    fixture: &str,
    tag: &str,
    threads: usize,
    (kernel, weights): (KernelChoice, WeightPrecision),
) -> usize {
    let dir = act_common::checkpoint(fixture, tag, "model.safetensors.header.json", None, |_| {});
    let mut options = LoadOptions::default();
    options.kernel = kernel;
    options.weights = weights;
    let mut policy = ActPolicy::load_with(&dir, &options).unwrap();
    assert_eq!(policy.kernel(), kernel);
    assert_eq!(policy.weight_precision(), weights);
    policy.set_threads(threads).unwrap();
    assert_eq!(policy.threads(), threads);
    let r = act_common::reference(fixture);
    let (state, images) = act_common::observation_images(&r);
    let env_state = act_common::env_state(&r);
    let images: Vec<&[f32]> = images.iter().map(Vec::as_slice).collect();
    let obs = Observation {
        state: &state,
        env_state: &env_state,
        images: &images,
    };
    policy.predict(&obs).unwrap();
    let before = tonav_testkit::allocations();
    let mut checksum = 0.0;
    for _ in 0..FORWARDS {
        checksum += policy.predict(&obs).unwrap().positions[0];
    }
    let after = tonav_testkit::allocations();
    assert!(checksum.is_finite());
    std::fs::remove_dir_all(dir).unwrap();
    after - before
}

/// Forwards counted per configuration.
const FORWARDS: usize = 5;

/// `predict` allocates nothing after load, single-threaded and with the worker thread.
/// A `harness = false` test (its own `main`): no other thread of the process allocates
/// while this one counts. It ends with `act_alloc: ok` or panics (exit status 101).
fn main() {
    let mut configs: Vec<(usize, (KernelChoice, WeightPrecision))> =
        act_common::available_kernels()
            .into_iter()
            .filter(|&k| k != KernelChoice::Faer)
            .flat_map(|k| {
                [WeightPrecision::F32, WeightPrecision::Bf16]
                    .into_iter()
                    .flat_map(move |w| [(1, (k, w)), (2, (k, w))])
            })
            .collect();
    if cfg!(target_arch = "x86_64") {
        configs.push((2, (KernelChoice::Faer, WeightPrecision::F32)));
    } else {
        eprintln!("KernelChoice::Faer not counted: faer's matrix multiply allocates here");
    }
    assert!(
        configs.len() >= 4,
        "a packed kernel runs on every CPU this is tested on"
    );
    let mut fixtures = act_common::forward_fixtures("alloc");
    fixtures.push((act_common::FIXTURE_ENV, "alloc-env".to_owned()));
    let mut counts = Vec::new();
    for &(threads, kernel) in &configs {
        for (fixture, tag) in &fixtures {
            let n = allocations(
                fixture,
                &format!("{tag}-{threads}-{:?}-{:?}", kernel.0, kernel.1),
                threads,
                kernel,
            );
            eprintln!(
                "{tag}, {threads} thread(s), {:?} {:?}: {n} allocations in {FORWARDS} \
                 forwards",
                kernel.0, kernel.1
            );
            counts.push(n);
        }
    }
    assert_eq!(counts, vec![0; fixtures.len() * configs.len()]);
    println!(
        "act_alloc: ok ({} configurations, no allocation after load)",
        counts.len()
    );
}
