//! AVX2 fast paths of `warp` for the common layouts: float32 with one channel and uint8 RGB.
//! Eight pixels at a time: coordinates are deinterleaved, clamped / wrapped and split into
//! integer taps and fractions in vector registers, the 4 x 8 neighbours are gathered, and the
//! bilinear blend is two FMAs per row. The arithmetic is the scalar path's, so results agree
//! with it up to FMA contraction; a block with a non-finite coordinate, or whose taps touch the
//! last pixel (the uint8 gather reads 4 bytes), is left to the scalar code. An RGB and a
//! range image of one size can share the taps of each block (`row_u8_c3_f32_c1`).

use std::arch::x86_64::*;

/// Geometry shared by the blocks of one call.
#[derive(Clone, Copy)]
pub(super) struct Geom {
    pub h: usize,
    pub w: usize,
    pub wrap: bool,
    /// The CPU runs AVX-512 and the warp family's level is avx512: the RGB rows load
    /// neighbour pairs (`row_u8_c3_avx512`).
    pub avx512: bool,
}

/// Taps of 8 pixels: pixel indices of the four neighbours and the fractions.
struct Taps8 {
    i00: __m256i,
    i01: __m256i,
    i10: __m256i,
    i11: __m256i,
    tx: __m256,
    ty: __m256,
}

/// Returns None when a coordinate is not finite.
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn taps8(g: Geom, xy: &[f32; 16]) -> Option<Taps8> {
    let v0 = _mm256_loadu_ps(xy.as_ptr());
    let v1 = _mm256_loadu_ps(xy.as_ptr().add(8));
    // (x0 y0 x1 y1 | x2 y2 x3 y3), (x4 y4 x5 y5 | x6 y6 x7 y7) -> x0..x7, y0..y7
    let xs = _mm256_shuffle_ps::<0b10_00_10_00>(v0, v1);
    let ys = _mm256_shuffle_ps::<0b11_01_11_01>(v0, v1);
    let x = _mm256_castpd_ps(_mm256_permute4x64_pd::<0b11_01_10_00>(_mm256_castps_pd(xs)));
    let y = _mm256_castpd_ps(_mm256_permute4x64_pd::<0b11_01_10_00>(_mm256_castps_pd(ys)));
    let inf = _mm256_set1_ps(f32::INFINITY);
    let absmask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fff_ffff));
    let fin = _mm256_and_ps(
        _mm256_cmp_ps::<_CMP_LT_OQ>(_mm256_and_ps(x, absmask), inf),
        _mm256_cmp_ps::<_CMP_LT_OQ>(_mm256_and_ps(y, absmask), inf),
    );
    if _mm256_movemask_ps(fin) != 0xff {
        return None;
    }
    let zero = _mm256_setzero_ps();
    let one_i = _mm256_set1_epi32(1);
    let yc = _mm256_min_ps(_mm256_max_ps(y, zero), _mm256_set1_ps((g.h - 1) as f32));
    let y0 = _mm256_cvttps_epi32(yc);
    let ty = _mm256_sub_ps(yc, _mm256_cvtepi32_ps(y0));
    let y1 = _mm256_min_epi32(_mm256_add_epi32(y0, one_i), _mm256_set1_epi32((g.h - 1) as i32));
    let wi = _mm256_set1_epi32(g.w as i32);
    let (x0, x1, tx) = if g.wrap {
        let wf = _mm256_set1_ps(g.w as f32);
        let q = _mm256_div_ps(x, wf);
        let k = _mm256_round_ps::<{ _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC }>(q);
        let xm = _mm256_min_ps(_mm256_max_ps(_mm256_fnmadd_ps(k, wf, x), zero), wf);
        let x0 = _mm256_cvttps_epi32(xm);
        let tx = _mm256_sub_ps(xm, _mm256_cvtepi32_ps(x0));
        // x0 == W (rounding) -> 0; x1 = x0 + 1 wraps to 0.
        let x0 = _mm256_sub_epi32(
            x0,
            _mm256_and_si256(_mm256_cmpgt_epi32(x0, _mm256_sub_epi32(wi, one_i)), wi),
        );
        let x1 = _mm256_add_epi32(x0, one_i);
        let x1 = _mm256_sub_epi32(
            x1,
            _mm256_and_si256(_mm256_cmpgt_epi32(x1, _mm256_sub_epi32(wi, one_i)), wi),
        );
        (x0, x1, tx)
    } else {
        let xc = _mm256_min_ps(_mm256_max_ps(x, zero), _mm256_set1_ps((g.w - 1) as f32));
        let x0 = _mm256_cvttps_epi32(xc);
        let tx = _mm256_sub_ps(xc, _mm256_cvtepi32_ps(x0));
        let x1 = _mm256_min_epi32(_mm256_add_epi32(x0, one_i), _mm256_set1_epi32((g.w - 1) as i32));
        (x0, x1, tx)
    };
    let r0 = _mm256_mullo_epi32(y0, wi);
    let r1 = _mm256_mullo_epi32(y1, wi);
    Some(Taps8 {
        i00: _mm256_add_epi32(r0, x0),
        i01: _mm256_add_epi32(r0, x1),
        i10: _mm256_add_epi32(r1, x0),
        i11: _mm256_add_epi32(r1, x1),
        tx,
        ty,
    })
}

#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn blend(t: &Taps8, p00: __m256, p01: __m256, p10: __m256, p11: __m256) -> __m256 {
    let top = _mm256_fmadd_ps(t.tx, _mm256_sub_ps(p01, p00), p00);
    let bot = _mm256_fmadd_ps(t.tx, _mm256_sub_ps(p11, p10), p10);
    _mm256_fmadd_ps(t.ty, _mm256_sub_ps(bot, top), top)
}

/// Sample a float32 one-channel image at the 8 taps `t`.
/// SAFETY: AVX2 + FMA available; the taps come from [`taps8`] for this image's geometry.
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn sample_f32_c1(src: &[f32], t: &Taps8, out: &mut [f32; 8]) {
    let one = _mm256_set1_epi32(1);
    let adjacent = _mm256_and_si256(
        _mm256_cmpeq_epi32(_mm256_sub_epi32(t.i01, t.i00), one),
        _mm256_cmpeq_epi32(_mm256_sub_epi32(t.i11, t.i10), one),
    );
    if _mm256_movemask_epi8(adjacent) == -1 {
        // x1 = x0 + 1 on every lane: each row pair (p00, p01), (p10, p11) is one 8-byte
        // load, 16 loads instead of 32 (vgatherdps is slower on Zen 1). In range: x0 + 1
        // <= w - 1 on this row, so index + 1 < h w.
        let p = src.as_ptr();
        let mut i0 = [0i32; 8];
        let mut i1 = [0i32; 8];
        _mm256_storeu_si256(i0.as_mut_ptr() as *mut __m256i, t.i00);
        _mm256_storeu_si256(i1.as_mut_ptr() as *mut __m256i, t.i10);
        macro_rules! two {
            ($a:expr, $b:expr) => {
                _mm_castpd_ps(_mm_loadh_pd(
                    _mm_load_sd(p.add($a as usize) as *const f64),
                    p.add($b as usize) as *const f64,
                ))
            };
        }
        macro_rules! rows {
            ($i:expr) => {{
                // (pixels 0 1 | 4 5) and (2 3 | 6 7): the shuffles then give lanes in order.
                let a = _mm256_insertf128_ps::<1>(_mm256_castps128_ps256(two!($i[0], $i[1])), two!($i[4], $i[5]));
                let b = _mm256_insertf128_ps::<1>(_mm256_castps128_ps256(two!($i[2], $i[3])), two!($i[6], $i[7]));
                (
                    _mm256_shuffle_ps::<0b10_00_10_00>(a, b),
                    _mm256_shuffle_ps::<0b11_01_11_01>(a, b),
                )
            }};
        }
        let (p00, p01) = rows!(i0);
        let (p10, p11) = rows!(i1);
        _mm256_storeu_ps(out.as_mut_ptr(), blend(t, p00, p01, p10, p11));
        return;
    }
    // The right edge (clamped) or the seam (wrapped): scalar loads and a scalar blend (same
    // operations); the indices are in range by construction.
    let mut idx = [[0i32; 8]; 4];
    for (k, v) in [t.i00, t.i01, t.i10, t.i11].into_iter().enumerate() {
        _mm256_storeu_si256(idx[k].as_mut_ptr() as *mut __m256i, v);
    }
    let (mut tx, mut ty) = ([0f32; 8], [0f32; 8]);
    _mm256_storeu_ps(tx.as_mut_ptr(), t.tx);
    _mm256_storeu_ps(ty.as_mut_ptr(), t.ty);
    let at = |i: i32| src.get(i as usize).copied().unwrap_or(f32::NAN);
    for l in 0..8 {
        let (p00, p01, p10, p11) = (at(idx[0][l]), at(idx[1][l]), at(idx[2][l]), at(idx[3][l]));
        let top = tx[l].mul_add(p01 - p00, p00);
        let bot = tx[l].mul_add(p11 - p10, p10);
        out[l] = ty[l].mul_add(bot - top, top);
    }
}

/// Sample a uint8 RGB image at the 8 taps `t`; false (nothing written) when a tap is the last
/// pixel (the 4-byte gather at pixel i reads byte 3 i + 3).
/// SAFETY: AVX2 + FMA available; the taps come from [`taps8`] for this image's geometry.
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn sample_u8_c3(src: &[u8], g: Geom, t: &Taps8, out: &mut [u8; 24]) -> bool {
    let last = _mm256_set1_epi32((g.h * g.w - 1) as i32);
    let three = _mm256_set1_epi32(3);
    let byte = _mm256_set1_epi32(0xff);
    let half = _mm256_set1_ps(0.5);
    let edge = _mm256_or_si256(
        _mm256_or_si256(_mm256_cmpeq_epi32(t.i00, last), _mm256_cmpeq_epi32(t.i01, last)),
        _mm256_or_si256(_mm256_cmpeq_epi32(t.i10, last), _mm256_cmpeq_epi32(t.i11, last)),
    );
    if _mm256_movemask_epi8(edge) != 0 {
        return false;
    }
    let p = src.as_ptr() as *const i32;
    let g00 = _mm256_i32gather_epi32::<1>(p, _mm256_mullo_epi32(t.i00, three));
    let g01 = _mm256_i32gather_epi32::<1>(p, _mm256_mullo_epi32(t.i01, three));
    let g10 = _mm256_i32gather_epi32::<1>(p, _mm256_mullo_epi32(t.i10, three));
    let g11 = _mm256_i32gather_epi32::<1>(p, _mm256_mullo_epi32(t.i11, three));
    let mut packed = _mm256_setzero_si256();
    macro_rules! channel {
        ($sh:literal) => {{
            macro_rules! c {
                ($v:expr) => {
                    _mm256_cvtepi32_ps(_mm256_and_si256(_mm256_srli_epi32::<$sh>($v), byte))
                };
            }
            let s = blend(t, c!(g00), c!(g01), c!(g10), c!(g11));
            // Round half up, as the scalar path: trunc(v + 0.5) for v >= 0.
            let q = _mm256_cvttps_epi32(_mm256_add_ps(s, half));
            packed = _mm256_or_si256(packed, _mm256_slli_epi32::<$sh>(q));
        }};
    }
    channel!(0);
    channel!(8);
    channel!(16);
    store_rgb(packed, out);
    true
}

/// [`sample_u8_c3`] with AVX-512 loads: where every lane's right neighbours are the next pixels
/// (the common case), one 8-byte load per pixel and row holds both neighbours' RGB (bytes 0-2
/// and 3-5), as 8 quadwords ([`load_pairs`]); the channels are cut out of the 64-bit lanes and
/// converted with `vcvtqq2ps`. The values, and the blend on them, are those of
/// [`sample_u8_c3`], so the same bits; anything else (an edge, the seam, 8 bytes past the end)
/// goes to it. Measured faster than the four 4-byte gathers on a Zen 5 EPYC, where `vpgatherdd`
/// is most of the RGB warp's time (8-byte gathers were not faster: plain loads are).
/// SAFETY: AVX-512 F/BW/VL/DQ, AVX2 and FMA available; the taps come from [`taps8`].
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,fma")]
#[inline]
unsafe fn sample_u8_c3_pairs(src: &[u8], g: Geom, t: &Taps8, out: &mut [u8; 24]) -> bool {
    let one = _mm256_set1_epi32(1);
    let adjacent = _mm256_cmpeq_epi32_mask(_mm256_sub_epi32(t.i01, t.i00), one)
        & _mm256_cmpeq_epi32_mask(_mm256_sub_epi32(t.i11, t.i10), one);
    // 8 bytes from byte 3 i stay inside 3 h w bytes for i <= h w - 3, i.e. i + 1 < last
    let last = _mm256_set1_epi32((g.h * g.w - 1) as i32);
    let inside = _mm256_cmplt_epi32_mask(t.i11, last) & _mm256_cmplt_epi32_mask(t.i01, last);
    if adjacent & inside != 0xff {
        return sample_u8_c3(src, g, t, out);
    }
    let q0 = load_pairs(src, t.i00);
    let q1 = load_pairs(src, t.i10);
    let byte = _mm512_set1_epi64(0xff);
    let half = _mm256_set1_ps(0.5);
    let mut packed = _mm256_setzero_si256();
    macro_rules! channel {
        ($sh:literal, $sh1:literal) => {{
            macro_rules! c {
                ($v:expr, $s:literal) => {
                    _mm512_cvtepi64_ps(_mm512_and_si512(_mm512_srli_epi64::<$s>($v), byte))
                };
            }
            // the left neighbour's channel at bit $sh, the right one's 24 bits higher
            let s = blend(t, c!(q0, $sh), c!(q0, $sh1), c!(q1, $sh), c!(q1, $sh1));
            // Round half up, as the scalar path: trunc(v + 0.5) for v >= 0.
            let q = _mm256_cvttps_epi32(_mm256_add_ps(s, half));
            packed = _mm256_or_si256(packed, _mm256_slli_epi32::<$sh>(q));
        }};
    }
    channel!(0, 24);
    channel!(8, 32);
    channel!(16, 40);
    store_rgb(packed, out);
    true
}

/// The 8 bytes from byte `3 i` of `src` for the 8 pixel indices `i`, one 64-bit lane each.
/// SAFETY: AVX-512 F/DQ available; `3 i + 8 <= src.len()` on every lane.
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,fma")]
#[inline]
unsafe fn load_pairs(src: &[u8], i: __m256i) -> __m512i {
    let mut at = [0i32; 8];
    _mm256_storeu_si256(
        at.as_mut_ptr() as *mut __m256i,
        _mm256_mullo_epi32(i, _mm256_set1_epi32(3)),
    );
    let p = src.as_ptr();
    let mut q = [0i64; 8];
    for (qk, &o) in q.iter_mut().zip(at.iter()) {
        *qk = (p.add(o as usize) as *const i64).read_unaligned();
    }
    _mm512_loadu_si512(q.as_ptr() as *const __m512i)
}

/// The low three bytes of each of the 8 words of `packed`, in order, to `out`.
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn store_rgb(packed: __m256i, out: &mut [u8; 24]) {
    let mut words = [0u32; 8];
    _mm256_storeu_si256(words.as_mut_ptr() as *mut __m256i, packed);
    for (dst, wd) in out.chunks_exact_mut(3).zip(words.iter()) {
        dst.copy_from_slice(&wd.to_le_bytes()[..3]);
    }
}

/// One row, float32, one channel. Blocks with a non-finite coordinate are left for the
/// caller (`done` stays false).
/// SAFETY: AVX2 + FMA available; `src.len() == h * w < 2^31`.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn row_f32_c1(g: Geom, src: &[f32], f: &[f32], o: &mut [f32], done: &mut [bool]) {
    for ((xy, out), d) in f.chunks_exact(16).zip(o.chunks_exact_mut(8)).zip(done.iter_mut()) {
        let (Ok(xy), Ok(out)) = (<&[f32; 16]>::try_from(xy), <&mut [f32; 8]>::try_from(out)) else {
            continue;
        };
        let Some(t) = taps8(g, xy) else { continue };
        sample_f32_c1(src, &t, out);
        *d = true;
    }
}

/// The RGB sampler of a row: [`sample_u8_c3_pairs`] on the AVX-512 level, else [`sample_u8_c3`].
/// SAFETY: as the sampler chosen.
#[inline(always)]
unsafe fn sample_rgb<const PAIRS: bool>(src: &[u8], g: Geom, t: &Taps8, out: &mut [u8; 24]) -> bool {
    if PAIRS {
        sample_u8_c3_pairs(src, g, t, out)
    } else {
        sample_u8_c3(src, g, t, out)
    }
}

/// One row, uint8 RGB: the AVX2 rows, or with `g.avx512` the same rows compiled for AVX-512
/// with [`sample_u8_c3_pairs`] (the same bits).
/// SAFETY: AVX2 + FMA available (and AVX-512 F/BW/VL/DQ with `g.avx512`);
/// `src.len() == 3 * h * w < 2^31`.
pub(super) unsafe fn row_u8_c3(g: Geom, src: &[u8], f: &[f32], o: &mut [u8], done: &mut [bool]) {
    if g.avx512 {
        rgb_row_avx512(g, src, f, o, done)
    } else {
        rgb_row_avx2(g, src, f, o, done)
    }
}

#[target_feature(enable = "avx2,fma")]
unsafe fn rgb_row_avx2(g: Geom, src: &[u8], f: &[f32], o: &mut [u8], done: &mut [bool]) {
    rgb_row::<false>(g, src, f, o, done)
}

#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,fma")]
unsafe fn rgb_row_avx512(g: Geom, src: &[u8], f: &[f32], o: &mut [u8], done: &mut [bool]) {
    rgb_row::<true>(g, src, f, o, done)
}

#[inline(always)]
unsafe fn rgb_row<const PAIRS: bool>(g: Geom, src: &[u8], f: &[f32], o: &mut [u8], done: &mut [bool]) {
    for ((xy, out), d) in f.chunks_exact(16).zip(o.chunks_exact_mut(24)).zip(done.iter_mut()) {
        let (Ok(xy), Ok(out)) = (<&[f32; 16]>::try_from(xy), <&mut [u8; 24]>::try_from(out)) else {
            continue;
        };
        let Some(t) = taps8(g, xy) else { continue };
        *d = sample_rgb::<PAIRS>(src, g, &t, out);
    }
}

/// One row of a uint8 RGB image and a float32 one-channel image of the same size, with the
/// taps of each 8-pixel block computed once for both (the RGB sampler as in [`row_u8_c3`]).
/// SAFETY: AVX2 + FMA available (and AVX-512 F/BW/VL/DQ with `g.avx512`);
/// `rgb.len() == 3 * h * w`, `range.len() == h * w`, < 2^31.
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn row_u8_c3_f32_c1(
    g: Geom,
    rgb: &[u8],
    range: &[f32],
    f: &[f32],
    o8: &mut [u8],
    o32: &mut [f32],
    done8: &mut [bool],
    done32: &mut [bool],
) {
    if g.avx512 {
        pair_row_avx512(g, rgb, range, f, o8, o32, done8, done32)
    } else {
        pair_row_avx2(g, rgb, range, f, o8, o32, done8, done32)
    }
}

#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn pair_row_avx2(
    g: Geom,
    rgb: &[u8],
    range: &[f32],
    f: &[f32],
    o8: &mut [u8],
    o32: &mut [f32],
    done8: &mut [bool],
    done32: &mut [bool],
) {
    pair_row::<false>(g, rgb, range, f, o8, o32, done8, done32)
}

#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn pair_row_avx512(
    g: Geom,
    rgb: &[u8],
    range: &[f32],
    f: &[f32],
    o8: &mut [u8],
    o32: &mut [f32],
    done8: &mut [bool],
    done32: &mut [bool],
) {
    pair_row::<true>(g, rgb, range, f, o8, o32, done8, done32)
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn pair_row<const PAIRS: bool>(
    g: Geom,
    rgb: &[u8],
    range: &[f32],
    f: &[f32],
    o8: &mut [u8],
    o32: &mut [f32],
    done8: &mut [bool],
    done32: &mut [bool],
) {
    let blocks = f
        .chunks_exact(16)
        .zip(o8.chunks_exact_mut(24))
        .zip(o32.chunks_exact_mut(8));
    for (((xy, out8), out32), (d8, d32)) in blocks.zip(done8.iter_mut().zip(done32.iter_mut())) {
        let (Ok(xy), Ok(out8), Ok(out32)) = (
            <&[f32; 16]>::try_from(xy),
            <&mut [u8; 24]>::try_from(out8),
            <&mut [f32; 8]>::try_from(out32),
        ) else {
            continue;
        };
        let Some(t) = taps8(g, xy) else { continue };
        *d8 = sample_rgb::<PAIRS>(rgb, g, &t, out8);
        sample_f32_c1(range, &t, out32);
        *d32 = true;
    }
}
