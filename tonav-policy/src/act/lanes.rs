//! Row reductions, `exp` and `erf` over 16 independent lanes, so the compiler vectorises them:
//! a plain `iter().sum()` adds one value at a time (floating-point addition is not
//! reassociated), and `f32::exp` is a scalar library call per value. Both dominated
//! LayerNorm and softmax in the forward (about 2 ms of it) before this module.
//!
//! [`vectorised!`] compiles a function's body for AVX2 + FMA, used when the CPU has
//! them. The crate is built for the baseline x86-64 target (SSE2: 4 lanes, no FMA, no
//! rounding instruction), and a closure handed to a `#[target_feature]` function is
//! not reliably inlined into it (the softmax closure under pulp's `V3::vectorize` was
//! compiled, and ran, as SSE2 code); the macro's body is an `#[inline(always)]`
//! function with named arguments, which is.
#![allow(unsafe_code)]

/// Defines `fn name(args) { body }` that runs `body` compiled for AVX2 + FMA when the
/// CPU has them and as baseline code otherwise. Arguments are plain `name: Type` (no
/// generics, no `self`, elided lifetimes only); the function returns `()`.
macro_rules! vectorised {
    ($(#[$attr:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
        $(#[$attr])*
        $vis fn $name($($arg: $ty),*) {
            #[inline(always)]
            fn imp($($arg: $ty),*) $body
            #[cfg(target_arch = "x86_64")]
            {
                #[allow(unsafe_code)]
                #[target_feature(enable = "avx2,fma")]
                unsafe fn v3($($arg: $ty),*) {
                    imp($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                {
                    // SAFETY: the CPU has the features `v3` is compiled for.
                    #[allow(unsafe_code)]
                    unsafe {
                        v3($($arg),*);
                    }
                    return;
                }
            }
            imp($($arg),*)
        }
    };
}
pub(super) use vectorised;

/// Lanes per accumulator (one AVX-512 register of f32).
const W: usize = 16;

/// `sum(f(v))` over `x`, accumulated in [`W`] lanes.
#[inline(always)]
pub(super) fn sum_by(x: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    let mut acc = [0.0_f32; W];
    let mut chunks = x.chunks_exact(W);
    for c in &mut chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a += f(v);
        }
    }
    let tail: f32 = chunks.remainder().iter().map(|&v| f(v)).sum();
    acc.iter().sum::<f32>() + tail
}

/// The largest value of `x` (`-inf` when empty; NaN values are skipped).
#[inline(always)]
pub(super) fn max(x: &[f32]) -> f32 {
    let mut acc = [f32::NEG_INFINITY; W];
    let mut chunks = x.chunks_exact(W);
    for c in &mut chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a = a.max(v);
        }
    }
    let tail = chunks
        .remainder()
        .iter()
        .copied()
        .fold(f32::NEG_INFINITY, f32::max);
    acc.iter().copied().fold(tail, f32::max)
}

/// `e^x` to within 2 ulp for `x` in `[-87, 88]`, 0 below (Cephes' `expf`: `x = n ln 2 +
/// r`, a degree-5 polynomial for `e^r` on `|r| <= ln 2 / 2`, and `2^n` from the
/// exponent bits). Branch-free, so loops over it vectorise.
#[inline(always)]
pub(super) fn exp(x: f32) -> f32 {
    const LOG2E: f32 = core::f32::consts::LOG2_E;
    // ln 2 split so that `n * LN2_HI` is exact.
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    const P: [f32; 6] = [
        1.987_569_1e-4,
        1.398_2e-3,
        8.333_452e-3,
        4.166_579_6e-2,
        1.666_666_5e-1,
        5e-1,
    ];
    // Round to nearest by adding and subtracting 1.5 * 2^23 (no `round` instruction
    // needed: SSE2 has none, so `f32::round` would be a library call per value).
    const ROUND: f32 = 12_582_912.0;
    let xc = x.clamp(-87.0, 88.0);
    let n = (xc * LOG2E + ROUND) - ROUND;
    let r = xc - n * LN2_HI - n * LN2_LO;
    let mut p = P[0];
    for c in &P[1..] {
        p = p * r + c;
    }
    let e_r = p * r * r + r + 1.0;
    // 2^n for n in [-126, 127]: the biased exponent alone.
    // 2^n from the exponent bits; `n + 127 + ROUND` holds `n + 127` in its low
    // mantissa bits (integer arithmetic only: `as i32` would be a saturating scalar
    // conversion).
    let biased = (n + 127.0 + ROUND).to_bits().wrapping_sub(ROUND.to_bits());
    let scale = f32::from_bits(biased << 23);
    if x < -87.0 { 0.0 } else { e_r * scale }
}

/// `erf(x)` to within 8.2e-8 (1.4 ulp) of the exact value; `±1` beyond `|x| = 4`
/// (where erf rounds to `±1` in f32), NaN for NaN. Branch-free, so loops over it
/// vectorise: both forms are computed and one selected.
///
/// Below `|x| = 0.9`, `x + x r(x²)` with `r` a degree-6 fit of `erf(x) / x - 1`;
/// from there, `1 - e^q(|x|)` with the sign of `x` and `q` a degree-7 fit of
/// `ln erfc(|x|)` on `[0.9, 4]` (weighted least-squares fits, mpmath reference, f32
/// coefficients). The bound is the largest error over every f32 in `[0, 4.5]`, measured
/// against an f64 erf; about half of it is the rounding of `q` and of [`exp`].
#[inline(always)]
pub(super) fn erf(x: f32) -> f32 {
    const CUT: f32 = 0.9;
    const R: [f32; 7] = [
        0.128_379_17,
        -0.376_126_3,
        0.112_836_555,
        -0.026_858_015,
        0.005_198_789_3,
        -0.000_812_603_8,
        8.326_157e-5,
    ];
    const Q: [f32; 8] = [
        0.000_170_541_87,
        -1.129_495_1,
        -0.633_386_73,
        -0.108_236_514,
        0.025_091_428,
        -0.004_160_501,
        0.000_432_297_7,
        -2.090_91e-5,
    ];
    let a = x.abs();
    let s = x * x;
    let mut r = R[6];
    for c in R[..6].iter().rev() {
        r = r * s + c;
    }
    let small = x + x * r;
    // `clamp` keeps NaN.
    let t = a.clamp(CUT, 4.0);
    let mut q = Q[7];
    for c in Q[..7].iter().rev() {
        q = q * t + c;
    }
    let large = (1.0 - exp(q)).copysign(x);
    if a < CUT { small } else { large }
}

/// PyTorch's exact GELU (`F.gelu`, `approximate="none"`), in its CPU form:
/// `x / 2 (1 + erf(x / sqrt 2))`.
#[inline(always)]
pub(super) fn gelu(x: f32) -> f32 {
    x * 0.5 * (1.0 + erf(x * core::f32::consts::FRAC_1_SQRT_2))
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    proptest! {
        /// Within 2 ulp (relative 2.4e-7) of the correctly rounded value.
        #[test]
        fn exp_matches_f64(x in -87.0_f32..88.0) {
            let want = f64::from(x).exp();
            let got = f64::from(super::exp(x));
            prop_assert!((got - want).abs() <= 2.4e-7 * want, "{x}: {got} vs {want}");
        }

        /// Sums and maxima of any length (tails included) equal the plain ones (sums
        /// to rounding).
        #[test]
        fn reductions_match_the_plain_ones(x in proptest::collection::vec(-1e3_f32..1e3, 0..100)) {
            let want: f64 = x.iter().map(|&v| f64::from(v) * f64::from(v)).sum();
            let got = f64::from(super::sum_by(&x, |v| v * v));
            prop_assert!((got - want).abs() <= 1e-5 * want.max(1.0));
            let m = x.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            prop_assert_eq!(super::max(&x), m);
        }
    }

    /// erf in f64 to about 1e-15 relative (Abramowitz and Stegun 7.1.6: a series of
    /// terms of one sign, so no cancellation).
    fn erf_f64(x: f64) -> f64 {
        let (mut term, mut sum) = (x, x);
        for n in 1..400 {
            term *= 2.0 * x * x / f64::from(2 * n + 1);
            sum += term;
            if term.abs() < 1e-17 * sum.abs() {
                break;
            }
        }
        2.0 / core::f64::consts::PI.sqrt() * (-x * x).exp() * sum
    }

    proptest! {
        /// Within 8.2e-8 of the exact value, and within 2 f32 epsilons relative.
        #[test]
        fn erf_matches_f64(x in -6.0_f32..6.0) {
            let want = erf_f64(f64::from(x));
            let got = f64::from(super::erf(x));
            let tol = (2.0 * f64::from(f32::EPSILON) * want.abs()).clamp(1e-38, 8.2e-8);
            prop_assert!((got - want).abs() <= tol, "{x}: {got} vs {want}");
        }

        /// GELU within a few f32 roundings of `x Φ(x)` in f64.
        #[test]
        fn gelu_matches_f64(x in -12.0_f32..12.0) {
            let x64 = f64::from(x);
            let want = 0.5 * x64 * (1.0 + erf_f64(x64 / 2.0_f64.sqrt()));
            let got = f64::from(super::gelu(x));
            prop_assert!((got - want).abs() <= 2.5e-7 * want.abs().max(1.0), "{x}: {got} vs {want}");
        }
    }

    #[test]
    fn erf_edges() {
        // A grid of step 1e-5 on [0, 4] (both forms and where they meet).
        let mut worst = 0.0_f64;
        for i in 0..=400_000 {
            let x = i as f32 * 1e-5;
            let d = (f64::from(super::erf(x)) - erf_f64(f64::from(x))).abs();
            worst = worst.max(d);
            assert_eq!(super::erf(-x), -super::erf(x), "odd at {x}");
        }
        assert!(worst <= 8.2e-8, "{worst}");
        assert_eq!(super::erf(0.0), 0.0);
        assert_eq!(super::erf(4.0), 1.0);
        assert_eq!(super::erf(1e30), 1.0);
        assert_eq!(super::erf(f32::NEG_INFINITY), -1.0);
        assert!(super::erf(f32::NAN).is_nan());
        let tiny = super::erf(1e-30);
        assert!((tiny / 1e-30 - 2.0 / core::f32::consts::PI.sqrt()).abs() < 1e-6);
        assert_eq!(super::gelu(0.0), 0.0);
        assert_eq!(super::gelu(-20.0), 0.0);
        assert_eq!(super::gelu(20.0), 20.0);
    }

    #[test]
    fn exp_edges() {
        assert_eq!(super::exp(0.0), 1.0);
        assert_eq!(super::exp(-1e4), 0.0);
        assert_eq!(super::exp(f32::NEG_INFINITY), 0.0);
        assert!(super::exp(-87.0) > 0.0);
    }
}
