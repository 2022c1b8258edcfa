//! File formats of cylindrical scans: Cyberware Echo (with its SGI colour companion) and OpenEXR.

pub mod echo;
pub mod exr;
pub mod sgi;
