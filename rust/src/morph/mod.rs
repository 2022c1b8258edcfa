//! Beier-Neely feature-line morph (SIGGRAPH 1992, section 3) extended for cylindrical range
//! images: a periodic x axis, a metric pixel scale and scalar attributes carried by the lines.
//! The contract is `docs/spec/morph-2d.md`; this module implements it to the letter.
//!
//! * [`field`] fills a caller's `(H, W, 2)` buffer with the source `(x, y)` of every destination
//!   pixel and optionally the `(H, W, K)` attribute field ([`AttributeBuffers`]).
//! * [`field_adaptive`] approximates the field within a tolerance (coarse grid + exact refinement).
//! * [`warp`] samples any number of `f32` or `u8` channels bilinearly with such a field.
//!
//! Both run row-parallel with rayon; every output value is computed by one thread in a fixed
//! order, so results are bit-identical for any thread count.

mod adaptive;
mod field;
mod kernel;
mod pow;
mod warp;
#[cfg(target_arch = "x86_64")]
mod warp_simd;

pub use adaptive::{field_adaptive, AdaptiveStats};
pub use field::{blocks_per_row, field, field_columns, field_masked, validate, MASK_BLOCK};
pub use warp::{warp, warp_pair, Sample};

use crate::error::{Error, Result};

/// A line segment `P -> Q` in pixel coordinates `(x, y)` (x = column, y = row).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    /// Start point `P = (x, y)`.
    pub p: [f64; 2],
    /// End point `Q = (x, y)`.
    pub q: [f64; 2],
}

impl Segment {
    /// A segment from `P` to `Q`.
    pub fn new(p: [f64; 2], q: [f64; 2]) -> Self {
        Segment { p, q }
    }
}

/// A destination segment (where the feature is in the output) and a source segment (where it
/// is in the input).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinePair {
    /// Where the feature is in the output image.
    pub dst: Segment,
    /// Where the feature is in the input image.
    pub src: Segment,
}

/// Parameters of the field (docs/spec/morph-2d.md sections 2-4: the field, periodic x, metric pixel scale).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MorphParams {
    /// Distance offset `a > 0` (pixels, or the pixel-scale unit).
    pub a: f64,
    /// Distance falloff exponent, `0.5 <= b <= 2`.
    pub b: f64,
    /// Length exponent, `0 <= p <= 1`.
    pub p: f64,
    /// Treat x as periodic with period W (cylindrical images).
    pub wrap_x: bool,
    /// Metric size `(sx, sy)` of one pixel; `(1, 1)` is the plain image-space morph.
    pub pixel_scale: [f64; 2],
}

impl Default for MorphParams {
    fn default() -> Self {
        MorphParams {
            a: 1.0,
            b: 2.0,
            p: 0.5,
            wrap_x: false,
            pixel_scale: [1.0, 1.0],
        }
    }
}

/// The ranges of the weight law `(L^p / (a + dist))^b` shared by the 2-D and 3-D fields:
/// `a > 0` finite, `0.5 <= b <= 2`, `0 <= p <= 1`; the error names the parameter.
pub(crate) fn check_weight_params(a: f64, b: f64, p: f64) -> Result<()> {
    if !(a.is_finite() && a > 0.0) {
        return Err(Error::invalid("a", format!("must be finite and > 0, got {a}")));
    }
    if !(0.5..=2.0).contains(&b) {
        return Err(Error::invalid("b", format!("must be in [0.5, 2], got {b}")));
    }
    if !(0.0..=1.0).contains(&p) {
        return Err(Error::invalid("p", format!("must be in [0, 1], got {p}")));
    }
    Ok(())
}

impl MorphParams {
    /// Check the valid ranges of docs/spec/morph-2d.md section 2; the error names the parameter.
    pub fn validate(&self) -> Result<()> {
        check_weight_params(self.a, self.b, self.p)?;
        let [sx, sy] = self.pixel_scale;
        if !(sx.is_finite() && sy.is_finite() && sx > 0.0 && sy > 0.0) {
            return Err(Error::invalid(
                "pixel_scale",
                format!("must be two finite values > 0, got ({sx}, {sy})"),
            ));
        }
        Ok(())
    }
}

/// Line attributes in and the attribute field out.
///
/// `values` is `(N, 2, K)` row-major: `values[(i * 2 + e) * K + k]` is attribute `k` of line `i`
/// at its destination endpoint `e` (0 = P, 1 = Q). `out` is `(H, W, K)` row-major.
#[derive(Debug)]
pub struct AttributeBuffers<'a> {
    /// `(N, 2, K)` attribute values at the destination endpoints.
    pub values: &'a [f32],
    /// Number of attributes `K >= 1`.
    pub count: usize,
    /// `(H, W, K)` output buffer.
    pub out: &'a mut [f32],
}

/// An error naming `cols` unless it is a non-empty range of columns of a `width`-column image.
pub fn check_columns(cols: &std::ops::Range<usize>, width: usize) -> Result<()> {
    if cols.start >= cols.end || cols.end > width {
        return Err(Error::invalid(
            "cols",
            format!("must be a non-empty range within 0..{width}, got {cols:?}"),
        ));
    }
    Ok(())
}

/// The product of `dims` or an error naming `arg` when the product overflows `usize`.
pub fn checked_len(arg: &'static str, dims: &[usize]) -> Result<usize> {
    dims.iter()
        .try_fold(1usize, |acc, &d| acc.checked_mul(d))
        .ok_or_else(|| Error::invalid(arg, format!("shape {dims:?} is too large (buffer size overflows)")))
}

#[cfg(test)]
mod tests;
