//! Cyberware Echo range files (spec: `docs/spec/echo-format.md`).
//!
//! * [`read_echo`] / [`parse_echo`] read the portable ASCII header (tolerant: CR LF, `DATA=` only
//!   at a line start, first match wins, trimmed values, unknown keys kept) and the old binary
//!   `GSPEC` header (114/122/128-byte layouts), then the big-endian int16 samples.
//! * [`EchoFile::to_scan`] / [`read_echo_scan`] map the samples onto faceexpr's [`crate::Scan`] convention;
//!   [`EchoHeader::fit`] + [`encode_raw`] + [`encode_echo`] go the other way.
//!
//! Mapping to the scan grid (fixed here):
//! `n_theta = NLG`, `n_height = NLT`, `dtheta = LGINCR * 1e-6`, `dy = LTINCR * 1e-3`, `theta0 = 0`,
//! `y0 = 0`; scan row `i` is latitude `lt = NLT - 1 - i` (lt 0 is the bottom), column `j` is
//! longitude `lg = j`; radius in mm = `raw * 2^RSHIFT / 1000` as f32, NaN for VOID (raw 0x8000).
//! With `THETA_RIGHTHAND` (theta -> -theta) the columns are reversed (`lg = NLG - 1 - j`) and
//! `theta0 = -(NLG - 1) * dtheta`, so `dtheta` stays positive and column `j` is at `-lg * dtheta`.
//! A grid whose `theta0` / `y0` differ from these defaults is kept in the faceexpr extension keys
//! `FACEEXPR_THETA0` / `FACEEXPR_Y0` (plain decimal, radians / mm); cyfile ignores unknown keys.
//!
//! Files: `header` (the header model, its key/value form and fitting it to a grid), `read`
//! (header detection and parsing, reading files), `samples` (the sample <-> scan mapping and
//! the writer).

mod header;
mod read;
mod samples;

pub use header::*;
pub use read::*;
pub use samples::*;

/// Raw sample value of a missing measurement.
pub const VOID: i16 = i16::MIN;
/// The portable header's first line.
pub const TITLE: &str = "Cyberware Digitizer Data";
/// cyfile looks for the header terminator only in the first 4096 bytes.
pub const HEADER_LIMIT: usize = 4096;
/// Largest accepted RSHIFT: 0x7FFF << 16 still fits a signed 32-bit micrometre value.
pub const MAX_RSHIFT: i64 = 16;

#[cfg(test)]
mod tests;
