//! Bindings of `crate::morph`: conversions only. The Python layer (`faceexpr/morph.py`) has
//! already normalised dtypes (lines float64, images float32 / uint8, fields float32) and C order.

use super::util::detached;
use crate::error::{Error, Result};
use crate::morph::{self, AttributeBuffers, LinePair, MorphParams, Sample, Segment};
use numpy::ndarray::ArrayView3;
use numpy::{PyArray1, PyArray3, PyArrayMethods, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::prelude::*;

/// A zeroed buffer, or an error instead of an allocation abort for absurd sizes.
///
/// Zeroed by the rayon pool in 256 KiB pieces: a serial memset of the megabytes of an output
/// (calloc reuses freed heap memory, which it must clear) was ~5 % of a whole morph's wall time.
pub(super) fn zeroed<T: Copy + Default + Send>(arg: &'static str, n: usize) -> Result<Vec<T>> {
    use rayon::prelude::*;
    let mut v: Vec<T> = Vec::new();
    v.try_reserve_exact(n)
        .map_err(|_| Error::invalid(arg, format!("output of {n} values cannot be allocated")))?;
    let piece = (1 << 18) / std::mem::size_of::<T>().max(1);
    v.spare_capacity_mut()[..n].par_chunks_mut(piece.max(1)).for_each(|c| {
        c.iter_mut().for_each(|x| {
            x.write(T::default());
        })
    });
    // SAFETY: the capacity is at least n and the first n elements were just written.
    unsafe { v.set_len(n) };
    Ok(v)
}

pub(super) fn pairs(dst: ArrayView3<'_, f64>, src: ArrayView3<'_, f64>) -> Result<Vec<LinePair>> {
    for (arg, a) in [("dst_lines", &dst), ("src_lines", &src)] {
        if a.shape()[1] != 2 || a.shape()[2] != 2 {
            return Err(Error::invalid(
                arg,
                format!("must have shape (N, 2, 2), got {:?}", a.shape()),
            ));
        }
    }
    if dst.shape()[0] != src.shape()[0] {
        return Err(Error::invalid(
            "src_lines",
            format!("has {} lines but dst_lines has {}", src.shape()[0], dst.shape()[0]),
        ));
    }
    let seg =
        |a: &ArrayView3<'_, f64>, i: usize| Segment::new([a[[i, 0, 0]], a[[i, 0, 1]]], [a[[i, 1, 0]], a[[i, 1, 1]]]);
    Ok((0..dst.shape()[0])
        .map(|i| LinePair {
            dst: seg(&dst, i),
            src: seg(&src, i),
        })
        .collect())
}

pub(super) fn params(a: f64, b: f64, p: f64, wrap_x: bool, sx: f64, sy: f64) -> MorphParams {
    MorphParams {
        a,
        b,
        p,
        wrap_x,
        pixel_scale: [sx, sy],
    }
}

type FieldOut<'py> = (Bound<'py, PyArray3<f32>>, Option<Bound<'py, PyArray3<f32>>>);

/// The field `(H, W, 2)` float32 and, with `attributes` `(N, 2, K)` float32, the values `(H, W, K)`.
#[pyfunction]
#[pyo3(signature = (height, width, dst_lines, src_lines, *, a, b, p, wrap_x, sx, sy, attributes=None))]
#[allow(clippy::too_many_arguments)]
fn morph_field<'py>(
    py: Python<'py>,
    height: usize,
    width: usize,
    dst_lines: PyReadonlyArray3<'py, f64>,
    src_lines: PyReadonlyArray3<'py, f64>,
    a: f64,
    b: f64,
    p: f64,
    wrap_x: bool,
    sx: f64,
    sy: f64,
    attributes: Option<PyReadonlyArray3<'py, f32>>,
) -> PyResult<FieldOut<'py>> {
    let dst = dst_lines.as_array();
    let src = src_lines.as_array();
    let attr = attributes.as_ref().map(|x| x.as_array());
    let params = params(a, b, p, wrap_x, sx, sy);
    let (f, vals, k) = detached(py, || {
        let lp = pairs(dst, src)?;
        params.validate()?;
        if height == 0 || width == 0 {
            return Err(Error::invalid(
                "shape",
                format!("must be non-empty, got ({height}, {width})"),
            ));
        }
        let n = morph::checked_len("shape", &[height, width, 2])?;
        let mut out = zeroed::<f32>("shape", n)?;
        match attr {
            None => {
                morph::field(height, width, &lp, &params, &mut out, None)?;
                Ok((out, None, 0))
            }
            Some(av) => {
                if av.shape()[0] != lp.len() || av.shape()[1] != 2 {
                    return Err(Error::invalid(
                        "attributes",
                        format!("must have shape (N, 2, K) with N = {}, got {:?}", lp.len(), av.shape()),
                    ));
                }
                let k = av.shape()[2];
                let values: Vec<f32> = av.iter().copied().collect();
                let nv = morph::checked_len("shape", &[height, width, k])?;
                let mut vout = zeroed::<f32>("attributes", nv)?;
                morph::field(
                    height,
                    width,
                    &lp,
                    &params,
                    &mut out,
                    Some(AttributeBuffers {
                        values: &values,
                        count: k,
                        out: &mut vout,
                    }),
                )?;
                Ok((out, Some(vout), k))
            }
        }
    })?;
    let f = PyArray1::from_vec(py, f).reshape([height, width, 2])?;
    let v = match vals {
        Some(v) => Some(PyArray1::from_vec(py, v).reshape([height, width, k])?),
        None => None,
    };
    Ok((f, v))
}

fn warp_any<'py, T: Sample + numpy::Element + Default>(
    py: Python<'py>,
    image: PyReadonlyArray3<'py, T>,
    field: PyReadonlyArray3<'py, f32>,
    wrap_x: bool,
) -> PyResult<Bound<'py, PyArray3<T>>> {
    let (sh, sw, ch) = (image.shape()[0], image.shape()[1], image.shape()[2]);
    let (fh, fw, two) = (field.shape()[0], field.shape()[1], field.shape()[2]);
    if two != 2 {
        return Err(Error::invalid("field", format!("must have shape (H, W, 2), got ({fh}, {fw}, {two})")).into());
    }
    let img = image.as_slice()?;
    let fld = field.as_slice()?;
    let out = detached(py, || {
        let n = morph::checked_len("field", &[fh, fw, ch])?;
        let mut out = zeroed::<T>("field", n)?;
        morph::warp(img, sh, sw, ch, fld, fh, fw, wrap_x, &mut out)?;
        Ok(out)
    })?;
    PyArray1::from_vec(py, out).reshape([fh, fw, ch])
}

/// Bilinear warp of a float32 `(H, W, C)` image with a `(H', W', 2)` field.
#[pyfunction]
fn morph_warp_f32<'py>(
    py: Python<'py>,
    image: PyReadonlyArray3<'py, f32>,
    field: PyReadonlyArray3<'py, f32>,
    wrap_x: bool,
) -> PyResult<Bound<'py, PyArray3<f32>>> {
    warp_any(py, image, field, wrap_x)
}

/// Bilinear warp of a uint8 `(H, W, C)` image (rounded to nearest) with a `(H', W', 2)` field.
#[pyfunction]
fn morph_warp_u8<'py>(
    py: Python<'py>,
    image: PyReadonlyArray3<'py, u8>,
    field: PyReadonlyArray3<'py, f32>,
    wrap_x: bool,
) -> PyResult<Bound<'py, PyArray3<u8>>> {
    warp_any(py, image, field, wrap_x)
}

type PairOut<'py> = (Bound<'py, PyArray3<u8>>, Bound<'py, PyArray3<f32>>);

/// A uint8 `(H, W, C)` and a float32 `(H, W, K)` image of the same size warped with one
/// `(H', W', 2)` field, the taps of each pixel computed once for both.
#[pyfunction]
fn morph_warp_u8_f32<'py>(
    py: Python<'py>,
    image_u8: PyReadonlyArray3<'py, u8>,
    image_f32: PyReadonlyArray3<'py, f32>,
    field: PyReadonlyArray3<'py, f32>,
    wrap_x: bool,
) -> PyResult<PairOut<'py>> {
    let (sh, sw, ch) = (image_u8.shape()[0], image_u8.shape()[1], image_u8.shape()[2]);
    let (sh2, sw2, ch2) = (image_f32.shape()[0], image_f32.shape()[1], image_f32.shape()[2]);
    if (sh2, sw2) != (sh, sw) {
        return Err(Error::invalid(
            "image_f32",
            format!("has size ({sh2}, {sw2}), image_u8 has ({sh}, {sw}): the taps are shared only for one size"),
        )
        .into());
    }
    let (fh, fw, two) = (field.shape()[0], field.shape()[1], field.shape()[2]);
    if two != 2 {
        return Err(Error::invalid("field", format!("must have shape (H, W, 2), got ({fh}, {fw}, {two})")).into());
    }
    let (a, b, fld) = (image_u8.as_slice()?, image_f32.as_slice()?, field.as_slice()?);
    let (o8, o32) = detached(py, || {
        let mut o8 = zeroed::<u8>("field", morph::checked_len("field", &[fh, fw, ch])?)?;
        let mut o32 = zeroed::<f32>("field", morph::checked_len("field", &[fh, fw, ch2])?)?;
        morph::warp_pair(a, ch, &mut o8, b, ch2, &mut o32, sh, sw, fld, fh, fw, wrap_x)?;
        Ok((o8, o32))
    })?;
    Ok((
        PyArray1::from_vec(py, o8).reshape([fh, fw, ch])?,
        PyArray1::from_vec(py, o32).reshape([fh, fw, ch2])?,
    ))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(morph_warp_u8_f32, m)?)?;
    m.add_function(wrap_pyfunction!(morph_field, m)?)?;
    m.add_function(wrap_pyfunction!(morph_warp_f32, m)?)?;
    m.add_function(wrap_pyfunction!(morph_warp_u8, m)?)?;
    Ok(())
}
