//! Matrix products against weights packed once at load.
//!
//! Every product of the forward multiplies activations (row-major, rows = pixels,
//! Winograd tiles or tokens) by a weight matrix that never changes. A general GEMM
//! repacks that matrix into its own panel layout on every call, which for the
//! transformer and the deep layers (each weight used by 20–82 rows) costs as much as
//! the arithmetic and pulls every weight through the caches twice. Here the weights are
//! packed at load into [`NR`]-column panels, each `[k][NR]` contiguous and 64-byte
//! aligned, so a product streams each panel once, sequentially, and the kernel
//! accumulates a `rows x NR` tile of the result in registers over the whole `k`
//! before applying the bias, residual and ReLU on the way out (no second pass).
//!
//! The tile kernel is hand-written for AVX-512F (12 x 32 accumulators in 24 `zmm`
//! registers, one broadcast of the left-hand side per row and step, the next panel
//! prefetched into L2 while the current one is used). A layer packs its weights when
//! the CPU has AVX-512F and the weights are at least as large as the activations they
//! multiply (the early convolutions, thousands of pixels by 64–128 channels, stay with
//! faer, whose kernels are a little faster there); every other product is faer's, on
//! the row-major weights ([`Weights`]).
//!
//! This module and [`super::team`] are the crate's only `unsafe` code: the AVX-512
//! kernel reads its operands through raw pointers, after the safe entry point has
//! checked every bound the kernel relies on.
#![allow(unsafe_code)]

use core::ops::Range;

use faer::reborrow::ReborrowMut;
use faer::{ContiguousFwd, MatMut, MatRef};

use super::lanes::vectorised;
use super::net::matmul;

/// Columns per packed panel (two AVX-512 registers of f32).
pub(super) const NR: usize = 32;
/// Rows of the AVX-512 tile.
const MR: usize = 12;
/// Alignment of every panel, in f32 (64 bytes: one cache line).
const ALIGN: usize = 16;
/// f32 per cache line.
const LINE: usize = 16;
/// Rows of the inner dimension per block: one tile's slice of the left-hand side (12 x
/// 256 values) and of a panel (256 x 32) fit in L1 together.
const KC: usize = 256;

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

/// A `[k, n]` weight matrix in [`NR`]-column panels: panel `p` holds columns
/// `p * NR..(p + 1) * NR` of every row, row after row, zero-padded past `n`.
pub(super) struct PackedMatrix {
    k: usize,
    n: usize,
    /// Start of panel 0 in `buf` (64-byte alignment).
    offset: usize,
    buf: Vec<f32>,
}

impl PackedMatrix {
    /// Packs the row-major `[k, n]` matrix `w` (`w[r * n + c]`).
    pub(super) fn from_row_major(w: &[f32], k: usize, n: usize) -> Self {
        assert_eq!(w.len(), k * n, "weights of {k} x {n}");
        let panels = n.div_ceil(NR);
        let mut buf = vec![0.0_f32; panels * k * NR + ALIGN];
        let offset = buf.as_ptr().align_offset(ALIGN * 4).min(ALIGN);
        for p in 0..panels {
            let cols = NR.min(n - p * NR);
            let panel = &mut buf[offset + p * k * NR..][..k * NR];
            for (r, row) in panel.chunks_exact_mut(NR).enumerate() {
                row[..cols].copy_from_slice(&w[r * n + p * NR..][..cols]);
            }
        }
        Self { k, n, offset, buf }
    }

    /// All columns.
    pub(super) fn view(&self) -> Packed<'_> {
        Packed {
            m: self,
            cols: 0..self.n,
        }
    }

    fn panel(&self, p: usize) -> &[f32] {
        &self.buf[self.offset + p * self.k * NR..][..self.k * NR]
    }
}

/// Columns `cols` of a [`PackedMatrix`]; `cols.start` is a multiple of [`NR`].
#[derive(Clone)]
pub(super) struct Packed<'a> {
    m: &'a PackedMatrix,
    cols: Range<usize>,
}

impl<'a> Packed<'a> {
    /// Columns `cols` of this view (relative to it); `cols.start` a multiple of [`NR`].
    pub(super) fn cols(&self, cols: Range<usize>) -> Self {
        assert!(cols.start.is_multiple_of(NR) && cols.end <= self.ncols());
        Self {
            m: self.m,
            cols: self.cols.start + cols.start..self.cols.start + cols.end,
        }
    }

    pub(super) fn ncols(&self) -> usize {
        self.cols.len()
    }
}

/// Whether this CPU runs the packed kernel (x86-64 with AVX-512F).
pub(super) fn avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        return true;
    }
    false
}

/// A layer's `[k, n]` weight matrix, in the form its products run fastest with.
pub(super) enum Weights {
    /// Row-major, for faer.
    RowMajor { w: Vec<f32>, k: usize, n: usize },
    /// Packed for the AVX-512 kernel.
    Packed(PackedMatrix),
}

impl Weights {
    /// The row-major `[k, n]` matrix `w`, packed when this CPU has AVX-512F and `rows`
    /// (the activation rows each product multiplies) are at most `n`; `pack` false
    /// keeps it row-major regardless.
    pub(super) fn new(w: Vec<f32>, k: usize, n: usize, rows: usize, pack: bool) -> Self {
        if pack && avx512() && rows <= n {
            Self::Packed(PackedMatrix::from_row_major(&w, k, n))
        } else {
            Self::RowMajor { w, k, n }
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

    /// Columns `cols`; `cols.start` a multiple of [`NR`].
    pub(super) fn cols(&self, cols: Range<usize>) -> Self {
        match self {
            Self::RowMajor(w) => Self::RowMajor(w.subcols(cols.start, cols.len())),
            Self::Packed(p) => Self::Packed(p.cols(cols)),
        }
    }

    /// A split near column `c`, on a multiple of [`NR`]: `(at, left, right)`.
    pub(super) fn split(&self, c: usize) -> (usize, Self, Self) {
        let at = (c / NR * NR).min(self.ncols());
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

/// `dst = epilogue(lhs * rhs)` with the AVX-512 kernel, for operands that
/// [`WeightsRef::product`] has checked.
///
/// # Panics
/// When the CPU lacks AVX-512F (a `Packed` matrix only exists where [`avx512`] is
/// true).
fn gemm(mut dst: MatMut<'_, f32>, lhs: MatRef<'_, f32>, rhs: &Packed<'_>, epi: Epilogue<'_>) {
    assert!(avx512(), "packed products need AVX-512F");
    let (m, k, n) = (lhs.nrows(), rhs.m.k, rhs.ncols());
    if m == 0 || n == 0 {
        return;
    }
    let first = rhs.cols.start / NR;
    let panels = n.div_ceil(NR);
    let mr = MR;
    let blocks = k.div_ceil(KC).max(1);
    // Rows `kb * KC..` of panel `p`, and the weights that follow them in memory.
    let block = |p: usize, kb: usize| {
        let (k0, kc) = (kb * KC, KC.min(k - kb * KC));
        &rhs.m.panel(first + p)[k0 * NR..(k0 + kc) * NR]
    };
    let tile = |dst: &mut MatMut<'_, f32>, (p, kb): (usize, usize), r0: usize, prefetch: &[f32]| {
        let c0 = p * NR;
        let cols = NR.min(n - c0);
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
        // SAFETY: checked above that the CPU has AVX-512F.
        unsafe {
            avx512::tile(t, out);
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = (t, out);
    };
    // The bigger operand is read once: weights block by block when they outweigh the
    // activations (transformer, deep layers), activation rows otherwise (early convs).
    if k * n >= m * k {
        // Each tile of a block also prefetches its share of the next `KC * NR` weights
        // in memory (blocks lie one after another) into L2, so they stream from memory
        // while the arithmetic runs. (Two or four blocks ahead measured the same.)
        let tiles = m.div_ceil(mr);
        let data = &rhs.m.buf[rhs.m.offset + first * k * NR..][..panels * k * NR];
        for p in 0..panels {
            for kb in 0..blocks {
                let at = (p * k + kb * KC + KC) * NR;
                let ahead = data.get(at.min(data.len())..(at + KC * NR).min(data.len()));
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
/// tile's `cols <= NR` output columns.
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

    use super::{LINE, MR, NR, Tile};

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

#[cfg(test)]
mod tests {
    use faer::{MatMut, MatRef};
    use proptest::prelude::*;

    use super::{Epilogue, NR, Weights, avx512};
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

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// Any shape (partial tiles and panels, empty products), any panel-aligned column
        /// range, with and without the epilogue's parts: every kernel gives the
        /// definition's result.
        #[test]
        fn products_match_the_definition(
            m in 0_usize..30,
            // One block of the inner dimension, and several (partial last block).
            k in prop_oneof![0_usize..70, 250_usize..530],
            n in 1_usize..100,
            first_panel in 0_usize..3,
            with_bias: bool,
            with_residual: bool,
            relu: bool,
            seed in 0_u32..1000,
        ) {
            let start = (first_panel * NR).min((n - 1) / NR * NR);
            let cols = start..n;
            let nc = cols.len();
            let a = values(m * k, seed);
            let w = values(k * n, seed + 1);
            let bias = if with_bias { values(nc, seed + 2) } else { vec![0.0; nc] };
            let residual = if with_residual { values(m * nc, seed + 3) } else { vec![0.0; m * nc] };
            let want = reference(&a, &w, (m, k, n), cols.clone(), &bias, &residual, relu);
            for pack in [false, true] {
                let weights = Weights::new(w.clone(), k, n, 0, pack);
                prop_assert_eq!(matches!(weights, Weights::Packed(_)), pack && avx512());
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
                    prop_assert!((g - w).abs() <= 1e-5 * (1.0 + w.abs()), "pack {}: {} vs {}", pack, g, w);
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
        let want = reference(
            &a,
            &w,
            (m, k, n),
            0..n,
            &vec![0.0; n],
            &vec![0.0; m * n],
            false,
        );
        for pack in [false, true] {
            let weights = Weights::new(w.clone(), k, n, 0, pack);
            let mut wide = vec![0.0; m * 3 * n];
            let dst = MatMut::from_row_major_slice_mut(&mut wide, m, 3 * n).subcols_mut(n, n);
            let lhs = MatRef::from_row_major_slice(&wide_a, m, 2 * k).subcols(0, k);
            weights.view().product(dst, lhs, Epilogue::default());
            for i in 0..m {
                for j in 0..n {
                    let g = wide[i * 3 * n + n + j];
                    assert!((g - want[i * n + j]).abs() < 1e-5, "pack {pack} ({i}, {j})");
                }
            }
        }
    }
}
