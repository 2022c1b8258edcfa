//! Criterion benches of the geometry kernels on a synthetic 512 x 512 head-like scan:
//! decode to points, normals, meshing, and mesh -> scan rasterisation of that mesh.
//! Run: `cargo bench --bench geometry`.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use faceexpr::mesh_to_scan::{scan_from_mesh, Shading};
use faceexpr::{mesh, scan, CylGrid};
use std::f64::consts::TAU;

fn synthetic(n: usize) -> (CylGrid, Vec<f32>) {
    let g = CylGrid::new(n, n, TAU / n as f64, 0.6, 0.0, 0.0).unwrap();
    let mut r = vec![0.0f32; n * n];
    for i in 0..n {
        for j in 0..n {
            let th = TAU * j as f64 / n as f64;
            let y = i as f64 / n as f64;
            let v = 90.0 + 10.0 * (3.0 * th).sin() * (1.0 - y) + 15.0 * (-(th - 3.1).powi(2) * 8.0).exp();
            r[i * n + j] = if i > n - 20 && j % 7 == 0 { f32::NAN } else { v as f32 };
        }
    }
    (g, r)
}

fn bench(c: &mut Criterion) {
    eprintln!("SIMD in use: {}", faceexpr::simd::summary());
    let (g, r) = synthetic(512);
    let mut group = c.benchmark_group("geometry_512x512");
    group.throughput(Throughput::Elements(g.len() as u64));
    let mut out = vec![0.0f32; g.len() * 3];
    group.bench_function("points", |b| b.iter(|| scan::points_into(&g, &r, &mut out).unwrap()));
    group.bench_function("normals", |b| b.iter(|| scan::normals_into(&g, &r, &mut out).unwrap()));
    group.bench_function("mesh", |b| b.iter(|| mesh::mesh_from_range(&g, &r).unwrap()));
    // a coarser mesh of the same surface, rasterised back into the full grid
    let (gc, rc) = synthetic(128);
    let m = mesh::mesh_from_range(&gc, &rc).unwrap();
    group.bench_function("scan_from_mesh_32k_triangles", |b| {
        b.iter(|| scan_from_mesh(&m.vertices, &m.triangles, &g, [0.0, 0.0], &Shading::None).unwrap())
    });
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench
}
criterion_main!(benches);
