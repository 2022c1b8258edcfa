//! Criterion bench of the native end of expression synthesis on a 512 x 512 scan with texture:
//! the field of 272 moving columns with one attribute (49 lines, wrap, metric pixel scale), then
//! the composition pass (falloff, a 4-valued correction with 40 centres, both warps).
//! Run: `cargo bench --bench synth`.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use faceexpr::morph::{field_columns, AttributeBuffers, LinePair, MorphParams, Segment};
use faceexpr::rbf::Kernel;
use faceexpr::synth::{compose, BandField, Outputs, Source};

const H: usize = 512;
const W: usize = 512;

fn lines() -> (Vec<LinePair>, Vec<f32>) {
    let mut pairs = Vec::new();
    let mut attr = Vec::new();
    for i in 0..49 {
        let t = i as f64 / 49.0;
        let p = [150.0 + 200.0 * t, 120.0 + 250.0 * (t * 9.0).sin().abs()];
        let q = [p[0] + 25.0 * (t * 5.0).cos(), p[1] + 30.0 * (t * 3.0).sin() + 5.0];
        let d = [3.0 * (t * 11.0).sin(), 4.0 * (t * 7.0).cos()];
        pairs.push(LinePair {
            dst: Segment::new(p, q),
            src: Segment::new([p[0] + d[0], p[1] + d[1]], [q[0] + d[1], q[1] - d[0]]),
        });
        attr.extend([(t * 3.0).sin() as f32, (t * 4.0).cos() as f32]);
    }
    (pairs, attr)
}

fn bench(c: &mut Criterion) {
    eprintln!("SIMD in use: {}", faceexpr::simd::summary());
    let range: Vec<f32> = (0..H * W)
        .map(|i| 90.0 + ((i % W) as f32 * 0.01).sin() * 10.0)
        .collect();
    let texture: Vec<u8> = (0..H * W * 3).map(|i| (i % 251) as u8).collect();
    let (pairs, attr) = lines();
    let prm = MorphParams {
        a: 25.0,
        wrap_x: true,
        pixel_scale: [1.1, 0.6],
        ..MorphParams::default()
    };
    let cols = 120..392;
    let nb = cols.len();
    let mut field = vec![0f32; H * nb * 2];
    let mut radial = vec![0f32; H * nb];
    let mut group = c.benchmark_group("synth_512x512");
    group.throughput(Throughput::Elements((H * nb) as u64));
    group.bench_function("field_columns_49_lines", |b| {
        b.iter(|| {
            let at = AttributeBuffers {
                values: &attr,
                count: 1,
                out: &mut radial,
            };
            field_columns(H, W, cols.clone(), &pairs, &prm, &mut field, Some(at)).unwrap()
        })
    });
    let weight: Vec<f64> = (0..nb)
        .map(|j| (j as f64 / nb as f64 * std::f64::consts::PI).sin())
        .collect();
    let centres: Vec<f64> = (0..40)
        .flat_map(|k| [(180.0 + 4.0 * k as f64) * 1.1, (150.0 + 5.0 * k as f64) * 0.6])
        .collect();
    let coef: Vec<f64> = (0..160).map(|k| ((k as f64) * 0.37).sin()).collect();
    let kernel = Kernel::new(&centres, &coef, 4, 60.0, (1.1, 0.6)).unwrap();
    let (mut out_r, mut out_t) = (range.clone(), texture.clone());
    group.bench_function("compose_40_centres", |b| {
        b.iter(|| {
            let src = Source {
                range: &range,
                texture: Some((&texture, 3)),
                height: H,
                width: W,
                wrap: true,
            };
            let band = BandField {
                cols: &cols,
                field: &field,
                radial: &radial,
                weight: &weight,
                correction: Some(kernel),
            };
            let outs = Outputs {
                range: &mut out_r,
                texture: Some(&mut out_t),
            };
            compose(src, band, outs).unwrap()
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
