//! # faceexpr
//!
//! The native core of faceexpr: cylindrical range images ("scans") as a Cyberware-style head
//! scanner produces them, their file formats, meshing and rasterisation, and the Beier-Neely
//! feature-line morph extended to cylinders.
//!
//! The crate is usable without Python: the PyO3 bindings live in one module behind the `python`
//! cargo feature, which only maturin turns on. Native tools depend on the crate with
//! `default-features = false`.
//!
//! ## Conventions (the one place they are fixed)
//! * A scan is an `H x W` range image stored row-major; row 0 is the **top**.
//! * Column `j` is at angle `theta = theta0 + j * dtheta` (rad); row `i` is at height
//!   `y = y0 + (H - 1 - i) * dy` (mm).
//! * A sample of radius `r` (mm) is the point `x = r sin(theta)`, `y = height`,
//!   `z = -r cos(theta)` (Cyberware / VTK axes, y up). Negative radii are kept and mirror through
//!   the axis. Missing samples ("voids") are NaN.
//! * Textures are `H x W x 3` `u8` on the same grid.

pub mod error;
pub mod formats;
pub mod grid;
pub mod mesh;
pub mod mesh_to_scan;
pub mod morph;
pub mod rbf;
pub mod render;
pub mod scan;
pub mod synth;

pub use error::{Error, Result};
pub use grid::CylGrid;
/// The old name of [`mesh_to_scan`] (easy to confuse with [`render`], mesh -> image); kept for one
/// release.
pub use mesh_to_scan as raster;
pub use scan::Scan;

#[cfg(feature = "python")]
mod python;
