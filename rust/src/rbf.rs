//! Compactly supported radial-basis fields (Wendland C2), the exact correction that expression
//! synthesis adds to a feature-line field so that every feature point lands on its target.
//!
//! The kernel `phi(r) = (1 - r/R)^4 (4 r/R + 1)` for `r < R`, zero beyond, is positive definite
//! in up to three dimensions, so interpolation at distinct centres is well posed, and the field is
//! exactly zero farther than `R` from every centre.

use crate::error::{Error, Result};
use crate::simd::{self, Family, Level};
use rayon::prelude::*;

/// Wendland C2 function of `q = r / R` (zero for `q >= 1`).
#[inline]
pub fn wendland_c2(q: f64) -> f64 {
    if q >= 1.0 {
        0.0
    } else {
        let t = 1.0 - q;
        let t2 = t * t;
        t2 * t2 * (4.0 * q + 1.0)
    }
}

/// A pixel box of a (possibly periodic) image: columns `col0 .. col0 + width` (unwrapped, may lie
/// outside `[0, W)`), rows `row0 .. row0 + height`.
#[derive(Clone, Copy, Debug)]
pub struct PixelBox {
    pub col0: i64,
    pub row0: i64,
    pub width: usize,
    pub height: usize,
}

/// Evaluate `sum_k phi(|X - c_k| / radius) coef[k, :]` at every pixel X of `bx`, in metric
/// coordinates `(col * sx, row * sy)`, into `out` (`height * width * n_values`, row-major).
///
/// `centres` is `n * 2` metric (x, y); `coef` is `n * n_values`. Deterministic: each pixel sums
/// its centres in index order whatever the thread count.
pub fn eval_into(
    centres: &[f64],
    coef: &[f64],
    n_values: usize,
    radius: f64,
    scale: (f64, f64),
    bx: PixelBox,
    out: &mut [f64],
) -> Result<()> {
    let kernel = Kernel::new(centres, coef, n_values, radius, scale)?;
    let need = bx
        .width
        .checked_mul(bx.height)
        .and_then(|p| p.checked_mul(n_values))
        .ok_or_else(|| Error::invalid("box", "size overflows"))?;
    if out.len() != need {
        return Err(Error::invalid(
            "out",
            format!("has {} values, box needs {need}", out.len()),
        ));
    }
    if need == 0 {
        return Ok(());
    }
    let row_len = bx.width * n_values;
    out.par_chunks_mut(row_len).enumerate().for_each(|(i, row)| {
        row.iter_mut().for_each(|v| *v = 0.0);
        kernel.for_each_in_row(
            bx.row0 + i as i64,
            bx.col0,
            bx.col0 + bx.width as i64,
            i64::MAX / 4,
            |u, w, c| {
                let j = (u - bx.col0) as usize;
                if let Some(px) = row.get_mut(j * n_values..(j + 1) * n_values) {
                    px.iter_mut().zip(c).for_each(|(v, ck)| *v += w * ck);
                }
            },
        );
    });
    Ok(())
}

/// Checked arguments of one evaluation (see [`eval_into`]); built by [`Kernel::new`].
#[derive(Clone, Copy, Debug)]
pub struct Kernel<'a> {
    /// `n * 2` metric centre coordinates `(x, y)`.
    centres: &'a [f64],
    /// `n * n_values` coefficients.
    coef: &'a [f64],
    /// Values per centre.
    n_values: usize,
    /// Support radius (metric).
    radius: f64,
    /// Metric size `(sx, sy)` of a pixel.
    scale: (f64, f64),
}

impl<'a> Kernel<'a> {
    /// Check the arguments: `centres` pairs, `coef` `n * n_values`, all finite, radius and
    /// scale finite and positive. The error names the argument.
    pub fn new(centres: &'a [f64], coef: &'a [f64], n_values: usize, radius: f64, scale: (f64, f64)) -> Result<Self> {
        check_centres(centres, 2, coef, n_values, radius)?;
        if !(scale.0.is_finite() && scale.0 > 0.0 && scale.1.is_finite() && scale.1 > 0.0) {
            return Err(Error::invalid(
                "pixel_scale",
                format!("must be finite and > 0, got {scale:?}"),
            ));
        }
        if centres.iter().chain(coef).any(|v| !v.is_finite()) {
            return Err(Error::invalid("centres", "centres and coefficients must be finite"));
        }
        Ok(Kernel {
            centres,
            coef,
            n_values,
            radius,
            scale,
        })
    }

    /// Values per centre.
    pub fn n_values(&self) -> usize {
        self.n_values
    }

    /// Add `sum_k phi_k coef_k` at pixel column `x`, row `row` into `out` (`n_values`), centres in
    /// index order (the same sum [`Self::for_each_in_row`] builds). With `period = Some(W)` each
    /// centre uses the copy of the column nearest to it.
    pub fn add_at(&self, x: usize, row: usize, period: Option<usize>, out: &mut [f64]) {
        let (sx, sy) = self.scale;
        let r2 = self.radius * self.radius;
        let inv_r = 1.0 / self.radius;
        let y = row as f64 * sy;
        for (p, c) in self.centres.chunks_exact(2).zip(self.coef.chunks_exact(self.n_values)) {
            let dy = y - p[1];
            if dy * dy >= r2 {
                continue;
            }
            let u = match period {
                Some(w) => {
                    let wf = w as f64;
                    x as f64 + wf * ((p[0] / sx - x as f64) / wf).round()
                }
                None => x as f64,
            };
            let dx = u * sx - p[0];
            let d2 = dx * dx + dy * dy;
            if d2 < r2 {
                let phi = wendland_c2(d2.sqrt() * inv_r);
                out.iter_mut().zip(c).for_each(|(v, ck)| *v += phi * ck);
            }
        }
    }

    /// Call `add(u, phi, coef_k)` for every centre `k` (in index order) and every unwrapped
    /// column `u` in `u_lo .. u_hi` of row `row` within the centre's support (at most
    /// `max_cols` columns per centre: one turn of a periodic image). Each centre
    /// touches only the columns of its support on the row, and the order is fixed, so sums
    /// built from the calls are the same for any thread count.
    pub fn for_each_in_row(
        &self,
        row: i64,
        u_lo: i64,
        u_hi: i64,
        max_cols: i64,
        mut add: impl FnMut(i64, f64, &[f64]),
    ) {
        let (sx, sy) = self.scale;
        let r2 = self.radius * self.radius;
        let inv_r = 1.0 / self.radius;
        let y = row as f64 * sy;
        for (p, c) in self.centres.chunks_exact(2).zip(self.coef.chunks_exact(self.n_values)) {
            let dy = y - p[1];
            let half2 = r2 - dy * dy;
            if half2 <= 0.0 {
                continue;
            }
            let half = half2.sqrt();
            let j_lo = (((p[0] - half) / sx).floor() as i64).max(u_lo);
            let j_hi = (((p[0] + half) / sx).ceil() as i64)
                .min(u_hi - 1)
                .min(j_lo + max_cols - 1);
            for u in j_lo..=j_hi {
                let dx = u as f64 * sx - p[0];
                let d2 = dx * dx + dy * dy;
                if d2 < r2 {
                    add(u, wendland_c2(d2.sqrt() * inv_r), c);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_is_one_at_centre_and_zero_at_support() {
        assert_eq!(wendland_c2(0.0), 1.0);
        assert_eq!(wendland_c2(1.0), 0.0);
        assert!(wendland_c2(0.5) > 0.0 && wendland_c2(0.5) < 1.0);
    }

    #[test]
    fn single_centre_matches_formula() {
        let bx = PixelBox {
            col0: -2,
            row0: 0,
            width: 5,
            height: 3,
        };
        let mut out = vec![0.0; 15];
        eval_into(&[0.0, 1.0], &[2.0], 1, 2.5, (1.0, 1.0), bx, &mut out).unwrap();
        for i in 0..3 {
            for j in 0..5 {
                let (x, y) = (j as f64 - 2.0, i as f64);
                let r = (x * x + (y - 1.0) * (y - 1.0)).sqrt();
                assert!((out[i * 5 + j] - 2.0 * wendland_c2(r / 2.5)).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn bad_arguments_are_errors() {
        let bx = PixelBox {
            col0: 0,
            row0: 0,
            width: 2,
            height: 2,
        };
        let mut out = vec![0.0; 4];
        assert!(eval_into(&[0.0], &[1.0], 1, 1.0, (1.0, 1.0), bx, &mut out).is_err());
        assert!(eval_into(&[0.0, 0.0], &[1.0], 1, 0.0, (1.0, 1.0), bx, &mut out).is_err());
        assert!(eval_into(&[0.0, f64::NAN], &[1.0], 1, 1.0, (1.0, 1.0), bx, &mut out).is_err());
        assert!(eval_into(&[0.0, 0.0], &[1.0], 1, 1.0, (1.0, 1.0), bx, &mut out[..3]).is_err());
    }
}

/// The shared argument checks: `centres` of `dim` coordinates each, `coef` `n * n_values`, the
/// radius finite and positive. The error names the argument.
fn check_centres(centres: &[f64], dim: usize, coef: &[f64], n_values: usize, radius: f64) -> Result<()> {
    if !centres.len().is_multiple_of(dim) {
        return Err(Error::invalid(
            "centres",
            format!("length {} is not a multiple of {dim}", centres.len()),
        ));
    }
    let n = centres.len() / dim;
    if n_values == 0 || coef.len() != n * n_values {
        return Err(Error::invalid(
            "coef",
            format!(
                "has {} values, {n} centres x {n_values} need {}",
                coef.len(),
                n * n_values
            ),
        ));
    }
    if !(radius.is_finite() && radius > 0.0) {
        return Err(Error::invalid(
            "radius",
            format!("must be finite and > 0, got {radius}"),
        ));
    }
    Ok(())
}

/// Evaluate `sum_k phi(|X - c_k| / radius) coef[k, :]` at 3-D `points` (`M * 3`, f32) into `out`
/// (`M * n_values`, f64): the smooth correction of 3-D synthesis. `centres` is `n * 3`, `coef`
/// `n * n_values`. With `coef` the identity (`n_values = n`) at the centres themselves, `out` is
/// the kernel matrix. Deterministic: each point sums its centres in index order.
pub fn eval_points_into(
    centres: &[f64],
    coef: &[f64],
    n_values: usize,
    radius: f64,
    points: &[f32],
    out: &mut [f64],
) -> Result<()> {
    if centres.is_empty() {
        return Err(Error::invalid("centres", "need at least one centre"));
    }
    check_centres(centres, 3, coef, n_values, radius)?;
    if centres.iter().chain(coef).any(|v| !v.is_finite()) {
        return Err(Error::invalid("centres", "centres and coefficients must be finite"));
    }
    if !points.len().is_multiple_of(3) || out.len() != points.len() / 3 * n_values {
        return Err(Error::invalid(
            "out",
            format!(
                "{} point values and {} outputs for {n_values} values per point",
                points.len(),
                out.len()
            ),
        ));
    }
    if let Some(k) = points.iter().position(|v| !v.is_finite()) {
        return Err(Error::invalid("points", format!("point {} is not finite", k / 3)));
    }
    let inv = 1.0 / radius;
    if n_values == 3 {
        eval_points3(centres, coef, inv, points, out);
        return Ok(());
    }
    let r2 = radius * radius;
    out.par_chunks_mut(n_values * 64)
        .zip(points.par_chunks(3 * 64))
        .for_each(|(o, pts)| {
            o.iter_mut().for_each(|v| *v = 0.0);
            for (op, p) in o.chunks_exact_mut(n_values).zip(pts.chunks_exact(3)) {
                let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
                for (c, ck) in centres.chunks_exact(3).zip(coef.chunks_exact(n_values)) {
                    let d2 = (x - c[0]).powi(2) + (y - c[1]).powi(2) + (z - c[2]).powi(2);
                    if d2 >= r2 {
                        continue;
                    }
                    let w = wendland_c2(d2.sqrt() * inv);
                    op.iter_mut().zip(ck).for_each(|(v, &cv)| *v += w * cv);
                }
            }
        });
    Ok(())
}

/// Points per block of the three-value evaluation (structure of arrays, branch-free inner loop
/// over the block's points, so it vectorises).
const BLOCK3: usize = 64;

/// [`eval_points_into`] for three values per centre (a 3-D displacement), the synthesis case:
/// blocks of points, centres outer, points inner. `(1 - q)^4 (4 q + 1)` with `1 - q` clamped at 0
/// is the Wendland function and exactly 0 beyond the support, without a branch.
fn eval_points3(centres: &[f64], coef: &[f64], inv: f64, points: &[f32], out: &mut [f64]) {
    let level = simd::level_for(Family::Rbf3d);
    out.par_chunks_mut(3 * BLOCK3)
        .zip(points.par_chunks(3 * BLOCK3))
        .for_each(|(o, pts)| eval_block3_at(level, centres, coef, inv, pts, o));
}

// The SIMD variants (`crate::simd`, family `rbf3d`): the same body compiled under other target
// features, the same operations (no FMA contraction), so the same bits on every path.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn eval_block3_avx2(centres: &[f64], coef: &[f64], inv: f64, pts: &[f32], o: &mut [f64]) {
    eval_block3(centres, coef, inv, pts, o)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,fma")]
unsafe fn eval_block3_avx512(centres: &[f64], coef: &[f64], inv: f64, pts: &[f32], o: &mut [f64]) {
    eval_block3(centres, coef, inv, pts, o)
}

fn eval_block3_at(level: Level, centres: &[f64], coef: &[f64], inv: f64, pts: &[f32], o: &mut [f64]) {
    // `simd::level_for` never returns a level the CPU lacks.
    #[cfg(target_arch = "x86_64")]
    match level {
        // SAFETY: Level::Avx512 implies AVX-512 F/BW/VL/DQ + AVX2 + FMA were detected.
        Level::Avx512 => return unsafe { eval_block3_avx512(centres, coef, inv, pts, o) },
        // SAFETY: Level::Avx2 implies AVX2 + FMA were detected.
        Level::Avx2 => return unsafe { eval_block3_avx2(centres, coef, inv, pts, o) },
        Level::Portable => {}
    }
    let _ = level;
    eval_block3(centres, coef, inv, pts, o)
}

/// One block (at most [`BLOCK3`] points) of [`eval_points3`].
#[inline(always)]
fn eval_block3(centres: &[f64], coef: &[f64], inv: f64, pts: &[f32], o: &mut [f64]) {
    let n = pts.len() / 3;
    let (mut x, mut y, mut z) = ([0.0f64; BLOCK3], [0.0f64; BLOCK3], [0.0f64; BLOCK3]);
    for (k, p) in pts.chunks_exact(3).enumerate() {
        (x[k], y[k], z[k]) = (p[0] as f64, p[1] as f64, p[2] as f64);
    }
    let (mut a0, mut a1, mut a2) = ([0.0f64; BLOCK3], [0.0f64; BLOCK3], [0.0f64; BLOCK3]);
    let (x, y, z) = (&x[..n], &y[..n], &z[..n]);
    let (s0, s1, s2) = (&mut a0[..n], &mut a1[..n], &mut a2[..n]);
    for (c, ck) in centres.chunks_exact(3).zip(coef.chunks_exact(3)) {
        for k in 0..n {
            let d2 = (x[k] - c[0]).powi(2) + (y[k] - c[1]).powi(2) + (z[k] - c[2]).powi(2);
            let q = d2.sqrt() * inv;
            let t = (1.0 - q).max(0.0);
            let t2 = t * t;
            let w = t2 * t2 * (4.0 * q + 1.0);
            s0[k] += w * ck[0];
            s1[k] += w * ck[1];
            s2[k] += w * ck[2];
        }
    }
    for k in 0..n {
        o[k * 3..k * 3 + 3].copy_from_slice(&[s0[k], s1[k], s2[k]]);
    }
}

#[cfg(test)]
mod tests_3d {
    use super::*;

    /// The direct sum of the definition, value `v` at point `p` (the reference, sharing no code
    /// with the kernels).
    fn direct(centres: &[f64], coef: &[f64], n_values: usize, radius: f64, p: &[f32], v: usize) -> f64 {
        let mut want = 0.0;
        for (k, c) in centres.chunks(3).enumerate() {
            let d = ((p[0] as f64 - c[0]).powi(2) + (p[1] as f64 - c[1]).powi(2) + (p[2] as f64 - c[2]).powi(2)).sqrt();
            let q = d / radius;
            let phi = if q < 1.0 {
                (1.0 - q).powi(4) * (4.0 * q + 1.0)
            } else {
                0.0
            };
            want += phi * coef[k * n_values + v];
        }
        want
    }

    #[test]
    fn three_d_evaluation_matches_a_direct_sum() {
        let centres = [0.0, 0.0, 0.0, 10.0, 0.0, 0.0, 0.0, 5.0, 5.0];
        let coef = [1.0, -2.0, 0.5, 3.0, 2.0, 1.0];
        let pts = [1.0f32, 1.0, 1.0, 9.0, 0.5, -0.5, 100.0, 0.0, 0.0];
        let mut out = [0.0; 6];
        eval_points_into(&centres, &coef, 2, 12.0, &pts, &mut out).unwrap();
        for (m, p) in pts.chunks(3).enumerate() {
            for v in 0..2 {
                assert!(
                    (out[m * 2 + v] - direct(&centres, &coef, 2, 12.0, p, v)).abs() < 1e-12,
                    "{m} {v}"
                );
            }
        }
        assert_eq!(&out[4..], &[0.0, 0.0]); // beyond the support of every centre
                                            // the three-value path (blocked) against the same reference
        let coef3 = [1.0, -2.0, 0.5, 3.0, 2.0, 1.0, 0.25, 0.5, -1.0];
        let pts3: Vec<f32> = (0..300).map(|k| ((k * 37) % 101) as f32 * 0.2 - 10.0).collect();
        let mut fast = vec![0.0; 300];
        eval_points_into(&centres, &coef3, 3, 12.0, &pts3, &mut fast).unwrap();
        for (m, p) in pts3.chunks(3).enumerate() {
            for v in 0..3 {
                assert!(
                    (fast[m * 3 + v] - direct(&centres, &coef3, 3, 12.0, p, v)).abs() < 1e-12,
                    "{m} {v}"
                );
            }
        }
        assert!(eval_points_into(&centres, &coef[1..], 2, 12.0, &pts, &mut out).is_err());
        assert!(eval_points_into(&centres, &coef, 2, 0.0, &pts, &mut out).is_err());
    }
}
