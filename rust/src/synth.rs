//! The per-pixel end of expression synthesis (Python `faceexpr.synthesis.apply_expression`):
//! from the feature-line field of the moving columns to the new range image and texture.
//!
//! The Python layer computes the field on the columns an angular falloff lets move
//! ([`crate::morph::field_columns`]) and solves the small exact-correction system at the
//! feature points; [`compose`] then does everything per pixel in one pass per image:
//! falloff, correction, the warp of the range (plus the radial change) and of the texture, and
//! the composition (pixels whose displacement is exactly zero keep their input value, so voids
//! outside the moving region stay untouched). [`add_weighted_rbf`] is the final radial touch-up.

use crate::error::{Error, Result};
use crate::morph::{self, checked_len};
use crate::rbf::Kernel;
use rayon::prelude::*;
use std::ops::Range;

/// The images of the neutral scan, `(height, width)` range and optional
/// `(height, width, channels)` texture, row-major. With `wrap`, x is periodic.
#[derive(Clone, Copy, Debug)]
pub struct Source<'a> {
    pub range: &'a [f32],
    pub texture: Option<(&'a [u8], usize)>,
    pub height: usize,
    pub width: usize,
    pub wrap: bool,
}

/// The field of the moving columns `cols` and what scales it.
#[derive(Debug)]
pub struct BandField<'a> {
    /// The columns of the image the band covers.
    pub cols: Range<usize>,
    /// `(height, cols.len(), 2)` source `(x, y)` of each pixel (Beier-Neely); overwritten with
    /// the final source positions.
    pub field: &'a mut [f32],
    /// `(height, cols.len())` radial change of the lines (mm); overwritten with the final one.
    pub radial: &'a mut [f32],
    /// `(cols.len(),)` falloff weight of each column: the displacement, the radial change and the
    /// correction are multiplied by it.
    pub weight: &'a [f64],
    /// Optional exact correction `(d col, d row, d radius)` per pixel: a 3-valued RBF.
    pub correction: Option<Kernel<'a>>,
}

/// Outputs, `(height, width)` and `(height, width, channels)`, pre-filled by the caller with the
/// input (only moved pixels of the band are written).
#[derive(Debug)]
pub struct Outputs<'a> {
    pub range: &'a mut [f32],
    pub texture: Option<&'a mut [u8]>,
}

fn check_len(arg: &'static str, got: usize, dims: &[usize]) -> Result<()> {
    let need = checked_len(arg, dims)?;
    if got != need {
        return Err(Error::invalid(arg, format!("has {got} values, {dims:?} needs {need}")));
    }
    Ok(())
}

fn check(src: &Source<'_>, band: &BandField<'_>, out: &Outputs<'_>) -> Result<()> {
    let (h, w) = (src.height, src.width);
    if h == 0 || w == 0 {
        return Err(Error::invalid("range", format!("must be non-empty, got ({h}, {w})")));
    }
    if band.cols.start >= band.cols.end || band.cols.end > w {
        return Err(Error::invalid(
            "cols",
            format!("must be a non-empty range within 0..{w}, got {:?}", band.cols),
        ));
    }
    let nb = band.cols.len();
    check_len("range", src.range.len(), &[h, w])?;
    check_len("out_range", out.range.len(), &[h, w])?;
    check_len("field", band.field.len(), &[h, nb, 2])?;
    check_len("radial", band.radial.len(), &[h, nb])?;
    check_len("weight", band.weight.len(), &[nb])?;
    if band.weight.iter().any(|v| !v.is_finite()) {
        return Err(Error::invalid("weight", "must be finite"));
    }
    if let Some(k) = &band.correction {
        if k.n_values() != 3 {
            return Err(Error::invalid(
                "coef",
                format!("must have 3 values per centre, got {}", k.n_values()),
            ));
        }
    }
    match (src.texture, out.texture.as_deref()) {
        (None, None) => {}
        (Some((t, c)), Some(o)) => {
            check_len("texture", t.len(), &[h, w, c])?;
            check_len("out_texture", o.len(), &[h, w, c])?;
        }
        _ => return Err(Error::invalid("out_texture", "must be given exactly when texture is")),
    }
    Ok(())
}

/// Unwrapped column `u` -> index in the band, if the (wrapped) column lies in it.
#[inline]
fn band_index(u: i64, width: usize, wrap: bool, cols: &Range<usize>) -> Option<usize> {
    let x = if wrap {
        u.rem_euclid(width as i64) as usize
    } else {
        usize::try_from(u).ok().filter(|&x| x < width)?
    };
    cols.contains(&x).then(|| x - cols.start)
}

/// Sum of the correction over the band's columns of one row into `acc` (`nb * n_values`). With
/// `wrap` each centre covers at most one turn of columns.
fn correction_row(k: &Kernel<'_>, row: usize, width: usize, wrap: bool, cols: &Range<usize>, acc: &mut [f64]) {
    acc.iter_mut().for_each(|v| *v = 0.0);
    let nv = k.n_values();
    let (lo, hi) = if wrap {
        (i64::MIN / 4, i64::MAX / 4)
    } else {
        (0, width as i64)
    };
    k.for_each_in_row(row as i64, lo, hi, width as i64, |u, phi, c| {
        if let Some(j) = band_index(u, width, wrap, cols) {
            if let Some(px) = acc.get_mut(j * nv..(j + 1) * nv) {
                px.iter_mut().zip(c).for_each(|(v, ck)| *v += phi * ck);
            }
        }
    });
}

/// Falloff and correction on one row of the band: final source positions into `f`, radial
/// change into `dr`, and whether each pixel moves into `moved`.
#[allow(clippy::too_many_arguments)]
fn finish_row(
    y: usize,
    src: &Source<'_>,
    cols: &Range<usize>,
    weight: &[f64],
    corr: Option<&Kernel<'_>>,
    f: &mut [f32],
    dr: &mut [f32],
    moved: &mut [bool],
    acc: &mut [f64],
) {
    match corr {
        Some(k) => correction_row(k, y, src.width, src.wrap, cols, acc),
        None => acc.iter_mut().for_each(|v| *v = 0.0),
    }
    let yf = y as f32;
    for (j, (((xy, r), m), (wj, c))) in f
        .chunks_exact_mut(2)
        .zip(dr.iter_mut())
        .zip(moved.iter_mut())
        .zip(weight.iter().zip(acc.chunks_exact(3)))
        .enumerate()
    {
        let xf = (cols.start + j) as f32;
        let w32 = *wj as f32;
        // f32 falloff of the Beier-Neely displacement, then the correction added in f64
        let dx = (((xy[0] - xf) * w32) as f64 + wj * c[0]) as f32;
        let dy = (((xy[1] - yf) * w32) as f64 + wj * c[1]) as f32;
        let d_r = ((*r * w32) as f64 + wj * c[2]) as f32;
        *m = dx != 0.0 || dy != 0.0 || d_r != 0.0;
        xy[0] = xf + dx;
        xy[1] = yf + dy;
        *r = d_r;
    }
}

/// Falloff, correction, warp and composition of the band (see the module docs). Errors name
/// the argument whose size does not match; the field must be finite.
pub fn compose(src: Source<'_>, band: BandField<'_>, out: Outputs<'_>) -> Result<()> {
    check(&src, &band, &out)?;
    let (h, w) = (src.height, src.width);
    let cols = band.cols.clone();
    let nb = cols.len();
    let mut moved = vec![false; h * nb];
    let corr = band.correction.as_ref();
    band.field
        .par_chunks_mut(2 * nb)
        .zip(band.radial.par_chunks_mut(nb))
        .zip(moved.par_chunks_mut(nb))
        .enumerate()
        .for_each_init(
            || vec![0.0f64; 3 * nb],
            |acc, (y, ((f, dr), m))| finish_row(y, &src, &cols, band.weight, corr, f, dr, m, acc),
        );
    let field: &[f32] = band.field;
    let mut warped = vec![0f32; h * nb];
    morph::warp(src.range, h, w, 1, field, h, nb, src.wrap, &mut warped)?;
    out.range
        .par_chunks_mut(w)
        .zip(warped.par_chunks(nb).zip(band.radial.par_chunks(nb)))
        .zip(moved.par_chunks(nb))
        .for_each(|((o, (wv, dr)), m)| {
            for (j, ((v, d), mv)) in wv.iter().zip(dr).zip(m).enumerate() {
                if *mv {
                    if let Some(px) = o.get_mut(cols.start + j) {
                        *px = v + d;
                    }
                }
            }
        });
    if let (Some((tex, c)), Some(out_tex)) = (src.texture, out.texture) {
        let mut warped = vec![0u8; h * nb * c];
        morph::warp(tex, h, w, c, field, h, nb, src.wrap, &mut warped)?;
        out_tex
            .par_chunks_mut(w * c)
            .zip(warped.par_chunks(nb * c))
            .zip(moved.par_chunks(nb))
            .for_each(|((o, wv), m)| {
                for (j, (px, mv)) in wv.chunks_exact(c).zip(m).enumerate() {
                    if *mv {
                        let at = (cols.start + j) * c;
                        if let Some(dst) = o.get_mut(at..at + c) {
                            dst.copy_from_slice(px);
                        }
                    }
                }
            });
    }
    Ok(())
}

/// `target[y, x] += weight[x - cols.start] * rbf(x, y)` over the band's columns (a 1-valued RBF):
/// the final radial touch-up on the warped range. `target` is `(height, width)`.
pub fn add_weighted_rbf(
    target: &mut [f32],
    height: usize,
    width: usize,
    wrap: bool,
    cols: Range<usize>,
    weight: &[f64],
    rbf: &Kernel<'_>,
) -> Result<()> {
    if height == 0 || width == 0 || cols.start >= cols.end || cols.end > width {
        return Err(Error::invalid(
            "cols",
            format!("must be a non-empty range within 0..{width} of a non-empty image, got {cols:?}"),
        ));
    }
    check_len("target", target.len(), &[height, width])?;
    check_len("weight", weight.len(), &[cols.len()])?;
    if rbf.n_values() != 1 {
        return Err(Error::invalid(
            "coef",
            format!("must have 1 value per centre, got {}", rbf.n_values()),
        ));
    }
    let nb = cols.len();
    target.par_chunks_mut(width).enumerate().for_each_init(
        || vec![0.0f64; nb],
        |acc, (y, row)| {
            correction_row(rbf, y, width, wrap, &cols, acc);
            for (j, (a, wj)) in acc.iter().zip(weight).enumerate() {
                if *a != 0.0 {
                    if let Some(px) = row.get_mut(cols.start + j) {
                        *px = (*px as f64 + wj * a) as f32;
                    }
                }
            }
        },
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const H: usize = 20;
    const W: usize = 30;

    fn range() -> Vec<f32> {
        (0..H * W)
            .map(|i| 100.0 + (i % W) as f32 * 0.5 + (i / W) as f32 * 0.25)
            .collect()
    }

    fn identity(cols: &Range<usize>, shift: (f32, f32)) -> Vec<f32> {
        let mut f = Vec::new();
        for y in 0..H {
            for x in cols.clone() {
                f.extend([x as f32 + shift.0, y as f32 + shift.1]);
            }
        }
        f
    }

    fn src<'a>(r: &'a [f32], tex: Option<&'a [u8]>) -> Source<'a> {
        Source {
            range: r,
            texture: tex.map(|t| (t, 3)),
            height: H,
            width: W,
            wrap: true,
        }
    }

    #[test]
    fn zero_displacement_keeps_every_pixel() {
        let r = range();
        let tex: Vec<u8> = (0..H * W * 3).map(|i| (i % 251) as u8).collect();
        let cols = 5..25;
        let mut f = identity(&cols, (0.0, 0.0));
        let mut dr = vec![0f32; H * cols.len()];
        let weight = vec![1.0; cols.len()];
        let (mut out, mut out_t) = (vec![f32::NAN; H * W], vec![7u8; H * W * 3]);
        let band = BandField {
            cols,
            field: &mut f,
            radial: &mut dr,
            weight: &weight,
            correction: None,
        };
        let outs = Outputs {
            range: &mut out,
            texture: Some(&mut out_t),
        };
        compose(src(&r, Some(&tex)), band, outs).unwrap();
        // nothing moved, so nothing was written: the caller's pre-fill is untouched
        assert!(out.iter().all(|v| v.is_nan()));
        assert!(out_t.iter().all(|&v| v == 7));
    }

    #[test]
    fn shifted_band_is_the_warp_plus_the_radial_change_times_the_weight() {
        let r = range();
        let cols = 4..20;
        let nb = cols.len();
        let mut f = identity(&cols, (1.25, -0.5));
        let mut dr = vec![2.0f32; H * nb];
        let weight: Vec<f64> = (0..nb).map(|j| j as f64 / (nb - 1) as f64).collect();
        let mut out = r.clone();
        let band = BandField {
            cols: cols.clone(),
            field: &mut f,
            radial: &mut dr,
            weight: &weight,
            correction: None,
        };
        let outs = Outputs {
            range: &mut out,
            texture: None,
        };
        compose(src(&r, None), band, outs).unwrap();
        for y in 0..H {
            for x in 0..W {
                let got = out[y * W + x];
                if !cols.contains(&x) || x == cols.start {
                    assert_eq!(got, r[y * W + x], "({y}, {x}) outside the band or at weight 0");
                    continue;
                }
                let wj = weight[x - cols.start] as f32;
                let (sx, sy) = (x as f32 + 1.25 * wj, (y as f32 - 0.5 * wj).clamp(0.0, (H - 1) as f32));
                // the range is affine in x and y away from the clamped edges
                let want = 100.0 + sx * 0.5 + sy * 0.25 + 2.0 * wj;
                assert!((got - want).abs() < 1e-3, "({y}, {x}): {got} vs {want}");
            }
        }
    }

    #[test]
    fn correction_only_equals_the_weighted_rbf() {
        let r = range();
        let cols = 0..W;
        let nb = cols.len();
        let centres = [12.0, 8.0];
        let coef3 = [0.0, 0.0, 1.5];
        let coef1 = [1.5];
        let weight = vec![0.5; nb];
        let k3 = Kernel::new(&centres, &coef3, 3, 6.0, (1.0, 1.0)).unwrap();
        let k1 = Kernel::new(&centres, &coef1, 1, 6.0, (1.0, 1.0)).unwrap();
        let mut f = identity(&cols, (0.0, 0.0));
        let mut dr = vec![0f32; H * nb];
        let mut out = r.clone();
        let band = BandField {
            cols: cols.clone(),
            field: &mut f,
            radial: &mut dr,
            weight: &weight,
            correction: Some(k3),
        };
        let outs = Outputs {
            range: &mut out,
            texture: None,
        };
        compose(src(&r, None), band, outs).unwrap();
        let mut want = r.clone();
        add_weighted_rbf(&mut want, H, W, true, cols, &weight, &k1).unwrap();
        assert!(out.iter().zip(&want).all(|(a, b)| (a - b).abs() < 1e-5));
        assert!((out[8 * W + 12] - r[8 * W + 12] - 0.75).abs() < 1e-5);
        assert_eq!(out[0], r[0]); // outside the support
    }

    #[test]
    fn the_correction_wraps_round_the_seam() {
        let cols = 0..W;
        let weight = vec![1.0; W];
        let k1 = Kernel::new(&[0.5, 5.0], &[1.0], 1, 3.0, (1.0, 1.0)).unwrap();
        let mut t = vec![0f32; H * W];
        add_weighted_rbf(&mut t, H, W, true, cols.clone(), &weight, &k1).unwrap();
        // columns 29 and 2 are 1.5 px from the centre on either side of the seam
        assert!(t[5 * W + 29] > 0.0 && (t[5 * W + 29] - t[5 * W + 2]).abs() < 1e-6);
        let mut t2 = vec![0f32; H * W];
        add_weighted_rbf(&mut t2, H, W, false, cols, &weight, &k1).unwrap();
        assert_eq!(t2[5 * W + 29], 0.0);
    }

    #[test]
    fn bad_sizes_are_errors() {
        let r = range();
        let mut f = identity(&(0..W), (0.0, 0.0));
        let mut dr = vec![0f32; H * W];
        let weight = vec![1.0; W];
        let mut out = r.clone();
        for (cols, wlen, flen) in [
            (0..W + 1, W, H * W * 2),
            (3..3, W, H * W * 2),
            (0..W, W - 1, H * W * 2),
            (0..W, W, 10),
        ] {
            let band = BandField {
                cols,
                field: &mut f[..flen],
                radial: &mut dr,
                weight: &weight[..wlen],
                correction: None,
            };
            let outs = Outputs {
                range: &mut out,
                texture: None,
            };
            assert!(compose(src(&r, None), band, outs).is_err());
        }
        let k3 = Kernel::new(&[1.0, 1.0], &[1.0, 2.0, 3.0], 3, 2.0, (1.0, 1.0)).unwrap();
        assert!(add_weighted_rbf(&mut out, H, W, true, 0..W, &weight, &k3).is_err());
    }
}
