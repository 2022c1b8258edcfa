//! # faceexpr
//!
//! The native core of faceexpr: cylindrical range images ("scans") as a Cyberware-style head
//! scanner produces them, their file formats, meshing and rasterisation, and the Beier-Neely
//! feature-line morph extended to cylinders.
//!
//! The crate is usable without Python: the PyO3 bindings live in one module behind the `python`
//! cargo feature, which only maturin turns on. Native tools depend on the crate with
//! `default-features = false`. The map of the whole project (Python modules, bindings, core) is
//! `docs/architecture.md`; the contracts are in `docs/spec/`.
//!
//! ## Modules, in pipeline order
//! 1. **File formats**
//!    * [`formats`]: Cyberware Echo ([`formats::echo`], portable and binary headers), its SGI
//!      colour file ([`formats::sgi`]), OpenEXR scans ([`formats::exr`]), atomic writes.
//! 2. **The scan model**
//!    * [`grid`]: [`CylGrid`], (col, row) <-> (theta, height), periodicity, metric pixel scale.
//!    * [`scan`]: [`Scan`]; points, normals, bilinear sampling and inverse projection, in parallel.
//! 3. **Geometry**
//!    * [`mesh`]: scan -> triangle mesh (voids skipped, seam stitched, uv).
//!    * [`mesh_to_scan`]: triangle mesh -> scan (the outermost surface along each scanner ray);
//!      `raster` is its old name.
//! 4. **The feature-line morph**
//!    * [`morph`]: the cylindrical Beier-Neely field (exact, adaptive, column window) and the
//!      bilinear warp (`docs/spec/morph-2d.md`).
//! 5. **Expression synthesis**
//!    * [`deform`]: synthesis in 3-D: the 3-D feature-line field and the resurfacing of a moved
//!      scan window (`docs/spec/feature-lines-3d.md`).
//!    * [`rbf`]: compactly supported (Wendland C2) radial-basis fields (2-D pixel boxes and 3-D
//!      points) for the corrections.
//!    * [`synth`]: the per-pixel pass of the paper's 2-D synthesis: falloff, correction, warps,
//!      composition.
//! 6. **Rendering**
//!    * [`render`]: offscreen z-buffer rasteriser with Lambert shading, bit-identical for any
//!      thread count.
//!
//! Shared: [`simd`] chooses the SIMD path of every dispatched kernel once per call
//! (`FACEEXPR_SIMD`); `texture` holds the one bilinear texture sampler (edge rule a parameter) of
//! [`mesh_to_scan`] and [`render`]; [`error`] holds the typed [`Error`] every fallible function returns (mapped to Python
//! exceptions in `rust/src/python/errors.rs`).
//!
//! ## Conventions (the one place they are fixed)
//! * A scan is an `H x W` range image stored row-major; row 0 is the **top**.
//! * Column `j` is at angle `theta = theta0 + j * dtheta` (rad); row `i` is at height
//!   `y = y0 + (H - 1 - i) * dy` (mm).
//! * A sample of radius `r` (mm) is the point `x = r sin(theta)`, `y = height`,
//!   `z = -r cos(theta)` (Cyberware / VTK axes, y up). Negative radii are kept and mirror through
//!   the axis. Missing samples ("voids") are NaN.
//! * Textures are `H x W x 3` `u8` on the same grid.

// Modules in pipeline order (see the crate docs above).

// 1. file formats
pub mod formats;

// 2. the scan model
pub mod grid;
pub mod scan;

// 3. geometry: scan -> mesh, mesh -> scan
pub mod mesh;
pub mod mesh_to_scan;

// 4. the feature-line morph
pub mod morph;

// 5. expression synthesis: 3-D (the default) and the paper's 2-D pass
pub mod deform;
pub mod rbf;
pub mod synth;

// 6. rendering
pub mod render;

// shared: the one texture sampler (mesh -> scan and mesh -> image)
mod texture;

// shared: typed errors, the run-time SIMD choice
pub mod error;
pub mod simd;

pub use error::{Error, Result};
pub use grid::CylGrid;
/// The old name of [`mesh_to_scan`] (easy to confuse with [`render`], mesh -> image); kept for one
/// release.
pub use mesh_to_scan as raster;
pub use scan::Scan;

#[cfg(feature = "python")]
mod python;

/// The Python extension's allocator: mimalloc keeps freed pages for reuse, where the system
/// allocator maps each large per-call buffer (rasteriser hits, projections, kernels) afresh and
/// faults it in again, which an animation's frames paid for. Only with the `python` feature: a
/// native program embedding the crate chooses its own global allocator.
#[cfg(feature = "python")]
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;
