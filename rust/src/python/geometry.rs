//! Bindings of the geometry kernels (scan.rs, mesh.rs, mesh_to_scan.rs). Conversions only: the Python
//! layer (scan.py, raster.py) settles dtypes and C order, so arrays here have exactly the
//! documented dtype; shapes are checked by the core and reported as ValueError.

use super::util::detached;
use crate::error::Error;
use crate::grid::CylGrid;
use crate::mesh_to_scan::{self, Shading, Uv};
use crate::{mesh, scan};
use numpy::{
    PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
    PyUntypedArrayMethods,
};
use pyo3::prelude::*;

/// `(n_theta, n_height, dtheta, dy, theta0, y0)` as `CylGrid::as_tuple()` gives it.
pub(super) type GridTuple = (usize, usize, f64, f64, f64, f64);

pub(super) fn grid_of(g: GridTuple) -> PyResult<CylGrid> {
    Ok(CylGrid::new(g.0, g.1, g.2, g.3, g.4, g.5)?)
}

pub(super) fn check_shape(arg: &'static str, got: &[usize], want: &[usize]) -> PyResult<()> {
    if got != want {
        return Err(Error::invalid(arg, format!("has shape {got:?}, expected {want:?}")).into());
    }
    Ok(())
}

fn check_grid_shape(arg: &'static str, got: &[usize], grid: &CylGrid) -> PyResult<()> {
    check_shape(arg, got, &[grid.n_height, grid.n_theta])
}

fn image3<'py>(py: Python<'py>, v: Vec<f32>, h: usize, w: usize) -> PyResult<Bound<'py, PyArray3<f32>>> {
    PyArray1::from_vec(py, v).reshape([h, w, 3])
}

/// Run a per-sample kernel `(grid, range, out)` that writes 3 values per sample, without the GIL.
fn per_sample3<'py>(
    py: Python<'py>,
    range: PyReadonlyArray2<'py, f32>,
    grid: GridTuple,
    kernel: fn(&CylGrid, &[f32], &mut [f32]) -> crate::Result<()>,
) -> PyResult<Bound<'py, PyArray3<f32>>> {
    let g = grid_of(grid)?;
    check_grid_shape("range", range.shape(), &g)?;
    let r = range.as_slice()?;
    let out = detached(py, || {
        let mut out = vec![0.0f32; g.len() * 3];
        kernel(&g, r, &mut out)?;
        Ok(out)
    })?;
    image3(py, out, g.n_height, g.n_theta)
}

/// Points of a range image, `(H, W, 3)` float32.
#[pyfunction]
fn points<'py>(
    py: Python<'py>,
    range: PyReadonlyArray2<'py, f32>,
    grid: GridTuple,
) -> PyResult<Bound<'py, PyArray3<f32>>> {
    per_sample3(py, range, grid, scan::points_into)
}

/// Outward unit normals of a range image, `(H, W, 3)` float32, NaN where undefined.
#[pyfunction]
fn normals<'py>(
    py: Python<'py>,
    range: PyReadonlyArray2<'py, f32>,
    grid: GridTuple,
) -> PyResult<Bound<'py, PyArray3<f32>>> {
    per_sample3(py, range, grid, scan::normals_into)
}

type MeshArrays<'py> = (
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray2<u32>>,
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray3<f32>>,
    Bound<'py, PyArray1<u32>>,
);

/// Mesh a range image: `(vertices (V,3) f32, triangles (T,3) u32, normals (V,3) f32,
/// uv (V,2) f32, triangle_uv (T,3,2) f32, sample_index (V,) u32)`. All indices are < 2^28
/// (the grid limit), so viewing them as int32 is exact.
#[pyfunction]
fn mesh_from_range<'py>(
    py: Python<'py>,
    range: PyReadonlyArray2<'py, f32>,
    grid: GridTuple,
) -> PyResult<MeshArrays<'py>> {
    let g = grid_of(grid)?;
    check_grid_shape("range", range.shape(), &g)?;
    let r = range.as_slice()?;
    let m = detached(py, || mesh::mesh_from_range(&g, r))?;
    let (nv, nt) = (m.sample_index.len(), m.triangles.len() / 3);
    Ok((
        PyArray1::from_vec(py, m.vertices).reshape([nv, 3])?,
        PyArray1::from_vec(py, m.triangles).reshape([nt, 3])?,
        PyArray1::from_vec(py, m.normals).reshape([nv, 3])?,
        PyArray1::from_vec(py, m.uv).reshape([nv, 2])?,
        PyArray1::from_vec(py, m.triangle_uv).reshape([nt, 3, 2])?,
        PyArray1::from_vec(py, m.sample_index),
    ))
}

/// Inverse projection: `points (N, 3) f64` -> `(N, 3) f64` of (col, row, radius).
#[pyfunction]
fn locate<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    grid: GridTuple,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let g = grid_of(grid)?;
    let n = points.shape()[0];
    check_shape("points", points.shape(), &[n, 3])?;
    let p = points.as_slice()?;
    let out = detached(py, || {
        let mut out = vec![0.0f64; p.len()];
        scan::locate_into(&g, p, &mut out)?;
        Ok(out)
    })?;
    PyArray1::from_vec(py, out).reshape([n, 3])
}

/// `(t, found, starts_inside)` of [`ray_exits`].
type Exits<'py> = (
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
);

/// Where horizontal rays from `origin` along `dirs (N, 3) f64` at `heights (N,) f64` leave the
/// scanned head (`crate::scan::ray_exits`): `(t (N,) f64, found (N,) bool, starts_inside (N,) bool)`.
#[pyfunction]
fn ray_exits<'py>(
    py: Python<'py>,
    range: PyReadonlyArray2<'py, f32>,
    grid: GridTuple,
    origin: [f64; 3],
    dirs: PyReadonlyArray2<'py, f64>,
    heights: PyReadonlyArray1<'py, f64>,
) -> PyResult<Exits<'py>> {
    let g = grid_of(grid)?;
    check_grid_shape("range", range.shape(), &g)?;
    let n = dirs.shape()[0];
    check_shape("dirs", dirs.shape(), &[n, 3])?;
    let (r, d, h) = (range.as_slice()?, dirs.as_slice()?, heights.as_slice()?);
    let d3: Vec<[f64; 3]> = d.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let exits = detached(py, || scan::ray_exits(&g, r, origin, &d3, h))?;
    Ok((
        PyArray1::from_vec(py, exits.iter().map(|e| e.t).collect()),
        PyArray1::from_vec(py, exits.iter().map(|e| e.found).collect()),
        PyArray1::from_vec(py, exits.iter().map(|e| e.starts_inside).collect()),
    ))
}

/// Bilinear range sampling at `cols (N,) f64`, `rows (N,) f64` -> `(N,) f32`.
#[pyfunction]
fn sample_range<'py>(
    py: Python<'py>,
    range: PyReadonlyArray2<'py, f32>,
    grid: GridTuple,
    cols: PyReadonlyArray1<'py, f64>,
    rows: PyReadonlyArray1<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<f32>>> {
    let g = grid_of(grid)?;
    check_grid_shape("range", range.shape(), &g)?;
    let (r, c, w) = (range.as_slice()?, cols.as_slice()?, rows.as_slice()?);
    let out = detached(py, || {
        let mut out = vec![0.0f32; c.len()];
        scan::sample_range_into(&g, r, c, w, &mut out)?;
        Ok(out)
    })?;
    Ok(PyArray1::from_vec(py, out))
}

/// The closest points `(N, 3) f64` of the scan's surface to `points (N, 3) f64` mm after
/// `iterations` tangent-plane steps (`crate::scan::snap_to_surface_into`; NaN rows where no
/// surface point was found).
#[pyfunction]
fn snap_to_surface<'py>(
    py: Python<'py>,
    range: PyReadonlyArray2<'py, f32>,
    grid: GridTuple,
    points: PyReadonlyArray2<'py, f64>,
    iterations: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let g = grid_of(grid)?;
    check_grid_shape("range", range.shape(), &g)?;
    let n = points.shape()[0];
    check_shape("points", points.shape(), &[n, 3])?;
    let (r, p) = (range.as_slice()?, points.as_slice()?);
    let out = detached(py, || {
        let mut out = vec![0.0f64; n * 3];
        scan::snap_to_surface_into(&g, r, p, iterations, &mut out)?;
        Ok(out)
    })?;
    PyArray1::from_vec(py, out).reshape([n, 3])
}

/// Tap indices `(N, 4)` and weights `(N, 4)`.
type TapsOut<'py> = (Bound<'py, PyArray2<i64>>, Bound<'py, PyArray2<f64>>);

/// The bilinear taps of the scan sampler (`crate::scan::bilinear_taps`: columns wrap on a
/// periodic grid, rows and open columns beyond the edge have none) at `cols (N,) f64`,
/// `rows (N,) f64`: flat sample indices `(N, 4) i64` (row-major, taps (r0,c0), (r0,c1),
/// (r1,c0), (r1,c1)) and weights `(N, 4) f64`; a point without taps has indices 0 and NaN weights.
#[pyfunction]
fn bilinear_taps<'py>(
    py: Python<'py>,
    grid: GridTuple,
    cols: PyReadonlyArray1<'py, f64>,
    rows: PyReadonlyArray1<'py, f64>,
) -> PyResult<TapsOut<'py>> {
    let g = grid_of(grid)?;
    let (c, r) = (cols.as_slice()?, rows.as_slice()?);
    if c.len() != r.len() {
        let msg = format!("must have the length of cols ({}), got {}", c.len(), r.len());
        return Err(Error::invalid("rows", msg).into());
    }
    let n = c.len();
    let (idx, wt) = detached(py, || {
        let mut idx = vec![0i64; 4 * n];
        let mut wt = vec![f64::NAN; 4 * n];
        for (k, (&ck, &rk)) in c.iter().zip(r).enumerate() {
            if let Some((i, w)) = scan::bilinear_taps(&g, ck, rk) {
                for t in 0..4 {
                    idx[4 * k + t] = i[t] as i64;
                    wt[4 * k + t] = w[t];
                }
            }
        }
        Ok((idx, wt))
    })?;
    Ok((
        PyArray1::from_vec(py, idx).reshape([n, 4])?,
        PyArray1::from_vec(py, wt).reshape([n, 4])?,
    ))
}

/// Bilinear texture sampling at `cols (N,) f64`, `rows (N,) f64` -> `(N, 3) f32`.
#[pyfunction]
fn sample_texture<'py>(
    py: Python<'py>,
    texture: PyReadonlyArray3<'py, u8>,
    grid: GridTuple,
    cols: PyReadonlyArray1<'py, f64>,
    rows: PyReadonlyArray1<'py, f64>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let g = grid_of(grid)?;
    check_shape("texture", texture.shape(), &[g.n_height, g.n_theta, 3])?;
    let (t, c, w) = (texture.as_slice()?, cols.as_slice()?, rows.as_slice()?);
    let n = c.len();
    let out = detached(py, || {
        let mut out = vec![0.0f32; n * 3];
        scan::sample_texture_into(&g, t, c, w, &mut out)?;
        Ok(out)
    })?;
    PyArray1::from_vec(py, out).reshape([n, 3])
}

/// Default rasterisation axis: `(x, z)` centre of the bounding box of `vertices (V, 3) f32`.
#[pyfunction]
fn default_axis(vertices: PyReadonlyArray2<'_, f32>) -> PyResult<(f64, f64)> {
    let n = vertices.shape()[0];
    check_shape("vertices", vertices.shape(), &[n, 3])?;
    let a = mesh_to_scan::default_axis(vertices.as_slice()?)?;
    Ok((a[0], a[1]))
}

/// Rasterise a mesh into a scan: `(range (H, W) f32, texture (H, W, 3) u8 or None)`.
#[pyfunction]
#[pyo3(signature = (vertices, triangles, grid, *, axis, uv=None, triangle_uv=None, texture=None, colors=None))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn scan_from_mesh<'py>(
    py: Python<'py>,
    vertices: PyReadonlyArray2<'py, f32>,
    triangles: PyReadonlyArray2<'py, u32>,
    grid: GridTuple,
    axis: (f64, f64),
    uv: Option<PyReadonlyArray2<'py, f32>>,
    triangle_uv: Option<PyReadonlyArray3<'py, f32>>,
    texture: Option<PyReadonlyArray3<'py, u8>>,
    colors: Option<PyReadonlyArray2<'py, u8>>,
) -> PyResult<(Bound<'py, PyArray2<f32>>, Option<Bound<'py, PyArray3<u8>>>)> {
    let g = grid_of(grid)?;
    let (nv, nt) = (vertices.shape()[0], triangles.shape()[0]);
    check_shape("vertices", vertices.shape(), &[nv, 3])?;
    check_shape("triangles", triangles.shape(), &[nt, 3])?;
    let v = vertices.as_slice()?;
    let t = triangles.as_slice()?;
    let shading = match (&texture, &colors) {
        (Some(img), _) => {
            let s = img.shape();
            check_shape("texture", s, &[s[0], s[1], 3])?;
            let uv = match (&triangle_uv, &uv) {
                (Some(tu), _) => {
                    check_shape("triangle_uv", tu.shape(), &[nt, 3, 2])?;
                    Uv::PerCorner(tu.as_slice()?)
                }
                (None, Some(u)) => {
                    check_shape("uv", u.shape(), &[nv, 2])?;
                    Uv::PerVertex(u.as_slice()?)
                }
                (None, None) => return Err(Error::invalid("uv", "a texture needs uv or triangle_uv").into()),
            };
            Shading::Texture {
                uv,
                image: img.as_slice()?,
                width: s[1],
                height: s[0],
            }
        }
        (None, Some(c)) => {
            check_shape("colors", c.shape(), &[nv, 3])?;
            Shading::Colors(c.as_slice()?)
        }
        (None, None) => Shading::None,
    };
    let out = detached(py, || {
        mesh_to_scan::scan_from_mesh(v, t, &g, [axis.0, axis.1], &shading)
    })?;
    let range = PyArray1::from_vec(py, out.range).reshape([g.n_height, g.n_theta])?;
    let tex = match out.texture {
        Some(tx) => Some(PyArray1::from_vec(py, tx).reshape([g.n_height, g.n_theta, 3])?),
        None => None,
    };
    Ok((range, tex))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(points, m)?)?;
    m.add_function(wrap_pyfunction!(normals, m)?)?;
    m.add_function(wrap_pyfunction!(mesh_from_range, m)?)?;
    m.add_function(wrap_pyfunction!(locate, m)?)?;
    m.add_function(wrap_pyfunction!(sample_range, m)?)?;
    m.add_function(wrap_pyfunction!(snap_to_surface, m)?)?;
    m.add_function(wrap_pyfunction!(ray_exits, m)?)?;
    m.add_function(wrap_pyfunction!(bilinear_taps, m)?)?;
    m.add_function(wrap_pyfunction!(sample_texture, m)?)?;
    m.add_function(wrap_pyfunction!(default_axis, m)?)?;
    m.add_function(wrap_pyfunction!(scan_from_mesh, m)?)?;
    Ok(())
}
