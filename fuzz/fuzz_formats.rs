//! A deterministic mutation fuzzer for the file decoders, on stable Rust (cargo-fuzz and
//! libFuzzer need nightly). Seeds: valid files made by our own encoders plus any real files
//! given on the command line (read in place, e.g. ../shared/data/echo-vectors/*); each
//! iteration mutates one seed (bit flips, byte sets to 0 / 0x7f / 0x80 / 0xff, big-endian
//! header fields overwritten with boundary values, truncation, splices) and decodes it with a
//! small budget. A panic is a crash: the input goes to `fuzz/crashes/` and the run fails.
//! Any `Err` is fine (typed errors are the contract); so is `Ok`.
//!
//! ```text
//! cargo run --release --example fuzz_formats -- --seconds 60 --seed 1 ../shared/data/echo-vectors/*
//! ```
//! Results: benchmarks/RESULTS_fuzz.md.

use faceexpr::formats::echo::{self, parse_echo_with};
use faceexpr::formats::exr::{decode_exr_with, encode_exr};
use faceexpr::formats::limits::Limits;
use faceexpr::formats::sgi::{decode_sgi_with, encode_sgi};
use faceexpr::{CylGrid, Scan};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::time::{Duration, Instant};

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        // xorshift64*: reproducible from --seed
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

#[derive(Clone, Copy, PartialEq, Debug)]
enum Target {
    Sgi,
    Echo,
    Exr,
}

fn seeds() -> Vec<(Target, Vec<u8>)> {
    let mut out = Vec::new();
    for (w, h, c) in [(5, 3, 1), (37, 11, 3), (130, 4, 4), (8, 8, 2)] {
        let d: Vec<u8> = (0..w * h * c)
            .map(|i| if (i / 5) % 3 == 0 { 7 } else { (i * 31) as u8 })
            .collect();
        out.push((Target::Sgi, encode_sgi(w, h, c, &d, "seed").unwrap()));
    }
    let g = CylGrid::new(6, 5, 0.1, 1.0, 0.0, 0.0).unwrap();
    let mut r: Vec<f32> = (0..30).map(|i| 80.0 + i as f32).collect();
    r[3] = f32::NAN;
    out.push((
        Target::Echo,
        echo::encode_scan(&Scan::new(g, r.clone(), None).unwrap(), None)
            .unwrap()
            .1,
    ));
    let tex: Vec<u8> = (0..90).map(|i| i as u8).collect();
    out.push((
        Target::Exr,
        encode_exr(&Scan::new(g, r, Some(tex)).unwrap(), &[("k".into(), "v".into())]).unwrap(),
    ));
    out
}

/// A `size x size` block from the middle of `scan` (its texture too), so that a seed made from
/// a real head stays small enough for many executions per second.
fn crop(scan: &Scan, size: usize) -> Option<Scan> {
    let g = scan.grid;
    let (w, h) = (size.min(g.n_theta), size.min(g.n_height));
    let (x0, y0) = ((g.n_theta - w) / 2, (g.n_height - h) / 2);
    let idx = |i: usize| (y0 + i / w) * g.n_theta + x0 + i % w;
    let range = (0..w * h).map(|i| scan.range[idx(i)]).collect();
    let texture = scan
        .texture
        .as_ref()
        .map(|t| (0..3 * w * h).map(|k| t[3 * idx(k / 3) + k % 3]).collect());
    let grid = CylGrid::new(w, h, g.dtheta, g.dy, g.theta0 + x0 as f64 * g.dtheta, g.y0).ok()?;
    Scan::new(grid, range, texture).ok()
}

/// Seeds made from the real files: every Echo scan, cropped to 48 x 48, re-encoded as Echo
/// (with its own header) and as EXR (with a texture from a real image when one was given);
/// every real image (PPM/PNG/JPEG through the `image` crate) cropped and encoded as SGI with
/// 1, 3 and 4 channels.
fn derived_seeds(real: &[Vec<u8>]) -> Vec<(Target, Vec<u8>)> {
    let mut out = Vec::new();
    let mut rgb: Option<image::RgbImage> = None;
    for b in real {
        if let Ok(img) = image::load_from_memory(b) {
            let img = img.to_rgb8();
            let (w, h) = (img.width().min(48), img.height().min(48));
            let (x0, y0) = ((img.width() - w) / 2, (img.height() - h) / 2);
            let c = image::imageops::crop_imm(&img, x0, y0, w, h).to_image();
            let px = c.as_raw();
            let grey: Vec<u8> = px.chunks(3).map(|p| p[1]).collect();
            let rgba: Vec<u8> = px.chunks(3).flat_map(|p| [p[0], p[1], p[2], 255]).collect();
            for (ch, data) in [(1, &grey), (3, px), (4, &rgba)] {
                if let Ok(e) = encode_sgi(w as usize, h as usize, ch, data, "real") {
                    out.push((Target::Sgi, e));
                }
            }
            rgb = Some(c);
        }
    }
    for b in real {
        let Ok(f) = parse_echo_with(b, &Limits::default()) else {
            continue;
        };
        let Ok(scan) = f.to_scan() else { continue };
        let Some(mut small) = crop(&scan, 48) else { continue };
        if let Ok((_, e)) = echo::encode_scan(&small, Some(&f.header)) {
            out.push((Target::Echo, e));
        }
        if let Some(img) = &rgb {
            let (w, h) = (small.grid.n_theta, small.grid.n_height);
            if img.width() as usize >= w && img.height() as usize >= h {
                let t = (0..w * h)
                    .flat_map(|i| img.get_pixel((i % w) as u32, (i / w) as u32).0)
                    .collect();
                small.texture = Some(t);
            }
        }
        if let Ok(e) = encode_exr(&small, &[("source".into(), "real".into())]) {
            out.push((Target::Exr, e));
        }
    }
    out
}

fn classify(b: &[u8]) -> Target {
    if b.starts_with(&[0x76, 0x2f, 0x31, 0x01]) {
        Target::Exr
    } else if b.starts_with(&[0x01, 0xda]) {
        Target::Sgi
    } else {
        Target::Echo
    }
}

fn mutate(rng: &mut Rng, seed: &[u8], pool: &[(Target, Vec<u8>)]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for _ in 0..1 + rng.below(6) {
        if b.is_empty() {
            b.push(0);
        }
        let i = rng.below(b.len());
        match rng.below(8) {
            0 => b[i] ^= 1 << rng.below(8),
            1 => b[i] = [0, 0x7f, 0x80, 0xff][rng.below(4)],
            2 => b[i] = rng.next() as u8,
            3 => {
                // a big-endian 16- or 32-bit field (SGI sizes, tables; Echo binary header) set
                // to a boundary value
                let v: u32 = [0, 1, 0x7f, 0x80, 0xff, 0x7fff, 0x8000, 0xffff, 0x7fff_ffff, 0xffff_ffff][rng.below(10)];
                let bytes = v.to_be_bytes();
                let n = if rng.below(2) == 0 { 2 } else { 4 };
                for k in 0..n {
                    if i + k < b.len() {
                        b[i + k] = bytes[4 - n + k];
                    }
                }
            }
            4 => b.truncate(i),
            5 => {
                let n = 1 + rng.below(64);
                let x = rng.next() as u8;
                b.splice(i..i, std::iter::repeat_n(x, n));
            }
            6 => {
                let other = &pool[rng.below(pool.len())].1;
                let j = rng.below(other.len());
                let n = rng.below(other.len() - j + 1).min(256);
                b.splice(i..(i + n).min(b.len()), other[j..j + n].iter().copied());
            }
            _ => {
                if i + 2 <= b.len() {
                    b.copy_within(i..i + 1, i + 1);
                }
            }
        }
    }
    b
}

/// The seed pool as a libFuzzer corpus: `DIR/sgi`, `DIR/echo`, `DIR/exr` (for `cargo fuzz run
/// <target> DIR/<target>`; the corpus is built at run time, never kept in the repository).
fn write_corpus(dir: &str, pool: &[(Target, Vec<u8>)]) {
    for (i, (t, b)) in pool.iter().enumerate() {
        let d = std::path::Path::new(dir).join(format!("{t:?}").to_lowercase());
        std::fs::create_dir_all(&d).expect("corpus folder");
        std::fs::write(d.join(format!("seed-{i:03}")), b).expect("corpus file");
    }
    println!("{} seeds written to {dir}/{{sgi,echo,exr}}", pool.len());
}

fn main() {
    let mut args = std::env::args().skip(1);
    let (mut seconds, mut seed, mut files, mut only) = (10u64, 1u64, Vec::new(), None);
    let mut write_seeds: Option<String> = None;
    while let Some(a) = args.next() {
        match a.as_str() {
            "--seconds" => seconds = args.next().and_then(|s| s.parse().ok()).expect("--seconds N"),
            "--seed" => seed = args.next().and_then(|s| s.parse().ok()).expect("--seed N"),
            "--only" => {
                only = match args.next().as_deref() {
                    Some("sgi") => Some(Target::Sgi),
                    Some("echo") => Some(Target::Echo),
                    Some("exr") => Some(Target::Exr),
                    _ => panic!("--only sgi|echo|exr"),
                }
            }
            "--write-seeds" => write_seeds = Some(args.next().expect("--write-seeds DIR")),
            f => files.push(f.to_string()),
        }
    }
    let mut pool = seeds();
    let real: Vec<Vec<u8>> = files.iter().filter_map(|f| std::fs::read(f).ok()).collect();
    pool.extend(derived_seeds(&real));
    for b in real {
        // a real file over 64 KiB (fran_cut) is in the pool as its 48 x 48 crop, same header
        if b.len() <= 1 << 16 && image::load_from_memory(&b).is_err() {
            pool.push((classify(&b), b));
        }
    }
    if let Some(dir) = write_seeds {
        write_corpus(&dir, &pool);
        return;
    }
    // panics are the findings: keep the default hook quiet, report them ourselves
    std::panic::set_hook(Box::new(|_| {}));
    let limits = Limits::new(1 << 20).unwrap();
    let mut rng = Rng(seed.max(1).wrapping_mul(0x9e37_79b9_7f4a_7c15));
    let (mut execs, mut oks, mut crashes, mut slowest) = ([0u64; 3], [0u64; 3], 0u64, (Duration::ZERO, Target::Sgi));
    let start = Instant::now();
    std::fs::create_dir_all("fuzz/crashes").ok();
    while start.elapsed() < Duration::from_secs(seconds) {
        let (t, s) = &pool[rng.below(pool.len())];
        let input = mutate(&mut rng, s, &pool);
        // decode as the seed's format most of the time, as another one sometimes
        let mut target = if rng.below(8) == 0 {
            [Target::Sgi, Target::Echo, Target::Exr][rng.below(3)]
        } else {
            *t
        };
        if let Some(o) = only {
            target = o;
        }
        let t0 = Instant::now();
        let res = catch_unwind(AssertUnwindSafe(|| match target {
            Target::Sgi => decode_sgi_with(&input, &limits).is_ok(),
            Target::Echo => parse_echo_with(&input, &limits).and_then(|f| f.to_scan()).is_ok(),
            Target::Exr => decode_exr_with(&input, &limits).is_ok(),
        }));
        let dt = t0.elapsed();
        if dt > slowest.0 {
            slowest = (dt, target);
        }
        let k = target as usize;
        execs[k] += 1;
        match res {
            Ok(ok) => oks[k] += ok as u64,
            Err(_) => {
                crashes += 1;
                let name = format!("fuzz/crashes/{target:?}-{seed}-{}.bin", execs.iter().sum::<u64>());
                let _ = std::fs::write(&name, &input);
                eprintln!("CRASH (panic) decoding {target:?}: input saved to {name}");
            }
        }
    }
    let total: u64 = execs.iter().sum();
    println!(
        "seconds {:.1} seed {seed} seeds {} execs {total} ({:.0}/s) sgi {} (ok {}) echo {} (ok {}) exr {} (ok {}) crashes {crashes} slowest {:.1} ms ({:?})",
        start.elapsed().as_secs_f64(),
        pool.len(),
        total as f64 / start.elapsed().as_secs_f64(),
        execs[0], oks[0], execs[1], oks[1], execs[2], oks[2],
        slowest.0.as_secs_f64() * 1e3,
        slowest.1
    );
    if crashes > 0 {
        std::process::exit(1);
    }
}
