//! Synthesis in 3-D: a feature-line field over 3-D points ([`lines`]) and the resurfacing of a
//! scan whose samples it moved ([`resurface`]). Nothing here depends on where the scanner's axis
//! was: the field lives in the scan's 3-D space, and the moved surface is rasterised back with the
//! scan's own rays. The contract is `docs/spec/feature-lines-3d.md`.

pub mod compose;
pub mod lines;
pub mod resurface;
pub mod support;
pub mod tps;

pub use compose::{compose_displacement, cosine_fade_into, support_window};
pub use lines::{
    displacement_frames_into, displacement_into, nearest_distance_below_into, nearest_distance_into, LinePair3, Params3,
};
pub use resurface::{resurface_into, window_displacement, ResurfaceStats, ScanView, Window};
pub use support::{select_support, Support, SupportQuery};
pub use tps::{tps_eval_into, tps_eval_kernel_frames_into, tps_eval_kernel_into, tps_kernel_into, tps_kernel_len};
