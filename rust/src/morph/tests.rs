//! Unit tests of the morph core (the Python tests hold the float64 transcription and the
//! property tests; these check the native API on its own).

use super::*;

fn lines(n: usize, w: f64, h: f64) -> Vec<LinePair> {
    // Deterministic pseudo-random lines (no rand dependency).
    let mut s = 0x2545_f491_4f6c_dd1du64;
    let mut r = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..n)
        .map(|_| {
            let p = [r() * w, r() * h];
            let q = [p[0] + (r() - 0.5) * 0.3 * w, p[1] + (r() - 0.5) * 0.3 * h];
            let mut j = |v: f64| v + (r() - 0.5) * 8.0;
            let src = Segment::new([j(p[0]), j(p[1])], [j(q[0]), j(q[1])]);
            LinePair {
                dst: Segment::new(p, q),
                src,
            }
        })
        .collect()
}

/// The formulas of docs/spec/morph-2d.md section 2, f64, one pixel (no wrap).
fn reference(x: f64, y: f64, pairs: &[LinePair], prm: &MorphParams) -> [f64; 2] {
    let [sx, sy] = prm.pixel_scale;
    let (mut nx, mut ny, mut ws) = (0.0, 0.0, 0.0);
    for pr in pairs {
        let (p, q) = (
            [pr.dst.p[0] * sx, pr.dst.p[1] * sy],
            [pr.dst.q[0] * sx, pr.dst.q[1] * sy],
        );
        let (p2, q2) = (
            [pr.src.p[0] * sx, pr.src.p[1] * sy],
            [pr.src.q[0] * sx, pr.src.q[1] * sy],
        );
        let d = [q[0] - p[0], q[1] - p[1]];
        let d2 = [q2[0] - p2[0], q2[1] - p2[1]];
        let (l, l2) = (d[0].hypot(d[1]), d2[0].hypot(d2[1]));
        let xm = [x * sx - p[0], y * sy - p[1]];
        let u = (xm[0] * d[0] + xm[1] * d[1]) / (l * l);
        let v = (-xm[0] * d[1] + xm[1] * d[0]) / l;
        let xi = [p2[0] + u * d2[0] - v * d2[1] / l2, p2[1] + u * d2[1] + v * d2[0] / l2];
        let dist = if u < 0.0 {
            xm[0].hypot(xm[1])
        } else if u > 1.0 {
            (x * sx - q[0]).hypot(y * sy - q[1])
        } else {
            v.abs()
        };
        let w = (l.powf(prm.p) / (prm.a + dist)).powf(prm.b);
        nx += w * (xi[0] / sx - x);
        ny += w * (xi[1] / sy - y);
        ws += w;
    }
    [x + nx / ws, y + ny / ws]
}

#[test]
fn field_matches_f64_formulas() {
    let (h, w) = (70usize, 90usize);
    let pairs = lines(15, w as f64, h as f64);
    for b in [2.0, 1.0, 0.5, 1.5, 1.3] {
        let prm = MorphParams {
            b,
            pixel_scale: [1.2, 0.8],
            ..Default::default()
        };
        let mut out = vec![0f32; h * w * 2];
        field(h, w, &pairs, &prm, &mut out, None).unwrap();
        let mut worst = 0f64;
        for y in 0..h {
            for x in 0..w {
                let r = reference(x as f64, y as f64, &pairs, &prm);
                let i = 2 * (y * w + x);
                worst = worst
                    .max((out[i] as f64 - r[0]).abs())
                    .max((out[i + 1] as f64 - r[1]).abs());
            }
        }
        assert!(worst < 2e-3, "b = {b}: max error {worst}");
    }
}

fn pool(n: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap()
}

#[test]
fn bit_identical_for_1_2_and_3_threads() {
    let (h, w) = (131usize, 157usize);
    let pairs = lines(23, w as f64, h as f64);
    let attr: Vec<f32> = (0..23 * 2 * 2).map(|i| (i as f32 * 0.37).sin()).collect();
    let img: Vec<u8> = (0..h * w * 3).map(|i| (i * 31 % 251) as u8).collect();
    let run = |threads: usize, b: f64| {
        pool(threads).install(|| {
            let prm = MorphParams {
                b,
                wrap_x: true,
                ..Default::default()
            };
            let mut f = vec![0f32; h * w * 2];
            let mut v = vec![0f32; h * w * 2];
            let ab = AttributeBuffers {
                values: &attr,
                count: 2,
                out: &mut v,
            };
            field(h, w, &pairs, &prm, &mut f, Some(ab)).unwrap();
            let mut o = vec![0u8; h * w * 3];
            warp(&img, h, w, 3, &f, h, w, true, &mut o).unwrap();
            (
                f.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                v.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                o,
            )
        })
    };
    for b in [2.0, 1.7] {
        let one = run(1, b);
        assert_eq!(one, run(2, b));
        assert_eq!(one, run(3, b));
    }
}

#[test]
fn bad_inputs_are_typed_errors() {
    let ok = lines(2, 50.0, 40.0);
    let prm = MorphParams::default();
    let mut out = vec![0f32; 40 * 50 * 2];
    let arg = |r: crate::Result<()>| match r {
        Err(Error::InvalidArgument { arg, .. }) => arg,
        other => panic!("expected InvalidArgument, got {other:?}"),
    };
    for (p, name) in [
        (MorphParams { a: 0.0, ..prm }, "a"),
        (MorphParams { b: 2.5, ..prm }, "b"),
        (MorphParams { p: -0.5, ..prm }, "p"),
        (
            MorphParams {
                pixel_scale: [1.0, f64::NAN],
                ..prm
            },
            "pixel_scale",
        ),
    ] {
        assert_eq!(arg(field(40, 50, &ok, &p, &mut out, None)), name);
    }
    let mut zero = ok.clone();
    zero[1].src = Segment::new([3.0, 3.0], [3.0, 3.0]);
    assert_eq!(arg(field(40, 50, &zero, &prm, &mut out, None)), "src_lines");
    let mut nan = ok.clone();
    nan[0].dst.q[1] = f64::INFINITY;
    assert_eq!(arg(field(40, 50, &nan, &prm, &mut out, None)), "dst_lines");
    assert_eq!(arg(field(0, 50, &ok, &prm, &mut out, None)), "shape");
    assert_eq!(arg(field(41, 50, &ok, &prm, &mut out, None)), "out");
    assert_eq!(arg(field(usize::MAX / 2, 3, &ok, &prm, &mut out, None)), "shape");
    let mut v = vec![0f32; 10];
    let ab = AttributeBuffers {
        values: &[0.0; 3],
        count: 1,
        out: &mut v,
    };
    assert_eq!(arg(field(40, 50, &ok, &prm, &mut out, Some(ab))), "attributes");
    let img = vec![0f32; 6];
    assert_eq!(
        arg(warp(&img, 2, 3, 1, &out, 41, 50, false, &mut vec![0f32; 2050])),
        "field"
    );
    assert_eq!(
        arg(warp(&img, 2, 4, 1, &out, 40, 50, false, &mut vec![0f32; 2000])),
        "image"
    );
    let mut bad = vec![0f32; 8];
    bad[5] = f32::NAN;
    assert_eq!(arg(warp(&img, 2, 3, 1, &bad, 2, 2, false, &mut [0f32; 4])), "field");
}

#[test]
fn warp_constant_and_voids() {
    let (h, w) = (9usize, 11usize);
    let mut img = vec![2.5f32; h * w];
    let fld: Vec<f32> = (0..h * w)
        .flat_map(|i| [(i % w) as f32 * 1.3 - 2.0, (i / w) as f32 * 0.9 + 0.25])
        .collect();
    let mut out = vec![0f32; h * w];
    warp(&img, h, w, 1, &fld, h, w, false, &mut out).unwrap();
    assert!(out.iter().all(|&v| v == 2.5));
    img[4 * w + 5] = f32::NAN;
    // Sample exactly at the void's left neighbour: the void has weight 0 but voids the sample.
    let at = [4.0f32, 4.0];
    let mut one = [0f32; 1];
    warp(&img, h, w, 1, &at, 1, 1, false, &mut one).unwrap();
    assert!(one[0].is_nan());
    warp(&img, h, w, 1, &[2.0, 2.0], 1, 1, false, &mut one).unwrap();
    assert_eq!(one[0], 2.5);
}

#[test]
fn masked_field_computes_exactly_the_flagged_blocks() {
    let (h, w) = (40usize, 150usize);
    let pairs = lines(7, w as f64, h as f64);
    let prm = MorphParams {
        wrap_x: true,
        ..MorphParams::default()
    };
    let mut full = vec![0.0f32; h * w * 2];
    field(h, w, &pairs, &prm, &mut full, None).unwrap();
    let nseg = blocks_per_row(w);
    let mask: Vec<bool> = (0..h * nseg).map(|i| i % 3 == 0).collect();
    let mut part = vec![-7.0f32; h * w * 2];
    field_masked(h, w, &pairs, &prm, &mut part, &mask).unwrap();
    for y in 0..h {
        for x in 0..w {
            let on = mask[y * nseg + x / MASK_BLOCK];
            for c in 0..2 {
                let (got, want) = (part[(y * w + x) * 2 + c], full[(y * w + x) * 2 + c]);
                if on {
                    assert_eq!(got.to_bits(), want.to_bits());
                } else {
                    assert_eq!(got, -7.0);
                }
            }
        }
    }
    assert!(field_masked(h, w, &pairs, &prm, &mut part, &mask[1..]).is_err());
    // the same for general b (the local-polynomial kernel) and b = 1.5
    for b in [1.25, 1.5] {
        let prm = MorphParams { b, ..prm };
        field(h, w, &pairs, &prm, &mut full, None).unwrap();
        let mut part = vec![-7.0f32; h * w * 2];
        field_masked(h, w, &pairs, &prm, &mut part, &mask).unwrap();
        for (i, (g, f)) in part.iter().zip(&full).enumerate() {
            let on = mask[(i / 2 / w) * nseg + (i / 2 % w) / MASK_BLOCK];
            assert!(
                if on { g.to_bits() == f.to_bits() } else { *g == -7.0 },
                "b {b}, value {i}"
            );
        }
    }
}

#[test]
fn shared_taps_warp_is_bit_identical_to_two_warps() {
    let (h, w) = (29usize, 43usize);
    let pairs = lines(6, w as f64, h as f64);
    let mut f = vec![0f32; h * w * 2];
    field(h, w, &pairs, &MorphParams::default(), &mut f, None).unwrap();
    // far outside too, the right edge and the last pixel
    for (i, v) in f.iter_mut().enumerate().step_by(7) {
        *v += (i % 13) as f32 * 9.0 - 50.0;
    }
    f[0..16]
        .iter_mut()
        .enumerate()
        .for_each(|(i, v)| *v = if i % 2 == 0 { (w - 1) as f32 } else { (h - 1) as f32 });
    let rgb: Vec<u8> = (0..h * w * 3).map(|i| (i * 37 % 251) as u8).collect();
    let mut range: Vec<f32> = (0..h * w).map(|i| (i as f32 * 0.37).sin() * 100.0).collect();
    range[5 * w + 9] = f32::NAN;
    for wrap in [false, true] {
        let (mut a8, mut a32) = (vec![0u8; h * w * 3], vec![0f32; h * w]);
        warp(&rgb, h, w, 3, &f, h, w, wrap, &mut a8).unwrap();
        warp(&range, h, w, 1, &f, h, w, wrap, &mut a32).unwrap();
        let (mut b8, mut b32) = (vec![0u8; h * w * 3], vec![0f32; h * w]);
        warp_pair(&rgb, 3, &mut b8, &range, 1, &mut b32, h, w, &f, h, w, wrap).unwrap();
        assert_eq!(a8, b8);
        assert!(a32.iter().zip(&b32).all(|(x, y)| x.to_bits() == y.to_bits()));
        assert!(b32.iter().any(|v| v.is_nan()));
    }
    let mut bad = f.clone();
    bad[2 * (3 * w + 4)] = f32::INFINITY;
    let (mut b8, mut b32) = (vec![0u8; h * w * 3], vec![0f32; h * w]);
    let e = warp_pair(&rgb, 3, &mut b8, &range, 1, &mut b32, h, w, &bad, h, w, false).unwrap_err();
    assert!(e.to_string().contains("row 3, col 4"), "{e}");
}

/// Every SIMD path this CPU runs (`crate::simd`): the field within the 2e-3 px contract of the
/// portable path (the hand-written kernels); the generic warp rows (4 channels) bit-identical
/// on every path.
#[test]
fn every_simd_path_agrees() {
    use crate::simd::{self, Level, Request};
    let (h, w) = (24, 150);
    let pairs = lines(9, w as f64, h as f64);
    let src: Vec<u8> = (0..h * w * 4).map(|i| (i * 37 % 251) as u8).collect();
    let run = |level: Level, b: f64| {
        simd::with_level(Request::Level(level), || {
            let prm = MorphParams {
                b,
                wrap_x: true,
                ..Default::default()
            };
            let mut f = vec![0f32; h * w * 2];
            field(h, w, &pairs, &prm, &mut f, None).unwrap();
            let mut o = vec![0u8; h * w * 4];
            warp(&src, h, w, 4, &f, h, w, true, &mut o).unwrap();
            (f, o)
        })
    };
    for b in [2.0, 1.25] {
        let (f0, _) = run(Level::Portable, b);
        for level in simd::available() {
            let (f, o) = run(level, b);
            let worst = f.iter().zip(&f0).map(|(a, c)| (a - c).abs()).fold(0f32, f32::max);
            assert!(worst < 2e-3, "{level:?} b = {b}: {worst}");
            // the same field through the generic rows of the portable path
            let o0 = simd::with_level(Request::Level(Level::Portable), || {
                let mut o0 = vec![0u8; h * w * 4];
                warp(&src, h, w, 4, &f, h, w, true, &mut o0).unwrap();
                o0
            });
            assert_eq!(o, o0, "{level:?}: generic warp rows");
        }
    }
}

/// The AVX-512 field kernel does the AVX2 kernel's operations in the same order on every lane:
/// the same bits, for every weight mode (b = 2, 1, 0.5, 1.5 closed forms; general b by local
/// polynomial and table; general b by log2 / exp2 when `a + dist` spans more than 16 octaves),
/// with attributes, and on a block mask (one register per block instead of the whole segment).
#[test]
fn avx512_field_gives_the_avx2_bits() {
    use crate::simd::{self, Level, Request};
    if !Level::Avx512.supported() {
        eprintln!("no AVX-512 on this CPU: the AVX-512 field kernel is not run here");
        return;
    }
    let (h, w) = (21usize, 203usize);
    let pairs = lines(37, w as f64, h as f64);
    let k = 2;
    let values: Vec<f32> = (0..pairs.len() * 2 * k).map(|i| (i % 11) as f32 - 3.5).collect();
    let nseg = blocks_per_row(w);
    let mask: Vec<bool> = (0..h * nseg).map(|i| i % 5 == 1 || i % 7 == 0).collect();
    let run = |level: Level, prm: &MorphParams| {
        simd::with_level(Request::Level(level), || {
            let mut f = vec![0f32; h * w * 2];
            let mut at = vec![0f32; h * w * k];
            let buffers = AttributeBuffers {
                values: &values,
                count: k,
                out: &mut at,
            };
            field(h, w, &pairs, prm, &mut f, Some(buffers)).unwrap();
            let mut part = vec![-7f32; h * w * 2];
            field_masked(h, w, &pairs, prm, &mut part, &mask).unwrap();
            (f, at, part)
        })
    };
    for (b, a) in [
        (2.0, 1.0),
        (1.0, 1.0),
        (0.5, 1.0),
        (1.5, 0.7),
        (1.25, 1.0),
        (0.8, 0.3),
        (1.25, 1e-5),
    ] {
        let prm = MorphParams {
            a,
            b,
            wrap_x: true,
            ..Default::default()
        };
        let want = run(Level::Avx2, &prm);
        let got = run(Level::Avx512, &prm);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&got.0), bits(&want.0), "field, b = {b}, a = {a}");
        assert_eq!(bits(&got.1), bits(&want.1), "attributes, b = {b}, a = {a}");
        assert_eq!(bits(&got.2), bits(&want.2), "block mask, b = {b}, a = {a}");
    }
}

/// The AVX-512 RGB rows (neighbour pairs in one 8-byte load) give the AVX2 rows' values and hand
/// the rest to them (edges, the seam, the last pixels, non-finite coordinates): the same bits
/// for uint8 RGB alone and with a float32 image on shared taps, clamped and wrapped, with
/// coordinates on and next to the last pixel, far outside and NaN.
#[test]
fn avx512_warps_give_the_avx2_bits() {
    use crate::simd::{self, Level, Request};
    if !Level::Avx512.supported() {
        eprintln!("no AVX-512 on this CPU: the AVX-512 warp rows are not run here");
        return;
    }
    for (h, w) in [(31usize, 57usize), (20, 64), (17, 200)] {
        let pairs = lines(8, w as f64, h as f64);
        let mut f = vec![0f32; h * w * 2];
        field(h, w, &pairs, &MorphParams::default(), &mut f, None).unwrap();
        for (i, v) in f.iter_mut().enumerate().step_by(11) {
            *v += (i % 17) as f32 * 7.0 - 60.0;
        }
        // the last pixel, the one before it, the right edge
        let (xl, yl) = ((w - 1) as f32, (h - 1) as f32);
        f[0..8].copy_from_slice(&[xl, yl, xl - 1.0, yl, xl - 1.5, yl - 0.5, xl, 3.0]);
        if w == 200 {
            f[2 * (2 * w + 19)] = f32::NAN; // an error, after every other pixel was written
        }
        let rgb: Vec<u8> = (0..h * w * 3).map(|i| (i * 53 % 253) as u8).collect();
        let range: Vec<f32> = (0..h * w).map(|i| (i as f32 * 0.29).cos() * 80.0).collect();
        for wrap in [false, true] {
            let run = |level: Level| {
                simd::with_level(Request::Level(level), || {
                    let mut a8 = vec![0u8; h * w * 3];
                    let r8 = warp(&rgb, h, w, 3, &f, h, w, wrap, &mut a8).is_ok();
                    let (mut b8, mut b32) = (vec![0u8; h * w * 3], vec![0f32; h * w]);
                    let rp = warp_pair(&rgb, 3, &mut b8, &range, 1, &mut b32, h, w, &f, h, w, wrap).is_ok();
                    let bits: Vec<u32> = b32.iter().map(|x| x.to_bits()).collect();
                    (r8, rp, a8, b8, bits)
                })
            };
            let (want, got) = (run(Level::Avx2), run(Level::Avx512));
            assert_eq!((want.0, want.1), (w != 200, w != 200));
            assert_eq!(got, want, "({h}, {w}), wrap {wrap}");
        }
    }
}
