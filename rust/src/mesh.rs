//! Grid -> triangle mesh: one vertex per valid sample, two triangles per fully valid grid cell,
//! the seam stitched with the same vertices when the grid covers the whole circle.
//!
//! * **Vertices** are the valid (finite) samples in row-major order (a compact index map, no
//!   duplicate seam vertices); `sample_index[v]` is the flat sample index `i * W + j` of vertex `v`.
//! * **Cells** are `(i, j) - (i, j+1) - (i+1, j) - (i+1, j+1)`; on a periodic grid the last column
//!   pairs with column 0. A cell with 4 valid corners gives triangles `(a, b, c)` and
//!   `(b, d, c)` (a = top-left, b = top-right, c = bottom-left, d = bottom-right); with exactly 3
//!   valid corners it gives the one triangle of those three (it touches no void); fewer give none.
//! * **Winding**: `cross(b - a, c - a)` is `cross(d/dcol, d/drow)`, the outward normal of
//!   [`crate::scan::normals_into`], so every triangle is counter-clockwise seen from outside.
//! * **Normals** per vertex are the grid normals; where the grid normal is undefined (an isolated
//!   sample, which no triangle uses) the radial direction is used.
//! * **uv** (origin bottom-left of the texture, pixel centres): `u = (j + 0.5) / W`,
//!   `v = 1 - (i + 0.5) / H`. A seam triangle cannot use per-vertex uv (its column-0 corner
//!   would jump back to u ~ 0), so `triangle_uv` holds per-corner uv where the column-0 corners of
//!   seam cells get `u = (W + 0.5) / W > 1` (a repeating sampler wraps it to column 0).

use crate::error::Result;
use crate::grid::CylGrid;
use crate::scan::{column_trig, normals_into};
use rayon::prelude::*;

/// A triangle mesh of a range image (flat buffers, see the module docs).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GridMesh {
    /// `V * 3` positions, mm.
    pub vertices: Vec<f32>,
    /// `V * 3` outward unit normals.
    pub normals: Vec<f32>,
    /// `V * 2` texture coordinates (origin bottom-left, pixel centres).
    pub uv: Vec<f32>,
    /// `T * 3` vertex indices, counter-clockwise seen from outside.
    pub triangles: Vec<u32>,
    /// `T * 3 * 2` per-corner texture coordinates (correct on seam triangles).
    pub triangle_uv: Vec<f32>,
    /// `V` flat sample index `i * W + j` of each vertex.
    pub sample_index: Vec<u32>,
}

const VOID: u32 = u32::MAX;

/// Triangles of a cell by its validity mask (bit 0 = a top-left, 1 = b top-right,
/// 2 = c bottom-left, 3 = d bottom-right), as corner numbers in that order; see the module docs.
pub(crate) const CELL_TRIS: [&[[usize; 3]]; 16] = [
    &[],
    &[],
    &[],
    &[],
    &[],
    &[],
    &[],
    &[[0, 1, 2]], // a b c
    &[],
    &[],
    &[],
    &[[0, 1, 3]], // a b d
    &[],
    &[[0, 3, 2]],            // a c d
    &[[1, 3, 2]],            // b c d
    &[[0, 1, 2], [1, 3, 2]], // all four
];

/// `v` cut into the runs `stride * start[r] .. stride * start[r + 1]` (`start` ascending from 0,
/// `stride * start.last() == v.len()`): per-row slices of a row-major output that rayon tasks fill
/// side by side, so the order does not depend on the thread count.
pub(crate) fn split_runs<'a, T>(v: &'a mut [T], start: &[usize], stride: usize) -> Vec<&'a mut [T]> {
    let mut runs = Vec::with_capacity(start.len().saturating_sub(1));
    let mut rest = v;
    for pair in start.windows(2) {
        let (run, tail) = std::mem::take(&mut rest).split_at_mut(stride * (pair[1] - pair[0]));
        runs.push(run);
        rest = tail;
    }
    runs
}

/// Mesh a range image; see the module docs for the topology, winding and uv conventions.
pub fn mesh_from_range(grid: &CylGrid, range: &[f32]) -> Result<GridMesh> {
    // normals_into validates grid and range length
    let mut grid_normals = vec![0.0f32; grid.len() * 3];
    normals_into(grid, range, &mut grid_normals)?;
    let (w, h) = (grid.n_theta, grid.n_height);

    // compact index map, serial so vertex order is row-major whatever the thread count
    let mut index = vec![VOID; range.len()];
    let mut sample_index = Vec::new();
    for (k, (r, slot)) in range.iter().zip(index.iter_mut()).enumerate() {
        if r.is_finite() {
            *slot = sample_index.len() as u32;
            sample_index.push(k as u32); // k < MAX_SAMPLES = 2^28
        }
    }
    let nv = sample_index.len();

    let trig = column_trig(grid);
    let mut vertices = vec![0.0f32; nv * 3];
    let mut normals = vec![0.0f32; nv * 3];
    let mut uv = vec![0.0f32; nv * 2];
    // gather per row (row offsets from the index map), so no division per vertex
    let mut row_start = Vec::with_capacity(h + 1);
    row_start.push(0usize);
    for row in range.chunks(w) {
        let prev = row_start.last().copied().unwrap_or(0);
        row_start.push(prev + row.iter().filter(|r| r.is_finite()).count());
    }
    // each row's vertices, normals, uv
    let rows_out = split_runs(&mut vertices, &row_start, 3)
        .into_iter()
        .zip(split_runs(&mut normals, &row_start, 3))
        .zip(split_runs(&mut uv, &row_start, 2));
    let rows_out: Vec<_> = rows_out.enumerate().map(|(i, ((p, n), t))| (i, p, n, t)).collect();
    rows_out.into_par_iter().for_each(|(i, p, n, t)| {
        let y = grid.height(i as f64) as f32;
        let v = (1.0 - (i as f64 + 0.5) / h as f64) as f32;
        let mut k = 0;
        for j in 0..w {
            let r = range[i * w + j];
            if !r.is_finite() {
                continue;
            }
            let (s, c) = trig[j];
            let r = r as f64;
            p[3 * k..3 * k + 3].copy_from_slice(&[(r * s) as f32, y, (-r * c) as f32]);
            let gn = &grid_normals[(i * w + j) * 3..(i * w + j) * 3 + 3];
            if gn[0].is_nan() {
                let sign = if r < 0.0 { -1.0 } else { 1.0 };
                n[3 * k..3 * k + 3].copy_from_slice(&[(sign * s) as f32, 0.0, (-sign * c) as f32]);
            } else {
                n[3 * k..3 * k + 3].copy_from_slice(gn);
            }
            t[2 * k] = ((j as f64 + 0.5) / w as f64) as f32;
            t[2 * k + 1] = v;
            k += 1;
        }
    });

    let periodic = grid.is_periodic() && w > 1;
    let n_cells = if periodic { w } else { w - 1 };
    // u of every unwrapped column 0..=w and v of every row, so corners need no division
    let u_of: Vec<f32> = (0..=w).map(|j| ((j as f64 + 0.5) / w as f64) as f32).collect();
    let v_of: Vec<f32> = (0..h).map(|i| (1.0 - (i as f64 + 0.5) / h as f64) as f32).collect();
    let n_rows = h.saturating_sub(1);
    // wrapped right column without `%` (an integer division per cell dominates otherwise)
    let right = |j: usize| if j + 1 == w { 0 } else { j + 1 };
    // the index rows above and below the cells of row i
    let rows_of = |i: usize| (&index[i * w..(i + 1) * w], &index[(i + 1) * w..(i + 2) * w]);
    let mask = |top: &[u32], bot: &[u32], j: usize, j1: usize| -> usize {
        (top[j] != VOID) as usize
            | ((top[j1] != VOID) as usize) << 1
            | ((bot[j] != VOID) as usize) << 2
            | ((bot[j1] != VOID) as usize) << 3
    };
    // pass 1: triangles per row; pass 2 fills disjoint slices, so the order is row-major for
    // any thread count
    let counts: Vec<usize> = (0..n_rows)
        .into_par_iter()
        .map(|i| {
            let (top, bot) = rows_of(i);
            (0..n_cells).map(|j| CELL_TRIS[mask(top, bot, j, right(j))].len()).sum()
        })
        .collect();
    let mut tri_start = Vec::with_capacity(n_rows + 1);
    tri_start.push(0usize);
    for &c in &counts {
        tri_start.push(tri_start.last().copied().unwrap_or(0) + c);
    }
    let nt = tri_start.last().copied().unwrap_or(0);
    let mut triangles = vec![0u32; nt * 3];
    let mut triangle_uv = vec![0.0f32; nt * 6];
    let tri_rows: Vec<_> = split_runs(&mut triangles, &tri_start, 3)
        .into_iter()
        .zip(split_runs(&mut triangle_uv, &tri_start, 6))
        .collect();
    tri_rows.into_par_iter().enumerate().for_each(|(i, (tris, tuv))| {
        let (top, bot) = rows_of(i);
        let (v_top, v_bot) = (v_of[i], v_of[i + 1]);
        let mut k = 0;
        for j in 0..n_cells {
            let ju = j + 1; // unwrapped column of the right corners (== w on the seam)
            let j1 = right(j);
            let id = [top[j], top[j1], bot[j], bot[j1]];
            let uv = [[u_of[j], v_top], [u_of[ju], v_top], [u_of[j], v_bot], [u_of[ju], v_bot]];
            for tri in CELL_TRIS[mask(top, bot, j, j1)] {
                for &c in tri {
                    tris[k] = id[c];
                    tuv[2 * k..2 * k + 2].copy_from_slice(&uv[c]);
                    k += 1;
                }
            }
        }
    });
    Ok(GridMesh {
        vertices,
        normals,
        uv,
        triangles,
        triangle_uv,
        sample_index,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;
    use std::f64::consts::TAU;

    fn tri_normal(m: &GridMesh, t: usize) -> [f64; 3] {
        let p = |v: u32| {
            let v = v as usize;
            [
                m.vertices[v * 3] as f64,
                m.vertices[v * 3 + 1] as f64,
                m.vertices[v * 3 + 2] as f64,
            ]
        };
        let (a, b, c) = (
            p(m.triangles[t * 3]),
            p(m.triangles[t * 3 + 1]),
            p(m.triangles[t * 3 + 2]),
        );
        let v = glam::DVec3::from_array;
        (v(b) - v(a)).cross(v(c) - v(a)).to_array()
    }

    #[test]
    fn periodic_ring_is_closed_without_duplicates() {
        let g = CylGrid::new(6, 2, TAU / 6.0, 1.0, 0.0, 0.0).unwrap();
        let m = mesh_from_range(&g, &[5.0; 12]).unwrap();
        assert_eq!(m.vertices.len(), 12 * 3);
        assert_eq!(m.triangles.len(), 12 * 3);
        // every edge of a closed ring band is shared by 2 triangles except the 12 boundary edges
        let mut edges: HashMap<(u32, u32), usize> = HashMap::new();
        for t in m.triangles.chunks(3) {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                *edges.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
        assert_eq!(edges.values().filter(|&&c| c == 1).count(), 12);
        assert!(edges.values().all(|&c| c <= 2));
        for t in 0..12 {
            let n = tri_normal(&m, t);
            let v = m.triangles[t * 3] as usize;
            let dot: f64 = (0..3).map(|a| n[a] * m.normals[v * 3 + a] as f64).sum();
            assert!(dot > 0.0, "triangle {t} winds inwards");
        }
        // the seam triangles' per-corner u goes past 1
        assert!(m.triangle_uv.chunks(2).any(|uv| uv[0] > 1.0));
    }

    #[test]
    fn voids_drop_touching_triangles() {
        let g = CylGrid::new(3, 3, 0.1, 1.0, 0.0, 0.0).unwrap();
        let mut r = vec![10.0f32; 9];
        r[4] = f32::NAN; // centre void: every cell has 3 valid corners
        let m = mesh_from_range(&g, &r).unwrap();
        assert_eq!(m.vertices.len(), 8 * 3);
        assert_eq!(m.triangles.len(), 4 * 3);
        assert!(!m.sample_index.contains(&4));
        for t in 0..4 {
            let n = tri_normal(&m, t);
            let v = m.triangles[t * 3] as usize;
            let dot: f64 = (0..3).map(|a| n[a] * m.normals[v * 3 + a] as f64).sum();
            assert!(dot > 0.0);
        }
    }
}
