//! The AVX-512 variant of the field's inner loop: the AVX2 kernel's operations, in the same
//! order on every lane, on 16 lanes per register, so both give the same bits (tested).
//!
//! What changes with the width:
//! * a whole 64-pixel segment is four registers, so each entry's broadcasts serve four vectors
//!   (32 registers hold the twelve accumulators, the offsets and the temporaries); a segment of
//!   which only some lane blocks are wanted (the adaptive field) runs those blocks one vector
//!   at a time (a block is 16 lanes, one register);
//! * the exponent table of the general-b path is 16 entries: one `vpermps` instead of two
//!   permutes and a blend; masks are mask registers instead of vector compares;
//! * the local polynomials of the general-b path also run the whole segment at once, each
//!   coefficient broadcast once for four registers (the AVX2 kernel, with 16 registers, runs
//!   one vector per entry).
//!
//! The general-b sorting of entries into local and wide ones (`avx2::split`, per entry, not per
//! pixel) is shared: a 16-entry AVX-512 version gave the same lists and coefficients but was
//! slower on a Zen 5 EPYC (b = 1.25 at 1.56-1.75x b = 2 against 1.44-1.55x, alternated builds),
//! so it was not kept.

use super::*;
use std::arch::x86_64::*;

type V = __m512;

/// An `unsafe fn` compiled for the AVX-512 level (F/BW/VL/DQ with AVX2 + FMA), inlined into its
/// callers of the same level.
macro_rules! f512 {
    ($(#[$m:meta])* unsafe fn $($rest:tt)*) => {
        $(#[$m])*
        #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,fma")]
        #[inline]
        unsafe fn $($rest)*
    };
}

f512! {
    /// log2(x) for finite x > 0 (normal): the AVX2 kernel's polynomial.
    unsafe fn log2(x: V) -> V {
        let i = _mm512_castps_si512(x);
        let j = _mm512_sub_epi32(i, _mm512_set1_epi32(0x3f35_04f3));
        let e = _mm512_srai_epi32::<23>(j);
        let m = _mm512_castsi512_ps(_mm512_sub_epi32(i, _mm512_slli_epi32::<23>(e)));
        let t = _mm512_sub_ps(m, _mm512_set1_ps(1.0));
        let mut p = _mm512_set1_ps(LOG2_C[6]);
        for &ck in LOG2_C[..6].iter().rev() {
            p = _mm512_fmadd_ps(p, t, _mm512_set1_ps(ck));
        }
        _mm512_fmadd_ps(p, t, _mm512_cvtepi32_ps(e))
    }
}

f512! {
    /// 2^y for y in the normal range: the AVX2 kernel's polynomial.
    unsafe fn exp2(y: V) -> V {
        let y = _mm512_max_ps(_mm512_min_ps(y, _mm512_set1_ps(126.0)), _mm512_set1_ps(-126.0));
        let n = _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(y);
        let f = _mm512_sub_ps(y, n);
        let mut p = _mm512_set1_ps(EXP2_C[5]);
        for &ck in EXP2_C[..5].iter().rev() {
            p = _mm512_fmadd_ps(p, f, _mm512_set1_ps(ck));
        }
        let sh = _mm512_slli_epi32::<23>(_mm512_cvtps_epi32(n));
        _mm512_castsi512_ps(_mm512_add_epi32(_mm512_castps_si512(p), sh))
    }
}

/// Registers of the table path.
#[derive(Clone, Copy)]
struct Tab {
    exps: V,
    rat: [V; 5],
}

f512! {
    unsafe fn tab(c: &Consts) -> Tab {
        let (table, rat) = c.pow.map_or(([0.0; 16], [0.0; 5]), |t| (t.table, t.rat));
        Tab {
            exps: _mm512_loadu_ps(table.as_ptr()),
            rat: rat.map(|x| _mm512_set1_ps(x)),
        }
    }
}

f512! {
    /// `wc * den^(-b)` by exponent table and mantissa rational (`pow.rs`; the AVX2 order).
    unsafe fn pow_tab(den: V, wc: V, wc15: V, t: &Tab) -> V {
        let i = _mm512_castps_si512(den);
        // The table is stored modulo 16: vpermps reads bits 0-3 of the biased exponent.
        let k = _mm512_srli_epi32::<23>(i);
        let m = _mm512_castsi512_ps(_mm512_or_si512(
            _mm512_and_si512(i, _mm512_set1_epi32(0x7f_ffff)),
            _mm512_set1_epi32(0x3f80_0000),
        ));
        // Mantissa bit 22: s = 4 m - 5 on [1, 1.5), s = 4 (m / 1.5) - 5 on [1.5, 2).
        let hiq = _mm512_test_epi32_mask(i, _mm512_set1_epi32(1 << 22));
        let s = _mm512_fmadd_ps(
            m,
            _mm512_mask_blend_ps(hiq, _mm512_set1_ps(4.0), _mm512_set1_ps(8.0 / 3.0)),
            _mm512_set1_ps(-5.0),
        );
        let [p0, p1, p2, q1, q2] = t.rat;
        let p = _mm512_fmadd_ps(_mm512_fmadd_ps(p2, s, p1), s, p0);
        let q = _mm512_fmadd_ps(_mm512_fmadd_ps(q2, s, q1), s, _mm512_set1_ps(1.0));
        let tk = _mm512_permutexvar_ps(k, t.exps);
        _mm512_div_ps(_mm512_mul_ps(_mm512_mul_ps(_mm512_mask_blend_ps(hiq, wc, wc15), tk), p), q)
    }
}

f512! {
    unsafe fn weight<const MODE: u8>(den: V, wc: V, wc15: V, b: V, t: &Tab) -> V {
        match MODE {
            0 => {
                let t = _mm512_div_ps(wc, den);
                _mm512_mul_ps(t, t)
            }
            1 => _mm512_div_ps(wc, den),
            2 => _mm512_sqrt_ps(_mm512_div_ps(wc, den)),
            3 => {
                let t = _mm512_div_ps(wc, den);
                _mm512_mul_ps(t, _mm512_sqrt_ps(t))
            }
            5 => pow_tab(den, wc, wc15, t),
            _ => exp2(_mm512_fnmadd_ps(b, log2(den), wc)),
        }
    }
}

f512! {
    /// Offsets of the `NV` registers from register `v0` on (16 lanes each).
    unsafe fn offsets<const NV: usize>(v0: usize) -> [V; NV] {
        let lane = _mm512_setr_ps(
            0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0,
        );
        let mut o = [_mm512_setzero_ps(); NV];
        for (h, oh) in o.iter_mut().enumerate() {
            *oh = _mm512_add_ps(lane, _mm512_set1_ps((16 * (v0 + h)) as f32));
        }
        o
    }
}

f512! {
    /// Zero where `o` is outside `[lo, hi)` (a partial entry's lanes).
    unsafe fn mask_lanes(w: V, o: V, e: &Entry) -> V {
        let m = _mm512_cmp_ps_mask::<_CMP_GE_OQ>(o, _mm512_set1_ps(e.lo))
            & _mm512_cmp_ps_mask::<_CMP_LT_OQ>(o, _mm512_set1_ps(e.hi));
        _mm512_maskz_mov_ps(m, w)
    }
}

f512! {
    /// `aacc[kk * NV + h] += w[h] * value_kk(s)` for every attribute `kk` of entry `e`.
    unsafe fn add_attrs<const NV: usize>(e: &Entry, at: Attr<'_>, o: &[V; NV], w: &[V; NV], aacc: &mut [V]) {
        let k = at.k;
        let base = e.line as usize * 2 * k;
        let zero = _mm512_setzero_ps();
        for h in 0..NV {
            let u = _mm512_fmadd_ps(_mm512_set1_ps(e.du), o[h], _mm512_set1_ps(e.u));
            let s = _mm512_min_ps(_mm512_max_ps(u, zero), _mm512_set1_ps(1.0));
            for kk in 0..k {
                let vp = at.values.get(base + kk).copied().unwrap_or(0.0);
                let vq = at.values.get(base + k + kk).copied().unwrap_or(0.0);
                let val = _mm512_fmadd_ps(s, _mm512_set1_ps(vq - vp), _mm512_set1_ps(vp));
                if let Some(slot) = aacc.get_mut(kk * NV + h) {
                    *slot = _mm512_fmadd_ps(w[h], val, *slot);
                }
            }
        }
    }
}

f512! {
    /// `dst[16 h .. 16 h + 16] += a[h]` in f64.
    unsafe fn add64<const NV: usize>(dst: &mut [f64], a: &[V; NV]) {
        let Some(d) = dst.get_mut(..16 * NV) else { return };
        let p = d.as_mut_ptr();
        // SAFETY: `d` has 16 NV elements; unaligned loads / stores.
        for (h, v) in a.iter().enumerate() {
            let lo = _mm512_cvtps_pd(_mm512_castps512_ps256(*v));
            let hi = _mm512_cvtps_pd(_mm256_castpd_ps(_mm512_extractf64x4_pd::<1>(_mm512_castps_pd(*v))));
            let q = p.add(16 * h);
            _mm512_storeu_pd(q, _mm512_add_pd(_mm512_loadu_pd(q), lo));
            _mm512_storeu_pd(q.add(8), _mm512_add_pd(_mm512_loadu_pd(q.add(8)), hi));
        }
    }
}

f512! {
    /// Registers `v0 .. v0 + NV` of a segment against `list` (the AVX2 `run`, per lane the same
    /// operations in the same order).
    unsafe fn run<const MODE: u8, const MASK: bool, const ATTR: bool, const NV: usize>(
        c: Consts,
        list: &[Entry],
        v0: usize,
        attr: Option<Attr<'_>>,
        acc: &mut SegAcc,
        aacc: &mut [V],
    ) {
        let o = offsets::<NV>(v0);
        let av = _mm512_set1_ps(c.a);
        let bv = _mm512_set1_ps(c.b);
        let zero = _mm512_setzero_ps();
        let tb = tab(&c);
        for chunk in list.chunks(GROUP) {
            let (mut w, mut x, mut y) = ([zero; NV], [zero; NV], [zero; NV]);
            if ATTR {
                aacc.iter_mut().for_each(|v| *v = zero);
            }
            for e in chunk {
                let (dea, ea) = (_mm512_set1_ps(e.dea), _mm512_set1_ps(e.ea));
                let (deb, eb) = (_mm512_set1_ps(e.deb), _mm512_set1_ps(e.eb));
                let (dv, v) = (_mm512_set1_ps(e.dv), _mm512_set1_ps(e.v));
                let (wc, wc15) = (_mm512_set1_ps(e.wc), _mm512_set1_ps(e.wc15));
                let (ddx, dx) = (_mm512_set1_ps(e.ddx), _mm512_set1_ps(e.dx));
                let (ddy, dy) = (_mm512_set1_ps(e.ddy), _mm512_set1_ps(e.dy));
                let mut ws = [zero; NV];
                for h in 0..NV {
                    let eah = _mm512_fmadd_ps(dea, o[h], ea);
                    let ee = _mm512_max_ps(_mm512_max_ps(eah, _mm512_fmadd_ps(deb, o[h], eb)), zero);
                    let vh = _mm512_fmadd_ps(dv, o[h], v);
                    let d2 = _mm512_fmadd_ps(vh, vh, _mm512_mul_ps(ee, ee));
                    let mut wh = weight::<MODE>(_mm512_add_ps(av, _mm512_sqrt_ps(d2)), wc, wc15, bv, &tb);
                    if MASK {
                        wh = mask_lanes(wh, o[h], e);
                    }
                    w[h] = _mm512_add_ps(w[h], wh);
                    x[h] = _mm512_fmadd_ps(wh, _mm512_fmadd_ps(ddx, o[h], dx), x[h]);
                    y[h] = _mm512_fmadd_ps(wh, _mm512_fmadd_ps(ddy, o[h], dy), y[h]);
                    ws[h] = wh;
                }
                if ATTR {
                    if let Some(at) = attr {
                        add_attrs::<NV>(e, at, &o, &ws, aacc);
                    }
                }
            }
            flush::<NV>(v0, &w, &x, &y, attr, aacc, acc);
        }
    }
}

f512! {
    /// Adds one group's f32 partial sums into the segment's f64 accumulators.
    unsafe fn flush<const NV: usize>(
        v0: usize,
        w: &[V; NV],
        x: &[V; NV],
        y: &[V; NV],
        attr: Option<Attr<'_>>,
        aacc: &[V],
        acc: &mut SegAcc,
    ) {
        let base = 16 * v0;
        add64::<NV>(&mut acc.w[base..], w);
        add64::<NV>(&mut acc.sx[base..], x);
        add64::<NV>(&mut acc.sy[base..], y);
        for kk in 0..attr.map_or(0, |a| a.k) {
            let mut a = [_mm512_setzero_ps(); NV];
            for (h, ah) in a.iter_mut().enumerate() {
                *ah = aacc.get(kk * NV + h).copied().unwrap_or(*ah);
            }
            add64::<NV>(&mut acc.attrs[kk * SEG + base..], &a);
        }
    }
}

f512! {
    /// The weights of local entry `e` (coefficient column `l` of `cb`) at the lanes of `o`
    /// (`oc = o - 31.5`), each coefficient broadcast once for the `NV` registers.
    unsafe fn local_w<const MASK: bool, const QUAD: bool, const NV: usize>(
        e: &Entry,
        cb: &CoefBlock,
        l: usize,
        o: &[V; NV],
        oc: &[V; NV],
    ) -> [V; NV] {
        let zero = _mm512_setzero_ps();
        let mut x = [zero; NV];
        if QUAD {
            let qa = _mm512_set1_ps(cb[QA][l]);
            let qb = _mm512_set1_ps(cb[QA + 1][l]);
            let qc = _mm512_set1_ps(cb[QA + 2][l]);
            for h in 0..NV {
                x[h] = _mm512_fmadd_ps(_mm512_fmadd_ps(qa, oc[h], qb), oc[h], qc);
            }
        } else {
            let (dea, ea) = (_mm512_set1_ps(e.dea), _mm512_set1_ps(e.ea));
            let (deb, eb) = (_mm512_set1_ps(e.deb), _mm512_set1_ps(e.eb));
            let (dv, v) = (_mm512_set1_ps(e.dv), _mm512_set1_ps(e.v));
            for h in 0..NV {
                let ee = _mm512_max_ps(_mm512_max_ps(_mm512_fmadd_ps(dea, o[h], ea), _mm512_fmadd_ps(deb, o[h], eb)), zero);
                let vh = _mm512_fmadd_ps(dv, o[h], v);
                x[h] = _mm512_fmadd_ps(vh, vh, _mm512_mul_ps(ee, ee));
            }
        }
        // x = a + dist - c; w = sum_i q_i x^i (Horner).
        let shift = _mm512_set1_ps(cb[0][l]);
        let top = _mm512_set1_ps(cb[DEG + 1][l]);
        let mut w = [top; NV];
        for xh in x.iter_mut() {
            *xh = _mm512_add_ps(_mm512_sqrt_ps(*xh), shift);
        }
        for row in cb[1..DEG + 1].iter().rev() {
            let q = _mm512_set1_ps(row[l]);
            for h in 0..NV {
                w[h] = _mm512_fmadd_ps(w[h], x[h], q);
            }
        }
        if MASK {
            for h in 0..NV {
                w[h] = mask_lanes(w[h], o[h], e);
            }
        }
        w
    }
}

f512! {
    /// Registers `v0 .. v0 + NV` of a segment for the local entries of `list` (`sp.quad` or
    /// `sp.local`).
    unsafe fn run_local<const MASK: bool, const ATTR: bool, const QUAD: bool, const NV: usize>(
        list: &[Entry],
        sp: &Split,
        v0: usize,
        attr: Option<Attr<'_>>,
        acc: &mut SegAcc,
        aacc: &mut [V],
    ) {
        let o = offsets::<NV>(v0);
        let mut oc = o;
        for h in 0..NV {
            oc[h] = _mm512_sub_ps(o[h], _mm512_set1_ps(31.5));
        }
        let zero = _mm512_setzero_ps();
        let idx = if QUAD { &sp.quad } else { &sp.local };
        for chunk in idx.chunks(GROUP) {
            let (mut w0, mut x0, mut y0) = ([zero; NV], [zero; NV], [zero; NV]);
            if ATTR {
                aacc.iter_mut().for_each(|v| *v = zero);
            }
            for &i in chunk {
                let i = i as usize;
                let (Some(e), Some(cb)) = (list.get(i), sp.coef.get(i / 8)) else {
                    continue;
                };
                let w = local_w::<MASK, QUAD, NV>(e, cb, i % 8, &o, &oc);
                let (ddx, dx) = (_mm512_set1_ps(e.ddx), _mm512_set1_ps(e.dx));
                let (ddy, dy) = (_mm512_set1_ps(e.ddy), _mm512_set1_ps(e.dy));
                for h in 0..NV {
                    w0[h] = _mm512_add_ps(w0[h], w[h]);
                    x0[h] = _mm512_fmadd_ps(w[h], _mm512_fmadd_ps(ddx, o[h], dx), x0[h]);
                    y0[h] = _mm512_fmadd_ps(w[h], _mm512_fmadd_ps(ddy, o[h], dy), y0[h]);
                }
                if ATTR {
                    if let Some(at) = attr {
                        add_attrs::<NV>(e, at, &o, &w, aacc);
                    }
                }
            }
            flush::<NV>(v0, &w0, &x0, &y0, attr, aacc, acc);
        }
    }
}

/// The four local-entry passes (quadratic and not, full and partial) on registers
/// `v0 .. v0 + NV`.
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn locals<const NV: usize>(
    full: &[Entry],
    sf: &Split,
    partial: &[Entry],
    sp: &Split,
    v0: usize,
    attr: Option<Attr<'_>>,
    acc: &mut SegAcc,
    aacc: &mut [V],
) {
    if attr.is_some() {
        run_local::<false, true, true, NV>(full, sf, v0, attr, acc, aacc);
        run_local::<false, true, false, NV>(full, sf, v0, attr, acc, aacc);
        run_local::<true, true, true, NV>(partial, sp, v0, attr, acc, aacc);
        run_local::<true, true, false, NV>(partial, sp, v0, attr, acc, aacc);
    } else {
        run_local::<false, false, true, NV>(full, sf, v0, attr, acc, aacc);
        run_local::<false, false, false, NV>(full, sf, v0, attr, acc, aacc);
        run_local::<true, false, true, NV>(partial, sp, v0, attr, acc, aacc);
        run_local::<true, false, false, NV>(partial, sp, v0, attr, acc, aacc);
    }
}

/// General b: local entries by polynomial, the others by table + rational (as the AVX2 path).
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,fma")]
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
    super::avx2::split(c.a, &t, full, &mut sf);
    super::avx2::split(c.a, &t, partial, &mut sp);
    const NV: usize = SEG / 16;
    let k = attr.map_or(0, |a| a.k);
    if blocks == ALL_BLOCKS {
        let mut aacc = vec![_mm512_setzero_ps(); NV * k];
        locals::<NV>(full, &sf, partial, &sp, 0, attr, acc, &mut aacc);
    } else {
        let mut aacc = vec![_mm512_setzero_ps(); k];
        for v in (0..NV).filter(|v| (blocks >> v) & 1 != 0) {
            locals::<1>(full, &sf, partial, &sp, v, attr, acc, &mut aacc);
        }
    }
    seg_mode::<5>(c, &sf.wide, &sp.wide, attr, acc, blocks);
    acc.split = [sf, sp];
}

/// The full and partial lists on registers `v0 .. v0 + NV`.
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,fma")]
unsafe fn both<const MODE: u8, const NV: usize>(
    c: Consts,
    full: &[Entry],
    partial: &[Entry],
    v0: usize,
    attr: Option<Attr<'_>>,
    acc: &mut SegAcc,
    aacc: &mut [V],
) {
    if attr.is_some() {
        run::<MODE, false, true, NV>(c, full, v0, attr, acc, aacc);
        run::<MODE, true, true, NV>(c, partial, v0, attr, acc, aacc);
    } else {
        run::<MODE, false, false, NV>(c, full, v0, attr, acc, aacc);
        run::<MODE, true, false, NV>(c, partial, v0, attr, acc, aacc);
    }
}

/// The whole segment in one pass when every block is wanted, else block by block.
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,fma")]
unsafe fn seg_mode<const MODE: u8>(
    c: Consts,
    full: &[Entry],
    partial: &[Entry],
    attr: Option<Attr<'_>>,
    acc: &mut SegAcc,
    blocks: u8,
) {
    const NV: usize = SEG / 16;
    let k = attr.map_or(0, |a| a.k);
    if blocks == ALL_BLOCKS {
        let mut aacc = vec![_mm512_setzero_ps(); NV * k];
        return both::<MODE, NV>(c, full, partial, 0, attr, acc, &mut aacc);
    }
    let mut aacc = vec![_mm512_setzero_ps(); k];
    for v in 0..NV {
        if (blocks >> v) & 1 != 0 {
            both::<MODE, 1>(c, full, partial, v, attr, acc, &mut aacc);
        }
    }
}

/// SAFETY: the CPU runs AVX-512 F/BW/VL/DQ, AVX2 and FMA (`Level::Avx512`).
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,fma")]
pub(super) unsafe fn segment(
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
