//! OpenEXR scans through the `exr` crate.
//!
//! Layout written by faceexpr (one scanline layer, ZIP compression, lossless):
//! * channel `radius`: float32, `n_height x n_theta`, row 0 = top (EXR's y grows downward, which
//!   is the scan convention), NaN voids kept bit-exact;
//! * optional channels `R`, `G`, `B`: float16 holding the 8-bit texture value / 255 (the
//!   sRGB-encoded byte, not linearised), which reads back to the same byte with `round(v * 255)`;
//! * layer attributes `faceexpr.dtheta`, `faceexpr.dy`, `faceexpr.theta0`, `faceexpr.y0`
//!   (double), `faceexpr.version` (int = 1); the grid size is the data window;
//! * any string metadata as text attributes `faceexpr.meta.<key>`.
//!
//! The reader checks every layer's data window and channel count against a [`Limits`] budget
//! (docs/spec/decoded-size.md) from the headers alone, and refuses deep data, before the exr
//! crate reads or decompresses any pixels: a ZIP or PIZ block can expand a thousandfold, so the
//! file size bounds nothing.

use super::limits::{probe_allocation, Limits, MAX_EXR_CHANNELS};
use crate::error::{Error, Result};
use crate::grid::CylGrid;
use crate::scan::Scan;
use exr::prelude::*;
use std::io::{Read, Seek};
use std::path::Path;

const META_PREFIX: &str = "faceexpr.meta.";
const RADIUS: &str = "radius";

/// Images of at most this many samples (all channels) are decoded and encoded on the calling
/// thread. The exr crate's parallel path builds a new rayon thread pool for every read and
/// write (`ParallelBlockDecompressor::new`), which costs more than decoding a small scan (a
/// 512 x 512 head with texture is 2^20 samples; the pool dominated the fuzzer's EXR runs).
const PARALLEL_MIN_SAMPLES: usize = 1 << 20;

fn exr_err(e: exr::error::Error) -> Error {
    Error::format(None, format!("OpenEXR: {e}"))
}

fn text(s: &str) -> Result<Text> {
    Text::new_or_none(s).ok_or_else(|| {
        Error::invalid(
            "meta",
            format!("{s:?} has characters outside Latin-1 (EXR text attributes)"),
        )
    })
}

/// Encode `scan` (and string metadata) as EXR file bytes.
pub fn encode_exr(scan: &Scan, meta: &[(String, String)]) -> Result<Vec<u8>> {
    let g = scan.grid;
    g.validate()?;
    if scan.range.len() != g.len() {
        return Err(Error::invalid(
            "range",
            format!("has {} samples, grid needs {}", scan.range.len(), g.len()),
        ));
    }
    let size = (g.n_theta, g.n_height);
    let mut channels: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
    channels.push(AnyChannel::new(RADIUS, FlatSamples::F32(scan.range.clone())));
    if let Some(t) = &scan.texture {
        if t.len() != 3 * g.len() {
            return Err(Error::invalid(
                "texture",
                format!("has {} bytes, grid needs {}", t.len(), 3 * g.len()),
            ));
        }
        for (c, name) in ["R", "G", "B"].iter().enumerate() {
            let v: Vec<f16> = t
                .iter()
                .skip(c)
                .step_by(3)
                .map(|&b| f16::from_f32(b as f32 / 255.0))
                .collect();
            channels.push(AnyChannel::new(*name, FlatSamples::F16(v)));
        }
    }
    let mut attrs = LayerAttributes::default();
    for (k, v) in [("dtheta", g.dtheta), ("dy", g.dy), ("theta0", g.theta0), ("y0", g.y0)] {
        attrs
            .other
            .insert(text(&format!("faceexpr.{k}"))?, AttributeValue::F64(v));
    }
    attrs
        .other
        .insert(Text::from("faceexpr.version"), AttributeValue::I32(1));
    for (k, v) in meta {
        attrs
            .other
            .insert(text(&format!("{META_PREFIX}{k}"))?, AttributeValue::Text(text(v)?));
    }
    let layer = Layer::new(size, attrs, Encoding::SMALL_LOSSLESS, AnyChannels::sort(channels));
    let image = Image::from_layer(layer);
    let mut buf = std::io::Cursor::new(Vec::new());
    let writer = image.write();
    let writer = if g.len() * (1 + 3 * scan.texture.is_some() as usize) < PARALLEL_MIN_SAMPLES {
        writer.non_parallel()
    } else {
        writer
    };
    writer.to_buffered(&mut buf).map_err(exr_err)?;
    let mut bytes = buf.into_inner();
    sort_header_attributes(&mut bytes)?;
    Ok(bytes)
}

/// Put the header attributes of a single-part file in name order, in place. The exr crate keeps
/// the custom attributes in a `HashMap` and writes them in its (randomly seeded) iteration
/// order, so the same scan gave different bytes on every write. Reordering keeps the header's
/// length, so the offset table that follows stays valid.
fn sort_header_attributes(bytes: &mut [u8]) -> Result<()> {
    let bad = || Error::format(None, "OpenEXR writer produced an unexpected header");
    let field_end = |b: &[u8], from: usize| -> Result<usize> {
        b[from..].iter().position(|&c| c == 0).map(|n| from + n).ok_or_else(bad)
    };
    let mut attrs: Vec<&[u8]> = Vec::new();
    let mut at = 8; // magic number and version
    while *bytes.get(at).ok_or_else(bad)? != 0 {
        let name_end = field_end(bytes, at)?;
        let type_end = field_end(bytes, name_end + 1)?;
        let size_at = type_end + 1;
        let size = bytes.get(size_at..size_at + 4).ok_or_else(bad)?;
        let size = u32::from_le_bytes(size.try_into().map_err(|_| bad())?) as usize;
        let end = size_at + 4 + size;
        attrs.push(bytes.get(at..end).ok_or_else(bad)?);
        at = end;
    }
    attrs.sort_by_key(|a| a.split(|&c| c == 0).next().map(<[u8]>::to_vec));
    let sorted: Vec<u8> = attrs.concat();
    bytes[8..at].copy_from_slice(&sorted);
    Ok(())
}

/// Read a faceexpr EXR scan within the default [`Limits`]: the scan and its `faceexpr.meta.*`
/// string attributes (prefix removed). Errors carry the path.
pub fn read_exr(path: impl AsRef<Path>) -> Result<(Scan, Vec<(String, String)>)> {
    read_exr_with(path, &Limits::default())
}

/// [`read_exr`] with every layer limited to `limits.max_samples` samples.
pub fn read_exr_with(path: impl AsRef<Path>, limits: &Limits) -> Result<(Scan, Vec<(String, String)>)> {
    let path = path.as_ref();
    read_exr_inner(path, limits).map_err(|e| e.with_path(path))
}

/// The budget over the headers alone: every layer (the crate reads the offset tables of all of
/// them), its channel count, no deep data.
fn check_headers(headers: &[exr::meta::header::Header], limits: &Limits) -> Result<()> {
    if headers.is_empty() {
        return Err(Error::format(None, "OpenEXR file has no layer"));
    }
    for (i, h) in headers.iter().enumerate() {
        let (w, hh) = (h.layer_size.0, h.layer_size.1);
        if w == 0 || hh == 0 {
            return Err(Error::format(
                None,
                format!("OpenEXR layer {i} has an empty data window {w} x {hh}"),
            ));
        }
        limits.check(&format!("OpenEXR layer {i} data window"), None, w as u64, hh as u64)?;
        let nc = h.channels.list.len();
        if nc == 0 || nc > MAX_EXR_CHANNELS {
            return Err(Error::format(
                None,
                format!("OpenEXR layer {i} has {nc} channels (1..={MAX_EXR_CHANNELS} supported)"),
            ));
        }
        if h.deep {
            return Err(Error::format(
                None,
                format!("OpenEXR layer {i} holds deep data (not supported)"),
            ));
        }
    }
    Ok(())
}

/// [`read_exr_with`] on the bytes of a file (`what` is not a path: errors carry none).
pub fn decode_exr_with(bytes: &[u8], limits: &Limits) -> Result<(Scan, Vec<(String, String)>)> {
    decode_exr(|| Ok(std::io::Cursor::new(bytes)), limits)
}

/// What the exr crate allocates for the pixels (every channel of every layer, all within the
/// budget by now), plus our float32 radius and RGB texture copies of the first layer: the peak
/// of a read.
fn decoded_bytes(headers: &[exr::meta::header::Header]) -> usize {
    let pixels: usize = headers
        .iter()
        .map(|h| {
            let per_pixel: usize = h.channels.list.iter().map(|c| c.sample_type.bytes_per_sample()).sum();
            h.layer_size.area() * per_pixel
        })
        .sum();
    pixels + headers[0].layer_size.area() * (4 + 3)
}

fn read_exr_inner(path: &Path, limits: &Limits) -> Result<(Scan, Vec<(String, String)>)> {
    // a missing file is an OSError (FileNotFoundError), not a format error
    std::fs::File::open(path)?;
    decode_exr(|| Ok(std::io::BufReader::new(std::fs::File::open(path)?)), limits)
}

/// Decode from a source opened twice: once for the headers, which are checked against the
/// budget before the exr crate reads or allocates any pixels, once for the image.
fn decode_exr<R: Read + Seek>(open: impl Fn() -> Result<R>, limits: &Limits) -> Result<(Scan, Vec<(String, String)>)> {
    let meta = exr::meta::MetaData::read_from_buffered(open()?, false).map_err(exr_err)?;
    check_headers(&meta.headers, limits)?;
    let header = &meta.headers[0];
    let (w, h) = (header.layer_size.0, header.layer_size.1);
    let samples = w * h * header.channels.list.len();
    probe_allocation("OpenEXR image", decoded_bytes(&meta.headers))?;
    let source = open()?;
    // the exr crate should not panic on hostile files; if it ever does, report a format error
    let image = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let reader = read()
            .no_deep_data()
            .largest_resolution_level()
            .all_channels()
            .first_valid_layer()
            .all_attributes();
        let reader = if samples < PARALLEL_MIN_SAMPLES {
            reader.non_parallel()
        } else {
            reader
        };
        reader.from_buffered(source)
    }))
    .map_err(|_| Error::format(None, "OpenEXR decoder failed on this file (internal panic caught)"))?
    .map_err(exr_err)?;
    let layer = &image.layer_data;
    let attrs = &layer.attributes.other;
    let getf = |k: &str| -> Result<f64> {
        match attrs.get(&Text::from(format!("faceexpr.{k}").as_str())) {
            Some(AttributeValue::F64(v)) => Ok(*v),
            Some(AttributeValue::F32(v)) => Ok(*v as f64),
            Some(_) => Err(Error::format(None, format!("attribute faceexpr.{k} is not a number"))),
            None => Err(Error::format(
                None,
                format!("missing attribute faceexpr.{k} (not a faceexpr scan?)"),
            )),
        }
    };
    let grid = CylGrid::new(w, h, getf("dtheta")?, getf("dy")?, getf("theta0")?, getf("y0")?)
        .map_err(|e| Error::format(None, format!("bad grid attributes: {e}")))?;
    let find = |name: &str| layer.channel_data.list.iter().find(|c| c.name == *name);
    let rc = find(RADIUS).ok_or_else(|| Error::format(None, format!("no `{RADIUS}` channel")))?;
    for ch in &layer.channel_data.list {
        if ch.sample_data.len() != grid.len() {
            return Err(Error::format(
                None,
                format!("channel `{}` has {} samples, the {w} x {h} data window needs {} (subsampled channels are not supported)", ch.name, ch.sample_data.len(), grid.len()),
            ));
        }
    }
    let range: Vec<f32> = match &rc.sample_data {
        FlatSamples::F32(v) => v.clone(),
        other => other.values_as_f32().collect(),
    };
    let texture = match (find("R"), find("G"), find("B")) {
        (Some(r), Some(g), Some(b)) => {
            let mut t = vec![0u8; 3 * grid.len()];
            for (c, ch) in [r, g, b].iter().enumerate() {
                for (i, v) in ch.sample_data.values_as_f32().enumerate().take(grid.len()) {
                    t[3 * i + c] = (v * 255.0).round().clamp(0.0, 255.0) as u8;
                }
            }
            Some(t)
        }
        _ => None,
    };
    let mut meta_out: Vec<(String, String)> = attrs
        .iter()
        .filter_map(|(k, v)| {
            let k = super::text::latin1_decode(k.as_slice());
            let key = k.strip_prefix(META_PREFIX)?.to_string();
            match v {
                AttributeValue::Text(t) => Some((key, super::text::latin1_decode(t.as_slice()))),
                _ => None,
            }
        })
        .collect();
    meta_out.sort();
    Ok((Scan::new(grid, range, texture)?, meta_out))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_scan_encodes_to_the_same_bytes() {
        let grid = CylGrid::new(5, 4, 0.01, 0.8, -0.5, 3.25).unwrap();
        let scan = Scan::new(grid, vec![90.0; 20], Some(vec![7; 60])).unwrap();
        let meta = vec![("a".to_string(), "1".to_string()), ("b".to_string(), "2".to_string())];
        let first = encode_exr(&scan, &meta).unwrap();
        // the attribute HashMap of every encode is seeded anew: 8 encodes would differ in order
        for _ in 0..8 {
            assert_eq!(encode_exr(&scan, &meta).unwrap(), first);
        }
        let dir = std::env::temp_dir().join(format!("faceexpr-exr-det-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("t.exr");
        std::fs::write(&p, &first).unwrap();
        let (back, m) = read_exr(&p).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!((back.grid, m), (grid, meta));
    }

    #[test]
    fn round_trip_is_bit_exact() {
        let grid = CylGrid::new(17, 9, 0.01, 0.8, -0.5, 3.25).unwrap();
        let mut range: Vec<f32> = (0..grid.len()).map(|i| (i as f32).sin() * 100.0 + 0.1234567).collect();
        range[5] = f32::NAN;
        range[6] = -3.5;
        let tex: Vec<u8> = (0..grid.len() * 3).map(|i| (i * 37 % 256) as u8).collect();
        let scan = Scan::new(grid, range.clone(), Some(tex.clone())).unwrap();
        let meta = vec![
            ("format".to_string(), "echo".to_string()),
            ("header.NAME".to_string(), "Unnamed".to_string()),
        ];
        let bytes = encode_exr(&scan, &meta).unwrap();
        let dir = std::env::temp_dir().join(format!("faceexpr-exr-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("t.exr");
        std::fs::write(&p, &bytes).unwrap();
        let (back, m) = read_exr(&p).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(back.grid, grid);
        let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&back.range), bits(&range));
        assert_eq!(back.texture.as_deref(), Some(&tex[..]));
        assert_eq!(m, meta);
    }
}
