//! Winograd F(m x m, 3x3) for the 3x3 stride-1 convolutions of the trunk (NHWC), with
//! output tiles of m = 2 or 4 pixels a side: each `(m + 2)^2` input tile becomes that
//! many transformed values per channel, the convolution becomes `(m + 2)^2` products
//! `[tiles, cin] x [cin, cout]` (2.25x fewer multiply-adds than im2col for m = 2, 4x
//! for m = 4), and each output tile is transformed back with the bias, residual and
//! ReLU fused in. Transforms of Lavin & Gray (2016): `V = B^T d B`, `U = G g G^T`,
//! `Y = A^T M A`.
//!
//! Maps of at least [`F4_MIN_PIXELS`] (layers 1 and 2) use m = 4: their products are
//! compute-bound, and 1.78x fewer multiply-adds pay for the larger transforms. The
//! deep layers keep m = 2: their products stream the weights from memory, and m = 4
//! would make those 2.25x larger (36 instead of 16 planes of `cin x cout`).

use core::ops::Range;

use faer::{MatMut, MatRef};

use super::lanes::vectorised;
use super::net::grow;
use super::packed::{Epilogue, Pack, Weights};
use super::team::Team;

/// Channels handled together by the transforms (one AVX-512 register of f32).
pub(super) const LANES: usize = 16;
/// Tiles from which each thread takes its own tile rows through all three phases;
/// below, the products are split instead (half of the planes per thread).
const TILE_SPLIT_MIN: usize = 256;
/// Size of one block of tile rows' transforms (see `Winograd::block_rows`).
const BLOCK_BYTES: usize = 512 << 10;
/// Maps with at least this many pixels use F(4x4, 3x3).
pub(super) const F4_MIN_PIXELS: usize = 1024;
/// Planes of the largest tiling, F(4x4, 3x3).
const MAX_PLANES: usize = 36;

type Lanes = [f32; LANES];

// Plain loops, not `core::array::from_fn`: its closures are not always inlined, and an
// out-of-line call per lane operation made the transforms 3x slower.
#[inline(always)]
fn add(a: Lanes, b: Lanes) -> Lanes {
    let mut r = a;
    for (x, y) in r.iter_mut().zip(b) {
        *x += y;
    }
    r
}

#[inline(always)]
fn sub(a: Lanes, b: Lanes) -> Lanes {
    let mut r = a;
    for (x, y) in r.iter_mut().zip(b) {
        *x -= y;
    }
    r
}

/// `a * k + b`, lane by lane.
#[inline(always)]
fn mul_add(a: Lanes, k: f32, b: Lanes) -> Lanes {
    let mut r = b;
    for (x, y) in r.iter_mut().zip(a) {
        *x += y * k;
    }
    r
}

/// `B^T d` of F(2x2, 3x3), one column or row of a tile.
#[inline(always)]
fn input_2(d: [Lanes; 4]) -> [Lanes; 4] {
    [
        sub(d[0], d[2]),
        add(d[1], d[2]),
        sub(d[2], d[1]),
        sub(d[1], d[3]),
    ]
}

/// `B^T d` of F(4x4, 3x3).
#[inline(always)]
fn input_4(d: [Lanes; 6]) -> [Lanes; 6] {
    // Shared terms: d4 - 4 d2, d3 - 4 d1, d4 - d2, d3 - d1.
    let a = mul_add(d[2], -4.0, d[4]);
    let b = mul_add(d[1], -4.0, d[3]);
    let c = sub(d[4], d[2]);
    let e = mul_add(sub(d[3], d[1]), 2.0, [0.0; LANES]);
    [
        mul_add(d[0], 4.0, mul_add(d[2], -5.0, d[4])),
        add(a, b),
        sub(a, b),
        add(c, e),
        sub(c, e),
        mul_add(d[1], 4.0, mul_add(d[3], -5.0, d[5])),
    ]
}

/// `A^T m` of F(2x2, 3x3) (the last two values unused).
#[inline(always)]
fn output_2(m: [Lanes; 4]) -> [Lanes; 4] {
    [
        add(add(m[0], m[1]), m[2]),
        sub(sub(m[1], m[2]), m[3]),
        [0.0; LANES],
        [0.0; LANES],
    ]
}

/// `A^T m` of F(4x4, 3x3) (the last two values unused).
#[inline(always)]
fn output_4(m: [Lanes; 6]) -> [Lanes; 6] {
    let (p1, m1) = (add(m[1], m[2]), sub(m[1], m[2]));
    let (p3, m3) = (add(m[3], m[4]), sub(m[3], m[4]));
    [
        add(add(m[0], p1), p3),
        mul_add(m3, 2.0, m1),
        mul_add(p3, 4.0, p1),
        add(mul_add(m3, 8.0, m1), m[5]),
        [0.0; LANES],
        [0.0; LANES],
    ]
}

/// A 3x3 convolution's weights in the Winograd domain: `u[xi]` `[cin, cout]` for the
/// `(m + 2)^2` transform indices `xi = (m + 2) a + b`.
pub(super) struct Winograd {
    cin: usize,
    cout: usize,
    /// Output tile side m (2 or 4).
    m: usize,
    u: Vec<Weights>,
    zeros: Vec<f32>,
}

/// The planes `[rows, width]` of a `[planes][rows][width]` buffer (the entries past its
/// end are empty).
fn planes(buf: &mut [f32], plane: usize) -> [&mut [f32]; MAX_PLANES] {
    let mut it = buf.chunks_exact_mut(plane.max(1));
    core::array::from_fn(|_| it.next().unwrap_or_default())
}

impl Winograd {
    /// From im2col-packed weights `w[(ky * 3 + kx) * cin + c][cout]`; `cin` and `cout`
    /// must be multiples of [`LANES`]; `(h, w)` is the map it runs on (its size picks
    /// the tiling, and its tiles per product are the `rows` of [`Weights::new`], with
    /// `pack`).
    pub(super) fn new(
        w: &[f32],
        (cin, cout): (usize, usize),
        (h, width): (usize, usize),
        pack: Pack,
    ) -> Self {
        const G2: [[f64; 3]; 4] = [
            [1.0, 0.0, 0.0],
            [0.5, 0.5, 0.5],
            [0.5, -0.5, 0.5],
            [0.0, 0.0, 1.0],
        ];
        const G4: [[f64; 3]; 6] = [
            [1.0 / 4.0, 0.0, 0.0],
            [-1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0],
            [-1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0],
            [1.0 / 24.0, 1.0 / 12.0, 1.0 / 6.0],
            [1.0 / 24.0, -1.0 / 12.0, 1.0 / 6.0],
            [0.0, 0.0, 1.0],
        ];
        let m = if h * width >= F4_MIN_PIXELS { 4 } else { 2 };
        let g: &[[f64; 3]] = if m == 4 { &G4 } else { &G2 };
        let alpha = m + 2;
        let mut u = vec![0.0; alpha * alpha * cin * cout];
        for c in 0..cin {
            for o in 0..cout {
                let k = |ky: usize, kx: usize| f64::from(w[((ky * 3 + kx) * cin + c) * cout + o]);
                for a in 0..alpha {
                    for b in 0..alpha {
                        let mut s = 0.0;
                        for (i, gi) in g[a].iter().enumerate() {
                            for (j, gj) in g[b].iter().enumerate() {
                                s += gi * k(i, j) * gj;
                            }
                        }
                        u[((a * alpha + b) * cin + c) * cout + o] = s as f32;
                    }
                }
            }
        }
        let mut wg = Self {
            cin,
            cout,
            m,
            u: Vec::new(),
            zeros: vec![0.0; cin.max(cout)],
        };
        let (th, tw) = (h.div_ceil(m), width.div_ceil(m));
        let rows = if th * tw >= TILE_SPLIT_MIN {
            wg.block_rows(tw).min(th) * tw
        } else {
            th * tw
        };
        wg.u = u
            .chunks_exact(cin * cout)
            .map(|plane| Weights::new(plane.to_vec(), cin, cout, rows, pack))
            .collect();
        wg
    }

    /// Transform indices (planes).
    fn planes(&self) -> usize {
        (self.m + 2) * (self.m + 2)
    }

    /// Input transform of tile rows `tys` of the `(h, w)` map `x` into the planes `v`,
    /// each `[tys.len() * tw][cin]`.
    #[inline(always)]
    fn input(&self, x: &[f32], hw: (usize, usize), tys: Range<usize>, v: [&mut [f32]; MAX_PLANES]) {
        if self.m == 4 {
            self.input_tiles::<6>(x, hw, tys, v, input_4);
        } else {
            self.input_tiles::<4>(x, hw, tys, v, input_2);
        }
    }

    /// [`Winograd::input`] for tiles of `A = m + 2` pixels a side, with the 1D
    /// transform `bt`.
    #[inline(always)]
    fn input_tiles<const A: usize>(
        &self,
        x: &[f32],
        (h, w): (usize, usize),
        tys: Range<usize>,
        v: [&mut [f32]; MAX_PLANES],
        bt: fn([Lanes; A]) -> [Lanes; A],
    ) {
        let m = A - 2;
        let (ci, tw) = (self.cin, w.div_ceil(m));
        for (row, ty) in tys.enumerate() {
            for tx in 0..tw {
                let tile = (row * tw + tx) * ci;
                let mut d: [[&[f32]; A]; A] = [[&self.zeros[..ci]; A]; A];
                for (i, d_row) in d.iter_mut().enumerate() {
                    let iy = (m * ty + i).wrapping_sub(1);
                    for (j, px) in d_row.iter_mut().enumerate() {
                        let ix = (m * tx + j).wrapping_sub(1);
                        if iy < h && ix < w {
                            *px = &x[(iy * w + ix) * ci..][..ci];
                        }
                    }
                }
                for cb in (0..ci).step_by(LANES) {
                    // t[j] = B^T d[.][j] (columns), then V[i] = B^T t[.][i] (rows).
                    let mut t = [[[0.0; LANES]; A]; A];
                    for (j, t_j) in t.iter_mut().enumerate() {
                        let mut col = [[0.0; LANES]; A];
                        for (i, c) in col.iter_mut().enumerate() {
                            c.copy_from_slice(&d[i][j][cb..cb + LANES]);
                        }
                        *t_j = bt(col);
                    }
                    for i in 0..A {
                        let mut r = [[0.0; LANES]; A];
                        for (rj, t_col) in r.iter_mut().zip(&t) {
                            *rj = t_col[i];
                        }
                        for (j, val) in bt(r).iter().enumerate() {
                            v[i * A + j][tile + cb..tile + cb + LANES].copy_from_slice(val);
                        }
                    }
                }
            }
        }
    }

    /// Products `m[xi] = v[xi] u[xi]` for `xi` in `xis`, `tp` tiles; `m` holds the planes
    /// `xis` only.
    fn products(&self, v: &[f32], m: &mut [f32], tp: usize, xis: Range<usize>) {
        let (ci, co) = (self.cin, self.cout);
        for (k, xi) in xis.enumerate() {
            self.u[xi].view().product(
                MatMut::from_row_major_slice_mut(&mut m[k * tp * co..(k + 1) * tp * co], tp, co),
                MatRef::from_row_major_slice(&v[xi * tp * ci..(xi + 1) * tp * ci], tp, ci),
                Epilogue::default(),
            );
        }
    }

    /// Output transform of tile rows `tys` (tile row `tys.start - base` of the planes of
    /// `m`, `[planes][tp][cout]`) into output rows `m * tys.start..` of `out`, which
    /// starts at that row (as does `residual`).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn output(
        &self,
        m: &[f32],
        tp: usize,
        base: usize,
        tys: Range<usize>,
        hw: (usize, usize),
        out: &mut [f32],
        residual: Option<&[f32]>,
        bias: &[f32],
        relu: bool,
    ) {
        let planes = Planes { m, tp, base };
        let dst = Dst {
            out,
            residual,
            bias,
            relu,
        };
        if self.m == 4 {
            self.output_tiles::<6>(planes, tys, hw, dst, output_4);
        } else {
            self.output_tiles::<4>(planes, tys, hw, dst, output_2);
        }
    }

    /// [`Winograd::output`] for tiles of `A = m + 2` transformed values a side, with
    /// the 1D transform `at` (its first m values).
    #[inline(always)]
    fn output_tiles<const A: usize>(
        &self,
        planes: Planes<'_>,
        tys: Range<usize>,
        (h, w): (usize, usize),
        dst: Dst<'_>,
        at: fn([Lanes; A]) -> [Lanes; A],
    ) {
        let Planes { m: mp, tp, base } = planes;
        let Dst {
            out,
            residual,
            bias,
            relu,
        } = dst;
        let m = A - 2;
        let (co, tw) = (self.cout, w.div_ceil(m));
        let y0 = m * tys.start;
        for ty in tys {
            for tx in 0..tw {
                let tile = ((ty - base) * tw + tx) * co;
                for cb in (0..co).step_by(LANES) {
                    let ld = |xi: usize| -> Lanes {
                        let mut l = [0.0; LANES];
                        l.copy_from_slice(&mp[xi * tp * co + tile + cb..][..LANES]);
                        l
                    };
                    // r[j] = A^T M[.][j] (columns), then Y[i] = A^T r[.][i] (rows).
                    let mut r = [[[0.0; LANES]; A]; A];
                    for (j, r_j) in r.iter_mut().enumerate() {
                        let mut col = [[0.0; LANES]; A];
                        for (i, c) in col.iter_mut().enumerate() {
                            *c = ld(i * A + j);
                        }
                        *r_j = at(col);
                    }
                    let mut b = [0.0; LANES];
                    b.copy_from_slice(&bias[cb..cb + LANES]);
                    for i in 0..m {
                        let oy = m * ty + i;
                        if oy >= h {
                            break;
                        }
                        let mut row = [[0.0; LANES]; A];
                        for (rj, r_col) in row.iter_mut().zip(&r) {
                            *rj = r_col[i];
                        }
                        let y = at(row);
                        for (j, yj) in y.iter().enumerate().take(m) {
                            let ox = m * tx + j;
                            if ox >= w {
                                break;
                            }
                            let at = ((oy - y0) * w + ox) * co + cb;
                            let mut val = add(*yj, b);
                            if let Some(res) = residual {
                                for (v, rr) in val.iter_mut().zip(&res[at..at + LANES]) {
                                    *v += rr;
                                }
                            }
                            for (d, v) in out[at..at + LANES].iter_mut().zip(val) {
                                *d = if relu { v.max(0.0) } else { v };
                            }
                        }
                    }
                }
            }
        }
    }

    /// Tile rows per block of [`Winograd::part`]: its transformed input and products
    /// (`planes x (cin + cout)` values per tile) stay in L2 between the three phases.
    fn block_rows(&self, tw: usize) -> usize {
        (BLOCK_BYTES / (self.planes() * tw * (self.cin + self.cout) * 4)).max(1)
    }

    /// All three phases for tile rows `tys` on this thread, block by block; `out` and
    /// `residual` start at output row `m * tys.start`.
    #[allow(clippy::too_many_arguments)]
    fn part(
        &self,
        x: &[f32],
        hw: (usize, usize),
        tys: Range<usize>,
        v: &mut [f32],
        m: &mut [f32],
        out: &mut [f32],
        residual: Option<&[f32]>,
        bias: &[f32],
        relu: bool,
    ) {
        let (ci, co, tw) = (self.cin, self.cout, hw.1.div_ceil(self.m));
        let (n, rows) = (self.planes(), self.block_rows(tw));
        for b0 in tys.clone().step_by(rows) {
            let block = b0..(b0 + rows).min(tys.end);
            let tp = block.len() * tw;
            let at = self.m * (b0 - tys.start) * hw.1 * co;
            input(
                self,
                x,
                hw,
                block.clone(),
                planes(&mut v[..n * tp * ci], tp * ci),
            );
            self.products(v, m, tp, 0..n);
            let res = residual.map(|r| &r[at..]);
            output(
                self,
                m,
                (tp, b0),
                block,
                hw,
                &mut out[at..],
                res,
                (bias, relu),
            );
        }
    }

    /// `out = act(conv3x3(x) + bias [+ residual])`, stride 1, pad 1, NHWC `(h, w)`, with
    /// the transform buffers `v` and `m`.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn run(
        &self,
        team: &mut Team,
        x: &[f32],
        (h, w): (usize, usize),
        out: &mut Vec<f32>,
        v: &mut Vec<f32>,
        m: &mut Vec<f32>,
        residual: Option<&[f32]>,
        bias: &[f32],
        relu: bool,
    ) {
        let (ci, co, n, tm) = (self.cin, self.cout, self.planes(), self.m);
        let (th, tw) = (h.div_ceil(tm), w.div_ceil(tm));
        let t = th * tw;
        grow(out, h * w * co);
        grow(v, n * t * ci);
        grow(m, n * t * co);
        let out = &mut out[..h * w * co];
        let hw = (h, w);
        let ty = th / 2;
        // Where the second thread's output rows start.
        let out_at = (tm * ty * w * co).min(h * w * co);
        let (r0, r1) = match residual {
            Some(r) => {
                let (a, b) = r[..h * w * co].split_at(out_at);
                (Some(a), Some(b))
            }
            None => (None, None),
        };
        if team.threads() == 1 {
            self.part(x, hw, 0..th, v, m, out, residual, bias, relu);
        } else if t >= TILE_SPLIT_MIN {
            // Each thread: its own tile rows, all three phases.
            let (v0, v1) = v.split_at_mut(n * ty * tw * ci);
            let (m0, m1) = m.split_at_mut(n * ty * tw * co);
            let (o0, o1) = out.split_at_mut(out_at);
            team.join(
                || self.part(x, hw, 0..ty, v0, m0, o0, r0, bias, relu),
                || self.part(x, hw, ty..th, v1, m1, o1, r1, bias, relu),
            );
        } else {
            // Few tiles: the input and output transforms split by tile rows, the
            // products by transform index (half each, so each thread reads half the
            // weights).
            let mut pairs = planes(&mut v[..n * t * ci], t * ci)
                .map(|p| p.split_at_mut(p.len().min(ty * tw * ci)));
            let v0 = pairs.each_mut().map(|p| core::mem::take(&mut p.0));
            let v1 = pairs.map(|p| p.1);
            team.join(
                || input(self, x, hw, 0..ty, v0),
                || input(self, x, hw, ty..th, v1),
            );
            let v = &v[..n * t * ci];
            let (m0, m1) = m[..n * t * co].split_at_mut(n / 2 * t * co);
            team.join(
                || self.products(v, m0, t, 0..n / 2),
                || self.products(v, m1, t, n / 2..n),
            );
            let m = &m[..n * t * co];
            let (o0, o1) = out.split_at_mut(out_at);
            team.join(
                || output(self, m, (t, 0), 0..ty, hw, o0, r0, (bias, relu)),
                || output(self, m, (t, 0), ty..th, hw, o1, r1, (bias, relu)),
            );
        }
    }
}

/// The transformed products a tile-row range reads: `m` `[planes][tp][cout]`, whose
/// first tile row is `base`.
#[derive(Clone, Copy)]
struct Planes<'a> {
    m: &'a [f32],
    tp: usize,
    base: usize,
}

/// Where an output transform writes, and what it fuses in.
struct Dst<'a> {
    out: &'a mut [f32],
    residual: Option<&'a [f32]>,
    bias: &'a [f32],
    relu: bool,
}

vectorised! {
/// [`Winograd::input`], vectorised.
fn input(
    wg: &Winograd,
    x: &[f32],
    hw: (usize, usize),
    tys: Range<usize>,
    v: [&mut [f32]; MAX_PLANES],
) {
    wg.input(x, hw, tys, v);
}
}

vectorised! {
/// [`Winograd::output`], vectorised; `(tp, base)` and `(bias, relu)` as there.
#[allow(clippy::too_many_arguments)]
fn output(
    wg: &Winograd,
    m: &[f32],
    tp_base: (usize, usize),
    tys: Range<usize>,
    hw: (usize, usize),
    out: &mut [f32],
    residual: Option<&[f32]>,
    bias_relu: (&[f32], bool),
) {
    let ((tp, base), (bias, relu)) = (tp_base, bias_relu);
    wg.output(m, tp, base, tys, hw, out, residual, bias, relu);
}
}

#[cfg(test)]
mod tests {
    use super::Winograd;
    use crate::act::packed::{Kernel, Pack};
    use crate::act::team::Team;
    use crate::act::test_values::values;

    /// The 3x3 stride-1 pad-1 convolution by definition, NHWC, im2col-packed weights.
    fn direct(
        x: &[f32],
        (h, w): (usize, usize),
        wt: &[f32],
        bias: &[f32],
        residual: &[f32],
        (ci, co): (usize, usize),
    ) -> Vec<f32> {
        let mut y = vec![0.0; h * w * co];
        for oy in 0..h {
            for ox in 0..w {
                for o in 0..co {
                    let mut s = f64::from(bias[o] + residual[(oy * w + ox) * co + o]);
                    for ky in 0..3 {
                        for kx in 0..3 {
                            let (iy, ix) = ((oy + ky).wrapping_sub(1), (ox + kx).wrapping_sub(1));
                            if iy >= h || ix >= w {
                                continue;
                            }
                            for c in 0..ci {
                                s += f64::from(x[(iy * w + ix) * ci + c])
                                    * f64::from(wt[((ky * 3 + kx) * ci + c) * co + o]);
                            }
                        }
                    }
                    y[(oy * w + ox) * co + o] = (s as f32).max(0.0);
                }
            }
        }
        y
    }

    /// Odd and even sizes, few tiles (products split) and many (tile rows split), one
    /// thread and two: the same result as the definition.
    #[test]
    fn winograd_matches_the_direct_convolution() {
        let (ci, co) = (16, 32);
        let wt = values(9 * ci * co, 1);
        let bias = values(co, 2);
        let mut worst = [0.0_f32; 2];
        // (0, 0) picks F(2x2, 3x3), (64, 64) F(4x4, 3x3); either runs on any map.
        let kernels = Kernel::ALL
            .into_iter()
            .filter(|k| k.missing_feature().is_none());
        let picks = [(0, 0), (64, 64)];
        for (kernel, picks) in kernels.flat_map(|k| picks.map(|p| (k, p))) {
            let wg = Winograd::new(&wt, (ci, co), picks, Pack::f32(kernel));
            assert_eq!(wg.m, if picks.0 == 0 { 2 } else { 4 });
            for (h, w) in [(1, 1), (2, 3), (7, 5), (8, 10), (15, 20), (33, 34)] {
                let x = values(h * w * ci, 3);
                let res = values(h * w * co, 4);
                let want = direct(&x, (h, w), &wt, &bias, &res, (ci, co));
                for threads in [1, 2] {
                    let mut team = Team::new(threads).unwrap();
                    let (mut out, mut v, mut m) = (Vec::new(), Vec::new(), Vec::new());
                    wg.run(
                        &mut team,
                        &x,
                        (h, w),
                        &mut out,
                        &mut v,
                        &mut m,
                        Some(&res),
                        &bias,
                        true,
                    );
                    let err = out
                        .iter()
                        .zip(&want)
                        .map(|(a, b)| (a - b).abs())
                        .fold(0.0_f32, f32::max);
                    assert_eq!(out.len(), want.len());
                    // F(4x4, 3x3)'s transforms have larger coefficients (up to 8 and
                    // 1/24), so its f32 rounding error is a few times F(2x2)'s.
                    let tol = if wg.m == 2 { 1e-5 } else { 4e-5 };
                    assert!(
                        err < tol,
                        "{h}x{w}, {threads} thread(s), {kernel:?}, m {}: {err}",
                        wg.m
                    );
                    worst[wg.m / 4] = worst[wg.m / 4].max(err);
                }
            }
        }
        eprintln!("worst |error|: F(2x2) {}, F(4x4) {}", worst[0], worst[1]);
    }
}
