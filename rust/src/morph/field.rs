//! The field `X -> X'` (and the attribute field) of docs/spec/morph-2d.md section 2, computed row-parallel.
//!
//! Per line pair, every quantity the kernel needs is an affine function of the destination
//! pixel `(x, y)`; its coefficients are computed once in f64 ([`LineAff`]). Per row and per
//! segment of [`SEG`] pixels the values at the segment start are evaluated in f64 and handed to
//! the f32 kernel (see `kernel.rs` for why). With `wrap_x` a line contributes through the copy
//! shifted by `k W` whose destination midpoint is nearest in x; inside one segment `k` changes
//! at most at two known columns, so a segment gets one "full" entry per line or a few
//! "partial" entries limited to lane ranges.

use super::kernel::{self, Attr, Consts, Entry, SegAcc, WeightMode, ALL_BLOCKS, LANE_BLOCK, SEG};
use super::pow::pow_table;
use super::{check_columns, checked_len, AttributeBuffers, LinePair, MorphParams};
use crate::error::{Error, Result};
use rayon::prelude::*;

/// `f(x, y) = cx * x + cy * y + c0`.
#[derive(Clone, Copy, Debug, Default)]
struct Aff {
    cx: f64,
    cy: f64,
    c0: f64,
}

impl Aff {
    fn scale_add(self, s: f64, o: Aff) -> Aff {
        Aff {
            cx: self.cx + s * o.cx,
            cy: self.cy + s * o.cy,
            c0: self.c0 + s * o.c0,
        }
    }
}

/// Affine coefficients of one line pair (copy k = 0), in pixel coordinates.
#[derive(Clone, Copy, Debug)]
struct LineAff {
    ea: Aff,
    eb: Aff,
    v: Aff,
    dx: Aff,
    dy: Aff,
    u: Aff,
    wc: f64,
    /// With wrap: first column using copy k = 0 and first column using k = +1 (columns before
    /// `k0_from` use k = -1). Fixed per line, so computed once (ceil/floor are libm calls on
    /// baseline x86_64).
    k0_from: i64,
    k1_from: i64,
}

fn line_aff(pair: &LinePair, prm: &MorphParams, mode: WeightMode, width: f64) -> LineAff {
    // k = -1 for x < mid - W/2, k = +1 for x > mid + W/2, else 0 (ties: k = 0).
    let mid_x = 0.5 * (pair.dst.p[0] + pair.dst.q[0]);
    let [sx, sy] = prm.pixel_scale;
    let (pmx, pmy) = (pair.dst.p[0] * sx, pair.dst.p[1] * sy);
    let (dmx, dmy) = (pair.dst.q[0] * sx - pmx, pair.dst.q[1] * sy - pmy);
    let lm = dmx.hypot(dmy);
    let (nx, ny) = (dmx / lm, dmy / lm);
    let along = Aff {
        cx: sx * nx,
        cy: sy * ny,
        c0: -(pmx * nx + pmy * ny),
    };
    let v = Aff {
        cx: -sx * ny,
        cy: sy * nx,
        c0: pmx * ny - pmy * nx,
    };
    let (qmx, qmy) = (pair.src.p[0] * sx, pair.src.p[1] * sy);
    let (emx, emy) = (pair.src.q[0] * sx - qmx, pair.src.q[1] * sy - qmy);
    let l2 = emx.hypot(emy);
    // X'_m = P'_m + along * d'_m / L + v * perp(d'_m) / L', back to pixels, minus X.
    let zero = Aff::default();
    let dx = zero.scale_add(emx / lm / sx, along).scale_add(-emy / l2 / sx, v);
    let dx = Aff {
        cx: dx.cx - 1.0,
        cy: dx.cy,
        c0: dx.c0 + qmx / sx,
    };
    let dy = zero.scale_add(emy / lm / sy, along).scale_add(emx / l2 / sy, v);
    let dy = Aff {
        cx: dy.cx,
        cy: dy.cy - 1.0,
        c0: dy.c0 + qmy / sy,
    };
    let wc = match mode {
        WeightMode::General => prm.b * prm.p * lm.log2(),
        WeightMode::Table => lm.powf(prm.p * prm.b),
        _ => lm.powf(prm.p),
    };
    LineAff {
        ea: zero.scale_add(-1.0, along),
        eb: Aff {
            c0: along.c0 - lm,
            ..along
        },
        v,
        dx,
        dy,
        u: zero.scale_add(1.0 / lm, along),
        wc,
        k0_from: (mid_x - 0.5 * width).ceil().clamp(-1e15, 1e15) as i64,
        k1_from: ((mid_x + 0.5 * width).floor() + 1.0).clamp(-1e15, 1e15) as i64,
    }
}

/// An upper bound of `a + dist` over all pixels and lines (metric bounding box diagonal of the
/// image and every destination endpoint, with the +-W copies under wrap), with margin.
fn den_max(height: usize, width: usize, pairs: &[LinePair], prm: &MorphParams) -> f64 {
    let shift = if prm.wrap_x { width as f64 } else { 0.0 };
    let (mut x0, mut x1, mut y0, mut y1) = (0.0f64, (width - 1) as f64, 0.0f64, (height - 1) as f64);
    for pr in pairs {
        for pt in [pr.dst.p, pr.dst.q] {
            x0 = x0.min(pt[0] - shift);
            x1 = x1.max(pt[0] + shift);
            y0 = y0.min(pt[1]);
            y1 = y1.max(pt[1]);
        }
    }
    let diag = ((x1 - x0) * prm.pixel_scale[0]).hypot((y1 - y0) * prm.pixel_scale[1]);
    (prm.a + diag) * 1.01 + 1.0
}

/// Check the parameters and the line pairs as [`field`] does, without computing anything: the
/// adaptive field runs it first so that its errors are the exact field's, and callers can check
/// arguments before they allocate.
///
/// Errors: invalid parameters ([`MorphParams::validate`]), a non-finite coordinate or a
/// zero-length line (the error names `dst_lines` or `src_lines` and the line).
pub fn validate(pairs: &[LinePair], params: &MorphParams) -> Result<()> {
    params.validate()?;
    check_pairs(pairs, params)
}

fn check_pairs(pairs: &[LinePair], prm: &MorphParams) -> Result<()> {
    for (i, pr) in pairs.iter().enumerate() {
        for (arg, s) in [("dst_lines", &pr.dst), ("src_lines", &pr.src)] {
            let all = [s.p[0], s.p[1], s.q[0], s.q[1]];
            if all.iter().any(|c| !c.is_finite()) {
                return Err(Error::invalid(
                    arg,
                    format!("line {i} has a non-finite coordinate: {all:?}"),
                ));
            }
            let d = [
                (s.q[0] - s.p[0]) * prm.pixel_scale[0],
                (s.q[1] - s.p[1]) * prm.pixel_scale[1],
            ];
            let len = d[0].hypot(d[1]);
            if !(len > 0.0 && len.is_finite()) {
                return Err(Error::invalid(
                    arg,
                    format!("line {i} has zero (or non-finite) length: P = Q = {:?}", s.p),
                ));
            }
        }
    }
    Ok(())
}

/// Fill `out` (`(height, width, 2)` row-major, source `(x, y)` per destination pixel) with the
/// Beier-Neely field of `pairs`, and, when `attributes` is given, its `out` with the attribute
/// field `(height, width, K)`.
///
/// Errors (never panics): invalid parameters, non-finite or zero-length lines, empty shape,
/// buffer sizes that do not match or overflow.
pub fn field(
    height: usize,
    width: usize,
    pairs: &[LinePair],
    params: &MorphParams,
    out: &mut [f32],
    attributes: Option<AttributeBuffers<'_>>,
) -> Result<()> {
    field_impl(height, width, 0..width, pairs, params, out, attributes, None)
}

/// The field of the `(height, width)` image (with `wrap_x`, x is periodic with period `width`)
/// on the columns `cols` only: `out` is `(height, cols.len(), 2)` and the attribute `out`
/// `(height, cols.len(), K)`. The values agree with [`field`]'s on those columns within float
/// rounding (the segments start at `cols.start`). Expression synthesis uses it for the columns
/// its angular falloff lets move.
pub fn field_columns(
    height: usize,
    width: usize,
    cols: std::ops::Range<usize>,
    pairs: &[LinePair],
    params: &MorphParams,
    out: &mut [f32],
    attributes: Option<AttributeBuffers<'_>>,
) -> Result<()> {
    check_columns(&cols, width)?;
    field_impl(height, width, cols, pairs, params, out, attributes, None)
}

/// Pixels per block of a row: the granularity of [`field_masked`].
pub const MASK_BLOCK: usize = LANE_BLOCK;

/// Number of [`MASK_BLOCK`]-pixel blocks per row of a `width`-pixel image.
pub fn blocks_per_row(width: usize) -> usize {
    width.div_ceil(MASK_BLOCK)
}

/// Like [`field`], but only the row blocks whose flag in `block_mask`
/// (`height * blocks_per_row(width)`, row-major) is set are computed; the other values of
/// `out` are left as the caller put them. Each computed value is bit-identical to [`field`]'s.
/// This is the refinement step of the adaptive field.
pub fn field_masked(
    height: usize,
    width: usize,
    pairs: &[LinePair],
    params: &MorphParams,
    out: &mut [f32],
    block_mask: &[bool],
) -> Result<()> {
    let need = height
        .checked_mul(blocks_per_row(width))
        .ok_or_else(|| Error::invalid("block_mask", "size overflows"))?;
    if block_mask.len() != need {
        return Err(Error::invalid(
            "block_mask",
            format!(
                "has {} flags, ({height}, {}) needed",
                block_mask.len(),
                blocks_per_row(width)
            ),
        ));
    }
    field_impl(height, width, 0..width, pairs, params, out, None, Some(block_mask))
}

/// Rows per rayon task at most. Without a bound rayon's adaptive splitter stops at about
/// `H / (2 * threads)` rows per leaf on a thread that was not stolen from (two halvings for two
/// threads, so 256-row leaves at H = 1024), and a thread that finishes first cannot take over
/// a leaf the other has started: any difference in speed between the cores (another process, a
/// late wake-up, rows near the lines costing more with general b) then leaves one core idle for
/// up to a quarter of the work. Four rows of a 1024-wide field are still ~0.1 ms of work, far
/// above the cost of a task. The result does not depend on the split (each row is computed by
/// one thread, in a fixed order).
const ROWS_PER_TASK: usize = 4;

#[allow(clippy::too_many_arguments)]
fn field_impl(
    height: usize,
    width: usize,
    cols: std::ops::Range<usize>,
    pairs: &[LinePair],
    params: &MorphParams,
    out: &mut [f32],
    attributes: Option<AttributeBuffers<'_>>,
    mask: Option<&[bool]>,
) -> Result<()> {
    params.validate()?;
    if height == 0 || width == 0 {
        return Err(Error::invalid(
            "shape",
            format!("must be non-empty, got ({height}, {width})"),
        ));
    }
    let ncols = cols.len();
    let n_out = checked_len("shape", &[height, ncols, 2])?;
    if out.len() != n_out {
        return Err(Error::invalid(
            "out",
            format!("has {} values, ({height}, {ncols}, 2) needs {n_out}", out.len()),
        ));
    }
    check_pairs(pairs, params)?;
    if let Some(at) = &attributes {
        let need_in = checked_len("attributes", &[pairs.len(), 2, at.count])?;
        if at.count == 0 || at.values.len() != need_in {
            return Err(Error::invalid(
                "attributes",
                format!(
                    "must be (N, 2, K) with K >= 1 and N = {}, got {} values for K = {}",
                    pairs.len(),
                    at.values.len(),
                    at.count
                ),
            ));
        }
        if let Some(pos) = at.values.iter().position(|v| !v.is_finite()) {
            return Err(Error::invalid("attributes", format!("value {pos} is not finite")));
        }
        let need_out = checked_len("shape", &[height, ncols, at.count])?;
        if at.out.len() != need_out {
            return Err(Error::invalid(
                "values_out",
                format!("has {} values, needs {need_out}", at.out.len()),
            ));
        }
    }
    let mut mode = WeightMode::for_b(params.b);
    let pow = if mode == WeightMode::General {
        pow_table(params.b, params.a, den_max(height, width, pairs, params))
    } else {
        None
    };
    if pow.is_some() {
        mode = WeightMode::Table;
    }
    let f15 = 1.5f64.powf(-params.b);
    let lines: Vec<LineTemplate> = pairs
        .iter()
        .enumerate()
        .map(|(i, p)| LineTemplate::new(&line_aff(p, params, mode, width as f64), f15, i as u32))
        .collect();
    let ctx = Ctx {
        lines: &lines,
        consts: Consts {
            a: params.a as f32,
            b: params.b as f32,
            mode,
            pow,
            level: crate::simd::level_for(crate::simd::Family::MorphField),
        },
        width,
        cols: cols.clone(),
        wrap: params.wrap_x,
        mask,
    };
    match attributes {
        None => out
            .par_chunks_mut(2 * ncols)
            .enumerate()
            .with_max_len(ROWS_PER_TASK)
            .for_each_init(|| Scratch::new(0), |s, (y, row)| ctx.row(y, row, None, s)),
        Some(at) => {
            let k = at.count;
            let values = at.values;
            out.par_chunks_mut(2 * ncols)
                .zip(at.out.par_chunks_mut(k * ncols))
                .enumerate()
                .with_max_len(ROWS_PER_TASK)
                .for_each_init(
                    || Scratch::new(k),
                    |s, (y, (row, vrow))| ctx.row(y, row, Some((Attr { values, k }, vrow)), s),
                )
        }
    }
    Ok(())
}

struct Ctx<'a> {
    lines: &'a [LineTemplate],
    consts: Consts,
    width: usize,
    /// The columns computed; `row` slices hold exactly these.
    cols: std::ops::Range<usize>,
    wrap: bool,
    /// Row-major block flags (full-width fields only): compute only the flagged segments (adaptive refinement).
    mask: Option<&'a [bool]>,
}

struct Scratch {
    full: Vec<Entry>,
    partial: Vec<Entry>,
    /// Each line's `cy y + c0` of its six values on the current row.
    at_row: Vec<[f64; 8]>,
    /// The segment's output pixels.
    fxy: [[f32; 2]; SEG],
    acc: SegAcc,
}

impl Scratch {
    fn new(k: usize) -> Self {
        Scratch {
            full: Vec::new(),
            partial: Vec::new(),
            at_row: Vec::new(),
            fxy: [[0.0; 2]; SEG],
            acc: SegAcc::new(k),
        }
    }
}

/// What a line's entries share, whatever the row and segment: the x-slopes and constants of
/// the entry, and the coefficients of its six affine values (`ea, eb, v, dx, dy, u`, padded to
/// 8: one vector). An entry's values at a segment start are `cx xs + (cy y + c0)`, the same
/// operations as evaluating each affine function there; `cy y + c0` is computed once per row.
struct LineTemplate {
    base: Entry,
    cx: [f64; 8],
    cy: [f64; 8],
    c0: [f64; 8],
    k0_from: i64,
    k1_from: i64,
}

impl LineTemplate {
    fn new(l: &LineAff, f15: f64, line: u32) -> Self {
        let z = Aff::default();
        let fs = [l.ea, l.eb, l.v, l.dx, l.dy, l.u, z, z];
        LineTemplate {
            base: Entry {
                dea: l.ea.cx as f32,
                deb: l.eb.cx as f32,
                dv: l.v.cx as f32,
                ddx: l.dx.cx as f32,
                ddy: l.dy.cx as f32,
                du: l.u.cx as f32,
                wc: l.wc as f32,
                wc15: (l.wc * f15) as f32,
                line,
                ..Entry::default()
            },
            cx: fs.map(|f| f.cx),
            cy: fs.map(|f| f.cy),
            c0: fs.map(|f| f.c0),
            k0_from: l.k0_from,
            k1_from: l.k1_from,
        }
    }

    /// `cy y + c0` of the six values on row `y`.
    #[inline(always)]
    fn at_row(&self, y: f64) -> [f64; 8] {
        std::array::from_fn(|i| self.cy[i] * y + self.c0[i])
    }

    /// The entry for the segment starting at column `xs` (of the line's copy shifted so that
    /// this is its column), applying to offsets `lo..hi`; `at_row` from [`Self::at_row`].
    #[inline(always)]
    fn entry(&self, at_row: &[f64; 8], xs: f64, lo: usize, hi: usize) -> Entry {
        let v: [f32; 8] = std::array::from_fn(|i| (self.cx[i] * xs + at_row[i]) as f32);
        let mut e = self.base;
        [e.ea, e.eb, e.v, e.dx, e.dy, e.u] = [v[0], v[1], v[2], v[3], v[4], v[5]];
        (e.lo, e.hi) = (lo as f32, hi as f32);
        e
    }
}

/// `X + sum w D / sum w` of every lane of a segment starting at column `xs` of row `y` (the
/// pixel itself where the weights sum to zero or overflow), in f64 then rounded. Written
/// without branches so that it vectorises in the row compiled for the SIMD level (division is
/// exact at every width: the same bits).
#[inline(always)]
fn finish_lanes(acc: &SegAcc, xs: f64, y: f64, out: &mut [[f32; 2]; SEG]) {
    for (o, px) in out.iter_mut().enumerate() {
        let sw = acc.w[o];
        let ok = sw > 0.0 && sw.is_finite();
        let x = xs + o as f64;
        let fx = x + acc.sx[o] / sw;
        let fy = y + acc.sy[o] / sw;
        *px = [if ok { fx } else { x } as f32, if ok { fy } else { y } as f32];
    }
}

type RowAttr<'a, 'b> = Option<(Attr<'a>, &'b mut [f32])>;

impl Ctx<'_> {
    /// One row of the field: the per-segment entries and the final division are scalar or
    /// auto-vectorised f64 code, compiled for the SIMD level (multiversioning: Rust does not
    /// contract `a * b + c`, so the same bits at every level); the kernel dispatches on its own.
    fn row(&self, y: usize, row: &mut [f32], attr: RowAttr<'_, '_>, s: &mut Scratch) {
        use crate::simd::Level;
        #[cfg(target_arch = "x86_64")]
        match self.consts.level {
            // SAFETY: the level was detected (`simd::level_for` never returns one the CPU lacks).
            Level::Avx512 => return unsafe { self.row_avx512(y, row, attr, s) },
            // SAFETY: as above.
            Level::Avx2 => return unsafe { self.row_avx2(y, row, attr, s) },
            Level::Portable => {}
        }
        self.row_body(y, row, attr, s)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,fma")]
    unsafe fn row_avx512(&self, y: usize, row: &mut [f32], attr: RowAttr<'_, '_>, s: &mut Scratch) {
        self.row_body(y, row, attr, s)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn row_avx2(&self, y: usize, row: &mut [f32], attr: RowAttr<'_, '_>, s: &mut Scratch) {
        self.row_body(y, row, attr, s)
    }

    #[inline(always)]
    fn row_body(&self, y: usize, row: &mut [f32], mut attr: RowAttr<'_, '_>, s: &mut Scratch) {
        let w = self.width;
        let wf = w as f64;
        let yf = y as f64;
        let (c0, c1) = (self.cols.start, self.cols.end);
        let nblk = (c1 - c0).div_ceil(MASK_BLOCK);
        s.at_row.clear();
        s.at_row.extend(self.lines.iter().map(|l| l.at_row(yf)));
        for xs in (c0..c1).step_by(SEG) {
            // the segment's blocks to compute (all without a mask)
            let blocks = match self.mask {
                None => ALL_BLOCKS,
                Some(m) => {
                    let b0 = y * nblk + (xs - c0) / MASK_BLOCK;
                    (0..SEG / MASK_BLOCK)
                        .filter(|b| (xs - c0) / MASK_BLOCK + b < nblk && m.get(b0 + b).copied().unwrap_or(false))
                        .fold(0u8, |acc, b| acc | (1 << b))
                }
            };
            if blocks == 0 {
                continue;
            }
            s.full.clear();
            s.partial.clear();
            let xsf = xs as f64;
            for (l, r) in self.lines.iter().zip(&s.at_row) {
                if !self.wrap {
                    s.full.push(l.entry(r, xsf, 0, SEG));
                    continue;
                }
                // k = -1 for x < mid - W/2, k = +1 for x > mid + W/2, else 0 (ties: k = 0).
                let lo0 = (l.k0_from - xs as i64).clamp(0, SEG as i64) as usize;
                let hi0 = ((l.k1_from - xs as i64).clamp(0, SEG as i64) as usize).max(lo0);
                for (k, lo, hi) in [(-1.0, 0, lo0), (0.0, lo0, hi0), (1.0, hi0, SEG)] {
                    if lo >= hi {
                        continue;
                    }
                    let e = l.entry(r, xsf - k * wf, lo, hi);
                    if lo == 0 && hi == SEG {
                        s.full.push(e);
                    } else {
                        s.partial.push(e);
                    }
                }
            }
            kernel::segment(
                self.consts,
                &s.full,
                &s.partial,
                attr.as_ref().map(|(a, _)| *a),
                &mut s.acc,
                blocks,
            );
            finish_lanes(&s.acc, xs as f64, yf, &mut s.fxy);
            let n = SEG.min(c1 - xs);
            let j0 = xs - c0;
            if blocks == ALL_BLOCKS && attr.is_none() {
                if let (Some(dst), Some(src)) = (row.get_mut(2 * j0..2 * (j0 + n)), s.fxy.get(..n)) {
                    dst.copy_from_slice(src.as_flattened());
                }
                continue;
            }
            for o in (0..n).filter(|o| (blocks >> (o / MASK_BLOCK)) & 1 == 1) {
                let j = xs - c0 + o; // index within the computed columns
                if let (Some(px), Some(f)) = (row.get_mut(2 * j..2 * j + 2), s.fxy.get(o)) {
                    px.copy_from_slice(f);
                }
                if let Some((at, vrow)) = attr.as_mut() {
                    let sw = s.acc.w[o];
                    let ok = sw > 0.0 && sw.is_finite();
                    for kk in 0..at.k {
                        let val = if ok { s.acc.attrs[kk * SEG + o] / sw } else { 0.0 };
                        if let Some(dst) = vrow.get_mut(j * at.k + kk) {
                            *dst = val as f32;
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod columns_tests {
    use super::super::Segment;
    use super::*;

    fn pairs() -> Vec<LinePair> {
        // one line crossing the seam, two ordinary ones
        let mk = |p: [f64; 2], q: [f64; 2], s: [f64; 2]| LinePair {
            dst: Segment::new(p, q),
            src: Segment::new([p[0] + s[0], p[1] + s[1]], [q[0] + s[0], q[1] + s[1]]),
        };
        vec![
            mk([195.0, 10.0], [205.0, 30.0], [2.0, -1.0]),
            mk([40.0, 50.0], [70.0, 55.0], [-3.0, 2.0]),
            mk([120.0, 20.0], [125.0, 70.0], [1.5, 1.0]),
        ]
    }

    #[test]
    fn columns_agree_with_the_full_field() {
        let (h, w) = (80usize, 200usize);
        let prm = MorphParams {
            a: 2.0,
            wrap_x: true,
            pixel_scale: [1.3, 0.8],
            ..MorphParams::default()
        };
        let lp = pairs();
        let vals: Vec<f32> = (0..lp.len() * 2).map(|i| i as f32 * 0.5 - 1.0).collect();
        let mut full = vec![0f32; h * w * 2];
        let mut full_v = vec![0f32; h * w];
        let at = AttributeBuffers {
            values: &vals,
            count: 1,
            out: &mut full_v,
        };
        field(h, w, &lp, &prm, &mut full, Some(at)).unwrap();
        for cols in [0..w, 7..150, 130..200, 199..200] {
            let n = cols.len();
            let mut part = vec![0f32; h * n * 2];
            let mut part_v = vec![0f32; h * n];
            let at = AttributeBuffers {
                values: &vals,
                count: 1,
                out: &mut part_v,
            };
            field_columns(h, w, cols.clone(), &lp, &prm, &mut part, Some(at)).unwrap();
            for y in 0..h {
                for (j, x) in cols.clone().enumerate() {
                    for c in 0..2 {
                        let (a, b) = (part[(y * n + j) * 2 + c], full[(y * w + x) * 2 + c]);
                        assert!((a - b).abs() < 1e-3, "({y}, {x}, {c}): {a} vs {b}");
                    }
                    assert!((part_v[y * n + j] - full_v[y * w + x]).abs() < 1e-4);
                }
            }
        }
    }

    #[test]
    fn bad_column_ranges_are_errors() {
        let prm = MorphParams::default();
        let lp = pairs();
        let mut out = vec![0f32; 10 * 5 * 2];
        assert!(field_columns(10, 200, 5..5, &lp, &prm, &mut out, None).is_err());
        assert!(field_columns(10, 200, 198..203, &lp, &prm, &mut out, None).is_err());
        assert!(field_columns(10, 200, 0..5, &lp, &prm, &mut out[..99], None).is_err());
        assert!(field_columns(10, 200, 0..5, &lp, &prm, &mut out, None).is_ok());
    }
}
