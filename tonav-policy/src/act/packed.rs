//! Matrix products against weights packed once at load.
//!
//! Every product of the forward multiplies activations (row-major, rows = pixels,
//! Winograd tiles or tokens) by a weight matrix that never changes. A general GEMM
//! repacks that matrix into its own panel layout on every call, which for the
//! transformer and the deep layers (each weight used by 20–82 rows) costs as much as
//! the arithmetic and pulls every weight through the caches twice. Here the weights are
//! packed at load into column panels of the kernel's width (`nr`), each `[k][nr]`
//! contiguous and 64-byte aligned, so a product streams each panel once, sequentially,
//! and the kernel accumulates a `rows x nr` tile of the result in registers over the
//! whole `k` before applying the bias, residual and ReLU on the way out (no second
//! pass).
//!
//! There are three hand-written tile kernels, picked at load ([`Kernel`]):
//! - AVX-512F: 32-column panels, 12 x 32 accumulators in 24 `zmm` registers;
//! - AVX2 + FMA: 16-column panels, 6 x 16 accumulators in 12 of the 16 `ymm`
//!   registers (two for the panel row, one for the broadcast);
//! - NEON (aarch64): 16-column panels, 6 x 16 accumulators in 24 of the 32 128-bit
//!   registers (four for the panel row, one for the left-hand value, multiplied by
//!   element: `fmla v.4s, v.4s, v.s[0]`).
//!
//! All broadcast the left-hand side once per row and step and prefetch the next panel
//! into L2 while the current one is used. On x86-64 a layer packs its weights for the
//! chosen kernel when they are at least as large as the activations they multiply (the
//! early convolutions, thousands of pixels by 64–128 channels, stay with faer, whose
//! kernels are a little faster there); every other product, and all of them with
//! [`Kernel::Faer`], is faer's, on the row-major weights ([`Weights`]). With the NEON
//! kernel every layer is packed and the attention's products run on this module's NEON
//! loops ([`attention_product`]): on aarch64 faer's matrix multiply is the `gemm`
//! crate's, which allocates its packing buffers on every product above 16^3
//! multiply-adds, and the forward is to allocate nothing.
//!
//! Packed weights are stored as f32 or, opt-in ([`super::WeightPrecision::Bf16`]), as
//! bf16 (the upper 16 bits of the f32, rounded to nearest even: [`Bf16`]), half the
//! bytes streamed per forward. The kernels widen each bf16 panel row to f32 as they load
//! it (a shift left by 16 bits: AVX2 `vpmovzxwd` + `vpslld`, AVX-512 the same on 16
//! lanes, NEON `ushll`) and accumulate in f32 as for f32 weights; the activations stay
//! f32. (AVX512-BF16's `vdpbf16ps` is not used: it would round the activations to bf16
//! too, and no CPU at hand has it to test it on.)
//!
//! This module, [`super::team`] and [`super::lanes`] are the crate's only `unsafe`
//! code: the kernels read their operands through raw pointers, after the safe entry
//! point has checked every bound they rely on and that the CPU has the instructions they
//! are compiled for.
#![allow(unsafe_code)]

use core::ops::Range;

use faer::reborrow::ReborrowMut;
use faer::{ContiguousFwd, MatMut, MatRef};

use super::WeightPrecision;
use super::lanes::vectorised;
use super::net::matmul;

/// Widest packed panel (the AVX-512 kernel's): row-major splits stay on its multiples.
const NR_MAX: usize = 32;
/// Alignment of every panel, in bytes (one cache line).
const ALIGN_BYTES: usize = 64;
/// Rows of the inner dimension per block: one tile's slice of the left-hand side (at
/// most 12 x 256 values) and of a panel (256 x 32 or 256 x 16) fit in L1 together.
const KC: usize = 256;

/// The matrix kernel of a policy, decided at load (see `LoadOptions::kernel`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Kernel {
    /// Packed weights, the AVX-512F tile kernel.
    Avx512,
    /// Packed weights, the AVX2 + FMA tile kernel.
    Avx2,
    /// Packed weights (every layer's), the NEON tile kernel (aarch64).
    Neon,
    /// Row-major weights, faer's matrix multiply for every product.
    Faer,
}

impl Kernel {
    /// Every kernel, fastest first.
    #[cfg(test)]
    pub(super) const ALL: [Self; 4] = [Self::Avx512, Self::Avx2, Self::Neon, Self::Faer];

    /// The fastest kernel this CPU runs (on aarch64 NEON, which every aarch64 CPU has).
    pub(super) fn best() -> Self {
        [Self::Avx512, Self::Avx2, Self::Neon]
            .into_iter()
            .find(|k| k.missing_feature().is_none())
            .unwrap_or(Self::Faer)
    }

    /// The first CPU feature the kernel needs that this CPU lacks (`None`: it runs here).
    pub(super) fn missing_feature(self) -> Option<&'static str> {
        let needs: &[&'static str] = match self {
            Self::Avx512 => &["avx512f"],
            Self::Avx2 => &["avx2", "fma"],
            Self::Neon => &["neon"],
            Self::Faer => &[],
        };
        needs.iter().copied().find(|&f| !has_feature(f))
    }

    /// The packed tile kernel (`None` for faer).
    fn simd(self) -> Option<Simd> {
        match self {
            Self::Avx512 => Some(Simd::Avx512),
            Self::Avx2 => Some(Simd::Avx2),
            Self::Neon => Some(Simd::Neon),
            Self::Faer => None,
        }
    }
}

/// Whether this CPU has the feature `f` (one of the names [`Kernel`] uses: x86-64's
/// `avx512f`, `avx2`, `fma`, aarch64's `neon`); false for another architecture's.
fn has_feature(f: &str) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        match f {
            "avx512f" => std::arch::is_x86_feature_detected!("avx512f"),
            "avx2" => std::arch::is_x86_feature_detected!("avx2"),
            "fma" => std::arch::is_x86_feature_detected!("fma"),
            _ => false,
        }
    }
    #[cfg(target_arch = "aarch64")]
    {
        match f {
            "neon" => std::arch::is_aarch64_feature_detected!("neon"),
            _ => false,
        }
    }
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    {
        let _ = f;
        false
    }
}

/// How a layer's weights are stored and multiplied: the kernel and, for the packed
/// kernels, the precision of the packed weights.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Pack {
    pub(super) kernel: Kernel,
    pub(super) precision: WeightPrecision,
}

impl Pack {
    /// Row-major f32 weights, faer's products.
    pub(super) const FAER: Self = Self {
        kernel: Kernel::Faer,
        precision: WeightPrecision::F32,
    };

    /// `kernel` with f32 weights.
    #[cfg(test)]
    pub(super) const fn f32(kernel: Kernel) -> Self {
        Self {
            kernel,
            precision: WeightPrecision::F32,
        }
    }
}

/// A packed tile kernel: its panel width and tile height.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Simd {
    Avx512,
    Avx2,
    Neon,
}

impl Simd {
    /// Columns per panel.
    const fn nr(self) -> usize {
        match self {
            Self::Avx512 => 32,
            Self::Avx2 | Self::Neon => 16,
        }
    }

    /// Rows per tile.
    const fn mr(self) -> usize {
        match self {
            Self::Avx512 => 12,
            Self::Avx2 | Self::Neon => 6,
        }
    }

    fn kernel(self) -> Kernel {
        match self {
            Self::Avx512 => Kernel::Avx512,
            Self::Avx2 => Kernel::Avx2,
            Self::Neon => Kernel::Neon,
        }
    }

    /// Whether every layer's weights are packed for this kernel, whatever their size
    /// against the activations' (NEON: faer's products allocate on aarch64).
    const fn packs_all(self) -> bool {
        matches!(self, Self::Neon)
    }
}

/// What is applied to each result value by the kernel that computed it:
/// `y = act(x + bias[col] + residual[row, col])`.
#[derive(Clone, Copy, Default)]
pub(super) struct Epilogue<'a> {
    /// Per output column (`None`: no bias).
    pub(super) bias: Option<&'a [f32]>,
    /// Row-major, the output's shape.
    pub(super) residual: Option<MatRef<'a, f32>>,
    pub(super) relu: bool,
}

impl<'a> Epilogue<'a> {
    pub(super) fn bias(bias: &'a [f32]) -> Self {
        Self {
            bias: Some(bias),
            ..Self::default()
        }
    }

    /// The epilogue of rows `r0..r0 + n`.
    pub(super) fn subrows(self, r0: usize, n: usize) -> Self {
        Self {
            residual: self.residual.map(|res| res.subrows(r0, n)),
            ..self
        }
    }

    /// The epilogue of columns `c0..c0 + n`.
    pub(super) fn subcols(self, c0: usize, n: usize) -> Self {
        Self {
            bias: self.bias.map(|b| &b[c0..c0 + n]),
            residual: self.residual.map(|res| res.subcols(c0, n)),
            relu: self.relu,
        }
    }

    /// The epilogues of rows `..r` and `r..rows`.
    pub(super) fn split_rows(self, r: usize, rows: usize) -> (Self, Self) {
        (self.subrows(0, r), self.subrows(r, rows - r))
    }

    /// The epilogues of columns `..c` and `c..cols`.
    pub(super) fn split_cols(self, c: usize, cols: usize) -> (Self, Self) {
        (self.subcols(0, c), self.subcols(c, cols - c))
    }

    /// Applies the epilogue in place to a computed product (`dst` and the residual
    /// row-major: [`WeightsRef::product`] checks).
    fn apply(&self, dst: MatMut<'_, f32>) {
        if self.bias.is_none() && self.residual.is_none() && !self.relu {
            return;
        }
        let res = self.residual.and_then(MatRef::try_as_row_major);
        if let Some(dst) = dst.try_as_row_major_mut() {
            epilogue_rows(dst, self.bias, res, self.relu);
        }
    }
}

vectorised! {
/// `dst = act(dst + bias[col] + residual[row, col])`, all row-major.
fn epilogue_rows(
    dst: MatMut<'_, f32, usize, usize, isize, ContiguousFwd>,
    bias: Option<&[f32]>,
    residual: Option<MatRef<'_, f32, usize, usize, isize, ContiguousFwd>>,
    relu: bool,
) {
    let mut dst = dst;
    for i in 0..dst.nrows() {
        let row = dst.rb_mut().row_mut(i).as_slice_mut();
        let res_row = residual.map(|r| r.row(i).as_slice());
        for (j, v) in row.iter_mut().enumerate() {
            let mut y = *v;
            if let Some(b) = bias {
                y += b[j];
            }
            if let Some(r) = res_row {
                y += r[j];
            }
            *v = if relu { y.max(0.0) } else { y };
        }
    }
}
}

/// A bf16 value: the upper 16 bits of an f32 (sign, 8-bit exponent, 7-bit mantissa),
/// the storage of [`WeightPrecision::Bf16`] weights.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[repr(transparent)]
pub(super) struct Bf16(u16);

impl Bf16 {
    /// `x` rounded to the nearest bf16, ties to even; NaN stays NaN (quiet), infinities
    /// stay infinite, finite values above bf16's largest round to infinity.
    pub(super) fn from_f32(x: f32) -> Self {
        let bits = x.to_bits();
        if x.is_nan() {
            // The top 16 bits with the quiet bit set (a NaN whose payload is only in the
            // low bits would otherwise become an infinity).
            return Self(((bits >> 16) | 0x0040) as u16);
        }
        // Adding 0x7fff, plus 1 when the kept part is odd, carries into the kept part
        // exactly when the dropped 16 bits are above half, or half with an odd kept
        // part; a carry out of the mantissa steps the exponent (to infinity at the top).
        let rounded = bits + 0x7fff + ((bits >> 16) & 1);
        Self((rounded >> 16) as u16)
    }

    /// The f32 of the same value (exact).
    #[cfg(test)]
    pub(super) fn to_f32(self) -> f32 {
        f32::from_bits(u32::from(self.0) << 16)
    }
}

/// The stored form of packed weights ([`f32`] or [`Bf16`]), and how each kernel loads a
/// panel row of it as f32 registers.
pub(super) trait Element: Copy + Default + Send + Sync + 'static {
    /// `x` in this form.
    fn from_f32(x: f32) -> Self;

    /// The AVX-512 panel row at `p` (32 values), as f32.
    ///
    /// # Safety
    /// `p..p + 32` must be readable and `p` 32-byte aligned (64 for f32); the CPU must
    /// have AVX-512F; inlined only into code compiled for it.
    #[cfg(target_arch = "x86_64")]
    unsafe fn avx512_row(p: *const Self) -> [core::arch::x86_64::__m512; 2];

    /// The AVX2 panel row at `p` (16 values), as f32.
    ///
    /// # Safety
    /// `p..p + 16` must be readable and `p` 32-byte aligned; the CPU must have AVX2;
    /// inlined only into code compiled for it.
    #[cfg(target_arch = "x86_64")]
    unsafe fn avx2_row(p: *const Self) -> [core::arch::x86_64::__m256; 2];

    /// The NEON panel row at `p` (16 values), as f32.
    ///
    /// # Safety
    /// `p..p + 16` must be readable.
    #[cfg(target_arch = "aarch64")]
    unsafe fn neon_row(p: *const Self) -> [core::arch::aarch64::float32x4_t; 4];
}

impl Element for f32 {
    fn from_f32(x: f32) -> Self {
        x
    }

    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn avx512_row(p: *const Self) -> [core::arch::x86_64::__m512; 2] {
        use core::arch::x86_64::_mm512_load_ps;
        // SAFETY: the caller's `p` has 32 readable values and is 64-byte aligned.
        unsafe { [_mm512_load_ps(p), _mm512_load_ps(p.add(16))] }
    }

    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn avx2_row(p: *const Self) -> [core::arch::x86_64::__m256; 2] {
        use core::arch::x86_64::_mm256_load_ps;
        // SAFETY: the caller's `p` has 16 readable values and is 32-byte aligned.
        unsafe { [_mm256_load_ps(p), _mm256_load_ps(p.add(8))] }
    }

    #[cfg(target_arch = "aarch64")]
    #[inline(always)]
    unsafe fn neon_row(p: *const Self) -> [core::arch::aarch64::float32x4_t; 4] {
        use core::arch::aarch64::vld1q_f32;
        // SAFETY: the caller's `p` has 16 readable values.
        unsafe { core::array::from_fn(|q| vld1q_f32(p.add(4 * q))) }
    }
}

impl Element for Bf16 {
    fn from_f32(x: f32) -> Self {
        Self::from_f32(x)
    }

    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn avx512_row(p: *const Self) -> [core::arch::x86_64::__m512; 2] {
        use core::arch::x86_64::{
            __m256i, _mm256_load_si256, _mm512_castsi512_ps, _mm512_cvtepu16_epi32,
            _mm512_slli_epi32,
        };
        // SAFETY: the caller's `p` has 32 readable bf16 (two 32-byte halves), 32-byte
        // aligned; `Bf16` is a `u16`.
        unsafe {
            let q = p.cast::<__m256i>();
            let widen =
                |h: __m256i| _mm512_castsi512_ps(_mm512_slli_epi32::<16>(_mm512_cvtepu16_epi32(h)));
            [
                widen(_mm256_load_si256(q)),
                widen(_mm256_load_si256(q.add(1))),
            ]
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn avx2_row(p: *const Self) -> [core::arch::x86_64::__m256; 2] {
        use core::arch::x86_64::{
            __m128i, _mm_load_si128, _mm256_castsi256_ps, _mm256_cvtepu16_epi32, _mm256_slli_epi32,
        };
        // SAFETY: the caller's `p` has 16 readable bf16 (two 16-byte halves), 32-byte
        // aligned; `Bf16` is a `u16`.
        unsafe {
            let q = p.cast::<__m128i>();
            let widen =
                |h: __m128i| _mm256_castsi256_ps(_mm256_slli_epi32::<16>(_mm256_cvtepu16_epi32(h)));
            [widen(_mm_load_si128(q)), widen(_mm_load_si128(q.add(1)))]
        }
    }

    #[cfg(target_arch = "aarch64")]
    #[inline(always)]
    unsafe fn neon_row(p: *const Self) -> [core::arch::aarch64::float32x4_t; 4] {
        use core::arch::aarch64::{
            vget_low_u16, vld1q_u16, vreinterpretq_f32_u32, vshll_high_n_u16, vshll_n_u16,
        };
        // SAFETY: the caller's `p` has 16 readable bf16 (two groups of 8); `Bf16` is a
        // `u16`.
        unsafe {
            let q = p.cast::<u16>();
            let (lo, hi) = (vld1q_u16(q), vld1q_u16(q.add(8)));
            [
                vreinterpretq_f32_u32(vshll_n_u16::<16>(vget_low_u16(lo))),
                vreinterpretq_f32_u32(vshll_high_n_u16::<16>(lo)),
                vreinterpretq_f32_u32(vshll_n_u16::<16>(vget_low_u16(hi))),
                vreinterpretq_f32_u32(vshll_high_n_u16::<16>(hi)),
            ]
        }
    }
}

/// A buffer of `len` values whose first one is 64-byte aligned.
struct Aligned<E> {
    /// Start of the values in `buf`.
    offset: usize,
    len: usize,
    buf: Vec<E>,
}

impl<E: Element> Aligned<E> {
    /// `len` default (zero) values.
    fn zeroed(len: usize) -> Self {
        let spare = ALIGN_BYTES / size_of::<E>();
        let buf = vec![E::default(); len + spare];
        let offset = buf.as_ptr().align_offset(ALIGN_BYTES).min(spare);
        Self { offset, len, buf }
    }

    fn as_slice(&self) -> &[E] {
        &self.buf[self.offset..][..self.len]
    }

    fn as_mut_slice(&mut self) -> &mut [E] {
        &mut self.buf[self.offset..][..self.len]
    }
}

/// The panels of a [`PackedMatrix`] in their stored form.
enum Panels {
    F32(Aligned<f32>),
    Bf16(Aligned<Bf16>),
}

/// A `[k, n]` weight matrix in `nr`-column panels (`nr` the kernel's): panel `p` holds
/// columns `p * nr..(p + 1) * nr` of every row, row after row, zero-padded past `n`.
pub(super) struct PackedMatrix {
    k: usize,
    n: usize,
    simd: Simd,
    panels: Panels,
}

impl PackedMatrix {
    /// Packs the row-major `[k, n]` matrix `w` (`w[r * n + c]`) for `simd`, stored with
    /// `precision`.
    fn from_row_major(
        w: &[f32],
        (k, n): (usize, usize),
        simd: Simd,
        precision: WeightPrecision,
    ) -> Self {
        /// Panel after panel, each `[k][nr]`, converted to `E`.
        fn pack<E: Element>(w: &[f32], (k, n): (usize, usize), nr: usize) -> Aligned<E> {
            let panels = n.div_ceil(nr);
            let mut buf = Aligned::zeroed(panels * k * nr);
            if k == 0 {
                return buf;
            }
            for (p, panel) in buf.as_mut_slice().chunks_exact_mut(k * nr).enumerate() {
                let cols = nr.min(n - p * nr);
                for (r, row) in panel.chunks_exact_mut(nr).enumerate() {
                    let src = &w[r * n + p * nr..][..cols];
                    for (d, &x) in row.iter_mut().zip(src) {
                        *d = E::from_f32(x);
                    }
                }
            }
            buf
        }
        assert_eq!(w.len(), k * n, "weights of {k} x {n}");
        let nr = simd.nr();
        let panels = match precision {
            WeightPrecision::F32 => Panels::F32(pack(w, (k, n), nr)),
            WeightPrecision::Bf16 => Panels::Bf16(pack(w, (k, n), nr)),
        };
        Self { k, n, simd, panels }
    }

    /// All columns.
    pub(super) fn view(&self) -> Packed<'_> {
        Packed {
            m: self,
            cols: 0..self.n,
        }
    }

    /// How the panels are stored.
    #[cfg(test)]
    fn precision(&self) -> WeightPrecision {
        match self.panels {
            Panels::F32(_) => WeightPrecision::F32,
            Panels::Bf16(_) => WeightPrecision::Bf16,
        }
    }
}

/// Columns `cols` of a [`PackedMatrix`]; `cols.start` is a multiple of its panel width.
#[derive(Clone)]
pub(super) struct Packed<'a> {
    m: &'a PackedMatrix,
    cols: Range<usize>,
}

impl<'a> Packed<'a> {
    /// Columns `cols` of this view (relative to it); `cols.start` a multiple of the
    /// panel width.
    pub(super) fn cols(&self, cols: Range<usize>) -> Self {
        assert!(cols.start.is_multiple_of(self.m.simd.nr()) && cols.end <= self.ncols());
        Self {
            m: self.m,
            cols: self.cols.start + cols.start..self.cols.start + cols.end,
        }
    }

    pub(super) fn ncols(&self) -> usize {
        self.cols.len()
    }
}

/// A layer's `[k, n]` weight matrix, in the form its products run fastest with.
pub(super) enum Weights {
    /// Row-major, for faer.
    RowMajor { w: Vec<f32>, k: usize, n: usize },
    /// Packed for a tile kernel.
    Packed(PackedMatrix),
}

impl Weights {
    /// The row-major `[k, n]` matrix `w`, packed for `pack.kernel` (stored with
    /// `pack.precision`) when it is a packed one (AVX-512, AVX2, NEON) and either
    /// `rows` (the activation rows each product multiplies) are at most `n` or the
    /// kernel packs every layer (NEON); row-major f32 otherwise.
    ///
    /// # Panics
    /// When it would pack for a kernel this CPU lacks ([`Kernel::missing_feature`]; the
    /// load checks the kernel first).
    pub(super) fn new(w: Vec<f32>, k: usize, n: usize, rows: usize, pack: Pack) -> Self {
        let kernel = pack.kernel;
        match kernel.simd() {
            Some(simd) if rows <= n || simd.packs_all() => {
                assert!(
                    kernel.missing_feature().is_none(),
                    "{kernel:?} kernel on a CPU without it"
                );
                Self::Packed(PackedMatrix::from_row_major(
                    &w,
                    (k, n),
                    simd,
                    pack.precision,
                ))
            }
            _ => Self::RowMajor { w, k, n },
        }
    }

    pub(super) fn view(&self) -> WeightsRef<'_> {
        match self {
            Self::RowMajor { w, k, n } => {
                WeightsRef::RowMajor(MatRef::from_row_major_slice(w, *k, *n))
            }
            Self::Packed(p) => WeightsRef::Packed(p.view()),
        }
    }

    /// The kernel its products run on.
    #[cfg(test)]
    fn kernel(&self) -> Kernel {
        match self {
            Self::RowMajor { .. } => Kernel::Faer,
            Self::Packed(p) => p.simd.kernel(),
        }
    }

    /// How its values are stored (row-major weights are f32).
    #[cfg(test)]
    fn precision(&self) -> WeightPrecision {
        match self {
            Self::RowMajor { .. } => WeightPrecision::F32,
            Self::Packed(p) => p.precision(),
        }
    }
}

/// Columns of a [`Weights`].
#[derive(Clone)]
pub(super) enum WeightsRef<'a> {
    RowMajor(MatRef<'a, f32>),
    Packed(Packed<'a>),
}

impl WeightsRef<'_> {
    pub(super) fn ncols(&self) -> usize {
        match self {
            Self::RowMajor(w) => w.ncols(),
            Self::Packed(p) => p.ncols(),
        }
    }

    /// Columns `cols`; `cols.start` a multiple of the panel width (32 covers every
    /// kernel).
    pub(super) fn cols(&self, cols: Range<usize>) -> Self {
        match self {
            Self::RowMajor(w) => Self::RowMajor(w.subcols(cols.start, cols.len())),
            Self::Packed(p) => Self::Packed(p.cols(cols)),
        }
    }

    /// A split near column `c`, on a multiple of the panel width (of 32 for row-major
    /// weights): `(at, left, right)`.
    pub(super) fn split(&self, c: usize) -> (usize, Self, Self) {
        let nr = match self {
            Self::RowMajor(_) => NR_MAX,
            Self::Packed(p) => p.m.simd.nr(),
        };
        let at = (c / nr * nr).min(self.ncols());
        (at, self.cols(0..at), self.cols(at..self.ncols()))
    }

    /// `dst = epilogue(lhs * self)` on this thread.
    ///
    /// # Panics
    /// Unless `lhs` has as many columns as `self` has rows, `dst` (and the residual) is
    /// the product's shape, all three are row-major (column stride 1) and the bias
    /// covers every column.
    pub(super) fn product(&self, dst: MatMut<'_, f32>, lhs: MatRef<'_, f32>, epi: Epilogue<'_>) {
        let (m, n) = (lhs.nrows(), self.ncols());
        let k = match self {
            Self::RowMajor(w) => w.nrows(),
            Self::Packed(p) => p.m.k,
        };
        assert!(
            lhs.ncols() == k && dst.nrows() == m && dst.ncols() == n,
            "product shapes: [{m}, {}] x [{k}, {n}] into [{}, {}]",
            lhs.ncols(),
            dst.nrows(),
            dst.ncols()
        );
        let row_major =
            |rows: usize, cols: usize, col_stride: isize| rows == 0 || cols == 0 || col_stride == 1;
        assert!(row_major(m, k, lhs.col_stride()), "lhs must be row-major");
        assert!(row_major(m, n, dst.col_stride()), "dst must be row-major");
        if let Some(b) = epi.bias {
            assert!(b.len() >= n, "bias of {} for {n} columns", b.len());
        }
        if let Some(r) = epi.residual {
            assert!(r.nrows() == m && r.ncols() == n, "residual shape");
            assert!(
                row_major(m, n, r.col_stride()),
                "residual must be row-major"
            );
        }
        match self {
            Self::RowMajor(w) => {
                let mut dst = dst;
                matmul(dst.rb_mut(), lhs, *w, 1.0);
                epi.apply(dst);
            }
            Self::Packed(p) => gemm(dst, lhs, p, epi),
        }
    }
}

/// `dst = epilogue(lhs * rhs)` with the tile kernel `rhs` is packed for, for operands
/// that [`WeightsRef::product`] has checked.
///
/// # Panics
/// When the CPU lacks the kernel's features (a `Packed` matrix only exists where
/// [`Kernel::missing_feature`] is `None`: [`Weights::new`] checks).
fn gemm(dst: MatMut<'_, f32>, lhs: MatRef<'_, f32>, rhs: &Packed<'_>, epi: Epilogue<'_>) {
    match &rhs.m.panels {
        Panels::F32(b) => gemm_of(dst, lhs, rhs, b.as_slice(), epi),
        Panels::Bf16(b) => gemm_of(dst, lhs, rhs, b.as_slice(), epi),
    }
}

/// [`gemm`] on the panels `data` (all of `rhs`'s matrix) stored as `E`.
fn gemm_of<E: Element>(
    mut dst: MatMut<'_, f32>,
    lhs: MatRef<'_, f32>,
    rhs: &Packed<'_>,
    data: &[E],
    epi: Epilogue<'_>,
) {
    let simd = rhs.m.simd;
    // Cached by the standard library: a load and a test per product.
    let missing = simd.kernel().missing_feature();
    assert!(missing.is_none(), "packed products need {missing:?}");
    let (m, k, n) = (lhs.nrows(), rhs.m.k, rhs.ncols());
    if m == 0 || n == 0 {
        return;
    }
    let (nr, mr) = (simd.nr(), simd.mr());
    // Values of `E` per cache line.
    let line = ALIGN_BYTES / size_of::<E>();
    let first = rhs.cols.start / nr;
    let panels = n.div_ceil(nr);
    let blocks = k.div_ceil(KC).max(1);
    let data = &data[first * k * nr..][..panels * k * nr];
    // Rows `kb * KC..` of panel `p`.
    let block = |p: usize, kb: usize| {
        let (k0, kc) = (kb * KC, KC.min(k - kb * KC));
        &data[(p * k + k0) * nr..(p * k + k0 + kc) * nr]
    };
    let tile = |dst: &mut MatMut<'_, f32>, (p, kb): (usize, usize), r0: usize, prefetch: &[E]| {
        let c0 = p * nr;
        let cols = nr.min(n - c0);
        let rows = mr.min(m - r0);
        let (k0, kc) = (kb * KC, KC.min(k - kb * KC));
        let e = epi.subrows(r0, rows).subcols(c0, cols);
        let t = Tile {
            a: lhs.submatrix(r0, k0, rows, kc),
            b: block(p, kb),
            bias: e.bias,
            residual: e.residual,
            relu: e.relu,
            prefetch,
            line,
            accumulate: kb > 0,
            finish: kb + 1 == blocks,
        };
        let out = dst.rb_mut().submatrix_mut(r0, c0, rows, cols);
        match simd {
            // SAFETY: checked at the top of `gemm_of` that the CPU has AVX-512F.
            #[cfg(target_arch = "x86_64")]
            Simd::Avx512 => unsafe { avx512::tile(t, out) },
            // SAFETY: checked at the top of `gemm_of` that the CPU has AVX2 and FMA.
            #[cfg(target_arch = "x86_64")]
            Simd::Avx2 => unsafe { avx2::tile(t, out) },
            // SAFETY: checked at the top of `gemm_of` that the CPU has NEON.
            #[cfg(target_arch = "aarch64")]
            Simd::Neon => unsafe { neon::tile(t, out) },
            // The feature check above fails for another architecture's kernel.
            #[allow(unreachable_patterns)]
            _ => unreachable!("{simd:?} kernel on another architecture"),
        }
    };
    // The bigger operand is read once: weights block by block when they outweigh the
    // activations (transformer, deep layers), activation rows otherwise (early convs).
    if k * n >= m * k {
        // Each tile of a block also prefetches its share of the next `KC * nr` weights
        // in memory (blocks lie one after another) into L2, so they stream from memory
        // while the arithmetic runs. (Two or four blocks ahead measured the same.)
        let tiles = m.div_ceil(mr);
        for p in 0..panels {
            for kb in 0..blocks {
                let at = (p * k + kb * KC + KC) * nr;
                let ahead = data.get(at.min(data.len())..(at + KC * nr).min(data.len()));
                let lines = ahead.map_or(0, |b| b.len() / line);
                for t in 0..tiles {
                    let pf = ahead.map(|b| {
                        let (l0, l1) = (t * lines / tiles, (t + 1) * lines / tiles);
                        &b[l0 * line..l1 * line]
                    });
                    tile(&mut dst, (p, kb), t * mr, pf.unwrap_or_default());
                }
            }
        }
    } else {
        for r0 in (0..m).step_by(mr) {
            for p in 0..panels {
                for kb in 0..blocks {
                    tile(&mut dst, (p, kb), r0, &[]);
                }
            }
        }
    }
}

/// One tile's operands for one block of the inner dimension: `a` `[rows, kc]`
/// row-major, `b` those `kc` rows of one panel (stored as `E`), and the epilogue's parts
/// for the tile's `cols <= nr` output columns.
struct Tile<'a, E> {
    a: MatRef<'a, f32>,
    b: &'a [E],
    bias: Option<&'a [f32]>,
    residual: Option<MatRef<'a, f32>>,
    relu: bool,
    /// Weights to prefetch into L2 while this tile runs (whole cache lines).
    prefetch: &'a [E],
    /// Values of `E` per cache line.
    line: usize,
    /// Add to the output (the earlier blocks' sum) rather than overwrite it.
    accumulate: bool,
    /// The last block: apply the epilogue.
    finish: bool,
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use core::arch::x86_64::{
        __m512, __mmask16, _MM_HINT_T1, _mm_prefetch, _mm512_add_ps, _mm512_fmadd_ps,
        _mm512_mask_storeu_ps, _mm512_maskz_loadu_ps, _mm512_max_ps, _mm512_set1_ps,
        _mm512_setzero_ps,
    };

    use faer::MatMut;
    use faer::reborrow::{Reborrow, ReborrowMut};

    use super::{Element, Simd, Tile};

    const NR: usize = Simd::Avx512.nr();
    const MR: usize = Simd::Avx512.mr();

    /// # Safety
    /// The CPU must have AVX-512F. (Every bound the kernel reads or writes within is
    /// checked here, before the first pointer access.)
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn tile<E: Element>(t: Tile<'_, E>, out: MatMut<'_, f32>) {
        let rows = out.nrows();
        assert!(rows <= MR && out.ncols() <= NR && t.a.nrows() == rows);
        assert!(t.b.len() == t.a.ncols() * NR && t.b.as_ptr().addr().is_multiple_of(64));
        // SAFETY: checked above: the panel holds k rows of NR values, 64-byte aligned
        // (so every row is: NR values are 64 bytes as bf16, 128 as f32); `a` has `rows`
        // rows of k values at its row stride.
        unsafe {
            match rows {
                1 => tile_rows::<E, 1>(t, out),
                2 => tile_rows::<E, 2>(t, out),
                3 => tile_rows::<E, 3>(t, out),
                4 => tile_rows::<E, 4>(t, out),
                5 => tile_rows::<E, 5>(t, out),
                6 => tile_rows::<E, 6>(t, out),
                7 => tile_rows::<E, 7>(t, out),
                8 => tile_rows::<E, 8>(t, out),
                9 => tile_rows::<E, 9>(t, out),
                10 => tile_rows::<E, 10>(t, out),
                11 => tile_rows::<E, 11>(t, out),
                12 => tile_rows::<E, 12>(t, out),
                _ => {}
            }
        }
    }

    /// Loads `cols` values (the rest zero) from `p`.
    #[inline(always)]
    unsafe fn load_part(p: *const f32, mask: __mmask16) -> __m512 {
        // SAFETY: the caller's mask covers only valid values.
        unsafe { _mm512_maskz_loadu_ps(mask, p) }
    }

    #[target_feature(enable = "avx512f")]
    unsafe fn tile_rows<E: Element, const R: usize>(t: Tile<'_, E>, mut out: MatMut<'_, f32>) {
        let k = t.a.ncols();
        let a = t.a.as_ptr();
        let lda = t.a.row_stride();
        let b = t.b.as_ptr();
        let cols = out.ncols();
        let masks = [half_mask(cols, 0), half_mask(cols, 16)];
        let mut acc = [[_mm512_setzero_ps(); 2]; R];
        if t.accumulate {
            for (r, acc_r) in acc.iter_mut().enumerate() {
                let row = out.rb().row(r).as_ptr();
                for (h, (a, &mask)) in acc_r.iter_mut().zip(&masks).enumerate() {
                    // SAFETY: `mask` selects columns < cols of this row of `out`.
                    *a = unsafe { load_part(row.add(16 * h), mask) };
                }
            }
        }
        let pf = t.prefetch.as_ptr();
        let line = t.line;
        let pf_lines = t.prefetch.len() / line;
        for kk in 0..k {
            if kk < pf_lines {
                _mm_prefetch::<_MM_HINT_T1>(pf.wrapping_add(kk * line).cast());
            }
            if k + kk < pf_lines {
                _mm_prefetch::<_MM_HINT_T1>(pf.wrapping_add((k + kk) * line).cast());
            }
            // SAFETY: kk < k, so the panel row kk (aligned as the panel) and a[r, kk] for
            // r < R are in bounds; this function is compiled for AVX-512F.
            unsafe {
                let [b0, b1] = E::avx512_row(b.add(kk * NR));
                for (r, acc_r) in acc.iter_mut().enumerate() {
                    let x = _mm512_set1_ps(*a.offset(r as isize * lda).add(kk));
                    acc_r[0] = _mm512_fmadd_ps(x, b0, acc_r[0]);
                    acc_r[1] = _mm512_fmadd_ps(x, b1, acc_r[1]);
                }
            }
        }
        let zero = _mm512_setzero_ps();
        let finish = t.finish;
        let bias = t.bias.map(|b| b.as_ptr());
        for (r, acc_r) in acc.iter().enumerate() {
            let dst = out.rb_mut().row_mut(r).as_ptr_mut();
            let res = t.residual.map(|res| res.row(r).as_ptr());
            for (h, (&v, &mask)) in acc_r.iter().zip(&masks).enumerate() {
                if mask == 0 {
                    continue;
                }
                // SAFETY: `mask` selects columns < cols of this row of `out`, of the
                // bias (`cols` long) and of the residual row.
                unsafe {
                    let mut y = v;
                    if !finish {
                        _mm512_mask_storeu_ps(dst.add(16 * h), mask, y);
                        continue;
                    }
                    if let Some(bp) = bias {
                        y = _mm512_add_ps(y, load_part(bp.add(16 * h), mask));
                    }
                    if let Some(rp) = res {
                        y = _mm512_add_ps(y, load_part(rp.add(16 * h), mask));
                    }
                    if t.relu {
                        y = _mm512_max_ps(y, zero);
                    }
                    _mm512_mask_storeu_ps(dst.add(16 * h), mask, y);
                }
            }
        }
    }

    /// Lanes `from..from + 16` that are below `cols`.
    fn half_mask(cols: usize, from: usize) -> __mmask16 {
        let n = cols.saturating_sub(from).min(16);
        ((1_u32 << n) - 1) as __mmask16
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use core::arch::x86_64::{
        __m256, __m256i, _MM_HINT_T1, _mm_prefetch, _mm256_add_ps, _mm256_broadcast_ss,
        _mm256_cmpgt_epi32, _mm256_fmadd_ps, _mm256_loadu_ps, _mm256_maskload_ps,
        _mm256_maskstore_ps, _mm256_max_ps, _mm256_set1_epi32, _mm256_setr_epi32,
        _mm256_setzero_ps, _mm256_storeu_ps,
    };

    use faer::MatMut;
    use faer::reborrow::{Reborrow, ReborrowMut};

    use super::{Element, Simd, Tile};

    const NR: usize = Simd::Avx2.nr();
    const MR: usize = Simd::Avx2.mr();
    /// f32 per `ymm` register.
    const LANES: usize = 8;

    /// # Safety
    /// The CPU must have AVX2 and FMA. (Every bound the kernel reads or writes within is
    /// checked here, before the first pointer access.)
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn tile<E: Element>(t: Tile<'_, E>, out: MatMut<'_, f32>) {
        let rows = out.nrows();
        assert!(rows <= MR && out.ncols() <= NR && t.a.nrows() == rows);
        assert!(t.b.len() == t.a.ncols() * NR && t.b.as_ptr().addr().is_multiple_of(32));
        // SAFETY: checked above: the panel holds k rows of NR values, 32-byte aligned
        // (so every row is: NR values are 32 bytes as bf16, 64 as f32); `a` has `rows`
        // rows of k values at its row stride; the caller's CPU has AVX2 and FMA.
        unsafe {
            match rows {
                1 => tile_rows::<E, 1>(t, out),
                2 => tile_rows::<E, 2>(t, out),
                3 => tile_rows::<E, 3>(t, out),
                4 => tile_rows::<E, 4>(t, out),
                5 => tile_rows::<E, 5>(t, out),
                6 => tile_rows::<E, 6>(t, out),
                _ => {}
            }
        }
    }

    /// The lanes of one half (8 columns) of a tile's row that are below `cols`.
    #[derive(Clone, Copy)]
    struct Half {
        /// Lanes in use, 0..=8.
        n: usize,
        /// Lane `i` has its sign bit set where `i < n`.
        mask: __m256i,
    }

    impl Half {
        /// Lanes `from..from + 8` that are below `cols`.
        #[target_feature(enable = "avx2")]
        fn new(cols: usize, from: usize) -> Self {
            let n = cols.saturating_sub(from).min(LANES);
            let lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
            // n <= 8 fits an i32.
            Self {
                n,
                mask: _mm256_cmpgt_epi32(_mm256_set1_epi32(n as i32), lane),
            }
        }

        /// Loads the lanes in use (the rest zero) from `p`.
        ///
        /// # Safety
        /// `p..p + self.n` must be readable; the CPU must have AVX2.
        #[inline(always)]
        unsafe fn load(self, p: *const f32) -> __m256 {
            // SAFETY: the caller's `p` has `n` readable values: all eight when n == 8,
            // and `maskload` reads only the lanes in the mask.
            unsafe {
                if self.n == LANES {
                    _mm256_loadu_ps(p)
                } else {
                    _mm256_maskload_ps(p, self.mask)
                }
            }
        }

        /// Stores the lanes in use of `v` to `p`.
        ///
        /// # Safety
        /// `p..p + self.n` must be writable; the CPU must have AVX2.
        #[inline(always)]
        unsafe fn store(self, p: *mut f32, v: __m256) {
            // SAFETY: as for `load`; `maskstore` writes only the lanes in the mask.
            unsafe {
                if self.n == LANES {
                    _mm256_storeu_ps(p, v);
                } else {
                    _mm256_maskstore_ps(p, self.mask, v);
                }
            }
        }
    }

    #[target_feature(enable = "avx2,fma")]
    unsafe fn tile_rows<E: Element, const R: usize>(t: Tile<'_, E>, mut out: MatMut<'_, f32>) {
        let k = t.a.ncols();
        let a = t.a.as_ptr();
        let lda = t.a.row_stride();
        let b = t.b.as_ptr();
        let cols = out.ncols();
        let halves = [Half::new(cols, 0), Half::new(cols, LANES)];
        let mut acc = [[_mm256_setzero_ps(); 2]; R];
        if t.accumulate {
            for (r, acc_r) in acc.iter_mut().enumerate() {
                let row = out.rb().row(r).as_ptr();
                for (h, (a, half)) in acc_r.iter_mut().zip(halves).enumerate() {
                    if half.n > 0 {
                        // SAFETY: `half` covers only columns < cols of this row of `out`.
                        *a = unsafe { half.load(row.add(LANES * h)) };
                    }
                }
            }
        }
        let pf = t.prefetch.as_ptr();
        let line = t.line;
        let pf_lines = t.prefetch.len() / line;
        for kk in 0..k {
            if kk < pf_lines {
                _mm_prefetch::<_MM_HINT_T1>(pf.wrapping_add(kk * line).cast());
            }
            if k + kk < pf_lines {
                _mm_prefetch::<_MM_HINT_T1>(pf.wrapping_add((k + kk) * line).cast());
            }
            // SAFETY: kk < k, so the panel row kk (32-byte aligned, as the panel) and
            // a[r, kk] for r < R are in bounds; this function is compiled for AVX2.
            unsafe {
                let [b0, b1] = E::avx2_row(b.add(kk * NR));
                for (r, acc_r) in acc.iter_mut().enumerate() {
                    let x = _mm256_broadcast_ss(&*a.offset(r as isize * lda).add(kk));
                    acc_r[0] = _mm256_fmadd_ps(x, b0, acc_r[0]);
                    acc_r[1] = _mm256_fmadd_ps(x, b1, acc_r[1]);
                }
            }
        }
        let zero = _mm256_setzero_ps();
        let finish = t.finish;
        let bias = t.bias.map(|b| b.as_ptr());
        for (r, acc_r) in acc.iter().enumerate() {
            let dst = out.rb_mut().row_mut(r).as_ptr_mut();
            let res = t.residual.map(|res| res.row(r).as_ptr());
            for (h, (&v, half)) in acc_r.iter().zip(halves).enumerate() {
                if half.n == 0 {
                    continue;
                }
                // SAFETY: `half` covers only columns < cols of this row of `out`, of the
                // bias (`cols` long) and of the residual row.
                unsafe {
                    let mut y = v;
                    if finish {
                        if let Some(bp) = bias {
                            y = _mm256_add_ps(y, half.load(bp.add(LANES * h)));
                        }
                        if let Some(rp) = res {
                            y = _mm256_add_ps(y, half.load(rp.add(LANES * h)));
                        }
                        if t.relu {
                            y = _mm256_max_ps(y, zero);
                        }
                    }
                    half.store(dst.add(LANES * h), y);
                }
            }
        }
    }
}

#[cfg(target_arch = "aarch64")]
mod neon {
    use core::arch::aarch64::{
        float32x4_t, vaddq_f32, vaddvq_f32, vdupq_n_f32, vfmaq_f32, vfmaq_n_f32, vld1q_f32,
        vmaxq_f32, vmulq_n_f32, vst1q_f32,
    };

    use faer::reborrow::{Reborrow, ReborrowMut};
    use faer::{MatMut, MatRef};

    use super::{Element, Simd, Tile};

    const NR: usize = Simd::Neon.nr();
    const MR: usize = Simd::Neon.mr();
    /// f32 per 128-bit register.
    const LANES: usize = 4;
    /// Registers per panel row.
    const QUADS: usize = NR / LANES;

    /// A hint to bring the cache line of `p` into L2 (`prfm pldl2keep`).
    #[inline(always)]
    fn prefetch_l2(p: *const u8) {
        // SAFETY: a prefetch is a hint: it never faults, whatever the address, and
        // changes no memory or register that Rust sees.
        unsafe {
            core::arch::asm!(
                "prfm pldl2keep, [{p}]",
                p = in(reg) p,
                options(nostack, preserves_flags, readonly)
            );
        }
    }

    /// # Safety
    /// The CPU must have NEON (every aarch64 CPU does). (Every bound the kernel reads or
    /// writes within is checked here, before the first pointer access.)
    #[target_feature(enable = "neon")]
    pub(super) unsafe fn tile<E: Element>(t: Tile<'_, E>, out: MatMut<'_, f32>) {
        let rows = out.nrows();
        assert!(rows <= MR && out.ncols() <= NR && t.a.nrows() == rows);
        assert!(t.b.len() == t.a.ncols() * NR);
        // SAFETY: checked above: the panel holds k rows of NR values; `a` has `rows` rows
        // of k values at its row stride.
        unsafe {
            match rows {
                1 => tile_rows::<E, 1>(t, out),
                2 => tile_rows::<E, 2>(t, out),
                3 => tile_rows::<E, 3>(t, out),
                4 => tile_rows::<E, 4>(t, out),
                5 => tile_rows::<E, 5>(t, out),
                6 => tile_rows::<E, 6>(t, out),
                _ => {}
            }
        }
    }

    /// `n <= NR` values from `p` (the rest zero), in four registers.
    ///
    /// # Safety
    /// `p..p + n` must be readable.
    #[inline(always)]
    unsafe fn load_row(p: *const f32, n: usize) -> [float32x4_t; QUADS] {
        let mut part = [0.0_f32; NR];
        let src = if n == NR {
            p
        } else {
            // SAFETY: the caller's `p` has `n <= NR` readable values; `part` has NR.
            unsafe { core::ptr::copy_nonoverlapping(p, part.as_mut_ptr(), n) };
            part.as_ptr()
        };
        // SAFETY: `src` has NR readable values (the caller's, or `part`).
        unsafe { core::array::from_fn(|q| vld1q_f32(src.add(LANES * q))) }
    }

    /// Stores the first `n <= NR` values of `v` to `p`.
    ///
    /// # Safety
    /// `p..p + n` must be writable.
    #[inline(always)]
    unsafe fn store_row(p: *mut f32, n: usize, v: [float32x4_t; QUADS]) {
        if n == NR {
            for (q, v) in v.into_iter().enumerate() {
                // SAFETY: the caller's `p` has NR writable values.
                unsafe { vst1q_f32(p.add(LANES * q), v) };
            }
            return;
        }
        let mut part = [0.0_f32; NR];
        for (q, v) in v.into_iter().enumerate() {
            // SAFETY: `part` has NR values.
            unsafe { vst1q_f32(part.as_mut_ptr().add(LANES * q), v) };
        }
        // SAFETY: the caller's `p` has `n <= NR` writable values.
        unsafe { core::ptr::copy_nonoverlapping(part.as_ptr(), p, n) };
    }

    #[target_feature(enable = "neon")]
    unsafe fn tile_rows<E: Element, const R: usize>(t: Tile<'_, E>, mut out: MatMut<'_, f32>) {
        let k = t.a.ncols();
        let a = t.a.as_ptr();
        let lda = t.a.row_stride();
        let b = t.b.as_ptr();
        let cols = out.ncols();
        let mut acc = [[vdupq_n_f32(0.0); QUADS]; R];
        if t.accumulate {
            for (r, acc_r) in acc.iter_mut().enumerate() {
                // SAFETY: row r < R of `out` has `cols` values.
                *acc_r = unsafe { load_row(out.rb().row(r).as_ptr(), cols) };
            }
        }
        let pf = t.prefetch.as_ptr();
        let line = t.line;
        let pf_lines = t.prefetch.len() / line;
        for kk in 0..k {
            if kk < pf_lines {
                prefetch_l2(pf.wrapping_add(kk * line).cast());
            }
            if k + kk < pf_lines {
                prefetch_l2(pf.wrapping_add((k + kk) * line).cast());
            }
            // SAFETY: kk < k, so the panel row kk and a[r, kk] for r < R are in bounds.
            unsafe {
                let bv = E::neon_row(b.add(kk * NR));
                for (r, acc_r) in acc.iter_mut().enumerate() {
                    let x = *a.offset(r as isize * lda).add(kk);
                    for (acc_q, &b_q) in acc_r.iter_mut().zip(&bv) {
                        *acc_q = vfmaq_n_f32(*acc_q, b_q, x);
                    }
                }
            }
        }
        let zero = vdupq_n_f32(0.0);
        let bias = t.bias.map(|b| b.as_ptr());
        for (r, acc_r) in acc.iter().enumerate() {
            let dst = out.rb_mut().row_mut(r).as_ptr_mut();
            let mut y = *acc_r;
            if t.finish {
                // SAFETY: the bias has `cols` values, the residual's row r too.
                unsafe {
                    let adds = [bias, t.residual.map(|res| res.row(r).as_ptr())];
                    for p in adds.into_iter().flatten() {
                        let v = load_row(p, cols);
                        for (y_q, v_q) in y.iter_mut().zip(v) {
                            *y_q = vaddq_f32(*y_q, v_q);
                        }
                    }
                }
                if t.relu {
                    for y_q in &mut y {
                        *y_q = vmaxq_f32(*y_q, zero);
                    }
                }
            }
            // SAFETY: row r of `out` has `cols` values.
            unsafe { store_row(dst, cols, y) };
        }
    }

    /// `dst = alpha * lhs * rhs` where `lhs` and `dst` are row-major (column stride 1)
    /// and `rhs` is column-major (row stride 1: each column contiguous), by dot products
    /// of `lhs` rows with `rhs` columns, four columns at a time.
    ///
    /// # Safety
    /// The shapes must agree (`lhs` `[m, k]`, `rhs` `[k, n]`, `dst` `[m, n]`) with those
    /// strides; the CPU must have NEON.
    #[target_feature(enable = "neon")]
    pub(super) unsafe fn dot_product(
        mut dst: MatMut<'_, f32>,
        lhs: MatRef<'_, f32>,
        rhs: MatRef<'_, f32>,
        alpha: f32,
    ) {
        let (m, k, n) = (lhs.nrows(), lhs.ncols(), rhs.ncols());
        let ldb = rhs.col_stride();
        let b = rhs.as_ptr();
        let k4 = k / LANES * LANES;
        for i in 0..m {
            let a = lhs.row(i).as_ptr();
            let d = dst.rb_mut().row_mut(i).as_ptr_mut();
            let mut j = 0;
            // SAFETY: a[kk] for kk < k is row i of `lhs`; b[j * ldb + kk] for j < n,
            // kk < k is column j of `rhs`; d[j] for j < n is row i of `dst`.
            unsafe {
                let col = |j: usize| b.offset(j as isize * ldb);
                let tail = |c: *const f32| (k4..k).map(|kk| *a.add(kk) * *c.add(kk)).sum::<f32>();
                while j + 4 <= n {
                    let c: [*const f32; 4] = core::array::from_fn(|q| col(j + q));
                    let mut acc = [vdupq_n_f32(0.0); 4];
                    for kk in (0..k4).step_by(LANES) {
                        let x = vld1q_f32(a.add(kk));
                        for (acc_q, c_q) in acc.iter_mut().zip(c) {
                            *acc_q = vfmaq_f32(*acc_q, x, vld1q_f32(c_q.add(kk)));
                        }
                    }
                    for (q, (acc_q, c_q)) in acc.into_iter().zip(c).enumerate() {
                        *d.add(j + q) = alpha * (vaddvq_f32(acc_q) + tail(c_q));
                    }
                    j += 4;
                }
                while j < n {
                    let c = col(j);
                    let mut acc = vdupq_n_f32(0.0);
                    for kk in (0..k4).step_by(LANES) {
                        acc = vfmaq_f32(acc, vld1q_f32(a.add(kk)), vld1q_f32(c.add(kk)));
                    }
                    *d.add(j) = alpha * (vaddvq_f32(acc) + tail(c));
                    j += 1;
                }
            }
        }
    }

    /// `dst = alpha * lhs * rhs` where all three are row-major (column stride 1): each
    /// `dst` row is a sum of `rhs` rows, 16 columns (four registers) at a time.
    ///
    /// # Safety
    /// The shapes must agree (`lhs` `[m, k]`, `rhs` `[k, n]`, `dst` `[m, n]`) with those
    /// strides; the CPU must have NEON.
    #[target_feature(enable = "neon")]
    pub(super) unsafe fn row_product(
        mut dst: MatMut<'_, f32>,
        lhs: MatRef<'_, f32>,
        rhs: MatRef<'_, f32>,
        alpha: f32,
    ) {
        let (m, k, n) = (lhs.nrows(), lhs.ncols(), rhs.ncols());
        let ldb = rhs.row_stride();
        let b = rhs.as_ptr();
        for i in 0..m {
            let a = lhs.row(i).as_ptr();
            let d = dst.rb_mut().row_mut(i).as_ptr_mut();
            // SAFETY: a[kk] for kk < k is row i of `lhs`; b[kk * ldb + c] for kk < k,
            // c < n is row kk of `rhs`; d[c] for c < n is row i of `dst`.
            unsafe {
                let row = |kk: usize| b.offset(kk as isize * ldb);
                let mut c0 = 0;
                while c0 < n {
                    let cols = NR.min(n - c0);
                    let mut acc = [vdupq_n_f32(0.0); QUADS];
                    for kk in 0..k {
                        let x = *a.add(kk);
                        let v = load_row(row(kk).add(c0), cols);
                        for (acc_q, v_q) in acc.iter_mut().zip(v) {
                            *acc_q = vfmaq_n_f32(*acc_q, v_q, x);
                        }
                    }
                    store_row(d.add(c0), cols, acc.map(|v| vmulq_n_f32(v, alpha)));
                    c0 += cols;
                }
            }
        }
    }
}

/// `dst = alpha * lhs * rhs` for the attention's products (scores `q k^T` and context
/// `scores v`, operands strided views). With [`Kernel::Neon`] they run on this module's
/// NEON loops (faer's would allocate on aarch64) when `lhs` and `dst` are row-major and
/// `rhs` is column-major (the scores) or row-major (the context), as in the forward;
/// otherwise, and with every other kernel, they are faer's.
///
/// # Panics
/// Unless the shapes agree (`lhs` `[m, k]`, `rhs` `[k, n]`, `dst` `[m, n]`).
pub(super) fn attention_product(
    kernel: Kernel,
    dst: MatMut<'_, f32>,
    lhs: MatRef<'_, f32>,
    rhs: MatRef<'_, f32>,
    alpha: f32,
) {
    let (m, k, n) = (lhs.nrows(), lhs.ncols(), rhs.ncols());
    assert!(
        rhs.nrows() == k && dst.nrows() == m && dst.ncols() == n,
        "attention product shapes: [{m}, {k}] x [{}, {n}] into [{}, {}]",
        rhs.nrows(),
        dst.nrows(),
        dst.ncols()
    );
    #[cfg(target_arch = "aarch64")]
    if kernel == Kernel::Neon && kernel.missing_feature().is_none() {
        let unit = |len: usize, stride: isize| len <= 1 || stride == 1;
        if unit(k, lhs.col_stride()) && unit(n, dst.col_stride()) {
            if unit(k, rhs.row_stride()) {
                // SAFETY: shapes checked above, strides just now; the CPU has NEON.
                unsafe { neon::dot_product(dst, lhs, rhs, alpha) };
                return;
            }
            if unit(n, rhs.col_stride()) {
                // SAFETY: as above.
                unsafe { neon::row_product(dst, lhs, rhs, alpha) };
                return;
            }
        }
    }
    let _ = kernel;
    matmul(dst, lhs, rhs, alpha);
}

#[cfg(test)]
mod tests {
    use faer::{MatMut, MatRef};
    use proptest::prelude::*;

    use super::{Bf16, Epilogue, Kernel, Pack, Weights, attention_product};
    use crate::act::WeightPrecision;
    use crate::act::test_values::values;

    /// `act(a w[:, cols] + bias + residual)` by the definition, in f64.
    fn reference(
        a: &[f32],
        w: &[f32],
        (m, k, n): (usize, usize, usize),
        cols: core::ops::Range<usize>,
        bias: &[f32],
        residual: &[f32],
        relu: bool,
    ) -> Vec<f32> {
        let nc = cols.len();
        let mut y = vec![0.0; m * nc];
        for i in 0..m {
            for (j, c) in cols.clone().enumerate() {
                let mut s = f64::from(bias[j]) + f64::from(residual[i * nc + j]);
                for kk in 0..k {
                    s += f64::from(a[i * k + kk]) * f64::from(w[kk * n + c]);
                }
                let v = s as f32;
                y[i * nc + j] = if relu { v.max(0.0) } else { v };
            }
        }
        y
    }

    /// The kernels this CPU runs (faer's always; AVX2 and AVX-512 where it has them).
    fn kernels() -> impl Iterator<Item = Kernel> {
        Kernel::ALL
            .into_iter()
            .filter(|k| k.missing_feature().is_none())
    }

    /// Each kernel this CPU runs with each precision it stores (faer's: f32 only).
    fn packs() -> impl Iterator<Item = Pack> {
        kernels().flat_map(|kernel| {
            let precisions: &[WeightPrecision] = if kernel == Kernel::Faer {
                &[WeightPrecision::F32]
            } else {
                &[WeightPrecision::F32, WeightPrecision::Bf16]
            };
            precisions
                .iter()
                .map(move |&precision| Pack { kernel, precision })
        })
    }

    /// `w` as the kernels multiply by it with `precision` (bf16: each value rounded).
    fn stored(w: &[f32], precision: WeightPrecision) -> Vec<f32> {
        match precision {
            WeightPrecision::Bf16 => w.iter().map(|&x| Bf16::from_f32(x).to_f32()).collect(),
            _ => w.to_vec(),
        }
    }

    /// The panel width of `kernel` (1: row-major, any split).
    fn nr(kernel: Kernel) -> usize {
        kernel.simd().map_or(1, super::Simd::nr)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(96))]
        /// Any shape (partial tiles and panels: ragged rows and columns of every
        /// kernel's tile, empty products), any panel-aligned column range, with and
        /// without the epilogue's parts: every kernel this CPU has gives the
        /// definition's result (the AVX2 one also on a CPU with AVX-512F), with f32
        /// weights and with bf16 ones (against the definition on the rounded weights:
        /// the widening to f32 is exact, the accumulation f32).
        #[test]
        fn products_match_the_definition(
            m in 0_usize..30,
            // One block of the inner dimension, and several (partial last block).
            k in prop_oneof![0_usize..70, 250_usize..530],
            n in 1_usize..100,
            first_panel in 0_usize..6,
            with_bias: bool,
            with_residual: bool,
            relu: bool,
            seed in 0_u32..1000,
        ) {
            let a = values(m * k, seed);
            let w = values(k * n, seed + 1);
            for pack in packs() {
                let kernel = pack.kernel;
                let nr = nr(kernel).max(16);
                let start = (first_panel * nr).min((n - 1) / nr * nr);
                let cols = start..n;
                let nc = cols.len();
                let bias = if with_bias { values(nc, seed + 2) } else { vec![0.0; nc] };
                let residual =
                    if with_residual { values(m * nc, seed + 3) } else { vec![0.0; m * nc] };
                let w_as_stored = stored(&w, pack.precision);
                let want =
                    reference(&a, &w_as_stored, (m, k, n), cols.clone(), &bias, &residual, relu);
                let weights = Weights::new(w.clone(), k, n, 0, pack);
                prop_assert_eq!(weights.kernel(), kernel);
                prop_assert_eq!(weights.precision(), pack.precision);
                let view = weights.view().cols(cols.clone());
                let mut got = vec![f32::NAN; m * nc];
                let epi = Epilogue {
                    bias: with_bias.then_some(bias.as_slice()),
                    residual: with_residual.then(|| MatRef::from_row_major_slice(&residual, m, nc)),
                    relu,
                };
                view.product(
                    MatMut::from_row_major_slice_mut(&mut got, m, nc),
                    MatRef::from_row_major_slice(&a, m, k),
                    epi,
                );
                for (g, w) in got.iter().zip(&want) {
                    prop_assert!(
                        (g - w).abs() <= 1e-5 * (1.0 + w.abs()),
                        "{:?}: {} vs {}", pack, g, w
                    );
                }
            }
        }
    }

    /// A kernel the CPU lacks is named with the missing feature; faer runs anywhere, and
    /// the best kernel is one that runs.
    #[test]
    fn kernels_name_the_missing_feature() {
        assert_eq!(Kernel::Faer.missing_feature(), None);
        assert_eq!(Kernel::best().missing_feature(), None);
        #[cfg(target_arch = "x86_64")]
        {
            let avx512 = std::arch::is_x86_feature_detected!("avx512f");
            let avx2 = std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma");
            assert_eq!(Kernel::Avx512.missing_feature().is_none(), avx512);
            assert_eq!(Kernel::Avx2.missing_feature().is_none(), avx2);
            let best = match (avx512, avx2) {
                (true, _) => Kernel::Avx512,
                (false, true) => Kernel::Avx2,
                _ => Kernel::Faer,
            };
            assert_eq!(Kernel::best(), best);
        }
        #[cfg(target_arch = "x86_64")]
        assert_eq!(Kernel::Neon.missing_feature(), Some("neon"));
        #[cfg(target_arch = "aarch64")]
        {
            assert_eq!(Kernel::Neon.missing_feature(), None);
            assert_eq!(Kernel::best(), Kernel::Neon);
        }
        #[cfg(not(target_arch = "x86_64"))]
        assert_eq!(Kernel::Avx2.missing_feature(), Some("avx2"));
    }

    /// Weights that do not outweigh the activations stay row-major for faer (f32), on
    /// x86-64; the NEON kernel packs them too.
    #[test]
    fn small_weights_stay_row_major() {
        for pack in packs() {
            let w = Weights::new(values(8 * 16, 1), 8, 16, 17, pack);
            if pack.kernel == Kernel::Neon {
                assert_eq!((w.kernel(), w.precision()), (Kernel::Neon, pack.precision));
            } else {
                assert_eq!(
                    (w.kernel(), w.precision()),
                    (Kernel::Faer, WeightPrecision::F32)
                );
            }
        }
    }

    /// bf16 rounding: exact values stay, ties go to the even neighbour, the rest to the
    /// nearest; NaN stays NaN, infinities stay, the largest finite f32 overflows to
    /// infinity; every rounded value is within 2^-8 relative of the f32.
    #[test]
    fn bf16_rounds_to_nearest_even() {
        let bf = |x: f32| Bf16::from_f32(x).to_f32();
        for x in [
            0.0,
            -0.0,
            1.0,
            -2.5,
            0.15625,
            f32::INFINITY,
            f32::NEG_INFINITY,
        ] {
            assert_eq!(bf(x).to_bits(), x.to_bits(), "{x}");
        }
        // 1 + 2^-8 is halfway between 1 and 1 + 2^-7: to 1 (even); 1 + 3 * 2^-8 is
        // halfway between 1 + 2^-7 (odd) and 1 + 2^-6: to 1 + 2^-6.
        assert_eq!(bf(1.0 + 2.0_f32.powi(-8)), 1.0);
        assert_eq!(bf(1.0 + 3.0 * 2.0_f32.powi(-8)), 1.0 + 2.0_f32.powi(-6));
        // Just above halfway rounds up, just below down.
        assert_eq!(
            bf(1.0 + 2.0_f32.powi(-8) + 2.0_f32.powi(-20)),
            1.0 + 2.0_f32.powi(-7)
        );
        assert_eq!(bf(1.0 + 2.0_f32.powi(-8) - 2.0_f32.powi(-20)), 1.0);
        assert!(bf(f32::NAN).is_nan());
        assert!(bf(f32::from_bits(0x7f80_0001)).is_nan());
        assert_eq!(bf(f32::MAX), f32::INFINITY);
        for x in values(10_000, 5) {
            assert!((bf(x) - x).abs() <= x.abs() * 2.0_f32.powi(-8), "{x}");
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// The attention's products, scores `q k^T` (right-hand side a transposed
        /// row-major view) and context `scores v` (row-major views of wider matrices),
        /// with every kernel this CPU has: the definition's result.
        #[test]
        fn attention_products_match_the_definition(
            m in 0_usize..20,
            k in 0_usize..40,
            n in 0_usize..40,
            pad in 0_usize..3,
            seed in 0_u32..1000,
        ) {
            let alpha = 0.37;
            let lhs_buf = values(m * (k + pad), seed);
            let lhs = MatRef::from_row_major_slice(&lhs_buf, m, k + pad).subcols(0, k);
            // rhs [k, n], once as the transpose of a row-major [n, k + pad] matrix and
            // once as a row-major [k, n + pad] one.
            let t_buf = values(n * (k + pad), seed + 1);
            let r_buf = values(k * (n + pad), seed + 2);
            let rhs_t = MatRef::from_row_major_slice(&t_buf, n, k + pad).subcols(0, k).transpose();
            let rhs_r = MatRef::from_row_major_slice(&r_buf, k, n + pad).subcols(0, n);
            for kernel in kernels() {
                for rhs in [rhs_t, rhs_r] {
                    let mut out = vec![f32::NAN; m * (n + pad)];
                    let dst = MatMut::from_row_major_slice_mut(&mut out, m, n + pad).subcols_mut(0, n);
                    attention_product(kernel, dst, lhs, rhs, alpha);
                    for i in 0..m {
                        for j in 0..n {
                            let want: f64 = (0..k)
                                .map(|kk| f64::from(lhs[(i, kk)]) * f64::from(rhs[(kk, j)]))
                                .sum::<f64>() * f64::from(alpha);
                            let got = out[i * (n + pad) + j];
                            prop_assert!(
                                (f64::from(got) - want).abs() <= 1e-5 * (1.0 + want.abs()),
                                "{:?} ({}, {}): {} vs {}", kernel, i, j, got, want
                            );
                        }
                    }
                }
            }
        }
    }

    /// A strided left-hand side and output (views into wider matrices) work.
    #[test]
    fn strided_operands() {
        let (m, k, n) = (13, 20, 40);
        let wide_a = values(m * 2 * k, 7);
        let w = values(k * n, 8);
        let a: Vec<f32> = (0..m)
            .flat_map(|i| wide_a[i * 2 * k..i * 2 * k + k].to_vec())
            .collect();
        for pack in packs() {
            let kernel = pack.kernel;
            let w = stored(&w, pack.precision);
            let want = reference(
                &a,
                &w,
                (m, k, n),
                0..n,
                &vec![0.0; n],
                &vec![0.0; m * n],
                false,
            );
            let weights = Weights::new(w, k, n, 0, pack);
            let mut wide = vec![0.0; m * 3 * n];
            let dst = MatMut::from_row_major_slice_mut(&mut wide, m, 3 * n).subcols_mut(n, n);
            let lhs = MatRef::from_row_major_slice(&wide_a, m, 2 * k).subcols(0, k);
            weights.view().product(dst, lhs, Epilogue::default());
            for i in 0..m {
                for j in 0..n {
                    let g = wide[i * 3 * n + n + j];
                    assert!((g - want[i * n + j]).abs() < 1e-5, "{kernel:?} ({i}, {j})");
                }
            }
        }
    }
}
