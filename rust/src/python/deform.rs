//! Bindings of the 3-D synthesis kernels (`crate::deform`): the 3-D feature-line field and the
//! resurfacing of a moved scan. Conversions only; the Python layer (`faceexpr.synthesis`) settles
//! dtypes and C order.

use super::geometry::{check_shape, grid_of, GridTuple};
use super::util::detached;
use crate::deform::{self, LinePair3, Params3, ScanView, Window, DEEP_GAP_MM, DISOCCLUSION_REACH};
use numpy::{
    PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
    PyReadonlyArray4, PyUntypedArrayMethods, ToPyArray,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;

fn line_pairs(
    from: &PyReadonlyArray3<'_, f64>,
    to: &PyReadonlyArray3<'_, f64>,
    normals: &PyReadonlyArray2<'_, f64>,
    tracked: Option<&PyReadonlyArray1<'_, bool>>,
) -> PyResult<Vec<LinePair3>> {
    let n = from.shape()[0];
    check_shape("from_lines", from.shape(), &[n, 2, 3])?;
    check_shape("to_lines", to.shape(), &[n, 2, 3])?;
    check_shape("normals", normals.shape(), &[n, 3])?;
    if let Some(tr) = tracked {
        check_shape("tracked", tr.shape(), &[n])?;
    }
    let tr = match tracked {
        Some(t) => Some(t.as_slice()?),
        None => None,
    };
    let (f, t, nn) = (from.as_slice()?, to.as_slice()?, normals.as_slice()?);
    let seg = |a: &[f64], i: usize| {
        [
            [a[i * 6], a[i * 6 + 1], a[i * 6 + 2]],
            [a[i * 6 + 3], a[i * 6 + 4], a[i * 6 + 5]],
        ]
    };
    Ok((0..n)
        .map(|i| LinePair3 {
            from: seg(f, i),
            to: seg(t, i),
            normal: [nn[i * 3], nn[i * 3 + 1], nn[i * 3 + 2]],
            tracked: tr.is_none_or(|t| t[i]),
        })
        .collect())
}

/// 3-D feature-line displacement at `points (M, 3) f32` for line pairs `from_lines`, `to_lines`
/// `(N, 2, 3) f64` with `normals (N, 3) f64` at the from-segments: `(displacement (M, 3) f32,
/// nearest (M,) f32)`, the latter each point's distance to its nearest `tracked (N,) bool`
/// from-segment (all lines when `tracked` is None).
#[pyfunction]
#[pyo3(signature = (points, from_lines, to_lines, normals, *, a, b, p, tracked = None))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn lines3d_displacement<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f32>,
    from_lines: PyReadonlyArray3<'py, f64>,
    to_lines: PyReadonlyArray3<'py, f64>,
    normals: PyReadonlyArray2<'py, f64>,
    a: f64,
    b: f64,
    p: f64,
    tracked: Option<PyReadonlyArray1<'py, bool>>,
) -> PyResult<(Bound<'py, PyArray2<f32>>, Bound<'py, PyArray1<f32>>)> {
    let m = points.shape()[0];
    check_shape("points", points.shape(), &[m, 3])?;
    let lines = line_pairs(&from_lines, &to_lines, &normals, tracked.as_ref())?;
    let pts = points.as_slice()?;
    let params = Params3 { a, b, p };
    let (disp, near) = detached(py, || {
        let mut disp = vec![0.0f32; m * 3];
        let mut near = vec![0.0f32; m];
        deform::displacement_into(pts, &lines, &params, &mut disp, Some(&mut near))?;
        Ok((disp, near))
    })?;
    Ok((
        PyArray1::from_vec(py, disp).reshape([m, 3])?,
        PyArray1::from_vec(py, near),
    ))
}

/// [`lines3d_displacement`] for `F` frames whose lines differ only in their to-segments
/// (`to_frames (F, N, 2, 3) f64`): `(displacement (F, M, 3) f32, nearest (M,) f32)`, each frame
/// the bits of its own `lines3d_displacement` call (`crate::deform::displacement_frames_into`).
#[pyfunction]
#[pyo3(signature = (points, from_lines, to_frames, normals, *, a, b, p, tracked = None))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn lines3d_displacement_frames<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f32>,
    from_lines: PyReadonlyArray3<'py, f64>,
    to_frames: PyReadonlyArray4<'py, f64>,
    normals: PyReadonlyArray2<'py, f64>,
    a: f64,
    b: f64,
    p: f64,
    tracked: Option<PyReadonlyArray1<'py, bool>>,
) -> PyResult<(Bound<'py, PyArray3<f32>>, Bound<'py, PyArray1<f32>>)> {
    let m = points.shape()[0];
    check_shape("points", points.shape(), &[m, 3])?;
    let (f, n) = (to_frames.shape()[0], from_lines.shape()[0]);
    check_shape("to_frames", to_frames.shape(), &[f, n, 2, 3])?;
    // the frames' line pairs: frame 0's from-side with each frame's to-segments
    let base = line_pairs(&from_lines, &from_lines, &normals, tracked.as_ref())?;
    let to = to_frames.as_slice()?;
    let frames: Vec<Vec<LinePair3>> = (0..f)
        .map(|fi| {
            base.iter()
                .enumerate()
                .map(|(i, lp)| {
                    let c = &to[(fi * n + i) * 6..(fi * n + i) * 6 + 6];
                    LinePair3 {
                        to: [[c[0], c[1], c[2]], [c[3], c[4], c[5]]],
                        ..*lp
                    }
                })
                .collect()
        })
        .collect();
    let pts = points.as_slice()?;
    let params = Params3 { a, b, p };
    let (disp, near) = detached(py, || {
        let refs: Vec<&[LinePair3]> = frames.iter().map(Vec::as_slice).collect();
        let mut disp = vec![0.0f32; f * m * 3];
        let mut near = vec![0.0f32; m];
        deform::displacement_frames_into(pts, &refs, &params, &mut disp, &mut near)?;
        Ok((disp, near))
    })?;
    Ok((
        PyArray1::from_vec(py, disp).reshape([f, m, 3])?,
        PyArray1::from_vec(py, near),
    ))
}

/// Each of `points (M, 3) f32`'s distance to its nearest segment of `segments (N, 2, 3) f64`:
/// `(M,) f32`, the same bits as `lines3d_displacement`'s `nearest` for those (tracked)
/// from-segments, without computing the field.
#[pyfunction]
fn lines3d_nearest<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f32>,
    segments: PyReadonlyArray3<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<f32>>> {
    let m = points.shape()[0];
    check_shape("points", points.shape(), &[m, 3])?;
    let n = segments.shape()[0];
    check_shape("segments", segments.shape(), &[n, 2, 3])?;
    let (pts, sg) = (points.as_slice()?, segments.as_slice()?);
    let segs: Vec<[[f64; 3]; 2]> = sg
        .chunks_exact(6)
        .map(|c| [[c[0], c[1], c[2]], [c[3], c[4], c[5]]])
        .collect();
    let near = detached(py, || {
        let mut near = vec![0.0f32; m];
        deform::nearest_distance_into(pts, &segs, &mut near)?;
        Ok(near)
    })?;
    Ok(PyArray1::from_vec(py, near))
}

/// `(index, angle, points)` of [`support_select`].
type Selected<'py> = (
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray2<f32>>,
);

/// The samples a synthesis may move among `points (M, 3) f32` (NaN voids): inside the box `lo`
/// .. `hi`, at an angle below `max_angle` rad from `forward` about the vertical axis through
/// `origin`, nearer than `reach` to one of `segments (N, 2, 3) f64`:
/// `(index (K,) int64 ascending, weight (K,) f64, points (K, 3) f32)`, the weight the angular
/// fade from `fade_angle` to `max_angle` (`crate::deform::support`).
#[pyfunction]
#[pyo3(signature = (points, *, lo, hi, origin, forward, max_angle, fade_angle, segments, reach))]
#[allow(clippy::too_many_arguments)]
fn support_select<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f32>,
    lo: [f64; 3],
    hi: [f64; 3],
    origin: [f64; 3],
    forward: [f64; 3],
    max_angle: f64,
    fade_angle: f64,
    segments: PyReadonlyArray3<'py, f64>,
    reach: f32,
) -> PyResult<Selected<'py>> {
    let m = points.shape()[0];
    check_shape("points", points.shape(), &[m, 3])?;
    let pts = points.as_slice()?;
    let angles = (max_angle, fade_angle);
    select(py, (lo, hi), (origin, forward), angles, segments, reach, |q| {
        deform::select_support(pts, q)
    })
}

/// [`support_select`] of the samples of a range image `range (H, W) f32` on `grid` (decoded as
/// `points` decodes them, inside the pass): the same result as `support_select(points(range,
/// grid), ...)`, indices flat `row * W + col`.
#[pyfunction]
#[pyo3(signature = (range, grid, *, lo, hi, origin, forward, max_angle, fade_angle, segments, reach))]
#[allow(clippy::too_many_arguments)]
fn support_select_rows<'py>(
    py: Python<'py>,
    range: PyReadonlyArray2<'py, f32>,
    grid: GridTuple,
    lo: [f64; 3],
    hi: [f64; 3],
    origin: [f64; 3],
    forward: [f64; 3],
    max_angle: f64,
    fade_angle: f64,
    segments: PyReadonlyArray3<'py, f64>,
    reach: f32,
) -> PyResult<Selected<'py>> {
    let g = grid_of(grid)?;
    check_shape("range", range.shape(), &[g.n_height, g.n_theta])?;
    let r = range.as_slice()?;
    let angles = (max_angle, fade_angle);
    select(py, (lo, hi), (origin, forward), angles, segments, reach, |q| {
        deform::select_support_of_rows(&g, r, q)
    })
}

/// The query of both support entries, run without the GIL, as NumPy arrays.
fn select<'py>(
    py: Python<'py>,
    (lo, hi): ([f64; 3], [f64; 3]),
    (origin, forward): ([f64; 3], [f64; 3]),
    (max_angle, fade_angle): (f64, f64),
    segments: PyReadonlyArray3<'py, f64>,
    reach: f32,
    run: impl FnOnce(&deform::SupportQuery<'_>) -> crate::error::Result<deform::Support> + Send,
) -> PyResult<Selected<'py>> {
    let n = segments.shape()[0];
    check_shape("segments", segments.shape(), &[n, 2, 3])?;
    let segs: Vec<[[f64; 3]; 2]> = segments
        .as_slice()?
        .chunks_exact(6)
        .map(|c| [[c[0], c[1], c[2]], [c[3], c[4], c[5]]])
        .collect();
    let s = detached(py, || {
        let q = deform::SupportQuery {
            lo,
            hi,
            origin,
            forward,
            max_angle,
            fade_angle,
            segments: &segs,
            reach,
        };
        run(&q)
    })?;
    let k = s.index.len();
    Ok((
        PyArray1::from_vec(py, s.index),
        PyArray1::from_vec(py, s.weight),
        PyArray1::from_vec(py, s.points).reshape([k, 3])?,
    ))
}

type Resurfaced<'py> = (
    Bound<'py, PyArray2<f32>>,
    Option<Bound<'py, PyArray3<u8>>>,
    Bound<'py, PyDict>,
);

/// Move the samples of a window by `displacement (n_rows, n_cols, 3) f32` and rasterise the moved
/// surface back onto the grid: `(range (H, W) f32, texture (H, W, 3) u8 or None, stats dict)`,
/// new arrays equal to the input outside the window.
#[pyfunction]
#[pyo3(signature = (range, texture, grid, displacement, *, col0, row0, fill_below_mm, disocclusion_reach=DISOCCLUSION_REACH, deep_gap_mm=DEEP_GAP_MM))]
#[allow(clippy::too_many_arguments)]
fn resurface<'py>(
    py: Python<'py>,
    range: PyReadonlyArray2<'py, f32>,
    texture: Option<PyReadonlyArray3<'py, u8>>,
    grid: GridTuple,
    displacement: PyReadonlyArray3<'py, f32>,
    col0: usize,
    row0: usize,
    fill_below_mm: f64,
    disocclusion_reach: usize,
    deep_gap_mm: f64,
) -> PyResult<Resurfaced<'py>> {
    let ds = displacement.shape();
    check_shape("displacement", ds, &[ds[0], ds[1], 3])?;
    let window = Window {
        col0,
        n_cols: ds[1],
        row0,
        n_rows: ds[0],
    };
    let d = displacement.as_slice()?;
    let rules = (fill_below_mm, disocclusion_reach, deep_gap_mm);
    resurface_window(py, range, texture, grid, window, rules, |_| Ok(d.to_vec()))
}

/// [`resurface`] with the displacement given per sample: `support (M,) int64` flat grid indices
/// and `displacement (M, 3) f64` mm (zero rows may lie outside the window; a moving sample outside
/// it is a ValueError), the window `col0, row0, n_rows, n_cols`. The same result as scattering
/// the displacements into a window array for `resurface`, without that array in Python.
///
/// `window=(col0, row0, n_rows, n_cols)`, or None for the smallest window the moving samples need
/// (`crate::deform::support_window`; when nothing moves, copies of the inputs and zero counts).
#[pyfunction]
#[pyo3(signature = (range, texture, grid, support, displacement, *, fill_below_mm, window=None, disocclusion_reach=DISOCCLUSION_REACH, deep_gap_mm=DEEP_GAP_MM))]
#[allow(clippy::too_many_arguments)]
fn resurface_support<'py>(
    py: Python<'py>,
    range: PyReadonlyArray2<'py, f32>,
    texture: Option<PyReadonlyArray3<'py, u8>>,
    grid: GridTuple,
    support: PyReadonlyArray1<'py, i64>,
    displacement: PyReadonlyArray2<'py, f64>,
    fill_below_mm: f64,
    window: Option<(usize, usize, usize, usize)>,
    disocclusion_reach: usize,
    deep_gap_mm: f64,
) -> PyResult<Resurfaced<'py>> {
    let m = support.len();
    check_shape("displacement", displacement.shape(), &[m, 3])?;
    let (sp, d) = (support.as_slice()?, displacement.as_slice()?);
    let window = match window {
        Some((col0, row0, n_rows, n_cols)) => Some(Window {
            col0,
            n_cols,
            row0,
            n_rows,
        }),
        None => {
            let g = grid_of(grid)?;
            check_shape("range", range.shape(), &[g.n_height, g.n_theta])?;
            let r = range.as_slice()?;
            detached(py, || deform::support_window(&g, r, sp, d))?
        }
    };
    match window {
        Some(window) => resurface_window(
            py,
            range,
            texture,
            grid,
            window,
            (fill_below_mm, disocclusion_reach, deep_gap_mm),
            |g| deform::window_displacement(g, window, sp, d),
        ),
        None => unmoved(py, range, texture),
    }
}

/// The resurfacing's counts as the stats dict of [`resurface`] (one place lists the keys).
fn stats_dict<'py>(py: Python<'py>, st: &deform::ResurfaceStats) -> PyResult<Bound<'py, PyDict>> {
    let dict = PyDict::new(py);
    for (key, v) in [
        ("moved", st.moved),
        ("lost", st.lost),
        ("gained", st.gained),
        ("filled", st.filled),
        ("splatted", st.splatted),
        ("disoccluded", st.disoccluded),
        ("stretched", st.stretched),
    ] {
        dict.set_item(key, v)?;
    }
    Ok(dict)
}

/// Copies of the range and texture with zero counts: a resurfacing where nothing moved.
fn unmoved<'py>(
    py: Python<'py>,
    range: PyReadonlyArray2<'py, f32>,
    texture: Option<PyReadonlyArray3<'py, u8>>,
) -> PyResult<Resurfaced<'py>> {
    let dict = stats_dict(py, &deform::ResurfaceStats::default())?;
    let out_t = texture.map(|t| t.as_array().to_pyarray(py));
    Ok((range.as_array().to_pyarray(py), out_t, dict))
}

/// The half-cosine fade `(n,) f64` of `x (n,) f64`: 1 up to `inner`, 0 from `outer` on
/// (`crate::deform::cosine_fade_into`).
#[pyfunction]
fn cosine_fade<'py>(
    py: Python<'py>,
    x: PyReadonlyArray1<'py, f64>,
    inner: f64,
    outer: f64,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let v = x.as_slice()?;
    let out = detached(py, || {
        let mut out = vec![0.0f64; v.len()];
        deform::cosine_fade_into(v, inner, outer, &mut out)?;
        Ok(out)
    })?;
    Ok(PyArray1::from_vec(py, out))
}

/// The support's displacement `(M, 3) f64` from the field `(M, 3) f32`, its fade `weight (M,)
/// f64` and the correction `(M, 3) f64` before the fade (or None): `field * weight + correction *
/// weight`, moves shorter than `zero_mm` exactly zero (`crate::deform::compose_displacement`).
#[pyfunction]
#[pyo3(signature = (field, weight, correction, *, zero_mm))]
fn compose_displacement<'py>(
    py: Python<'py>,
    field: PyReadonlyArray2<'py, f32>,
    weight: PyReadonlyArray1<'py, f64>,
    correction: Option<PyReadonlyArray2<'py, f64>>,
    zero_mm: f64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let m = weight.len();
    check_shape("field", field.shape(), &[m, 3])?;
    if let Some(c) = &correction {
        check_shape("correction", c.shape(), &[m, 3])?;
    }
    let (f, w) = (field.as_slice()?, weight.as_slice()?);
    let c = match &correction {
        Some(c) => Some(c.as_slice()?),
        None => None,
    };
    let out = detached(py, || deform::compose_displacement(f, w, c, zero_mm))?;
    PyArray1::from_vec(py, out).reshape([m, 3])
}

/// The shared body of the resurface bindings: checks, the window's displacement from `disp`
/// (run without the GIL), the native call, the outputs.
fn resurface_window<'py, F>(
    py: Python<'py>,
    range: PyReadonlyArray2<'py, f32>,
    texture: Option<PyReadonlyArray3<'py, u8>>,
    grid: GridTuple,
    window: Window,
    (fill_below_mm, disocclusion_reach, deep_gap_mm): (f64, usize, f64),
    disp: F,
) -> PyResult<Resurfaced<'py>>
where
    F: FnOnce(&crate::grid::CylGrid) -> crate::Result<Vec<f32>> + Send,
{
    let g = grid_of(grid)?;
    let (h, w) = (g.n_height, g.n_theta);
    check_shape("range", range.shape(), &[h, w])?;
    if let Some(t) = &texture {
        check_shape("texture", t.shape(), &[h, w, 3])?;
    }
    let r = range.as_slice()?;
    let t = match &texture {
        Some(t) => Some(t.as_slice()?),
        None => None,
    };
    let (out_r, out_t, stats) = detached(py, || {
        let d = disp(&g)?;
        let mut out_r = r.to_vec();
        let mut out_t = t.map(<[u8]>::to_vec);
        let view = ScanView {
            grid: &g,
            range: r,
            texture: t,
        };
        let stats = deform::resurface_into(
            view,
            window,
            &d,
            fill_below_mm,
            disocclusion_reach,
            deep_gap_mm,
            &mut out_r,
            out_t.as_deref_mut(),
        )?;
        Ok((out_r, out_t, stats))
    })?;
    let dict = stats_dict(py, &stats)?;
    let out_t = match out_t {
        Some(v) => Some(PyArray1::from_vec(py, v).reshape([h, w, 3])?),
        None => None,
    };
    Ok((PyArray1::from_vec(py, out_r).reshape([h, w])?, out_t, dict))
}

/// Wendland C2 sum at 3-D `points (M, 3) f32` of `centres (n, 3) f64` with `coef (n, k) f64` and
/// support `radius` mm: `(M, k) f64` (the kernel matrix when `coef` is the identity).
#[pyfunction]
#[pyo3(signature = (points, centres, coef, *, radius))]
fn wendland_eval<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f32>,
    centres: PyReadonlyArray2<'py, f64>,
    coef: PyReadonlyArray2<'py, f64>,
    radius: f64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let m = points.shape()[0];
    check_shape("points", points.shape(), &[m, 3])?;
    let n = centres.shape()[0];
    check_shape("centres", centres.shape(), &[n, 3])?;
    let k = coef.shape()[1];
    check_shape("coef", coef.shape(), &[n, k])?;
    let (p, c, cf) = (points.as_slice()?, centres.as_slice()?, coef.as_slice()?);
    let out = detached(py, || {
        let mut out = vec![0.0f64; m * k];
        crate::rbf::eval_points_into(c, cf, k, radius, p, &mut out)?;
        Ok(out)
    })?;
    PyArray1::from_vec(py, out).reshape([m, k])
}

/// The thin-plate correction at `points` (M, 3) f32: `tps3d_eval(points, centres, coef, poly,
/// shift, scale)` -> (M, 3) f64 (`crate::deform::tps`).
#[pyfunction]
fn tps3d_eval<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f32>,
    centres: PyReadonlyArray2<'py, f64>,
    coef: PyReadonlyArray2<'py, f64>,
    poly: PyReadonlyArray2<'py, f64>,
    shift: [f64; 3],
    scale: f64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let m = points.shape()[0];
    check_shape("points", points.shape(), &[m, 3])?;
    let n = centres.shape()[0];
    check_shape("centres", centres.shape(), &[n, 3])?;
    check_shape("coef", coef.shape(), &[n, 3])?;
    check_shape("poly", poly.shape(), &[4, 3])?;
    let (p, c, cf, pl) = (
        points.as_slice()?,
        centres.as_slice()?,
        coef.as_slice()?,
        poly.as_slice()?,
    );
    let out = detached(py, || {
        let mut out = vec![0.0f64; m * 3];
        deform::tps_eval_into(c, cf, pl, shift, scale, p, &mut out)?;
        Ok(out)
    })?;
    PyArray1::from_vec(py, out).reshape([m, 3])
}

/// The thin-plate kernel values at fixed `points` (M, 3) f32 for `centres` (n, 3) f64 about
/// `shift`, computed once for many splines on them: `tps3d_kernel(points, centres, shift)` -> a
/// flat f32 array in the kernel's own block layout (`crate::deform::tps_kernel_into`), only for
/// [`tps3d_eval_kernel`].
#[pyfunction]
fn tps3d_kernel<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f32>,
    centres: PyReadonlyArray2<'py, f64>,
    shift: [f64; 3],
) -> PyResult<Bound<'py, PyArray1<f32>>> {
    let m = points.shape()[0];
    check_shape("points", points.shape(), &[m, 3])?;
    let n = centres.shape()[0];
    check_shape("centres", centres.shape(), &[n, 3])?;
    let (p, c) = (points.as_slice()?, centres.as_slice()?);
    let out = detached(py, || {
        let mut out = vec![0.0f32; deform::tps_kernel_len(m, n)];
        deform::tps_kernel_into(c, shift, p, &mut out)?;
        Ok(out)
    })?;
    Ok(PyArray1::from_vec(py, out))
}

/// [`tps3d_eval`] from a kernel of [`tps3d_kernel`] (the same points, centres and shift): the
/// same values bit for bit: `tps3d_eval_kernel(kernel, points, coef, poly, shift, scale)` ->
/// (M, 3) f64.
#[pyfunction]
fn tps3d_eval_kernel<'py>(
    py: Python<'py>,
    kernel: PyReadonlyArray1<'py, f32>,
    points: PyReadonlyArray2<'py, f32>,
    coef: PyReadonlyArray2<'py, f64>,
    poly: PyReadonlyArray2<'py, f64>,
    shift: [f64; 3],
    scale: f64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let m = points.shape()[0];
    check_shape("points", points.shape(), &[m, 3])?;
    let n = coef.shape()[0];
    check_shape("coef", coef.shape(), &[n, 3])?;
    check_shape("poly", poly.shape(), &[4, 3])?;
    let (k, p, cf, pl) = (
        kernel.as_slice()?,
        points.as_slice()?,
        coef.as_slice()?,
        poly.as_slice()?,
    );
    let out = detached(py, || {
        let mut out = vec![0.0f64; m * 3];
        deform::tps_eval_kernel_into(k, cf, pl, shift, scale, p, &mut out)?;
        Ok(out)
    })?;
    PyArray1::from_vec(py, out).reshape([m, 3])
}

/// [`tps3d_eval_kernel`] for `F` splines on the same centres (`coefs (F, n, 3) f64`, `polys
/// (F, 4, 3) f64`): `(F, M, 3) f64`, each frame the bits of its own `tps3d_eval_kernel` call, the
/// kernel read once.
#[pyfunction]
fn tps3d_eval_kernel_frames<'py>(
    py: Python<'py>,
    kernel: PyReadonlyArray1<'py, f32>,
    points: PyReadonlyArray2<'py, f32>,
    coefs: PyReadonlyArray3<'py, f64>,
    polys: PyReadonlyArray3<'py, f64>,
    shift: [f64; 3],
    scale: f64,
) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let m = points.shape()[0];
    check_shape("points", points.shape(), &[m, 3])?;
    let (f, n) = (coefs.shape()[0], coefs.shape()[1]);
    check_shape("coefs", coefs.shape(), &[f, n, 3])?;
    check_shape("polys", polys.shape(), &[f, 4, 3])?;
    let (k, p, cf, pl) = (
        kernel.as_slice()?,
        points.as_slice()?,
        coefs.as_slice()?,
        polys.as_slice()?,
    );
    let out = detached(py, || {
        let mut out = vec![0.0f64; f * m * 3];
        deform::tps_eval_kernel_frames_into(k, cf, pl, shift, scale, p, f, &mut out)?;
        Ok(out)
    })?;
    PyArray1::from_vec(py, out).reshape([f, m, 3])
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(tps3d_eval, m)?)?;
    m.add_function(wrap_pyfunction!(tps3d_kernel, m)?)?;
    m.add_function(wrap_pyfunction!(tps3d_eval_kernel, m)?)?;
    m.add_function(wrap_pyfunction!(tps3d_eval_kernel_frames, m)?)?;
    m.add_function(wrap_pyfunction!(lines3d_displacement_frames, m)?)?;
    m.add_function(wrap_pyfunction!(wendland_eval, m)?)?;
    m.add_function(wrap_pyfunction!(lines3d_displacement, m)?)?;
    m.add_function(wrap_pyfunction!(lines3d_nearest, m)?)?;
    m.add_function(wrap_pyfunction!(support_select, m)?)?;
    m.add_function(wrap_pyfunction!(support_select_rows, m)?)?;
    m.add_function(wrap_pyfunction!(resurface, m)?)?;
    m.add_function(wrap_pyfunction!(resurface_support, m)?)?;
    m.add("DISOCCLUSION_REACH", DISOCCLUSION_REACH)?;
    m.add("DEEP_GAP_MM", DEEP_GAP_MM)?;
    m.add_function(wrap_pyfunction!(compose_displacement, m)?)?;
    m.add_function(wrap_pyfunction!(cosine_fade, m)?)?;
    Ok(())
}
