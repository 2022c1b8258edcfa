//! criterion bench of the morph core: the workload (1024 x 1024, 40 line pairs of
//! 3-15 % of the size, source = destination +- 4 %), field throughput in pixel-lines per second
//! and warp throughput in pixels per second (the shared-taps pair: pixels of both images).
//! `cargo bench --bench morph`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use faceexpr::morph::{field, warp, warp_pair, LinePair, MorphParams, Segment};

const SIZE: usize = 1024;
const LINES: usize = 40;

fn workload() -> Vec<LinePair> {
    let mut s = 0x9e37_79b9_7f4a_7c15u64;
    let mut r = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let n = SIZE as f64;
    (0..LINES)
        .map(|_| {
            let p = [r() * (n - 1.0), r() * (n - 1.0)];
            let (ang, len) = (r() * std::f64::consts::TAU, (0.03 + 0.12 * r()) * n);
            let q = [p[0] + len * ang.cos(), p[1] + len * ang.sin()];
            let mut j = |v: f64| v + (r() * 2.0 - 1.0) * 0.04 * n;
            let src = Segment::new([j(p[0]), j(p[1])], [j(q[0]), j(q[1])]);
            LinePair {
                dst: Segment::new(p, q),
                src,
            }
        })
        .collect()
}

fn bench_field(c: &mut Criterion) {
    eprintln!("SIMD in use: {}", faceexpr::simd::summary());
    let pairs = workload();
    let mut out = vec![0f32; SIZE * SIZE * 2];
    let mut g = c.benchmark_group("morph_field");
    g.sample_size(10);
    g.throughput(Throughput::Elements((SIZE * SIZE * LINES) as u64)); // pixel-lines
    for b in [2.0, 1.5, 1.0, 0.5, 1.25, 0.8, 1.9] {
        let prm = MorphParams {
            b,
            ..Default::default()
        };
        g.bench_with_input(BenchmarkId::new("b", b), &prm, |bch, prm| {
            bch.iter(|| field(SIZE, SIZE, &pairs, prm, &mut out, None).unwrap())
        });
    }
    let prm = MorphParams {
        wrap_x: true,
        ..Default::default()
    };
    g.bench_function("wrap_x", |bch| {
        bch.iter(|| field(SIZE, SIZE, &pairs, &prm, &mut out, None).unwrap())
    });
    g.finish();
}

fn bench_warp(c: &mut Criterion) {
    let pairs = workload();
    let mut f = vec![0f32; SIZE * SIZE * 2];
    field(SIZE, SIZE, &pairs, &MorphParams::default(), &mut f, None).unwrap();
    let rgb: Vec<u8> = (0..SIZE * SIZE * 3).map(|i| (i * 7 % 251) as u8).collect();
    let range: Vec<f32> = (0..SIZE * SIZE).map(|i| 300.0 + (i % 977) as f32 * 0.01).collect();
    let mut o8 = vec![0u8; SIZE * SIZE * 3];
    let mut of = vec![0f32; SIZE * SIZE];
    let mut g = c.benchmark_group("morph_warp");
    g.sample_size(20);
    g.throughput(Throughput::Elements((SIZE * SIZE) as u64)); // pixels
    g.bench_function("rgb_u8", |b| {
        b.iter(|| warp(&rgb, SIZE, SIZE, 3, &f, SIZE, SIZE, false, &mut o8).unwrap())
    });
    g.bench_function("range_f32", |b| {
        b.iter(|| warp(&range, SIZE, SIZE, 1, &f, SIZE, SIZE, false, &mut of).unwrap())
    });
    // Both images, the taps of each pixel computed once (`Sample::warp_with_f32`).
    g.bench_function("rgb_u8+range_f32_shared", |b| {
        b.iter(|| warp_pair(&rgb, 3, &mut o8, &range, 1, &mut of, SIZE, SIZE, &f, SIZE, SIZE, false).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench_field, bench_warp);
criterion_main!(benches);
