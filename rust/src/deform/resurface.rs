//! Move a scan's own surface and rasterise it back onto the scan's grid, in a window.
//!
//! The samples of a window of the grid become the vertices of a triangle mesh (the topology of
//! [`crate::mesh::mesh_from_range`]: voids skipped, so holes stay holes and move with the
//! surface), each vertex moves by its displacement, and the grid's own rays are cast at the
//! triangles of the cells that moved (outermost hit about the scan's own axis, the rule of
//! [`crate::mesh_to_scan::scan_from_mesh`], which a test checks this against; a grid mesh needs no
//! generic row-plane cutting: each triangle covers a few samples, found from its projected
//! corners). Colours ride on the vertices (the sample's texel), so the texture stays attached to
//! the surface. Outside the window nothing is touched. Inside it, per sample:
//!
//! * **Unmoved** (displacement exactly zero) and valid: the input value is kept bit for bit,
//!   unless the moved surface now passes in front of it (a hit farther out than `KEEP_TOL_MM`).
//! * **Moved** and hit: the raster's radius and colour.
//! * **Moved, valid before, missed now**: rays that graze a mesh boundary (a void's rim) can miss
//!   a surface that barely moved. When the sample moved less than `fill_below_mm`, it keeps its
//!   own colour and takes the cylindrical radius of its moved position; farther moves leave a
//!   void (the surface went away; nothing is invented behind it).
//! * **Speckle voids** (a void sample whose four neighbours are valid: one lost ray, not a hole in
//!   the surface) are bridged for the mesh from their neighbours, so the cells around them stay
//!   surface, and then put back as a void at the sample nearest their moved position (at their
//!   own sample when they moved less than `fill_below_mm`): a hole of one sample moves with the
//!   surface and stays one sample, instead of growing to the up to four its missing cells cover.
//! * **Isolated samples** (valid, in no mesh cell, so the raster cannot see them) are splatted:
//!   the nearest grid sample of their moved position takes them if it is still void.
//! * **Disoccluded samples**: triangles the scanner saw edge-on ("skirts": they span a depth jump
//!   between neighbouring rays, an occlusion edge, rather than surface) are not rasterised as
//!   surface, except as a last resort (a ray no surface triangle hits) for a skirt that moved as
//!   one piece (its corners' displacements within `COHERENT_MM`: steep surface such as the
//!   chin's underside, not a bridge whose ends move apart). Where a moved skirt alone covers a
//!   sample that was valid and is void now, the
//!   move uncovered ground the scanner never saw (the chin rising off the neck, an ala sliding
//!   over the cheek). Such a sample takes the radius and colour of its background: of the nearest
//!   valid output samples within `DISOCCLUSION_REACH` (an argument; 0 turns the fill off) along
//!   its row and column, the one nearest
//!   the axis, when that is nearer the axis than the sample's input radius by more than
//!   `fill_below_mm` (the uncovered ground
//!   was behind what the sample saw; the depth-image-based-rendering convention: what a moving
//!   foreground reveals is the background next to it). With a finite `deep_gap_mm` (off by
//!   default: `DEEP_GAP_MM` is infinite), when the outermost skirt covering the sample lies more
//!   than that in front of the background, it takes the skirt's hit instead (counted
//!   `stretched`: a skirt that deep is taken for steep surface that stretched, the chin's
//!   underside lifting off the neck). Otherwise, and where no
//!   moved triangle covers the sample (a hole of the surface passing over it), it stays void.
//!
//! Deterministic: the raster is thread-count independent, the rest is per sample or serial.

use crate::error::{Error, Result};
use crate::grid::CylGrid;
use crate::mesh::{split_runs, CELL_TRIS};
use crate::scan::column_trig;
use glam::DVec3;
use rayon::prelude::*;
use std::borrow::Cow;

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
    /// Disoccluded samples filled from their background, or from the skirt in front of it
    /// (`stretched`).
    pub disoccluded: usize,
    /// Disoccluded samples whose covering skirt lies more than [`DEEP_GAP_MM`] in front of their
    /// background: they take the skirt (steep surface stretched), not the background.
    pub stretched: usize,
}

impl ResurfaceStats {
    fn add(&mut self, o: &ResurfaceStats) {
        self.moved += o.moved;
        self.lost += o.lost;
        self.gained += o.gained;
        self.filled += o.filled;
        self.splatted += o.splatted;
        self.disoccluded += o.disoccluded;
        self.stretched += o.stretched;
    }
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
/// `disocclusion_reach`: how far (samples) a disoccluded sample looks for its background
/// ([`DISOCCLUSION_REACH`] by default; 0 leaves every disoccluded sample void); `deep_gap_mm`:
/// how far in front of its background a disoccluded sample's skirt must lie for the sample to
/// take the skirt instead ([`DEEP_GAP_MM`] by default; `inf`: never; NaN or negative is an error).
#[allow(clippy::too_many_arguments)]
pub fn resurface_into(
    scan: ScanView<'_>,
    window: Window,
    displacement: &[f32],
    fill_below_mm: f64,
    disocclusion_reach: usize,
    deep_gap_mm: f64,
    out_range: &mut [f32],
    out_texture: Option<&mut [u8]>,
) -> Result<ResurfaceStats> {
    let grid = scan.grid;
    check_inputs(
        &scan,
        window,
        displacement,
        (fill_below_mm, deep_gap_mm),
        out_range,
        out_texture.as_deref(),
    )?;
    let sub = window.grid(grid)?;
    let (sub_range, sub_tex) = extract(&scan, window);
    // speckle voids are bridged for the mesh and put back where they moved to (see the module docs)
    // (copies for the mesh only where there is a speckle to bridge)
    let speckles = find_speckles(&sub, &sub_range);
    let (mut mesh_range, mut mesh_disp) = (Cow::Borrowed(&sub_range[..]), Cow::Borrowed(displacement));
    let mut mesh_tex = sub_tex.as_deref().map(Cow::Borrowed);
    if !speckles.is_empty() {
        let tex = mesh_tex.as_mut().map(|t| t.to_mut().as_mut_slice());
        bridge_speckles(&speckles, mesh_range.to_mut(), mesh_disp.to_mut(), tex);
    }
    let speckles: Vec<usize> = speckles.into_iter().map(|(k, _)| k).collect();
    let trig = column_trig(&sub);
    // every window sample's neutral position, and where its displacement takes it (computed once:
    // a vertex is shared by up to six triangles)
    let nc = window.n_cols;
    let mut neutral = vec![[0.0f64; 3]; window.len()];
    let mut moved = vec![[0.0f64; 3]; window.len()];
    let mut moved_at = vec![false; window.len()];
    if nc > 0 {
        neutral
            .par_chunks_mut(nc)
            .zip(moved.par_chunks_mut(nc))
            .zip(moved_at.par_chunks_mut(nc))
            .enumerate()
            .for_each(|(i, ((neutral, moved), moved_at))| {
                let y = sub.height(i as f64);
                for j in 0..nc {
                    let k = i * nc + j;
                    let (s, c) = trig[j];
                    let r = mesh_range[k] as f64;
                    let p = [r * s, y, -r * c];
                    let d = &mesh_disp[k * 3..k * 3 + 3];
                    neutral[j] = p;
                    moved[j] = [p[0] + d[0] as f64, p[1] + d[1] as f64, p[2] + d[2] as f64];
                    moved_at[j] = mesh_range[k].is_finite() && d.iter().any(|&v| v != 0.0);
                }
            });
    }
    let is_moved = |k: usize| moved_at[k];
    let cells = GridCells::new(&sub, &mesh_range, &moved_at, &neutral, &mesh_disp);
    let (hits, skirt_hits) = cells.rasterise(&sub, &moved);
    let texel = |k: usize| sub_tex.as_ref().map(|t| [t[k * 3], t[k * 3 + 1], t[k * 3 + 2]]);
    // one sample of the window: its output radius and colour; what happened to it is counted in
    // `st`
    let compose = |k: usize, st: &mut ResurfaceStats| -> (f32, Option<[u8; 3]>) {
        let r_in = sub_range[k];
        let hit = hits[k];
        let this_moved = is_moved(k);
        st.moved += this_moved as usize;
        let in_front = hit.t > r_in as f64 + KEEP_TOL_MM;
        let keep_input = r_in.is_finite() && !this_moved && (!in_front || hit.low);
        // a valid sample that barely moved keeps its own moved position rather than a skirt's
        // hit (which may be another skirt in front of it); asked only off the common path (a
        // surface hit), where the norm is worth computing
        let barely = || this_moved && r_in.is_finite() && displacement_norm(displacement, k) < fill_below_mm;
        let (r_out, colour) = if keep_input {
            (r_in, texel(k))
        } else if hit.t > 0.0 && !(hit.low && barely()) {
            (hit.t as f32, mesh_tex.as_ref().map(|t| cells.shade(&hit, t)))
        } else if barely() {
            st.filled += 1;
            let p = moved[k];
            ((p[0].hypot(p[2])) as f32, texel(k))
        } else {
            (f32::NAN, None)
        };
        st.lost += (r_in.is_finite() && !r_out.is_finite()) as usize;
        st.gained += (!r_in.is_finite() && r_out.is_finite()) as usize;
        (r_out, colour)
    };
    // the window's rows are whole rows of the output: each rayon task writes its own
    let w_full = grid.n_theta;
    let rows_r = &mut out_range[window.row0 * w_full..(window.row0 + window.n_rows) * w_full];
    let mut out_texture = out_texture;
    let rows_t: Vec<Option<&mut [u8]>> = match out_texture.as_deref_mut() {
        Some(t) => t[window.row0 * w_full * 3..(window.row0 + window.n_rows) * w_full * 3]
            .chunks_mut(w_full * 3)
            .map(Some)
            .collect(),
        None => (0..window.n_rows).map(|_| None).collect(),
    };
    let per_row: Vec<ResurfaceStats> = rows_r
        .par_chunks_mut(w_full)
        .zip(rows_t.into_par_iter())
        .enumerate()
        .map(|(i, (row_r, mut row_t))| {
            let mut st = ResurfaceStats::default();
            // the window's column j is the grid's col0 + j, wrapped once (col0 < W, n_cols <= W)
            for j in 0..nc {
                let col = window.col0 + j;
                let col = if col >= w_full { col - w_full } else { col };
                let (r, colour) = compose(i * nc + j, &mut st);
                row_r[col] = r;
                if let Some(t) = row_t.as_deref_mut() {
                    t[col * 3..col * 3 + 3].copy_from_slice(&colour.unwrap_or([0, 0, 0]));
                }
            }
            st
        })
        .collect();
    let mut stats = ResurfaceStats::default();
    per_row.iter().for_each(|s| stats.add(s));
    splat_isolated(
        &scan,
        window,
        &sub,
        &cells,
        &moved,
        out_range,
        out_texture.as_deref_mut(),
        &mut stats,
    );
    let uncovered = Disocclusion {
        scan: &scan,
        window,
        skirt: &skirt_hits,
        gap_mm: fill_below_mm,
        reach: disocclusion_reach,
        deep_gap_mm,
    };
    let shade_skirt = |hit: &Hit| mesh_tex.as_ref().map(|t| cells.shade(hit, t));
    uncovered.fill(out_range, out_texture.as_deref_mut(), &shade_skirt, &mut stats);
    let voids = SpeckleVoids {
        scan: &scan,
        window,
        sub: &sub,
        input: &sub_range,
        fill_below_mm,
    };
    voids.put_back(&speckles, &moved, &mesh_disp, out_range, out_texture, &mut stats);
    Ok(stats)
}

/// The window's displacement (`n_rows * n_cols * 3`, as [`resurface_into`] takes it) from the
/// displacements `disp` (`M * 3` mm) of grid samples `support` (`M` flat indices `row * W + col`):
/// zero displacements are skipped (they may lie outside the window), a non-zero one outside the
/// window or a non-finite one is an error, an index outside the grid always.
pub fn window_displacement(grid: &CylGrid, window: Window, support: &[i64], disp: &[f64]) -> Result<Vec<f32>> {
    window.check(grid)?;
    if disp.len() != support.len() * 3 {
        return Err(Error::invalid(
            "displacement",
            format!("has {} values for {} samples (need M * 3)", disp.len(), support.len()),
        ));
    }
    let w = grid.n_theta;
    let mut out = vec![0.0f32; window.len() * 3];
    for (m, (&idx, d)) in support.iter().zip(disp.chunks_exact(3)).enumerate() {
        if idx < 0 || idx as usize >= grid.len() {
            return Err(Error::invalid(
                "support",
                format!("index {idx} (entry {m}) is outside the grid of {} samples", grid.len()),
            ));
        }
        if d.iter().all(|&v| v == 0.0) {
            continue;
        }
        if let Some(a) = d.iter().position(|v| !v.is_finite()) {
            return Err(Error::invalid(
                "displacement",
                format!("sample {m} axis {a} is not finite"),
            ));
        }
        let (row, col) = (idx as usize / w, idx as usize % w);
        let dc = if grid.is_periodic() {
            (col + w - window.col0 % w) % w
        } else {
            col.wrapping_sub(window.col0)
        };
        let dr = row.wrapping_sub(window.row0);
        if dr >= window.n_rows || dc >= window.n_cols {
            return Err(Error::invalid(
                "support",
                format!("sample {idx} (entry {m}) moves but lies outside the window {window:?}"),
            ));
        }
        let k = (dr * window.n_cols + dc) * 3;
        for a in 0..3 {
            out[k + a] = d[a] as f32;
        }
    }
    Ok(out)
}

/// The outermost hit of one ray: distance from the axis (`-inf` for none), the triangle (an index
/// into [`GridCells::tris`]) and the barycentric weights of its second and third corners (the
/// first is `1 - b1 - b2`, computed as [`ray_hit`] does, so the same bits).
#[derive(Clone, Copy, Debug)]
struct Hit {
    t: f64,
    b1: f64,
    b2: f64,
    tri: u32,
    /// From a coherent skirt (a last resort: no surface triangle hit this ray).
    low: bool,
}

const NO_HIT: Hit = Hit {
    t: f64::NEG_INFINITY,
    b1: 0.0,
    b2: 0.0,
    tri: 0,
    low: false,
};

/// What a triangle of the moved mesh is to the raster.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum TriKind {
    /// Surface the scanner saw: rasterised.
    Surface,
    /// Seen edge-on ([`is_skirt`]): only marks the samples it covers (what a move uncovers).
    Skirt,
    /// A skirt that moved as one piece (corner displacements within [`COHERENT_MM`]): steep
    /// surface such as the chin's underside, hit as a last resort where no surface triangle is.
    CoherentSkirt,
}

/// The triangles of the window's cells that touch a moved sample (the topology of
/// [`crate::mesh::mesh_from_range`]: a cell's triangles by its validity mask), in cell order.
struct GridCells {
    /// Corner sample indices of each active triangle, in row-major cell order.
    tris: Vec<[usize; 3]>,
    /// What each triangle of `tris` is to the raster.
    kind: Vec<TriKind>,
    /// `tris[row_start[i]..row_start[i + 1]]` are the triangles of cell row `i` (its corners on
    /// rows `i` and `i + 1`).
    row_start: Vec<usize>,
    /// Valid samples that belong to no cell triangle at all.
    isolated: Vec<usize>,
    /// Samples that are a corner of a cell with triangles and a moved corner (a superset of the
    /// corners of `tris`): the rasteriser projects only these.
    corner: Vec<bool>,
}

impl GridCells {
    fn new(sub: &CylGrid, range: &[f32], moved_at: &[bool], neutral: &[[f64; 3]], disp: &[f32]) -> Self {
        let (w, h) = (sub.n_theta, sub.n_height);
        let periodic = sub.is_periodic() && w > 1;
        let n_cells = if periodic { w } else { w.saturating_sub(1) };
        let n_cell_rows = h.saturating_sub(1);
        // each cell's validity mask (the `CELL_TRIS` index) and whether a corner moved, once per
        // cell, a cell row per task: the triangle pass and the per-sample pass both read them
        let mut cells = vec![(0u8, false); n_cell_rows * n_cells];
        if n_cells > 0 {
            cells.par_chunks_mut(n_cells).enumerate().for_each(|(i, row)| {
                for (j, cell) in row.iter_mut().enumerate() {
                    let id = cell_corners(i, j, w);
                    let mask = id
                        .iter()
                        .enumerate()
                        .fold(0u8, |m, (b, &k)| m | (range[k].is_finite() as u8) << b);
                    *cell = (mask, id.iter().any(|&k| moved_at[k]));
                }
            });
        }
        let cell_tris = |c: (u8, bool)| if c.1 { CELL_TRIS[c.0 as usize] } else { &[] };
        // the triangle lists: counted per cell row, then each row's run filled in parallel (in
        // row-major cell order: the raster visits triangles in order)
        let mut row_start = Vec::with_capacity(n_cell_rows + 1);
        row_start.push(0);
        let counts: Vec<usize> = (0..n_cell_rows)
            .into_par_iter()
            .map(|i| {
                let row = &cells[i * n_cells..(i + 1) * n_cells];
                row.iter().map(|&c| cell_tris(c).len()).sum()
            })
            .collect();
        for c in &counts {
            row_start.push(row_start.last().unwrap() + c);
        }
        let n_tris = *row_start.last().unwrap();
        let mut tris = vec![[0usize; 3]; n_tris];
        let mut kind = vec![TriKind::Surface; n_tris];
        // the largest difference (mm) between two corners' displacements
        let spread = |t: [usize; 3]| {
            let d = t.map(|k| DVec3::new(disp[k * 3] as f64, disp[k * 3 + 1] as f64, disp[k * 3 + 2] as f64));
            (d[0] - d[1])
                .length()
                .max((d[1] - d[2]).length())
                .max((d[2] - d[0]).length())
        };
        split_runs(&mut tris, &row_start, 1)
            .into_par_iter()
            .zip(split_runs(&mut kind, &row_start, 1))
            .enumerate()
            .for_each(|(i, (out_t, out_k))| {
                let mut n = 0;
                for j in 0..n_cells {
                    let id = cell_corners(i, j, w);
                    for tri in cell_tris(cells[i * n_cells + j]) {
                        let t = [id[tri[0]], id[tri[1]], id[tri[2]]];
                        // a skirt across a depth jump (an occlusion edge, the slit between the
                        // lips) is not surface: a tiny sideways move would let it cover the
                        // samples behind. It is kept to find what the move uncovers.
                        out_k[n] = if !is_skirt(t.map(|k| neutral[k])) {
                            TriKind::Surface
                        } else if spread(t) < COHERENT_MM {
                            TriKind::CoherentSkirt
                        } else {
                            TriKind::Skirt
                        };
                        out_t[n] = t;
                        n += 1;
                    }
                }
            });
        // per sample, from the (up to four) cells around it: a valid sample is isolated when none
        // of them gives it a triangle (a cell with triangles, 3 or 4 valid corners, covers every
        // valid corner, so a non-empty cell around a valid sample is enough); it is a corner when
        // one of them has triangles and a moved corner. Per cell, bit 0: it has triangles; bit 1:
        // and a moved corner
        let flags: Vec<u8> = cells
            .par_iter()
            .map(|&(mask, any_moved)| {
                let non_empty = !CELL_TRIS[mask as usize].is_empty();
                non_empty as u8 | ((non_empty && any_moved) as u8) << 1
            })
            .collect();
        let mut corner = vec![false; w * h];
        let isolated: Vec<Vec<usize>> = corner
            .par_chunks_mut(w.max(1))
            .enumerate()
            .map(|(i, corner_row)| {
                // the flags of the cells above and below the sample row, or-ed per cell column
                let mut both = vec![0u8; n_cells];
                for ci in [i.checked_sub(1), (i + 1 < h).then_some(i)].into_iter().flatten() {
                    let row = &flags[ci * n_cells..(ci + 1) * n_cells];
                    both.iter_mut().zip(row).for_each(|(b, &f)| *b |= f);
                }
                let mut isolated = Vec::new();
                for (j, is_corner) in corner_row.iter_mut().enumerate() {
                    let left = if j > 0 {
                        both[j - 1]
                    } else if periodic {
                        both[w - 1]
                    } else {
                        0
                    };
                    let f = left | if j < n_cells { both[j] } else { 0 };
                    *is_corner = f & 2 != 0;
                    if f & 1 == 0 && range[i * w + j].is_finite() {
                        isolated.push(i * w + j);
                    }
                }
                isolated
            })
            .collect();
        GridCells {
            tris,
            kind,
            row_start,
            isolated: isolated.concat(),
            corner,
        }
    }

    /// Cast every ray of `sub` at the moved triangles: the outermost surface (non-skirt) hit per
    /// sample, else the outermost coherent skirt's (flagged `low`: whichever order the triangles
    /// come in, a surface hit replaces it), and the outermost moved skirt's hit of any kind
    /// (`t = -inf` where no moved skirt covers the sample). Bands of
    /// rows run in parallel, each visiting the triangles that can reach it in index order, so the
    /// result does not depend on the thread count.
    fn rasterise(&self, sub: &CylGrid, moved: &[[f64; 3]]) -> (Vec<Hit>, Vec<Hit>) {
        let (w, h) = (sub.n_theta, sub.n_height);
        let turn = std::f64::consts::TAU / sub.dtheta;
        // every moved sample's projected (col, row), once (shared by up to six triangles)
        let cr_of: Vec<[f64; 2]> = moved
            .par_iter()
            .zip(self.corner.par_iter())
            .map(|(p, &used)| {
                if used {
                    [(p[0].atan2(-p[2]) - sub.theta0) / sub.dtheta, sub.row_of(p[1])]
                } else {
                    [0.0; 2] // no triangle has this corner
                }
            })
            .collect();
        // projected (col, row) bounds of every triangle (columns unwrapped next to its cell), a
        // cell row per task, as integer boxes, and how far any triangle's projected rows reach
        // above and below its own cell row (the largest vertical move, in rows). A triangle's
        // first corner is on its cell's upper row (`CELL_TRIS`), so the cell row `i` and the
        // column its corners are unwrapped next to come without a division.
        let bounds = |tri: &[usize; 3], i: usize| {
            let j_ref = (tri[0] - i * w) as f64;
            let cr = tri.map(|k| {
                let [col, row] = cr_of[k];
                [unwrap_near(col, j_ref, turn), row]
            });
            let lo = [0, 1].map(|a| cr.iter().map(|v| v[a]).fold(f64::INFINITY, f64::min));
            let hi = [0, 1].map(|a| cr.iter().map(|v| v[a]).fold(f64::NEG_INFINITY, f64::max));
            (lo, hi)
        };
        let mut boxes: Vec<TriBox> = vec![TriBox::default(); self.tris.len()];
        let (up, down) = split_runs(&mut boxes, &self.row_start, 1)
            .into_par_iter()
            .enumerate()
            .map(|(i, out)| {
                let (mut up, mut down) = (0.0f64, 0.0f64);
                let cell_row = i as f64;
                for (slot, tri) in out.iter_mut().zip(&self.tris[self.row_start[i]..]) {
                    let (lo, hi) = bounds(tri, i);
                    *slot = TriBox::of(lo, hi);
                    up = up.max(cell_row - lo[1]);
                    down = down.max(hi[1] - (cell_row + 1.0));
                }
                (up, down)
            })
            .reduce(|| (0.0, 0.0), |a, b| (a.0.max(b.0), a.1.max(b.1)));
        // a triangle of cell row `i` spans projected rows within `[i - up, i + 1 + down]`, so the
        // band of rows `b0 .. b1` can only be reached by cell rows `b0 - 1 - down ..= b1 - 1 + up`:
        // a contiguous run of `tris` (cell order), which each band filters by the exact bounds.
        // Every band sees its triangles in index order whatever the split, so the result does not
        // depend on the thread count.
        let (up, down) = (ceil(up) as usize, ceil(down) as usize);
        let n_cell_rows = self.row_start.len() - 1;
        let candidates = |b0: usize, b1: usize| {
            let first = b0.saturating_sub(1 + down);
            let last = (b1 - 1 + up).min(n_cell_rows.saturating_sub(1));
            if n_cell_rows == 0 || first > last {
                return 0..0;
            }
            self.row_start[first]..self.row_start[last + 1]
        };
        let trig = column_trig(sub);
        let periodic = sub.is_periodic();
        let mut hits = vec![NO_HIT; w * h];
        let mut skirt_hits = vec![NO_HIT; w * h];
        hits.par_chunks_mut(w * BAND_ROWS)
            .zip(skirt_hits.par_chunks_mut(w * BAND_ROWS))
            .enumerate()
            .for_each(|(b, (band, band_skirt))| {
                let b0 = b * BAND_ROWS;
                let b1 = b0 + band.len() / w;
                let (band_lo, band_hi) = (b0 as i64, b1 as i64 - 1);
                for k in candidates(b0, b1) {
                    let bx = boxes[k];
                    let (r0, r1) = (bx.rows.0.max(band_lo), bx.rows.1.min(band_hi));
                    if r0 > r1 {
                        continue; // this triangle does not reach the band
                    }
                    let tri = self.tris[k];
                    let v = RayTri::new(tri.map(|k| moved[k]));
                    for i in r0 as usize..=r1 as usize {
                        let y = sub.height(i as f64);
                        for jj in bx.cols.0..=bx.cols.1 {
                            let Some(j) = wrap_col(jj, w as i64, periodic) else {
                                continue;
                            };
                            let (s, c) = trig[j];
                            if let Some((tt, bary)) = ray_hit(y, s, c, &v) {
                                let surface = self.kind[k] == TriKind::Surface;
                                let hit = Hit {
                                    t: tt,
                                    b1: bary[1],
                                    b2: bary[2],
                                    tri: k as u32,
                                    low: !surface,
                                };
                                if !surface {
                                    let outer = &mut band_skirt[(i - b0) * w + j];
                                    if tt > outer.t {
                                        *outer = hit;
                                    }
                                    // last resort: only where no surface triangle was hit
                                    let slot = &mut band[(i - b0) * w + j];
                                    let free = slot.low || slot.t == f64::NEG_INFINITY;
                                    if self.kind[k] == TriKind::CoherentSkirt && free && tt > slot.t {
                                        *slot = hit;
                                    }
                                    continue;
                                }
                                let slot = &mut band[(i - b0) * w + j];
                                if slot.low || tt > slot.t {
                                    *slot = hit;
                                }
                            }
                        }
                    }
                }
            });
        (hits, skirt_hits)
    }

    /// Barycentric mix of the corners' texels, rounded like the mesh rasteriser's.
    fn shade(&self, hit: &Hit, texture: &[u8]) -> [u8; 3] {
        let corners = self.tris[hit.tri as usize];
        let bary = [1.0 - hit.b1 - hit.b2, hit.b1, hit.b2];
        let texels = corners.map(|c| {
            let t = &texture[c * 3..c * 3 + 3];
            [t[0] as f64, t[1] as f64, t[2] as f64]
        });
        [0, 1, 2].map(|ch| {
            // the corners summed in order (the mesh rasteriser's bits)
            let v = bary[0] * texels[0][ch] + bary[1] * texels[1][ch] + bary[2] * texels[2][ch];
            // `as` truncates towards zero and saturates (NaN -> 0): for v + 0.5 >= 0 that is
            // floor, below it both give 0; the same bytes as floor + clamp without a libm call
            (v + 0.5) as u8
        })
    }
}

/// The corner sample indices (a top-left, b top-right, c bottom-left, d bottom-right, the
/// `CELL_TRIS` order) of cell `(i, j)` of a grid `w` samples wide (the last column's cell wraps
/// to column 0: only built where the grid is periodic).
#[inline(always)]
fn cell_corners(i: usize, j: usize, w: usize) -> [usize; 4] {
    let j1 = if j + 1 == w { 0 } else { j + 1 };
    [i * w + j, i * w + j1, (i + 1) * w + j, (i + 1) * w + j1]
}

/// `x.floor()` for finite `|x| < 2^63` without a libm call (the crate's baseline target has no
/// SSE4.1 rounding instruction, and these run per triangle): the same value.
#[inline(always)]
fn floor(x: f64) -> f64 {
    let t = x as i64 as f64;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

/// `x.ceil()` for finite `|x| < 2^63`, as [`floor`].
#[inline(always)]
fn ceil(x: f64) -> f64 {
    let t = x as i64 as f64;
    if t < x {
        t + 1.0
    } else {
        t
    }
}

/// Column `col` moved by whole turns next to `j_ref` (`col - round((col - j_ref) / turn) * turn`);
/// within a quarter turn the rounding is 0, and between three quarters and five quarters of a
/// turn it is +-1 (`atan2`'s branch cut crosses a window across the back: half of its corners),
/// so the division and libm's `round` are skipped there (the same values: `col -+ 1.0 * turn`).
#[inline(always)]
fn unwrap_near(col: f64, j_ref: f64, turn: f64) -> f64 {
    let diff = col - j_ref;
    let a = diff.abs();
    if a < 0.25 * turn {
        col
    } else if a > 0.75 * turn && a < 1.25 * turn {
        if diff > 0.0 {
            col - turn
        } else {
            col + turn
        }
    } else {
        col - (diff / turn).round() * turn
    }
}

/// Column `jj` of a window `w` columns wide, wrapped once on a periodic grid, or None outside an
/// open one. A projected triangle's columns lie within a turn of its cell (`unwrap_near`), so one
/// wrap is enough; a column further out (a degenerate grid) falls back to `rem_euclid`.
#[inline(always)]
fn wrap_col(jj: i64, w: i64, periodic: bool) -> Option<usize> {
    if (0..w).contains(&jj) {
        Some(jj as usize)
    } else if !periodic {
        None
    } else if (-w..0).contains(&jj) {
        Some((jj + w) as usize)
    } else if (w..2 * w).contains(&jj) {
        Some((jj - w) as usize)
    } else {
        Some(jj.rem_euclid(w) as usize)
    }
}

/// A triangle whose neutral normal is within this cosine of perpendicular to the scanner ray
/// (80 degrees) spans a depth jump between neighbouring rays (an occlusion edge) rather than
/// surface the scanner saw; the moved mesh leaves it out as surface. Chosen with
/// [`DISOCCLUSION_REACH`] on the tuning heads (seeds 2000-2004 of
/// `benchmarks/synthesis/TUNING_surface.md`, section "Occlusion edges"): at 85 degrees a bridge
/// of 80-85 degrees across the alar groove or the lips could land 3.5 mm in front of the truth.
const SKIRT_COS: f64 = 0.174;

/// A skirt whose corners' displacements differ by less than this (mm) moved as one piece: steep
/// surface the scanner saw at a grazing angle (the chin's underside) rather than a bridge between
/// a foreground and a background that move apart; it is rasterised as a last resort, where no
/// surface triangle is hit. Chosen on the tuning heads with the rest of the occlusion-edge rule.
pub const COHERENT_MM: f64 = 0.35;

/// How far (samples, along the row and the column) a disoccluded sample looks for its background.
pub const DISOCCLUSION_REACH: usize = 3;

/// A disoccluded sample whose outermost covering skirt lies more than this (mm) in front of its
/// background takes the skirt instead (the rule's idea: no groove the move could open is that
/// deep, so such a skirt is steep surface that stretched, the chin's underside over the neck).
/// Off by default (`inf`: the background is always taken): chosen at 12 mm on five tuning heads,
/// where 12 mm and off were the same to one sample over 3 mm, it put more samples over 3 mm than
/// off on fifteen more (where the chin's underside had lifted away and the truth sees the neck
/// behind the skirt): `benchmarks/synthesis/TUNING_surface.md`, "Deep gaps on twenty tuning
/// heads". A finite value turns it on (`deep_gap_mm` of the native entries).
pub const DEEP_GAP_MM: f64 = f64::INFINITY;

/// True for a triangle (neutral corner positions) seen edge-on by the scanner's rays.
fn is_skirt(v: [[f64; 3]; 3]) -> bool {
    let [a, b, c] = v.map(DVec3::from_array);
    let n = (b - a).cross(c - a);
    let (cx, cz) = ((v[0][0] + v[1][0] + v[2][0]) / 3.0, (v[0][2] + v[1][2] + v[2][2]) / 3.0);
    // |cos| < SKIRT_COS compared in squares: no square root, no hypot (this runs per triangle)
    let (nn2, rr2) = (n.length_squared(), cx * cx + cz * cz);
    if !(nn2 > 0.0 && rr2 > 0.0) {
        return true;
    }
    let dot = n.x * cx + n.z * cz;
    dot * dot < SKIRT_COS * SKIRT_COS * nn2 * rr2
}

/// Rows of the window per rayon task of the rasteriser (each band visits only the triangles whose
/// projected rows reach it).
const BAND_ROWS: usize = 16;

/// The lattice rows and columns (columns unwrapped next to the triangle's cell) inside a
/// triangle's projected bounds: `ceil(lo)..=floor(hi)` of each, computed once per triangle (a
/// band of the raster only compares them).
#[derive(Clone, Copy, Default)]
struct TriBox {
    rows: (i64, i64),
    cols: (i64, i64),
}

impl TriBox {
    fn of(lo: [f64; 2], hi: [f64; 2]) -> Self {
        TriBox {
            rows: (ceil(lo[1]) as i64, floor(hi[1]) as i64),
            cols: (ceil(lo[0]) as i64, floor(hi[0]) as i64),
        }
    }
}

/// A triangle as [`ray_hit`] reads it: its first corner and the edges from it, computed once per
/// triangle rather than once per ray that tests it.
#[derive(Clone, Copy)]
struct RayTri {
    v0: DVec3,
    e1: DVec3,
    e2: DVec3,
}

impl RayTri {
    fn new(v: [[f64; 3]; 3]) -> Self {
        let [v0, v1, v2] = v.map(DVec3::from_array);
        RayTri {
            v0,
            e1: v1 - v0,
            e2: v2 - v0,
        }
    }
}

/// Intersection of the horizontal ray from the axis at height `y` towards `(sin, -cos)` with a
/// triangle (Moller-Trumbore): distance along the ray (the radius) and barycentric weights of the
/// corners, or None. Edges count as inside (a small tolerance), so no ray slips between two
/// triangles that share an edge.
fn ray_hit(y: f64, s: f64, c: f64, tri: &RayTri) -> Option<(f64, [f64; 3])> {
    const EPS: f64 = 1e-9;
    let RayTri { v0, e1, e2 } = *tri;
    let d = DVec3::new(s, 0.0, -c);
    let q = d.cross(e2);
    let det = e1.dot(q);
    // every value first, then one test: which rays hit is data-dependent and unpredictable, so
    // one branch costs less than the textbook's early exits (the same values either way; a
    // near-zero determinant only gives values the test rejects)
    let inv = 1.0 / det;
    let o = DVec3::new(0.0, y, 0.0) - v0;
    let b1 = o.dot(q) * inv;
    let r = o.cross(e1);
    let b2 = d.dot(r) * inv;
    let t = e2.dot(r) * inv;
    let hit =
        (det.abs() >= 1e-12) & (-EPS..=1.0 + EPS).contains(&b1) & (b2 >= -EPS) & (b1 + b2 <= 1.0 + EPS) & (t > 0.0);
    hit.then_some((t, [1.0 - b1 - b2, b1, b2]))
}

fn displacement_norm(displacement: &[f32], k: usize) -> f64 {
    let d = &displacement[k * 3..k * 3 + 3];
    (d[0] as f64).hypot(d[1] as f64).hypot(d[2] as f64)
}

fn check_inputs(
    scan: &ScanView<'_>,
    window: Window,
    displacement: &[f32],
    (fill_below_mm, deep_gap_mm): (f64, f64),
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
    if deep_gap_mm.is_nan() || deep_gap_mm < 0.0 {
        return Err(Error::invalid(
            "deep_gap_mm",
            format!("must be >= 0 (inf: never), got {deep_gap_mm}"),
        ));
    }
    Ok(())
}

/// The window's range (`n_rows * n_cols`) and texture, copied out of the full grid.
fn extract(scan: &ScanView<'_>, window: Window) -> (Vec<f32>, Option<Vec<u8>>) {
    let w = scan.grid.n_theta;
    let mut range = Vec::with_capacity(window.len());
    let mut tex = scan.texture.map(|_| Vec::with_capacity(window.len() * 3));
    // each window row is one run of the grid's row, or two where it wraps past the last column
    let first = window.n_cols.min(w - window.col0);
    for i in window.row0..window.row0 + window.n_rows {
        for (c0, n) in [(window.col0, first), (0, window.n_cols - first)] {
            let (a, b) = (i * w + c0, i * w + c0 + n);
            range.extend_from_slice(&scan.range[a..b]);
            if let (Some(t), Some(src)) = (tex.as_mut(), scan.texture) {
                t.extend_from_slice(&src[a * 3..b * 3]);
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
    cells: &GridCells,
    moved: &[[f64; 3]],
    out_range: &mut [f32],
    mut out_texture: Option<&mut [u8]>,
    stats: &mut ResurfaceStats,
) {
    for &k in &cells.isolated {
        let (col, row, r) = sub.locate(moved[k]);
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
        // the compose pass counted a valid input sample left void as lost: it is not any more
        if scan.range[full].is_finite() {
            stats.lost -= 1;
        } else {
            stats.gained += 1;
        }
        if let (Some(t), Some(src)) = (out_texture.as_deref_mut(), scan.texture) {
            let from = window.full_index(scan.grid, k / window.n_cols, k % window.n_cols);
            t[full * 3..full * 3 + 3].copy_from_slice(&src[from * 3..from * 3 + 3]);
        }
    }
}

/// The speckle voids of the window: void samples whose four neighbours (up, down, left, right;
/// none on the window's border) are valid, with those neighbours, in sample order.
fn find_speckles(sub: &CylGrid, range: &[f32]) -> Vec<(usize, [usize; 4])> {
    let (w, h) = (sub.n_theta, sub.n_height);
    let periodic = sub.is_periodic() && w > 2;
    let neighbours = |k: usize| -> Option<[usize; 4]> {
        let (i, j) = (k / w, k % w);
        if i == 0 || i + 1 >= h || (!periodic && (j == 0 || j + 1 >= w)) {
            return None;
        }
        let (l, r) = ((j + w - 1) % w, (j + 1) % w);
        Some([k - w, k + w, i * w + l, i * w + r])
    };
    (0..w * h)
        .filter(|&k| !range[k].is_finite())
        .filter_map(|k| neighbours(k).map(|n| (k, n)))
        .filter(|(_, n)| n.iter().all(|&q| range[q].is_finite()))
        .collect()
}

/// Bridge the speckle voids of the window (of [`find_speckles`]: a single ray the scanner lost,
/// not a hole in the surface) for the mesh: the mean radius, displacement and texel of the four
/// neighbours. Without this, each such void would remove the four cells around it from the mesh
/// and, once moved, the hole would cover up to four samples.
fn bridge_speckles(
    speckles: &[(usize, [usize; 4])],
    range: &mut [f32],
    disp: &mut [f32],
    mut texture: Option<&mut [u8]>,
) {
    // all means from the unbridged values (a bridged sample never feeds another: its neighbours
    // are all valid samples)
    for &(k, n) in speckles {
        range[k] = (n.iter().map(|&q| range[q] as f64).sum::<f64>() / 4.0) as f32;
        for a in 0..3 {
            disp[k * 3 + a] = (n.iter().map(|&q| disp[q * 3 + a] as f64).sum::<f64>() / 4.0) as f32;
        }
        if let Some(t) = texture.as_deref_mut() {
            for ch in 0..3 {
                let sum: u32 = n.iter().map(|&q| t[q * 3 + ch] as u32).sum();
                t[k * 3 + ch] = ((sum + 2) / 4) as u8;
            }
        }
    }
}

/// Fills the samples a move uncovered (see the module docs) from their background, or from the
/// skirt covering them where that lies more than `deep_gap_mm` in front of it.
struct Disocclusion<'a> {
    scan: &'a ScanView<'a>,
    window: Window,
    /// Per window sample: the outermost moved skirt's hit (`t = -inf`: no moved skirt covers it).
    skirt: &'a [Hit],
    /// How far (mm) a background must lie behind the surface the sample saw (the resurfacing's
    /// `fill_below_mm`: a smaller difference is the same surface, e.g. the slid foreground).
    gap_mm: f64,
    /// How far (samples) the background is looked for (0: nowhere, every such sample stays void).
    reach: usize,
    /// A skirt more than this (mm) in front of the background is taken instead ([`DEEP_GAP_MM`]).
    deep_gap_mm: f64,
}

impl Disocclusion<'_> {
    /// Valid input, void output, under a moved skirt: uncovered ground.
    fn is_uncovered(&self, k: usize, out_range: &[f32]) -> bool {
        let full = self.full(k);
        self.skirt[k].t > 0.0 && self.scan.range[full].is_finite() && !out_range[full].is_finite()
    }

    fn full(&self, k: usize) -> usize {
        self.window
            .full_index(self.scan.grid, k / self.window.n_cols, k % self.window.n_cols)
    }

    /// The background of window sample `k` in `out_range` (read before any fill, so the fills do
    /// not feed each other and the order does not matter): of the first valid sample in each of
    /// the four directions within `reach`, the one nearest the axis (ties: the first
    /// direction), if it is nearer the axis than the sample's input by more than `gap_mm` (what
    /// the move uncovered was behind the surface the sample saw; a foreground that merely slid
    /// next to the gap is not its background); the full-grid index.
    fn background(&self, k: usize, out_range: &[f32]) -> Option<usize> {
        let (nr, nc) = (self.window.n_rows as i64, self.window.n_cols as i64);
        let (i, j) = ((k / self.window.n_cols) as i64, (k % self.window.n_cols) as i64);
        let mut best: Option<(f32, usize)> = None;
        for (di, dj) in [(0i64, 1i64), (0, -1), (1, 0), (-1, 0)] {
            for step in 1..=self.reach as i64 {
                let (ii, jj) = (i + di * step, j + dj * step);
                if !(0..nr).contains(&ii) || !(0..nc).contains(&jj) {
                    break;
                }
                let q = self.full((ii * nc + jj) as usize);
                let r = out_range[q];
                if r.is_finite() {
                    if best.is_none_or(|(rb, _)| r < rb) {
                        best = Some((r, q));
                    }
                    break;
                }
            }
        }
        let seen = self.scan.range[self.full(k)] as f64;
        best.filter(|&(r, _)| (r as f64) < seen - self.gap_mm).map(|(_, q)| q)
    }

    /// Fill every uncovered sample that has a background: with the background's radius and
    /// colour, or with its covering skirt's (`shade` colours a skirt hit) when that lies more
    /// than `deep_gap_mm` in front of the background. All read `out_range` before any fill.
    fn fill(
        &self,
        out_range: &mut [f32],
        mut out_texture: Option<&mut [u8]>,
        shade: &(dyn Fn(&Hit) -> Option<[u8; 3]> + Sync),
        stats: &mut ResurfaceStats,
    ) {
        let fills: Vec<(usize, Uncovered)> = (0..self.window.len())
            .into_par_iter()
            .filter(|&k| self.is_uncovered(k, out_range))
            .filter_map(|k| {
                let q = self.background(k, out_range)?;
                let skirt = self.skirt[k];
                let fill = if skirt.t > out_range[q] as f64 + self.deep_gap_mm {
                    Uncovered::Stretched(skirt.t as f32, shade(&skirt))
                } else {
                    Uncovered::Background(q)
                };
                Some((self.full(k), fill))
            })
            .collect();
        for &(full, fill) in &fills {
            let (r, colour) = match fill {
                Uncovered::Background(q) => (
                    out_range[q],
                    out_texture.as_deref().map(|t| [t[q * 3], t[q * 3 + 1], t[q * 3 + 2]]),
                ),
                Uncovered::Stretched(r, colour) => {
                    stats.stretched += 1;
                    (r, colour)
                }
            };
            out_range[full] = r;
            if let (Some(t), Some(c)) = (out_texture.as_deref_mut(), colour) {
                t[full * 3..full * 3 + 3].copy_from_slice(&c);
            }
        }
        // the compose pass counted each as lost (a valid input sample left void)
        stats.lost -= fills.len();
        stats.disoccluded += fills.len();
    }
}

/// What an uncovered sample is filled with.
#[derive(Clone, Copy)]
enum Uncovered {
    /// The background sample's radius and colour (its full-grid index).
    Background(usize),
    /// The covering skirt's radius and colour.
    Stretched(f32, Option<[u8; 3]>),
}

/// Puts the bridged speckle voids back as voids, where the surface took them.
struct SpeckleVoids<'a> {
    scan: &'a ScanView<'a>,
    window: Window,
    sub: &'a CylGrid,
    /// The window's input range (voids unbridged).
    input: &'a [f32],
    fill_below_mm: f64,
}

impl SpeckleVoids<'_> {
    /// Each bridged void becomes void again at the grid sample nearest its moved position; one
    /// that moved less than `fill_below_mm`, or whose nearest sample itself moved less than that,
    /// stays at its own sample (so no valid sample is lost where the surface barely moved).
    /// Serial, in sample order; the counts are corrected.
    fn put_back(
        &self,
        speckles: &[usize],
        moved: &[[f64; 3]],
        disp: &[f32],
        out_range: &mut [f32],
        mut out_texture: Option<&mut [u8]>,
        stats: &mut ResurfaceStats,
    ) {
        let nc = self.window.n_cols;
        for &k in speckles {
            let target = if displacement_norm(disp, k) < self.fill_below_mm {
                Some(k)
            } else {
                let (col, row, _) = self.sub.locate(moved[k]);
                let (c, r) = (col.round(), row.round());
                let inside = c >= 0.0 && r >= 0.0 && (c as usize) < nc && (r as usize) < self.window.n_rows;
                // where the surface there barely moved, the hole stays where it was
                inside.then(|| r as usize * nc + c as usize).map(|q| {
                    if displacement_norm(disp, q) < self.fill_below_mm {
                        k
                    } else {
                        q
                    }
                })
            };
            let Some(q) = target else { continue };
            let full = self.window.full_index(self.scan.grid, q / nc, q % nc);
            if !out_range[full].is_finite() {
                continue;
            }
            if self.input[q].is_finite() {
                stats.lost += 1;
            } else {
                stats.gained -= 1;
            }
            out_range[full] = f32::NAN;
            if let Some(t) = out_texture.as_deref_mut() {
                t[full * 3..full * 3 + 3].copy_from_slice(&[0, 0, 0]);
            }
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

    /// The window of the whole grid.
    fn whole(g: &CylGrid) -> Window {
        Window {
            col0: 0,
            n_cols: g.n_theta,
            row0: 0,
            n_rows: g.n_height,
        }
    }

    fn run(g: &CylGrid, range: &[f32], tex: &[u8], win: Window, disp: &[f32]) -> (Vec<f32>, Vec<u8>, ResurfaceStats) {
        run_reach(g, range, tex, win, disp, DISOCCLUSION_REACH)
    }

    fn run_reach(
        g: &CylGrid,
        range: &[f32],
        tex: &[u8],
        win: Window,
        disp: &[f32],
        reach: usize,
    ) -> (Vec<f32>, Vec<u8>, ResurfaceStats) {
        let (mut r, mut t) = (range.to_vec(), tex.to_vec());
        let view = ScanView {
            grid: g,
            range,
            texture: Some(tex),
        };
        let st = resurface_into(view, win, disp, 1.0, reach, GAP, &mut r, Some(&mut t)).unwrap();
        (r, t, st)
    }

    /// The deep-gap rule on, at the value it was first chosen with (the default is off), so that
    /// these cases exercise it.
    const GAP: f64 = 12.0;

    #[test]
    fn the_deep_gap_rule_is_off_by_default() {
        assert_eq!(DEEP_GAP_MM, f64::INFINITY);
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
        let win = whole(&g);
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
    fn a_speckle_void_does_not_land_on_a_sample_that_barely_moved() {
        // the void at (10, 30) is bridged from its neighbours; three of them turn by 1.2 columns,
        // the right one (10, 31) by a fraction of a mm: the void's mean move takes it to about
        // (10, 31), but that sample barely moved, so the hole stays at its own sample
        let (g, mut range, tex) = cylinder(64, 20, 50.0);
        range[10 * 64 + 30] = f32::NAN;
        let win = whole(&g);
        let mut disp = vec![0.0f32; win.len() * 3];
        let turn = |j: usize, cols: f64| {
            let (a, b) = (g.theta(j as f64), g.theta(j as f64 + cols));
            [50.0 * (b.sin() - a.sin()), 0.0, -50.0 * (b.cos() - a.cos())]
        };
        for (i, j, cols) in [(10, 29, 1.2), (9, 30, 1.2), (11, 30, 1.2), (10, 31, 0.1)] {
            let d = turn(j, cols);
            let k = (i * 64 + j) * 3;
            for c in 0..3 {
                disp[k + c] = d[c] as f32;
            }
        }
        let (r, _, _) = run(&g, &range, &tex, win, &disp);
        assert!(
            r[10 * 64 + 31].is_finite(),
            "the sample that moved 0.5 mm was made void"
        );
        assert!(r[10 * 64 + 30].is_nan(), "the hole is kept");
    }

    #[test]
    fn a_lone_sample_among_voids_is_splatted_where_it_moved() {
        // sample (10, 20) is valid but every other sample of rows 9..=11, cols 19..=21 is void, so
        // no cell around it has a triangle; pushed out by 2 mm it must land, not be dropped
        let (g, mut range, tex) = cylinder(64, 20, 50.0);
        for i in 9..=11 {
            for j in 19..=21 {
                if (i, j) != (10, 20) {
                    range[i * 64 + j] = f32::NAN;
                }
            }
        }
        let win = whole(&g);
        let mut disp = vec![0.0f32; win.len() * 3];
        let th = g.theta(20.0);
        let k = (10 * 64 + 20) * 3;
        (disp[k], disp[k + 2]) = ((2.0 * th.sin()) as f32, (-2.0 * th.cos()) as f32);
        let (r, _, st) = run(&g, &range, &tex, win, &disp);
        assert_eq!(st.splatted, 1, "{st:?}");
        assert!((r[10 * 64 + 20] - 52.0).abs() < 1e-4, "{}", r[10 * 64 + 20]);
        assert_eq!(st.lost, 0);
    }

    /// A cylinder of radius 50 with one speckle void, every sample of rows 4..16 turned about the
    /// axis by `cols` columns (a rigid rotation, so the surface stays on the cylinder).
    fn turned_speckle(cols: f64) -> (Vec<f32>, Vec<f32>, ResurfaceStats) {
        let (g, mut range, tex) = cylinder(64, 20, 50.0);
        range[10 * 64 + 30] = f32::NAN;
        let win = whole(&g);
        let mut disp = vec![0.0f32; win.len() * 3];
        for i in 4..16 {
            for j in 0..64 {
                let (a, b) = (g.theta(j as f64), g.theta(j as f64 + cols));
                let k = (i * 64 + j) * 3;
                disp[k] = (50.0 * (b.sin() - a.sin())) as f32;
                disp[k + 2] = (-50.0 * (b.cos() - a.cos())) as f32;
            }
        }
        let (r, _, st) = run(&g, &range, &tex, win, &disp);
        (range, r, st)
    }

    #[test]
    fn a_speckle_void_moves_with_the_surface_and_keeps_its_size() {
        // two columns at radius 50 and 64 columns per turn: a move of about 9.8 mm
        let (input, out, st) = turned_speckle(2.0);
        let voids: Vec<usize> = (0..out.len()).filter(|&k| !out[k].is_finite()).collect();
        assert_eq!(voids, vec![10 * 64 + 32], "{st:?}");
        assert!(input[10 * 64 + 32].is_finite() && out[10 * 64 + 30].is_finite());
        assert_eq!((st.lost, st.gained), (1, 1));
    }

    #[test]
    fn a_speckle_void_that_barely_moved_stays_put() {
        // a hundredth of a column: 0.05 mm
        let (_, out, st) = turned_speckle(0.01);
        let voids: Vec<usize> = (0..out.len()).filter(|&k| !out[k].is_finite()).collect();
        assert_eq!(voids, vec![10 * 64 + 30], "{st:?}");
        assert_eq!((st.lost, st.gained), (0, 0));
    }

    /// A back cylinder of radius 50 (256 columns: 1.2 mm apart) with a front patch at radius 60
    /// on rows 5..15, columns 100..120 (its rims are skirts: a 10 mm step between neighbouring
    /// rays, 83-84 degrees), the patch turned about the axis by `cols` columns.
    fn slid_patch(cols: f64) -> (Vec<f32>, ResurfaceStats) {
        slid_patch_reach(cols, DISOCCLUSION_REACH)
    }

    fn slid_patch_reach(cols: f64, reach: usize) -> (Vec<f32>, ResurfaceStats) {
        slid_patch_at(60.0, cols, reach)
    }

    /// [`slid_patch`] with the front patch at radius `front`.
    fn slid_patch_at(front: f64, cols: f64, reach: usize) -> (Vec<f32>, ResurfaceStats) {
        let (g, mut range, tex) = cylinder(256, 20, 50.0);
        let win = whole(&g);
        let mut disp = vec![0.0f32; win.len() * 3];
        for i in 5..15 {
            for j in 100..120 {
                range[i * 256 + j] = front as f32;
                let (a, b) = (g.theta(j as f64), g.theta(j as f64 + cols));
                let k = (i * 256 + j) * 3;
                disp[k] = (front * (b.sin() - a.sin())) as f32;
                disp[k + 2] = (-front * (b.cos() - a.cos())) as f32;
            }
        }
        let (r, _, st) = run_reach(&g, &range, &tex, win, &disp, reach);
        (r, st)
    }

    #[test]
    fn ground_a_slide_uncovers_takes_its_background() {
        // two and a half columns (3.7 mm): columns 100..=102 saw the patch and now look past its
        // moved rim at ground the scanner never saw; the back cylinder next to them (column 99)
        // is its background. On the other side the patch slid over the back: the front is hit.
        let (r, st) = slid_patch(2.5);
        for i in 5..15 {
            for j in 100..=102 {
                assert_eq!(r[i * 256 + j], 50.0, "({i}, {j})");
            }
            for j in [120, 121] {
                assert!((r[i * 256 + j] - 60.0).abs() < 0.01, "({i}, {j}): {}", r[i * 256 + j]);
            }
        }
        assert_eq!((st.disoccluded, st.lost), (30, 0), "{st:?}");
    }

    #[test]
    fn a_skirt_far_in_front_of_the_background_is_stretched_surface() {
        // the patch 20 mm in front of the back cylinder, slid two and a half columns: its rim
        // skirt now runs from column 99 (radius 50) to the moved rim (column 102.5, radius 70).
        // Columns 100 and 101 see it less than GAP in front of their background (the back
        // at column 99) and take the background; column 102 sees it more than 12 mm in front and
        // takes the skirt (between the two radii, nearer the front)
        let (r, st) = slid_patch_at(70.0, 2.5, DISOCCLUSION_REACH);
        for i in 5..15 {
            for j in [100, 101] {
                assert_eq!(r[i * 256 + j], 50.0, "({i}, {j})");
            }
            let v = r[i * 256 + 102];
            assert!(v > 50.0 + GAP as f32 && v < 70.0, "({i}, 102): {v}");
        }
        assert_eq!((st.disoccluded, st.stretched, st.lost), (30, 10, 0), "{st:?}");
        // the same slide 10 mm in front: every uncovered column takes the background
        let (_, st) = slid_patch(2.5);
        assert_eq!((st.disoccluded, st.stretched), (30, 0), "{st:?}");
    }

    #[test]
    fn a_skirt_that_moves_as_one_piece_is_surface_of_last_resort() {
        // rows 5..15 of the whole ring (the back cylinder and the front patch together) turn by
        // 1.25 columns (1.5-1.8 mm): the patch's rim skirts move with both their ends (corner
        // displacements within 0.31 mm of each other), so the rays between the turned back and
        // the turned patch (column 101: the back now ends at 100.25, the patch starts at 101.25)
        // hit the skirt, somewhere between the two radii, instead of looking for a background
        let (g, mut range, tex) = cylinder(256, 20, 50.0);
        let win = whole(&g);
        let mut disp = vec![0.0f32; win.len() * 3];
        for i in 5..15 {
            for j in 0..256 {
                let r = if (100..120).contains(&j) { 60.0 } else { 50.0 };
                range[i * 256 + j] = r as f32;
                let (a, b) = (g.theta(j as f64), g.theta(j as f64 + 1.25));
                let k = (i * 256 + j) * 3;
                disp[k] = (r * (b.sin() - a.sin())) as f32;
                disp[k + 2] = (-r * (b.cos() - a.cos())) as f32;
            }
        }
        let (r, _, st) = run(&g, &range, &tex, win, &disp);
        for i in 6..14 {
            let v = r[i * 256 + 101];
            assert!(v > 50.5 && v < 59.5, "({i}, 101): {v}");
        }
        assert_eq!((st.disoccluded, st.lost), (0, 0), "{st:?}");
    }

    #[test]
    fn a_reach_of_zero_leaves_uncovered_ground_void() {
        let (r, st) = slid_patch_reach(2.5, 0);
        for i in 5..15 {
            for j in 100..=102 {
                assert!(r[i * 256 + j].is_nan(), "({i}, {j}): {}", r[i * 256 + j]);
            }
        }
        assert_eq!((st.disoccluded, st.lost), (0, 30), "{st:?}");
    }

    #[test]
    fn uncovered_ground_beyond_the_reach_or_without_background_stays_void() {
        // five and a half columns: 100..=105 are uncovered; the back cylinder is within reach of
        // 100..=102 (left) and, on rows 5..8 and 12..15, of the rows above or below the patch;
        // on rows 8..12 columns 103..=105 see only the slid patch within reach (radius 60: not
        // behind what they saw)
        let (r, st) = slid_patch(5.5);
        for j in 100..=102 {
            assert_eq!(r[10 * 256 + j], 50.0, "(10, {j})");
        }
        for j in 103..=105 {
            assert!(r[10 * 256 + j].is_nan(), "(10, {j}): {}", r[10 * 256 + j]);
            assert_eq!(r[5 * 256 + j], 50.0, "(5, {j}) has the row above within reach");
        }
        assert_eq!((st.disoccluded, st.lost), (48, 12), "{st:?}");
    }

    #[test]
    fn matches_the_generic_mesh_rasteriser() {
        // a bumpy partial cylinder with voids, moved by a smooth field: the dedicated rasteriser
        // must agree with mesh_from_range + scan_from_mesh wherever the moved surface is hit
        use crate::mesh::mesh_from_range;
        use crate::mesh_to_scan::{scan_from_mesh, Shading};
        let (w, h) = (90, 40);
        let g = CylGrid::new(w, h, 0.02, 1.0, 2.0, -10.0).unwrap();
        let mut range: Vec<f32> = (0..w * h)
            .map(|k| 60.0 + 3.0 * ((k % w) as f32 * 0.2).sin() + 2.0 * ((k / w) as f32 * 0.3).cos())
            .collect();
        // holes of two samples (a single-sample speckle void is bridged, which the generic
        // rasteriser does not do; its own tests are above)
        for k in [5 * w + 7, 5 * w + 8, 20 * w + 44, 21 * w + 44, 30 * w + 60, 30 * w + 61] {
            range[k] = f32::NAN;
        }
        let win = Window {
            col0: 0,
            n_cols: w,
            row0: 0,
            n_rows: h,
        };
        let mut disp = vec![0.0f32; w * h * 3];
        for k in 0..w * h {
            let (i, j) = ((k / w) as f32, (k % w) as f32);
            let bump = (-((i - 20.0).powi(2) + (j - 45.0).powi(2)) / 120.0).exp();
            disp[k * 3] = 1.5 * bump;
            disp[k * 3 + 1] = 2.0 * bump;
            disp[k * 3 + 2] = 1.0 * bump;
        }
        let view = ScanView {
            grid: &g,
            range: &range,
            texture: None,
        };
        let mut out = range.clone();
        resurface_into(view, win, &disp, 0.0, DISOCCLUSION_REACH, DEEP_GAP_MM, &mut out, None).unwrap();
        let mesh = mesh_from_range(&g, &range).unwrap();
        let mut v = mesh.vertices.clone();
        for (n, &k) in mesh.sample_index.iter().enumerate() {
            for a in 0..3 {
                v[n * 3 + a] += disp[k as usize * 3 + a];
            }
        }
        let want = scan_from_mesh(&v, &mesh.triangles, &g, [0.0, 0.0], &Shading::None).unwrap();
        let mut compared = 0;
        for (k, (&a, &b)) in out.iter().zip(&want.range).enumerate() {
            if a.is_finite() && b.is_finite() {
                assert!((a - b).abs() < 1e-3, "sample {k}: {a} vs {b}");
                compared += 1;
            }
        }
        assert!(compared > w * h * 9 / 10, "{compared}");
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
        let d = vec![0.0f32; ok.len() * 3];
        // (view, window, displacement, fill_below_mm, deep_gap_mm, with a texture output) errs
        let fails = |v: ScanView<'_>, win: Window, d: &[f32], fill: f64, gap: f64, textured: bool| {
            let (mut r, mut t) = (range.clone(), tex.clone());
            let out_t = textured.then_some(&mut t[..]);
            resurface_into(v, win, d, fill, DISOCCLUSION_REACH, gap, &mut r, out_t).is_err()
        };
        assert!(!fails(view, ok, &d, 1.0, DEEP_GAP_MM, true), "the good call");
        assert!(fails(view, Window { n_rows: 9, ..ok }, &d, 1.0, DEEP_GAP_MM, true));
        assert!(fails(view, ok, &d[1..], 1.0, DEEP_GAP_MM, true));
        assert!(fails(view, ok, &d, f64::NAN, DEEP_GAP_MM, true));
        assert!(fails(view, ok, &d, 1.0, f64::NAN, true));
        assert!(fails(view, ok, &d, 1.0, -1.0, true));
        assert!(fails(view, ok, &d, 1.0, DEEP_GAP_MM, false));
        let mut nan = d.clone();
        nan[4] = f32::NAN;
        assert!(fails(view, ok, &nan, 1.0, DEEP_GAP_MM, true));
        let open = CylGrid::new(16, 8, 0.1, 1.0, 0.0, 0.0).unwrap();
        let v2 = ScanView { grid: &open, ..view };
        assert!(fails(v2, Window { col0: 14, ..ok }, &d, 1.0, DEEP_GAP_MM, true));
    }

    #[test]
    fn unwrap_near_is_the_rounding_formula() {
        let turn = 512.0f64;
        let mut x = -1800.0f64;
        while x < 1800.0 {
            for j_ref in [0.0, 3.5, 255.0, 511.0] {
                let want = x - ((x - j_ref) / turn).round() * turn;
                assert_eq!(unwrap_near(x, j_ref, turn).to_bits(), want.to_bits(), "{x} {j_ref}");
            }
            x += 0.37;
        }
    }
}
