//! Counts heap allocations of `ActPolicy::predict` after load (buffers are sized at load
//! by a forward on zeros), on one thread and on two (the policy's own worker thread; the
//! counting allocator sees every thread of the process), with each packed kernel this CPU
//! has (AVX-512, AVX2; forced) and with every product on faer's row-major path;
//! post-norm ReLU and pre-norm GELU transformers.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod act_common;

use tonav_policy::act::{ActPolicy, KernelChoice, LoadOptions, Observation};

/// Allocations of `FORWARDS` forwards after load and one more forward.
fn allocations(fixture: &str, tag: &str, threads: usize, kernel: KernelChoice) -> usize {
    let dir = act_common::checkpoint(fixture, tag, "model.safetensors.header.json", None, |_| {});
    let mut options = LoadOptions::default();
    options.kernel = kernel;
    let mut policy = ActPolicy::load_with(&dir, &options).unwrap();
    assert_eq!(policy.kernel(), kernel);
    policy.set_threads(threads).unwrap();
    assert_eq!(policy.threads(), threads);
    let r = act_common::reference(fixture);
    let (state, images) = act_common::observation_images(&r);
    let images: Vec<&[f32]> = images.iter().map(Vec::as_slice).collect();
    let obs = Observation {
        state: &state,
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
/// (One test, so that no other test thread allocates while this one counts.)
#[test]
fn predict_does_not_allocate_after_load_on_one_or_two_threads() {
    let mut configs: Vec<(usize, KernelChoice)> = act_common::available_kernels()
        .into_iter()
        .filter(|&k| k != KernelChoice::Faer)
        .flat_map(|k| [(1, k), (2, k)])
        .collect();
    configs.push((2, KernelChoice::Faer));
    let mut counts = Vec::new();
    for &(threads, kernel) in &configs {
        for (fixture, tag) in [
            (act_common::FIXTURE, "alloc-small"),
            (act_common::FIXTURE_FULL, "alloc-full"),
            (act_common::FIXTURE_PRENORM, "alloc-prenorm"),
        ] {
            let n = allocations(
                fixture,
                &format!("{tag}-{threads}-{kernel:?}"),
                threads,
                kernel,
            );
            eprintln!(
                "{tag}, {threads} thread(s), {kernel:?}: {n} allocations in {FORWARDS} \
                 forwards"
            );
            counts.push(n);
        }
    }
    assert_eq!(counts, vec![0; 3 * configs.len()]);
}
