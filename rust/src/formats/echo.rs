//! Cyberware Echo range files (spec: `shared/spec/echo-format.md`).
//!
//! * [`read_echo`] / [`parse_echo`] read the portable ASCII header (tolerant: CR LF, `DATA=` only
//!   at a line start, first match wins, trimmed values, unknown keys kept) and the old binary
//!   `GSPEC` header (114/122/128-byte layouts), then the big-endian int16 samples.
//! * [`EchoFile::to_scan`] maps the samples onto faceexpr's [`Scan`] convention;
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

use super::text::{ctime_utc, format_float, latin1_decode, latin1_encode, parse_c_int};
use crate::error::{Error, Result};
use crate::grid::{CylGrid, MAX_SAMPLES};
use crate::scan::Scan;
use rayon::prelude::*;
use std::io::Read;
use std::path::Path;

/// Raw sample value of a missing measurement.
pub const VOID: i16 = i16::MIN;
/// The portable header's first line.
pub const TITLE: &str = "Cyberware Digitizer Data";
/// cyfile looks for the header terminator only in the first 4096 bytes.
pub const HEADER_LIMIT: usize = 4096;
/// Largest accepted RSHIFT: 0x7FFF << 16 still fits a signed 32-bit micrometre value.
pub const MAX_RSHIFT: i64 = 16;

/// Keys of the portable header that this reader interprets (all others are kept verbatim).
const KNOWN_KEYS: &[&str] = &[
    "NAME",
    "DATE",
    "SPACE",
    "COLOR",
    "INSIDE_OUT",
    "THETA_RIGHTHAND",
    "NLG",
    "LGINCR",
    "LGMIN",
    "LGMAX",
    "NLT",
    "LTINCR",
    "LTMIN",
    "LTMAX",
    "RMIN",
    "RMAX",
    "RSHIFT",
    "LGSHIFT",
    "SCALE",
    "RPROP",
    "FILLED",
    "SMOOTHED",
    "FACEEXPR_THETA0",
    "FACEEXPR_Y0",
];

/// Coordinate space of the samples (`SPACE=`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Space {
    /// Radius around a vertical axis (the default).
    Cylindrical,
    /// Height field z(x, y); LGINCR is then a length in micrometres.
    Cartesian,
    /// Cartesian with two latitude halves ("nus hands"); semantics undocumented.
    Bilateral,
}

impl Space {
    /// The header spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            Space::Cylindrical => "CYLINDRICAL",
            Space::Cartesian => "CARTESIAN",
            Space::Bilateral => "BILATERAL",
        }
    }

    fn parse(v: &str) -> Option<Space> {
        match v {
            "CYLINDRICAL" => Some(Space::Cylindrical),
            "CARTESIAN" => Some(Space::Cartesian),
            "BILATERAL" => Some(Space::Bilateral),
            _ => None,
        }
    }
}

/// Which header the file had.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HeaderKind {
    /// `name=value` lines ending in `DATA=`.
    Portable,
    /// Raw big-endian `GSPEC` struct of this size (114, 122 or 128 bytes).
    Binary(u32),
}

/// Fields that only the old binary header has (kept for information; the writer emits the
/// portable header, where `time` becomes `DATE` and the flags become keys).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct BinaryFields {
    pub time: i64,
    pub camera: i16,
    pub setup: i16,
    pub saved: u8,
    pub valid: u8,
    pub flags: i64,
    pub ltsize: i64,
    pub lgsize: i64,
    pub smoothed_count: i16,
}

/// Everything an Echo header says. Flag keys keep their value text (`COLOR=SGI`), so a written
/// file reproduces the source header.
#[derive(Clone, Debug, PartialEq)]
pub struct EchoHeader {
    pub kind: HeaderKind,
    /// First line of a portable header (normally [`TITLE`]).
    pub title: String,
    pub name: String,
    pub date: Option<String>,
    /// The `SPACE=` text when present (None = absent, cylindrical).
    pub space_text: Option<String>,
    pub space: Space,
    pub color: Option<String>,
    pub inside_out: Option<String>,
    pub theta_righthand: Option<String>,
    pub nlg: i64,
    pub lgincr: i64,
    pub lgmin: i64,
    pub lgmax: i64,
    pub nlt: i64,
    pub ltincr: i64,
    pub ltmin: i64,
    pub ltmax: i64,
    pub rmin: i64,
    pub rmax: i64,
    pub rshift: i64,
    pub lgshift: i64,
    pub scale: f64,
    pub rprop: f64,
    pub filled: Option<String>,
    pub smoothed: Option<String>,
    /// faceexpr extension: grid `theta0` (rad) when it is not the default.
    pub theta0: Option<f64>,
    /// faceexpr extension: grid `y0` (mm) when it is not 0.
    pub y0: Option<f64>,
    /// Unknown `KEY=VALUE` lines, in file order (first occurrence of each key).
    pub extra: Vec<(String, String)>,
    /// Byte offset of the first sample.
    pub data_offset: u64,
    /// Only for binary headers.
    pub binary: Option<BinaryFields>,
}

/// A decoded Echo file: header plus samples in file order (`index = lg * NLT + lt`).
#[derive(Clone, Debug, PartialEq)]
pub struct EchoFile {
    pub header: EchoHeader,
    pub raw: Vec<i16>,
}

impl EchoHeader {
    /// A fresh cylindrical header for an `nlt x nlg` grid (full window, RSHIFT 0).
    pub fn new(nlt: i64, nlg: i64, ltincr: i64, lgincr: i64) -> Self {
        EchoHeader {
            kind: HeaderKind::Portable,
            title: TITLE.into(),
            name: String::new(),
            date: None,
            space_text: Some("CYLINDRICAL".into()),
            space: Space::Cylindrical,
            color: None,
            inside_out: None,
            theta_righthand: None,
            nlg,
            lgincr,
            lgmin: 0,
            lgmax: nlg - 1,
            nlt,
            ltincr,
            ltmin: 0,
            ltmax: nlt - 1,
            rmin: 0,
            rmax: 0,
            rshift: 0,
            lgshift: 0,
            scale: 100.0,
            rprop: 100.0,
            filled: None,
            smoothed: None,
            theta0: None,
            y0: None,
            extra: Vec::new(),
            data_offset: 0,
            binary: None,
        }
    }

    /// Number of samples, checked against [`MAX_SAMPLES`] (and for overflow).
    pub fn n_samples(&self) -> Result<usize> {
        let n = self.nlt.checked_mul(self.nlg);
        match n {
            Some(n) if n > 0 && (n as u128) <= MAX_SAMPLES as u128 => Ok(n as usize),
            _ => Err(Error::format(
                None,
                format!(
                    "NLT x NLG = {} x {} exceeds the limit of {MAX_SAMPLES} samples",
                    self.nlt, self.nlg
                ),
            )),
        }
    }

    /// Check the values every later step relies on. Errors name the key.
    pub fn validate(&self) -> Result<()> {
        for (key, v) in [
            ("NLT", self.nlt),
            ("NLG", self.nlg),
            ("LTINCR", self.ltincr),
            ("LGINCR", self.lgincr),
        ] {
            if v <= 0 {
                return Err(Error::format(None, format!("{key}={v} must be > 0")));
            }
        }
        if !(0..=MAX_RSHIFT).contains(&self.rshift) {
            return Err(Error::format(
                None,
                format!("RSHIFT={} must be in 0..={MAX_RSHIFT}", self.rshift),
            ));
        }
        self.n_samples()?;
        for (key, v) in [("FACEEXPR_THETA0", self.theta0), ("FACEEXPR_Y0", self.y0)] {
            if let Some(v) = v {
                if !v.is_finite() {
                    return Err(Error::format(None, format!("{key}={v} must be finite")));
                }
            }
        }
        Ok(())
    }

    /// Build a header from `KEY=VALUE` pairs (the portable header lines after the title), with
    /// the same rules as the reader: first match wins, values trimmed, unknown keys kept.
    pub fn from_pairs(pairs: &[(String, String)]) -> Result<Self> {
        let mut h = EchoHeader::new(0, 0, 0, 0);
        h.space_text = None;
        let mut seen: Vec<&str> = Vec::new();
        let get = |key: &str| pairs.iter().find(|(k, _)| k == key).map(|(_, v)| v.trim());
        let req = |key: &'static str| -> Result<i64> {
            let v = get(key).ok_or_else(|| Error::format(None, format!("missing mandatory key {key}")))?;
            parse_c_int(v).ok_or_else(|| Error::format(None, format!("{key}={v:?} is not an integer")))
        };
        let opt = |key: &'static str, default: i64| -> Result<i64> {
            match get(key) {
                None => Ok(default),
                Some(v) => parse_c_int(v).ok_or_else(|| Error::format(None, format!("{key}={v:?} is not an integer"))),
            }
        };
        let optf = |key: &'static str| -> Result<Option<f64>> {
            match get(key) {
                None => Ok(None),
                Some(v) => v
                    .parse::<f64>()
                    .map(Some)
                    .map_err(|_| Error::format(None, format!("{key}={v:?} is not a number"))),
            }
        };
        h.nlt = req("NLT")?;
        h.nlg = req("NLG")?;
        h.lgshift = req("LGSHIFT")?;
        h.ltincr = req("LTINCR")?;
        h.lgincr = req("LGINCR")?;
        h.rshift = req("RSHIFT")?;
        h.ltmin = opt("LTMIN", 0)?;
        h.ltmax = opt("LTMAX", h.nlt - 1)?;
        h.lgmin = opt("LGMIN", 0)?;
        // cyfile leaves LGMAX undefined when absent (and sets lgmin = NLG-1); NLG-1 is meant.
        h.lgmax = opt("LGMAX", h.nlg - 1)?;
        h.rmin = opt("RMIN", 0)?;
        h.rmax = opt("RMAX", 0)?;
        h.scale = optf("SCALE")?.unwrap_or(100.0);
        h.rprop = optf("RPROP")?.unwrap_or(100.0);
        h.theta0 = optf("FACEEXPR_THETA0")?;
        h.y0 = optf("FACEEXPR_Y0")?;
        h.name = get("NAME").unwrap_or("").to_string();
        h.date = get("DATE").map(str::to_string);
        if let Some(v) = get("SPACE") {
            h.space = Space::parse(v).ok_or_else(|| {
                Error::format(
                    None,
                    format!("unknown SPACE={v:?} (expected CYLINDRICAL, CARTESIAN or BILATERAL)"),
                )
            })?;
            h.space_text = Some(v.to_string());
        }
        h.color = get("COLOR").map(str::to_string);
        h.inside_out = get("INSIDE_OUT").map(str::to_string);
        h.theta_righthand = get("THETA_RIGHTHAND").map(str::to_string);
        h.filled = get("FILLED").map(str::to_string);
        h.smoothed = get("SMOOTHED").map(str::to_string);
        for (k, v) in pairs {
            if KNOWN_KEYS.contains(&k.as_str()) || seen.contains(&k.as_str()) {
                continue;
            }
            seen.push(k.as_str());
            h.extra.push((k.clone(), v.trim().to_string()));
        }
        h.validate()?;
        Ok(h)
    }

    /// The portable header as ordered `KEY=VALUE` pairs (spec 3.3 order, then the faceexpr
    /// extension keys, then unknown keys). `DATE` is omitted when unknown.
    pub fn to_pairs(&self) -> Vec<(String, String)> {
        let mut p: Vec<(String, String)> = Vec::new();
        let mut put = |k: &str, v: String| p.push((k.to_string(), v));
        put("NAME", self.name.clone());
        if let Some(d) = &self.date {
            put("DATE", d.clone());
        }
        put(
            "SPACE",
            self.space_text
                .clone()
                .unwrap_or_else(|| self.space.as_str().to_string()),
        );
        for (k, v) in [
            ("COLOR", &self.color),
            ("INSIDE_OUT", &self.inside_out),
            ("THETA_RIGHTHAND", &self.theta_righthand),
        ] {
            if let Some(v) = v {
                put(k, v.clone());
            }
        }
        put("NLG", self.nlg.to_string());
        put("LGINCR", self.lgincr.to_string());
        put("LGMIN", self.lgmin.to_string());
        put("LGMAX", self.lgmax.to_string());
        put("NLT", self.nlt.to_string());
        put("LTINCR", self.ltincr.to_string());
        put("LTMIN", self.ltmin.to_string());
        put("LTMAX", self.ltmax.to_string());
        put("RMIN", self.rmin.to_string());
        put("RMAX", self.rmax.to_string());
        put("RSHIFT", self.rshift.to_string());
        put("LGSHIFT", self.lgshift.to_string());
        put("SCALE", format_float(self.scale));
        put("RPROP", format_float(self.rprop));
        for (k, v) in [("FILLED", &self.filled), ("SMOOTHED", &self.smoothed)] {
            if let Some(v) = v {
                put(k, v.clone());
            }
        }
        if let Some(t) = self.theta0 {
            put("FACEEXPR_THETA0", format!("{t:?}"));
        }
        if let Some(y) = self.y0 {
            put("FACEEXPR_Y0", format!("{y:?}"));
        }
        p.extend(self.extra.iter().cloned());
        p
    }

    /// True when `THETA_RIGHTHAND` is present.
    pub fn righthand(&self) -> bool {
        self.theta_righthand.is_some()
    }

    /// The faceexpr grid of this header (see the module docs for the mapping).
    pub fn grid(&self) -> Result<CylGrid> {
        self.validate()?;
        let dtheta = self.lgincr as f64 * 1e-6;
        let default_theta0 = if self.righthand() {
            -((self.nlg - 1) as f64) * dtheta
        } else {
            0.0
        };
        CylGrid::new(
            self.nlg as usize,
            self.nlt as usize,
            dtheta,
            self.ltincr as f64 * 1e-3,
            self.theta0.unwrap_or(default_theta0),
            self.y0.unwrap_or(0.0),
        )
    }

    /// A header for writing `range` on `grid`: starts from `base` (e.g. the header the scan was
    /// read with) and changes only what the grid or the data force: NLG/NLT from the grid,
    /// LGINCR/LTINCR when the grid step differs, RSHIFT when the radii do not fit 15 bits,
    /// windows reset to the full grid when they fall outside it, the theta0/y0 extension keys.
    pub fn fit(base: Option<&EchoHeader>, grid: &CylGrid, range: &[f32]) -> Result<EchoHeader> {
        grid.validate()?;
        if range.len() != grid.len() {
            return Err(Error::invalid(
                "range",
                format!("has {} samples, grid needs {}", range.len(), grid.len()),
            ));
        }
        let nlg = grid.n_theta as i64;
        let nlt = grid.n_height as i64;
        let mut h = match base {
            Some(b) => b.clone(),
            None => {
                let mut h = EchoHeader::new(nlt, nlg, 0, 0);
                h.rshift = -1; // chosen below
                h
            }
        };
        h.kind = HeaderKind::Portable;
        h.binary = None;
        h.title = TITLE.into();
        if h.nlg != nlg || h.lgmin < 0 || h.lgmax >= nlg || h.lgmin > h.lgmax {
            h.lgmin = 0;
            h.lgmax = nlg - 1;
        }
        if h.nlt != nlt || h.ltmin < 0 || h.ltmax >= nlt || h.ltmin > h.ltmax {
            h.ltmin = 0;
            h.ltmax = nlt - 1;
        }
        h.nlg = nlg;
        h.nlt = nlt;
        if h.lgincr as f64 * 1e-6 != grid.dtheta {
            h.lgincr = (grid.dtheta * 1e6).round() as i64;
        }
        if h.ltincr as f64 * 1e-3 != grid.dy {
            h.ltincr = (grid.dy * 1e3).round() as i64;
        }
        for (key, v) in [("dtheta", h.lgincr), ("dy", h.ltincr)] {
            if v <= 0 || v > i32::MAX as i64 {
                return Err(Error::invalid(
                    if key == "dtheta" { "dtheta" } else { "dy" },
                    format!("step gives an Echo increment of {v}, outside 1..2^31"),
                ));
            }
        }
        // radii must fit 15 bits after the shift; keep the base RSHIFT when they do
        let max_um = range
            .iter()
            .filter(|r| r.is_finite())
            .fold(0.0f64, |m, &r| m.max((r as f64 * 1000.0).abs()));
        let mut needed = 0i64;
        while needed < MAX_RSHIFT && (max_um / (1u64 << needed) as f64).round() > 32767.0 {
            needed += 1;
        }
        if h.rshift < needed {
            if h.rshift >= 0 && base.is_some() {
                h.rmax = 0x7FFF << needed;
            }
            h.rshift = needed;
        }
        if base.is_none() {
            h.rmax = 0x7FFF << h.rshift;
        }
        let dtheta = h.lgincr as f64 * 1e-6;
        let default_theta0 = if h.righthand() {
            -((nlg - 1) as f64) * dtheta
        } else {
            0.0
        };
        h.theta0 = if grid.theta0 != default_theta0 {
            Some(grid.theta0)
        } else {
            None
        };
        h.y0 = if grid.y0 != 0.0 { Some(grid.y0) } else { None };
        if h.date.is_none() {
            let now = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_secs() as i64)
                .unwrap_or(0);
            h.date = Some(ctime_utc(now));
        }
        h.validate()?;
        Ok(h)
    }
}

// ---------------------------------------------------------------------------------------------
// reading

/// Read an Echo file (portable or old binary header). Errors carry the path.
pub fn read_echo(path: impl AsRef<Path>) -> Result<EchoFile> {
    let path = path.as_ref();
    read_echo_inner(path).map_err(|e| e.with_path(path))
}

fn read_echo_inner(path: &Path) -> Result<EchoFile> {
    let (header, data) = read_header_and_data(path)?;
    Ok(EchoFile {
        raw: decode_samples(&data),
        header,
    })
}

/// The parsed header and exactly the `2 * NLT * NLG` sample bytes.
fn read_header_and_data(path: &Path) -> Result<(EchoHeader, Vec<u8>)> {
    let mut f = std::fs::File::open(path)?;
    let file_len = f.metadata()?.len();
    // read the header part first, so a hostile header is rejected before reading the rest
    let mut head = Vec::with_capacity(HEADER_LIMIT);
    (&mut f).take(HEADER_LIMIT as u64).read_to_end(&mut head)?;
    let header = parse_header(&head, file_len)?;
    let n = header.n_samples()?;
    let need = header.data_offset + 2 * n as u64;
    if file_len < need {
        return Err(short_data(&header, file_len, n));
    }
    let mut data = vec![0u8; 2 * n];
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

/// Parse a whole Echo file held in memory.
pub fn parse_echo(bytes: &[u8]) -> Result<EchoFile> {
    let head = &bytes[..bytes.len().min(HEADER_LIMIT)];
    let header = parse_header(head, bytes.len() as u64)?;
    let n = header.n_samples()?;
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

fn short_data(h: &EchoHeader, file_len: u64, n: usize) -> Error {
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

/// Field offsets of one binary layout (spec section 4).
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
    let mut range = vec![0f32; n];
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
/// header. Errors carry the path.
pub fn read_echo_scan(path: impl AsRef<Path>) -> Result<(EchoHeader, Scan)> {
    let path = path.as_ref();
    (|| {
        let (header, data) = read_header_and_data(path)?;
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

/// The bytes of an Echo file: portable header (spec 3.3 order, LF), big-endian samples, zero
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

#[cfg(test)]
#[path = "echo_tests.rs"]
mod tests;
