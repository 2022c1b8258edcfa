//! Triangle mesh -> cylindrical scan, as a cylindrical scanner sees the mesh.
//!
//! Every grid sample `(i, j)` casts the horizontal half-line from the axis at height
//! `y_i` towards angle `theta_j`; its radius is the distance to the **outermost** intersection
//! with the mesh (NaN when the ray hits nothing). The axis is the vertical line through
//! `(axis_x, axis_z)`; output radii and angles are relative to it, heights are the mesh's own.
//!
//! The intersection is exact: the plane `y = y_i` cuts each triangle in a segment, and the ray
//! meets that segment where a 2x2 system says (no interpolation of the radius in theta, which
//! is wrong for large triangles). The columns tried for a segment are those between its two
//! end angles, unwrapped across theta = +-pi and shifted by whole turns onto the grid's columns,
//! so triangles straddling the seam are handled like any other.
//!
//! Batches of rows run in parallel (each writes only its own rows); within a batch the
//! triangles are visited in index order and a hit replaces the current one only when strictly
//! farther, so the result (ties included: the lowest triangle index wins) does not depend on the
//! number of threads. Memory is O(T + W * batch) whatever the mesh.
//!
//! Degenerate cases: a triangle lying in a row's plane is skipped (its rays graze it; the
//! neighbours' edges in the plane are hit instead), a plane through a vertex only hits the ray
//! aimed at that vertex, and rays parallel to a cut segment (edge-on) are seen by the neighbours.

use crate::error::{Error, Result};
use crate::grid::CylGrid;
use crate::scan::column_trig;
use rayon::prelude::*;
use std::f64::consts::TAU;

/// What colours the output texture.
#[derive(Clone, Copy, Debug)]
pub enum Shading<'a> {
    /// No texture.
    None,
    /// Per-vertex RGB (`V * 3` u8), interpolated barycentrically.
    Colors(&'a [u8]),
    /// An `h x w x 3` u8 image sampled bilinearly (repeat wrap) at the interpolated uv (origin at
    /// the image's bottom-left, pixel centres at `(k + 0.5) / size`).
    Texture {
        uv: Uv<'a>,
        image: &'a [u8],
        width: usize,
        height: usize,
    },
}

/// Where texture coordinates come from.
#[derive(Clone, Copy, Debug)]
pub enum Uv<'a> {
    /// `V * 2` per-vertex uv.
    PerVertex(&'a [f32]),
    /// `T * 3 * 2` per-corner uv (e.g. [`crate::mesh::GridMesh::triangle_uv`]).
    PerCorner(&'a [f32]),
}

/// The rasterised scan: `H * W` radii (NaN where nothing was hit) and optionally `H * W * 3` RGB.
#[derive(Clone, Debug, PartialEq)]
pub struct Raster {
    pub range: Vec<f32>,
    pub texture: Option<Vec<u8>>,
}

/// Default axis: the `(x, z)` centre of the vertices' bounding box.
pub fn default_axis(vertices: &[f32]) -> Result<[f64; 2]> {
    check_vertices(vertices)?;
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in vertices.chunks_exact(3) {
        for (a, &v) in [p[0], p[2]].iter().enumerate() {
            lo[a] = lo[a].min(v as f64);
            hi[a] = hi[a].max(v as f64);
        }
    }
    Ok([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])])
}

fn check_vertices(vertices: &[f32]) -> Result<()> {
    if vertices.is_empty() || !vertices.len().is_multiple_of(3) {
        return Err(Error::invalid(
            "vertices",
            format!("need V * 3 > 0 values, got {}", vertices.len()),
        ));
    }
    if let Some(k) = vertices.iter().position(|v| !v.is_finite()) {
        return Err(Error::invalid("vertices", format!("vertex {} is not finite", k / 3)));
    }
    Ok(())
}

fn check_inputs(vertices: &[f32], triangles: &[u32], axis: [f64; 2], shading: &Shading) -> Result<()> {
    check_vertices(vertices)?;
    let nv = vertices.len() / 3;
    if triangles.is_empty() || !triangles.len().is_multiple_of(3) {
        return Err(Error::invalid(
            "triangles",
            format!("need T * 3 > 0 indices, got {}", triangles.len()),
        ));
    }
    if let Some(k) = triangles.iter().position(|&t| t as usize >= nv) {
        return Err(Error::invalid(
            "triangles",
            format!(
                "triangle {} indexes vertex {} but there are only {nv}",
                k / 3,
                triangles[k]
            ),
        ));
    }
    if !axis.iter().all(|a| a.is_finite()) {
        return Err(Error::invalid("axis", format!("must be finite, got {axis:?}")));
    }
    let nt = triangles.len() / 3;
    match *shading {
        Shading::None => {}
        Shading::Colors(c) if c.len() != nv * 3 => {
            return Err(Error::invalid(
                "colors",
                format!("has {} values, need V * 3 = {}", c.len(), nv * 3),
            ))
        }
        Shading::Colors(_) => {}
        Shading::Texture {
            uv,
            image,
            width,
            height,
        } => {
            if width == 0 || height == 0 || image.len() != width.saturating_mul(height).saturating_mul(3) {
                return Err(Error::invalid(
                    "texture",
                    format!("{} bytes do not make a {height} x {width} x 3 image", image.len()),
                ));
            }
            let (name, vals, want) = match uv {
                Uv::PerVertex(u) => ("uv", u, nv * 2),
                Uv::PerCorner(u) => ("triangle_uv", u, nt * 6),
            };
            if vals.len() != want {
                return Err(Error::invalid(name, format!("has {} values, need {want}", vals.len())));
            }
            if vals.iter().any(|v| !v.is_finite()) {
                return Err(Error::invalid(name, "has non-finite values"));
            }
        }
    }
    Ok(())
}

/// A triangle relative to the axis, with the rows its height range covers.
struct Tri {
    p: [[f64; 3]; 3],
    rows: (usize, usize),
    cols: Cols,
}

/// The grid columns whose rays may meet a triangle (a superset: each is tested exactly).
#[derive(Clone, Copy)]
enum Cols {
    /// Up to 4 inclusive column intervals (the angular range shifted by whole turns). `run` says
    /// that the hits in an interval are one contiguous run (false for "all columns", where the
    /// run may wrap round the seam).
    Spans {
        n: usize,
        iv: [(usize, usize); 4],
        run: bool,
    },
    /// A grid winding round more often: test each column's angle against `[lo, lo + span]`.
    Angle { lo: f64, span: f64 },
}

impl Cols {
    /// Columns of the angular interval `[lo, hi]` (rad, `hi - lo < 2 pi`), or all columns.
    fn of(grid: &CylGrid, range: Option<(f64, f64)>) -> Cols {
        let w = grid.n_theta;
        let Some((lo, hi)) = range else {
            return Cols::Spans {
                n: 1,
                iv: [(0, w - 1); 4],
                run: false,
            };
        };
        let last = grid.theta((w - 1) as f64);
        let k_lo = ((grid.theta0 - hi) / TAU).ceil();
        let k_hi = ((last - lo) / TAU).floor();
        let turns = k_hi - k_lo;
        if turns.is_nan() || turns > 3.0 {
            return Cols::Angle { lo, span: hi - lo };
        }
        let mut iv = [(0, 0); 4];
        let mut n = 0;
        let mut k = k_lo;
        while k <= k_hi && n < 4 {
            let c_lo = grid.col_of(lo + k * TAU).ceil().max(0.0);
            let c_hi = grid.col_of(hi + k * TAU).floor().min((w - 1) as f64);
            k += 1.0;
            if c_lo <= c_hi {
                iv[n] = (c_lo as usize, c_hi as usize);
                n += 1;
            }
        }
        Cols::Spans { n, iv, run: true }
    }
}

/// Angular range `[lo, hi]` of a triangle seen from the axis (its vertices' angles, unwrapped
/// across +-pi), or `None` when its shadow on the (x, z) plane covers the axis, so every
/// direction may hit it.
fn angular_range(p: &[[f64; 3]; 3]) -> Option<(f64, f64)> {
    let q = p.map(|v| [v[0], v[2]]);
    // the origin inside (or on the boundary of) the projected triangle?
    let side = |a: [f64; 2], b: [f64; 2]| cross2([b[0] - a[0], b[1] - a[1]], [-a[0], -a[1]]);
    let s = [side(q[0], q[1]), side(q[1], q[2]), side(q[2], q[0])];
    if s.iter().all(|&v| v >= 0.0) || s.iter().all(|&v| v <= 0.0) {
        return None;
    }
    let a0 = q[0][0].atan2(-q[0][1]);
    let (mut lo, mut hi) = (a0, a0);
    for v in &q[1..] {
        let mut d = v[0].atan2(-v[1]) - a0;
        d -= (d / TAU).round() * TAU; // the shadow misses the axis: spans less than pi
        lo = lo.min(a0 + d);
        hi = hi.max(a0 + d);
    }
    Some((lo - 1e-9, hi + 1e-9))
}

/// The best hit of one sample so far.
#[derive(Clone, Copy)]
struct Hit {
    t: f64,
    tri: usize,
    bary: [f64; 3],
}

const S_EPS: f64 = 1e-9; // tolerance on the segment parameter, so shared edges leave no cracks
const ROW_EPS: f64 = 1e-9;

/// A cut point: (x, z) and its barycentric coordinates in the triangle.
type Cut = ([f64; 2], [f64; 3]);

/// The segment in which the plane `y` cuts the triangle: end points in (x, z) with their
/// barycentric coordinates, or `None` when the cut is empty, a point, or the triangle lies in the plane.
fn slice(p: &[[f64; 3]; 3], y: f64) -> Option<(Cut, Cut)> {
    let d = [p[0][1] - y, p[1][1] - y, p[2][1] - y];
    // fast path, the usual case: no vertex on the plane, one vertex alone on its side
    if d[0] != 0.0 && d[1] != 0.0 && d[2] != 0.0 {
        let pos = [d[0] > 0.0, d[1] > 0.0, d[2] > 0.0];
        let lone = if pos[1] == pos[2] {
            0
        } else if pos[0] == pos[2] {
            1
        } else {
            2
        };
        if pos[(lone + 1) % 3] == pos[lone] {
            return None; // all on one side
        }
        let cut = |l: usize| -> Cut {
            let u = d[lone] / (d[lone] - d[l]);
            let mut b = [0.0; 3];
            b[lone] = 1.0 - u;
            b[l] = u;
            let x = p[lone][0] + u * (p[l][0] - p[lone][0]);
            let z = p[lone][2] + u * (p[l][2] - p[lone][2]);
            ([x, z], b)
        };
        return Some((cut((lone + 1) % 3), cut((lone + 2) % 3)));
    }
    let mut pts: [Cut; 6] = [([0.0; 2], [0.0; 3]); 6];
    let mut n = 0;
    if d.iter().all(|&v| v == 0.0) {
        return None; // horizontal triangle in the plane: rays graze it
    }
    for (k, l) in [(0usize, 1usize), (1, 2), (2, 0)] {
        let (dk, dl) = (d[k], d[l]);
        if dk == 0.0 && dl == 0.0 {
            // an edge in the plane is the cut itself (the top/bottom rim of a mesh)
            for v in [k, l] {
                let mut b = [0.0; 3];
                b[v] = 1.0;
                pts[n] = ([p[v][0], p[v][2]], b);
                n += 1;
            }
        } else if (dk <= 0.0 && dl >= 0.0) || (dk >= 0.0 && dl <= 0.0) {
            let u = dk / (dk - dl);
            let mut b = [0.0; 3];
            b[k] = 1.0 - u;
            b[l] = u;
            let x = p[k][0] + u * (p[l][0] - p[k][0]);
            let z = p[k][2] + u * (p[l][2] - p[k][2]);
            pts[n] = ([x, z], b);
            n += 1;
        }
    }
    // the farthest pair of cut points is the segment (all lie on one line)
    let mut best = (0, 0, 0.0);
    for a in 0..n {
        for b in a + 1..n {
            let (pa, pb) = (pts[a].0, pts[b].0);
            let dd = (pa[0] - pb[0]).powi(2) + (pa[1] - pb[1]).powi(2);
            if dd > best.2 {
                best = (a, b, dd);
            }
        }
    }
    if n == 0 {
        return None;
    }
    // best.2 == 0: the plane only touches a vertex; a zero-length segment, handled by the caller
    Some((pts[best.0], pts[best.1]))
}

#[inline]
fn cross2(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

/// Intersect the rays of one row with one triangle, keeping the outermost hit per column.
fn raster_row_tri(grid: &CylGrid, trig: &[(f64, f64)], tri: &Tri, ti: usize, y: f64, best: &mut [Hit]) {
    let Some(((p, bp), (q, bq))) = slice(&tri.p, y) else {
        return;
    };
    let e = [q[0] - p[0], q[1] - p[1]];
    let cpe = cross2(p, e);
    let point = e == [0.0, 0.0]; // the plane touches a vertex only (an apex at this height)
    let plen = (p[0] * p[0] + p[1] * p[1]).sqrt();
    // returns whether the ray of column j meets the segment (whether or not it is the outermost)
    let mut try_col = |j: usize| -> bool {
        let (s, c) = trig[j];
        let dir = [s, -c];
        if point {
            // hit when the ray points at the vertex (to rounding)
            let t = dir[0] * p[0] + dir[1] * p[1];
            if t <= 0.0 || cross2(dir, p).abs() > 1e-9 * plen {
                return false;
            }
            if t > best[j].t {
                best[j] = Hit { t, tri: ti, bary: bp };
            }
            return true;
        }
        // t = cross(p, e) / den and u = cross(p, dir) / den; decide on the signs first so that
        // the columns that miss cost no division
        let den = cross2(dir, e);
        let (den, nt, nu) = if den < 0.0 {
            (-den, -cpe, -cross2(p, dir))
        } else {
            (den, cpe, cross2(p, dir))
        };
        if den == 0.0 || nt <= 0.0 || nu < -S_EPS * den || nu > (1.0 + S_EPS) * den {
            return false; // parallel (grazing, seen by the neighbours), behind the axis, or off the segment
        }
        let t = nt / den;
        if t > best[j].t {
            let u = (nu / den).clamp(0.0, 1.0);
            let bary = [0, 1, 2].map(|a| (1.0 - u) * bp[a] + u * bq[a]);
            best[j] = Hit { t, tri: ti, bary };
        }
        true
    };
    match tri.cols {
        Cols::Spans { n, iv, run } => {
            for &(c0, c1) in iv.iter().take(n) {
                // the columns that meet a segment are contiguous: stop after the run
                let mut seen = false;
                for j in c0..=c1 {
                    let hit = try_col(j);
                    if hit {
                        seen = true;
                    } else if seen && run {
                        break;
                    }
                }
            }
        }
        Cols::Angle { lo, span } => {
            for j in 0..grid.n_theta {
                if (grid.theta(j as f64) - lo).rem_euclid(TAU) <= span {
                    try_col(j);
                }
            }
        }
    }
}

fn shade(hit: &Hit, triangles: &[u32], shading: &Shading) -> [u8; 3] {
    let corner = |c: usize| triangles[hit.tri * 3 + c] as usize;
    let rgb = match *shading {
        Shading::None => [0.0; 3],
        Shading::Colors(col) => [0, 1, 2].map(|ch| (0..3).map(|c| hit.bary[c] * col[corner(c) * 3 + ch] as f64).sum()),
        Shading::Texture {
            uv,
            image,
            width,
            height,
        } => {
            let (mut u, mut v) = (0.0, 0.0);
            for c in 0..3 {
                let (uu, vv) = match uv {
                    Uv::PerVertex(a) => (a[corner(c) * 2], a[corner(c) * 2 + 1]),
                    Uv::PerCorner(a) => (a[(hit.tri * 3 + c) * 2], a[(hit.tri * 3 + c) * 2 + 1]),
                };
                u += hit.bary[c] * uu as f64;
                v += hit.bary[c] * vv as f64;
            }
            crate::texture::sample_rgb(image, width, height, u, v, crate::texture::Edge::Repeat)
        }
    };
    rgb.map(|x| (x + 0.5).floor().clamp(0.0, 255.0) as u8)
}

/// Rows rasterised per batch (a rayon task). Memory stays at O(T + BATCH_ROWS * W) per task
/// whatever the mesh (no per-row triangle lists that a hostile mesh could blow up).
const BATCH_ROWS: usize = 16;

/// Rasterise `triangles` (`T * 3` indices into `vertices`, `V * 3` mm) into `grid` around the
/// vertical axis through `(axis[0], axis[1])` = `(x, z)`. See the module docs.
pub fn scan_from_mesh(
    vertices: &[f32],
    triangles: &[u32],
    grid: &CylGrid,
    axis: [f64; 2],
    shading: &Shading,
) -> Result<Raster> {
    grid.validate()?;
    check_inputs(vertices, triangles, axis, shading)?;
    let (w, h) = (grid.n_theta, grid.n_height);
    let vert = |k: u32| {
        let k = k as usize * 3;
        [
            vertices[k] as f64 - axis[0],
            vertices[k + 1] as f64,
            vertices[k + 2] as f64 - axis[1],
        ]
    };
    let tris: Vec<Tri> = triangles
        .par_chunks_exact(3)
        .map(|t| {
            let p = [vert(t[0]), vert(t[1]), vert(t[2])];
            let ymin = p.iter().map(|v| v[1]).fold(f64::INFINITY, f64::min);
            let ymax = p.iter().map(|v| v[1]).fold(f64::NEG_INFINITY, f64::max);
            // rows are numbered downwards: the top of the triangle has the smallest row
            let r0 = (grid.row_of(ymax) - ROW_EPS).ceil().max(0.0);
            let r1 = (grid.row_of(ymin) + ROW_EPS).floor().min((h - 1) as f64);
            let rows = if r0 <= r1 { (r0 as usize, r1 as usize) } else { (1, 0) };
            let cols = Cols::of(grid, angular_range(&p));
            Tri { p, rows, cols }
        })
        .collect();
    let trig = column_trig(grid);
    // row spans apart from the triangles: each batch filters a small contiguous array
    let spans: Vec<(usize, usize)> = tris.iter().map(|t| t.rows).collect();
    let none = Hit {
        t: f64::NEG_INFINITY,
        tri: 0,
        bary: [0.0; 3],
    };
    let shaded = !matches!(shading, Shading::None);
    let n_batches = h.div_ceil(BATCH_ROWS);
    // batches of rows in parallel; inside a batch the triangles are visited in index order
    // (each triangle's rows together, so its data is loaded once per batch)
    let batches: Vec<(Vec<f32>, Vec<u8>)> = (0..n_batches)
        .into_par_iter()
        .map(|b| {
            let b0 = b * BATCH_ROWS;
            let b1 = (b0 + BATCH_ROWS).min(h); // rows b0..b1
            let mut best = vec![none; (b1 - b0) * w];
            for (k, &(r0, r1)) in spans.iter().enumerate() {
                if r0 > r1 || r0 >= b1 || r1 < b0 {
                    continue;
                }
                for i in r0.max(b0)..=r1.min(b1 - 1) {
                    let row = &mut best[(i - b0) * w..(i - b0 + 1) * w];
                    raster_row_tri(grid, &trig, &tris[k], k, grid.height(i as f64), row);
                }
            }
            let rr: Vec<f32> = best
                .iter()
                .map(|hit| if hit.t > 0.0 { hit.t as f32 } else { f32::NAN })
                .collect();
            let mut tt = Vec::new();
            if shaded {
                tt.reserve(best.len() * 3);
                for hit in &best {
                    if hit.t > 0.0 {
                        tt.extend_from_slice(&shade(hit, triangles, shading));
                    } else {
                        tt.extend_from_slice(&[0, 0, 0]);
                    }
                }
            }
            (rr, tt)
        })
        .collect();
    let mut range = Vec::with_capacity(w * h);
    let mut texture = shaded.then(|| Vec::with_capacity(w * h * 3));
    for (rr, tt) in batches {
        range.extend_from_slice(&rr);
        if let Some(t) = texture.as_mut() {
            t.extend_from_slice(&tt);
        }
    }
    Ok(Raster { range, texture })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::mesh_from_range;

    /// A closed-ish cylinder mesh of radius `r` from a grid mesh, offset to `centre`.
    fn cylinder_mesh(r: f32, centre: [f32; 2]) -> (Vec<f32>, Vec<u32>) {
        let g = CylGrid::new(24, 6, TAU / 24.0, 10.0, 0.1, -20.0).unwrap();
        let m = mesh_from_range(&g, &vec![r; g.len()]).unwrap();
        let mut v = m.vertices.clone();
        for p in v.chunks_mut(3) {
            p[0] += centre[0];
            p[2] += centre[1];
        }
        (v, m.triangles)
    }

    #[test]
    fn polygonal_cylinder_radius_is_exact() {
        let (v, t) = cylinder_mesh(50.0, [3.0, -2.0]);
        let axis = default_axis(&v).unwrap();
        assert!((axis[0] - 3.0).abs() < 1e-4 && (axis[1] + 2.0).abs() < 1e-4);
        let g = CylGrid::new(96, 20, TAU / 96.0, 2.0, 0.0, -15.0).unwrap();
        let out = scan_from_mesh(&v, &t, &g, [3.0, -2.0], &Shading::None).unwrap();
        // a 24-gon of circumradius 50: the ray at angle phi from a vertex hits at
        // r = 50 cos(pi/24) / cos(phi - pi/24) for phi in [0, 2pi/24]
        let a = TAU / 24.0;
        for i in 0..20 {
            for j in 0..96 {
                let th = g.theta(j as f64) - 0.1;
                let phi = th.rem_euclid(a);
                let want = 50.0 * (a / 2.0).cos() / (phi - a / 2.0).cos();
                let got = out.range[i * 96 + j] as f64;
                assert!((got - want).abs() < 1e-3, "({i}, {j}): {got} vs {want}");
            }
        }
    }

    #[test]
    fn rows_outside_the_mesh_are_void_and_colors_interpolate() {
        let (v, t) = cylinder_mesh(40.0, [0.0, 0.0]);
        let colors = vec![200u8; v.len()];
        let g = CylGrid::new(32, 40, TAU / 32.0, 2.0, 0.0, -40.0).unwrap();
        let out = scan_from_mesh(&v, &t, &g, [0.0, 0.0], &Shading::Colors(&colors)).unwrap();
        let tex = out.texture.unwrap();
        for i in 0..40 {
            let y = g.height(i as f64);
            let inside = (-20.0..=30.0).contains(&y);
            for j in 0..32 {
                let r = out.range[i * 32 + j];
                assert_eq!(r.is_finite(), inside, "row {i} y {y}");
                if inside {
                    assert_eq!(tex[(i * 32 + j) * 3], 200);
                }
            }
        }
    }

    /// Outermost hit of one ray against triangles, by 3-D Moller-Trumbore (the reference).
    fn brute(v: &[f32], t: &[u32], y: f64, th: f64) -> f64 {
        use glam::DVec3;
        let p = |k: u32| {
            DVec3::new(
                v[k as usize * 3] as f64,
                v[k as usize * 3 + 1] as f64,
                v[k as usize * 3 + 2] as f64,
            )
        };
        let (o, d) = (DVec3::new(0.0, y, 0.0), DVec3::new(th.sin(), 0.0, -th.cos()));
        let mut best = f64::NAN;
        for tri in t.chunks(3) {
            let (a, b, c) = (p(tri[0]), p(tri[1]), p(tri[2]));
            let (e1, e2) = (b - a, c - a);
            let q = d.cross(e2);
            let det = e1.dot(q);
            if det.abs() < 1e-12 {
                continue;
            }
            let s = o - a;
            let u = s.dot(q) / det;
            let r = s.cross(e1);
            let w = d.dot(r) / det;
            let tt = e2.dot(r) / det;
            if u >= 0.0 && w >= 0.0 && u + w <= 1.0 && tt > 0.0 && (best.is_nan() || tt > best) {
                best = tt;
            }
        }
        best
    }

    #[test]
    fn triangles_over_the_axis_and_across_the_seam_match_brute_force() {
        // a tilted triangle whose shadow contains the axis, and one straddling theta = 0
        let v = [
            0.0f32, 0.0, -100.0, 86.6, 10.0, 50.0, -86.6, 20.0, 50.0, // around the axis
            -30.0, 0.0, -120.0, 30.0, 5.0, -120.0, 0.0, 20.0, -125.0, // over theta = 0
        ];
        let t = [0u32, 1, 2, 3, 4, 5];
        let g = CylGrid::new(360, 24, TAU / 360.0, 1.0, 0.0, -2.0).unwrap();
        let out = scan_from_mesh(&v, &t, &g, [0.0, 0.0], &Shading::None).unwrap();
        let mut hits = 0;
        for i in 0..24 {
            for j in 0..360 {
                let want = brute(&v, &t, g.height(i as f64), g.theta(j as f64));
                let got = out.range[i * 360 + j] as f64;
                assert_eq!(got.is_nan(), want.is_nan(), "({i}, {j}): {got} vs {want}");
                if want.is_finite() {
                    hits += 1;
                    assert!((got - want).abs() < 1e-3 * want.max(1.0), "({i}, {j}): {got} vs {want}");
                }
            }
        }
        assert!(hits > 1000);
    }

    #[test]
    fn a_grid_winding_many_turns_terminates() {
        let (v, t) = cylinder_mesh(40.0, [0.0, 0.0]);
        let g = CylGrid::new(8, 4, 1e300, 5.0, 0.0, -10.0).unwrap();
        let out = scan_from_mesh(&v, &t, &g, [0.0, 0.0], &Shading::None).unwrap();
        assert_eq!(out.range.len(), 32);
        let g = CylGrid::new(16, 4, TAU / 16.0 * 3.0, 5.0, 0.0, -10.0).unwrap(); // 3 turns
        let out = scan_from_mesh(&v, &t, &g, [0.0, 0.0], &Shading::None).unwrap();
        assert!(out.range.iter().all(|r| r.is_finite()));
    }

    #[test]
    fn bad_meshes_are_errors() {
        let g = CylGrid::new(8, 8, 0.1, 1.0, 0.0, 0.0).unwrap();
        let v = [0.0f32, 0.0, 1.0, 1.0, 0.0, 1.0, 0.0, 1.0, 1.0];
        assert!(scan_from_mesh(&v, &[0, 1, 3], &g, [0.0; 2], &Shading::None).is_err());
        assert!(scan_from_mesh(&v, &[], &g, [0.0; 2], &Shading::None).is_err());
        let mut bad = v;
        bad[4] = f32::NAN;
        assert!(scan_from_mesh(&bad, &[0, 1, 2], &g, [0.0; 2], &Shading::None).is_err());
        assert!(scan_from_mesh(&v, &[0, 1, 2], &g, [0.0; 2], &Shading::Colors(&[1, 2])).is_err());
    }
}
