//! Mesh benchmarks: loading a ≥100k-vertex binary PLY (fast binary reader and ply-rs-bw's
//! generic reader) and the exact diameter of 100k vertices.
//!
//! The test mesh is a bumpy, anisotropic UV sphere (not a round sphere, which is the worst case
//! of the diameter pruning): 400 x 250 grid, 100 002 vertices, with normals and colours, written
//! with `Mesh::write_ply` to a temporary folder.

use std::hint::black_box;

use bico_dataset::Mesh;
use criterion::{criterion_group, criterion_main, Criterion};
use glam::Vec3;

fn blob(n_lon: u32, n_lat: u32) -> Mesh {
    let mut positions = vec![Vec3::new(0.0, 0.0, 0.06)];
    for i in 1..n_lat {
        let th = std::f32::consts::PI * i as f32 / n_lat as f32;
        for j in 0..n_lon {
            let ph = std::f32::consts::TAU * j as f32 / n_lon as f32;
            let r = 1.0 + 0.12 * (3.0 * th).sin() * (5.0 * ph).cos() + 0.05 * (7.0 * ph + th).sin();
            positions.push(Vec3::new(
                0.05 * r * th.sin() * ph.cos(),
                0.035 * r * th.sin() * ph.sin(),
                0.06 * r * th.cos(),
            ));
        }
    }
    positions.push(Vec3::new(0.0, 0.0, -0.06));
    let last = positions.len() as u32 - 1;
    let ring = |i: u32, j: u32| 1 + (i - 1) * n_lon + (j % n_lon);
    let mut indices = Vec::new();
    for j in 0..n_lon {
        indices.push([0, ring(1, j), ring(1, j + 1)]);
        indices.push([last, ring(n_lat - 1, j + 1), ring(n_lat - 1, j)]);
    }
    for i in 1..n_lat - 1 {
        for j in 0..n_lon {
            let (a, b, c, d) = (
                ring(i, j),
                ring(i, j + 1),
                ring(i + 1, j),
                ring(i + 1, j + 1),
            );
            indices.push([a, c, d]);
            indices.push([a, d, b]);
        }
    }
    let colors = (0..positions.len())
        .map(|k| [(k % 256) as u8, 128, 64])
        .collect();
    let mut m = Mesh {
        positions,
        indices,
        colors: Some(colors),
        ..Default::default()
    };
    m.compute_vertex_normals();
    m
}

fn benches(c: &mut Criterion) {
    let mesh = blob(400, 251);
    assert!(mesh.positions.len() >= 100_000);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("blob.ply");
    mesh.write_ply(&path, 1e-3).unwrap();
    let bytes = std::fs::read(&path).unwrap();

    c.bench_function("load_ply_binary_100k_fast", |b| {
        b.iter(|| Mesh::load_ply(black_box(&path), 1e-3).unwrap())
    });
    c.bench_function("parse_ply_binary_100k_generic_ply_rs_bw", |b| {
        b.iter(|| Mesh::from_ply_bytes_generic(black_box(&bytes), 1e-3, &path).unwrap())
    });
    c.bench_function("diameter_100k", |b| b.iter(|| black_box(&mesh).diameter()));
    c.bench_function("sample_surface_100k_points", |b| {
        b.iter(|| black_box(&mesh).sample_surface(100_000, 1))
    });
}

criterion_group! {
    name = mesh;
    config = Criterion::default().sample_size(20);
    targets = benches
}
criterion_main!(mesh);
