//! A cylindrical scan: range image plus optional colour texture on one [`CylGrid`].
//!
//! Per-sample kernels (points, normals, bilinear sampling, inverse projection) live here and run
//! with rayon; they take slices and write into buffers the caller gives them.

use crate::error::{Error, Result};
use crate::grid::CylGrid;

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
                format!("has {} samples, grid {} x {} needs {}", range.len(), grid.n_height, grid.n_theta, grid.len()),
            ));
        }
        if let Some(t) = &texture {
            if t.len() != grid.len() * 3 {
                return Err(Error::invalid(
                    "texture",
                    format!("has {} bytes, grid {} x {} x 3 needs {}", t.len(), grid.n_height, grid.n_theta, grid.len() * 3),
                ));
            }
        }
        Ok(Scan { grid, range, texture })
    }
}
