//! A cylindrical scan: range image plus optional colour texture on one [`CylGrid`].
//!
//! Per-sample kernels (points, normals, bilinear sampling, inverse projection) live here and run
//! with rayon; they take slices and write into buffers the caller gives them.

use crate::error::{Error, Result};
use crate::grid::CylGrid;
use glam::DVec3;

/// A range image (radius in mm, NaN = void) and an optional RGB texture on the same grid.
#[derive(Clone, Debug, PartialEq)]
pub struct Scan {
    /// The sampling grid.
    pub grid: CylGrid,
    /// `n_height * n_theta` radii, row-major, row 0 at the top.
    pub range: Vec<f32>,
    /// `n_height * n_theta * 3` RGB bytes, same layout, or `None`.
    pub texture: Option<Vec<u8>>,
}

impl Scan {
    /// A scan after checking that the buffers match the grid.
    pub fn new(grid: CylGrid, range: Vec<f32>, texture: Option<Vec<u8>>) -> Result<Self> {
        grid.validate()?;
        if range.len() != grid.len() {
            return Err(Error::invalid(
                "range",
                format!(
                    "has {} samples, grid {} x {} needs {}",
                    range.len(),
                    grid.n_height,
                    grid.n_theta,
                    grid.len()
                ),
            ));
        }
        if let Some(t) = &texture {
            if t.len() != grid.len() * 3 {
                return Err(Error::invalid(
                    "texture",
                    format!(
                        "has {} bytes, grid {} x {} x 3 needs {}",
                        t.len(),
                        grid.n_height,
                        grid.n_theta,
                        grid.len() * 3
                    ),
                ));
            }
        }
        Ok(Scan { grid, range, texture })
    }
}

use rayon::prelude::*;

/// Rows handed to one rayon task: big enough to amortise scheduling, small enough to balance.
const ROWS_PER_TASK: usize = 8;

/// `(sin theta_j, cos theta_j)` of every column, in f64.
pub(crate) fn column_trig(grid: &CylGrid) -> Vec<(f64, f64)> {
    (0..grid.n_theta).map(|j| grid.theta(j as f64).sin_cos()).collect()
}

fn check_len(arg: &'static str, got: usize, want: usize, what: &str) -> Result<()> {
    if got != want {
        return Err(Error::invalid(arg, format!("has {got} elements, {what} needs {want}")));
    }
    Ok(())
}

fn check_range(grid: &CylGrid, range: &[f32]) -> Result<()> {
    grid.validate()?;
    check_len("range", range.len(), grid.len(), "the grid (n_height * n_theta)")
}

/// Decode a range image to points: `out[(i * W + j) * 3 ..]` = `(x, y, z)` of sample `(i, j)` in
/// mm, with the conventions of the crate docs. Non-finite radii (voids) give NaN points; negative
/// radii are kept (the point mirrors through the axis). Computed in f64, stored as f32.
pub fn points_into(grid: &CylGrid, range: &[f32], out: &mut [f32]) -> Result<()> {
    check_range(grid, range)?;
    check_len("out", out.len(), grid.len() * 3, "n_height * n_theta * 3")?;
    let w = grid.n_theta;
    let trig = column_trig(grid);
    out.par_chunks_mut(w * 3 * ROWS_PER_TASK)
        .zip(range.par_chunks(w * ROWS_PER_TASK))
        .enumerate()
        .for_each(|(chunk, (dst, src))| {
            for (k, (drow, srow)) in dst.chunks_mut(w * 3).zip(src.chunks(w)).enumerate() {
                decode_row(grid, &trig, chunk * ROWS_PER_TASK + k, srow, drow);
            }
        });
    Ok(())
}

/// Row `i`'s radii `srow` (`W`) as points into `drow` (`W * 3`), as [`points_into`] decodes them
/// (`trig` from [`column_trig`]): for callers that decode a few rows at a time.
#[inline]
pub(crate) fn decode_row(grid: &CylGrid, trig: &[(f64, f64)], i: usize, srow: &[f32], drow: &mut [f32]) {
    let y = grid.height(i as f64);
    for ((d, &r), &(s, c)) in drow.chunks_mut(3).zip(srow).zip(trig) {
        if r.is_finite() {
            let r = r as f64;
            d[0] = (r * s) as f32;
            d[1] = y as f32;
            d[2] = (-r * c) as f32;
        } else {
            d.fill(f32::NAN);
        }
    }
}

/// Positions of row `i` in f64 into `buf` (`W` entries), NaN at voids; an out-of-grid row is all NaN.
fn row_positions(grid: &CylGrid, range: &[f32], trig: &[(f64, f64)], i: Option<usize>, buf: &mut [DVec3]) {
    let w = grid.n_theta;
    let src = i.and_then(|i| range.get(i * w..(i + 1) * w));
    match (i, src) {
        (Some(i), Some(src)) => {
            let y = grid.height(i as f64);
            for ((d, &r), &(s, c)) in buf.iter_mut().zip(src).zip(trig) {
                *d = if r.is_finite() {
                    DVec3::new(r as f64 * s, y, -(r as f64) * c)
                } else {
                    DVec3::NAN
                };
            }
        }
        _ => buf.fill(DVec3::NAN),
    }
}

#[inline]
fn valid(p: &DVec3) -> bool {
    !p.x.is_nan()
}

/// Tangent from the neighbours before/after a sample: central when both exist, one-sided next
/// to a void or an open edge, `None` when neither exists.
#[inline]
fn tangent(p: &DVec3, before: Option<&DVec3>, after: Option<&DVec3>) -> Option<DVec3> {
    let before = before.filter(|q| valid(q));
    let after = after.filter(|q| valid(q));
    match (before, after) {
        (Some(a), Some(b)) => Some(*b - *a),
        (None, Some(b)) => Some(*b - *p),
        (Some(a), None) => Some(*p - *a),
        (None, None) => None,
    }
}

/// Outward unit normals of the surface the range image samples: `cross(d/dcol, d/drow)` of the
/// sample positions (columns run counter-clockwise seen from +y, rows run downwards, so this
/// points away from the axis), with central differences, wrapped across the seam when the grid is
/// periodic and one-sided at the top/bottom rows, at open theta edges and next to voids. NaN at
/// voids and where neither neighbour exists in a direction.
pub fn normals_into(grid: &CylGrid, range: &[f32], out: &mut [f32]) -> Result<()> {
    check_range(grid, range)?;
    check_len("out", out.len(), grid.len() * 3, "n_height * n_theta * 3")?;
    let (w, h) = (grid.n_theta, grid.n_height);
    let periodic = grid.is_periodic();
    let trig = column_trig(grid);
    out.par_chunks_mut(w * 3 * ROWS_PER_TASK)
        .enumerate()
        .for_each(|(chunk, dst)| {
            // rolling positions of the rows above, at and below the current one
            let i0 = chunk * ROWS_PER_TASK;
            let mut above = vec![DVec3::ZERO; w];
            let mut here = vec![DVec3::ZERO; w];
            let mut below = vec![DVec3::ZERO; w];
            row_positions(grid, range, &trig, i0.checked_sub(1), &mut above);
            row_positions(grid, range, &trig, Some(i0), &mut here);
            for (k, drow) in dst.chunks_mut(w * 3).enumerate() {
                let i = i0 + k;
                row_positions(grid, range, &trig, (i + 1 < h).then_some(i + 1), &mut below);
                for (j, d) in drow.chunks_mut(3).enumerate() {
                    let p = &here[j];
                    let n = valid(p)
                        .then(|| {
                            // (no `%`: an integer division per sample costs more than the rest)
                            let (before, after) = if periodic {
                                let jm = if j == 0 { w - 1 } else { j - 1 };
                                let jp = if j + 1 == w { 0 } else { j + 1 };
                                (here.get(jm), here.get(jp))
                            } else {
                                (j.checked_sub(1).and_then(|jj| here.get(jj)), here.get(j + 1))
                            };
                            let tc = tangent(p, before, after)?;
                            let tr = tangent(p, above.get(j), below.get(j))?;
                            let n = tc.cross(tr);
                            let len = n.length();
                            // divide (not glam's normalize, a multiply by 1 / len): same bits as before
                            (len > 0.0 && len.is_finite()).then(|| n / len)
                        })
                        .flatten();
                    match n {
                        Some(n) => d.copy_from_slice(&n.as_vec3().to_array()),
                        None => d.fill(f32::NAN),
                    }
                }
                std::mem::swap(&mut above, &mut here);
                std::mem::swap(&mut here, &mut below);
            }
        });
    Ok(())
}

/// Inverse projection, vectorised [`CylGrid::locate`]: `points` is `N * 3` (x, y, z) in mm,
/// `out` receives `N * 3` (col, row, radius), fractional. The column is wrapped into
/// `[0, n_theta)` on periodic grids, else taken on the branch nearest the grid. A non-finite point
/// gives NaN.
pub fn locate_into(grid: &CylGrid, points: &[f64], out: &mut [f64]) -> Result<()> {
    grid.validate()?;
    if !points.len().is_multiple_of(3) {
        return Err(Error::invalid(
            "points",
            format!("length {} is not a multiple of 3", points.len()),
        ));
    }
    check_len("out", out.len(), points.len(), "points")?;
    out.par_chunks_mut(3 * 1024)
        .zip(points.par_chunks(3 * 1024))
        .for_each(|(dst, src)| {
            for (d, p) in dst.chunks_mut(3).zip(src.chunks(3)) {
                if p.iter().all(|v| v.is_finite()) {
                    let (c, r, rad) = grid.locate([p[0], p[1], p[2]]);
                    d.copy_from_slice(&[c, r, rad]);
                } else {
                    d.fill(f64::NAN);
                }
            }
        });
    Ok(())
}

/// The four bilinear taps (flat sample indices and weights) at fractional `(col, row)`.
///
/// Rows outside `[0, H-1]` give `None` (no extrapolation above or below the scan). Columns wrap
/// modulo `W` when the grid is periodic; otherwise outside `[0, W-1]` gives `None`. Positions
/// within [`EDGE_TOL`] of a sample outside the edge count as on the edge (the round-off of
/// located float32 points).
#[inline]
pub fn bilinear_taps(grid: &CylGrid, col: f64, row: f64) -> Option<([usize; 4], [f64; 4])> {
    let (w, h) = (grid.n_theta, grid.n_height);
    let row = snap_to_range(row, (h - 1) as f64)?;
    let i0 = (row.floor() as usize).min(h - 1);
    let fr = row - i0 as f64;
    let i1 = (i0 + 1).min(h - 1);
    let (j0, j1, fc) = if grid.is_periodic() {
        if !col.is_finite() {
            return None;
        }
        let c = col.rem_euclid(w as f64);
        let j0 = (c.floor() as usize) % w; // rem_euclid can round up to exactly w
        let fc = (c - c.floor()).clamp(0.0, 1.0);
        (j0, (j0 + 1) % w, fc)
    } else {
        let col = snap_to_range(col, (w - 1) as f64)?;
        let j0 = (col.floor() as usize).min(w - 1);
        (j0, (j0 + 1).min(w - 1), col - j0 as f64)
    };
    Some((
        [i0 * w + j0, i0 * w + j1, i1 * w + j0, i1 * w + j1],
        [(1.0 - fc) * (1.0 - fr), fc * (1.0 - fr), (1.0 - fc) * fr, fc * fr],
    ))
}

/// Tolerance (in samples) outside the first/last row or open column still sampled as the edge.
pub const EDGE_TOL: f64 = 1e-4;

#[inline]
fn snap_to_range(x: f64, hi: f64) -> Option<f64> {
    if x >= -EDGE_TOL && x <= hi + EDGE_TOL {
        Some(x.clamp(0.0, hi))
    } else {
        None // also NaN
    }
}

fn check_cols_rows(cols: &[f64], rows: &[f64]) -> Result<()> {
    check_len("rows", rows.len(), cols.len(), "cols")
}

/// Bilinear sampling of the range at fractional `(cols[k], rows[k])` (see [`bilinear_taps`] for
/// wrap and edges). NaN outside the scan and when any tap with a non-zero weight is a void, so a
/// sample never mixes surface and background.
pub fn sample_range_into(grid: &CylGrid, range: &[f32], cols: &[f64], rows: &[f64], out: &mut [f32]) -> Result<()> {
    check_range(grid, range)?;
    check_cols_rows(cols, rows)?;
    check_len("out", out.len(), cols.len(), "cols")?;
    out.par_chunks_mut(4096)
        .zip(cols.par_chunks(4096).zip(rows.par_chunks(4096)))
        .for_each(|(dst, (cs, rs))| {
            for ((d, &c), &r) in dst.iter_mut().zip(cs).zip(rs) {
                *d = sample_range_at(grid, range, c, r);
            }
        });
    Ok(())
}

/// One value of [`sample_range_into`] (the range already checked against the grid).
#[inline]
pub fn sample_range_at(grid: &CylGrid, range: &[f32], col: f64, row: f64) -> f32 {
    match bilinear_taps(grid, col, row) {
        Some((idx, wt)) => {
            let mut acc = 0.0f64;
            for (&k, &wk) in idx.iter().zip(&wt) {
                if wk != 0.0 {
                    acc += wk * range.get(k).copied().unwrap_or(f32::NAN) as f64;
                }
            }
            acc as f32 // NaN propagates from any void tap
        }
        None => f32::NAN,
    }
}

/// The surface point on the scanner ray through `p` (the same height and angle): the range
/// sampled at `p`'s grid position (x and z NaN where there is no surface, or `p` is not finite).
fn radial_surface(grid: &CylGrid, range: &[f32], p: [f64; 3]) -> [f64; 3] {
    let (col, row, _) = grid.locate(p);
    let r = sample_range_at(grid, range, col, row) as f64;
    let th = grid.theta0 + col * grid.dtheta;
    [r * th.sin(), p[1], -r * th.cos()]
}

/// The outward unit normal at surface point `s` from central differences of the bilinear surface
/// one sample either side (NaN where a neighbour is a void).
fn surface_normal(grid: &CylGrid, range: &[f32], s: [f64; 3]) -> [f64; 3] {
    if !s.iter().all(|v| v.is_finite()) {
        return [f64::NAN; 3];
    }
    let (col, row, _) = grid.locate(s);
    let at = |c: f64, rw: f64| {
        let r = sample_range_at(grid, range, c, rw) as f64;
        let th = grid.theta0 + c * grid.dtheta;
        [r * th.sin(), grid.height(rw), -r * th.cos()]
    };
    let (q0, q1) = (at(col + 1.0, row), at(col - 1.0, row));
    let (q2, q3) = (at(col, row + 1.0), at(col, row - 1.0));
    let a = [q0[0] - q1[0], q0[1] - q1[1], q0[2] - q1[2]];
    let b = [q2[0] - q3[0], q2[1] - q3[1], q2[2] - q3[2]];
    // cross(d/dcol, d/drow) points outwards
    let n = [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ];
    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    [n[0] / len, n[1] / len, n[2] / len]
}

/// The closest points of the scan's surface to `points` (`N * 3` mm) into `out` (`N * 3`; NaN
/// where the surface near a point is a void or off the grid): start at the surface point on the
/// scanner ray through the point, then `iterations` times project the point onto the tangent
/// plane there and take the surface point on the ray through the projection (a step that meets
/// a void keeps the previous foot point). On a smooth surface this converges to the foot of the
/// perpendicular.
pub fn snap_to_surface_into(
    grid: &CylGrid,
    range: &[f32],
    points: &[f64],
    iterations: usize,
    out: &mut [f64],
) -> Result<()> {
    check_range(grid, range)?;
    if !points.len().is_multiple_of(3) {
        return Err(Error::invalid(
            "points",
            format!("length {} is not a multiple of 3", points.len()),
        ));
    }
    check_len("out", out.len(), points.len(), "points")?;
    for (o, q) in out.chunks_exact_mut(3).zip(points.chunks_exact(3)) {
        let q = [q[0], q[1], q[2]];
        let mut s = radial_surface(grid, range, q);
        for _ in 0..iterations {
            let n = surface_normal(grid, range, s);
            let ok = n.iter().chain(&s).all(|v| v.is_finite());
            let dot = (q[0] - s[0]) * n[0] + (q[1] - s[1]) * n[1] + (q[2] - s[2]) * n[2];
            let qt = [q[0] - dot * n[0], q[1] - dot * n[1], q[2] - dot * n[2]];
            let s_new = radial_surface(grid, range, if ok { qt } else { q });
            if ok && s_new.iter().all(|v| v.is_finite()) {
                s = s_new;
            }
        }
        o.copy_from_slice(&s);
    }
    Ok(())
}

/// Where horizontal rays leave a scanned head: see [`ray_exits`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RayExit {
    /// Distance along the ray of the exit (the outer end of a 10 mm bracket halved 24 times).
    pub t: f64,
    /// False when no exit was found within 400 mm.
    pub found: bool,
    /// The ray's start (on the axis) is inside the scanned surface.
    pub starts_inside: bool,
}

/// For horizontal rays from `origin` (x, z; its y is not used) along unit directions `dirs` (y 0)
/// at heights `heights`: where each leaves the scanned head. A point is outside when the scan has
/// no sample at its (col, row) or its radius exceeds the sampled one. The ray is marched outwards
/// in 10 mm steps from 0 to 400 mm; the first step that ends outside, after one that saw the
/// scan, brackets the exit, and bisection halves the bracket 24 times (the same arithmetic as
/// `faceexpr.synthesis.surface._surface_along` did in NumPy, so the same values).
pub fn ray_exits(
    grid: &CylGrid,
    range: &[f32],
    origin: [f64; 3],
    dirs: &[[f64; 3]],
    heights: &[f64],
) -> Result<Vec<RayExit>> {
    check_range(grid, range)?;
    check_len("heights", heights.len(), dirs.len(), "dirs")?;
    let all = origin.iter().chain(dirs.iter().flatten()).chain(heights);
    if all.into_iter().any(|v| !v.is_finite()) {
        return Err(Error::invalid("rays", "origin, directions and heights must be finite"));
    }
    let exits = dirs
        .par_iter()
        .zip(heights.par_iter())
        .map(|(d, &y)| {
            // (outside, the scan has a sample there) at distance t
            let outside = |t: f64| {
                let p = [origin[0] + t * d[0], y, origin[2] + t * d[2]];
                let (col, row, r_p) = grid.locate(p);
                let r_s = sample_range_at(grid, range, col, row);
                if r_s.is_finite() {
                    (r_p > r_s as f64, true)
                } else {
                    (true, false)
                }
            };
            let (mut lo, mut hi, mut found, mut seen) = (0.0f64, 400.0f64, false, false);
            for k in 0..40 {
                let (a, b) = (k as f64 * 10.0, (k + 1) as f64 * 10.0);
                let (out_b, ok_b) = outside(b);
                seen |= ok_b;
                if out_b && seen {
                    (lo, hi, found) = (a, b, true);
                    break;
                }
            }
            for _ in 0..24 {
                let mid = 0.5 * (lo + hi);
                if outside(mid).0 {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            let (out_0, ok_0) = outside(0.0);
            RayExit {
                t: hi,
                found,
                starts_inside: ok_0 && !out_0,
            }
        })
        .collect();
    Ok(exits)
}

/// Bilinear sampling of an `H x W x 3` u8 texture on the grid, as float (0..255), `out` is
/// `N * 3`. Same wrap and edge rules as [`sample_range_into`] (textures have no voids).
pub fn sample_texture_into(grid: &CylGrid, texture: &[u8], cols: &[f64], rows: &[f64], out: &mut [f32]) -> Result<()> {
    grid.validate()?;
    check_len("texture", texture.len(), grid.len() * 3, "n_height * n_theta * 3")?;
    check_cols_rows(cols, rows)?;
    check_len("out", out.len(), cols.len() * 3, "3 * len(cols)")?;
    out.par_chunks_mut(3 * 4096)
        .zip(cols.par_chunks(4096).zip(rows.par_chunks(4096)))
        .for_each(|(dst, (cs, rs))| {
            for ((d, &c), &r) in dst.chunks_mut(3).zip(cs).zip(rs) {
                match bilinear_taps(grid, c, r) {
                    Some((idx, wt)) => {
                        for (ch, dc) in d.iter_mut().enumerate() {
                            let mut acc = 0.0f64;
                            for (&k, &wk) in idx.iter().zip(&wt) {
                                acc += wk * texture.get(k * 3 + ch).copied().unwrap_or(0) as f64;
                            }
                            *dc = acc as f32;
                        }
                    }
                    None => d.fill(f32::NAN),
                }
            }
        });
    Ok(())
}

impl Scan {
    /// `(x, y, z)` of every sample, `H * W * 3` f32 (see [`points_into`]).
    pub fn points(&self) -> Result<Vec<f32>> {
        let mut out = vec![0.0; self.grid.len() * 3];
        points_into(&self.grid, &self.range, &mut out)?;
        Ok(out)
    }

    /// Outward unit normals, `H * W * 3` f32 (see [`normals_into`]).
    pub fn normals(&self) -> Result<Vec<f32>> {
        let mut out = vec![0.0; self.grid.len() * 3];
        normals_into(&self.grid, &self.range, &mut out)?;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::TAU;

    fn cylinder(w: usize, h: usize, r: f32) -> Scan {
        let g = CylGrid::new(w, h, TAU / w as f64, 1.0, 0.3, -5.0).unwrap();
        Scan::new(g, vec![r; w * h], None).unwrap()
    }

    #[test]
    fn points_follow_the_convention() {
        let s = cylinder(8, 3, 2.0);
        let p = s.points().unwrap();
        let (i, j) = (1, 2);
        let th = 0.3 + j as f64 * TAU / 8.0;
        let k = (i * 8 + j) * 3;
        assert!((p[k] as f64 - 2.0 * th.sin()).abs() < 1e-6);
        assert!((p[k + 1] as f64 - (-5.0 + 1.0)).abs() < 1e-6);
        assert!((p[k + 2] as f64 + 2.0 * th.cos()).abs() < 1e-6);
    }

    #[test]
    fn cylinder_normals_are_radial_and_outward() {
        let mut s = cylinder(16, 4, 3.0);
        s.range[5] = f32::NAN;
        let n = s.normals().unwrap();
        let p = s.points().unwrap();
        for k in 0..s.grid.len() {
            if k == 5 {
                assert!(n[k * 3].is_nan());
                continue;
            }
            let radial = [p[k * 3] / 3.0, 0.0, p[k * 3 + 2] / 3.0];
            let dot: f32 = (0..3).map(|a| n[k * 3 + a] * radial[a]).sum();
            // one-sided next to the void: off by half a column at most
            assert!(dot > 0.97, "sample {k}: {dot}");
        }
    }

    #[test]
    fn sampling_wraps_and_refuses_voids() {
        let g = CylGrid::new(4, 2, TAU / 4.0, 1.0, 0.0, 0.0).unwrap();
        let range = vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, f32::NAN];
        let mut out = vec![0.0; 4];
        sample_range_into(&g, &range, &[3.5, -0.5, 0.5, 1.0], &[0.0, 0.0, 0.5, 2.0], &mut out).unwrap();
        assert_eq!(out[0], 2.5);
        assert_eq!(out[1], 2.5);
        assert_eq!(out[2], 3.5);
        assert!(out[3].is_nan(), "row 2 is below the last row");
        let mut one = vec![0.0; 1];
        sample_range_into(&g, &range, &[2.5], &[0.5], &mut one).unwrap();
        assert!(one[0].is_nan());
        sample_range_into(&g, &range, &[0.0], &[2.5], &mut one).unwrap();
        assert!(one[0].is_nan());
    }

    #[test]
    fn locate_inverts_points() {
        let s = cylinder(32, 5, 7.0);
        let p: Vec<f64> = s.points().unwrap().iter().map(|&v| v as f64).collect();
        let mut out = vec![0.0; p.len()];
        locate_into(&s.grid, &p, &mut out).unwrap();
        for k in 0..s.grid.len() {
            let (i, j) = (k / 32, k % 32);
            let dc = (out[k * 3] - j as f64 + 16.0).rem_euclid(32.0) - 16.0; // 31.99999 is column 0
            assert!(dc.abs() < 1e-4, "{k}: {}", out[k * 3]);
            assert!((0.0..32.0).contains(&out[k * 3]));
            assert!((out[k * 3 + 1] - i as f64).abs() < 1e-4);
            assert!((out[k * 3 + 2] - 7.0).abs() < 1e-4);
        }
    }

    #[test]
    fn bad_lengths_are_errors() {
        let s = cylinder(4, 4, 1.0);
        let mut out = vec![0.0; 5];
        assert!(points_into(&s.grid, &s.range, &mut out).is_err());
        assert!(points_into(&s.grid, &s.range[1..], &mut [0.0; 45]).is_err());
        assert!(locate_into(&s.grid, &[1.0, 2.0], &mut [0.0, 0.0]).is_err());
    }
}
