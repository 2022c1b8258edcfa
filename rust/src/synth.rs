//! The per-pixel end of expression synthesis (Python `faceexpr.synthesis.apply_expression`):
//! from the feature-line field of the moving columns to the new range image and texture.
//!
//! The Python layer computes the field on the columns an angular falloff lets move
//! ([`crate::morph::field_columns`]) and solves the small exact-correction systems at the
//! feature points; [`compose`] then does everything per pixel in one pass per image: falloff,
//! correction, the warp of the range (plus the radial change) and of the texture, the
//! composition (pixels whose displacement is exactly zero keep their input value, so voids
//! outside the moving region stay untouched) and the radial touch-up. [`probe`] gives the
//! composed range at a few pixels before the touch-up, which is what the touch-up is solved from.

use crate::error::{Error, Result};
use crate::morph::{self, checked_len};
use crate::rbf::Kernel;
use crate::simd::{self, Family, Level};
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

/// The field of the moving columns `cols` and what scales and corrects it.
#[derive(Clone, Copy, Debug)]
pub struct BandField<'a> {
    /// The columns of the image the band covers.
    pub cols: &'a Range<usize>,
    /// `(height, cols.len(), 2)` source `(x, y)` of each pixel (Beier-Neely).
    pub field: &'a [f32],
    /// `(height, cols.len())` radial change of the lines (mm).
    pub radial: &'a [f32],
    /// `(cols.len(),)` falloff weight of each column: the displacement, the radial change and the
    /// correction are multiplied by it.
    pub weight: &'a [f64],
    /// Optional exact correction per pixel, an RBF with 3 values `(d col, d row, d radius)`
    /// applied before the warp, or 4 with a radial touch-up added after it.
    pub correction: Option<Kernel<'a>>,
}

/// Outputs, `(height, width)` and `(height, width, channels)`, pre-filled by the caller with the
/// input (only the band is written).
#[derive(Debug)]
pub struct Outputs<'a> {
    pub range: &'a mut [f32],
    pub texture: Option<&'a mut [u8]>,
}

/// Correction values per pixel: `(d col, d row, d radius, d radius after the warp)`.
type Corr = [f64; 4];

fn check_len(arg: &'static str, got: usize, dims: &[usize]) -> Result<()> {
    let need = checked_len(arg, dims)?;
    if got != need {
        return Err(Error::invalid(arg, format!("has {got} values, {dims:?} needs {need}")));
    }
    Ok(())
}

fn check_band(src: &Source<'_>, band: &BandField<'_>) -> Result<()> {
    let (h, w) = (src.height, src.width);
    if h == 0 || w == 0 {
        return Err(Error::invalid("range", format!("must be non-empty, got ({h}, {w})")));
    }
    morph::check_columns(band.cols, w)?;
    let nb = band.cols.len();
    check_len("range", src.range.len(), &[h, w])?;
    check_len("field", band.field.len(), &[h, nb, 2])?;
    check_len("radial", band.radial.len(), &[h, nb])?;
    check_len("weight", band.weight.len(), &[nb])?;
    if band.weight.iter().any(|v| !v.is_finite()) {
        return Err(Error::invalid("weight", "must be finite"));
    }
    if let Some(k) = &band.correction {
        if !(3..=4).contains(&k.n_values()) {
            return Err(Error::invalid(
                "coef",
                format!("must have 3 or 4 values per centre, got {}", k.n_values()),
            ));
        }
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

/// Sum of an RBF over the band's columns of one row into `acc` (`nb` slots of `stride >=
/// n_values` values). With `wrap` each centre covers at most one turn of columns.
#[inline(always)]
fn rbf_row(k: &Kernel<'_>, row: usize, src: &Source<'_>, cols: &Range<usize>, stride: usize, acc: &mut [f64]) {
    acc.iter_mut().for_each(|v| *v = 0.0);
    let nv = k.n_values();
    let (lo, hi) = if src.wrap {
        (i64::MIN / 4, i64::MAX / 4)
    } else {
        (0, src.width as i64)
    };
    k.for_each_in_row(row as i64, lo, hi, src.width as i64, |u, phi, c| {
        if let Some(j) = band_index(u, src.width, src.wrap, cols) {
            if let Some(px) = acc.get_mut(j * stride..j * stride + nv) {
                px.iter_mut().zip(c).for_each(|(v, ck)| *v += phi * ck);
            }
        }
    });
}

/// One pixel after falloff and correction: the final source `(x, y)`, the radial change before
/// the warp, whether it moves, and the radial touch-up after the warp.
struct Px {
    xy: [f32; 2],
    radial: f32,
    moved: bool,
    post: f64,
}

#[inline(always)]
fn finish_px(xy: &[f32], radial: f32, x: usize, y: usize, wj: f64, c: &Corr) -> Px {
    let (xf, yf) = (x as f32, y as f32);
    let w32 = wj as f32;
    // f32 falloff of the Beier-Neely displacement, then the correction added in f64
    let dx = (((xy[0] - xf) * w32) as f64 + wj * c[0]) as f32;
    let dy = (((xy[1] - yf) * w32) as f64 + wj * c[1]) as f32;
    let d_r = ((radial * w32) as f64 + wj * c[2]) as f32;
    Px {
        xy: [xf + dx, yf + dy],
        radial: d_r,
        moved: dx != 0.0 || dy != 0.0 || d_r != 0.0,
        post: wj * c[3],
    }
}

/// The output range value of a pixel given its warped sample and its input value.
#[inline]
fn range_value(px: &Px, warped: f32, input: f32) -> f32 {
    let v = if px.moved { warped + px.radial } else { input };
    if px.post != 0.0 {
        (v as f64 + px.post) as f32
    } else {
        v
    }
}

/// Per-pixel results of the band: final field, and per pixel (moved, radial, post).
struct Finished {
    field: Vec<f32>,
    px: Vec<Px>,
}

fn finish_band(src: &Source<'_>, band: &BandField<'_>) -> Finished {
    let (h, nb) = (src.height, band.cols.len());
    let mut field = vec![0f32; h * nb * 2];
    let mut px: Vec<Px> = Vec::with_capacity(h * nb);
    px.resize_with(h * nb, || Px {
        xy: [0.0; 2],
        radial: 0.0,
        moved: false,
        post: 0.0,
    });
    let level = simd::level_for(Family::SynthCompose);
    field
        .par_chunks_mut(2 * nb)
        .zip(px.par_chunks_mut(nb))
        .enumerate()
        .with_max_len(4) // see `morph::field`: bounded leaves keep both cores busy to the end
        .for_each_init(
            || vec![0.0f64; 4 * nb],
            |acc, (y, (f_out, p_out))| finish_row_at(level, src, band, y, acc, f_out, p_out),
        );
    Finished { field, px }
}

/// [`finish_row`] on the path `level` (`crate::simd`, family `synth_compose`): one body compiled
/// under other target features, so the same bits on every path.
fn finish_row_at(
    level: Level,
    src: &Source<'_>,
    band: &BandField<'_>,
    y: usize,
    acc: &mut [f64],
    f_out: &mut [f32],
    p_out: &mut [Px],
) {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2,fma")]
        unsafe fn avx2(s: &Source<'_>, b: &BandField<'_>, y: usize, a: &mut [f64], f: &mut [f32], p: &mut [Px]) {
            finish_row(s, b, y, a, f, p)
        }
        #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,fma")]
        unsafe fn avx512(s: &Source<'_>, b: &BandField<'_>, y: usize, a: &mut [f64], f: &mut [f32], p: &mut [Px]) {
            finish_row(s, b, y, a, f, p)
        }
        // `simd::level_for` never returns a level the CPU lacks.
        match level {
            // SAFETY: Level::Avx512 implies AVX-512 F/BW/VL/DQ + AVX2 + FMA were detected.
            Level::Avx512 => return unsafe { avx512(src, band, y, acc, f_out, p_out) },
            // SAFETY: Level::Avx2 implies AVX2 + FMA were detected.
            Level::Avx2 => return unsafe { avx2(src, band, y, acc, f_out, p_out) },
            Level::Portable => {}
        }
    }
    let _ = level;
    finish_row(src, band, y, acc, f_out, p_out)
}

/// Row `y` of the band: the correction's RBF sum, then each pixel's final field and flags.
#[inline(always)]
fn finish_row(src: &Source<'_>, band: &BandField<'_>, y: usize, acc: &mut [f64], f_out: &mut [f32], p_out: &mut [Px]) {
    let nb = band.cols.len();
    match band.correction.as_ref() {
        Some(k) => rbf_row(k, y, src, band.cols, 4, acc),
        None => acc.iter_mut().for_each(|v| *v = 0.0),
    }
    let f_in = &band.field[y * nb * 2..(y + 1) * nb * 2];
    let r_in = &band.radial[y * nb..(y + 1) * nb];
    for (j, ((((fo, po), fi), ri), (wj, c))) in f_out
        .chunks_exact_mut(2)
        .zip(p_out.iter_mut())
        .zip(f_in.chunks_exact(2))
        .zip(r_in)
        .zip(band.weight.iter().zip(acc.chunks_exact(4)))
        .enumerate()
    {
        let c: Corr = [c[0], c[1], c[2], c[3]];
        let p = finish_px(fi, *ri, band.cols.start + j, y, *wj, &c);
        fo.copy_from_slice(&p.xy);
        *po = p;
    }
}

/// Falloff, correction, warp and composition of the band (see the module docs). Errors name
/// the argument whose size does not match; the field must be finite.
pub fn compose(src: Source<'_>, band: BandField<'_>, out: Outputs<'_>) -> Result<()> {
    check_band(&src, &band)?;
    let (h, w) = (src.height, src.width);
    check_len("out_range", out.range.len(), &[h, w])?;
    match (src.texture, out.texture.as_deref()) {
        (None, None) => {}
        (Some((t, c)), Some(o)) => {
            check_len("texture", t.len(), &[h, w, c])?;
            check_len("out_texture", o.len(), &[h, w, c])?;
        }
        _ => return Err(Error::invalid("out_texture", "must be given exactly when texture is")),
    }
    let c0 = band.cols.start;
    let nb = band.cols.len();
    let fin = finish_band(&src, &band);
    let mut warped = vec![0f32; h * nb];
    // texture and range share the field: one pass computes the taps for both
    let warped_tex = match src.texture {
        Some((tex, c)) => {
            let mut wt = vec![0u8; h * nb * c];
            morph::warp_pair(
                tex,
                c,
                &mut wt,
                src.range,
                1,
                &mut warped,
                h,
                w,
                &fin.field,
                h,
                nb,
                src.wrap,
            )?;
            Some(wt)
        }
        None => {
            morph::warp(src.range, h, w, 1, &fin.field, h, nb, src.wrap, &mut warped)?;
            None
        }
    };
    out.range
        .par_chunks_mut(w)
        .zip(warped.par_chunks(nb).zip(fin.px.par_chunks(nb)))
        .for_each(|(o, (wv, ps))| {
            if let Some(o) = o.get_mut(c0..c0 + nb) {
                for ((v, wv), p) in o.iter_mut().zip(wv).zip(ps) {
                    *v = range_value(p, *wv, *v);
                }
            }
        });
    if let (Some((_, c)), Some(out_tex), Some(warped)) = (src.texture, out.texture, warped_tex) {
        out_tex
            .par_chunks_mut(w * c)
            .zip(warped.par_chunks(nb * c).zip(fin.px.par_chunks(nb)))
            .for_each(|(o, (wv, ps))| {
                if let Some(o) = o.get_mut(c0 * c..(c0 + nb) * c) {
                    for ((dst, px), p) in o.chunks_exact_mut(c).zip(wv.chunks_exact(c)).zip(ps) {
                        if p.moved {
                            dst.copy_from_slice(px);
                        }
                    }
                }
            });
    }
    Ok(())
}

/// The output range [`compose`] would give at the pixels `(col, row)` of `pixels`, ignoring any
/// touch-up channel (the residual the touch-up is solved from). Pixels outside the band keep
/// their input value. `out` has one value per pixel.
pub fn probe(src: Source<'_>, band: BandField<'_>, pixels: &[[usize; 2]], out: &mut [f32]) -> Result<()> {
    check_band(&src, &band)?;
    if out.len() != pixels.len() {
        return Err(Error::invalid(
            "out",
            format!("has {} values for {} pixels", out.len(), pixels.len()),
        ));
    }
    let (h, w, nb) = (src.height, src.width, band.cols.len());
    let mut field = Vec::with_capacity(2 * pixels.len());
    let mut px = Vec::with_capacity(pixels.len());
    for (i, &[x, y]) in pixels.iter().enumerate() {
        if x >= w || y >= h {
            return Err(Error::invalid(
                "pixels",
                format!("pixel {i} = (col {x}, row {y}) is outside the ({h}, {w}) grid"),
            ));
        }
        let input = src.range[y * w + x];
        let Some(j) = x.checked_sub(band.cols.start).filter(|&j| j < nb) else {
            field.extend([x as f32, y as f32]);
            px.push((None, input));
            continue;
        };
        let mut c: Corr = [0.0; 4];
        if let Some(k) = &band.correction {
            k.add_at(x, y, src.wrap.then_some(w), &mut c[..k.n_values()]);
        }
        c[3] = 0.0;
        let at = y * nb + j;
        let p = finish_px(
            &band.field[2 * at..2 * at + 2],
            band.radial[at],
            x,
            y,
            band.weight[j],
            &c,
        );
        field.extend(p.xy);
        px.push((Some(p), input));
    }
    let mut warped = vec![0f32; pixels.len()];
    if !pixels.is_empty() {
        morph::warp(src.range, h, w, 1, &field, 1, pixels.len(), src.wrap, &mut warped)?;
    }
    for ((o, (p, input)), wv) in out.iter_mut().zip(&px).zip(&warped) {
        *o = match p {
            Some(p) => range_value(p, *wv, *input),
            None => *input,
        };
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rbf::wendland_c2;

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

    fn band<'a>(
        cols: &'a Range<usize>,
        f: &'a [f32],
        dr: &'a [f32],
        weight: &'a [f64],
        correction: Option<Kernel<'a>>,
    ) -> BandField<'a> {
        BandField {
            cols,
            field: f,
            radial: dr,
            weight,
            correction,
        }
    }

    fn run(s: Source<'_>, b: BandField<'_>) -> Vec<f32> {
        let mut out = s.range.to_vec();
        let outs = Outputs {
            range: &mut out,
            texture: None,
        };
        compose(s, b, outs).unwrap();
        out
    }

    #[test]
    fn zero_displacement_keeps_every_pixel() {
        let r = range();
        let tex: Vec<u8> = (0..H * W * 3).map(|i| (i % 251) as u8).collect();
        let cols = 5..25;
        let f = identity(&cols, (0.0, 0.0));
        let dr = vec![0f32; H * cols.len()];
        let weight = vec![1.0; cols.len()];
        let (mut out, mut out_t) = (vec![f32::NAN; H * W], vec![7u8; H * W * 3]);
        let outs = Outputs {
            range: &mut out,
            texture: Some(&mut out_t),
        };
        compose(src(&r, Some(&tex)), band(&cols, &f, &dr, &weight, None), outs).unwrap();
        // nothing moved, so every pixel keeps the caller's pre-fill
        assert!(out.iter().all(|v| v.is_nan()));
        assert!(out_t.iter().all(|&v| v == 7));
    }

    #[test]
    fn shifted_band_is_the_warp_plus_the_radial_change_times_the_weight() {
        let r = range();
        let cols = 4..20;
        let nb = cols.len();
        let f = identity(&cols, (1.25, -0.5));
        let dr = vec![2.0f32; H * nb];
        let weight: Vec<f64> = (0..nb).map(|j| j as f64 / (nb - 1) as f64).collect();
        let out = run(src(&r, None), band(&cols, &f, &dr, &weight, None));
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

    /// Zero field, correction only on the radial channels: the weighted RBF itself, periodic.
    #[test]
    fn radial_correction_is_the_weighted_rbf_round_the_seam() {
        let r = range();
        let cols = 0..W;
        let (f, dr) = (identity(&cols, (0.0, 0.0)), vec![0f32; H * W]);
        let weight = vec![0.5; W];
        let centres = [0.5, 8.0];
        for (coef, nv) in [(&[0.0, 0.0, 1.5][..], 3), (&[0.0, 0.0, 0.0, 1.5][..], 4)] {
            let k = Kernel::new(&centres, coef, nv, 6.0, (1.0, 1.0)).unwrap();
            let out = run(src(&r, None), band(&cols, &f, &dr, &weight, Some(k)));
            for y in 0..H {
                for x in 0..W {
                    let dx = (x as f64 - 0.5 + W as f64 / 2.0).rem_euclid(W as f64) - W as f64 / 2.0;
                    let d = (dx * dx + (y as f64 - 8.0).powi(2)).sqrt();
                    let want = r[y * W + x] as f64 + 0.5 * 1.5 * wendland_c2(d / 6.0);
                    let got = out[y * W + x] as f64;
                    assert!((got - want).abs() < 1e-4, "nv {nv} ({y}, {x}): {got} vs {want}");
                }
            }
            // columns 29 and 2 are 1.5 px from the centre on either side of the seam
            assert!(out[8 * W + 29] > r[8 * W + 29]);
        }
    }

    #[test]
    fn probe_agrees_with_compose_before_the_touch_up() {
        let r = range();
        let cols = 3..27;
        let nb = cols.len();
        let f: Vec<f32> = identity(&cols, (0.0, 0.0))
            .iter()
            .enumerate()
            .map(|(i, v)| v + 0.7 * ((i as f32) * 0.37).sin())
            .collect();
        let dr: Vec<f32> = (0..H * nb).map(|i| (i as f32 * 0.11).cos()).collect();
        let weight: Vec<f64> = (0..nb).map(|j| 1.0 - j as f64 / nb as f64).collect();
        let centres = [50.0 * 0.9, 5.0, 10.0, 12.0]; // the first one across the seam (col 50 = 20)
        let coef3 = [0.3, -0.2, 1.0, -0.4, 0.1, 0.5];
        let coef4 = [0.3, -0.2, 1.0, 9.0, -0.4, 0.1, 0.5, 9.0]; // the 4th value must not matter
        let k3 = Kernel::new(&centres, &coef3, 3, 8.0, (0.9, 1.1)).unwrap();
        let k4 = Kernel::new(&centres, &coef4, 4, 8.0, (0.9, 1.1)).unwrap();
        let out = run(src(&r, None), band(&cols, &f, &dr, &weight, Some(k3)));
        let pixels: Vec<[usize; 2]> = (0..H * W).step_by(7).map(|i| [i % W, i / W]).collect();
        let mut got = vec![0f32; pixels.len()];
        probe(
            src(&r, None),
            band(&cols, &f, &dr, &weight, Some(k4)),
            &pixels,
            &mut got,
        )
        .unwrap();
        for (p, g) in pixels.iter().zip(&got) {
            assert_eq!(*g, out[p[1] * W + p[0]], "pixel {p:?}");
        }
        let bad = [[W, 0]];
        assert!(probe(src(&r, None), band(&cols, &f, &dr, &weight, None), &bad, &mut got[..1]).is_err());
    }

    #[test]
    fn bad_sizes_are_errors() {
        let r = range();
        let f = identity(&(0..W), (0.0, 0.0));
        let dr = vec![0f32; H * W];
        let weight = vec![1.0; W];
        let mut out = r.clone();
        for (cols, wlen, flen) in [
            (0..W + 1, W, H * W * 2),
            (3..3, W, H * W * 2),
            (0..W, W - 1, H * W * 2),
            (0..W, W, 10),
        ] {
            let outs = Outputs {
                range: &mut out,
                texture: None,
            };
            let b = band(&cols, &f[..flen], &dr, &weight[..wlen], None);
            assert!(compose(src(&r, None), b, outs).is_err());
        }
        let cols = 0..W;
        let k2 = Kernel::new(&[1.0, 1.0], &[1.0, 2.0], 2, 2.0, (1.0, 1.0)).unwrap();
        let outs = Outputs {
            range: &mut out,
            texture: None,
        };
        assert!(compose(src(&r, None), band(&cols, &f, &dr, &weight, Some(k2)), outs).is_err());
        let mut short = vec![0f32; 5];
        let outs = Outputs {
            range: &mut short,
            texture: None,
        };
        assert!(compose(src(&r, None), band(&cols, &f, &dr, &weight, None), outs).is_err());
    }
}
