//! The ACT inference forward pass: ResNet-18 trunk in NHWC with frozen batch norm folded
//! into the convolutions (Winograd for the 3x3 stride-1 ones, im2col GEMMs for the
//! others), then the transformer (post-norm or pre-norm, ReLU or GELU feed-forward) on
//! row-major tokens. Every matrix product
//! runs on one thread, through the layer's [`Weights`] (packed for the AVX-512, AVX2 or
//! NEON tile kernel, or row-major for faer); the forward splits the large ones (and the attention heads,
//! LayerNorm rows, pooling) between the two threads of its [`Team`], and fuses bias,
//! residual and ReLU into each thread's part.

use faer::reborrow::ReborrowMut;
use faer::{Accum, MatMut, MatRef, Par};

use super::ActError;
use super::checkpoint::{ActConfig, Activation, TensorFile, Transformer};
use super::lanes::{self, vectorised};
use super::packed::{Epilogue, Kernel, Pack, Weights, WeightsRef, attention_product};
use super::team::{SecondHalf, Team};
use super::winograd::{self, Winograd};

/// Products below this many multiply-adds run on one thread (a fork-join costs a few
/// microseconds; faer's own threshold, 2^14, goes parallel far too early).
const PAR_MIN_MACS: usize = 1 << 20;
/// Size of one block of im2col rows (see `Conv::rows`).
const IM2COL_BLOCK_BYTES: usize = 192 << 10;
/// Elementwise passes below this many values run on one thread.
const PAR_MIN_VALUES: usize = 1 << 15;

/// `vzeroupper`: faer's assembly kernels leave the upper halves of the vector registers
/// dirty, which slows every later SSE-encoded instruction until the next `vzeroupper`.
#[inline(always)]
fn clean_upper() {
    #[cfg(target_arch = "x86_64")]
    if let Some(avx) = faer::traits::pulp::core_arch::x86::Avx::try_new() {
        avx._mm256_zeroupper();
    }
}

/// A split of `0..n` near the middle, on a multiple of 32 (two AVX-512 registers of
/// f32: one AVX-512 weight panel, two AVX2 ones).
fn split(n: usize) -> usize {
    ((n / 2 + 16) / 32 * 32).min(n)
}

/// `dst = lhs * rhs * alpha` on this thread.
pub(super) fn matmul(dst: MatMut<'_, f32>, lhs: MatRef<'_, f32>, rhs: MatRef<'_, f32>, alpha: f32) {
    faer::linalg::matmul::matmul(dst, Accum::Replace, lhs, rhs, alpha, Par::Seq);
    clean_upper();
}

/// `dst = epilogue(lhs * rhs)`, split between the team's threads along the longer of the
/// output's dimensions when the product is large enough.
fn par_gemm(
    team: &mut Team,
    dst: MatMut<'_, f32>,
    lhs: MatRef<'_, f32>,
    rhs: WeightsRef<'_>,
    epi: Epilogue<'_>,
) {
    let (m, k, n) = (lhs.nrows(), lhs.ncols(), rhs.ncols());
    if team.threads() == 1 || m * k * n < PAR_MIN_MACS {
        rhs.product(dst, lhs, epi);
    } else if m >= n {
        let r = split(m);
        let (d0, d1) = dst.split_at_row_mut(r);
        let (l0, l1) = lhs.split_at_row(r);
        let (e0, e1) = epi.split_rows(r, m);
        team.join(|| rhs.product(d0, l0, e0), || rhs.product(d1, l1, e1));
    } else {
        let (c, r0, r1) = rhs.split(split(n));
        let (d0, d1) = dst.split_at_col_mut(c);
        let (e0, e1) = epi.split_cols(c, n);
        team.join(|| r0.product(d0, lhs, e0), || r1.product(d1, lhs, e1));
    }
}

/// Runs `f(part, offset)` on the two halves of `data` (split at a multiple of `unit`
/// values), one per thread, or on all of it when the team has one thread or `data` is
/// short.
fn par_chunks(
    team: &mut Team,
    data: &mut [f32],
    unit: usize,
    f: impl Fn(&mut [f32], usize) + Sync,
) {
    let units = data.len() / unit.max(1);
    if team.threads() == 1 || data.len() < PAR_MIN_VALUES || units < 2 {
        f(data, 0);
        return;
    }
    let at = units / 2 * unit;
    let (a, b) = data.split_at_mut(at);
    team.join(|| f(a, 0), || f(b, at));
}

/// Makes `buf` at least `n` long. Working buffers only grow: shrinking and growing back
/// (the layers' sizes differ) would zero-fill the regrown part every forward.
pub(super) fn grow(buf: &mut Vec<f32>, n: usize) {
    if buf.len() < n {
        buf.resize(n, 0.0);
    }
}

/// A PyTorch weight `[rows, cols]` (row-major) transposed to `[cols, rows]`, so products
/// read it as a row-major right-hand side (measured 5-10 % faster in faer than a
/// transposed view).
fn transposed(w: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut t = vec![0.0; w.len()];
    for r in 0..rows {
        for c in 0..cols {
            t[c * rows + r] = w[r * cols + c];
        }
    }
    t
}

/// A convolution with its batch norm folded in: weights `[k * k * cin, cout]` in
/// (ky, kx, cin) row order, to multiply NHWC im2col rows.
struct Conv {
    cin: usize,
    cout: usize,
    k: usize,
    stride: usize,
    pad: usize,
    /// im2col weights `[k * k * cin, cout]` (empty when `winograd` is used).
    w: Weights,
    b: Vec<f32>,
    /// The Winograd form of 3x3 stride-1 convolutions.
    winograd: Option<Winograd>,
}

impl Conv {
    /// The convolution `conv` with batch norm `bn` folded in, for an input map of
    /// `in_hw` (which decides the weights' form, see [`Weights::new`]).
    fn load(
        t: &mut TensorFile,
        (conv, bn): (&str, &str),
        (cout, cin, k, stride, pad): (usize, usize, usize, usize, usize),
        in_hw: (usize, usize),
        pack: Pack,
    ) -> Result<Self, ActError> {
        let w = t.take(&format!("{conv}.weight"), &[cout, cin, k, k])?;
        let gamma = t.take(&format!("{bn}.weight"), &[cout])?;
        let beta = t.take(&format!("{bn}.bias"), &[cout])?;
        let mean = t.take(&format!("{bn}.running_mean"), &[cout])?;
        let var = t.take(&format!("{bn}.running_var"), &[cout])?;
        // torchvision FrozenBatchNorm2d: scale = w * rsqrt(var + 1e-5), bias = b - mean * scale.
        let scale: Vec<f32> = (0..cout)
            .map(|o| gamma[o] * (var[o] + 1e-5).sqrt().recip())
            .collect();
        let b = (0..cout).map(|o| beta[o] - mean[o] * scale[o]).collect();
        let mut packed = vec![0.0; k * k * cin * cout];
        for o in 0..cout {
            for c in 0..cin {
                for ky in 0..k {
                    for kx in 0..k {
                        let src = ((o * cin + c) * k + ky) * k + kx;
                        let row = (ky * k + kx) * cin + c;
                        packed[row * cout + o] = w[src] * scale[o];
                    }
                }
            }
        }
        let lanes = |c: usize| c.is_multiple_of(winograd::LANES);
        let (h, w) = in_hw;
        let winograd = (k == 3 && stride == 1 && pad == 1 && lanes(cin) && lanes(cout))
            .then(|| Winograd::new(&packed, (cin, cout), (h, w), pack));
        let rows = ((h + 2 * pad - k) / stride + 1) * ((w + 2 * pad - k) / stride + 1);
        let kk = k * k * cin;
        let w = if winograd.is_some() {
            Weights::new(Vec::new(), 0, 0, 0, Pack::FAER)
        } else {
            Weights::new(packed, kk, cout, rows, pack)
        };
        Ok(Self {
            cin,
            cout,
            k,
            stride,
            pad,
            w,
            b,
            winograd,
        })
    }

    fn out_size(&self, h: usize, w: usize) -> (usize, usize) {
        (
            (h + 2 * self.pad - self.k) / self.stride + 1,
            (w + 2 * self.pad - self.k) / self.stride + 1,
        )
    }

    /// im2col rows `r0..r0 + col.len() / (k * k * cin)` (output pixels in raster order)
    /// of the NHWC map `x` of size `(h, w)`, for an output `ow` pixels wide.
    #[inline(always)]
    fn im2col(&self, x: &[f32], (h, w): (usize, usize), ow: usize, r0: usize, col: &mut [f32]) {
        let (k, cin) = (self.k, self.cin);
        let kk = k * k * cin;
        for (j, row) in col.chunks_exact_mut(kk).enumerate() {
            let (oy, ox) = ((r0 + j) / ow, (r0 + j) % ow);
            let ix0 = (ox * self.stride).wrapping_sub(self.pad);
            for ky in 0..k {
                let iy = (oy * self.stride + ky).wrapping_sub(self.pad);
                let dst = &mut row[ky * k * cin..(ky + 1) * k * cin];
                if iy >= h {
                    dst.fill(0.0);
                } else if ix0 < w && ix0 + k <= w {
                    // The kernel row lies inside the image: k pixels, contiguous in NHWC.
                    dst.copy_from_slice(&x[(iy * w + ix0) * cin..][..k * cin]);
                } else {
                    for (kx, px) in dst.chunks_exact_mut(cin).enumerate() {
                        let ix = ix0.wrapping_add(kx);
                        if ix < w {
                            px.copy_from_slice(&x[(iy * w + ix) * cin..][..cin]);
                        } else {
                            px.fill(0.0);
                        }
                    }
                }
            }
        }
    }

    /// Output rows `r0..r0 + dst.nrows()`: im2col and product block by block, each
    /// block's im2col rows small enough to stay in L2 for its product (the whole
    /// matrix, 11 MB for the stem, went through memory), with `col` as the block
    /// buffer.
    #[allow(clippy::too_many_arguments)]
    fn rows(
        &self,
        x: &[f32],
        hw: (usize, usize),
        ow: usize,
        r0: usize,
        col: &mut [f32],
        mut dst: MatMut<'_, f32>,
        epi: Epilogue<'_>,
    ) {
        let kk = self.k * self.k * self.cin;
        let block = (IM2COL_BLOCK_BYTES / (4 * kk)).max(16);
        let rows = dst.nrows();
        for b0 in (0..rows).step_by(block) {
            let n = block.min(rows - b0);
            let col = &mut col[..n * kk];
            self.im2col(x, hw, ow, r0 + b0, col);
            let lhs = MatRef::from_row_major_slice(col, n, kk);
            let out = dst.rb_mut().subrows_mut(b0, n);
            self.w.view().product(out, lhs, epi.subrows(b0, n));
        }
    }

    /// `out = act(conv(x) + b [+ residual])`, NHWC; returns the output size. Large
    /// outputs with more pixels than channels are split by pixel rows (each thread does
    /// its own im2col and product); the others (layer4) by output channels after a
    /// split im2col.
    #[allow(clippy::too_many_arguments)]
    fn run(
        &self,
        team: &mut Team,
        x: &[f32],
        (h, w): (usize, usize),
        out: &mut Vec<f32>,
        (col, wino_m): (&mut Vec<f32>, &mut Vec<f32>),
        residual: Option<&[f32]>,
        relu: bool,
    ) -> (usize, usize) {
        if let Some(wg) = &self.winograd {
            wg.run(team, x, (h, w), out, col, wino_m, residual, &self.b, relu);
            return (h, w);
        }
        let (oh, ow) = self.out_size(h, w);
        let (m, n) = (oh * ow, self.cout);
        let kk = self.k * self.k * self.cin;
        grow(out, m * n);
        grow(col, m * kk);
        let col = &mut col[..m * kk];
        let dst = MatMut::from_row_major_slice_mut(&mut out[..m * n], m, n);
        let epi = Epilogue {
            bias: Some(&self.b),
            residual: residual.map(|r| MatRef::from_row_major_slice(&r[..m * n], m, n)),
            relu,
        };
        let parallel = team.threads() > 1 && m * kk * n >= PAR_MIN_MACS;
        if parallel && m >= n {
            let r = split(m);
            let (c0, c1) = col.split_at_mut(r * kk);
            let (d0, d1) = dst.split_at_row_mut(r);
            let (e0, e1) = epi.split_rows(r, m);
            team.join(
                || self.rows(x, (h, w), ow, 0, c0, d0, e0),
                || self.rows(x, (h, w), ow, r, c1, d1, e1),
            );
        } else {
            par_chunks(team, col, kk, |part, at| {
                self.im2col(x, (h, w), ow, at / kk, part);
            });
            let lhs = MatRef::from_row_major_slice(col, m, kk);
            par_gemm(team, dst, lhs, self.w.view(), epi);
        }
        (oh, ow)
    }
}

struct Block {
    conv1: Conv,
    conv2: Conv,
    down: Option<Conv>,
}

/// ResNet-18 up to layer4.
struct Backbone {
    stem: Conv,
    blocks: Vec<Block>,
}

impl Backbone {
    /// The trunk for `(h, w)` images (the size decides each layer's weight form).
    fn load(t: &mut TensorFile, (h, w): (usize, usize), pack: Pack) -> Result<Self, ActError> {
        let p = "model.backbone";
        let (bn1, conv1) = (format!("{p}.bn1"), format!("{p}.conv1"));
        let stem = Conv::load(t, (&conv1, &bn1), (64, 3, 7, 2, 3), (h, w), pack)?;
        let mut hw = stem.out_size(h, w);
        hw = ((hw.0 + 2 - 3) / 2 + 1, (hw.1 + 2 - 3) / 2 + 1);
        let mut blocks = Vec::new();
        let mut cin = 64;
        for (layer, cout) in [(1, 64), (2, 128), (3, 256), (4, 512)] {
            for i in 0..2 {
                let stride = if layer > 1 && i == 0 { 2 } else { 1 };
                let b = format!("{p}.layer{layer}.{i}");
                let (c1, n1) = (format!("{b}.conv1"), format!("{b}.bn1"));
                let conv1 = Conv::load(t, (&c1, &n1), (cout, cin, 3, stride, 1), hw, pack)?;
                let mid = conv1.out_size(hw.0, hw.1);
                let (c2, n2) = (format!("{b}.conv2"), format!("{b}.bn2"));
                let conv2 = Conv::load(t, (&c2, &n2), (cout, cout, 3, 1, 1), mid, pack)?;
                let down = if stride == 2 {
                    let (cd, nd) = (format!("{b}.downsample.0"), format!("{b}.downsample.1"));
                    Some(Conv::load(t, (&cd, &nd), (cout, cin, 1, 2, 0), hw, pack)?)
                } else {
                    None
                };
                blocks.push(Block { conv1, conv2, down });
                cin = cout;
                hw = mid;
            }
        }
        Ok(Self { stem, blocks })
    }

    /// Size of the layer4 map of an `(h, w)` image.
    fn feature_hw(&self, h: usize, w: usize) -> (usize, usize) {
        let mut hw = self.stem.out_size(h, w);
        hw = ((hw.0 + 2 - 3) / 2 + 1, (hw.1 + 2 - 3) / 2 + 1);
        for b in &self.blocks {
            hw = b.conv1.out_size(hw.0, hw.1);
        }
        hw
    }
}

struct Linear {
    /// Transposed: `[n_in, n_out]`.
    w: Weights,
    b: Vec<f32>,
    n_in: usize,
    n_out: usize,
}

impl Linear {
    /// `name.weight` `[n_out, n_in]` and `name.bias`; `rows` as for [`Weights::new`].
    fn load(
        t: &mut TensorFile,
        name: &str,
        (n_out, n_in): (usize, usize),
        rows: usize,
        pack: Pack,
    ) -> Result<Self, ActError> {
        let w = t.take(&format!("{name}.weight"), &[n_out, n_in])?;
        Ok(Self::new(
            &w,
            t.take(&format!("{name}.bias"), &[n_out])?,
            (n_out, n_in),
            rows,
            pack,
        ))
    }

    /// From a PyTorch weight `[n_out, n_in]` (row-major) and bias.
    fn new(w: &[f32], b: Vec<f32>, (n_out, n_in): (usize, usize), rows: usize, pack: Pack) -> Self {
        Self {
            w: Weights::new(transposed(w, n_out, n_in), n_in, n_out, rows, pack),
            b,
            n_in,
            n_out,
        }
    }

    /// `out[s, n_out] = act(x[s, n_in] W^T + b)`.
    fn run(&self, team: &mut Team, x: &[f32], s: usize, out: &mut Vec<f32>, relu: bool) {
        grow(out, s * self.n_out);
        let dst = MatMut::from_row_major_slice_mut(&mut out[..s * self.n_out], s, self.n_out);
        let lhs = MatRef::from_row_major_slice(&x[..s * self.n_in], s, self.n_in);
        let epi = Epilogue {
            relu,
            ..Epilogue::bias(&self.b)
        };
        par_gemm(team, dst, lhs, self.w.view(), epi);
    }
}

struct Norm {
    w: Vec<f32>,
    b: Vec<f32>,
}

impl Norm {
    fn load(t: &mut TensorFile, name: &str, d: usize) -> Result<Self, ActError> {
        Ok(Self {
            w: t.take(&format!("{name}.weight"), &[d])?,
            b: t.take(&format!("{name}.bias"), &[d])?,
        })
    }

    /// In place: `x = LayerNorm(x + add)` per row (eps 1e-5).
    fn run(&self, team: &mut Team, x: &mut [f32], add: Option<&[f32]>) {
        let d = self.w.len();
        par_chunks(team, x, d, |rows, at| {
            layer_norm_rows(rows, add.map(|a| &a[at..at + rows.len()]), &self.w, &self.b);
        });
    }

    /// The pre-norm step: `x += add` (the residual sum, when given), then
    /// `out = LayerNorm(x)` per row, `x` kept.
    fn run_into(&self, team: &mut Team, x: &mut [f32], add: Option<&[f32]>, out: &mut Vec<f32>) {
        let (d, n) = (self.w.len(), x.len());
        grow(out, n);
        let (out, add) = (&mut out[..n], add.map(|a| &a[..n]));
        let rows = n / d;
        if team.threads() == 1 || n < PAR_MIN_VALUES || rows < 2 {
            layer_norm_rows_into(x, add, &self.w, &self.b, out);
            return;
        }
        let at = rows / 2 * d;
        let (x0, x1) = x.split_at_mut(at);
        let (o0, o1) = out.split_at_mut(at);
        let (a0, a1) = add.map(|a| a.split_at(at)).unzip();
        let (w, b) = (&self.w, &self.b);
        team.join(
            || layer_norm_rows_into(x0, a0, w, b, o0),
            || layer_norm_rows_into(x1, a1, w, b, o1),
        );
    }
}

/// Mean and `1 / sqrt(variance + 1e-5)` of a LayerNorm row.
#[inline(always)]
fn moments(row: &[f32]) -> (f32, f32) {
    let d = row.len() as f32;
    let mean = lanes::sum_by(row, |v| v) / d;
    let var = lanes::sum_by(row, |v| (v - mean) * (v - mean)) / d;
    (mean, (var + 1e-5).sqrt().recip())
}

vectorised! {
/// `x = LayerNorm(x + add)` for the rows of `x` (`w.len()` values each).
fn layer_norm_rows(x: &mut [f32], add: Option<&[f32]>, w: &[f32], b: &[f32]) {
    let d = w.len();
    for (r, row) in x.chunks_exact_mut(d).enumerate() {
        if let Some(a) = add {
            for (v, y) in row.iter_mut().zip(&a[r * d..(r + 1) * d]) {
                *v += y;
            }
        }
        let (mean, inv) = moments(row);
        for ((v, w), b) in row.iter_mut().zip(w).zip(b) {
            *v = (*v - mean) * inv * w + b;
        }
    }
}
}

vectorised! {
/// `x += add`, then `out = LayerNorm(x)`, for the rows of `x` (`w.len()` values each).
fn layer_norm_rows_into(x: &mut [f32], add: Option<&[f32]>, w: &[f32], b: &[f32], out: &mut [f32]) {
    let d = w.len();
    for (r, (row, o)) in x.chunks_exact_mut(d).zip(out.chunks_exact_mut(d)).enumerate() {
        if let Some(a) = add {
            for (v, y) in row.iter_mut().zip(&a[r * d..(r + 1) * d]) {
                *v += y;
            }
        }
        let (mean, inv) = moments(row);
        for (((o, v), w), b) in o.iter_mut().zip(&*row).zip(w).zip(b) {
            *o = (v - mean) * inv * w + b;
        }
    }
}
}

vectorised! {
/// Exact GELU in place (see [`lanes::gelu`]).
fn gelu_in_place(x: &mut [f32]) {
    for v in x.iter_mut() {
        *v = lanes::gelu(*v);
    }
}
}

/// The feed-forward block `linear2(act(linear1(x)))`.
struct FeedForward {
    lin1: Linear,
    lin2: Linear,
    activation: Activation,
}

impl FeedForward {
    /// `{p}.linear1` `[ff, d]` and `{p}.linear2` `[d, ff]` for `rows` rows.
    fn load(
        t: &mut TensorFile,
        p: &str,
        (d, ff): (usize, usize),
        rows: usize,
        activation: Activation,
        pack: Pack,
    ) -> Result<Self, ActError> {
        Ok(Self {
            lin1: Linear::load(t, &format!("{p}.linear1"), (ff, d), rows, pack)?,
            lin2: Linear::load(t, &format!("{p}.linear2"), (d, ff), rows, pack)?,
            activation,
        })
    }

    /// `out[rows, d]` for the `rows` rows of `x`, with `hidden` as the `[rows, ff]`
    /// buffer. ReLU is fused into the first product; GELU is a pass over its output.
    fn run(
        &self,
        team: &mut Team,
        x: &[f32],
        rows: usize,
        hidden: &mut Vec<f32>,
        out: &mut Vec<f32>,
    ) {
        let relu = self.activation == Activation::Relu;
        self.lin1.run(team, x, rows, hidden, relu);
        if self.activation == Activation::Gelu {
            let ff = self.lin1.n_out;
            par_chunks(team, &mut hidden[..rows * ff], ff, |part, _| {
                gelu_in_place(part);
            });
        }
        self.lin2.run(team, hidden, rows, out, false);
    }
}

/// `nn.MultiheadAttention` with packed `in_proj`.
///
/// The positions ACT adds to queries and keys (not values) are constant, so they are
/// folded through the projection at load: `(x + pos) W + b = x W + (pos W + b)`. A
/// forward then projects the plain rows `x` and adds a precomputed `[rows, cols]`
/// matrix in the product's epilogue: self-attention is one product for q, k and v,
/// cross-attention one for q and one for k and v.
struct Attention {
    /// `in_proj_weight` transposed: `[d, 3d]`, columns q | k | v.
    in_w: Weights,
    /// Self-attention: `[rows, 3d]`, `pos W + b` for q and k, `b` for v. Cross-attention:
    /// `[sq, d]` for q.
    q_add: Vec<f32>,
    /// Cross-attention: `[sk, 2d]`, `k_pos W + b` for k, `b` for v (empty otherwise).
    kv_add: Vec<f32>,
    out: Linear,
    d: usize,
    heads: usize,
    /// The kernel of the heads' products ([`attention_product`]).
    kernel: Kernel,
}

/// `pos[rows, d] W[:, cols] + b[cols]`, or `b[cols]` on every row when `pos` is `None`,
/// as a row-major `[rows, cols.len()]` matrix (`w` row-major `[d, 3d]`).
fn folded(
    w: &[f32],
    b: &[f32],
    pos: Option<&[f32]>,
    (rows, d): (usize, usize),
    cols: core::ops::Range<usize>,
) -> Vec<f32> {
    let n = cols.len();
    let mut out: Vec<f32> = (0..rows)
        .flat_map(|_| b[cols.clone()].iter().copied())
        .collect();
    if let Some(pos) = pos {
        let mut pw = vec![0.0; rows * n];
        matmul(
            MatMut::from_row_major_slice_mut(&mut pw, rows, n),
            MatRef::from_row_major_slice(&pos[..rows * d], rows, d),
            MatRef::from_row_major_slice(w, d, 3 * d).subcols(cols.start, n),
            1.0,
        );
        for (o, p) in out.iter_mut().zip(&pw) {
            *o += p;
        }
    }
    out
}

/// Scaled dot-product attention of the heads in `q`, `k`, `v` (`[sq | sk, heads * dh]`
/// views), into `ctx` (`[sq, heads * dh]`), with a `[sq, sk]` score buffer.
fn attend_heads(
    kernel: Kernel,
    q: MatRef<'_, f32>,
    k: MatRef<'_, f32>,
    v: MatRef<'_, f32>,
    dh: usize,
    mut ctx: MatMut<'_, f32>,
    scores: &mut [f32],
) {
    let (sq, sk) = (q.nrows(), k.nrows());
    let scores = &mut scores[..sq * sk];
    let scale = (dh as f32).sqrt().recip();
    for h in 0..q.ncols() / dh {
        attention_product(
            kernel,
            MatMut::from_row_major_slice_mut(scores, sq, sk),
            q.subcols(h * dh, dh),
            k.subcols(h * dh, dh).transpose(),
            scale,
        );
        softmax_rows(scores, sk);
        attention_product(
            kernel,
            ctx.rb_mut().subcols_mut(h * dh, dh),
            MatRef::from_row_major_slice(scores, sq, sk),
            v.subcols(h * dh, dh),
            1.0,
        );
    }
}

impl Attention {
    /// `name` (`nn.MultiheadAttention`) with the positions folded in: `q_pos`
    /// `[sq, d]` for the queries; self-attention when `kv` is `None` (keys = queries),
    /// cross-attention otherwise, with `kv = (k_pos, sk)` for the keys.
    fn load(
        t: &mut TensorFile,
        name: &str,
        (d, heads): (usize, usize),
        (q_pos, sq): (&[f32], usize),
        kv: Option<(&[f32], usize)>,
        pack: Pack,
    ) -> Result<Self, ActError> {
        let w = transposed(
            &t.take(&format!("{name}.in_proj_weight"), &[3 * d, d])?,
            3 * d,
            d,
        );
        let b = t.take(&format!("{name}.in_proj_bias"), &[3 * d])?;
        let (q_add, kv_add) = match kv {
            None => {
                let qk = folded(&w, &b, Some(q_pos), (sq, d), 0..2 * d);
                let v = folded(&w, &b, None, (sq, d), 2 * d..3 * d);
                let rows = qk.chunks_exact(2 * d).zip(v.chunks_exact(d));
                (
                    rows.flat_map(|(a, b)| a.iter().chain(b).copied()).collect(),
                    Vec::new(),
                )
            }
            Some((k_pos, sk)) => {
                let k = folded(&w, &b, Some(k_pos), (sk, d), d..2 * d);
                let v = folded(&w, &b, None, (sk, d), 2 * d..3 * d);
                let rows = k.chunks_exact(d).zip(v.chunks_exact(d));
                (
                    folded(&w, &b, Some(q_pos), (sq, d), 0..d),
                    rows.flat_map(|(a, b)| a.iter().chain(b).copied()).collect(),
                )
            }
        };
        let rows = kv.map_or(sq, |(_, sk)| sk);
        Ok(Self {
            in_w: Weights::new(w, d, 3 * d, rows, pack),
            q_add,
            kv_add,
            out: Linear::load(t, &format!("{name}.out_proj"), (d, d), sq, pack)?,
            d,
            heads,
            kernel: pack.kernel,
        })
    }

    /// `dst[rows, n] = x W[:, cols] + add` (`add` `[rows, n]`).
    fn project(
        &self,
        team: &mut Team,
        (x, rows): (&[f32], usize),
        cols: core::ops::Range<usize>,
        add: &[f32],
        dst: &mut Vec<f32>,
    ) {
        let (d, n) = (self.d, cols.len());
        grow(dst, rows * n);
        let out = MatMut::from_row_major_slice_mut(&mut dst[..rows * n], rows, n);
        let lhs = MatRef::from_row_major_slice(&x[..rows * d], rows, d);
        let epi = Epilogue {
            residual: Some(MatRef::from_row_major_slice(&add[..rows * n], rows, n)),
            ..Epilogue::default()
        };
        par_gemm(team, out, lhs, self.in_w.view().cols(cols), epi);
    }

    /// `out[rows, d] = MHA(x + pos, x + pos, x)` for the `rows` rows of `x` (the
    /// positions given at load).
    fn run_self(
        &self,
        team: &mut Team,
        x: &[f32],
        rows: usize,
        s: &mut Scratch,
        out: &mut Vec<f32>,
    ) {
        let d = self.d;
        self.project(team, (x, rows), 0..3 * d, &self.q_add, &mut s.q);
        let qkv = MatRef::from_row_major_slice(&s.q[..rows * 3 * d], rows, 3 * d);
        let (q, k, v) = (qkv.subcols(0, d), qkv.subcols(d, d), qkv.subcols(2 * d, d));
        self.attend(
            team,
            (q, k, v),
            (&mut s.scores, &mut s.scores_worker, &mut s.ctx),
            out,
        );
    }

    /// `out[sq, d] = MHA(x + q_pos, mem + k_pos, mem)` (the positions given at load).
    fn run_cross(
        &self,
        team: &mut Team,
        (x, sq): (&[f32], usize),
        (mem, sk): (&[f32], usize),
        s: &mut Scratch,
        out: &mut Vec<f32>,
    ) {
        let d = self.d;
        self.project(team, (x, sq), 0..d, &self.q_add, &mut s.q);
        self.project(team, (mem, sk), d..3 * d, &self.kv_add, &mut s.k);
        let q = MatRef::from_row_major_slice(&s.q[..sq * d], sq, d);
        let kv = MatRef::from_row_major_slice(&s.k[..sk * 2 * d], sk, 2 * d);
        let (k, v) = (kv.subcols(0, d), kv.subcols(d, d));
        self.attend(
            team,
            (q, k, v),
            (&mut s.scores, &mut s.scores_worker, &mut s.ctx),
            out,
        );
    }

    /// The heads' attention of the projected `q`, `k`, `v`, then the output projection
    /// into `out`, with score buffers for each thread and the context buffer.
    fn attend(
        &self,
        team: &mut Team,
        (q, k, v): (MatRef<'_, f32>, MatRef<'_, f32>, MatRef<'_, f32>),
        (scores, scores_worker, ctx_buf): (&mut Vec<f32>, &mut Vec<f32>, &mut Vec<f32>),
        out: &mut Vec<f32>,
    ) {
        let (d, dh) = (self.d, self.d / self.heads);
        let (sq, sk) = (q.nrows(), k.nrows());
        grow(scores, sq * sk);
        grow(scores_worker, sq * sk);
        grow(ctx_buf, sq * d);
        let ctx = MatMut::from_row_major_slice_mut(&mut ctx_buf[..sq * d], sq, d);
        if team.threads() > 1 && self.heads > 1 && sq * sk * d >= PAR_MIN_MACS / 2 {
            let c = self.heads / 2 * dh;
            let (c0, c1) = ctx.split_at_col_mut(c);
            let (q0, q1) = q.split_at_col(c);
            let (k0, k1) = k.split_at_col(c);
            let (v0, v1) = v.split_at_col(c);
            team.join(
                || attend_heads(self.kernel, q0, k0, v0, dh, c0, scores),
                || attend_heads(self.kernel, q1, k1, v1, dh, c1, scores_worker),
            );
        } else {
            attend_heads(self.kernel, q, k, v, dh, ctx, scores);
        }
        self.out.run(team, ctx_buf, sq, out, false);
    }
}

struct EncoderLayer {
    attn: Attention,
    ffn: FeedForward,
    norm1: Norm,
    norm2: Norm,
}

struct DecoderLayer {
    self_attn: Attention,
    cross_attn: Attention,
    ffn: FeedForward,
    norm1: Norm,
    norm2: Norm,
    norm3: Norm,
}

/// Working buffers, sized by the forward on zeros at load and reused after.
#[derive(Default)]
struct Scratch {
    q: Vec<f32>,
    k: Vec<f32>,
    scores: Vec<f32>,
    scores_worker: Vec<f32>,
    ctx: Vec<f32>,
    a: Vec<f32>,
    b: Vec<f32>,
    col: Vec<f32>,
    wino_m: Vec<f32>,
    ff: Vec<f32>,
    /// Pre-norm: the normalised rows a sub-layer reads.
    normed: Vec<f32>,
}

/// The loaded network with its working buffers.
pub(crate) struct Network {
    cfg: ActConfig,
    team: Team,
    /// The cameras' ResNet-18 and its projection to tokens; `None` without cameras.
    vision: Option<(Backbone, Linear)>,
    latent_token: Vec<f32>,
    state_proj: Linear,
    /// The environment state's token projection, where the checkpoint has one.
    env_proj: Option<Linear>,
    /// Tokens before the images': latent, state and, with an environment state, its.
    n_1d: usize,
    encoder: Vec<EncoderLayer>,
    /// Pre-norm: the final encoder LayerNorm (`model.encoder.norm`; LeRobot's post-norm
    /// encoder has none).
    encoder_norm: Option<Norm>,
    decoder: Vec<DecoderLayer>,
    decoder_norm: Norm,
    pre_norm: bool,
    action_head: Linear,
    velocity_head: Option<Linear>,
    scratch: Scratch,
    memory: Vec<f32>,
    tgt: Vec<f32>,
    /// Outputs, normalised, `[chunk][action]`.
    pub(crate) actions: Vec<f32>,
    pub(crate) velocities: Vec<f32>,
    feat_a: Vec<f32>,
    feat_b: Vec<f32>,
    feat_c: Vec<f32>,
    nhwc: Vec<f32>,
}

impl Network {
    /// The network of `cfg` and `transformer` with the weights taken from `t`,
    /// computing on `threads` threads (see [`Team::new`]).
    ///
    /// With a packed `pack.kernel` (AVX-512, AVX2 or NEON, which the CPU must have),
    /// the weights of the products they dominate (NEON: all) are packed for it, stored
    /// with `pack.precision` (see [`Weights::new`]); with [`Pack::FAER`], every product
    /// is faer's.
    pub(crate) fn load(
        cfg: &ActConfig,
        transformer: Transformer,
        t: &mut TensorFile,
        threads: usize,
        pack: Pack,
    ) -> Result<Self, ActError> {
        let (d, ff, a) = (cfg.dim_model, cfg.dim_feedforward, cfg.action_dim);
        let (vision, (fh, fw)) = match cfg.cameras.first() {
            Some(cam) => {
                let backbone = Backbone::load(t, (cam.height, cam.width), pack)?;
                let (fh, fw) = backbone.feature_hw(cam.height, cam.width);
                let proj_w = t.take("model.encoder_img_feat_input_proj.weight", &[d, 512, 1, 1])?;
                let proj_b = t.take("model.encoder_img_feat_input_proj.bias", &[d])?;
                let img_proj = Linear::new(&proj_w, proj_b, (d, 512), fh * fw, pack);
                (Some((backbone, img_proj)), (fh, fw))
            }
            None => (None, (0, 0)),
        };
        let n_1d = 2 + usize::from(cfg.env_state_dim.is_some());
        let (tokens, chunk) = (n_1d + fh * fw * cfg.cameras.len(), cfg.chunk_size);
        // Latent input is zeros at inference: its token is the projection's bias.
        let latent_in = (d, cfg.latent_dim);
        let latent = Linear::load(
            t,
            "model.encoder_latent_input_proj",
            latent_in,
            1,
            Pack::FAER,
        )?;
        let state_in = (d, cfg.state_dim);
        let state_proj =
            Linear::load(t, "model.encoder_robot_state_input_proj", state_in, 1, pack)?;
        let env_proj = cfg
            .env_state_dim
            .map(|n| Linear::load(t, "model.encoder_env_state_input_proj", (d, n), 1, pack))
            .transpose()?;
        let pos_1d = t.take("model.encoder_1d_feature_pos_embed.weight", &[n_1d, d])?;
        let pos = encoder_pos(&pos_1d, n_1d, cfg.cameras.len(), (fh, fw), d);
        let query_pos = t.take("model.decoder_pos_embed.weight", &[chunk, d])?;
        let heads = (d, cfg.n_heads);
        let act = transformer.activation;
        let mut encoder = Vec::new();
        for i in 0..cfg.n_encoder_layers {
            let p = format!("model.encoder.layers.{i}");
            encoder.push(EncoderLayer {
                attn: Attention::load(
                    t,
                    &format!("{p}.self_attn"),
                    heads,
                    (&pos, tokens),
                    None,
                    pack,
                )?,
                ffn: FeedForward::load(t, &p, (d, ff), tokens, act, pack)?,
                norm1: Norm::load(t, &format!("{p}.norm1"), d)?,
                norm2: Norm::load(t, &format!("{p}.norm2"), d)?,
            });
        }
        let encoder_norm = if transformer.pre_norm {
            Some(Norm::load(t, "model.encoder.norm", d)?)
        } else {
            None
        };
        let mut decoder = Vec::new();
        for i in 0..cfg.n_decoder_layers {
            let p = format!("model.decoder.layers.{i}");
            decoder.push(DecoderLayer {
                self_attn: Attention::load(
                    t,
                    &format!("{p}.self_attn"),
                    heads,
                    (&query_pos, chunk),
                    None,
                    pack,
                )?,
                cross_attn: Attention::load(
                    t,
                    &format!("{p}.multihead_attn"),
                    heads,
                    (&query_pos, chunk),
                    Some((&pos, tokens)),
                    pack,
                )?,
                ffn: FeedForward::load(t, &p, (d, ff), chunk, act, pack)?,
                norm1: Norm::load(t, &format!("{p}.norm1"), d)?,
                norm2: Norm::load(t, &format!("{p}.norm2"), d)?,
                norm3: Norm::load(t, &format!("{p}.norm3"), d)?,
            });
        }
        let decoder_norm = Norm::load(t, "model.decoder.norm", d)?;
        let action_head = Linear::load(t, "model.action_head", (a, d), chunk, pack)?;
        // An `act_velocity` checkpoint declares its head (its tensors are then required,
        // or refused as unexpected); a plain `act` one has it where its tensors are.
        let has_head = cfg.velocity_head.unwrap_or_else(|| {
            t.tensors.contains_key("model.velocity_head.weight")
                || t.tensors.contains_key("model.velocity_head.bias")
        });
        let velocity_head = if has_head {
            Some(Linear::load(t, "model.velocity_head", (a, d), chunk, pack)?)
        } else {
            None
        };
        Ok(Self {
            cfg: cfg.clone(),
            team: Team::new(threads).map_err(thread_error)?,
            vision,
            latent_token: latent.b,
            state_proj,
            env_proj,
            n_1d,
            encoder,
            encoder_norm,
            decoder,
            decoder_norm,
            pre_norm: transformer.pre_norm,
            action_head,
            velocity_head,
            scratch: Scratch::default(),
            memory: Vec::new(),
            tgt: Vec::new(),
            actions: Vec::new(),
            velocities: Vec::new(),
            feat_a: Vec::new(),
            feat_b: Vec::new(),
            feat_c: Vec::new(),
            nhwc: Vec::new(),
        })
    }

    /// Replaces the compute team by one of `threads` threads.
    /// See [`Team::set_second_half`] (for the warm-up forwards).
    pub(crate) fn set_second_half(&mut self, who: SecondHalf) {
        self.team.set_second_half(who);
    }

    pub(crate) fn set_threads(&mut self, threads: usize) -> Result<(), ActError> {
        self.team = Team::new(threads).map_err(thread_error)?;
        Ok(())
    }

    /// Threads the forward runs on.
    pub(crate) fn threads(&self) -> usize {
        self.team.threads()
    }

    pub(crate) fn has_velocity_head(&self) -> bool {
        self.velocity_head.is_some()
    }

    /// Feature-map size of one camera.
    fn feature_hw(&self) -> (usize, usize) {
        match (&self.vision, self.cfg.cameras.first()) {
            (Some((backbone, _)), Some(cam)) => backbone.feature_hw(cam.height, cam.width),
            _ => (0, 0),
        }
    }

    /// Multiply-adds × 2 of one forward.
    pub(crate) fn flops(&self) -> u64 {
        let mut total = 0_u64;
        let (d, ff) = (self.cfg.dim_model as u64, self.cfg.dim_feedforward as u64);
        let (fh, fw) = self.feature_hw();
        let n_img = (fh * fw) as u64;
        if let (Some((backbone, _)), Some(cam)) = (&self.vision, self.cfg.cameras.first()) {
            total += backbone_flops(backbone, (cam.height, cam.width), n_img, d)
                * self.cfg.cameras.len() as u64;
        }
        if let Some(n) = self.cfg.env_state_dim {
            total += 2 * n as u64 * d;
        }
        let s = self.n_1d as u64 + n_img * self.cfg.cameras.len() as u64;
        let c = self.cfg.chunk_size as u64;
        let attn =
            |sq: u64, sk: u64| 2 * (sq * d * d + 2 * sk * d * d + sq * d * d) + 4 * sq * sk * d;
        total += self.cfg.n_encoder_layers as u64 * (attn(s, s) + 4 * s * d * ff);
        total += self.cfg.n_decoder_layers as u64 * (attn(c, c) + attn(c, s) + 4 * c * d * ff);
        let heads = if self.velocity_head.is_some() { 2 } else { 1 };
        total += heads * 2 * c * d * self.cfg.action_dim as u64;
        total
    }

    /// Runs the network on normalised inputs: `state` `[state_dim]`, `env`
    /// `[env_state_dim]` (empty without one), each image CHW.
    pub(crate) fn forward(&mut self, state: &[f32], env: &[f32], images: &[&[f32]]) {
        let d = self.cfg.dim_model;
        let (fh, fw) = self.feature_hw();
        let n_img = fh * fw;
        let s_len = self.n_1d + n_img * images.len();
        self.memory.resize(s_len * d, 0.0);
        self.memory[..d].copy_from_slice(&self.latent_token);
        let team = &mut self.team;
        self.state_proj
            .run(team, state, 1, &mut self.scratch.a, false);
        self.memory[d..2 * d].copy_from_slice(&self.scratch.a[..d]);
        if let Some(proj) = &self.env_proj {
            proj.run(team, env, 1, &mut self.scratch.a, false);
            self.memory[2 * d..3 * d].copy_from_slice(&self.scratch.a[..d]);
        }
        for (cam, img) in images.iter().enumerate() {
            self.run_backbone(img);
            // feat_a now holds [fh * fw, 512] NHWC = the token rows.
            let base = (self.n_1d + cam * n_img) * d;
            let tokens = &mut self.scratch.a;
            if let Some((_, img_proj)) = &self.vision {
                img_proj.run(&mut self.team, &self.feat_a, n_img, tokens, false);
            }
            self.memory[base..base + n_img * d].copy_from_slice(&tokens[..n_img * d]);
        }
        let c = self.cfg.chunk_size;
        self.tgt.clear();
        self.tgt.resize(c * d, 0.0);
        if self.pre_norm {
            self.transformer_pre_norm(s_len);
        } else {
            self.transformer_post_norm(s_len);
        }
        let team = &mut self.team;
        self.action_head
            .run(team, &self.tgt, c, &mut self.actions, false);
        if let Some(v) = &self.velocity_head {
            v.run(team, &self.tgt, c, &mut self.velocities, false);
        }
    }

    /// The post-norm encoder on the `s_len` token rows of `memory` and the decoder on
    /// the zero rows of `tgt`, up to and including the decoder's final LayerNorm:
    /// `x = LayerNorm(x + sublayer(x))` for each attention and feed-forward block.
    fn transformer_post_norm(&mut self, s_len: usize) {
        let (team, s, c) = (&mut self.team, &mut self.scratch, self.cfg.chunk_size);
        for layer in &self.encoder {
            let mut out = std::mem::take(&mut s.b);
            layer.attn.run_self(team, &self.memory, s_len, s, &mut out);
            layer.norm1.run(team, &mut self.memory, Some(&out));
            layer
                .ffn
                .run(team, &self.memory, s_len, &mut s.ff, &mut out);
            layer.norm2.run(team, &mut self.memory, Some(&out));
            s.b = out;
        }
        for layer in &self.decoder {
            let mut out = std::mem::take(&mut s.b);
            layer.self_attn.run_self(team, &self.tgt, c, s, &mut out);
            layer.norm1.run(team, &mut self.tgt, Some(&out));
            let mem = (self.memory.as_slice(), s_len);
            layer
                .cross_attn
                .run_cross(team, (&self.tgt, c), mem, s, &mut out);
            layer.norm2.run(team, &mut self.tgt, Some(&out));
            layer.ffn.run(team, &self.tgt, c, &mut s.ff, &mut out);
            layer.norm3.run(team, &mut self.tgt, Some(&out));
            s.b = out;
        }
        self.decoder_norm.run(team, &mut self.tgt, None);
    }

    /// As [`Network::transformer_post_norm`], pre-norm: `x = x + sublayer(LayerNorm(x))`
    /// for each block, then the final encoder LayerNorm on `memory` and the decoder's
    /// on `tgt`. Each residual sum is done by the LayerNorm that follows it (the next
    /// block's, or the final one), in the same pass.
    fn transformer_pre_norm(&mut self, s_len: usize) {
        let (team, s, c) = (&mut self.team, &mut self.scratch, self.cfg.chunk_size);
        for (i, layer) in self.encoder.iter().enumerate() {
            // `out` holds the previous layer's feed-forward output, not yet added.
            let mut out = std::mem::take(&mut s.b);
            let mut y = std::mem::take(&mut s.normed);
            let pending = (i > 0).then_some(out.as_slice());
            layer
                .norm1
                .run_into(team, &mut self.memory, pending, &mut y);
            layer.attn.run_self(team, &y, s_len, s, &mut out);
            layer
                .norm2
                .run_into(team, &mut self.memory, Some(&out), &mut y);
            layer.ffn.run(team, &y, s_len, &mut s.ff, &mut out);
            s.b = out;
            s.normed = y;
        }
        if let Some(norm) = &self.encoder_norm {
            norm.run(team, &mut self.memory, Some(&s.b));
        }
        for (i, layer) in self.decoder.iter().enumerate() {
            let mut out = std::mem::take(&mut s.b);
            let mut y = std::mem::take(&mut s.normed);
            let pending = (i > 0).then_some(out.as_slice());
            layer.norm1.run_into(team, &mut self.tgt, pending, &mut y);
            layer.self_attn.run_self(team, &y, c, s, &mut out);
            layer
                .norm2
                .run_into(team, &mut self.tgt, Some(&out), &mut y);
            let mem = (self.memory.as_slice(), s_len);
            layer.cross_attn.run_cross(team, (&y, c), mem, s, &mut out);
            layer
                .norm3
                .run_into(team, &mut self.tgt, Some(&out), &mut y);
            layer.ffn.run(team, &y, c, &mut s.ff, &mut out);
            s.b = out;
            s.normed = y;
        }
        self.decoder_norm.run(team, &mut self.tgt, Some(&s.b));
    }

    /// ResNet-18 on one CHW image; leaves the layer4 map (NHWC) in `feat_a`.
    fn run_backbone(&mut self, chw: &[f32]) {
        let (Some((backbone, _)), Some(cam)) = (&self.vision, self.cfg.cameras.first()) else {
            return;
        };
        let (h, w) = (cam.height, cam.width);
        let team = &mut self.team;
        self.nhwc.resize(h * w * 3, 0.0);
        par_chunks(team, &mut self.nhwc, 3, |part, at| {
            for (j, px) in part.chunks_exact_mut(3).enumerate() {
                let p = at / 3 + j;
                for (c, v) in px.iter_mut().enumerate() {
                    *v = chw[c * h * w + p];
                }
            }
        });
        let s = &mut self.scratch;
        let hw = backbone.stem.run(
            team,
            &self.nhwc,
            (h, w),
            &mut self.feat_b,
            (&mut s.col, &mut s.wino_m),
            None,
            true,
        );
        // Max pool 3x3 / 2, pad 1 (after ReLU, so padding with -inf equals padding with 0).
        let (ph, pw) = ((hw.0 + 2 - 3) / 2 + 1, (hw.1 + 2 - 3) / 2 + 1);
        grow(&mut self.feat_a, ph * pw * 64);
        let pool_in = &self.feat_b;
        par_chunks(team, &mut self.feat_a[..ph * pw * 64], 64, |part, at| {
            for (j, out) in part.chunks_exact_mut(64).enumerate() {
                let (oy, ox) = ((at / 64 + j) / pw, (at / 64 + j) % pw);
                out.fill(f32::NEG_INFINITY);
                for ky in 0..3 {
                    let iy = (oy * 2 + ky).wrapping_sub(1);
                    for kx in 0..3 {
                        let ix = (ox * 2 + kx).wrapping_sub(1);
                        if iy < hw.0 && ix < hw.1 {
                            let px = &pool_in[(iy * hw.1 + ix) * 64..][..64];
                            for (m, v) in out.iter_mut().zip(px) {
                                *m = m.max(*v);
                            }
                        }
                    }
                }
            }
        });
        let mut hw = (ph, pw);
        for b in &backbone.blocks {
            let mid = b.conv1.run(
                team,
                &self.feat_a,
                hw,
                &mut self.feat_b,
                (&mut s.col, &mut s.wino_m),
                None,
                true,
            );
            let identity: &[f32] = if let Some(dn) = &b.down {
                dn.run(
                    team,
                    &self.feat_a,
                    hw,
                    &mut self.feat_c,
                    (&mut s.col, &mut s.wino_m),
                    None,
                    false,
                );
                &self.feat_c
            } else {
                &self.feat_a
            };
            let mut out = std::mem::take(&mut s.a);
            b.conv2.run(
                team,
                &self.feat_b,
                mid,
                &mut out,
                (&mut s.col, &mut s.wino_m),
                Some(identity),
                true,
            );
            std::mem::swap(&mut self.feat_a, &mut out);
            s.a = out;
            hw = mid;
        }
    }
}

/// Multiply-adds × 2 of the ResNet-18 on one `hw` image and of the projection of its
/// `n_img` feature-map tokens to width `d`.
fn backbone_flops(backbone: &Backbone, hw: (usize, usize), n_img: u64, d: u64) -> u64 {
    let conv = |c: &Conv, hw: (usize, usize)| {
        let (oh, ow) = c.out_size(hw.0, hw.1);
        (2 * oh * ow * c.k * c.k * c.cin * c.cout) as u64
    };
    let mut hw = hw;
    let mut total = conv(&backbone.stem, hw);
    hw = backbone.stem.out_size(hw.0, hw.1);
    hw = ((hw.0 + 2 - 3) / 2 + 1, (hw.1 + 2 - 3) / 2 + 1);
    for b in &backbone.blocks {
        total += conv(&b.conv1, hw);
        if let Some(dn) = &b.down {
            total += conv(dn, hw);
        }
        hw = b.conv1.out_size(hw.0, hw.1);
        total += conv(&b.conv2, hw);
    }
    total + 2 * n_img * 512 * d
}

/// Positional embedding of the encoder tokens `[n_1d + cameras * h * w, d]`: the learned
/// 1D rows `pos_1d` of the latent, state and (with `n_1d` 3) environment-state tokens,
/// then the 2D sine embedding of each camera's `(h, w)` feature map.
fn encoder_pos(
    pos_1d: &[f32],
    n_1d: usize,
    cameras: usize,
    (fh, fw): (usize, usize),
    d: usize,
) -> Vec<f32> {
    let n_img = fh * fw;
    let mut pos = vec![0.0; (n_1d + n_img * cameras) * d];
    pos[..n_1d * d].copy_from_slice(pos_1d);
    for cam in 0..cameras {
        let base = (n_1d + cam * n_img) * d;
        sine_2d(&mut pos[base..base + n_img * d], fh, fw, d);
    }
    pos
}

fn thread_error(e: std::io::Error) -> ActError {
    ActError::Thread {
        message: e.to_string(),
    }
}

vectorised! {
/// Row-wise softmax in place.
fn softmax_rows(scores: &mut [f32], sk: usize) {
    for row in scores.chunks_exact_mut(sk) {
        let max = lanes::max(row);
        for v in row.iter_mut() {
            *v = lanes::exp(*v - max);
        }
        let inv = lanes::sum_by(row, |v| v).recip();
        for v in row.iter_mut() {
            *v *= inv;
        }
    }
}
}

/// LeRobot `ACTSinusoidalPositionEmbedding2d(d / 2)` as token rows `[h * w, d]`: the y
/// half first, then x; channel `2m` sine, `2m + 1` cosine of `coord / 10000^(2m / (d/2))`.
fn sine_2d(out: &mut [f32], h: usize, w: usize, d: usize) {
    let half = d / 2;
    let two_pi = 2.0 * core::f32::consts::PI;
    for y in 0..h {
        for x in 0..w {
            let row = &mut out[(y * w + x) * d..(y * w + x + 1) * d];
            let yv = (y + 1) as f32 / (h as f32 + 1e-6) * two_pi;
            let xv = (x + 1) as f32 / (w as f32 + 1e-6) * two_pi;
            for k in 0..half {
                let f = 10000.0_f32.powf((2 * (k / 2)) as f32 / half as f32);
                let (ay, ax) = (yv / f, xv / f);
                row[k] = if k % 2 == 0 { ay.sin() } else { ay.cos() };
                row[half + k] = if k % 2 == 0 { ax.sin() } else { ax.cos() };
            }
        }
    }
}
