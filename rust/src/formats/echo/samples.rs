//! Echo samples <-> faceexpr scans: the (lt, lg) <-> (row, column) mapping, raw <-> mm
//! conversion, and encoding a scan as an Echo file.

use super::read::{read_header_and_data, short_data};
use super::{EchoHeader, HEADER_LIMIT, TITLE, VOID};
use crate::error::{Error, Result};
use crate::formats::limits::Limits;
use crate::formats::text::latin1_encode;
use crate::scan::Scan;
use rayon::prelude::*;
use std::path::Path;

/// A decoded Echo file: header plus samples in file order (`index = lg * NLT + lt`).
#[derive(Clone, Debug, PartialEq)]
pub struct EchoFile {
    pub header: EchoHeader,
    pub raw: Vec<i16>,
}

// ---------------------------------------------------------------------------------------------
// scan mapping

/// 2^s as f64 (exact; no shift that could overflow for a bad `s`).
#[inline]
fn pow2(s: i64) -> f64 {
    2f64.powi(s.clamp(-1074, 1023) as i32)
}

/// Radius in mm of one raw sample (NaN for VOID).
#[inline]
pub fn raw_to_mm(raw: i16, rshift: i64) -> f32 {
    if raw == VOID {
        f32::NAN
    } else {
        (raw as f64 * pow2(rshift) / 1000.0) as f32
    }
}

/// Raw sample of a radius in mm: rounded to the nearest step (a float radius is not an exact
/// micrometre count, so cyfile's truncation would turn 90.616 into 11326), clamped to
/// +-32767, VOID for NaN.
#[inline]
pub fn mm_to_raw(r: f32, rshift: i64) -> i16 {
    if r.is_nan() {
        return VOID;
    }
    let v = (r as f64 * 1000.0 / pow2(rshift)).round();
    v.clamp(-32767.0, 32767.0) as i16
}

impl EchoFile {
    /// The sample at (lt, lg), or None outside the grid.
    pub fn raw_at(&self, lt: usize, lg: usize) -> Option<i16> {
        let nlt = self.header.nlt as usize;
        if lt >= nlt {
            return None;
        }
        self.raw.get(lg.checked_mul(nlt)?.checked_add(lt)?).copied()
    }

    /// Samples rearranged onto the scan grid (row i = lt NLT-1-i, column j = lg j or NLG-1-j),
    /// still raw.
    pub fn raw_scan_order(&self) -> Result<Vec<i16>> {
        let n = self.header.n_samples()?;
        if self.raw.len() != n {
            return Err(Error::invalid(
                "raw",
                format!("has {} samples, header needs {n}", self.raw.len()),
            ));
        }
        let mut out = vec![0i16; n];
        self.transpose_into(&mut out, |r| r);
        Ok(out)
    }

    fn transpose_into<T: Send + Copy>(&self, out: &mut [T], conv: impl Fn(i16) -> T + Sync) {
        let raw = &self.raw;
        transpose_lg_major(&self.header, out, |k| conv(raw[k]));
    }

    /// The scan (no texture): radius in mm, NaN for VOID, on [`EchoHeader::grid`].
    pub fn to_scan(&self) -> Result<Scan> {
        let grid = self.header.grid()?;
        if self.raw.len() != grid.len() {
            return Err(Error::invalid(
                "raw",
                format!("has {} samples, header needs {}", self.raw.len(), grid.len()),
            ));
        }
        let s = self.header.rshift;
        // transpose the 2-byte samples first, then convert in one contiguous (vectorisable) pass
        let ordered = self.raw_scan_order()?;
        let mut range = vec![0f32; grid.len()];
        let p2 = pow2(s);
        range
            .par_chunks_mut(1 << 16)
            .zip(ordered.par_chunks(1 << 16))
            .for_each(|(o, r)| {
                for (o, &r) in o.iter_mut().zip(r) {
                    // same value as raw_to_mm, written branch-free so the loop vectorises
                    let v = ((r as f64 * p2) / 1000.0) as f32;
                    *o = if r == VOID { f32::NAN } else { v };
                }
            });
        Scan::new(grid, range, None)
    }
}

/// Fill the scan-ordered `out` (row i = lt NLT-1-i, column j = lg j, or NLG-1-j with
/// THETA_RIGHTHAND) with `get(lg * NLT + lt)`. The file is lg-major and the scan row-major, so
/// this is a transpose: done in 64 x 64 tiles so both sides stay in cache, with blocks of rows
/// split across threads (each output element is written once by a pure function of its input:
/// the result does not depend on the thread count). `out.len()` must be NLT * NLG and `get`
/// valid for every index below it (the callers check).
fn transpose_lg_major<T: Send>(h: &EchoHeader, out: &mut [T], get: impl Fn(usize) -> T + Sync) {
    const TILE: usize = 64;
    let nlt = h.nlt as usize;
    let nlg = h.nlg as usize;
    let rh = h.righthand();
    out.par_chunks_mut(nlg * TILE).enumerate().for_each(|(bi, block)| {
        let i0 = bi * TILE;
        let rows = block.len() / nlg;
        for j0 in (0..nlg).step_by(TILE) {
            for j in j0..(j0 + TILE).min(nlg) {
                let lg = if rh { nlg - 1 - j } else { j };
                let base = lg * nlt + nlt - 1 - i0;
                for r in 0..rows {
                    block[r * nlg + j] = get(base - r);
                }
            }
        }
    });
}

/// Decode the sample bytes of an Echo file (big-endian int16, lg-major, `2 * NLT * NLG` bytes
/// from the data offset) straight onto the scan grid, without an intermediate raw buffer.
pub fn decode_scan(header: &EchoHeader, data: &[u8]) -> Result<Scan> {
    let grid = header.grid()?;
    let n = grid.len();
    if data.len() < 2 * n {
        return Err(short_data(header, header.data_offset + data.len() as u64, n));
    }
    let p2 = pow2(header.rshift);
    let mut range = crate::formats::limits::zeroed::<f32>("Echo range", n)?;
    transpose_lg_major(header, &mut range, |k| {
        let r = i16::from_be_bytes([data[2 * k], data[2 * k + 1]]);
        // the value of raw_to_mm, written branch-free
        let v = ((r as f64 * p2) / 1000.0) as f32;
        if r == VOID {
            f32::NAN
        } else {
            v
        }
    });
    Scan::new(grid, range, None)
}

/// Read an Echo file straight into a [`Scan`] (the fast path: one pass over the bytes), with its
/// header, within the default [`Limits`]. Errors carry the path.
pub fn read_echo_scan(path: impl AsRef<Path>) -> Result<(EchoHeader, Scan)> {
    read_echo_scan_with(path, &Limits::default())
}

/// [`read_echo_scan`] with at most `limits.max_samples` samples (NLT x NLG).
pub fn read_echo_scan_with(path: impl AsRef<Path>, limits: &Limits) -> Result<(EchoHeader, Scan)> {
    let path = path.as_ref();
    (|| {
        let (header, data) = read_header_and_data(path, limits)?;
        let scan = decode_scan(&header, &data)?;
        Ok((header, scan))
    })()
    .map_err(|e: Error| e.with_path(path))
}

/// Raw samples in file order (lg-major) for a range image on the scan grid of `header`.
pub fn encode_raw(header: &EchoHeader, range: &[f32]) -> Result<Vec<i16>> {
    let n = header.n_samples()?;
    if range.len() != n {
        return Err(Error::invalid(
            "range",
            format!("has {} samples, header NLT x NLG needs {n}", range.len()),
        ));
    }
    let nlt = header.nlt as usize;
    let nlg = header.nlg as usize;
    let rh = header.righthand();
    let s = header.rshift;
    let mut raw = vec![0i16; n];
    raw.par_chunks_mut(nlt).enumerate().for_each(|(lg, col)| {
        let j = if rh { nlg - 1 - lg } else { lg };
        for (lt, v) in col.iter_mut().enumerate() {
            *v = mm_to_raw(range[(nlt - 1 - lt) * nlg + j], s);
        }
    });
    Ok(raw)
}

/// The bytes of an Echo file: portable header (docs/spec/echo-format.md 3.3 order, LF), big-endian samples, zero
/// padding up to 4096 bytes so that old cyfile readers do not hang.
pub fn encode_echo(header: &EchoHeader, raw: &[i16]) -> Result<Vec<u8>> {
    header.validate()?;
    let n = header.n_samples()?;
    if raw.len() != n {
        return Err(Error::invalid(
            "raw",
            format!("has {} samples, header NLT x NLG needs {n}", raw.len()),
        ));
    }
    let mut text = String::from(TITLE);
    text.push('\n');
    for (k, v) in header.to_pairs() {
        if k.is_empty() || k.contains(['=', '\n', '\r']) || v.contains(['\n', '\r']) || k == "DATA" {
            return Err(Error::invalid(
                "header",
                format!("key {k:?} / value {v:?} would break the header lines"),
            ));
        }
        text.push_str(&k);
        text.push('=');
        text.push_str(&v);
        text.push('\n');
    }
    text.push_str("DATA=\n");
    let head =
        latin1_encode(&text).ok_or_else(|| Error::invalid("header", "has characters outside Latin-1".to_string()))?;
    if head.len() > HEADER_LIMIT {
        return Err(Error::invalid(
            "header",
            format!("is {} bytes, old readers need it under {HEADER_LIMIT}", head.len()),
        ));
    }
    let mut out = Vec::with_capacity((head.len() + 2 * n).max(HEADER_LIMIT));
    out.extend_from_slice(&head);
    for v in raw {
        out.extend_from_slice(&v.to_be_bytes());
    }
    if out.len() < HEADER_LIMIT {
        out.resize(HEADER_LIMIT, 0);
    }
    Ok(out)
}

/// Convenience: the header fitted to `scan` (from `base`) and the encoded file bytes.
///
/// ```
/// use faceexpr::formats::echo::{encode_scan, parse_echo};
/// use faceexpr::{CylGrid, Scan};
/// let grid = CylGrid::new(8, 4, std::f64::consts::TAU / 8.0, 1.0, 0.0, 0.0)?;
/// let mut range = vec![100.0f32; 32];
/// range[3] = f32::NAN; // a void
/// let scan = Scan::new(grid, range, None)?;
/// let (header, bytes) = encode_scan(&scan, None)?;
/// assert_eq!((header.nlt, header.nlg, header.rshift), (4, 8, 2));
/// let back = parse_echo(&bytes)?.to_scan()?;
/// assert!(back.range[3].is_nan() && back.range[4] == 100.0);
/// # Ok::<(), faceexpr::Error>(())
/// ```
pub fn encode_scan(scan: &Scan, base: Option<&EchoHeader>) -> Result<(EchoHeader, Vec<u8>)> {
    let h = EchoHeader::fit(base, &scan.grid, &scan.range)?;
    let raw = encode_raw(&h, &scan.range)?;
    let bytes = encode_echo(&h, &raw)?;
    Ok((h, bytes))
}
