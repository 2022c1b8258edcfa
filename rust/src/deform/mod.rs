//! Synthesis in 3-D: a feature-line field over 3-D points ([`lines`]) and the resurfacing of a
//! scan whose samples it moved ([`resurface`]). Nothing here depends on where the scanner's axis
//! was: the field lives in the scan's 3-D space, and the moved surface is rasterised back with the
//! scan's own rays. The contract is `docs/spec/feature-lines-3d.md`.

pub mod compose;
pub mod lines;
pub mod resurface;
pub mod support;
pub mod tps;

pub use compose::{compose_displacement, cosine_fade, cosine_fade_into, support_window};
pub use lines::{
    displacement_frames_into, displacement_into, nearest_distance_below_into, nearest_distance_into, LinePair3, Params3,
};
pub use resurface::{
    resurface_into, window_displacement, ResurfaceStats, ScanView, Window, DEEP_GAP_MM, DISOCCLUSION_REACH,
};
pub use support::{select_support, select_support_of_rows, Support, SupportQuery};
pub use tps::{tps_eval_into, tps_eval_kernel_frames_into, tps_eval_kernel_into, tps_kernel_into, tps_kernel_len};

use rayon::prelude::*;

/// Scatter the per-block results of a batched kernel into its frame-major output: each of
/// `blocks` holds, for its points, frame 0's values, then frame 1's, ... (`n_frames` equal runs);
/// `out` is `n_frames` runs of `frame_len` values, each the blocks' runs of that frame in block
/// order. Frames in parallel; nothing to do for frames of no values (no points).
fn scatter_frames<T: Copy + Send + Sync>(blocks: &[Vec<T>], n_frames: usize, frame_len: usize, out: &mut [T]) {
    if frame_len == 0 {
        return;
    }
    out.par_chunks_mut(frame_len).enumerate().for_each(|(f, dst)| {
        let mut at = 0;
        for blk in blocks {
            let len = blk.len() / n_frames;
            dst[at..at + len].copy_from_slice(&blk[f * len..(f + 1) * len]);
            at += len;
        }
    });
}
