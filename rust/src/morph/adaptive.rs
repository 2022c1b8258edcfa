//! The adaptive field: exact on a coarse grid, interpolated where that is within a tolerance,
//! exact again where it is not (Python `faceexpr.morph.field(..., tolerance=)`).
//!
//! 1. The exact field is evaluated on a coarse grid of spacing `s` (the kernel on lines scaled by
//!    `1/s` with the pixel scale times `s`: the metric geometry, hence the weights, are the same,
//!    so these are exact samples of the full-resolution field).
//! 2. The displacement (source minus destination, continuous across the seam) is interpolated
//!    bilinearly to every pixel.
//! 3. Each `s x s` tile is checked against exact values at its centre and its four edge midpoints
//!    (three more coarse grids, offset by half a tile). Tiles whose check error exceeds a quarter
//!    of the tolerance, and their neighbours, are marked. Why a quarter: between two samples the
//!    error of linear interpolation of a smooth (quadratic) stretch peaks at the midpoint, and
//!    for a crease (the field bends sharply along every line: the distance is `|v|` there) the
//!    midpoint error is at least half the peak; a midpoint check below tol/4 bounds the peak by
//!    tol/2 in either model, leaving margin for the second dimension.
//! 4. The row blocks (16 pixels) holding a marked tile are recomputed exactly ([`field_masked`]).
//!
//! The guarantee is the check, not a proof: the tests compare against the exact field on every
//! input they draw, and the benchmark reports the maximum error beside the speed-up.

use super::field::{blocks_per_row, field, field_masked, validate, MASK_BLOCK};
use super::{checked_len, LinePair, MorphParams, Segment};
use crate::error::{Error, Result};
use rayon::prelude::*;

/// What the adaptive evaluation did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptiveStats {
    /// Coarse grid spacing in pixels (1: the exact field was computed everywhere).
    pub spacing: usize,
    /// Fraction of the row blocks recomputed exactly.
    pub refined: f64,
    /// Fraction of the tiles the check marked (with their neighbours).
    pub marked: f64,
}

fn spacing(width: usize, wrap: bool) -> usize {
    [8, 4, 2]
        .into_iter()
        .find(|s| !wrap || width.is_multiple_of(*s))
        .unwrap_or(1)
}

/// A coarse displacement grid: `(rows, cols, 2)` full-resolution pixels.
struct Coarse {
    rows: usize,
    cols: usize,
    wrap: bool,
    d: Vec<f32>,
}

impl Coarse {
    /// Exact displacement at the points `(j s + ox, i s + oy)`.
    fn exact(h: usize, w: usize, pairs: &[LinePair], prm: &MorphParams, s: usize, off: [f64; 2]) -> Result<Self> {
        let sf = s as f64;
        let rows = (h - 1) / s + 2;
        let cols = if prm.wrap_x { w / s } else { (w - 1) / s + 2 };
        let scale = |p: [f64; 2]| [(p[0] - off[0]) / sf, (p[1] - off[1]) / sf];
        let seg = |g: &Segment| Segment::new(scale(g.p), scale(g.q));
        let scaled: Vec<LinePair> = pairs
            .iter()
            .map(|l| LinePair {
                dst: seg(&l.dst),
                src: seg(&l.src),
            })
            .collect();
        let coarse_prm = MorphParams {
            pixel_scale: [prm.pixel_scale[0] * sf, prm.pixel_scale[1] * sf],
            ..*prm
        };
        let mut d = vec![0f32; checked_len("shape", &[rows, cols, 2])?];
        field(rows, cols, &scaled, &coarse_prm, &mut d, None)?;
        d.par_chunks_mut(2 * cols).enumerate().for_each(|(i, row)| {
            for (j, px) in row.chunks_exact_mut(2).enumerate() {
                px[0] = (px[0] - j as f32) * s as f32;
                px[1] = (px[1] - i as f32) * s as f32;
            }
        });
        Ok(Coarse {
            rows,
            cols,
            wrap: prm.wrap_x,
            d,
        })
    }

    /// The coarse row at full-resolution row `y` (vertical interpolation between coarse rows
    /// `y / s` and `y / s + 1`) into `v` (`2 * (cols + 1)`: the last column repeats the first
    /// with wrap, the previous one without), so that a pixel needs one horizontal lerp.
    fn row_between(&self, y: usize, s: usize, v: &mut [f32]) {
        let i0 = (y / s).min(self.rows - 1);
        let i1 = (i0 + 1).min(self.rows - 1);
        let ty = (y % s) as f32 / s as f32;
        let (r0, r1) = (
            &self.d[2 * i0 * self.cols..2 * (i0 + 1) * self.cols],
            &self.d[2 * i1 * self.cols..2 * (i1 + 1) * self.cols],
        );
        for ((o, a), b) in v.iter_mut().zip(r0).zip(r1) {
            *o = a + ty * (b - a);
        }
        let last = if self.wrap { 0 } else { self.cols - 1 };
        let (head, tail) = v.split_at_mut(2 * self.cols);
        tail[..2].copy_from_slice(&head[2 * last..2 * last + 2]);
    }

    /// Bilinear sample at fractional coarse `(x, y)`: x periodic with wrap, else clamped; y clamped.
    #[inline]
    fn at(&self, x: f64, y: f64) -> [f32; 2] {
        let yc = y.clamp(0.0, (self.rows - 1) as f64);
        let y0 = (yc as usize).min(self.rows.saturating_sub(2));
        let ty = (yc - y0 as f64) as f32;
        let y1 = (y0 + 1).min(self.rows - 1);
        let (x0, x1, tx) = if self.wrap {
            let xm = x.rem_euclid(self.cols as f64);
            let x0 = (xm as usize).min(self.cols - 1);
            (x0, (x0 + 1) % self.cols, (xm - x0 as f64) as f32)
        } else {
            let xc = x.clamp(0.0, (self.cols - 1) as f64);
            let x0 = (xc as usize).min(self.cols.saturating_sub(2));
            (x0, (x0 + 1).min(self.cols - 1), (xc - x0 as f64) as f32)
        };
        let v = |i: usize, j: usize, c: usize| self.d.get((i * self.cols + j) * 2 + c).copied().unwrap_or(0.0);
        let mut out = [0f32; 2];
        for (c, o) in out.iter_mut().enumerate() {
            let top = v(y0, x0, c) + tx * (v(y0, x1, c) - v(y0, x0, c));
            let bot = v(y1, x0, c) + tx * (v(y1, x1, c) - v(y1, x0, c));
            *o = top + ty * (bot - top);
        }
        out
    }
}

/// Where a tile is checked, as fractions of the tile: its centre and edge midpoints.
const CHECKS: [[f64; 2]; 3] = [[0.5, 0.5], [0.5, 0.0], [0.0, 0.5]];

/// Per-tile check errors `(ht, wt)`: the largest interpolation error at the check points of
/// `checks` (fractions of a tile) that touch the tile.
#[allow(clippy::too_many_arguments)]
fn tile_errors(
    h: usize,
    w: usize,
    pairs: &[LinePair],
    prm: &MorphParams,
    s: usize,
    base: &Coarse,
    checks: &[[f64; 2]],
) -> Result<(Vec<f32>, usize, usize)> {
    let (ht, wt) = (h.div_ceil(s), w.div_ceil(s));
    let mut err = vec![0f32; ht * wt];
    for &[fx, fy] in checks {
        let exact = Coarse::exact(h, w, pairs, prm, s, [fx * s as f64, fy * s as f64])?;
        let e: Vec<f32> = (0..exact.rows * exact.cols)
            .into_par_iter()
            .map(|k| {
                let (i, j) = (k / exact.cols, k % exact.cols);
                let got = base.at(j as f64 + fx, i as f64 + fy);
                let want = [exact.d[2 * k], exact.d[2 * k + 1]];
                (got[0] - want[0]).abs().max((got[1] - want[1]).abs())
            })
            .collect();
        // a check point counts for every tile it touches: an interior point for its tile, an
        // edge point for the tiles on both sides of the edge
        let rows: &[isize] = if fy == 0.0 { &[-1, 0] } else { &[0] };
        let cols: &[isize] = if fx == 0.0 { &[-1, 0] } else { &[0] };
        for (k, ek) in e.iter().enumerate() {
            let (i, j) = ((k / exact.cols) as isize, (k % exact.cols) as isize);
            for di in rows {
                for dj in cols {
                    let ti = i + di;
                    let tj = if prm.wrap_x {
                        (j + dj).rem_euclid(wt as isize)
                    } else {
                        j + dj
                    };
                    if ti >= 0 && (ti as usize) < ht && tj >= 0 && (tj as usize) < wt {
                        let t = &mut err[ti as usize * wt + tj as usize];
                        *t = t.max(*ek);
                    }
                }
            }
        }
    }
    Ok((err, ht, wt))
}

/// Marked tiles dilated by one tile (periodic in x with wrap).
fn marked_tiles(err: &[f32], ht: usize, wt: usize, limit: f32, wrap: bool) -> Vec<bool> {
    let bad = |i: isize, j: isize| -> bool {
        if i < 0 || i >= ht as isize {
            return false;
        }
        let j = if wrap {
            j.rem_euclid(wt as isize)
        } else if j < 0 || j >= wt as isize {
            return false;
        } else {
            j
        };
        err[i as usize * wt + j as usize] > limit
    };
    (0..ht * wt)
        .map(|k| {
            let (i, j) = ((k / wt) as isize, (k % wt) as isize);
            [(0, 0), (-1, 0), (1, 0), (0, -1), (0, 1)]
                .iter()
                .any(|(di, dj)| bad(i + di, j + dj))
        })
        .collect()
}

/// Fill `out` (`(height, width, 2)`) with a field within about `tolerance` pixels of [`field`]'s
/// (see the module docs). Errors as [`field`], and for a tolerance that is not finite and > 0.
pub fn field_adaptive(
    height: usize,
    width: usize,
    pairs: &[LinePair],
    params: &MorphParams,
    tolerance: f64,
    out: &mut [f32],
) -> Result<AdaptiveStats> {
    if !(tolerance.is_finite() && tolerance > 0.0) {
        return Err(Error::invalid(
            "tolerance",
            format!("must be finite and > 0 pixels, got {tolerance}"),
        ));
    }
    validate(pairs, params)?;
    let n_out = checked_len("shape", &[height, width, 2])?;
    let s = spacing(width, params.wrap_x);
    if s == 1 || height < 2 * s || width < 2 * s {
        field(height, width, pairs, params, out, None)?;
        return Ok(AdaptiveStats {
            spacing: 1,
            refined: 1.0,
            marked: 1.0,
        });
    }
    if out.len() != n_out {
        return Err(Error::invalid(
            "out",
            format!("has {} values, ({height}, {width}, 2) needs {n_out}", out.len()),
        ));
    }
    let base = Coarse::exact(height, width, pairs, params, s, [0.0, 0.0])?;
    let (err, ht, wt) = tile_errors(height, width, pairs, params, s, &base, &CHECKS)?;
    let marked = marked_tiles(&err, ht, wt, (0.25 * tolerance) as f32, params.wrap_x);
    let nseg = blocks_per_row(width);
    let mut seg_mask = vec![false; height * nseg];
    out.par_chunks_mut(2 * width)
        .zip(seg_mask.par_chunks_mut(nseg))
        .enumerate()
        .for_each_init(
            || vec![0f32; 2 * (base.cols + 1)],
            |v, (y, (row, segs))| {
                base.row_between(y, s, v);
                let tiles = &marked[(y / s) * wt..(y / s + 1) * wt];
                let inv_s = 1.0 / s as f32;
                for (x, px) in row.chunks_exact_mut(2).enumerate() {
                    let (j, tx) = (x / s, (x % s) as f32 * inv_s);
                    if let Some(c) = v.get(2 * j..2 * j + 4) {
                        px[0] = x as f32 + (c[0] + tx * (c[2] - c[0]));
                        px[1] = y as f32 + (c[1] + tx * (c[3] - c[1]));
                    }
                    if tiles[j.min(wt - 1)] {
                        segs[x / MASK_BLOCK] = true;
                    }
                }
            },
        );
    let refined = seg_mask.iter().filter(|&&m| m).count() as f64 / seg_mask.len() as f64;
    if refined > 0.0 {
        field_masked(height, width, pairs, params, out, &seg_mask)?;
    }
    let marked = marked.iter().filter(|&&m| m).count() as f64 / marked.len() as f64;
    Ok(AdaptiveStats {
        spacing: s,
        refined,
        marked,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lines(n: usize, h: f64, w: f64) -> Vec<LinePair> {
        (0..n)
            .map(|i| {
                let t = i as f64 / n as f64;
                let p = [w * (0.15 + 0.7 * t), h * (0.2 + 0.6 * (t * 7.0).sin().abs())];
                let q = [
                    p[0] + 0.08 * w * (t * 5.0).cos(),
                    p[1] + 0.08 * h * (t * 3.0).sin() + 3.0,
                ];
                let j = [0.03 * w * (t * 11.0).sin(), 0.03 * h * (t * 13.0).cos()];
                LinePair {
                    dst: Segment::new(p, q),
                    src: Segment::new([p[0] + j[0], p[1] + j[1]], [q[0] - j[1], q[1] + j[0]]),
                }
            })
            .collect()
    }

    #[test]
    fn within_tolerance_of_the_exact_field() {
        for (h, w, wrap, b, tol) in [
            (200, 256, true, 2.0, 0.25),
            (150, 190, false, 1.3, 1.0),
            (64, 96, true, 0.5, 0.5),
        ] {
            let prm = MorphParams {
                b,
                wrap_x: wrap,
                ..MorphParams::default()
            };
            let lp = lines(4, h as f64, w as f64);
            let mut exact = vec![0f32; h * w * 2];
            field(h, w, &lp, &prm, &mut exact, None).unwrap();
            let mut approx = vec![0f32; h * w * 2];
            let st = field_adaptive(h, w, &lp, &prm, tol, &mut approx).unwrap();
            assert!(st.spacing > 1, "{st:?}");
            let err = exact
                .iter()
                .zip(&approx)
                .map(|(a, b)| (a - b).abs())
                .fold(0f32, f32::max);
            assert!(err as f64 <= tol, "({h}, {w}, wrap {wrap}, b {b}): {err} > {tol}");
        }
    }

    #[test]
    fn a_single_short_line_leaves_most_of_the_image_interpolated() {
        let prm = MorphParams::default();
        let lp = vec![LinePair {
            dst: Segment::new([100.0, 100.0], [120.0, 104.0]),
            src: Segment::new([102.0, 99.0], [121.0, 106.0]),
        }];
        let (h, w) = (256, 512);
        let mut out = vec![0f32; h * w * 2];
        let st = field_adaptive(h, w, &lp, &prm, 0.25, &mut out).unwrap();
        assert!(st.refined < 0.5, "{st:?}");
        let mut exact = vec![0f32; h * w * 2];
        field(h, w, &lp, &prm, &mut exact, None).unwrap();
        let err = exact.iter().zip(&out).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        assert!(err <= 0.25 && out != exact, "{err}"); // interpolated, and within tolerance
    }

    #[test]
    fn bad_tolerance_and_tiny_images() {
        let prm = MorphParams::default();
        let lp = lines(3, 40.0, 40.0);
        let mut out = vec![0f32; 40 * 40 * 2];
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(field_adaptive(40, 40, &lp, &prm, bad, &mut out).is_err());
        }
        let mut small = vec![0f32; 10 * 12 * 2];
        let st = field_adaptive(10, 12, &lp, &prm, 0.5, &mut small).unwrap();
        assert_eq!(st.spacing, 1); // too small to tile: exact
        assert!(field_adaptive(40, 40, &lp, &prm, 0.5, &mut out[..10]).is_err());
    }
}
