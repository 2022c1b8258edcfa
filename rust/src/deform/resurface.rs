//! Move a scan's own surface and rasterise it back onto the scan's grid, in a window.
//!
//! The samples of a window of the grid become the vertices of a triangle mesh (the topology of
//! [`crate::mesh::mesh_from_range`]: voids skipped, so holes stay holes and move with the
//! surface), each vertex moves by its displacement, and [`crate::raster::scan_from_mesh`] casts
//! the grid's own rays at the moved mesh (outermost hit, the scan's own axis). Colours ride on the
//! vertices (the sample's texel), so the texture stays attached to the surface. Outside the
//! window nothing is touched. Inside it, per sample:
//!
//! * **Unmoved** (displacement exactly zero) and valid: the input value is kept bit for bit,
//!   unless the moved surface now passes in front of it (a hit farther out than `KEEP_TOL_MM`).
//! * **Moved** and hit: the raster's radius and colour.
//! * **Moved, valid before, missed now**: rays that graze a mesh boundary (a void's rim) can miss
//!   a surface that barely moved. When the sample moved less than `fill_below_mm`, it keeps its
//!   own colour and takes the cylindrical radius of its moved position; farther moves leave a
//!   void (the surface went away; nothing is invented behind it).
//! * **Isolated samples** (valid, in no mesh cell, so the raster cannot see them) are splatted:
//!   the nearest grid sample of their moved position takes them if it is still void.
//!
//! Deterministic: the raster is thread-count independent, the rest is per sample or serial.

use crate::error::{Error, Result};
use crate::grid::CylGrid;
use crate::mesh::mesh_from_range;
use crate::mesh_to_scan::{scan_from_mesh, Shading};
use crate::scan::column_trig;

/// Tolerance (mm) within which an unmoved sample keeps its input value although the moved mesh
/// was hit there (the re-rasterised unmoved surface differs from the samples only by rounding).
pub const KEEP_TOL_MM: f64 = 1e-3;

/// A window of the grid: rows `row0 .. row0 + n_rows`, columns `col0 .. col0 + n_cols` taken
/// modulo `n_theta` on a periodic grid (so a window may cross the seam).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    pub col0: usize,
    pub n_cols: usize,
    pub row0: usize,
    pub n_rows: usize,
}

impl Window {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.n_cols * self.n_rows
    }

    /// True when the window holds no sample.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn check(&self, grid: &CylGrid) -> Result<()> {
        let (w, h) = (grid.n_theta, grid.n_height);
        if self.n_cols == 0 || self.n_rows == 0 {
            return Err(Error::invalid("window", format!("is empty: {self:?}")));
        }
        if self.row0 + self.n_rows > h || self.col0 >= w || self.n_cols > w {
            return Err(Error::invalid("window", format!("{self:?} exceeds the {h} x {w} grid")));
        }
        if !grid.is_periodic() && self.col0 + self.n_cols > w {
            return Err(Error::invalid(
                "window",
                format!("{self:?} crosses the edge of an open (non-periodic) {h} x {w} grid"),
            ));
        }
        Ok(())
    }

    /// Flat index into the full grid of window sample `(i, j)`.
    #[inline]
    fn full_index(&self, grid: &CylGrid, i: usize, j: usize) -> usize {
        (self.row0 + i) * grid.n_theta + (self.col0 + j) % grid.n_theta
    }

    /// The window as a grid of its own (open, unless it is a whole periodic turn).
    fn grid(&self, grid: &CylGrid) -> Result<CylGrid> {
        CylGrid::new(
            self.n_cols,
            self.n_rows,
            grid.dtheta,
            grid.dy,
            grid.theta(self.col0 as f64),
            grid.height((self.row0 + self.n_rows - 1) as f64),
        )
    }
}

/// Counts of what happened to the window's samples.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ResurfaceStats {
    /// Samples that moved (non-zero displacement).
    pub moved: usize,
    /// Valid samples that became void.
    pub lost: usize,
    /// Void samples that became valid (a moved surface now covers them).
    pub gained: usize,
    /// Missed samples filled from their own moved position (moved < `fill_below_mm`).
    pub filled: usize,
    /// Isolated samples splatted onto their moved position.
    pub splatted: usize,
}

/// The scan to move: its grid, range (`H * W`, NaN voids) and optional texture (`H * W * 3`).
#[derive(Clone, Copy, Debug)]
pub struct ScanView<'a> {
    pub grid: &'a CylGrid,
    pub range: &'a [f32],
    pub texture: Option<&'a [u8]>,
}

/// Move the window's samples by `displacement` (`n_rows * n_cols * 3` mm, row-major over the
/// window; ignored at voids) and write the resurfaced window into `out_range` (`H * W`) and
/// `out_texture` (`H * W * 3`, required exactly when the scan has a texture). The outputs must
/// hold a copy of the input outside the window (only window samples are written).
pub fn resurface_into(
    scan: ScanView<'_>,
    window: Window,
    displacement: &[f32],
    fill_below_mm: f64,
    out_range: &mut [f32],
    out_texture: Option<&mut [u8]>,
) -> Result<ResurfaceStats> {
    let grid = scan.grid;
    check_inputs(
        &scan,
        window,
        displacement,
        fill_below_mm,
        out_range,
        out_texture.as_deref(),
    )?;
    let sub = window.grid(grid)?;
    let (sub_range, sub_tex) = extract(&scan, window);
    let mesh = mesh_from_range(&sub, &sub_range)?;
    let trig = column_trig(&sub);
    let moved_point = |k: usize| {
        let (i, j) = (k / window.n_cols, k % window.n_cols);
        let (s, c) = trig[j];
        let r = sub_range[k] as f64;
        let d = &displacement[k * 3..k * 3 + 3];
        [
            r * s + d[0] as f64,
            sub.height(i as f64) + d[1] as f64,
            -r * c + d[2] as f64,
        ]
    };
    let mut vertices = Vec::with_capacity(mesh.sample_index.len() * 3);
    for &k in &mesh.sample_index {
        vertices.extend(moved_point(k as usize).map(|v| v as f32));
    }
    let colors: Option<Vec<u8>> = sub_tex.as_ref().map(|t| {
        mesh.sample_index
            .iter()
            .flat_map(|&k| t[k as usize * 3..k as usize * 3 + 3].iter().copied())
            .collect()
    });
    let shading = colors.as_deref().map_or(Shading::None, Shading::Colors);
    let raster = if mesh.triangles.is_empty() {
        None
    } else {
        Some(scan_from_mesh(&vertices, &mesh.triangles, &sub, [0.0, 0.0], &shading)?)
    };
    let mut out_texture = out_texture;
    let mut stats = ResurfaceStats::default();
    let is_moved = |k: usize| displacement[k * 3..k * 3 + 3].iter().any(|&v| v != 0.0);
    for k in 0..window.len() {
        let (i, j) = (k / window.n_cols, k % window.n_cols);
        let full = window.full_index(grid, i, j);
        let r_in = sub_range[k];
        let (r_ras, c_ras) = match &raster {
            Some(ras) => (
                ras.range[k],
                ras.texture.as_ref().map(|t| [t[k * 3], t[k * 3 + 1], t[k * 3 + 2]]),
            ),
            None => (f32::NAN, None),
        };
        let moved = r_in.is_finite() && is_moved(k);
        stats.moved += moved as usize;
        let keep_input =
            r_in.is_finite() && !moved && !(r_ras.is_finite() && (r_ras as f64) > r_in as f64 + KEEP_TOL_MM);
        let (r_out, colour) = if keep_input {
            (r_in, sub_tex.as_ref().map(|t| [t[k * 3], t[k * 3 + 1], t[k * 3 + 2]]))
        } else if r_ras.is_finite() {
            (r_ras, c_ras)
        } else if moved && displacement_norm(displacement, k) < fill_below_mm {
            stats.filled += 1;
            let p = moved_point(k);
            (
                (p[0].hypot(p[2])) as f32,
                sub_tex.as_ref().map(|t| [t[k * 3], t[k * 3 + 1], t[k * 3 + 2]]),
            )
        } else {
            (f32::NAN, None)
        };
        stats.lost += (r_in.is_finite() && !r_out.is_finite()) as usize;
        stats.gained += (!r_in.is_finite() && r_out.is_finite()) as usize;
        out_range[full] = r_out;
        if let Some(t) = out_texture.as_deref_mut() {
            t[full * 3..full * 3 + 3].copy_from_slice(&colour.unwrap_or([0, 0, 0]));
        }
    }
    splat_isolated(
        &scan,
        window,
        &sub,
        &mesh,
        &moved_point,
        out_range,
        out_texture,
        &mut stats,
    );
    Ok(stats)
}

fn displacement_norm(displacement: &[f32], k: usize) -> f64 {
    let d = &displacement[k * 3..k * 3 + 3];
    (d[0] as f64).hypot(d[1] as f64).hypot(d[2] as f64)
}

fn check_inputs(
    scan: &ScanView<'_>,
    window: Window,
    displacement: &[f32],
    fill_below_mm: f64,
    out_range: &[f32],
    out_texture: Option<&[u8]>,
) -> Result<()> {
    let grid = scan.grid;
    grid.validate()?;
    let n = grid.len();
    if scan.range.len() != n || out_range.len() != n {
        return Err(Error::invalid(
            "range",
            format!(
                "input {} / output {} samples, the grid has {n}",
                scan.range.len(),
                out_range.len()
            ),
        ));
    }
    match (scan.texture, out_texture) {
        (Some(t), Some(o)) if t.len() == n * 3 && o.len() == n * 3 => {}
        (None, None) => {}
        (t, o) => {
            return Err(Error::invalid(
                "texture",
                format!(
                    "input {:?} / output {:?} values, need both or neither, of H * W * 3 = {}",
                    t.map(<[u8]>::len),
                    o.map(<[u8]>::len),
                    n * 3
                ),
            ))
        }
    }
    window.check(grid)?;
    if displacement.len() != window.len() * 3 {
        return Err(Error::invalid(
            "displacement",
            format!(
                "has {} values, the window needs {}",
                displacement.len(),
                window.len() * 3
            ),
        ));
    }
    if let Some(k) = displacement.iter().position(|v| !v.is_finite()) {
        return Err(Error::invalid(
            "displacement",
            format!("sample {} is not finite", k / 3),
        ));
    }
    if !(fill_below_mm.is_finite() && fill_below_mm >= 0.0) {
        return Err(Error::invalid(
            "fill_below_mm",
            format!("must be finite and >= 0, got {fill_below_mm}"),
        ));
    }
    Ok(())
}

/// The window's range (`n_rows * n_cols`) and texture, copied out of the full grid.
fn extract(scan: &ScanView<'_>, window: Window) -> (Vec<f32>, Option<Vec<u8>>) {
    let mut range = Vec::with_capacity(window.len());
    let mut tex = scan.texture.map(|_| Vec::with_capacity(window.len() * 3));
    for i in 0..window.n_rows {
        for j in 0..window.n_cols {
            let full = window.full_index(scan.grid, i, j);
            range.push(scan.range[full]);
            if let (Some(t), Some(src)) = (tex.as_mut(), scan.texture) {
                t.extend_from_slice(&src[full * 3..full * 3 + 3]);
            }
        }
    }
    (range, tex)
}

/// Splat the valid samples that belong to no triangle onto the nearest sample of their moved
/// position, where that sample is still void. Serial, in sample order.
#[allow(clippy::too_many_arguments)]
fn splat_isolated(
    scan: &ScanView<'_>,
    window: Window,
    sub: &CylGrid,
    mesh: &crate::mesh::GridMesh,
    moved_point: &dyn Fn(usize) -> [f64; 3],
    out_range: &mut [f32],
    mut out_texture: Option<&mut [u8]>,
    stats: &mut ResurfaceStats,
) {
    let mut used = vec![false; mesh.sample_index.len()];
    for &v in &mesh.triangles {
        used[v as usize] = true;
    }
    for (v, &k) in mesh.sample_index.iter().enumerate() {
        if used[v] {
            continue;
        }
        let k = k as usize;
        let (col, row, r) = sub.locate(moved_point(k));
        let (c, rw) = (col.round(), row.round());
        if !(c >= 0.0 && rw >= 0.0 && (c as usize) < window.n_cols && (rw as usize) < window.n_rows) {
            continue;
        }
        let full = window.full_index(scan.grid, rw as usize, c as usize);
        if out_range[full].is_finite() {
            continue;
        }
        out_range[full] = r as f32;
        stats.splatted += 1;
        stats.gained += 1;
        if let (Some(t), Some(src)) = (out_texture.as_deref_mut(), scan.texture) {
            let from = window.full_index(scan.grid, k / window.n_cols, k % window.n_cols);
            t[full * 3..full * 3 + 3].copy_from_slice(&src[from * 3..from * 3 + 3]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::TAU;

    fn cylinder(w: usize, h: usize, r: f32) -> (CylGrid, Vec<f32>, Vec<u8>) {
        let g = CylGrid::new(w, h, TAU / w as f64, 1.0, 0.0, 0.0).unwrap();
        let tex = (0..w * h * 3).map(|k| (k % 251) as u8).collect();
        (g, vec![r; w * h], tex)
    }

    fn run(g: &CylGrid, range: &[f32], tex: &[u8], win: Window, disp: &[f32]) -> (Vec<f32>, Vec<u8>, ResurfaceStats) {
        let (mut r, mut t) = (range.to_vec(), tex.to_vec());
        let view = ScanView {
            grid: g,
            range,
            texture: Some(tex),
        };
        let st = resurface_into(view, win, disp, 1.0, &mut r, Some(&mut t)).unwrap();
        (r, t, st)
    }

    #[test]
    fn zero_displacement_is_the_identity_bit_for_bit() {
        let (g, mut range, tex) = cylinder(64, 20, 50.0);
        range[5 * 64 + 7] = f32::NAN;
        for (k, r) in range.iter_mut().enumerate() {
            *r += (k % 13) as f32 * 0.01;
        }
        let win = Window {
            col0: 60,
            n_cols: 10,
            row0: 2,
            n_rows: 12,
        };
        let (r, t, st) = run(&g, &range, &tex, win, &vec![0.0; win.len() * 3]);
        assert_eq!(
            r.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            range.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        assert_eq!(t, tex);
        assert_eq!(st.moved + st.lost + st.gained, 0);
    }

    #[test]
    fn a_radial_push_raises_the_radius_and_keeps_the_colour() {
        let (g, range, tex) = cylinder(64, 20, 50.0);
        let win = Window {
            col0: 0,
            n_cols: 64,
            row0: 0,
            n_rows: 20,
        };
        // push every sample of rows 5..15 outwards by 2 mm along its own radial direction
        let mut disp = vec![0.0f32; win.len() * 3];
        for i in 5..15 {
            for j in 0..64 {
                let th = g.theta(j as f64);
                let k = (i * 64 + j) * 3;
                disp[k] = (2.0 * th.sin()) as f32;
                disp[k + 2] = (-2.0 * th.cos()) as f32;
            }
        }
        let (r, t, st) = run(&g, &range, &tex, win, &disp);
        for i in 6..14 {
            for j in 0..64 {
                let v = r[i * 64 + j];
                // the chords of the 64-gon of radius 52 are inside the circle by < 0.25 mm
                assert!((v - 52.0).abs() < 0.3, "({i}, {j}): {v}");
            }
        }
        assert_eq!(st.lost, 0);
        // colours interpolate between the samples' own texels: at a sample's ray the moved
        // vertex is hit exactly, so the colour is that sample's
        assert_eq!(
            &t[(10 * 64 + 3) * 3..(10 * 64 + 3) * 3 + 3],
            &tex[(10 * 64 + 3) * 3..(10 * 64 + 3) * 3 + 3]
        );
    }

    #[test]
    fn bad_windows_and_buffers_are_errors() {
        let (g, range, tex) = cylinder(16, 8, 50.0);
        let ok = Window {
            col0: 0,
            n_cols: 4,
            row0: 0,
            n_rows: 4,
        };
        let view = ScanView {
            grid: &g,
            range: &range,
            texture: Some(&tex),
        };
        let mut r = range.clone();
        let mut t = tex.clone();
        let d = vec![0.0f32; ok.len() * 3];
        let big = Window { n_rows: 9, ..ok };
        assert!(resurface_into(view, big, &d, 1.0, &mut r, Some(&mut t)).is_err());
        assert!(resurface_into(view, ok, &d[1..], 1.0, &mut r, Some(&mut t)).is_err());
        assert!(resurface_into(view, ok, &d, f64::NAN, &mut r, Some(&mut t)).is_err());
        assert!(resurface_into(view, ok, &d, 1.0, &mut r, None).is_err());
        let mut nan = d.clone();
        nan[4] = f32::NAN;
        assert!(resurface_into(view, ok, &nan, 1.0, &mut r, Some(&mut t)).is_err());
        let open = CylGrid::new(16, 8, 0.1, 1.0, 0.0, 0.0).unwrap();
        let v2 = ScanView { grid: &open, ..view };
        let seam = Window { col0: 14, ..ok };
        assert!(resurface_into(v2, seam, &d, 1.0, &mut r, Some(&mut t)).is_err());
    }
}
