//! Bindings of the offscreen renderer (`crate::render`). Conversions only.

use crate::error::Error;
use crate::render::{self, ImageView, MeshView, Outputs, RenderParams};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::prelude::*;

use super::util::detached;

type Rendered<'py> = (
    Bound<'py, numpy::PyArray3<u8>>,
    Option<Bound<'py, numpy::PyArray2<f32>>>,
    Option<Bound<'py, numpy::PyArray2<i32>>>,
);

fn cols<T: numpy::Element>(a: &PyReadonlyArray2<'_, T>, arg: &'static str, want: usize) -> PyResult<()> {
    let s = a.shape();
    if s[1] != want {
        return Err(Error::invalid(arg, format!("must have shape (N, {want}), got ({}, {})", s[0], s[1])).into());
    }
    Ok(())
}

fn slice<'a, T: numpy::Element>(a: &'a PyReadonlyArray2<'_, T>, arg: &'static str) -> PyResult<&'a [T]> {
    a.as_slice()
        .map_err(|_| Error::invalid(arg, "must be C-contiguous").into())
}

/// Rasterise a triangle mesh; see `faceexpr.render.render` for the Python API.
#[pyfunction]
// Scalars are keyword-only: seventeen positional arguments let two swapped floats type-check.
#[pyo3(signature = (vertices, triangles, normals, uv, colors, texture, *, view, fov_y, near, width, height, light, ambient, diffuse, grey, background, buffers))]
#[allow(clippy::too_many_arguments)]
fn render_mesh<'py>(
    py: Python<'py>,
    vertices: PyReadonlyArray2<'py, f32>,
    triangles: PyReadonlyArray2<'py, i32>,
    normals: Option<PyReadonlyArray2<'py, f32>>,
    uv: Option<PyReadonlyArray2<'py, f32>>,
    colors: Option<PyReadonlyArray2<'py, u8>>,
    texture: Option<PyReadonlyArray3<'py, u8>>,
    view: PyReadonlyArray2<'py, f64>,
    fov_y: f64,
    near: f64,
    width: usize,
    height: usize,
    light: [f64; 3],
    ambient: f32,
    diffuse: f32,
    grey: u8,
    background: [u8; 3],
    buffers: bool,
) -> PyResult<Rendered<'py>> {
    cols(&vertices, "vertices", 3)?;
    cols(&triangles, "triangles", 3)?;
    if let Some(a) = &normals {
        cols(a, "normals", 3)?;
    }
    if let Some(a) = &uv {
        cols(a, "uv", 2)?;
    }
    if let Some(a) = &colors {
        cols(a, "colors", 3)?;
    }
    if view.shape() != [3, 4] {
        return Err(Error::invalid("view", format!("must have shape (3, 4), got {:?}", view.shape())).into());
    }
    let tex_dims = match &texture {
        Some(t) => {
            let s = t.shape();
            if s[2] != 3 {
                return Err(Error::invalid("texture", format!("must have shape (h, w, 3), got {s:?}")).into());
            }
            Some((s[1], s[0]))
        }
        None => None,
    };
    render::check_size(width, height)?;
    let mut view12 = [0.0f64; 12];
    view12.copy_from_slice(slice(&view, "view")?);
    let params = RenderParams {
        view: view12,
        fov_y,
        near,
        width,
        height,
        light,
        ambient,
        diffuse,
        grey,
        background,
    };
    let v = slice(&vertices, "vertices")?;
    let t = slice(&triangles, "triangles")?;
    let n = normals.as_ref().map(|a| slice(a, "normals")).transpose()?;
    let u = uv.as_ref().map(|a| slice(a, "uv")).transpose()?;
    let c = colors.as_ref().map(|a| slice(a, "colors")).transpose()?;
    let tx = match (&texture, tex_dims) {
        (Some(a), Some((tw, th))) => Some(ImageView {
            data: a
                .as_slice()
                .map_err(|_| PyErr::from(Error::invalid("texture", "must be C-contiguous")))?,
            width: tw,
            height: th,
        }),
        _ => None,
    };
    let mesh = MeshView {
        vertices: v,
        triangles: t,
        normals: n,
        uv: u,
        colors: c,
        texture: tx,
    };
    let npx = width * height;
    let (rgb, depth, tri) = detached(py, || {
        let mut rgb = vec![0u8; npx * 3];
        let mut depth = if buffers { vec![0f32; npx] } else { Vec::new() };
        let mut tri = if buffers { vec![0i32; npx] } else { Vec::new() };
        let out = Outputs {
            rgb: &mut rgb,
            depth: buffers.then_some(depth.as_mut_slice()),
            triangle: buffers.then_some(tri.as_mut_slice()),
        };
        render::render(&mesh, &params, out)?;
        Ok((rgb, depth, tri))
    })?;
    let rgb = PyArray1::from_vec(py, rgb).reshape([height, width, 3])?;
    if buffers {
        let d = PyArray1::from_vec(py, depth).reshape([height, width])?;
        let t = PyArray1::from_vec(py, tri).reshape([height, width])?;
        Ok((rgb, Some(d), Some(t)))
    } else {
        Ok((rgb, None, None))
    }
}

/// The renderer's image-size limits `(max_side, max_pixels)`.
#[pyfunction]
fn render_limits() -> (usize, usize) {
    (render::MAX_SIDE, render::MAX_PIXELS)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(render_mesh, m)?)?;
    m.add_function(wrap_pyfunction!(render_limits, m)?)?;
    Ok(())
}
