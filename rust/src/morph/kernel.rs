//! The inner loop of the field: one segment of `SEG` destination pixels of one row against a
//! list of line entries, accumulating `sum w`, `sum w Dx`, `sum w Dy` (and `sum w value_k`).
//!
//! Why it is written this way:
//! * every per-line quantity (`-along`, `along - L`, `v`, `Dx`, `Dy`, `u`) is affine in x, so
//!   the caller gives its value at the segment start (computed in f64, rounded once) and its
//!   x-slope; the kernel adds `slope * offset` with `offset < SEG`, which keeps f32 rounding at
//!   the level of `ulp(SEG)` instead of `ulp(image width)` where lines pass close to a pixel;
//! * the distance is branch-free: `dist^2 = v^2 + max(-along, along - L, 0)^2`;
//! * `L^p / (a + dist)` is one exact division (the divide / square-root unit is otherwise idle
//!   next to the FMA pipes, which are the bottleneck); `b` in {0.5, 1, 1.5, 2} is then done
//!   with multiplies and a square root; any other `b` (`pow.rs`) by a local polynomial per
//!   line and segment where `a + dist` varies by less than a factor 1.3 over the segment (rel.
//!   error < 1.5e-6; bounds and coefficients computed for 8 entries at a time, `dist^2` as one
//!   quadratic where the projection stays on one side), else by an exponent table and a
//!   mantissa [2/2] rational (rel. error < 1e-6), or, when `a + dist` spans more than 16
//!   octaves, a polynomial log2 / exp2 (abs. error < 4e-7 in the exponent): never a `powf`;
//! * f32 partial sums over at most `GROUP` entries are added into f64 accumulators, so a
//!   hundred lines with large displacements stay far inside the 2e-3 px contract.
//!
//! The path is chosen at run time (`crate::simd`, family `morph_field`): the hand-written AVX2 +
//! FMA kernel; its AVX-512 translation (`kernel/avx512.rs`, 16 lanes, the same operations in
//! the same order on every lane, so the same bits); and the portable path, which uses exact
//! `sqrt`, division and `powf` and is what non-x86 machines run.

use super::pow::{PowTable, DEG, GRID_BITS, SPAN};
use crate::simd::Level;

/// Destination pixels per segment (anchor spacing).
pub(crate) const SEG: usize = 64;
/// Lanes per block of a segment that [`segment`] can skip (the refinement granularity of the
/// adaptive field): `blocks` bit `b` selects lanes `LANE_BLOCK * b ..`.
pub(crate) const LANE_BLOCK: usize = 16;
/// Every block of a segment.
pub(crate) const ALL_BLOCKS: u8 = (1 << (SEG / LANE_BLOCK)) - 1;
/// Entries summed in f32 before a partial sum is added in f64.
const GROUP: usize = 16;

/// One (copy of a) line pair, ready for a segment: values at the segment start and x-slopes.
/// The six values come first, together (the field's setup writes them as one vector).
#[derive(Clone, Copy, Debug, Default)]
#[repr(C)]
pub(crate) struct Entry {
    pub ea: f32,
    pub eb: f32,
    pub v: f32,
    pub dx: f32,
    pub dy: f32,
    pub u: f32,
    pub dea: f32,
    pub deb: f32,
    pub dv: f32,
    pub ddx: f32,
    pub ddy: f32,
    pub du: f32,
    /// Weight constant: `L^p` (power modes) or `b p log2 L` (general b).
    pub wc: f32,
    /// `wc * 1.5^(-b)` (table mode only).
    pub wc15: f32,
    /// Offsets `lo <= o < hi` this entry applies to (only read for partial entries).
    pub lo: f32,
    pub hi: f32,
    /// Index of the line pair (for attributes).
    pub line: u32,
}

/// How `w = (L^p / (a + dist))^b` is evaluated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum WeightMode {
    Two,
    One,
    Half,
    OneHalf,
    /// Any other b, `a + dist` within 16 octaves: local polynomials where `a + dist` varies
    /// little over a segment, else table + rational (`pow.rs`).
    Table,
    /// Any other b: polynomial log2 / exp2.
    General,
}

impl WeightMode {
    pub fn for_b(b: f64) -> Self {
        if b == 2.0 {
            WeightMode::Two
        } else if b == 1.0 {
            WeightMode::One
        } else if b == 0.5 {
            WeightMode::Half
        } else if b == 1.5 {
            WeightMode::OneHalf
        } else {
            WeightMode::General
        }
    }
}

/// Accumulators of one segment, f64, `SEG` lanes each; `attrs` is `K * SEG`.
pub(crate) struct SegAcc {
    pub w: [f64; SEG],
    pub sx: [f64; SEG],
    pub sy: [f64; SEG],
    pub attrs: Vec<f64>,
    /// Scratch of the general-b path, for the full and the partial entries.
    split: [Split; 2],
}

/// Local-polynomial coefficients of up to 8 consecutive entries (lane l = entry l): row 0 is
/// `shift = a - c`, row `1 + i` is `q_i` (see `pow.rs`), rows `QA, QA + 1, QA + 2` the
/// quadratic `dist^2 = (A t + B) t + C`, `t = o - 31.5`, of the entries that have one.
pub(crate) type CoefBlock = [[f32; 8]; DEG + 5];
const QA: usize = DEG + 2;

/// The entries of one list sorted for the general-b path: indices of those that take the local
/// polynomial (with their coefficients, by blocks of 8 entries), split by whether `dist^2` is
/// one quadratic on their lanes, and copies of the others.
#[derive(Default)]
pub(crate) struct Split {
    coef: Vec<CoefBlock>,
    quad: Vec<u32>,
    local: Vec<u32>,
    wide: Vec<Entry>,
}

impl SegAcc {
    pub fn new(k: usize) -> Self {
        SegAcc {
            w: [0.0; SEG],
            sx: [0.0; SEG],
            sy: [0.0; SEG],
            attrs: vec![0.0; k * SEG],
            split: Default::default(),
        }
    }
    fn clear(&mut self) {
        self.w = [0.0; SEG];
        self.sx = [0.0; SEG];
        self.sy = [0.0; SEG];
        self.attrs.iter_mut().for_each(|x| *x = 0.0);
    }
}

/// Attribute values `(N, 2, K)` and `K`.
#[derive(Clone, Copy)]
pub(crate) struct Attr<'a> {
    pub values: &'a [f32],
    pub k: usize,
}

/// Shared constants of one field evaluation.
#[derive(Clone, Copy)]
pub(crate) struct Consts {
    pub a: f32,
    pub b: f32,
    pub mode: WeightMode,
    /// Used by [`WeightMode::Table`] only.
    pub pow: Option<PowTable>,
    /// The path (`crate::simd`), read once per field on the calling thread.
    pub level: Level,
}

/// Accumulate `full` entries (all lanes) and `partial` entries (lanes `lo <= o < hi`), on the
/// lane blocks selected by `blocks` (the others are left at zero); a computed lane gets the
/// same value whatever the other blocks.
pub(crate) fn segment(
    c: Consts,
    full: &[Entry],
    partial: &[Entry],
    attr: Option<Attr<'_>>,
    acc: &mut SegAcc,
    blocks: u8,
) {
    acc.clear();
    // `simd::level_for` never returns a level the CPU lacks, so each unsafe call below runs on
    // a CPU with the features its variant was compiled for.
    #[cfg(target_arch = "x86_64")]
    match c.level {
        // SAFETY: Level::Avx512 implies AVX-512 F/BW/VL/DQ + AVX2 + FMA were detected.
        Level::Avx512 => return unsafe { avx512::segment(c, full, partial, attr, acc, blocks) },
        // SAFETY: Level::Avx2 implies AVX2 + FMA were detected.
        Level::Avx2 => return unsafe { avx2::segment(c, full, partial, attr, acc, blocks) },
        Level::Portable => {}
    }
    portable::segment(c, full, partial, attr, acc, blocks);
}

mod portable {
    use super::*;

    pub fn segment(c: Consts, full: &[Entry], partial: &[Entry], attr: Option<Attr<'_>>, acc: &mut SegAcc, blocks: u8) {
        segment_body(c, full, partial, attr, acc, blocks)
    }

    #[inline(always)]
    fn weight(c: Consts, e: &Entry, den: f64) -> f64 {
        match c.mode {
            WeightMode::General => (e.wc as f64 - c.b as f64 * den.log2()).exp2(),
            WeightMode::Table => e.wc as f64 * den.powf(-(c.b as f64)),
            _ => (e.wc as f64 / den).powf(c.b as f64),
        }
    }

    #[inline(always)]
    fn segment_body(
        c: Consts,
        full: &[Entry],
        partial: &[Entry],
        attr: Option<Attr<'_>>,
        acc: &mut SegAcc,
        blocks: u8,
    ) {
        for (masked, list) in [(false, full), (true, partial)] {
            for e in list {
                for o in 0..SEG {
                    let of = o as f32;
                    if (blocks >> (o / LANE_BLOCK)) & 1 == 0 || (masked && !(of >= e.lo && of < e.hi)) {
                        continue;
                    }
                    let ea = e.dea.mul_add(of, e.ea) as f64;
                    let eb = e.deb.mul_add(of, e.eb) as f64;
                    let v = e.dv.mul_add(of, e.v) as f64;
                    let ee = ea.max(eb).max(0.0);
                    let den = c.a as f64 + (v * v + ee * ee).sqrt();
                    let w = weight(c, e, den);
                    acc.w[o] += w;
                    acc.sx[o] += w * e.ddx.mul_add(of, e.dx) as f64;
                    acc.sy[o] += w * e.ddy.mul_add(of, e.dy) as f64;
                    if let Some(at) = attr {
                        let s = e.du.mul_add(of, e.u).clamp(0.0, 1.0) as f64;
                        let base = e.line as usize * 2 * at.k;
                        for k in 0..at.k {
                            let vp = at.values.get(base + k).copied().unwrap_or(0.0) as f64;
                            let vq = at.values.get(base + at.k + k).copied().unwrap_or(0.0) as f64;
                            acc.attrs[k * SEG + o] += w * ((1.0 - s) * vp + s * vq);
                        }
                    }
                }
            }
        }
    }
}

/// log2 on [sqrt(1/2), sqrt(2)): the coefficients of `t = m - 1`, lowest first (AVX2 / AVX-512).
#[cfg(target_arch = "x86_64")]
#[allow(clippy::excessive_precision)]
const LOG2_C: [f32; 7] = [
    1.442_701,
    -0.721_368_4,
    0.480_402_3,
    -0.359_203_67,
    0.298_261_08,
    -0.270_929_63,
    0.165_177,
];

/// 2^f on [-1/2, 1/2], lowest first: fitted (least squares on Chebyshev nodes), not the
/// Taylor coefficients.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::approx_constant, clippy::excessive_precision)]
const EXP2_C: [f32; 6] = [
    1.000_000_1,
    0.693_147_2,
    0.240_221_07,
    0.055_503_272,
    0.009_676_042,
    0.001_340_043_7,
];

#[cfg(target_arch = "x86_64")]
mod avx512;

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::*;
    use std::arch::x86_64::*;

    /// log2(x) for finite x > 0 (normal): exponent + degree-7 polynomial on [sqrt(1/2), sqrt(2)).
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn log2(x: __m256) -> __m256 {
        let i = _mm256_castps_si256(x);
        let j = _mm256_sub_epi32(i, _mm256_set1_epi32(0x3f35_04f3));
        let e = _mm256_srai_epi32::<23>(j);
        let m = _mm256_castsi256_ps(_mm256_sub_epi32(i, _mm256_slli_epi32::<23>(e)));
        let t = _mm256_sub_ps(m, _mm256_set1_ps(1.0));
        let mut p = _mm256_set1_ps(LOG2_C[6]);
        for &ck in LOG2_C[..6].iter().rev() {
            p = _mm256_fmadd_ps(p, t, _mm256_set1_ps(ck));
        }
        _mm256_fmadd_ps(p, t, _mm256_cvtepi32_ps(e))
    }

    /// 2^y for y in the normal range: round to nearest + degree-5 polynomial on [-1/2, 1/2].
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn exp2(y: __m256) -> __m256 {
        let y = _mm256_max_ps(_mm256_min_ps(y, _mm256_set1_ps(126.0)), _mm256_set1_ps(-126.0));
        let n = _mm256_round_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(y);
        let f = _mm256_sub_ps(y, n);
        let mut p = _mm256_set1_ps(EXP2_C[5]);
        for &ck in EXP2_C[..5].iter().rev() {
            p = _mm256_fmadd_ps(p, f, _mm256_set1_ps(ck));
        }
        let sh = _mm256_slli_epi32::<23>(_mm256_cvtps_epi32(n));
        _mm256_castsi256_ps(_mm256_add_epi32(_mm256_castps_si256(p), sh))
    }

    /// Registers of the table path.
    #[derive(Clone, Copy)]
    struct Tab {
        lo: __m256,
        hi: __m256,
        rat: [__m256; 5],
    }

    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn tab(c: &Consts) -> Tab {
        let (table, rat) = c.pow.map_or(([0.0; 16], [0.0; 5]), |t| (t.table, t.rat));
        Tab {
            lo: _mm256_loadu_ps(table.as_ptr()),
            hi: _mm256_loadu_ps(table.as_ptr().add(8)),
            rat: rat.map(|x| _mm256_set1_ps(x)),
        }
    }

    /// `wc * den^(-b)` by exponent table and mantissa rational (see `pow.rs`, same order);
    /// `wc15 = wc * 1.5^(-b)` is used for mantissas in [1.5, 2).
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn pow_tab(den: __m256, wc: __m256, wc15: __m256, t: &Tab) -> __m256 {
        let i = _mm256_castps_si256(den);
        // The table is stored modulo 16 (`pow.rs`): the permutes read bits 0-2 of the biased
        // exponent, the blend bit 3. a <= den <= den_max (`field::den_max`) keeps the exponent
        // within the table's 16 values.
        let k = _mm256_srli_epi32::<23>(i);
        let m = _mm256_castsi256_ps(_mm256_or_si256(
            _mm256_and_si256(i, _mm256_set1_epi32(0x7f_ffff)),
            _mm256_set1_epi32(0x3f80_0000),
        ));
        // Mantissa bit 22 -> sign: s = 4 m - 5 on [1, 1.5), s = 4 (m / 1.5) - 5 on [1.5, 2).
        let hiq = _mm256_castsi256_ps(_mm256_slli_epi32::<9>(i));
        let s = _mm256_fmadd_ps(
            m,
            _mm256_blendv_ps(_mm256_set1_ps(4.0), _mm256_set1_ps(8.0 / 3.0), hiq),
            _mm256_set1_ps(-5.0),
        );
        let [p0, p1, p2, q1, q2] = t.rat;
        let p = _mm256_fmadd_ps(_mm256_fmadd_ps(p2, s, p1), s, p0);
        let q = _mm256_fmadd_ps(_mm256_fmadd_ps(q2, s, q1), s, _mm256_set1_ps(1.0));
        let tl = _mm256_permutevar8x32_ps(t.lo, k);
        let th = _mm256_permutevar8x32_ps(t.hi, k);
        let tk = _mm256_blendv_ps(tl, th, _mm256_castsi256_ps(_mm256_slli_epi32::<28>(k)));
        _mm256_div_ps(_mm256_mul_ps(_mm256_mul_ps(_mm256_blendv_ps(wc, wc15, hiq), tk), p), q)
    }

    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn weight<const MODE: u8>(den: __m256, wc: __m256, wc15: __m256, b: __m256, t: &Tab) -> __m256 {
        match MODE {
            // The divide and square-root unit is idle next to the FMA pipes (the bottleneck on
            // Zen 1): an exact division beats reciprocal + Newton here.
            0 => {
                let t = _mm256_div_ps(wc, den);
                _mm256_mul_ps(t, t)
            }
            1 => _mm256_div_ps(wc, den),
            2 => _mm256_sqrt_ps(_mm256_div_ps(wc, den)),
            3 => {
                let t = _mm256_div_ps(wc, den);
                _mm256_mul_ps(t, _mm256_sqrt_ps(t))
            }
            5 => pow_tab(den, wc, wc15, t),
            _ => exp2(_mm256_fnmadd_ps(b, log2(den), wc)),
        }
    }

    /// Lanes `8 * j .. 8 * j + 8` of a segment, for two vectors at once (`j0`, `j0 + 1`).
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn run<const MODE: u8, const MASK: bool, const ATTR: bool>(
        c: Consts,
        list: &[Entry],
        j0: usize,
        attr: Option<Attr<'_>>,
        acc: &mut SegAcc,
        aacc: &mut [__m256],
    ) {
        let lane = _mm256_setr_ps(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0);
        let o0 = _mm256_add_ps(lane, _mm256_set1_ps((8 * j0) as f32));
        let o1 = _mm256_add_ps(o0, _mm256_set1_ps(8.0));
        let av = _mm256_set1_ps(c.a);
        let bv = _mm256_set1_ps(c.b);
        let zero = _mm256_setzero_ps();
        let k = attr.map_or(0, |a| a.k);
        let tb = tab(&c);
        for chunk in list.chunks(GROUP) {
            let (mut w0, mut w1, mut x0, mut x1, mut y0, mut y1) = (zero, zero, zero, zero, zero, zero);
            if ATTR {
                aacc.iter_mut().for_each(|v| *v = zero);
            }
            for e in chunk {
                // Quantity by quantity for both vectors, so that each broadcast is used twice
                // and dies (the per-vector order ran out of registers and spilled: measured 6 %
                // slower). Per lane the operations and their order are unchanged.
                let (dea, ea) = (_mm256_set1_ps(e.dea), _mm256_set1_ps(e.ea));
                let ea0 = _mm256_fmadd_ps(dea, o0, ea);
                let ea1 = _mm256_fmadd_ps(dea, o1, ea);
                let (deb, eb) = (_mm256_set1_ps(e.deb), _mm256_set1_ps(e.eb));
                let ee0 = _mm256_max_ps(_mm256_max_ps(ea0, _mm256_fmadd_ps(deb, o0, eb)), zero);
                let ee1 = _mm256_max_ps(_mm256_max_ps(ea1, _mm256_fmadd_ps(deb, o1, eb)), zero);
                let (dv, v) = (_mm256_set1_ps(e.dv), _mm256_set1_ps(e.v));
                let v0 = _mm256_fmadd_ps(dv, o0, v);
                let v1 = _mm256_fmadd_ps(dv, o1, v);
                let d20 = _mm256_fmadd_ps(v0, v0, _mm256_mul_ps(ee0, ee0));
                let d21 = _mm256_fmadd_ps(v1, v1, _mm256_mul_ps(ee1, ee1));
                let (wc, wc15) = (_mm256_set1_ps(e.wc), _mm256_set1_ps(e.wc15));
                let mut wa = weight::<MODE>(_mm256_add_ps(av, _mm256_sqrt_ps(d20)), wc, wc15, bv, &tb);
                let mut wb = weight::<MODE>(_mm256_add_ps(av, _mm256_sqrt_ps(d21)), wc, wc15, bv, &tb);
                if MASK {
                    let (lo, hi) = (_mm256_set1_ps(e.lo), _mm256_set1_ps(e.hi));
                    let m0 = _mm256_and_ps(_mm256_cmp_ps::<_CMP_GE_OQ>(o0, lo), _mm256_cmp_ps::<_CMP_LT_OQ>(o0, hi));
                    let m1 = _mm256_and_ps(_mm256_cmp_ps::<_CMP_GE_OQ>(o1, lo), _mm256_cmp_ps::<_CMP_LT_OQ>(o1, hi));
                    wa = _mm256_and_ps(wa, m0);
                    wb = _mm256_and_ps(wb, m1);
                }
                w0 = _mm256_add_ps(w0, wa);
                w1 = _mm256_add_ps(w1, wb);
                let (ddx, dx) = (_mm256_set1_ps(e.ddx), _mm256_set1_ps(e.dx));
                x0 = _mm256_fmadd_ps(wa, _mm256_fmadd_ps(ddx, o0, dx), x0);
                x1 = _mm256_fmadd_ps(wb, _mm256_fmadd_ps(ddx, o1, dx), x1);
                let (ddy, dy) = (_mm256_set1_ps(e.ddy), _mm256_set1_ps(e.dy));
                y0 = _mm256_fmadd_ps(wa, _mm256_fmadd_ps(ddy, o0, dy), y0);
                y1 = _mm256_fmadd_ps(wb, _mm256_fmadd_ps(ddy, o1, dy), y1);
                let ws = [wa, wb];
                if ATTR {
                    if let Some(at) = attr {
                        let base = e.line as usize * 2 * k;
                        for (h, o) in [o0, o1].into_iter().enumerate() {
                            let u = _mm256_fmadd_ps(_mm256_set1_ps(e.du), o, _mm256_set1_ps(e.u));
                            let s = _mm256_min_ps(_mm256_max_ps(u, zero), _mm256_set1_ps(1.0));
                            for kk in 0..k {
                                let vp = at.values.get(base + kk).copied().unwrap_or(0.0);
                                let vq = at.values.get(base + k + kk).copied().unwrap_or(0.0);
                                let val = _mm256_fmadd_ps(s, _mm256_set1_ps(vq - vp), _mm256_set1_ps(vp));
                                let slot = &mut aacc[2 * kk + h];
                                *slot = _mm256_fmadd_ps(ws[h], val, *slot);
                            }
                        }
                    }
                }
            }
            let base = 8 * j0;
            add64(&mut acc.w[base..], w0, w1);
            add64(&mut acc.sx[base..], x0, x1);
            add64(&mut acc.sy[base..], y0, y1);
            if ATTR {
                for kk in 0..k {
                    add64(&mut acc.attrs[kk * SEG + base..], aacc[2 * kk], aacc[2 * kk + 1]);
                }
            }
        }
    }

    /// The weight of local entry `e` (coefficient column `l` of `cb`) at lanes `o`.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn local_w<const MASK: bool, const QUAD: bool>(
        e: &Entry,
        cb: &CoefBlock,
        l: usize,
        o: __m256,
        oc: __m256,
    ) -> __m256 {
        let zero = _mm256_setzero_ps();
        let d2 = if QUAD {
            let qa = _mm256_set1_ps(cb[QA][l]);
            let qb = _mm256_set1_ps(cb[QA + 1][l]);
            let qc = _mm256_set1_ps(cb[QA + 2][l]);
            _mm256_fmadd_ps(_mm256_fmadd_ps(qa, oc, qb), oc, qc)
        } else {
            let ea = _mm256_fmadd_ps(_mm256_set1_ps(e.dea), o, _mm256_set1_ps(e.ea));
            let eb = _mm256_fmadd_ps(_mm256_set1_ps(e.deb), o, _mm256_set1_ps(e.eb));
            let v = _mm256_fmadd_ps(_mm256_set1_ps(e.dv), o, _mm256_set1_ps(e.v));
            let ee = _mm256_max_ps(_mm256_max_ps(ea, eb), zero);
            _mm256_fmadd_ps(v, v, _mm256_mul_ps(ee, ee))
        };
        // x = a + dist - c; w = sum_i q_i x^i (Horner).
        let x = _mm256_add_ps(_mm256_sqrt_ps(d2), _mm256_set1_ps(cb[0][l]));
        let mut w = _mm256_set1_ps(cb[DEG + 1][l]);
        for row in cb[1..DEG + 1].iter().rev() {
            w = _mm256_fmadd_ps(w, x, _mm256_set1_ps(row[l]));
        }
        if MASK {
            let m = _mm256_and_ps(
                _mm256_cmp_ps::<_CMP_GE_OQ>(o, _mm256_set1_ps(e.lo)),
                _mm256_cmp_ps::<_CMP_LT_OQ>(o, _mm256_set1_ps(e.hi)),
            );
            w = _mm256_and_ps(w, m);
        }
        w
    }

    /// Lanes `8 * j .. 8 * j + 8` of a segment for the local entries of `list` (`sp.quad` or
    /// `sp.local`), one vector per entry: with the polynomial's constants, two vectors at once
    /// run out of registers (measured slower, as was interleaving two entries).
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn run_local<const MASK: bool, const ATTR: bool, const QUAD: bool>(
        list: &[Entry],
        sp: &Split,
        j: usize,
        attr: Option<Attr<'_>>,
        acc: &mut SegAcc,
        aacc: &mut [__m256],
    ) {
        let lane = _mm256_setr_ps(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0);
        let o = _mm256_add_ps(lane, _mm256_set1_ps((8 * j) as f32));
        let oc = _mm256_sub_ps(o, _mm256_set1_ps(31.5));
        let zero = _mm256_setzero_ps();
        let k = attr.map_or(0, |a| a.k);
        let idx = if QUAD { &sp.quad } else { &sp.local };
        for chunk in idx.chunks(GROUP) {
            let (mut w0, mut x0, mut y0) = (zero, zero, zero);
            if ATTR {
                aacc.iter_mut().for_each(|v| *v = zero);
            }
            for &i in chunk {
                let i = i as usize;
                let (Some(e), Some(cb)) = (list.get(i), sp.coef.get(i / 8)) else {
                    continue;
                };
                let w = local_w::<MASK, QUAD>(e, cb, i % 8, o, oc);
                let dx = _mm256_fmadd_ps(_mm256_set1_ps(e.ddx), o, _mm256_set1_ps(e.dx));
                let dy = _mm256_fmadd_ps(_mm256_set1_ps(e.ddy), o, _mm256_set1_ps(e.dy));
                w0 = _mm256_add_ps(w0, w);
                x0 = _mm256_fmadd_ps(w, dx, x0);
                y0 = _mm256_fmadd_ps(w, dy, y0);
                if ATTR {
                    if let Some(at) = attr {
                        let base = e.line as usize * 2 * k;
                        let u = _mm256_fmadd_ps(_mm256_set1_ps(e.du), o, _mm256_set1_ps(e.u));
                        let s = _mm256_min_ps(_mm256_max_ps(u, zero), _mm256_set1_ps(1.0));
                        for (kk, slot) in aacc.iter_mut().enumerate().take(k) {
                            let vp = at.values.get(base + kk).copied().unwrap_or(0.0);
                            let vq = at.values.get(base + k + kk).copied().unwrap_or(0.0);
                            let val = _mm256_fmadd_ps(s, _mm256_set1_ps(vq - vp), _mm256_set1_ps(vp));
                            *slot = _mm256_fmadd_ps(w, val, *slot);
                        }
                    }
                }
            }
            let base = 8 * j;
            add64x8(&mut acc.w[base..], w0);
            add64x8(&mut acc.sx[base..], x0);
            add64x8(&mut acc.sy[base..], y0);
            if ATTR {
                for (kk, v) in aacc.iter().enumerate().take(k) {
                    add64x8(&mut acc.attrs[kk * SEG + base..], *v);
                }
            }
        }
    }

    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn abs(x: __m256) -> __m256 {
        _mm256_and_ps(x, _mm256_castsi256_ps(_mm256_set1_epi32(0x7fff_ffff)))
    }

    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn gt0(x: __m256) -> __m256 {
        _mm256_cmp_ps::<_CMP_GT_OQ>(x, _mm256_setzero_ps())
    }

    /// `tab[idx]` for 16-entry tables and `idx` in 0..16 (two permutes and a blend on bit 3).
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn lookup16(tab: &[f32; 16], idx: __m256i) -> __m256 {
        let lo = _mm256_permutevar8x32_ps(_mm256_loadu_ps(tab.as_ptr()), idx);
        let hi = _mm256_permutevar8x32_ps(_mm256_loadu_ps(tab.as_ptr().add(8)), idx);
        _mm256_blendv_ps(lo, hi, _mm256_castsi256_ps(_mm256_slli_epi32::<28>(idx)))
    }

    /// Bounds `a + dist` of up to 8 entries over their lanes and, where it stays within
    /// `[c, c SPAN]`, fills their column of `out` (`pow.rs`). Returns the bit mask of those.
    ///
    /// `dist` is the distance from a point moving along the row to the segment, a convex
    /// function of the lane: its maximum over the lanes `lo <= o < hi` is at an end. The
    /// minimum is bounded below by `sqrt(min v^2 + min ee^2)`, each term minimised on its own
    /// (`v` is affine; `ee` is 0 where the projection falls on the segment and affine on
    /// either side).
    #[target_feature(enable = "avx2,fma")]
    unsafe fn localise8(a: f32, t: &PowTable, es: &[Entry], out: &mut CoefBlock) -> (u32, u32) {
        let mut f = [[0f32; 8]; 9];
        for (l, e) in es.iter().take(8).enumerate() {
            for (row, val) in f
                .iter_mut()
                .zip([e.ea, e.dea, e.eb, e.deb, e.v, e.dv, e.lo, e.hi, e.wc])
            {
                row[l] = val;
            }
        }
        // (explicit loads: a closure would not inherit the target features)
        let ea = _mm256_loadu_ps(f[0].as_ptr());
        let dea = _mm256_loadu_ps(f[1].as_ptr());
        let eb = _mm256_loadu_ps(f[2].as_ptr());
        let deb = _mm256_loadu_ps(f[3].as_ptr());
        let v = _mm256_loadu_ps(f[4].as_ptr());
        let dv = _mm256_loadu_ps(f[5].as_ptr());
        let lo = _mm256_loadu_ps(f[6].as_ptr());
        let hi = _mm256_loadu_ps(f[7].as_ptr());
        let wc = _mm256_loadu_ps(f[8].as_ptr());
        let zero = _mm256_setzero_ps();
        let one = _mm256_set1_ps(1.0);
        let o0 = lo;
        let o1 = _mm256_max_ps(_mm256_sub_ps(hi, one), lo);
        let (v0, v1) = (_mm256_fmadd_ps(dv, o0, v), _mm256_fmadd_ps(dv, o1, v));
        let (a0, a1) = (_mm256_fmadd_ps(dea, o0, ea), _mm256_fmadd_ps(dea, o1, ea));
        let (b0, b1) = (_mm256_fmadd_ps(deb, o0, eb), _mm256_fmadd_ps(deb, o1, eb));
        let ee0 = _mm256_max_ps(_mm256_max_ps(a0, b0), zero);
        let ee1 = _mm256_max_ps(_mm256_max_ps(a1, b1), zero);
        let vmin = _mm256_andnot_ps(
            _mm256_cmp_ps::<_CMP_LE_OQ>(_mm256_mul_ps(v0, v1), zero),
            _mm256_min_ps(abs(v0), abs(v1)),
        );
        let side = _mm256_or_ps(_mm256_and_ps(gt0(a0), gt0(a1)), _mm256_and_ps(gt0(b0), gt0(b1)));
        let eemin = _mm256_and_ps(side, _mm256_min_ps(ee0, ee1));
        let lo2 = _mm256_fmadd_ps(vmin, vmin, _mm256_mul_ps(eemin, eemin));
        let hi2 = _mm256_max_ps(
            _mm256_fmadd_ps(v0, v0, _mm256_mul_ps(ee0, ee0)),
            _mm256_fmadd_ps(v1, v1, _mm256_mul_ps(ee1, ee1)),
        );
        let av = _mm256_set1_ps(a);
        let den_lo = _mm256_add_ps(av, _mm256_sqrt_ps(lo2));
        // c: den_lo rounded down to 1 + j/16 times a power of two.
        let cbits = _mm256_and_si256(_mm256_castps_si256(den_lo), _mm256_set1_epi32(!((1 << GRID_BITS) - 1)));
        let c = _mm256_castsi256_ps(cbits);
        let e = _mm256_srli_epi32::<23>(cbits);
        let jg = _mm256_and_si256(_mm256_srli_epi32::<GRID_BITS>(cbits), _mm256_set1_epi32(15));
        // k = wc c^(-b); ic = 2^(127 - e) (exact, e is the biased exponent of a normal c).
        let cb = _mm256_mul_ps(lookup16(&t.table, e), lookup16(&t.mant, jg));
        let k = _mm256_mul_ps(wc, cb);
        let ic = _mm256_castsi256_ps(_mm256_slli_epi32::<23>(_mm256_sub_epi32(_mm256_set1_epi32(254), e)));
        let top = _mm256_fmsub_ps(c, _mm256_set1_ps(SPAN as f32), av);
        let mut ok = _mm256_and_ps(gt0(top), _mm256_cmp_ps::<_CMP_LE_OQ>(hi2, _mm256_mul_ps(top, top)));
        // q_i = (k ic^i) P_i: the powers of two are exact, one rounding in the product; q_i
        // out of [1e-36, 1e36] (extreme a or pixel scales) goes to the wide path.
        let mut s = k;
        for (i, pt) in t.pj.iter().enumerate() {
            let q = _mm256_mul_ps(s, lookup16(pt, jg));
            let aq = abs(q);
            ok = _mm256_and_ps(ok, _mm256_cmp_ps::<_CMP_GE_OQ>(aq, _mm256_set1_ps(1e-36)));
            ok = _mm256_and_ps(ok, _mm256_cmp_ps::<_CMP_LE_OQ>(aq, _mm256_set1_ps(1e36)));
            if let Some(row) = out.get_mut(i + 1) {
                _mm256_storeu_ps(row.as_mut_ptr(), q);
            }
            s = _mm256_mul_ps(s, ic);
        }
        _mm256_storeu_ps(out[0].as_mut_ptr(), _mm256_sub_ps(av, c));
        // dist^2 is one quadratic in o when ee is 0 on all the lanes (projection on the segment
        // at both ends) or affine (both ends before P: ee = ea; both after Q: ee = eb).
        // Expanded about the segment's centre: its terms stay within a small factor of
        // dist^2 itself there, because a local entry's dist varies little over the segment.
        let before = _mm256_and_ps(gt0(a0), gt0(a1));
        let after = _mm256_and_ps(gt0(b0), gt0(b1));
        let outside = _mm256_or_ps(_mm256_or_ps(gt0(a0), gt0(a1)), _mm256_or_ps(gt0(b0), gt0(b1)));
        let quad = _mm256_and_ps(
            ok,
            _mm256_or_ps(_mm256_or_ps(before, after), _mm256_andnot_ps(outside, ok)),
        );
        let e0 = _mm256_or_ps(_mm256_and_ps(before, ea), _mm256_and_ps(after, eb));
        let de = _mm256_or_ps(_mm256_and_ps(before, dea), _mm256_and_ps(after, deb));
        let mid = _mm256_set1_ps(31.5);
        let ec = _mm256_fmadd_ps(de, mid, e0);
        let vc = _mm256_fmadd_ps(dv, mid, v);
        let qa = _mm256_fmadd_ps(dv, dv, _mm256_mul_ps(de, de));
        let qb = _mm256_mul_ps(_mm256_set1_ps(2.0), _mm256_fmadd_ps(vc, dv, _mm256_mul_ps(ec, de)));
        let qc = _mm256_fmadd_ps(vc, vc, _mm256_mul_ps(ec, ec));
        _mm256_storeu_ps(out[QA].as_mut_ptr(), qa);
        _mm256_storeu_ps(out[QA + 1].as_mut_ptr(), qb);
        _mm256_storeu_ps(out[QA + 2].as_mut_ptr(), qc);
        let n = (1u32 << es.len().min(8)) - 1;
        (
            (_mm256_movemask_ps(ok) as u32) & n,
            (_mm256_movemask_ps(quad) as u32) & n,
        )
    }

    /// Sort `list` into local (coefficients + index) and wide entries.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn split(a: f32, t: &PowTable, list: &[Entry], sp: &mut Split) {
        sp.coef.clear();
        sp.quad.clear();
        sp.local.clear();
        sp.wide.clear();
        for (b, chunk) in list.chunks(8).enumerate() {
            let mut blk = [[0f32; 8]; DEG + 5];
            let (m, mq) = localise8(a, t, chunk, &mut blk);
            sp.coef.push(blk);
            for (l, e) in chunk.iter().enumerate() {
                if mq & (1 << l) != 0 {
                    sp.quad.push((8 * b + l) as u32);
                } else if m & (1 << l) != 0 {
                    sp.local.push((8 * b + l) as u32);
                } else {
                    sp.wide.push(*e);
                }
            }
        }
    }

    /// `dst[0..8] += a` in f64.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn add64x8(dst: &mut [f64], a: __m256) {
        let Some(d) = dst.get_mut(..8) else { return };
        let p = d.as_mut_ptr();
        // SAFETY: `d` has 8 elements; unaligned loads / stores.
        let lo = _mm256_cvtps_pd(_mm256_castps256_ps128(a));
        let hi = _mm256_cvtps_pd(_mm256_extractf128_ps::<1>(a));
        _mm256_storeu_pd(p, _mm256_add_pd(_mm256_loadu_pd(p), lo));
        _mm256_storeu_pd(p.add(4), _mm256_add_pd(_mm256_loadu_pd(p.add(4)), hi));
    }

    /// General b: entries whose `a + dist` stays within one local polynomial's span run the
    /// polynomial kernel, the others (lines passing close by) the table + rational one. The
    /// split depends only on the entries, so the summation order is fixed.
    #[target_feature(enable = "avx2,fma")]
    unsafe fn seg_table(
        c: Consts,
        full: &[Entry],
        partial: &[Entry],
        attr: Option<Attr<'_>>,
        acc: &mut SegAcc,
        blocks: u8,
    ) {
        let Some(t) = c.pow else {
            return seg_mode::<5>(c, full, partial, attr, acc, blocks);
        };
        let [mut sf, mut sp] = std::mem::take(&mut acc.split);
        split(c.a, &t, full, &mut sf);
        split(c.a, &t, partial, &mut sp);
        let k = attr.map_or(0, |a| a.k);
        let mut aacc = vec![_mm256_setzero_ps(); 2 * k];
        for j in 0..SEG / 8 {
            if (blocks >> (8 * j / LANE_BLOCK)) & 1 == 0 {
                continue;
            }
            if attr.is_some() {
                run_local::<false, true, true>(full, &sf, j, attr, acc, &mut aacc);
                run_local::<false, true, false>(full, &sf, j, attr, acc, &mut aacc);
                run_local::<true, true, true>(partial, &sp, j, attr, acc, &mut aacc);
                run_local::<true, true, false>(partial, &sp, j, attr, acc, &mut aacc);
            } else {
                run_local::<false, false, true>(full, &sf, j, attr, acc, &mut aacc);
                run_local::<false, false, false>(full, &sf, j, attr, acc, &mut aacc);
                run_local::<true, false, true>(partial, &sp, j, attr, acc, &mut aacc);
                run_local::<true, false, false>(partial, &sp, j, attr, acc, &mut aacc);
            }
        }
        seg_mode::<5>(c, &sf.wide, &sp.wide, attr, acc, blocks);
        acc.split = [sf, sp];
    }

    /// `dst[0..16] += [a, b]` in f64.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn add64(dst: &mut [f64], a: __m256, b: __m256) {
        let Some(d) = dst.get_mut(..16) else { return };
        let p = d.as_mut_ptr();
        // SAFETY: `d` has 16 elements; unaligned loads / stores.
        for (k, v) in [a, b].into_iter().enumerate() {
            let lo = _mm256_cvtps_pd(_mm256_castps256_ps128(v));
            let hi = _mm256_cvtps_pd(_mm256_extractf128_ps::<1>(v));
            let q = p.add(8 * k);
            _mm256_storeu_pd(q, _mm256_add_pd(_mm256_loadu_pd(q), lo));
            _mm256_storeu_pd(q.add(4), _mm256_add_pd(_mm256_loadu_pd(q.add(4)), hi));
        }
    }

    #[target_feature(enable = "avx2,fma")]
    unsafe fn seg_mode<const MODE: u8>(
        c: Consts,
        full: &[Entry],
        partial: &[Entry],
        attr: Option<Attr<'_>>,
        acc: &mut SegAcc,
        blocks: u8,
    ) {
        let mut aacc = vec![_mm256_setzero_ps(); 2 * attr.map_or(0, |a| a.k)];
        for j0 in (0..SEG / 8).step_by(2) {
            if (blocks >> (8 * j0 / LANE_BLOCK)) & 1 == 0 {
                continue;
            }
            if attr.is_some() {
                run::<MODE, false, true>(c, full, j0, attr, acc, &mut aacc);
                run::<MODE, true, true>(c, partial, j0, attr, acc, &mut aacc);
            } else {
                run::<MODE, false, false>(c, full, j0, attr, acc, &mut aacc);
                run::<MODE, true, false>(c, partial, j0, attr, acc, &mut aacc);
            }
        }
    }

    /// SAFETY: the caller checked [`available`].
    pub unsafe fn segment(
        c: Consts,
        full: &[Entry],
        partial: &[Entry],
        attr: Option<Attr<'_>>,
        acc: &mut SegAcc,
        blocks: u8,
    ) {
        match c.mode {
            WeightMode::Two => seg_mode::<0>(c, full, partial, attr, acc, blocks),
            WeightMode::One => seg_mode::<1>(c, full, partial, attr, acc, blocks),
            WeightMode::Half => seg_mode::<2>(c, full, partial, attr, acc, blocks),
            WeightMode::OneHalf => seg_mode::<3>(c, full, partial, attr, acc, blocks),
            WeightMode::General => seg_mode::<4>(c, full, partial, attr, acc, blocks),
            WeightMode::Table => seg_table(c, full, partial, attr, acc, blocks),
        }
    }
}
