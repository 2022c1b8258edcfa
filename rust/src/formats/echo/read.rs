//! Reading Echo files (docs/spec/echo-format.md): header type detection (section 2), the portable ASCII header and
//! the old binary `GSPEC` layouts (section 4), and the sample block (section 5).

use super::{BinaryFields, EchoFile, EchoHeader, HeaderKind, Space, HEADER_LIMIT};
use crate::error::{Error, Result};
use crate::formats::limits::{zeroed, Limits};
use crate::formats::text::{ctime_utc, latin1_decode};
use std::io::Read;
use std::path::Path;

// ---------------------------------------------------------------------------------------------
// reading

/// Read an Echo file (portable or old binary header) within the default [`Limits`]. Errors
/// carry the path.
pub fn read_echo(path: impl AsRef<Path>) -> Result<EchoFile> {
    read_echo_with(path, &Limits::default())
}

/// Read an Echo file with at most `limits.max_samples` samples (NLT x NLG). Errors carry the path.
pub fn read_echo_with(path: impl AsRef<Path>, limits: &Limits) -> Result<EchoFile> {
    let path = path.as_ref();
    read_echo_inner(path, limits).map_err(|e| e.with_path(path))
}

fn read_echo_inner(path: &Path, limits: &Limits) -> Result<EchoFile> {
    let (header, data) = read_header_and_data(path, limits)?;
    Ok(EchoFile {
        raw: decode_samples(&data),
        header,
    })
}

/// The budget check of a parsed header (NLT x NLG against `limits`).
fn check_limits(header: &EchoHeader, limits: &Limits) -> Result<usize> {
    let n = header.n_samples()?;
    limits.check("Echo grid NLG x NLT", None, header.nlg as u64, header.nlt as u64)?;
    Ok(n)
}

/// The parsed header and exactly the `2 * NLT * NLG` sample bytes.
pub(super) fn read_header_and_data(path: &Path, limits: &Limits) -> Result<(EchoHeader, Vec<u8>)> {
    let mut f = std::fs::File::open(path)?;
    let file_len = f.metadata()?.len();
    // read the header part first, so a hostile header is rejected before reading the rest
    let mut head = Vec::with_capacity(HEADER_LIMIT);
    (&mut f).take(HEADER_LIMIT as u64).read_to_end(&mut head)?;
    let header = parse_header(&head, file_len)?;
    let n = check_limits(&header, limits)?;
    let need = header.data_offset + 2 * n as u64;
    if file_len < need {
        return Err(short_data(&header, file_len, n));
    }
    let mut data = zeroed::<u8>("Echo samples", 2 * n)?;
    let have = head.len() as u64;
    let off = header.data_offset;
    if off < have {
        let from_head = ((have - off) as usize).min(data.len());
        data[..from_head].copy_from_slice(&head[off as usize..off as usize + from_head]);
        f.read_exact(&mut data[from_head..])?;
    } else {
        use std::io::{Seek, SeekFrom};
        f.seek(SeekFrom::Start(off))?;
        f.read_exact(&mut data)?;
    }
    Ok((header, data))
}

/// Parse a whole Echo file held in memory, within the default [`Limits`].
pub fn parse_echo(bytes: &[u8]) -> Result<EchoFile> {
    parse_echo_with(bytes, &Limits::default())
}

/// Parse a whole Echo file held in memory with at most `limits.max_samples` samples.
pub fn parse_echo_with(bytes: &[u8], limits: &Limits) -> Result<EchoFile> {
    let head = &bytes[..bytes.len().min(HEADER_LIMIT)];
    let header = parse_header(head, bytes.len() as u64)?;
    let n = check_limits(&header, limits)?;
    let off = header.data_offset as usize;
    let data = off
        .checked_add(2 * n)
        .and_then(|end| bytes.get(off..end))
        .ok_or_else(|| short_data(&header, bytes.len() as u64, n))?;
    Ok(EchoFile {
        raw: decode_samples(data),
        header,
    })
}

pub(super) fn short_data(h: &EchoHeader, file_len: u64, n: usize) -> Error {
    Error::format(
        Some(file_len),
        format!(
            "data ends early: NLT x NLG = {} x {} needs {} bytes from offset {} (up to byte {}), the file has {file_len}",
            h.nlt,
            h.nlg,
            2 * n,
            h.data_offset,
            h.data_offset + 2 * n as u64
        ),
    )
}

fn decode_samples(data: &[u8]) -> Vec<i16> {
    // a plain byte-swap loop: the compiler vectorises it, faster than splitting it over threads
    data.chunks_exact(2).map(|b| i16::from_be_bytes([b[0], b[1]])).collect()
}

/// Detect and parse the header from the first bytes of a file (`head`, up to 4 KB) of total
/// length `file_len`.
pub fn parse_header(head: &[u8], file_len: u64) -> Result<EchoHeader> {
    if head.len() < 8 {
        return Err(Error::format(
            Some(head.len() as u64),
            format!(
                "truncated: {} bytes is too short for an Echo header (need at least 8)",
                head.len()
            ),
        ));
    }
    let off = i32::from_be_bytes([head[4], head[5], head[6], head[7]]);
    match off {
        114 | 122 | 128 => parse_binary(head, off as u32),
        _ if head[4] == b'r' => parse_portable(head, file_len),
        _ => Err(Error::format(
            Some(4),
            format!("not an Echo file: bytes 4..8 are {:02x?}, neither a binary header offset (114/122/128) nor the portable title", &head[4..8]),
        )),
    }
}

/// Offset just after the `DATA=` terminator line, which must start a line and end (LF) within
/// `head`. Trailing spaces / CR before the LF are tolerated.
fn find_terminator(head: &[u8]) -> Option<(usize, usize)> {
    let mut start = 0usize;
    while start < head.len() {
        let end = head[start..].iter().position(|&b| b == b'\n').map(|p| start + p);
        let line = &head[start..end.unwrap_or(head.len())];
        if let Some(rest) = line.strip_prefix(b"DATA=") {
            if let Some(e) = end {
                if rest.iter().all(|b| b.is_ascii_whitespace()) {
                    return Some((start, e + 1));
                }
            }
        }
        match end {
            Some(e) => start = e + 1,
            None => break,
        }
    }
    None
}

fn parse_portable(head: &[u8], file_len: u64) -> Result<EchoHeader> {
    let (term_start, data_offset) = find_terminator(head).ok_or_else(|| {
        Error::format(
            Some(head.len() as u64),
            format!(
                "no DATA= line within the first {} bytes (file has {file_len} bytes)",
                head.len()
            ),
        )
    })?;
    let text = latin1_decode(&head[..term_start]);
    let mut lines = text.split('\n');
    let title = lines.next().unwrap_or("").trim_end().to_string();
    let mut pairs = Vec::new();
    for line in lines {
        let line = line.trim_end_matches('\r');
        if let Some((k, v)) = line.split_once('=') {
            let k = k.trim();
            if !k.is_empty() {
                pairs.push((k.to_string(), v.trim().to_string()));
            }
        }
    }
    let mut h = EchoHeader::from_pairs(&pairs)?;
    h.title = title;
    h.data_offset = data_offset as u64;
    Ok(h)
}

/// Field offsets of one binary layout (docs/spec/echo-format.md section 4).
struct Layout {
    flags: usize,
    ltincr: usize,
    filled: usize,
    ltmin: usize,
    scale: usize,
    rprop: Option<usize>,
}

fn parse_binary(head: &[u8], size: u32) -> Result<EchoHeader> {
    let size_us = size as usize;
    if head.len() < size_us {
        return Err(Error::format(
            Some(head.len() as u64),
            format!(
                "truncated: the binary header needs {size} bytes, the file has {}",
                head.len()
            ),
        ));
    }
    let lay = match size {
        128 => Layout {
            flags: 68,
            ltincr: 72,
            filled: 88,
            ltmin: 92,
            scale: 112,
            rprop: Some(120),
        },
        122 => Layout {
            flags: 66,
            ltincr: 70,
            filled: 86,
            ltmin: 90,
            scale: 106,
            rprop: Some(114),
        },
        _ => Layout {
            flags: 66,
            ltincr: 70,
            filled: 86,
            ltmin: 90,
            scale: 106,
            rprop: None,
        },
    };
    // all reads are inside head[..size], checked above
    let i16_at = |o: usize| i16::from_be_bytes([head[o], head[o + 1]]);
    let i32_at = |o: usize| i32::from_be_bytes([head[o], head[o + 1], head[o + 2], head[o + 3]]) as i64;
    let f64_at = |o: usize| {
        let mut b = [0u8; 8];
        b.copy_from_slice(&head[o..o + 8]);
        f64::from_be_bytes(b)
    };
    let name_bytes = &head[8..48];
    let name_len = name_bytes.iter().position(|&b| b == 0).unwrap_or(40);
    let flags = i32_at(lay.flags);
    let bin = BinaryFields {
        time: i32_at(48),
        camera: i16_at(52),
        setup: i16_at(54),
        saved: head[56],
        valid: head[57],
        flags,
        ltsize: i32_at(lay.ltincr + 8),
        lgsize: i32_at(lay.ltincr + 12),
        smoothed_count: i16_at(lay.filled + 2),
    };
    let space = if flags & 0x400 != 0 {
        Space::Bilateral
    } else if flags & 0x100 != 0 {
        Space::Cartesian
    } else {
        Space::Cylindrical
    };
    let flag = |bit: i64, v: &str| if flags & bit != 0 { Some(v.to_string()) } else { None };
    let mut h = EchoHeader::new(
        i16_at(58) as i64,
        i16_at(60) as i64,
        i32_at(lay.ltincr),
        i32_at(lay.ltincr + 4),
    );
    h.kind = HeaderKind::Binary(size);
    h.name = latin1_decode(&name_bytes[..name_len]);
    h.date = Some(ctime_utc(bin.time));
    h.space = space;
    h.space_text = Some(space.as_str().to_string());
    h.color = flag(0x800, "SGI");
    h.theta_righthand = flag(0x1000, "TRUE");
    h.inside_out = flag(0x2000, "TRUE");
    h.rshift = i16_at(62) as i64;
    h.lgshift = i16_at(64) as i64;
    h.filled = if head[lay.filled] != 0 { Some("1".into()) } else { None };
    h.smoothed = if bin.smoothed_count != 0 {
        Some("1".into())
    } else {
        None
    };
    h.ltmin = i16_at(lay.ltmin) as i64;
    h.ltmax = i16_at(lay.ltmin + 2) as i64;
    h.lgmin = i16_at(lay.ltmin + 4) as i64;
    h.lgmax = i16_at(lay.ltmin + 6) as i64;
    h.rmin = i32_at(lay.ltmin + 8);
    h.rmax = i32_at(lay.ltmin + 12);
    h.scale = f64_at(lay.scale);
    h.rprop = lay.rprop.map(f64_at).unwrap_or(100.0);
    h.data_offset = size as u64;
    h.binary = Some(bin);
    h.validate().map_err(|e| match e {
        Error::Format { msg, .. } => Error::format(Some(58), format!("binary header: {msg}")),
        other => other,
    })?;
    Ok(h)
}
