//! SGI / IRIS image files (`.rgb`, `.sgi`, and Cyberware's `<name>.color`): 1 byte per channel,
//! 1-4 channels, verbatim or RLE storage. Every table entry and run is bounds-checked: corrupt
//! or short data is a Format error with the byte offset, never a panic, a hang or a big
//! allocation: the image size from the header is checked against a [`Limits`] budget
//! (docs/spec/decoded-size.md) before the pixels are allocated. The budget matters because RLE
//! scanlines may share their data: a file of a few kilobytes of offset tables can claim
//! 65535 x 65535 x 4 bytes, so the file size alone bounds nothing.
//!
//! Images are returned **top-down** (row 0 = top), interleaved `height x width x channels`; SGI
//! files store scanlines bottom-up, the codec flips them.

use super::limits::{zeroed, Limits};
use crate::error::{Error, Result};
use std::path::Path;

/// SGI magic number (first two bytes, big-endian).
pub const MAGIC: u16 = 474;
const HEADER: usize = 512;

/// A decoded SGI image (top-down, interleaved).
#[derive(Clone, Debug, PartialEq)]
pub struct SgiImage {
    pub width: usize,
    pub height: usize,
    /// 1 (grey), 2 (grey + alpha), 3 (RGB) or 4 (RGBA).
    pub channels: usize,
    pub data: Vec<u8>,
    /// The image name field (header bytes 24..104).
    pub name: String,
}

fn be16(b: &[u8], o: usize) -> u16 {
    u16::from_be_bytes([b[o], b[o + 1]])
}

fn be32(b: &[u8], o: usize) -> u32 {
    u32::from_be_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]])
}

/// Read an SGI file within the default [`Limits`]. Errors carry the path.
pub fn read_sgi(path: impl AsRef<Path>) -> Result<SgiImage> {
    read_sgi_with(path, &Limits::default())
}

/// Read an SGI file within `limits`. Errors carry the path.
pub fn read_sgi_with(path: impl AsRef<Path>, limits: &Limits) -> Result<SgiImage> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| Error::from(e).with_path(path))?;
    decode_sgi_with(&bytes, limits).map_err(|e| e.with_path(path))
}

/// Decode SGI file bytes within the default [`Limits`].
pub fn decode_sgi(b: &[u8]) -> Result<SgiImage> {
    decode_sgi_with(b, &Limits::default())
}

/// Decode SGI file bytes; the image may have at most `limits.max_samples` pixels.
pub fn decode_sgi_with(b: &[u8], limits: &Limits) -> Result<SgiImage> {
    if b.len() < HEADER {
        return Err(Error::format(
            Some(b.len() as u64),
            format!("truncated SGI header: {} of {HEADER} bytes", b.len()),
        ));
    }
    if be16(b, 0) != MAGIC {
        return Err(Error::format(
            Some(0),
            format!("not an SGI image: magic {} (expected {MAGIC})", be16(b, 0)),
        ));
    }
    let storage = b[2];
    let bpc = b[3];
    let dim = be16(b, 4);
    let (xs, ys, zs) = (be16(b, 6) as usize, be16(b, 8) as usize, be16(b, 10) as usize);
    if bpc != 1 {
        return Err(Error::format(
            Some(3),
            format!("unsupported SGI bytes per channel {bpc} (only 1)"),
        ));
    }
    if storage > 1 {
        return Err(Error::format(
            Some(2),
            format!("unknown SGI storage {storage} (0 verbatim, 1 RLE)"),
        ));
    }
    let colormap = be32(b, 104);
    if colormap != 0 {
        return Err(Error::format(
            Some(104),
            format!("unsupported SGI colormap type {colormap}"),
        ));
    }
    let (w, h, c) = match dim {
        1 => (xs, 1, 1),
        2 => (xs, ys, 1),
        3 => (xs, ys, zs),
        _ => return Err(Error::format(Some(4), format!("bad SGI dimension {dim} (1, 2 or 3)"))),
    };
    if w == 0 || h == 0 || !(1..=4).contains(&c) {
        return Err(Error::format(
            Some(6),
            format!("unsupported SGI size {w} x {h} x {c} (1-4 channels)"),
        ));
    }
    limits.check("SGI image (XSIZE x YSIZE)", Some(6), w as u64, h as u64)?;
    let name_raw = &b[24..104];
    let nl = name_raw.iter().position(|&x| x == 0).unwrap_or(80);
    let name = super::text::latin1_decode(&name_raw[..nl]);
    // size checks that need no pixels come first, so a tiny hostile file cannot make us
    // allocate a huge image (the RLE tables alone bound rows x channels by the file size)
    let tables = HEADER + 8 * h * c;
    if storage == 0 && b.len() < HEADER + w * h * c {
        return Err(Error::format(
            Some(b.len() as u64),
            format!(
                "SGI verbatim data ends early: needs {} bytes, file has {}",
                HEADER + w * h * c,
                b.len()
            ),
        ));
    }
    if storage == 1 && b.len() < tables {
        return Err(Error::format(
            Some(b.len() as u64),
            format!(
                "SGI RLE offset tables end early: need {tables} bytes, file has {}",
                b.len()
            ),
        ));
    }
    let mut data = zeroed::<u8>("SGI image", w * h * c)?;
    // `put(ch, y_from_bottom, x, v)` into the top-down interleaved buffer
    let idx = |ch: usize, yb: usize, x: usize| ((h - 1 - yb) * w + x) * c + ch;
    if storage == 0 {
        for ch in 0..c {
            for yb in 0..h {
                let src = HEADER + (ch * h + yb) * w;
                for x in 0..w {
                    data[idx(ch, yb, x)] = b[src + x];
                }
            }
        }
    } else {
        let mut line = zeroed::<u8>("SGI scanline", w)?;
        for ch in 0..c {
            for yb in 0..h {
                let k = ch * h + yb;
                let start = be32(b, HEADER + 4 * k) as usize;
                if start < tables || start >= b.len() {
                    return Err(Error::format(
                        Some((HEADER + 4 * k) as u64),
                        format!("SGI RLE scanline {k} starts at {start}, outside the data (tables end at {tables}, file has {} bytes)", b.len()),
                    ));
                }
                decode_rle_line(b, start, &mut line)?;
                for (x, &v) in line.iter().enumerate() {
                    data[idx(ch, yb, x)] = v;
                }
            }
        }
    }
    Ok(SgiImage {
        width: w,
        height: h,
        channels: c,
        data,
        name,
    })
}

/// Decode one RLE scanline starting at `pos` into `out` (exactly `out.len()` pixels). Stops when
/// the line is full or at the 0 terminator; a run that overflows the line, input that ends
/// early or a line left short is an error at its byte offset.
fn decode_rle_line(b: &[u8], mut pos: usize, out: &mut [u8]) -> Result<()> {
    let mut x = 0usize;
    while x < out.len() {
        let Some(&code) = b.get(pos) else {
            return Err(Error::format(Some(pos as u64), "SGI RLE stream ends inside a scanline"));
        };
        let count = (code & 0x7f) as usize;
        if count == 0 {
            return Err(Error::format(
                Some(pos as u64),
                format!("SGI RLE scanline ends after {x} of {} pixels", out.len()),
            ));
        }
        if x + count > out.len() {
            return Err(Error::format(
                Some(pos as u64),
                format!(
                    "SGI RLE run of {count} overflows the scanline ({x} of {} pixels done)",
                    out.len()
                ),
            ));
        }
        pos += 1;
        if code & 0x80 != 0 {
            let src = b
                .get(pos..pos + count)
                .ok_or_else(|| Error::format(Some(b.len() as u64), "SGI RLE literal run ends early"))?;
            out[x..x + count].copy_from_slice(src);
            pos += count;
        } else {
            let &v = b
                .get(pos)
                .ok_or_else(|| Error::format(Some(pos as u64), "SGI RLE repeat run ends early"))?;
            out[x..x + count].fill(v);
            pos += 1;
        }
        x += count;
    }
    Ok(())
}

/// RLE-encode one scanline (append to `out`, with the 0 terminator).
fn encode_rle_line(line: &[u8], out: &mut Vec<u8>) {
    let mut i = 0;
    while i < line.len() {
        // a repeat of at least 3 starts here?
        let mut run = 1;
        while i + run < line.len() && run < 127 && line[i + run] == line[i] {
            run += 1;
        }
        if run >= 3 {
            out.push(run as u8);
            out.push(line[i]);
            i += run;
            continue;
        }
        // literal until the next repeat of 3 (or 127 bytes)
        let start = i;
        while i < line.len() && i - start < 127 {
            if i + 2 < line.len() && line[i] == line[i + 1] && line[i] == line[i + 2] {
                break;
            }
            i += 1;
        }
        out.push(0x80 | (i - start) as u8);
        out.extend_from_slice(&line[start..i]);
    }
    out.push(0);
}

/// Encode a top-down interleaved image as an RLE SGI file.
pub fn encode_sgi(width: usize, height: usize, channels: usize, data: &[u8], name: &str) -> Result<Vec<u8>> {
    if width == 0 || height == 0 || width > 65535 || height > 65535 {
        return Err(Error::invalid(
            "image",
            format!("size {height} x {width} must be 1..65535 on each side for SGI"),
        ));
    }
    if !(1..=4).contains(&channels) {
        return Err(Error::invalid(
            "image",
            format!("has {channels} channels, SGI supports 1-4"),
        ));
    }
    if data.len() != width * height * channels {
        return Err(Error::invalid(
            "image",
            format!(
                "has {} bytes, {height} x {width} x {channels} needs {}",
                data.len(),
                width * height * channels
            ),
        ));
    }
    let mut out = vec![0u8; HEADER];
    out[0..2].copy_from_slice(&MAGIC.to_be_bytes());
    out[2] = 1;
    out[3] = 1;
    out[4..6].copy_from_slice(&(if channels == 1 { 2u16 } else { 3u16 }).to_be_bytes());
    out[6..8].copy_from_slice(&(width as u16).to_be_bytes());
    out[8..10].copy_from_slice(&(height as u16).to_be_bytes());
    out[10..12].copy_from_slice(&(channels as u16).to_be_bytes());
    out[16..20].copy_from_slice(&255u32.to_be_bytes());
    let nb = name.as_bytes();
    let nl = nb.len().min(79);
    out[24..24 + nl].copy_from_slice(&nb[..nl]);
    let n = height * channels;
    let mut starts = Vec::with_capacity(n);
    let mut lens = Vec::with_capacity(n);
    let mut body = Vec::new();
    let tables = HEADER + 8 * n;
    let mut line = vec![0u8; width];
    for ch in 0..channels {
        for yb in 0..height {
            let row = height - 1 - yb;
            for (x, v) in line.iter_mut().enumerate() {
                *v = data[(row * width + x) * channels + ch];
            }
            let before = body.len();
            encode_rle_line(&line, &mut body);
            let start = tables + before;
            if start > u32::MAX as usize {
                return Err(Error::invalid("image", "too large for SGI RLE offsets"));
            }
            starts.push(start as u32);
            lens.push((body.len() - before) as u32);
        }
    }
    for s in &starts {
        out.extend_from_slice(&s.to_be_bytes());
    }
    for l in &lens {
        out.extend_from_slice(&l.to_be_bytes());
    }
    out.extend_from_slice(&body);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(w: usize, h: usize, c: usize) -> Vec<u8> {
        (0..w * h * c)
            .map(|i| if (i / 7) % 3 == 0 { 9 } else { (i * 31 % 251) as u8 })
            .collect()
    }

    #[test]
    fn rle_round_trip_all_channel_counts() {
        for c in 1..=4 {
            let d = sample(37, 11, c);
            let enc = encode_sgi(37, 11, c, &d, "t").unwrap();
            let img = decode_sgi(&enc).unwrap();
            assert_eq!((img.width, img.height, img.channels), (37, 11, c));
            assert_eq!(img.data, d);
        }
    }

    #[test]
    fn verbatim_is_bottom_up_planar() {
        let (w, h) = (3, 2);
        let mut f = vec![0u8; HEADER];
        f[0..2].copy_from_slice(&MAGIC.to_be_bytes());
        f[3] = 1;
        f[5] = 3;
        f[7] = w as u8;
        f[9] = h as u8;
        f[11] = 3;
        // planes R, G, B; each bottom row first
        for ch in 0..3u8 {
            for yb in 0..h as u8 {
                for x in 0..w as u8 {
                    f.push(ch * 100 + yb * 10 + x);
                }
            }
        }
        let img = decode_sgi(&f).unwrap();
        // top-left pixel is the top row (yb = 1), x = 0
        assert_eq!(&img.data[0..3], &[10, 110, 210]);
        // bottom-right pixel
        let k = (w + 2) * 3; // row 1 (the bottom row), x = 2
        assert_eq!(&img.data[k..k + 3], &[2, 102, 202]);
        assert!(decode_sgi(&f[..f.len() - 1]).is_err());
    }

    #[test]
    fn tiny_file_claiming_a_huge_image_is_refused_before_allocating() {
        let mut f = encode_sgi(1, 1, 3, &[1, 2, 3], "").unwrap();
        f[6..12].copy_from_slice(&[0x40, 0, 0x40, 0, 0, 4]); // 16384 x 16384 x 4
                                                             // the default budget refuses it from the header
        assert!(matches!(decode_sgi(&f), Err(Error::Format { offset: Some(6), .. })));
        // with the budget raised to the hard cap, the missing offset tables still do
        let all = Limits::new(crate::grid::MAX_SAMPLES).unwrap();
        match decode_sgi_with(&f, &all) {
            Err(Error::Format {
                offset: Some(o), msg, ..
            }) => {
                assert_eq!(o, f.len() as u64);
                assert!(msg.contains("tables"), "{msg}");
            }
            other => panic!("{other:?}"),
        }
        f[2] = 0; // verbatim
        assert!(matches!(decode_sgi_with(&f, &all), Err(Error::Format { .. })));
    }

    /// An RLE file whose `h x c` scanlines all point at one shared run-length line of `w`
    /// pixels of value `v`: a few bytes of data per table entry, any claimed size.
    fn shared_line_bomb(w: usize, h: usize, c: usize, v: u8) -> Vec<u8> {
        let mut f = vec![0u8; HEADER];
        f[0..2].copy_from_slice(&MAGIC.to_be_bytes());
        f[2] = 1;
        f[3] = 1;
        f[4..6].copy_from_slice(&3u16.to_be_bytes());
        f[6..8].copy_from_slice(&(w as u16).to_be_bytes());
        f[8..10].copy_from_slice(&(h as u16).to_be_bytes());
        f[10..12].copy_from_slice(&(c as u16).to_be_bytes());
        let n = h * c;
        let start = (HEADER + 8 * n) as u32;
        let mut line = Vec::new();
        let mut left = w;
        while left > 0 {
            let run = left.min(127);
            line.extend_from_slice(&[run as u8, v]);
            left -= run;
        }
        line.push(0);
        for _ in 0..n {
            f.extend_from_slice(&start.to_be_bytes());
        }
        for _ in 0..n {
            f.extend_from_slice(&(line.len() as u32).to_be_bytes());
        }
        f.extend_from_slice(&line);
        f
    }

    #[test]
    fn shared_scanline_bomb_is_refused_by_the_budget_before_allocating() {
        // 2 MiB of tables + 1 KiB of data claiming 65535 x 65535 x 4 = 16 GiB
        let f = shared_line_bomb(65535, 65535, 4, 7);
        assert!(f.len() < 3 << 20);
        let t = std::time::Instant::now();
        match decode_sgi(&f) {
            Err(Error::Format {
                offset: Some(6), msg, ..
            }) => {
                assert!(msg.contains("max_samples") && msg.contains("65535 x 65535"), "{msg}")
            }
            other => panic!("{:?}", other.map(|i| i.data.len())),
        }
        // refused from the header: no time spent decoding
        assert!(t.elapsed().as_millis() < 200, "{:?}", t.elapsed());
    }

    #[test]
    fn shared_scanlines_within_the_budget_decode_and_the_budget_is_a_parameter() {
        // sharing is legal SGI (identical rows may share data): accepted inside the budget
        let f = shared_line_bomb(300, 40, 3, 9);
        let img = decode_sgi(&f).unwrap();
        assert_eq!((img.width, img.height, img.channels), (300, 40, 3));
        assert!(img.data.iter().all(|&x| x == 9));
        let tight = Limits::new(300 * 40 - 1).unwrap();
        assert!(matches!(
            decode_sgi_with(&f, &tight),
            Err(Error::Format { offset: Some(6), .. })
        ));
        assert!(decode_sgi_with(&f, &Limits::new(300 * 40).unwrap()).is_ok());
    }

    #[test]
    fn corrupt_rle_is_an_error_with_offset() {
        let d = sample(20, 4, 3);
        let good = encode_sgi(20, 4, 3, &d, "").unwrap();
        // every truncation is an error, never a panic
        // every truncation that loses pixels is an error, never a panic (the final terminator
        // byte is optional)
        for cut in 0..good.len() - 1 {
            assert!(decode_sgi(&good[..cut]).is_err(), "cut {cut}");
        }
        // offset table entry pointing past the end
        let mut bad = good.clone();
        bad[HEADER..HEADER + 4].copy_from_slice(&u32::MAX.to_be_bytes());
        match decode_sgi(&bad) {
            Err(Error::Format { offset: Some(o), .. }) => assert_eq!(o, HEADER as u64),
            other => panic!("{other:?}"),
        }
        // a run that overflows the scanline
        let mut bad = good.clone();
        let start = be32(&good, HEADER) as usize;
        bad[start] = 0x7f;
        assert!(matches!(decode_sgi(&bad), Err(Error::Format { offset: Some(o), .. }) if o == start as u64));
        // terminator too early
        let mut bad = good;
        bad[start] = 0;
        assert!(matches!(decode_sgi(&bad), Err(Error::Format { .. })));
    }
}
