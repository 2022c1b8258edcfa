//! The 3-D synthesis' default correction, a thin-plate spline in 3-D (kernel `r^2 log r`, linear
//! polynomial part) fitted in Python (`faceexpr.synthesis.surface._tps_fit`, a small dense
//! system), evaluated here at the many samples of the support.

use crate::error::{Error, Result};
use crate::simd::{self, Family, Level};
use rayon::prelude::*;

/// Points per block: each centre is applied to a whole block before the next (structure of
/// arrays, a branch-free inner loop, so it vectorises); each point sums its centres in index
/// order, so the result is the same for any number of threads.
const BLOCK: usize = 64;

/// `r^2 log r` from the squared distance, clipped at 1e-30 as the Python fit does, in f32: the
/// kernel values are rounded to f32 (relative error about 1e-7, so about 1e-6 mm on a correction
/// whose terms sum to tens of mm; twice the SIMD lanes of f64, and an animation keeps them at
/// half the memory). The sums over the centres are taken in f64.
#[inline(always)]
fn kernel(r2: f32) -> f32 {
    let r2 = r2.max(1e-30);
    0.5 * r2 * ln_normal(r2)
}

/// Natural log of a positive, normal, finite `x`, branch-free so that a loop of them vectorises
/// (libm's `logf` is a call per value): fdlibm's `e_logf.c` reduction and polynomial (error
/// below 1 ulp of f32), the exponent turned into a float through i32.
#[inline(always)]
#[allow(clippy::excessive_precision)] // fdlibm's constants, digit for digit
fn ln_normal(x: f32) -> f32 {
    const LG: [f32; 4] = [6.6666662693e-01, 3.9999941289e-01, 2.8498786688e-01, 2.4279078841e-01];
    const LN2_HI: f32 = 6.9313812256e-01;
    const LN2_LO: f32 = 9.0580006145e-06;
    let bits = x.to_bits();
    let biased = (bits >> 23) as i32 as f32;
    let m = f32::from_bits((bits & 0x007F_FFFF) | 0x3F80_0000);
    // m in [sqrt(1/2), sqrt(2)) keeps |f| small
    let big = m > std::f32::consts::SQRT_2;
    let m = if big { m * 0.5 } else { m };
    let k = biased - 127.0 + if big { 1.0 } else { 0.0 };
    let f = m - 1.0;
    let s = f / (2.0 + f);
    let z = s * s;
    let w = z * z;
    let t1 = w * (LG[1] + w * LG[3]);
    let t2 = z * (LG[0] + w * LG[2]);
    let r = t2 + t1;
    let hfsq = 0.5 * f * f;
    k * LN2_HI - ((hfsq - (s * (hfsq + r) + k * LN2_LO)) - f)
}

/// The kernel values of one block: `r2` (f64 squared distances, `n` of them) rounded to f32 and
/// mapped through [`kernel`] into `phi`. Two loops: the rounding runs at f64's lanes, the kernel
/// (most of the work) at f32's, twice as many (one loop of both would run at f64's width).
#[inline(always)]
fn kernel_values(r2: &[f64], phi: &mut [f32]) {
    for (p, &d) in phi.iter_mut().zip(r2) {
        *p = d as f32;
    }
    for p in phi.iter_mut() {
        *p = kernel(*p);
    }
}

/// Evaluate `sum_k phi(|X - c_k|) coef[k, :] + poly[0, :] + ((X - shift) / scale) poly[1..4, :]`
/// at 3-D `points` (`M * 3`, f32) into `out` (`M * 3`, f64). `centres` and `coef` are `n * 3`,
/// `poly` `4 * 3`; distances are taken about `shift` (the centres' mean), in float64.
pub fn tps_eval_into(
    centres: &[f64],
    coef: &[f64],
    poly: &[f64],
    shift: [f64; 3],
    scale: f64,
    points: &[f32],
    out: &mut [f64],
) -> Result<()> {
    check_fit(centres, coef, poly, shift, scale)?;
    check_points(points, out)?;
    let c = about(centres, shift);
    let fit = Fit {
        centres: &c,
        coef,
        poly,
        shift,
        scale,
    };
    let level = simd::level_for(Family::Rbf3d);
    out.par_chunks_mut(3 * BLOCK)
        .zip(points.par_chunks(3 * BLOCK))
        .for_each(|(o, pts)| eval_block_at(level, &fit, pts, o));
    Ok(())
}

/// Number of values of the kernel of `n_points` points and `n_centres` centres
/// ([`tps_kernel_into`]): whole blocks of [`BLOCK`] points, per centre.
pub fn tps_kernel_len(n_points: usize, n_centres: usize) -> usize {
    n_points.div_ceil(BLOCK) * n_centres * BLOCK
}

/// The kernel values `phi(|X - c_k|)` of [`tps_eval_into`] for fixed `points` (`M * 3`) and
/// `centres` (`n * 3`, distances about `shift`) into `kernel` ([`tps_kernel_len`] values: per
/// block of [`BLOCK`] points, per centre, the block's values, zero past the last point). Computed
/// once, it turns each further spline on the same points (an animation's frames) into
/// multiply-adds: [`tps_eval_kernel_into`].
pub fn tps_kernel_into(centres: &[f64], shift: [f64; 3], points: &[f32], kernel: &mut [f32]) -> Result<()> {
    if centres.is_empty() || !centres.len().is_multiple_of(3) {
        return Err(Error::invalid("centres", "need n >= 1 centres (n, 3)"));
    }
    if centres.iter().chain(shift.iter()).any(|v| !v.is_finite()) {
        return Err(Error::invalid("centres", "centres and shift must be finite"));
    }
    check_point_values(points)?;
    let n = centres.len() / 3;
    check_kernel_len(kernel.len(), points.len() / 3, n)?;
    let c = about(centres, shift);
    let level = simd::level_for(Family::Rbf3d);
    kernel
        .par_chunks_mut(n * BLOCK)
        .zip(points.par_chunks(3 * BLOCK))
        .for_each(|(k, pts)| kernel_block_at(level, &c, shift, pts, k));
    Ok(())
}

/// [`tps_eval_into`] with the kernel of [`tps_kernel_into`] (the same `points`, and the centres
/// and shift it was made from): the same operations in the same order, so the same bits.
pub fn tps_eval_kernel_into(
    kernel: &[f32],
    coef: &[f64],
    poly: &[f64],
    shift: [f64; 3],
    scale: f64,
    points: &[f32],
    out: &mut [f64],
) -> Result<()> {
    // the kernel holds the centres' values: only the spline's own parts are checked here
    check_spline(coef, poly, shift, scale)?;
    check_points(points, out)?;
    let n = coef.len() / 3;
    check_kernel_len(kernel.len(), points.len() / 3, n)?;
    out.par_chunks_mut(3 * BLOCK)
        .zip(points.par_chunks(3 * BLOCK))
        .zip(kernel.par_chunks(n * BLOCK))
        .for_each(|((o, pts), k)| {
            let (x, m) = shifted(pts, shift);
            let mut acc = [[0.0f64; BLOCK]; 3];
            for (phi, wk) in k.chunks_exact(BLOCK).zip(coef.chunks_exact(3)) {
                accumulate(&mut acc, &phi[..m], wk);
            }
            finish(&x, &acc, m, poly, scale, o);
        });
    Ok(())
}

/// [`tps_eval_kernel_into`] for several splines on the same centres (the frames of an
/// animation): spline `f`'s coefficients `coefs[f * n * 3..][..n * 3]` and linear part
/// `polys[f * 12..][..12]`, its values at the points into `out[f * M * 3..][..M * 3]`; each
/// frame's values are exactly those of [`tps_eval_kernel_into`] with its own spline, but the
/// kernel is read once for all of them.
#[allow(clippy::too_many_arguments)]
pub fn tps_eval_kernel_frames_into(
    kernel: &[f32],
    coefs: &[f64],
    polys: &[f64],
    shift: [f64; 3],
    scale: f64,
    points: &[f32],
    n_frames: usize,
    out: &mut [f64],
) -> Result<()> {
    if n_frames == 0 || !coefs.len().is_multiple_of(n_frames) || polys.len() != 12 * n_frames {
        return Err(Error::invalid(
            "coef",
            format!(
                "{} coefficient and {} linear-part values for {n_frames} frames (need F * n * 3 and F * 12, F >= 1)",
                coefs.len(),
                polys.len()
            ),
        ));
    }
    let nc = coefs.len() / n_frames;
    for f in 0..n_frames {
        check_spline(&coefs[f * nc..(f + 1) * nc], &polys[f * 12..(f + 1) * 12], shift, scale)?;
    }
    let m = points.len() / 3;
    if !points.len().is_multiple_of(3) || out.len() != n_frames * m * 3 {
        return Err(Error::invalid(
            "out",
            format!(
                "{} point values and {} outputs (need M * 3 and F * M * 3)",
                points.len(),
                out.len()
            ),
        ));
    }
    check_point_values(points)?;
    let n = nc / 3;
    check_kernel_len(kernel.len(), m, n)?;
    let by_block: Vec<Vec<f64>> = points
        .par_chunks(3 * BLOCK)
        .zip(kernel.par_chunks(n * BLOCK))
        .map(|(pts, k)| {
            let (x, bm) = shifted(pts, shift);
            let mut acc = vec![[[0.0f64; BLOCK]; 3]; n_frames];
            // centre by centre, every frame: each frame's sum in the one-spline order
            for (c, phi) in k.chunks_exact(BLOCK).enumerate() {
                for (f, a) in acc.iter_mut().enumerate() {
                    accumulate(a, &phi[..bm], &coefs[f * nc + c * 3..f * nc + c * 3 + 3]);
                }
            }
            let mut o = vec![0.0f64; n_frames * bm * 3];
            for (f, (a, of)) in acc.iter().zip(o.chunks_exact_mut(bm * 3)).enumerate() {
                finish(&x, a, bm, &polys[f * 12..(f + 1) * 12], scale, of);
            }
            o
        })
        .collect();
    super::scatter_frames(&by_block, n_frames, m * 3, out);
    Ok(())
}

fn check_fit(centres: &[f64], coef: &[f64], poly: &[f64], shift: [f64; 3], scale: f64) -> Result<()> {
    if centres.is_empty() || !centres.len().is_multiple_of(3) || coef.len() != centres.len() {
        return Err(Error::invalid(
            "coef",
            "need n >= 1 centres (n, 3) and coefficients (n, 3)",
        ));
    }
    if centres.iter().any(|v| !v.is_finite()) {
        return Err(Error::invalid(
            "centres",
            "centres, coefficients and shift must be finite",
        ));
    }
    check_spline(coef, poly, shift, scale)
}

/// The parts of a fitted spline other than its centres: coefficients `(n, 3)`, `n >= 1`, the
/// linear part `(4, 3)`, a positive scale, all finite.
fn check_spline(coef: &[f64], poly: &[f64], shift: [f64; 3], scale: f64) -> Result<()> {
    if coef.is_empty() || !coef.len().is_multiple_of(3) {
        return Err(Error::invalid("coef", "need coefficients (n, 3), n >= 1"));
    }
    if poly.len() != 12 {
        return Err(Error::invalid("poly", "must be (4, 3)"));
    }
    if !(scale.is_finite() && scale > 0.0) {
        return Err(Error::invalid("scale", "must be finite and > 0"));
    }
    if coef.iter().chain(poly).chain(shift.iter()).any(|v| !v.is_finite()) {
        return Err(Error::invalid(
            "centres",
            "centres, coefficients and shift must be finite",
        ));
    }
    Ok(())
}

/// A kept kernel's length against the `m` points and `n` centres it is used with.
fn check_kernel_len(len: usize, m: usize, n: usize) -> Result<()> {
    let want = tps_kernel_len(m, n);
    if len != want {
        return Err(Error::invalid(
            "kernel",
            format!("has {len} values, {m} points and {n} centres need {want}"),
        ));
    }
    Ok(())
}

fn check_points(points: &[f32], out: &[f64]) -> Result<()> {
    if !points.len().is_multiple_of(3) || out.len() != points.len() {
        return Err(Error::invalid("out", "points (M, 3) and out (M, 3)"));
    }
    check_point_values(points)
}

fn check_point_values(points: &[f32]) -> Result<()> {
    if !points.len().is_multiple_of(3) {
        return Err(Error::invalid("points", "must be (M, 3)"));
    }
    if let Some(k) = points.iter().position(|v| !v.is_finite()) {
        return Err(Error::invalid("points", format!("point {} is not finite", k / 3)));
    }
    Ok(())
}

/// Centres (`n * 3`) about `shift`.
fn about(centres: &[f64], shift: [f64; 3]) -> Vec<f64> {
    centres
        .chunks_exact(3)
        .flat_map(|c| [c[0] - shift[0], c[1] - shift[1], c[2] - shift[2]])
        .collect()
}

/// One block of points (at most [`BLOCK`]) about `shift`, structure of arrays, and its length.
#[inline(always)]
fn shifted(pts: &[f32], shift: [f64; 3]) -> ([[f64; BLOCK]; 3], usize) {
    let mut x = [[0.0f64; BLOCK]; 3];
    for (k, p) in pts.chunks_exact(3).enumerate() {
        for a in 0..3 {
            x[a][k] = p[a] as f64 - shift[a];
        }
    }
    (x, pts.len() / 3)
}

/// The kernel sums `acc` plus the linear part, into `o` (`3 * n`).
#[inline(always)]
fn finish(x: &[[f64; BLOCK]; 3], acc: &[[f64; BLOCK]; 3], n: usize, poly: &[f64], scale: f64, o: &mut [f64]) {
    for k in 0..n {
        for j in 0..3 {
            let lin = poly[3 + j] * x[0][k] + poly[6 + j] * x[1][k] + poly[9 + j] * x[2][k];
            o[k * 3 + j] = acc[j][k] + poly[j] + lin / scale;
        }
    }
}

/// One block's kernel values (`n_centres * BLOCK`), the same distances as [`eval_block`].
#[inline(always)]
fn kernel_block(centres: &[f64], shift: [f64; 3], pts: &[f32], out: &mut [f32]) {
    let (x, n) = shifted(pts, shift);
    let mut r2 = [0.0f64; BLOCK];
    for (ck, row) in centres.chunks_exact(3).zip(out.chunks_exact_mut(BLOCK)) {
        squared_distances(&x, n, ck, &mut r2);
        kernel_values(&r2[..n], &mut row[..n]);
    }
}

/// Squared distances (f64) of the block's first `n` points to centre `ck`.
#[inline(always)]
fn squared_distances(x: &[[f64; BLOCK]; 3], n: usize, ck: &[f64], r2: &mut [f64; BLOCK]) {
    let (xs, ys, zs) = (&x[0][..n], &x[1][..n], &x[2][..n]);
    for k in 0..n {
        r2[k] = (xs[k] - ck[0]).powi(2) + (ys[k] - ck[1]).powi(2) + (zs[k] - ck[2]).powi(2);
    }
}

/// `acc[a][k] += phi[k] * w[a]` in f64, the one accumulation both evaluations use.
#[inline(always)]
fn accumulate(acc: &mut [[f64; BLOCK]; 3], phi: &[f32], w: &[f64]) {
    for a in 0..3 {
        for (v, &p) in acc[a][..phi.len()].iter_mut().zip(phi) {
            *v += p as f64 * w[a];
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn kernel_block_avx2(centres: &[f64], shift: [f64; 3], pts: &[f32], out: &mut [f32]) {
    kernel_block(centres, shift, pts, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,fma")]
unsafe fn kernel_block_avx512(centres: &[f64], shift: [f64; 3], pts: &[f32], out: &mut [f32]) {
    kernel_block(centres, shift, pts, out)
}

fn kernel_block_at(level: Level, centres: &[f64], shift: [f64; 3], pts: &[f32], out: &mut [f32]) {
    // `simd::level_for` never returns a level the CPU lacks.
    #[cfg(target_arch = "x86_64")]
    match level {
        // SAFETY: Level::Avx512 implies AVX-512 F/BW/VL/DQ + AVX2 + FMA were detected.
        Level::Avx512 => return unsafe { kernel_block_avx512(centres, shift, pts, out) },
        // SAFETY: Level::Avx2 implies AVX2 + FMA were detected.
        Level::Avx2 => return unsafe { kernel_block_avx2(centres, shift, pts, out) },
        Level::Portable => {}
    }
    let _ = level;
    kernel_block(centres, shift, pts, out)
}

/// A fitted spline: centres about `shift`, their coefficients, the linear part.
struct Fit<'a> {
    centres: &'a [f64],
    coef: &'a [f64],
    poly: &'a [f64],
    shift: [f64; 3],
    scale: f64,
}

// The SIMD variants (`crate::simd`, family `rbf3d`): the same body compiled under other target
// features, the same operations (no FMA contraction), so the same bits on every path.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn eval_block_avx2(fit: &Fit<'_>, pts: &[f32], o: &mut [f64]) {
    eval_block(fit, pts, o)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,fma")]
unsafe fn eval_block_avx512(fit: &Fit<'_>, pts: &[f32], o: &mut [f64]) {
    eval_block(fit, pts, o)
}

fn eval_block_at(level: Level, fit: &Fit<'_>, pts: &[f32], o: &mut [f64]) {
    // `simd::level_for` never returns a level the CPU lacks.
    #[cfg(target_arch = "x86_64")]
    match level {
        // SAFETY: Level::Avx512 implies AVX-512 F/BW/VL/DQ + AVX2 + FMA were detected.
        Level::Avx512 => return unsafe { eval_block_avx512(fit, pts, o) },
        // SAFETY: Level::Avx2 implies AVX2 + FMA were detected.
        Level::Avx2 => return unsafe { eval_block_avx2(fit, pts, o) },
        Level::Portable => {}
    }
    let _ = level;
    eval_block(fit, pts, o)
}

/// One block (at most [`BLOCK`] points): centres outer, points inner.
#[inline(always)]
fn eval_block(fit: &Fit<'_>, pts: &[f32], o: &mut [f64]) {
    let (x, n) = shifted(pts, fit.shift);
    let mut acc = [[0.0f64; BLOCK]; 3];
    let (mut r2, mut phi) = ([0.0f64; BLOCK], [0.0f32; BLOCK]);
    for (ck, wk) in fit.centres.chunks_exact(3).zip(fit.coef.chunks_exact(3)) {
        squared_distances(&x, n, ck, &mut r2);
        kernel_values(&r2[..n], &mut phi[..n]);
        accumulate(&mut acc, &phi[..n], wk);
    }
    finish(&x, &acc, n, fit.poly, fit.scale, o);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_branch_free_log_is_within_one_ulp_of_libm() {
        let mut x = 1e-30f32;
        let mut worst = 0.0f64;
        while x < 1e30 {
            for v in [x, x * 1.000_001, x * std::f32::consts::SQRT_2, x * 1.9999] {
                let (got, want) = (ln_normal(v) as f64, (v as f64).ln());
                let ulp = (f32::from_bits((want as f32).abs().to_bits() + 1) - (want as f32).abs()) as f64;
                worst = worst.max((got - want).abs() / ulp.max(f32::MIN_POSITIVE as f64));
            }
            x *= 1.37;
        }
        // fdlibm's logf: below 1 ulp of f32 (measured against the f64 log of the same input)
        assert!(worst <= 1.0, "{worst} ulp");
        assert_eq!(ln_normal(1.0), 0.0);
    }

    #[test]
    fn every_simd_path_gives_the_same_bits() {
        let c: Vec<f64> = (0..3 * 37).map(|k| ((k * 53) % 97) as f64 * 1.3 - 60.0).collect();
        let w: Vec<f64> = (0..3 * 37).map(|k| ((k * 29) % 31) as f64 * 0.01 - 0.15).collect();
        let poly = [0.5, -0.2, 0.1, 1.0, 0.3, 0.0, 0.0, -0.4, 0.2, 0.1, 0.0, 0.7];
        let pts: Vec<f32> = (0..3 * 500).map(|k| ((k * 37) % 101) as f32 * 1.1 - 55.0).collect();
        let mut want = vec![0.0; pts.len()];
        let portable = simd::Request::Level(Level::Portable);
        simd::with_level(portable, || {
            tps_eval_into(&c, &w, &poly, [1.0, 2.0, 3.0], 40.0, &pts, &mut want)
        })
        .unwrap();
        for level in Level::ALL.into_iter().filter(|l| l.supported()) {
            let mut got = vec![0.0; pts.len()];
            simd::with_level(simd::Request::Level(level), || {
                tps_eval_into(&c, &w, &poly, [1.0, 2.0, 3.0], 40.0, &pts, &mut got)
            })
            .unwrap();
            assert_eq!(got, want, "{level:?}");
        }
    }

    #[test]
    fn the_kept_kernel_gives_the_direct_evaluations_bits() {
        let c: Vec<f64> = (0..3 * 23).map(|k| ((k * 41) % 89) as f64 * 1.7 - 70.0).collect();
        let pts: Vec<f32> = (0..3 * 333).map(|k| ((k * 37) % 101) as f32 * 1.1 - 55.0).collect();
        let shift = [0.5, -1.0, 2.0];
        let mut kernel = vec![0.0f32; tps_kernel_len(333, 23)];
        tps_kernel_into(&c, shift, &pts, &mut kernel).unwrap();
        for frame in 0..3 {
            let w: Vec<f64> = (0..3 * 23)
                .map(|k| ((k * 29 + frame) % 31) as f64 * 0.01 - 0.15)
                .collect();
            let poly = [0.5, -0.2, 0.1, 1.0, 0.3, frame as f64, 0.0, -0.4, 0.2, 0.1, 0.0, 0.7];
            let (mut want, mut got) = (vec![0.0; pts.len()], vec![0.0; pts.len()]);
            tps_eval_into(&c, &w, &poly, shift, 40.0, &pts, &mut want).unwrap();
            tps_eval_kernel_into(&kernel, &w, &poly, shift, 40.0, &pts, &mut got).unwrap();
            assert_eq!(got, want, "frame {frame}");
        }
        // a kernel of other points or another number of centres is refused
        let mut out = vec![0.0; 6];
        assert!(tps_eval_kernel_into(&kernel, &[0.0; 69], &[0.0; 12], shift, 1.0, &pts[..6], &mut out).is_err());
        assert!(tps_kernel_into(&c, shift, &pts, &mut kernel[1..]).is_err());
    }

    #[test]
    fn one_centre_is_the_kernel_plus_the_plane() {
        let (c, w) = ([1.0, 2.0, 3.0], [1.0, 0.0, -2.0]);
        let poly = [0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let mut out = [0.0; 3];
        tps_eval_into(&c, &w, &poly, [0.0; 3], 2.0, &[4.0, 2.0, 3.0], &mut out).unwrap();
        let phi = 0.5 * 9.0 * 9.0f64.ln();
        // the kernel value is rounded to f32: within 1e-6 of it relative
        assert!((out[0] - (phi + 0.5 + 2.0)).abs() < 1e-6 * phi);
        assert!((out[2] + 2.0 * phi).abs() < 2e-6 * phi);
        assert!(tps_eval_into(&c, &w, &poly[..6], [0.0; 3], 2.0, &[0.0; 3], &mut out).is_err());
    }

    #[test]
    fn frames_through_the_kernel_are_each_splines_own_values() {
        let centres: Vec<f64> = (0..7 * 3).map(|i| ((i * 13 % 17) as f64) - 8.0).collect();
        let pts: Vec<f32> = (0..100 * 3).map(|i| ((i * 29 % 53) as f32) * 0.3 - 7.0).collect();
        let shift = [0.5, -0.25, 1.0];
        let mut kernel = vec![0.0f32; tps_kernel_len(100, 7)];
        tps_kernel_into(&centres, shift, &pts, &mut kernel).unwrap();
        let (n_frames, scale) = (3, 4.0);
        let coefs: Vec<f64> = (0..n_frames * 21).map(|i| ((i * 7 % 11) as f64) * 0.1 - 0.5).collect();
        let polys: Vec<f64> = (0..n_frames * 12).map(|i| ((i * 5 % 9) as f64) * 0.05).collect();
        let mut got = vec![0.0f64; n_frames * 300];
        tps_eval_kernel_frames_into(&kernel, &coefs, &polys, shift, scale, &pts, n_frames, &mut got).unwrap();
        for f in 0..n_frames {
            let mut want = vec![0.0f64; 300];
            let (c, p) = (&coefs[f * 21..(f + 1) * 21], &polys[f * 12..(f + 1) * 12]);
            tps_eval_kernel_into(&kernel, c, p, shift, scale, &pts, &mut want).unwrap();
            assert_eq!(&got[f * 300..(f + 1) * 300], &want[..], "frame {f}");
        }
        let mut short = vec![0.0f64; 300];
        assert!(tps_eval_kernel_frames_into(&kernel, &coefs, &polys, shift, scale, &pts, 3, &mut short).is_err());
        assert!(tps_eval_kernel_frames_into(&kernel, &coefs, &polys[..12], shift, scale, &pts, 3, &mut got).is_err());
    }
}
