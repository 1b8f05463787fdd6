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
//! There are two hand-written tile kernels, picked at load ([`Kernel`]):
//! - AVX-512F: 32-column panels, 12 x 32 accumulators in 24 `zmm` registers;
//! - AVX2 + FMA: 16-column panels, 6 x 16 accumulators in 12 of the 16 `ymm`
//!   registers (two for the panel row, one for the broadcast).
//!
//! Both broadcast the left-hand side once per row and step and prefetch the next panel
//! into L2 while the current one is used. A layer packs its weights for the chosen
//! kernel when they are at least as large as the activations they multiply (the early
//! convolutions, thousands of pixels by 64–128 channels, stay with faer, whose kernels
//! are a little faster there); every other product, and all of them with
//! [`Kernel::Faer`], is faer's, on the row-major weights ([`Weights`]).
//!
//! This module and [`super::team`] are the crate's only `unsafe` code: the kernels read
//! their operands through raw pointers, after the safe entry point has checked every
//! bound they rely on and that the CPU has the instructions they are compiled for.
#![allow(unsafe_code)]

use core::ops::Range;

use faer::reborrow::ReborrowMut;
use faer::{ContiguousFwd, MatMut, MatRef};

use super::lanes::vectorised;
use super::net::matmul;

/// Widest packed panel (the AVX-512 kernel's): row-major splits stay on its multiples.
const NR_MAX: usize = 32;
/// Alignment of every panel, in f32 (64 bytes: one cache line).
const ALIGN: usize = 16;
/// f32 per cache line.
const LINE: usize = 16;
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
    /// Row-major weights, faer's matrix multiply for every product.
    Faer,
}

impl Kernel {
    /// Every kernel, fastest first.
    #[cfg(test)]
    pub(super) const ALL: [Self; 3] = [Self::Avx512, Self::Avx2, Self::Faer];

    /// The fastest kernel this CPU runs.
    pub(super) fn best() -> Self {
        [Self::Avx512, Self::Avx2]
            .into_iter()
            .find(|k| k.missing_feature().is_none())
            .unwrap_or(Self::Faer)
    }

    /// The first CPU feature the kernel needs that this CPU lacks (`None`: it runs here).
    pub(super) fn missing_feature(self) -> Option<&'static str> {
        let needs: &[&'static str] = match self {
            Self::Avx512 => &["avx512f"],
            Self::Avx2 => &["avx2", "fma"],
            Self::Faer => &[],
        };
        needs.iter().copied().find(|&f| !has_feature(f))
    }

    /// The packed tile kernel (`None` for faer).
    fn simd(self) -> Option<Simd> {
        match self {
            Self::Avx512 => Some(Simd::Avx512),
            Self::Avx2 => Some(Simd::Avx2),
            Self::Faer => None,
        }
    }
}

/// Whether this CPU has the x86-64 feature `f` (one of the names [`Kernel`] uses);
/// false on other architectures.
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
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = f;
        false
    }
}

/// A packed tile kernel: its panel width and tile height.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Simd {
    Avx512,
    Avx2,
}

impl Simd {
    /// Columns per panel.
    const fn nr(self) -> usize {
        match self {
            Self::Avx512 => 32,
            Self::Avx2 => 16,
        }
    }

    /// Rows per tile.
    const fn mr(self) -> usize {
        match self {
            Self::Avx512 => 12,
            Self::Avx2 => 6,
        }
    }

    fn kernel(self) -> Kernel {
        match self {
            Self::Avx512 => Kernel::Avx512,
            Self::Avx2 => Kernel::Avx2,
        }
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

/// A `[k, n]` weight matrix in `nr`-column panels (`nr` the kernel's): panel `p` holds
/// columns `p * nr..(p + 1) * nr` of every row, row after row, zero-padded past `n`.
pub(super) struct PackedMatrix {
    k: usize,
    n: usize,
    simd: Simd,
    /// Start of panel 0 in `buf` (64-byte alignment).
    offset: usize,
    buf: Vec<f32>,
}

impl PackedMatrix {
    /// Packs the row-major `[k, n]` matrix `w` (`w[r * n + c]`) for `simd`.
    fn from_row_major(w: &[f32], k: usize, n: usize, simd: Simd) -> Self {
        assert_eq!(w.len(), k * n, "weights of {k} x {n}");
        let nr = simd.nr();
        let panels = n.div_ceil(nr);
        let mut buf = vec![0.0_f32; panels * k * nr + ALIGN];
        let offset = buf.as_ptr().align_offset(ALIGN * 4).min(ALIGN);
        for p in 0..panels {
            let cols = nr.min(n - p * nr);
            let panel = &mut buf[offset + p * k * nr..][..k * nr];
            for (r, row) in panel.chunks_exact_mut(nr).enumerate() {
                row[..cols].copy_from_slice(&w[r * n + p * nr..][..cols]);
            }
        }
        Self {
            k,
            n,
            simd,
            offset,
            buf,
        }
    }

    /// All columns.
    pub(super) fn view(&self) -> Packed<'_> {
        Packed {
            m: self,
            cols: 0..self.n,
        }
    }

    fn panel(&self, p: usize) -> &[f32] {
        let len = self.k * self.simd.nr();
        &self.buf[self.offset + p * len..][..len]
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
    /// The row-major `[k, n]` matrix `w`, packed for `kernel` when it is a packed one
    /// (AVX-512 or AVX2) and `rows` (the activation rows each product multiplies) are at
    /// most `n`; row-major otherwise.
    ///
    /// # Panics
    /// When it would pack for a kernel this CPU lacks ([`Kernel::missing_feature`]; the
    /// load checks the kernel first).
    pub(super) fn new(w: Vec<f32>, k: usize, n: usize, rows: usize, kernel: Kernel) -> Self {
        match kernel.simd() {
            Some(simd) if rows <= n => {
                assert!(
                    kernel.missing_feature().is_none(),
                    "{kernel:?} kernel on a CPU without it"
                );
                Self::Packed(PackedMatrix::from_row_major(&w, k, n, simd))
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
fn gemm(mut dst: MatMut<'_, f32>, lhs: MatRef<'_, f32>, rhs: &Packed<'_>, epi: Epilogue<'_>) {
    let simd = rhs.m.simd;
    // Cached by the standard library: a load and a test per product.
    let missing = simd.kernel().missing_feature();
    assert!(missing.is_none(), "packed products need {missing:?}");
    let (m, k, n) = (lhs.nrows(), rhs.m.k, rhs.ncols());
    if m == 0 || n == 0 {
        return;
    }
    let (nr, mr) = (simd.nr(), simd.mr());
    let first = rhs.cols.start / nr;
    let panels = n.div_ceil(nr);
    let blocks = k.div_ceil(KC).max(1);
    // Rows `kb * KC..` of panel `p`, and the weights that follow them in memory.
    let block = |p: usize, kb: usize| {
        let (k0, kc) = (kb * KC, KC.min(k - kb * KC));
        &rhs.m.panel(first + p)[k0 * nr..(k0 + kc) * nr]
    };
    let tile = |dst: &mut MatMut<'_, f32>, (p, kb): (usize, usize), r0: usize, prefetch: &[f32]| {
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
            accumulate: kb > 0,
            finish: kb + 1 == blocks,
        };
        let out = dst.rb_mut().submatrix_mut(r0, c0, rows, cols);
        #[cfg(target_arch = "x86_64")]
        match simd {
            // SAFETY: checked at the top of `gemm` that the CPU has AVX-512F.
            Simd::Avx512 => unsafe { avx512::tile(t, out) },
            // SAFETY: checked at the top of `gemm` that the CPU has AVX2 and FMA.
            Simd::Avx2 => unsafe { avx2::tile(t, out) },
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = (t, out);
    };
    // The bigger operand is read once: weights block by block when they outweigh the
    // activations (transformer, deep layers), activation rows otherwise (early convs).
    if k * n >= m * k {
        // Each tile of a block also prefetches its share of the next `KC * nr` weights
        // in memory (blocks lie one after another) into L2, so they stream from memory
        // while the arithmetic runs. (Two or four blocks ahead measured the same.)
        let tiles = m.div_ceil(mr);
        let data = &rhs.m.buf[rhs.m.offset + first * k * nr..][..panels * k * nr];
        for p in 0..panels {
            for kb in 0..blocks {
                let at = (p * k + kb * KC + KC) * nr;
                let ahead = data.get(at.min(data.len())..(at + KC * nr).min(data.len()));
                let lines = ahead.map_or(0, |b| b.len() / LINE);
                for t in 0..tiles {
                    let pf = ahead.map(|b| {
                        let (l0, l1) = (t * lines / tiles, (t + 1) * lines / tiles);
                        &b[l0 * LINE..l1 * LINE]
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
/// row-major, `b` those `kc` rows of one panel, and the epilogue's parts for the
/// tile's `cols <= nr` output columns.
// Read only by the x86-64 tile kernels: elsewhere no packed matrix exists
// (`Weights::new`), and `gemm` stops at its feature check.
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
struct Tile<'a> {
    a: MatRef<'a, f32>,
    b: &'a [f32],
    bias: Option<&'a [f32]>,
    residual: Option<MatRef<'a, f32>>,
    relu: bool,
    /// Weights to prefetch into L2 while this tile runs (whole cache lines).
    prefetch: &'a [f32],
    /// Add to the output (the earlier blocks' sum) rather than overwrite it.
    accumulate: bool,
    /// The last block: apply the epilogue.
    finish: bool,
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use core::arch::x86_64::{
        __m512, __mmask16, _MM_HINT_T1, _mm_prefetch, _mm512_add_ps, _mm512_fmadd_ps,
        _mm512_load_ps, _mm512_mask_storeu_ps, _mm512_maskz_loadu_ps, _mm512_max_ps,
        _mm512_set1_ps, _mm512_setzero_ps,
    };

    use faer::MatMut;
    use faer::reborrow::{Reborrow, ReborrowMut};

    use super::{LINE, Simd, Tile};

    const NR: usize = Simd::Avx512.nr();
    const MR: usize = Simd::Avx512.mr();

    /// # Safety
    /// The CPU must have AVX-512F. (Every bound the kernel reads or writes within is
    /// checked here, before the first pointer access.)
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn tile(t: Tile<'_>, out: MatMut<'_, f32>) {
        let rows = out.nrows();
        assert!(rows <= MR && out.ncols() <= NR && t.a.nrows() == rows);
        assert!(t.b.len() == t.a.ncols() * NR && t.b.as_ptr().addr().is_multiple_of(64));
        // SAFETY: checked above: the panel holds k rows of NR values, 64-byte aligned;
        // `a` has `rows` rows of k values at its row stride.
        unsafe {
            match rows {
                1 => tile_rows::<1>(t, out),
                2 => tile_rows::<2>(t, out),
                3 => tile_rows::<3>(t, out),
                4 => tile_rows::<4>(t, out),
                5 => tile_rows::<5>(t, out),
                6 => tile_rows::<6>(t, out),
                7 => tile_rows::<7>(t, out),
                8 => tile_rows::<8>(t, out),
                9 => tile_rows::<9>(t, out),
                10 => tile_rows::<10>(t, out),
                11 => tile_rows::<11>(t, out),
                12 => tile_rows::<12>(t, out),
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
    unsafe fn tile_rows<const R: usize>(t: Tile<'_>, mut out: MatMut<'_, f32>) {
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
        let pf_lines = t.prefetch.len() / LINE;
        for kk in 0..k {
            if kk < pf_lines {
                _mm_prefetch::<_MM_HINT_T1>(pf.wrapping_add(kk * LINE).cast());
            }
            if k + kk < pf_lines {
                _mm_prefetch::<_MM_HINT_T1>(pf.wrapping_add((k + kk) * LINE).cast());
            }
            // SAFETY: kk < k, so the panel row kk and a[r, kk] for r < R are in bounds.
            unsafe {
                let b0 = _mm512_load_ps(b.add(kk * NR));
                let b1 = _mm512_load_ps(b.add(kk * NR + 16));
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
        _mm256_cmpgt_epi32, _mm256_fmadd_ps, _mm256_load_ps, _mm256_loadu_ps, _mm256_maskload_ps,
        _mm256_maskstore_ps, _mm256_max_ps, _mm256_set1_epi32, _mm256_setr_epi32,
        _mm256_setzero_ps, _mm256_storeu_ps,
    };

    use faer::MatMut;
    use faer::reborrow::{Reborrow, ReborrowMut};

    use super::{LINE, Simd, Tile};

    const NR: usize = Simd::Avx2.nr();
    const MR: usize = Simd::Avx2.mr();
    /// f32 per `ymm` register.
    const LANES: usize = 8;

    /// # Safety
    /// The CPU must have AVX2 and FMA. (Every bound the kernel reads or writes within is
    /// checked here, before the first pointer access.)
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn tile(t: Tile<'_>, out: MatMut<'_, f32>) {
        let rows = out.nrows();
        assert!(rows <= MR && out.ncols() <= NR && t.a.nrows() == rows);
        assert!(t.b.len() == t.a.ncols() * NR && t.b.as_ptr().addr().is_multiple_of(32));
        // SAFETY: checked above: the panel holds k rows of NR values, 32-byte aligned;
        // `a` has `rows` rows of k values at its row stride; the caller's CPU has AVX2
        // and FMA.
        unsafe {
            match rows {
                1 => tile_rows::<1>(t, out),
                2 => tile_rows::<2>(t, out),
                3 => tile_rows::<3>(t, out),
                4 => tile_rows::<4>(t, out),
                5 => tile_rows::<5>(t, out),
                6 => tile_rows::<6>(t, out),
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
    unsafe fn tile_rows<const R: usize>(t: Tile<'_>, mut out: MatMut<'_, f32>) {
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
        let pf_lines = t.prefetch.len() / LINE;
        for kk in 0..k {
            if kk < pf_lines {
                _mm_prefetch::<_MM_HINT_T1>(pf.wrapping_add(kk * LINE).cast());
            }
            if k + kk < pf_lines {
                _mm_prefetch::<_MM_HINT_T1>(pf.wrapping_add((k + kk) * LINE).cast());
            }
            // SAFETY: kk < k, so the panel row kk (32-byte aligned: the panel is, and NR
            // values are 64 bytes) and a[r, kk] for r < R are in bounds.
            unsafe {
                let b0 = _mm256_load_ps(b.add(kk * NR));
                let b1 = _mm256_load_ps(b.add(kk * NR + LANES));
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

#[cfg(test)]
mod tests {
    use faer::{MatMut, MatRef};
    use proptest::prelude::*;

    use super::{Epilogue, Kernel, Weights};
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

    /// The panel width of `kernel` (1: row-major, any split).
    fn nr(kernel: Kernel) -> usize {
        kernel.simd().map_or(1, super::Simd::nr)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(96))]
        /// Any shape (partial tiles and panels: ragged rows and columns of every
        /// kernel's tile, empty products), any panel-aligned column range, with and
        /// without the epilogue's parts: every kernel this CPU has gives the
        /// definition's result (the AVX2 one also on a CPU with AVX-512F).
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
            for kernel in kernels() {
                let nr = nr(kernel).max(16);
                let start = (first_panel * nr).min((n - 1) / nr * nr);
                let cols = start..n;
                let nc = cols.len();
                let bias = if with_bias { values(nc, seed + 2) } else { vec![0.0; nc] };
                let residual =
                    if with_residual { values(m * nc, seed + 3) } else { vec![0.0; m * nc] };
                let want = reference(&a, &w, (m, k, n), cols.clone(), &bias, &residual, relu);
                let weights = Weights::new(w.clone(), k, n, 0, kernel);
                prop_assert_eq!(weights.kernel(), kernel);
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
                        "{:?}: {} vs {}", kernel, g, w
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
        #[cfg(not(target_arch = "x86_64"))]
        assert_eq!(Kernel::Avx2.missing_feature(), Some("avx2"));
    }

    /// Weights that do not outweigh the activations stay row-major for faer.
    #[test]
    fn small_weights_stay_row_major() {
        for kernel in kernels() {
            let w = Weights::new(values(8 * 16, 1), 8, 16, 17, kernel);
            assert_eq!(w.kernel(), Kernel::Faer);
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
        let want = reference(
            &a,
            &w,
            (m, k, n),
            0..n,
            &vec![0.0; n],
            &vec![0.0; m * n],
            false,
        );
        for kernel in kernels() {
            let weights = Weights::new(w.clone(), k, n, 0, kernel);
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
