//! Winograd F(2x2, 3x3) for the 3x3 stride-1 convolutions of the trunk (NHWC): each
//! 4x4 input tile becomes 16 transformed values per channel, the convolution becomes 16
//! products `[tiles, cin] x [cin, cout]` (2.25x fewer multiply-adds than im2col), and
//! each 2x2 output tile is transformed back with the bias, residual and ReLU fused in.
//! Transforms of Lavin & Gray (2016): `V = B^T d B`, `U = G g G^T`, `Y = A^T M A`.

use core::ops::Range;

use faer::{MatMut, MatRef};

use super::lanes::vectorised;
use super::net::grow;
use super::packed::{Epilogue, Weights};
use super::team::Team;

/// Channels handled together by the transforms (one AVX-512 register of f32).
pub(super) const LANES: usize = 16;
/// Tiles from which each thread takes its own tile rows through all three phases;
/// below, the products are split instead (8 of the 16 per thread).
const TILE_SPLIT_MIN: usize = 256;
/// Size of one block of tile rows' transforms (see `Winograd::block_rows`).
const BLOCK_BYTES: usize = 512 << 10;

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

/// A 3x3 convolution's weights in the Winograd domain: `u[xi]` `[cin, cout]`, `xi = 4a + b`.
pub(super) struct Winograd {
    cin: usize,
    cout: usize,
    u: [Weights; 16],
    zeros: Vec<f32>,
}

/// The 16 planes `[rows, width]` of a `[16][rows][width]` buffer.
fn planes(buf: &mut [f32], plane: usize) -> [&mut [f32]; 16] {
    let mut it = buf.chunks_exact_mut(plane);
    core::array::from_fn(|_| it.next().unwrap_or_default())
}

impl Winograd {
    /// From im2col-packed weights `w[(ky * 3 + kx) * cin + c][cout]`; `cin` and `cout`
    /// must be multiples of [`LANES`]; `(h, w)` is the map it runs on (its tiles per
    /// product are the `rows` of [`Weights::new`], with `pack`).
    pub(super) fn new(
        w: &[f32],
        (cin, cout): (usize, usize),
        (h, width): (usize, usize),
        pack: bool,
    ) -> Self {
        const G: [[f64; 3]; 4] = [
            [1.0, 0.0, 0.0],
            [0.5, 0.5, 0.5],
            [0.5, -0.5, 0.5],
            [0.0, 0.0, 1.0],
        ];
        let mut u = vec![0.0; 16 * cin * cout];
        for c in 0..cin {
            for o in 0..cout {
                let g = |ky: usize, kx: usize| f64::from(w[((ky * 3 + kx) * cin + c) * cout + o]);
                for a in 0..4 {
                    for b in 0..4 {
                        let mut s = 0.0;
                        for (i, gi) in G[a].iter().enumerate() {
                            for (j, gj) in G[b].iter().enumerate() {
                                s += gi * g(i, j) * gj;
                            }
                        }
                        u[((a * 4 + b) * cin + c) * cout + o] = s as f32;
                    }
                }
            }
        }
        let mut planes = u.chunks_exact(cin * cout);
        let mut wg = Self {
            cin,
            cout,
            u: core::array::from_fn(|_| Weights::new(Vec::new(), 0, 0, 0, false)),
            zeros: vec![0.0; cin.max(cout)],
        };
        let (th, tw) = (h.div_ceil(2), width.div_ceil(2));
        let rows = if th * tw >= TILE_SPLIT_MIN {
            wg.block_rows(tw).min(th) * tw
        } else {
            th * tw
        };
        wg.u = core::array::from_fn(|_| {
            let plane = planes.next().unwrap_or_default().to_vec();
            Weights::new(plane, cin, cout, rows, pack)
        });
        wg
    }

    /// Input transform of tile rows `tys` of the `(h, w)` map `x` into the 16 planes `v`,
    /// each `[tys.len() * tw][cin]`.
    #[inline(always)]
    fn input(&self, x: &[f32], (h, w): (usize, usize), tys: Range<usize>, v: [&mut [f32]; 16]) {
        let (ci, tw) = (self.cin, w.div_ceil(2));
        for (row, ty) in tys.enumerate() {
            for tx in 0..tw {
                let tile = (row * tw + tx) * ci;
                let mut d: [[&[f32]; 4]; 4] = [[&self.zeros[..ci]; 4]; 4];
                for (i, d_row) in d.iter_mut().enumerate() {
                    let iy = (2 * ty + i).wrapping_sub(1);
                    for (j, px) in d_row.iter_mut().enumerate() {
                        let ix = (2 * tx + j).wrapping_sub(1);
                        if iy < h && ix < w {
                            *px = &x[(iy * w + ix) * ci..][..ci];
                        }
                    }
                }
                for cb in (0..ci).step_by(LANES) {
                    let ld = |i: usize, j: usize| -> Lanes {
                        let mut l = [0.0; LANES];
                        l.copy_from_slice(&d[i][j][cb..cb + LANES]);
                        l
                    };
                    // t = B^T d (rows), then V = t B (columns).
                    let mut t = [[[0.0; LANES]; 4]; 4];
                    for (j, t_j) in t.iter_mut().enumerate() {
                        let (d0, d1, d2, d3) = (ld(0, j), ld(1, j), ld(2, j), ld(3, j));
                        *t_j = [sub(d0, d2), add(d1, d2), sub(d2, d1), sub(d1, d3)];
                    }
                    for i in 0..4 {
                        let (t0, t1, t2, t3) = (t[0][i], t[1][i], t[2][i], t[3][i]);
                        let row = [sub(t0, t2), add(t1, t2), sub(t2, t1), sub(t1, t3)];
                        for (j, val) in row.iter().enumerate() {
                            v[i * 4 + j][tile + cb..tile + cb + LANES].copy_from_slice(val);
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
    /// `m`, `[16][tp][cout]`) into output rows `2 * tys.start..` of `out`, which starts
    /// at that row (as does `residual`).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn output(
        &self,
        m: &[f32],
        tp: usize,
        base: usize,
        tys: Range<usize>,
        (h, w): (usize, usize),
        out: &mut [f32],
        residual: Option<&[f32]>,
        bias: &[f32],
        relu: bool,
    ) {
        let (co, tw) = (self.cout, w.div_ceil(2));
        let y0 = 2 * tys.start;
        for ty in tys {
            for tx in 0..tw {
                let tile = ((ty - base) * tw + tx) * co;
                for cb in (0..co).step_by(LANES) {
                    let ld = |xi: usize| -> Lanes {
                        let mut l = [0.0; LANES];
                        l.copy_from_slice(&m[xi * tp * co + tile + cb..][..LANES]);
                        l
                    };
                    // r = A^T M (rows), then Y = r A (columns).
                    let r: [[Lanes; 4]; 2] = {
                        let col = |j: usize| {
                            let (m0, m1, m2, m3) = (ld(j), ld(4 + j), ld(8 + j), ld(12 + j));
                            (add(add(m0, m1), m2), sub(sub(m1, m2), m3))
                        };
                        let c = [col(0), col(1), col(2), col(3)];
                        [
                            [c[0].0, c[1].0, c[2].0, c[3].0],
                            [c[0].1, c[1].1, c[2].1, c[3].1],
                        ]
                    };
                    let mut b = [0.0; LANES];
                    b.copy_from_slice(&bias[cb..cb + LANES]);
                    for (i, ri) in r.iter().enumerate() {
                        let y = [add(add(ri[0], ri[1]), ri[2]), sub(sub(ri[1], ri[2]), ri[3])];
                        let oy = 2 * ty + i;
                        for (j, yj) in y.iter().enumerate() {
                            let ox = 2 * tx + j;
                            if oy >= h || ox >= w {
                                continue;
                            }
                            let at = ((oy - y0) * w + ox) * co + cb;
                            let dst = &mut out[at..at + LANES];
                            let mut val = add(*yj, b);
                            if let Some(res) = residual {
                                for (v, rr) in val.iter_mut().zip(&res[at..at + LANES]) {
                                    *v += rr;
                                }
                            }
                            for (d, v) in dst.iter_mut().zip(val) {
                                *d = if relu { v.max(0.0) } else { v };
                            }
                        }
                    }
                }
            }
        }
    }

    /// Tile rows per block of [`Winograd::part`]: its transformed input and products
    /// (`16 x (cin + cout)` values per tile) stay in L2 between the three phases.
    fn block_rows(&self, tw: usize) -> usize {
        (BLOCK_BYTES / (16 * tw * (self.cin + self.cout) * 4)).max(1)
    }

    /// All three phases for tile rows `tys` on this thread, block by block; `out` and
    /// `residual` start at output row `2 * tys.start`.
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
        let (ci, co, tw) = (self.cin, self.cout, hw.1.div_ceil(2));
        let rows = self.block_rows(tw);
        for b0 in tys.clone().step_by(rows) {
            let block = b0..(b0 + rows).min(tys.end);
            let tp = block.len() * tw;
            let at = 2 * (b0 - tys.start) * hw.1 * co;
            input(
                self,
                x,
                hw,
                block.clone(),
                planes(&mut v[..16 * tp * ci], tp * ci),
            );
            self.products(v, m, tp, 0..16);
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
        let (ci, co) = (self.cin, self.cout);
        let (th, tw) = (h.div_ceil(2), w.div_ceil(2));
        let t = th * tw;
        grow(out, h * w * co);
        grow(v, 16 * t * ci);
        grow(m, 16 * t * co);
        let out = &mut out[..h * w * co];
        let hw = (h, w);
        if team.threads() == 1 {
            self.part(x, hw, 0..th, v, m, out, residual, bias, relu);
        } else if t >= TILE_SPLIT_MIN {
            // Each thread: its own tile rows, all three phases.
            let ty = th / 2;
            let (v0, v1) = v.split_at_mut(16 * ty * tw * ci);
            let (m0, m1) = m.split_at_mut(16 * ty * tw * co);
            let (o0, o1) = out.split_at_mut(2 * ty * w * co);
            let (r0, r1) = match residual {
                Some(r) => {
                    let (a, b) = r[..h * w * co].split_at(2 * ty * w * co);
                    (Some(a), Some(b))
                }
                None => (None, None),
            };
            team.join(
                || self.part(x, hw, 0..ty, v0, m0, o0, r0, bias, relu),
                || self.part(x, hw, ty..th, v1, m1, o1, r1, bias, relu),
            );
        } else {
            // Few tiles: the input and output transforms split by tile rows, the
            // products by transform index (8 each, so each thread reads half the
            // weights).
            let ty = th / 2;
            let mut pairs =
                planes(&mut v[..16 * t * ci], t * ci).map(|p| p.split_at_mut(ty * tw * ci));
            let v0 = pairs.each_mut().map(|p| core::mem::take(&mut p.0));
            let v1 = pairs.map(|p| p.1);
            team.join(
                || input(self, x, hw, 0..ty, v0),
                || input(self, x, hw, ty..th, v1),
            );
            let v = &v[..16 * t * ci];
            let (m0, m1) = m[..16 * t * co].split_at_mut(8 * t * co);
            team.join(
                || self.products(v, m0, t, 0..8),
                || self.products(v, m1, t, 8..16),
            );
            let m = &m[..16 * t * co];
            let (o0, o1) = out.split_at_mut(2 * ty * w * co);
            let (r0, r1) = match residual {
                Some(r) => {
                    let (a, b) = r[..h * w * co].split_at(2 * ty * w * co);
                    (Some(a), Some(b))
                }
                None => (None, None),
            };
            team.join(
                || output(self, m, (t, 0), 0..ty, hw, o0, r0, (bias, relu)),
                || output(self, m, (t, 0), ty..th, hw, o1, r1, (bias, relu)),
            );
        }
    }
}

vectorised! {
/// [`Winograd::input`], vectorised.
fn input(
    wg: &Winograd,
    x: &[f32],
    hw: (usize, usize),
    tys: Range<usize>,
    v: [&mut [f32]; 16],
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
    use crate::act::team::Team;

    fn values(n: usize, seed: u32) -> Vec<f32> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                (s >> 8) as f32 / (1 << 24) as f32 - 0.5
            })
            .collect()
    }

    /// The 3x3 stride-1 pad-1 convolution by definition, NHWC, im2col-packed weights.
    #[allow(clippy::too_many_arguments)]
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
        for pack in [false, true] {
            let wg = Winograd::new(&wt, (ci, co), (0, 0), pack);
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
                    assert!(
                        err < 1e-5,
                        "{h}x{w}, {threads} thread(s), pack {pack}: {err}"
                    );
                }
            }
        }
    }
}
