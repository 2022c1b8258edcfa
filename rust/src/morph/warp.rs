//! Bilinear sampling of an image with a field (docs/spec/morph-2d.md section 6).
//!
//! x wraps modulo the source width with `wrap_x`, otherwise it is clamped to the edge; y is
//! always clamped. A sample whose four neighbours include a NaN is NaN (that falls out of the
//! arithmetic: `0 * NaN = NaN`). Integer images are interpolated in f32 and rounded to nearest
//! (half away from zero) on the way back. All channels share one field.

use super::checked_len;
use crate::error::{Error, Result};
use crate::simd::{self, Family, Level};
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};

mod sealed {
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for u8 {}
}

/// A channel type [`warp`] can sample: `f32` (range images, NaN = void) or `u8` (colour).
pub trait Sample: Copy + Send + Sync + sealed::Sealed + 'static {
    /// The value as f32.
    fn to_f32(self) -> f32;
    /// Back from the interpolated f32 (rounded and saturated for integers).
    fn from_f32(v: f32) -> Self;
    /// A vectorised row for this type and channel count, if there is one: fills the 8-pixel
    /// blocks it can and marks them in `done`.
    #[doc(hidden)]
    fn simd_row(_g: Geom, _src: &[Self], _ch: usize, _f: &[f32], _o: &mut [Self], _done: &mut [bool]) -> bool {
        false
    }
}

#[doc(hidden)]
#[derive(Clone, Copy, Debug)]
pub struct Geom {
    h: usize,
    w: usize,
    wrap: bool,
    level: Level,
}

/// The hand-written AVX2 rows run at `Level::Avx2` and at `Level::Avx512` (an AVX-512 CPU
/// runs AVX2; the generic rows compiled for AVX-512 were measured slower than them).
#[cfg(target_arch = "x86_64")]
fn simd_geom(g: Geom, len: usize) -> Option<super::warp_simd::Geom> {
    (len < i32::MAX as usize && g.level >= Level::Avx2).then_some(super::warp_simd::Geom {
        h: g.h,
        w: g.w,
        wrap: g.wrap,
        avx512: g.level == Level::Avx512,
    })
}

impl Sample for f32 {
    #[inline]
    fn to_f32(self) -> f32 {
        self
    }
    #[inline]
    fn from_f32(v: f32) -> Self {
        v
    }
    fn simd_row(g: Geom, src: &[f32], ch: usize, f: &[f32], o: &mut [f32], done: &mut [bool]) -> bool {
        #[cfg(target_arch = "x86_64")]
        if let (1, Some(sg)) = (ch, simd_geom(g, src.len())) {
            // SAFETY: features detected and buffer size < 2^31 checked by `simd_geom`.
            unsafe { super::warp_simd::row_f32_c1(sg, src, f, o, done) };
            return true;
        }
        false
    }
}

impl Sample for u8 {
    #[inline]
    fn to_f32(self) -> f32 {
        self as f32
    }
    #[inline]
    fn simd_row(g: Geom, src: &[u8], ch: usize, f: &[f32], o: &mut [u8], done: &mut [bool]) -> bool {
        #[cfg(target_arch = "x86_64")]
        if let (3, Some(sg)) = (ch, simd_geom(g, src.len())) {
            // SAFETY: features detected and buffer size < 2^31 checked by `simd_geom`.
            unsafe { super::warp_simd::row_u8_c3(sg, src, f, o, done) };
            return true;
        }
        false
    }
    #[inline]
    fn from_f32(v: f32) -> Self {
        // `as` saturates (and maps NaN to 0); +0.5 then truncation = round half up, v >= 0.
        (v + 0.5) as u8
    }
}

/// Rows per rayon task at most (see `field::ROWS_PER_TASK`: rayon's adaptive split alone leaves
/// quarter-image leaves on two threads, which a core that finishes first cannot share). A row
/// of a 1024-wide warp is a few microseconds; 16 rows stay well above the cost of a task.
const ROWS_PER_TASK: usize = 16;

/// Sample `src` (`(src_h, src_w, channels)` row-major) at the source coordinates of `field`
/// (`(out_h, out_w, 2)`, `(x, y)` per pixel) into `out` (`(out_h, out_w, channels)`).
///
/// Errors: empty or mismatched buffers, overflowing shapes, a non-finite field value (the
/// error names its pixel).
#[allow(clippy::too_many_arguments)]
pub fn warp<T: Sample>(
    src: &[T],
    src_h: usize,
    src_w: usize,
    channels: usize,
    field: &[f32],
    out_h: usize,
    out_w: usize,
    wrap_x: bool,
    out: &mut [T],
) -> Result<()> {
    check(src.len(), src_h, src_w, channels, field.len(), out_h, out_w, out.len())?;
    let img = Img {
        src,
        h: src_h,
        w: src_w,
        wrap: wrap_x,
        level: simd::level_for(Family::Warp),
    };
    let bad = AtomicBool::new(false);
    let rows = out
        .par_chunks_mut(out_w * channels)
        .zip(field.par_chunks(out_w * 2))
        .with_max_len(ROWS_PER_TASK);
    let blocks = out_w / 8;
    match channels {
        1 => rows.for_each_init(|| vec![false; blocks], |d, (o, f)| img.row_blocks::<1>(f, o, &bad, d)),
        3 => rows.for_each_init(|| vec![false; blocks], |d, (o, f)| img.row_blocks::<3>(f, o, &bad, d)),
        4 => rows.for_each(|(o, f)| img.row::<4>(f, o, &bad)),
        c => rows.for_each(|(o, f)| img.row_dyn(c, f, o, &bad)),
    }
    if bad.load(Ordering::Relaxed) {
        return Err(bad_field(field, out_w));
    }
    Ok(())
}

/// The buffer checks of [`warp`] (sizes, emptiness, overflow), naming the argument.
#[allow(clippy::too_many_arguments)]
fn check(
    src_len: usize,
    src_h: usize,
    src_w: usize,
    channels: usize,
    field_len: usize,
    out_h: usize,
    out_w: usize,
    out_len: usize,
) -> Result<()> {
    if src_h == 0 || src_w == 0 || channels == 0 {
        return Err(Error::invalid(
            "image",
            format!("must be non-empty, got ({src_h}, {src_w}, {channels})"),
        ));
    }
    if out_h == 0 || out_w == 0 {
        return Err(Error::invalid(
            "field",
            format!("must be non-empty, got ({out_h}, {out_w}, 2)"),
        ));
    }
    let n_src = checked_len("image", &[src_h, src_w, channels])?;
    if src_len != n_src {
        return Err(Error::invalid(
            "image",
            format!("has {} values, ({src_h}, {src_w}, {channels}) needs {n_src}", src_len),
        ));
    }
    let n_field = checked_len("field", &[out_h, out_w, 2])?;
    if field_len != n_field {
        return Err(Error::invalid(
            "field",
            format!("has {} values, ({out_h}, {out_w}, 2) needs {n_field}", field_len),
        ));
    }
    let n_out = checked_len("out", &[out_h, out_w, channels])?;
    if out_len != n_out {
        return Err(Error::invalid("out", format!("has {} values, needs {n_out}", out_len)));
    }
    Ok(())
}

/// The error for a non-finite field value (the first one, by pixel).
fn bad_field(field: &[f32], out_w: usize) -> Error {
    let pos = field.iter().position(|v| !v.is_finite()).unwrap_or(0) / 2;
    Error::invalid(
        "field",
        format!(
            "non-finite source coordinate at pixel (row {}, col {})",
            pos / out_w,
            pos % out_w
        ),
    )
}

/// Warp a uint8 image and a float32 image of the same size with one field, computing each
/// pixel's taps once for both (arguments as [`warp`], the second image's after the first's).
/// Bit-identical to two [`warp`] calls. For uint8 RGB + one float32 channel (a scan's texture
/// and range) this is one fused vectorised loop; other layouts run the two warps in turn.
#[allow(clippy::too_many_arguments)]
pub fn warp_pair(
    rgb: &[u8],
    channels: usize,
    out8: &mut [u8],
    range: &[f32],
    channels2: usize,
    out32: &mut [f32],
    src_h: usize,
    src_w: usize,
    field: &[f32],
    out_h: usize,
    out_w: usize,
    wrap_x: bool,
) -> Result<()> {
    #[cfg(target_arch = "x86_64")]
    {
        let level = simd::level_for(Family::Warp);
        let g = Geom {
            h: src_h,
            w: src_w,
            wrap: wrap_x,
            level,
        };
        if let (3, 1, Some(sg)) = (channels, channels2, simd_geom(g, rgb.len())) {
            check(rgb.len(), src_h, src_w, 3, field.len(), out_h, out_w, out8.len())?;
            check(range.len(), src_h, src_w, 1, field.len(), out_h, out_w, out32.len())?;
            let i8 = Img {
                src: rgb,
                h: src_h,
                w: src_w,
                wrap: wrap_x,
                level,
            };
            let i32_ = Img {
                src: range,
                h: src_h,
                w: src_w,
                wrap: wrap_x,
                level,
            };
            let bad = AtomicBool::new(false);
            let blocks = out_w / 8;
            out8.par_chunks_mut(out_w * 3)
                .zip(out32.par_chunks_mut(out_w))
                .zip(field.par_chunks(out_w * 2))
                .with_max_len(ROWS_PER_TASK)
                .for_each_init(
                    || (vec![false; blocks], vec![false; blocks]),
                    |(d8, d32), ((o8, o32), f)| {
                        d8.iter_mut().chain(d32.iter_mut()).for_each(|d| *d = false);
                        // SAFETY: features detected and buffer sizes < 2^31 (`simd_geom`),
                        // sizes checked above.
                        unsafe { super::warp_simd::row_u8_c3_f32_c1(sg, rgb, range, f, o8, o32, d8, d32) };
                        i8.finish_row::<3>(f, o8, &bad, d8);
                        i32_.finish_row::<1>(f, o32, &bad, d32);
                    },
                );
            if bad.load(Ordering::Relaxed) {
                return Err(bad_field(field, out_w));
            }
            return Ok(());
        }
    }
    warp(rgb, src_h, src_w, channels, field, out_h, out_w, wrap_x, out8)?;
    warp(range, src_h, src_w, channels2, field, out_h, out_w, wrap_x, out32)
}

struct Img<'a, T> {
    src: &'a [T],
    h: usize,
    w: usize,
    wrap: bool,
    /// The path (`crate::simd`), read once per call on the calling thread.
    level: Level,
}

/// The four neighbour pixel indices and the fractional weights of one sample.
struct Taps {
    i00: usize,
    i01: usize,
    i10: usize,
    i11: usize,
    tx: f32,
    ty: f32,
}

impl<T: Sample> Img<'_, T> {
    #[inline(always)]
    fn taps(&self, fx: f32, fy: f32) -> Taps {
        // Clamped coordinates are >= 0, so truncation is floor (no libm call on plain x86_64).
        let yc = fy.clamp(0.0, (self.h - 1) as f32);
        let y0 = yc as usize;
        let ty = yc - y0 as f32;
        let y1 = (y0 + 1).min(self.h - 1);
        let (x0, x1, tx) = if self.wrap {
            let wf = self.w as f32;
            let q = fx / wf;
            let qt = q as i64 as f32; // |q| is clamped by the saturating cast; fine for finite fx
            let k = if qt > q { qt - 1.0 } else { qt };
            let xm = (fx - k * wf).clamp(0.0, wf);
            let x0 = xm as usize;
            let tx = xm - x0 as f32;
            let x0 = x0 % self.w;
            (x0, (x0 + 1) % self.w, tx)
        } else {
            let xc = fx.clamp(0.0, (self.w - 1) as f32);
            let x0 = xc as usize;
            (x0, (x0 + 1).min(self.w - 1), xc - x0 as f32)
        };
        Taps {
            i00: y0 * self.w + x0,
            i01: y0 * self.w + x1,
            i10: y1 * self.w + x0,
            i11: y1 * self.w + x1,
            tx,
            ty,
        }
    }

    /// The four neighbours of one sample as `C`-channel pixels (None never happens: the
    /// indices are clamped or wrapped into the image).
    #[inline(always)]
    fn quad<const C: usize>(&self, t: &Taps) -> Option<[&[T; C]; 4]> {
        let at = |i: usize| -> Option<&[T; C]> { self.src.get(i * C..i * C + C)?.try_into().ok() };
        Some([at(t.i00)?, at(t.i01)?, at(t.i10)?, at(t.i11)?])
    }

    /// A row through the type's vectorised path where it applies, the rest scalar.
    fn row_blocks<const C: usize>(&self, f: &[f32], o: &mut [T], bad: &AtomicBool, done: &mut [bool]) {
        done.iter_mut().for_each(|d| *d = false);
        let g = Geom {
            h: self.h,
            w: self.w,
            wrap: self.wrap,
            level: self.level,
        };
        if !T::simd_row(g, self.src, C, f, o, done) {
            return self.row::<C>(f, o, bad);
        }
        self.finish_row::<C>(f, o, bad, done);
    }

    /// The blocks a vectorised row left (`done[b]` false) and the tail, scalar.
    fn finish_row<const C: usize>(&self, f: &[f32], o: &mut [T], bad: &AtomicBool, done: &[bool]) {
        for (b, _) in done.iter().enumerate().filter(|(_, d)| !**d) {
            if let (Some(fb), Some(ob)) = (f.get(16 * b..16 * b + 16), o.get_mut(8 * C * b..8 * C * (b + 1))) {
                self.row::<C>(fb, ob, bad);
            }
        }
        let n = done.len() * 8;
        if let (Some(ft), Some(ot)) = (f.get(2 * n..), o.get_mut(C * n..)) {
            self.row::<C>(ft, ot, bad);
        }
    }

    fn row<const C: usize>(&self, f: &[f32], o: &mut [T], bad: &AtomicBool) {
        // `simd::level_for` never returns a level the CPU lacks.
        #[cfg(target_arch = "x86_64")]
        match self.level {
            // SAFETY: Level::Avx512 implies AVX-512 F/BW/VL/DQ + AVX2 + FMA were detected.
            Level::Avx512 => return unsafe { self.row_avx512::<C>(f, o, bad) },
            // SAFETY: Level::Avx2 implies AVX2 + FMA were detected.
            Level::Avx2 => return unsafe { self.row_avx2::<C>(f, o, bad) },
            Level::Portable => {}
        }
        self.row_generic::<C>(f, o, bad)
    }

    /// The same code compiled for AVX2 + FMA (rounding and min/max become single instructions;
    /// the same bits).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn row_avx2<const C: usize>(&self, f: &[f32], o: &mut [T], bad: &AtomicBool) {
        self.row_generic::<C>(f, o, bad)
    }

    /// The same code compiled for AVX-512 (the same bits).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,fma")]
    unsafe fn row_avx512<const C: usize>(&self, f: &[f32], o: &mut [T], bad: &AtomicBool) {
        self.row_generic::<C>(f, o, bad)
    }

    #[inline(always)]
    fn row_generic<const C: usize>(&self, f: &[f32], o: &mut [T], bad: &AtomicBool) {
        for (xy, px) in f.chunks_exact(2).zip(o.chunks_exact_mut(C)) {
            if !(xy[0].is_finite() && xy[1].is_finite()) {
                bad.store(true, Ordering::Relaxed);
                continue;
            }
            let t = self.taps(xy[0], xy[1]);
            let Some([a, b, c, d]) = self.quad::<C>(&t) else {
                continue;
            };
            for ch in 0..C {
                let (p00, p01, p10, p11) = (a[ch].to_f32(), b[ch].to_f32(), c[ch].to_f32(), d[ch].to_f32());
                // A NaN neighbour poisons the sample even at weight 0: `t * (NaN - p) = NaN`.
                let top = p00 + t.tx * (p01 - p00);
                let bot = p10 + t.tx * (p11 - p10);
                px[ch] = T::from_f32(top + t.ty * (bot - top));
            }
        }
    }

    #[inline]
    fn px(&self, i: usize, c: usize, ch: usize) -> f32 {
        self.src.get(i * ch + c).map_or(f32::NAN, |v| v.to_f32())
    }

    #[inline]
    fn sample(&self, t: &Taps, c: usize, ch: usize) -> f32 {
        let top = self.px(t.i00, c, ch) + t.tx * (self.px(t.i01, c, ch) - self.px(t.i00, c, ch));
        let bot = self.px(t.i10, c, ch) + t.tx * (self.px(t.i11, c, ch) - self.px(t.i10, c, ch));
        top + t.ty * (bot - top)
    }

    fn row_dyn(&self, ch: usize, f: &[f32], o: &mut [T], bad: &AtomicBool) {
        for (xy, px) in f.chunks_exact(2).zip(o.chunks_exact_mut(ch)) {
            if !(xy[0].is_finite() && xy[1].is_finite()) {
                bad.store(true, Ordering::Relaxed);
                continue;
            }
            let t = self.taps(xy[0], xy[1]);
            for (c, dst) in px.iter_mut().enumerate() {
                *dst = T::from_f32(self.sample(&t, c, ch));
            }
        }
    }
}
