//! The 3-D synthesis' default correction, a thin-plate spline in 3-D (kernel `r^2 log r`, linear
//! polynomial part) fitted in Python (`faceexpr.synthesis.surface._tps_fit`, a small dense
//! system), evaluated here at the many samples of the support.

use crate::error::{Error, Result};
use rayon::prelude::*;

/// Points per parallel chunk (each point sums its centres in index order: the result is the
/// same for any number of threads).
const CHUNK: usize = 256;

/// `r^2 log r` from the squared distance, clipped at 1e-30 as the Python fit does (3.5e-29 at 0).
#[inline]
fn kernel(r2: f64) -> f64 {
    let r2 = r2.max(1e-30);
    0.5 * r2 * r2.ln()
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
    if centres.is_empty() || !centres.len().is_multiple_of(3) || coef.len() != centres.len() {
        return Err(Error::invalid(
            "coef",
            "need n >= 1 centres (n, 3) and coefficients (n, 3)",
        ));
    }
    if poly.len() != 12 {
        return Err(Error::invalid("poly", "must be (4, 3)"));
    }
    if !(scale.is_finite() && scale > 0.0) {
        return Err(Error::invalid("scale", "must be finite and > 0"));
    }
    let all = centres.iter().chain(coef).chain(poly).chain(shift.iter());
    if all.into_iter().any(|v| !v.is_finite()) {
        return Err(Error::invalid(
            "centres",
            "centres, coefficients and shift must be finite",
        ));
    }
    if !points.len().is_multiple_of(3) || out.len() != points.len() {
        return Err(Error::invalid("out", "points (M, 3) and out (M, 3)"));
    }
    if let Some(k) = points.iter().position(|v| !v.is_finite()) {
        return Err(Error::invalid("points", format!("point {} is not finite", k / 3)));
    }
    let c: Vec<f64> = centres
        .chunks_exact(3)
        .flat_map(|c| [c[0] - shift[0], c[1] - shift[1], c[2] - shift[2]])
        .collect();
    out.par_chunks_mut(3 * CHUNK)
        .zip(points.par_chunks(3 * CHUNK))
        .for_each(|(o, pts)| {
            for (op, p) in o.chunks_exact_mut(3).zip(pts.chunks_exact(3)) {
                let x = [p[0] as f64 - shift[0], p[1] as f64 - shift[1], p[2] as f64 - shift[2]];
                let mut v = [0.0f64; 3];
                for (ck, wk) in c.chunks_exact(3).zip(coef.chunks_exact(3)) {
                    let r2 = (x[0] - ck[0]).powi(2) + (x[1] - ck[1]).powi(2) + (x[2] - ck[2]).powi(2);
                    let phi = kernel(r2);
                    v[0] += phi * wk[0];
                    v[1] += phi * wk[1];
                    v[2] += phi * wk[2];
                }
                for j in 0..3 {
                    let lin = poly[3 + j] * x[0] + poly[6 + j] * x[1] + poly[9 + j] * x[2];
                    op[j] = v[j] + poly[j] + lin / scale;
                }
            }
        });
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_centre_is_the_kernel_plus_the_plane() {
        let (c, w) = ([1.0, 2.0, 3.0], [1.0, 0.0, -2.0]);
        let poly = [0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let mut out = [0.0; 3];
        tps_eval_into(&c, &w, &poly, [0.0; 3], 2.0, &[4.0, 2.0, 3.0], &mut out).unwrap();
        let phi = 0.5 * 9.0 * 9.0f64.ln();
        assert!((out[0] - (phi + 0.5 + 2.0)).abs() < 1e-12);
        assert!((out[2] + 2.0 * phi).abs() < 1e-12);
        assert!(tps_eval_into(&c, &w, &poly[..6], [0.0; 3], 2.0, &[0.0; 3], &mut out).is_err());
    }
}
