//! The 3-D feature-line field: Beier & Neely's weighted line-pair rule (SIGGRAPH 1992, eqs. 2-4)
//! with segments, points and displacements in 3-D, each segment carrying a frame (its direction
//! and the surface normal there) in the manner of Lerios, Garfinkle & Levoy's feature-based
//! volume metamorphosis (SIGGRAPH 1995). The contract is `docs/spec/feature-lines-3d.md`.
//!
//! For a point `X` and a line pair (from-segment `P Q` with unit normal `n`, to-segment `P' Q'`):
//!
//! ```text
//! d = Q - P, L = |d|, t = d / L, n_perp = normalise(n - (n.t) t), b = n_perp x t
//! u = (X - P).d / L^2,   s = (X - P).n_perp,   h = (X - P).b
//! X'_i = P' + u d' + s n' + h b'        (n' = minimal rotation of n_perp taking t to t', b' = n' x t')
//! dist = sqrt(s^2 + h^2) if 0 <= u <= 1, |X - P| if u < 0, |X - Q| if u > 1
//! w_i  = (L^p / (a + dist))^b
//! D(X) = sum_i w_i (X'_i - X) / sum_i w_i
//! ```
//!
//! With every point and segment in the plane z = 0 and `n = +z`, `b = z x t` is the 2-D
//! `perp(d) / |d|` of [`crate::morph`], so the field equals the 2-D one (the from-segments playing
//! the 2-D destination lines). The per-line constants are computed in f64 and the kernel runs in
//! f32 (the points and the output are f32; twice the SIMD lanes of f64, and the sum is taken in
//! the difference form `X'_i - X = (P' - P) + u (d' - d) + s (n' - n) + h (b' - b)`, so identical
//! segments give exactly zero and the rounding scales with the move: about 1e-6 of it, measured
//! against the f64 kernel on a face, 3e-6 mm for a 5 mm move); points are processed in parallel
//! chunks, each point summing its lines in index order, so the result is bit-identical for any
//! number of threads.

use crate::error::{Error, Result};
use crate::simd::{self, Family, Level};
use glam::DVec3;
use rayon::prelude::*;

/// One line pair: the segment where a feature is (`from`), where it goes (`to`), and the surface
/// normal at the `from` segment (any length > 0, not parallel to the segment). `tracked` lines
/// count for the nearest-line distance the kernel reports (synthesis tracks the lines that move,
/// so its falloff follows the moving features, not the stationary anchors).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinePair3 {
    pub from: [[f64; 3]; 2],
    pub to: [[f64; 3]; 2],
    pub normal: [f64; 3],
    pub tracked: bool,
}

/// Beier-Neely parameters (`a` in the points' length unit, mm for scans).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params3 {
    pub a: f64,
    pub b: f64,
    pub p: f64,
}

impl Default for Params3 {
    fn default() -> Self {
        Params3 { a: 1.0, b: 2.0, p: 0.5 }
    }
}

impl Params3 {
    /// The same ranges as the 2-D field: `a > 0`, `0 <= p <= 1`, `0.5 <= b <= 2`.
    pub fn validate(&self) -> Result<()> {
        crate::morph::check_weight_params(self.a, self.b, self.p)
    }
}

/// Per-line constants, computed once in f64 and rounded to the f32 the kernel runs in.
#[derive(Clone, Copy, Debug)]
struct Prepared {
    p: V3,
    /// `d / L^2`, so `u = (X - P) . d_over_l2`
    d_over_l2: V3,
    d: V3,
    n: V3,
    bn: V3,
    /// The frame's change, to-segment minus from-segment: `X' - X = dp + u dd + s dn + h db`
    /// (since `X - P = u d + s n + h bn`), so identical segments give exactly 0 and the
    /// rounding scales with the move, not with the coordinates.
    dp: V3,
    dd: V3,
    dn: V3,
    db: V3,
    /// `L^p`
    len_p: f32,
    /// 0 for a tracked line, +inf otherwise: `min(near, dist + untracked)` skips untracked lines
    /// without a branch.
    untracked: f32,
}

/// A 3-vector of the f32 kernel.
#[derive(Clone, Copy, Debug)]
struct V3 {
    x: f32,
    y: f32,
    z: f32,
}

impl V3 {
    fn of(v: DVec3) -> V3 {
        V3 {
            x: v.x as f32,
            y: v.y as f32,
            z: v.z as f32,
        }
    }
}

fn vec3(a: [f64; 3]) -> DVec3 {
    DVec3::from_array(a)
}

/// Rotate `v` by the smallest rotation taking unit `t` to unit `t2` (Rodrigues; parallel
/// transport of the frame along the change of direction). A reversal (`t2 = -t`) has no smallest
/// rotation: `v` is then only re-orthogonalised against `t2`.
fn minimal_rotation(t: DVec3, t2: DVec3, v: DVec3) -> DVec3 {
    if t == t2 {
        // no rotation: `v` itself (the formula would scale it by `t . t`, 1 only up to rounding,
        // and an unmoved line must give exactly zero)
        return v;
    }
    let c = t.dot(t2);
    let k = t.cross(t2);
    if 1.0 + c < 1e-12 {
        return (v - v.dot(t2) * t2).normalize_or_zero();
    }
    v * c + k.cross(v) + k * (k.dot(v) / (1.0 + c))
}

fn prepare(i: usize, lp: &LinePair3, params: &Params3) -> Result<Prepared> {
    let vals = lp.from.iter().chain(lp.to.iter()).flatten().chain(lp.normal.iter());
    if vals.into_iter().any(|v| !v.is_finite()) {
        return Err(Error::invalid("lines", format!("line {i} has a non-finite coordinate")));
    }
    let (p, q) = (vec3(lp.from[0]), vec3(lp.from[1]));
    let (p2, q2) = (vec3(lp.to[0]), vec3(lp.to[1]));
    let (d, d2) = (q - p, q2 - p2);
    let (l, l2) = (d.length(), d2.length());
    if !(l > 0.0 && l2 > 0.0) {
        return Err(Error::invalid(
            "lines",
            format!("line {i} has a zero-length segment (from {l}, to {l2})"),
        ));
    }
    let (t, t2) = (d / l, d2 / l2);
    let n0 = vec3(lp.normal);
    let n_perp = n0 - n0.dot(t) * t;
    // a normal (nearly) along the segment defines no frame
    if !(n0.length() > 0.0 && n_perp.length() > 1e-6 * n0.length()) {
        return Err(Error::invalid(
            "normals",
            format!("normal of line {i} is zero or parallel to its segment"),
        ));
    }
    let n = n_perp.normalize();
    let n_to = minimal_rotation(t, t2, n);
    let (bn, b_to) = (n.cross(t), n_to.cross(t2));
    Ok(Prepared {
        p: V3::of(p),
        d_over_l2: V3::of(d / (l * l)),
        d: V3::of(d),
        n: V3::of(n),
        bn: V3::of(bn),
        dp: V3::of(p2 - p),
        dd: V3::of(d2 - d),
        dn: V3::of(n_to - n),
        db: V3::of(b_to - bn),
        len_p: l.powf(params.p) as f32,
        untracked: if lp.tracked { 0.0 } else { f32::INFINITY },
    })
}

/// Points per block: each line is applied to a whole block before the next line, the inner loop
/// over the block's points is branch-free and contiguous (structure of arrays), so it vectorises.
pub(crate) const BLOCK: usize = 64;

/// Accumulators of one block of points.
struct Block {
    x: [[f32; BLOCK]; 3],
    num: [[f32; BLOCK]; 3],
    wsum: [f32; BLOCK],
    near: [f32; BLOCK],
}

/// Apply every line to the first `n` points of `blk`. The distance is `|X - (P + clamp(u, 0, 1) d)|`,
/// which equals the three-case definition of the module docs (with `r = u d + s n + h b`).
#[inline(always)]
fn apply_lines(blk: &mut Block, n: usize, lines: &[Prepared], params: &Params3) {
    // one monomorphic loop per weight law: no branch on b inside the loop over points
    let (a, b) = (params.a as f32, params.b as f32);
    match params.b {
        2.0 => apply_lines_with(blk, n, lines, a, |base| base * base),
        1.0 => apply_lines_with(blk, n, lines, a, |base| base),
        _ => apply_lines_with(blk, n, lines, a, |base| base.powf(b)),
    }
}

#[inline(always)]
fn apply_lines_with(blk: &mut Block, n: usize, lines: &[Prepared], a: f32, law: impl Fn(f32) -> f32) {
    let n = n.min(BLOCK);
    let [x, y, z] = &blk.x;
    let (x, y, z) = (&x[..n], &y[..n], &z[..n]);
    let [nx, ny, nz] = &mut blk.num;
    let (nx, ny, nz) = (&mut nx[..n], &mut ny[..n], &mut nz[..n]);
    let (wsum, near) = (&mut blk.wsum[..n], &mut blk.near[..n]);
    for ln in lines {
        for k in 0..n {
            let (rx, ry, rz) = (x[k] - ln.p.x, y[k] - ln.p.y, z[k] - ln.p.z);
            let (u, dist) = segment_distance(rx, ry, rz, ln.d_over_l2, ln.d);
            let s = rx * ln.n.x + ry * ln.n.y + rz * ln.n.z;
            let h = rx * ln.bn.x + ry * ln.bn.y + rz * ln.bn.z;
            let w = law(ln.len_p / (a + dist));
            let tx = ln.dp.x + u * ln.dd.x + s * ln.dn.x + h * ln.db.x;
            let ty = ln.dp.y + u * ln.dd.y + s * ln.dn.y + h * ln.db.y;
            let tz = ln.dp.z + u * ln.dd.z + s * ln.dn.z + h * ln.db.z;
            nx[k] += w * tx;
            ny[k] += w * ty;
            nz[k] += w * tz;
            wsum[k] += w;
            near[k] = near[k].min(dist + ln.untracked);
        }
    }
}

/// `u` and the distance to segment `P + [0, 1] d` of the point at `r = X - P`: the one definition
/// the field and [`nearest_distance_into`] share (so both give the same bits).
#[inline(always)]
fn segment_distance(rx: f32, ry: f32, rz: f32, d_over_l2: V3, d: V3) -> (f32, f32) {
    let u = rx * d_over_l2.x + ry * d_over_l2.y + rz * d_over_l2.z;
    (u, squared_distance(rx, ry, rz, u, d).sqrt())
}

/// The square of [`segment_distance`]'s distance (the same operations before the square root).
#[inline(always)]
fn segment_distance2(rx: f32, ry: f32, rz: f32, d_over_l2: V3, d: V3) -> f32 {
    let u = rx * d_over_l2.x + ry * d_over_l2.y + rz * d_over_l2.z;
    squared_distance(rx, ry, rz, u, d)
}

#[inline(always)]
fn squared_distance(rx: f32, ry: f32, rz: f32, u: f32, d: V3) -> f32 {
    let uc = u.clamp(0.0, 1.0);
    let (ex, ey, ez) = (rx - uc * d.x, ry - uc * d.y, rz - uc * d.z);
    ex * ex + ey * ey + ez * ez
}

/// A segment as the nearest-distance kernel takes it: `P`, `d`, `d / L^2`.
type Seg = (V3, V3, V3);

/// The nearest-segment distance of the first `n` points of `x` (structure of arrays) into `near`.
#[inline(always)]
/// With `stop2 > 0` the segments stop once every point's squared distance is below `stop2`
/// (the distances are then some below that, not necessarily the nearest).
fn nearest_of_block(x: &[[f32; BLOCK]; 3], n: usize, segs: &[Seg], stop2: f32, near: &mut [f32; BLOCK]) {
    let n = n.min(BLOCK);
    let (xs, ys, zs) = (&x[0][..n], &x[1][..n], &x[2][..n]);
    // the smallest squared distance, then one square root: the square root is correctly rounded
    // and monotonic, so `sqrt(min(e2))` is `min(sqrt(e2))` to the bit, at a fraction of the cost
    let mut near2 = [f32::INFINITY; BLOCK];
    let near2 = &mut near2[..n];
    for &(p, d, d_over_l2) in segs {
        for k in 0..n {
            let e2 = segment_distance2(xs[k] - p.x, ys[k] - p.y, zs[k] - p.z, d_over_l2, d);
            near2[k] = near2[k].min(e2);
        }
        if stop2 > 0.0 && near2.iter().fold(0.0f32, |m, &e| m.max(e)) < stop2 {
            break;
        }
    }
    for (out, &e2) in near[..n].iter_mut().zip(near2.iter()) {
        *out = out.min(e2.sqrt());
    }
}

// The SIMD variants (`crate::simd`, family `lines3d`): the same body compiled under other target
// features, the same operations (no FMA contraction), so the same bits on every path.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn apply_lines_avx2(blk: &mut Block, n: usize, lines: &[Prepared], params: &Params3) {
    apply_lines(blk, n, lines, params)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,fma")]
unsafe fn apply_lines_avx512(blk: &mut Block, n: usize, lines: &[Prepared], params: &Params3) {
    apply_lines(blk, n, lines, params)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn nearest_of_block_avx2(x: &[[f32; BLOCK]; 3], n: usize, segs: &[Seg], stop2: f32, near: &mut [f32; BLOCK]) {
    nearest_of_block(x, n, segs, stop2, near)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,fma")]
unsafe fn nearest_of_block_avx512(x: &[[f32; BLOCK]; 3], n: usize, segs: &[Seg], stop2: f32, near: &mut [f32; BLOCK]) {
    nearest_of_block(x, n, segs, stop2, near)
}

fn run_nearest(x: &[[f32; BLOCK]; 3], n: usize, segs: &[Seg], stop2: f32, near: &mut [f32; BLOCK], level: Level) {
    #[cfg(target_arch = "x86_64")]
    match level {
        // SAFETY: Level::Avx512 implies AVX-512 F/BW/VL/DQ + AVX2 + FMA were detected.
        Level::Avx512 => return unsafe { nearest_of_block_avx512(x, n, segs, stop2, near) },
        // SAFETY: Level::Avx2 implies AVX2 + FMA were detected.
        Level::Avx2 => return unsafe { nearest_of_block_avx2(x, n, segs, stop2, near) },
        Level::Portable => {}
    }
    let _ = level;
    nearest_of_block(x, n, segs, stop2, near);
}

/// Each of `points`' (`M * 3`) distance to its nearest segment `[P, Q]` of `segments` into
/// `nearest` (`M`): the same operations as the `nearest` output of [`displacement_into`] (so the
/// same bits when these are its tracked from-segments), at a fraction of the field's cost, for
/// callers that only need to know which points the field's falloff can reach.
///
/// Errors: empty `segments`, a non-finite or zero-length segment, non-finite points, or an output
/// length that does not match.
pub fn nearest_distance_into(points: &[f32], segments: &[[[f64; 3]; 2]], nearest: &mut [f32]) -> Result<()> {
    nearest_within(points, segments, 0.0, nearest)
}

/// [`nearest_distance_into`] for callers that only ask whether each point is nearer than `below`
/// (> 0) to some segment: where the nearest distance is `below` or more it is exact (the same
/// bits); a point nearer than that gets some distance below `below` (the segments of a block
/// of points stop once all of its points are that near). Errors: those of
/// [`nearest_distance_into`], a `below` not finite and > 0.
pub fn nearest_distance_below_into(
    points: &[f32],
    segments: &[[[f64; 3]; 2]],
    below: f32,
    nearest: &mut [f32],
) -> Result<()> {
    if !(below.is_finite() && below > 0.0) {
        return Err(Error::invalid("below", format!("must be finite and > 0, got {below}")));
    }
    // a margin of 1e-6 below the threshold: a squared distance under it surely has a square
    // root (rounded) under `below`
    let stop = below * (1.0 - 1e-6);
    nearest_within(points, segments, stop * stop, nearest)
}

fn nearest_within(points: &[f32], segments: &[[[f64; 3]; 2]], stop2: f32, nearest: &mut [f32]) -> Result<()> {
    let segs = Segments::new(segments)?;
    if !points.len().is_multiple_of(3) || nearest.len() != points.len() / 3 {
        return Err(Error::invalid(
            "nearest",
            format!(
                "{} point values and {} outputs (need M * 3 and M)",
                points.len(),
                nearest.len()
            ),
        ));
    }
    if let Some(k) = points.iter().position(|v| !v.is_finite()) {
        return Err(Error::invalid("points", format!("point {} is not finite", k / 3)));
    }
    nearest
        .par_chunks_mut(BLOCK)
        .zip(points.par_chunks(BLOCK * 3))
        .for_each(|(out, pts)| {
            let n = out.len();
            let mut x = [[0.0f32; BLOCK]; 3];
            for (k, p) in pts.chunks_exact(3).enumerate() {
                for (c, &v) in p.iter().enumerate() {
                    x[c][k] = v;
                }
            }
            let mut near = [f32::INFINITY; BLOCK];
            segs.nearest_of_block(&x, n, stop2, &mut near);
            out.copy_from_slice(&near[..n]);
        });
    Ok(())
}

/// Checked segments for the nearest-distance kernel, with the SIMD level chosen once: for
/// callers that test their points block by block ([`BLOCK`] points, structure of arrays), as
/// [`nearest_distance_into`] does and `super::support` does inside its own pass.
pub(crate) struct Segments {
    segs: Vec<Seg>,
    /// Each segment's bounding box (f32 corners, lower and upper), for [`Segments::any_within`].
    boxes: Vec<([f32; 3], [f32; 3])>,
    level: Level,
}

impl Segments {
    /// Errors: no segment, a non-finite or zero-length one.
    pub(crate) fn new(segments: &[[[f64; 3]; 2]]) -> Result<Self> {
        if segments.is_empty() {
            return Err(Error::invalid("segments", "need at least one segment"));
        }
        let segs = segments
            .iter()
            .enumerate()
            .map(|(i, sg)| {
                let (p, q) = (vec3(sg[0]), vec3(sg[1]));
                let d = q - p;
                let l = d.length();
                if !(p.is_finite() && q.is_finite()) {
                    return Err(Error::invalid(
                        "segments",
                        format!("segment {i} has a non-finite coordinate"),
                    ));
                }
                if l == 0.0 {
                    return Err(Error::invalid("segments", format!("segment {i} has zero length")));
                }
                // as `prepare` computes it, so the distances are the field's to the bit
                Ok((V3::of(p), V3::of(d), V3::of(d / (l * l))))
            })
            .collect::<Result<Vec<_>>>()?;
        let boxes = segs
            .iter()
            .map(|(p, d, _)| {
                let (a, b) = ([p.x, p.y, p.z], [p.x + d.x, p.y + d.y, p.z + d.z]);
                ([0, 1, 2].map(|c| a[c].min(b[c])), [0, 1, 2].map(|c| a[c].max(b[c])))
            })
            .collect();
        Ok(Segments {
            segs,
            boxes,
            level: simd::level_for(Family::Lines3d),
        })
    }

    /// Which of the first `n` points of `x` are nearer than `reach` (> 0) to some segment, into
    /// `within`: the same answer as comparing [`nearest_distance_into`]'s distances with
    /// `reach`, at less cost. Only the segments whose box comes near the block's are tested,
    /// nearest box first, and they stop once every point is within the reach. A skipped
    /// segment's box lies farther than the reach (with a margin for rounding) from every point,
    /// and a distance at or beyond the reach is found exactly whatever order the segments come
    /// in (the minimum of f32 values does not round), so no answer changes.
    pub(crate) fn any_within(&self, x: &[[f32; BLOCK]; 3], n: usize, reach: f32, within: &mut [bool; BLOCK]) {
        let n = n.min(BLOCK);
        let lo = [0, 1, 2].map(|c| x[c][..n].iter().fold(f32::INFINITY, |m, &v| m.min(v)));
        let hi = [0, 1, 2].map(|c| x[c][..n].iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v)));
        // the box-to-box distance is at most any point-to-segment distance between them
        let cut = reach * 1.001 + 1e-3;
        let mut order: Vec<(f32, usize)> = self
            .boxes
            .iter()
            .enumerate()
            .filter_map(|(i, (blo, bhi))| {
                let gap2: f32 = (0..3)
                    .map(|c| {
                        let g = (blo[c] - hi[c]).max(lo[c] - bhi[c]).max(0.0);
                        g * g
                    })
                    .sum();
                (gap2 <= cut * cut).then_some((gap2, i))
            })
            .collect();
        order.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let segs: Vec<Seg> = order.iter().map(|&(_, i)| self.segs[i]).collect();
        let mut near = [f32::INFINITY; BLOCK];
        if !segs.is_empty() {
            // a margin of 1e-6 below the reach: a squared distance under it surely has a square
            // root (rounded) under the reach
            let stop = reach * (1.0 - 1e-6);
            run_nearest(x, n, &segs, stop * stop, &mut near, self.level);
        }
        for k in 0..n {
            within[k] = near[k] < reach;
        }
    }

    /// The nearest distances of the first `n` points of `x` into `near` (min-ed with what it
    /// holds), exact where they are at least `sqrt(stop2)`; with `stop2 > 0` the segments stop
    /// once every point is nearer than that (those distances are then some below it).
    pub(crate) fn nearest_of_block(&self, x: &[[f32; BLOCK]; 3], n: usize, stop2: f32, near: &mut [f32; BLOCK]) {
        run_nearest(x, n, &self.segs, stop2, near, self.level);
    }
}

fn run_block(blk: &mut Block, n: usize, lines: &[Prepared], params: &Params3, level: Level) {
    // `simd::level_for` never returns a level the CPU lacks.
    #[cfg(target_arch = "x86_64")]
    match level {
        // SAFETY: Level::Avx512 implies AVX-512 F/BW/VL/DQ + AVX2 + FMA were detected.
        Level::Avx512 => return unsafe { apply_lines_avx512(blk, n, lines, params) },
        // SAFETY: Level::Avx2 implies AVX2 + FMA were detected.
        Level::Avx2 => return unsafe { apply_lines_avx2(blk, n, lines, params) },
        Level::Portable => {}
    }
    let _ = level;
    apply_lines(blk, n, lines, params);
}

/// The 3-D feature-line displacement at each of `points` (`M * 3`, f32 or any unit) into
/// `displacement` (`M * 3`), and optionally, in `nearest` (`M`), each point's distance to its
/// nearest tracked `from` segment (the same `dist` as the weights use; +inf when no line is
/// tracked), for callers that fade the field
/// with distance.
///
/// Errors: empty `lines`, non-finite or zero-length segments, normals zero or parallel to their
/// segment, parameters out of range, non-finite points, or output lengths that do not match.
pub fn displacement_into(
    points: &[f32],
    lines: &[LinePair3],
    params: &Params3,
    displacement: &mut [f32],
    nearest: Option<&mut [f32]>,
) -> Result<()> {
    params.validate()?;
    if lines.is_empty() {
        return Err(Error::invalid("lines", "need at least one line pair"));
    }
    if !points.len().is_multiple_of(3) {
        return Err(Error::invalid(
            "points",
            format!("need M * 3 values, got {}", points.len()),
        ));
    }
    let m = points.len() / 3;
    if displacement.len() != points.len() {
        return Err(Error::invalid(
            "displacement",
            format!("has {} values, need M * 3 = {}", displacement.len(), points.len()),
        ));
    }
    if let Some(k) = points.iter().position(|v| !v.is_finite()) {
        return Err(Error::invalid("points", format!("point {} is not finite", k / 3)));
    }
    let prepared = lines
        .iter()
        .enumerate()
        .map(|(i, lp)| prepare(i, lp, params))
        .collect::<Result<Vec<_>>>()?;
    let mut scratch;
    let nearest: &mut [f32] = match nearest {
        Some(nr) if nr.len() != m => {
            return Err(Error::invalid(
                "nearest",
                format!("has {} values, need M = {m}", nr.len()),
            ))
        }
        Some(nr) => nr,
        None => {
            scratch = vec![0.0f32; m];
            &mut scratch
        }
    };
    let level = simd::level_for(Family::Lines3d);
    displacement
        .par_chunks_mut(BLOCK * 3)
        .zip(nearest.par_chunks_mut(BLOCK))
        .zip(points.par_chunks(BLOCK * 3))
        .for_each(|((out, near), pts)| {
            let n = near.len();
            let mut blk = Block {
                x: [[0.0; BLOCK]; 3],
                num: [[0.0; BLOCK]; 3],
                wsum: [0.0; BLOCK],
                near: [f32::INFINITY; BLOCK],
            };
            for (k, p) in pts.chunks_exact(3).enumerate() {
                for (c, &v) in p.iter().enumerate() {
                    blk.x[c][k] = v;
                }
            }
            run_block(&mut blk, n, &prepared, params, level);
            for k in 0..n {
                for c in 0..3 {
                    out[k * 3 + c] = blk.num[c][k] / blk.wsum[k];
                }
                near[k] = blk.near[k];
            }
        });
    Ok(())
}

/// The field of several frames whose lines share their from-segments, normals and tracking and
/// differ only in their to-segments (the frames of an animation): frame `f`'s displacement at
/// point `m` into `displacement[(f * M + m) * 3..][..3]` (`F * M * 3`), each frame's values exactly
/// those of [`displacement_into`] with its own lines (the same operations in the same order),
/// and the nearest-line distance (the same for every frame) into `nearest` (`M`). The per-point,
/// per-line work that does not depend on the to-segment (the coordinates in the from-segment's
/// frame, the distance, the weight) is done once for all frames.
///
/// Errors: those of [`displacement_into`], no frame, or frames whose lines differ other than in
/// their to-segments.
pub fn displacement_frames_into(
    points: &[f32],
    frames: &[&[LinePair3]],
    params: &Params3,
    displacement: &mut [f32],
    nearest: &mut [f32],
) -> Result<()> {
    params.validate()?;
    let Some(first) = frames.first() else {
        return Err(Error::invalid("frames", "need at least one frame"));
    };
    if first.is_empty() {
        return Err(Error::invalid("lines", "need at least one line pair"));
    }
    for (f, lines) in frames.iter().enumerate() {
        let same =
            |(a, b): (&LinePair3, &LinePair3)| a.from == b.from && a.normal == b.normal && a.tracked == b.tracked;
        if lines.len() != first.len() || !lines.iter().zip(first.iter()).all(same) {
            return Err(Error::invalid(
                "frames",
                format!("frame {f}'s lines differ from frame 0's other than in their to-segments"),
            ));
        }
    }
    let (n_frames, m) = (frames.len(), points.len() / 3);
    if !points.len().is_multiple_of(3) || nearest.len() != m || displacement.len() != n_frames * m * 3 {
        return Err(Error::invalid(
            "displacement",
            format!(
                "{} point values, {} displacement and {} nearest values (need M * 3, F * M * 3, M with F = {n_frames})",
                points.len(),
                displacement.len(),
                nearest.len()
            ),
        ));
    }
    if let Some(k) = points.iter().position(|v| !v.is_finite()) {
        return Err(Error::invalid("points", format!("point {} is not finite", k / 3)));
    }
    if n_frames == 1 {
        // one frame is the one-frame field (the same bits by the contract above), whose kernel
        // keeps its sums in registers and writes its output in place
        return displacement_into(points, first, params, displacement, Some(nearest));
    }
    // per line: the from-side constants (frame 0's) and every frame's changes, frame-minor
    let mut lines = Vec::with_capacity(first.len());
    let mut deltas = Vec::with_capacity(first.len() * n_frames);
    for i in 0..first.len() {
        for (f, frame) in frames.iter().enumerate() {
            let pr = prepare(i, &frame[i], params)?;
            if f == 0 {
                lines.push(pr);
            }
            deltas.push([pr.dp, pr.dd, pr.dn, pr.db]);
        }
    }
    let level = simd::level_for(Family::Lines3d);
    // the output by frame: each block of points writes its rows of every frame
    let by_block: Vec<Vec<f32>> = nearest
        .par_chunks_mut(BLOCK)
        .zip(points.par_chunks(BLOCK * 3))
        .map(|(near, pts)| {
            let n = near.len();
            let mut x = [[0.0f32; BLOCK]; 3];
            for (k, p) in pts.chunks_exact(3).enumerate() {
                for (c, &v) in p.iter().enumerate() {
                    x[c][k] = v;
                }
            }
            let mut acc = FramesAcc::new(n_frames);
            run_frames(&x, n, &lines, &deltas, params, &mut acc, level);
            near.copy_from_slice(&acc.near[..n]);
            let mut out = vec![0.0f32; n_frames * n * 3];
            for (f, o) in out.chunks_exact_mut(n * 3).enumerate() {
                for k in 0..n {
                    for c in 0..3 {
                        o[k * 3 + c] = acc.num[f][c][k] / acc.wsum[k];
                    }
                }
            }
            out
        })
        .collect();
    super::scatter_frames(&by_block, n_frames, m * 3, displacement);
    Ok(())
}

/// Accumulators of one block of points for several frames: the weighted sums per frame, the
/// weight sum and the nearest distance (shared by the frames).
struct FramesAcc {
    num: Vec<[[f32; BLOCK]; 3]>,
    wsum: [f32; BLOCK],
    near: [f32; BLOCK],
}

impl FramesAcc {
    fn new(n_frames: usize) -> Self {
        FramesAcc {
            num: vec![[[0.0; BLOCK]; 3]; n_frames],
            wsum: [0.0; BLOCK],
            near: [f32::INFINITY; BLOCK],
        }
    }
}

/// [`apply_lines`] for several frames: per line the from-side values of the block's points once,
/// then each frame's sum with the same expression as the one-frame kernel.
#[inline(always)]
fn apply_frames(
    x: &[[f32; BLOCK]; 3],
    n: usize,
    lines: &[Prepared],
    deltas: &[[V3; 4]],
    params: &Params3,
    acc: &mut FramesAcc,
) {
    let (a, b) = (params.a as f32, params.b as f32);
    match params.b {
        2.0 => apply_frames_with(x, n, lines, deltas, a, acc, |base| base * base),
        1.0 => apply_frames_with(x, n, lines, deltas, a, acc, |base| base),
        _ => apply_frames_with(x, n, lines, deltas, a, acc, |base| base.powf(b)),
    }
}

#[inline(always)]
fn apply_frames_with(
    x: &[[f32; BLOCK]; 3],
    n: usize,
    lines: &[Prepared],
    deltas: &[[V3; 4]],
    a: f32,
    acc: &mut FramesAcc,
    law: impl Fn(f32) -> f32,
) {
    let n = n.min(BLOCK);
    let n_frames = acc.num.len();
    let (xs, ys, zs) = (&x[0][..n], &x[1][..n], &x[2][..n]);
    let (mut us, mut ss, mut hs, mut ws) = ([0.0f32; BLOCK], [0.0f32; BLOCK], [0.0f32; BLOCK], [0.0f32; BLOCK]);
    for (i, ln) in lines.iter().enumerate() {
        for k in 0..n {
            let (rx, ry, rz) = (xs[k] - ln.p.x, ys[k] - ln.p.y, zs[k] - ln.p.z);
            let (u, dist) = segment_distance(rx, ry, rz, ln.d_over_l2, ln.d);
            us[k] = u;
            ss[k] = rx * ln.n.x + ry * ln.n.y + rz * ln.n.z;
            hs[k] = rx * ln.bn.x + ry * ln.bn.y + rz * ln.bn.z;
            ws[k] = law(ln.len_p / (a + dist));
            acc.wsum[k] += ws[k];
            acc.near[k] = acc.near[k].min(dist + ln.untracked);
        }
        for (f, num) in acc.num.iter_mut().enumerate() {
            let [dp, dd, dn, db] = deltas[i * n_frames + f];
            let [nx, ny, nz] = num;
            for k in 0..n {
                let (u, s, h, w) = (us[k], ss[k], hs[k], ws[k]);
                let tx = dp.x + u * dd.x + s * dn.x + h * db.x;
                let ty = dp.y + u * dd.y + s * dn.y + h * db.y;
                let tz = dp.z + u * dd.z + s * dn.z + h * db.z;
                nx[k] += w * tx;
                ny[k] += w * ty;
                nz[k] += w * tz;
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn apply_frames_avx2(
    x: &[[f32; BLOCK]; 3],
    n: usize,
    lines: &[Prepared],
    deltas: &[[V3; 4]],
    params: &Params3,
    acc: &mut FramesAcc,
) {
    apply_frames(x, n, lines, deltas, params, acc)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,fma")]
unsafe fn apply_frames_avx512(
    x: &[[f32; BLOCK]; 3],
    n: usize,
    lines: &[Prepared],
    deltas: &[[V3; 4]],
    params: &Params3,
    acc: &mut FramesAcc,
) {
    apply_frames(x, n, lines, deltas, params, acc)
}

fn run_frames(
    x: &[[f32; BLOCK]; 3],
    n: usize,
    lines: &[Prepared],
    deltas: &[[V3; 4]],
    params: &Params3,
    acc: &mut FramesAcc,
    level: Level,
) {
    #[cfg(target_arch = "x86_64")]
    match level {
        // SAFETY: Level::Avx512 implies AVX-512 F/BW/VL/DQ + AVX2 + FMA were detected.
        Level::Avx512 => return unsafe { apply_frames_avx512(x, n, lines, deltas, params, acc) },
        // SAFETY: Level::Avx2 implies AVX2 + FMA were detected.
        Level::Avx2 => return unsafe { apply_frames_avx2(x, n, lines, deltas, params, acc) },
        Level::Portable => {}
    }
    let _ = level;
    apply_frames(x, n, lines, deltas, params, acc);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pair(from: [[f64; 3]; 2], to: [[f64; 3]; 2]) -> LinePair3 {
        LinePair3 {
            from,
            to,
            normal: [0.0, 0.0, 1.0],
            tracked: true,
        }
    }

    #[test]
    fn nearest_distance_is_the_fields_own_to_the_bit() {
        let lines: Vec<LinePair3> = (0..7)
            .map(|i| {
                let f = i as f64;
                let mut l = pair(
                    [[f, 0.3 * f, -f], [f + 5.0, 2.0 - f, 1.0]],
                    [[f, 1.0, 0.0], [f + 4.0, 2.0, 2.0]],
                );
                l.tracked = i % 3 != 1;
                l
            })
            .collect();
        let pts: Vec<f32> = (0..3 * 301).map(|k| ((k * 37) % 113) as f32 * 0.21 - 11.0).collect();
        let mut disp = vec![0.0f32; pts.len()];
        let mut near = vec![0.0f32; pts.len() / 3];
        displacement_into(&pts, &lines, &Params3::default(), &mut disp, Some(&mut near)).unwrap();
        let segs: Vec<[[f64; 3]; 2]> = lines.iter().filter(|l| l.tracked).map(|l| l.from).collect();
        for level in Level::ALL.into_iter().filter(|l| l.supported()) {
            let mut got = vec![0.0f32; pts.len() / 3];
            simd::with_level(simd::Request::Level(level), || {
                nearest_distance_into(&pts, &segs, &mut got)
            })
            .unwrap();
            assert_eq!(got, near, "{level:?}");
        }
        // an independent float64 reference: the three-case definition of the module docs
        for (k, p) in pts.chunks(3).enumerate().step_by(17) {
            let x = DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let want = segs
                .iter()
                .map(|s| {
                    let (a, b) = (vec3(s[0]), vec3(s[1]));
                    let t = (x - a).dot(b - a) / (b - a).length_squared();
                    if t < 0.0 {
                        (x - a).length()
                    } else if t > 1.0 {
                        (x - b).length()
                    } else {
                        (x - (a + t * (b - a))).length()
                    }
                })
                .fold(f64::INFINITY, f64::min);
            assert!(
                (near[k] as f64 - want).abs() < 1e-4 * (1.0 + want),
                "{k}: {} vs {want}",
                near[k]
            );
        }
        let mut out = vec![0.0f32; 1];
        let none: &[[[f64; 3]; 2]] = &[];
        assert!(nearest_distance_into(&pts[..3], none, &mut out).is_err());
        assert!(nearest_distance_into(&pts[..3], &[[[0.0; 3], [0.0; 3]]], &mut out).is_err());
        assert!(nearest_distance_into(&[f32::NAN, 0.0, 0.0], &segs, &mut out).is_err());
        assert!(nearest_distance_into(&pts[..6], &segs, &mut out).is_err());
    }

    #[test]
    fn identical_segments_do_not_move_anything() {
        let l = pair([[0.0, 0.0, 0.0], [10.0, 2.0, 1.0]], [[0.0, 0.0, 0.0], [10.0, 2.0, 1.0]]);
        let pts = [3.0f32, 4.0, 5.0, -7.0, 1.0, 0.5];
        let mut d = [1.0f32; 6];
        displacement_into(&pts, &[l], &Params3::default(), &mut d, None).unwrap();
        assert!(d.iter().all(|v| v.abs() < 1e-6), "{d:?}");
    }

    #[test]
    fn one_line_moves_points_rigidly_with_it() {
        // a single pair is a rigid motion (rotation + translation) when lengths match
        let l = pair([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]], [[1.0, 2.0, 3.0], [1.0, 12.0, 3.0]]);
        let pts = [5.0f32, 1.0, 2.0];
        let mut d = [0.0f32; 3];
        displacement_into(&pts, &[l], &Params3::default(), &mut d, None).unwrap();
        // x-axis -> y-axis rotation about z: (5, 1, 2) -> P' + 0.5 d' + (rotated normal part)
        // the normal z stays z (rotation about z), b = z x x = y -> b' = z x y = -x
        let want = [1.0 - 1.0, 2.0 + 5.0, 3.0 + 2.0];
        for k in 0..3 {
            assert!((pts[k] + d[k] - want[k] as f32).abs() < 1e-5, "{k}: {d:?}");
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        let good = pair([[0.0; 3], [1.0, 0.0, 0.0]], [[0.0; 3], [1.0, 0.0, 0.0]]);
        let mut d = [0.0f32; 3];
        let p = Params3::default();
        assert!(displacement_into(&[0.0, 0.0, 0.0], &[], &p, &mut d, None).is_err());
        let zero = pair([[0.0; 3], [0.0; 3]], [[0.0; 3], [1.0, 0.0, 0.0]]);
        assert!(displacement_into(&[0.0, 0.0, 0.0], &[zero], &p, &mut d, None).is_err());
        let mut along = good;
        along.normal = [2.0, 0.0, 0.0];
        assert!(displacement_into(&[0.0, 0.0, 0.0], &[along], &p, &mut d, None).is_err());
        assert!(displacement_into(&[f32::NAN, 0.0, 0.0], &[good], &p, &mut d, None).is_err());
        assert!(displacement_into(&[0.0, 0.0], &[good], &p, &mut d, None).is_err());
        let bad_b = Params3 { b: 3.0, ..p };
        assert!(displacement_into(&[0.0, 0.0, 0.0], &[good], &bad_b, &mut d, None).is_err());
    }

    #[test]
    fn thread_count_does_not_change_the_result() {
        let lines: Vec<LinePair3> = (0..7)
            .map(|i| {
                let f = i as f64;
                LinePair3 {
                    from: [[f, 0.5 * f, 1.0], [f + 3.0, 2.0, -1.0 + 0.1 * f]],
                    to: [[f + 0.3, 0.5 * f - 0.2, 1.1], [f + 3.2, 2.5, -1.0]],
                    normal: [0.1, 0.2, 1.0],
                    tracked: i % 2 == 0,
                }
            })
            .collect();
        let pts: Vec<f32> = (0..3000).map(|k| ((k * 7919) % 1000) as f32 * 0.013 - 3.0).collect();
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let mut d = vec![0.0f32; pts.len()];
            pool.install(|| displacement_into(&pts, &lines, &Params3 { a: 2.0, b: 1.5, p: 0.5 }, &mut d, None))
                .unwrap();
            d.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        };
        assert_eq!(run(1), run(3));
    }

    #[test]
    fn frames_are_each_frames_own_field_to_the_bit() {
        // three frames of two lines moving by different amounts, 150 points (blocks of 64 and a
        // partial one)
        let base = [
            ([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]], [0.0, 0.3, 1.0], true),
            ([[0.0, 5.0, 1.0], [3.0, 12.0, 0.0]], [0.2, 0.0, 1.0], false),
        ];
        let frame = |k: f64| -> Vec<LinePair3> {
            base.iter()
                .map(|&(from, normal, tracked)| LinePair3 {
                    from,
                    to: [
                        [from[0][0] + k, from[0][1] - 0.5 * k, from[0][2]],
                        [from[1][0], from[1][1] + k, from[1][2] + 0.25 * k],
                    ],
                    normal,
                    tracked,
                })
                .collect()
        };
        let frames: Vec<Vec<LinePair3>> = [0.0, 0.7, 2.0].iter().map(|&k| frame(k)).collect();
        let pts: Vec<f32> = (0..150 * 3).map(|i| ((i * 37 % 101) as f32) * 0.17 - 4.0).collect();
        let params = Params3::default();
        let refs: Vec<&[LinePair3]> = frames.iter().map(Vec::as_slice).collect();
        let mut got = vec![0.0f32; 3 * 150 * 3];
        let mut near = vec![0.0f32; 150];
        displacement_frames_into(&pts, &refs, &params, &mut got, &mut near).unwrap();
        for (f, lines) in frames.iter().enumerate() {
            let mut want = vec![0.0f32; 150 * 3];
            let mut want_near = vec![0.0f32; 150];
            displacement_into(&pts, lines, &params, &mut want, Some(&mut want_near)).unwrap();
            assert_eq!(&got[f * 450..(f + 1) * 450], &want[..], "frame {f}");
            assert_eq!(near, want_near);
        }
        // a frame whose from-segment differs is refused
        let mut other = frames[1].clone();
        other[0].from[0][0] += 1e-9;
        let bad: Vec<&[LinePair3]> = vec![&frames[0], &other];
        let mut out = vec![0.0f32; 2 * 450];
        assert!(displacement_frames_into(&pts, &bad, &params, &mut out, &mut near).is_err());
        assert!(displacement_frames_into(&pts, &[], &params, &mut out, &mut near).is_err());
    }

    #[test]
    fn nearest_below_is_exact_beyond_the_threshold_and_below_it_inside() {
        let segs = [
            [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]],
            [[0.0, 30.0, 0.0], [0.0, 40.0, 5.0]],
            [[-20.0, 5.0, 3.0], [-25.0, 9.0, 1.0]],
        ];
        let pts: Vec<f32> = (0..300 * 3).map(|i| ((i * 41 % 97) as f32) * 0.6 - 25.0).collect();
        let mut exact = vec![0.0f32; 300];
        nearest_distance_into(&pts, &segs, &mut exact).unwrap();
        for below in [0.5f32, 8.0, 20.0, 1e4] {
            let mut got = vec![0.0f32; 300];
            nearest_distance_below_into(&pts, &segs, below, &mut got).unwrap();
            for (g, e) in got.iter().zip(&exact) {
                assert_eq!(*g < below, *e < below);
                if *e >= below {
                    assert_eq!(g, e);
                }
            }
        }
        let mut out = vec![0.0f32; 300];
        assert!(nearest_distance_below_into(&pts, &segs, 0.0, &mut out).is_err());
        assert!(nearest_distance_below_into(&pts, &segs, f32::NAN, &mut out).is_err());
    }
}
