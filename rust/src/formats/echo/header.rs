//! The Echo header: every field of the portable and the binary header, the `KEY=VALUE` form
//! (tolerant parsing rules, writer order) and fitting a header to a scan grid for writing.

use super::{MAX_RSHIFT, TITLE};
use crate::error::{Error, Result};
use crate::formats::text::{ctime_utc, format_float, parse_c_int};
use crate::grid::{CylGrid, MAX_SAMPLES};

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

    /// The portable header as ordered `KEY=VALUE` pairs (docs/spec/echo-format.md 3.3 order, then the faceexpr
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
