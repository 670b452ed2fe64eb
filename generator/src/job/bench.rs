//! `bico bench render`: throughput of the generator's frame path on a fixed 10-object scene of
//! real models (LM-O and YCB-V, ~200k triangles) at 640×480: render-only frames/s (colour,
//! depth, ids and the 3×-canvas silhouettes of all objects) and written-to-disk frames/s (the
//! job's full path: visibility, masks, PNG encoding, atomic writes), per backend.
//!
//! Objects are placed by hand on a grid (a benchmark needs a fixed workload, not a composer).
//! This module prints nothing; it returns figures. It never asserts a speed.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use bico_dataset::bop::{DatasetWriter, GtInstance};
use bico_dataset::{Intrinsics, Mesh, Pose};
use glam::{DMat3, DVec3};

use super::frame::{self, FrameCtx, Rendered};
use super::manifest::Manifest;
use super::{pipeline, Book, JobError};
use crate::recipe::{ImageSpec, VisibilityRule};
use crate::render::{self, Backend, Light, RenderObject, RenderScene};

/// Figures of one backend.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchRow {
    /// `Renderer::backend_name`.
    pub backend: String,
    /// Frames timed in each mode.
    pub frames: usize,
    /// Render-only frames per second (frame + silhouettes).
    pub render_fps: f64,
    /// Frames per second with everything written to disk.
    pub disk_fps: f64,
}

/// The benchmark's workload and results.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchReport {
    /// Where the models came from.
    pub models: String,
    /// Objects in the scene.
    pub objects: usize,
    /// Triangles in the scene.
    pub triangles: usize,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// One row per backend that could be created.
    pub rows: Vec<BenchRow>,
    /// Backends that could not be created, with the reason.
    pub skipped: Vec<String>,
}

impl std::fmt::Display for BenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "scene: {} objects, {} triangles, {}x{} ({})",
            self.objects, self.triangles, self.width, self.height, self.models
        )?;
        for r in &self.rows {
            writeln!(
                f,
                "{:<50} render-only {:>7.1} frames/s   to disk {:>7.1} frames/s   ({} frames)",
                r.backend, r.render_fps, r.disk_fps, r.frames
            )?;
        }
        for s in &self.skipped {
            writeln!(f, "skipped: {s}")?;
        }
        Ok(())
    }
}

/// Ten meshes (metres): from `models_dir` (its `obj_*.ply`, mm), else LM-O and YCB-V models
/// under `$BICO_REAL_DATA`, else built-in objects. Returns the meshes and where they came from.
pub fn bench_models(models_dir: Option<&Path>) -> Result<(Vec<Mesh>, String), JobError> {
    let mut dirs: Vec<PathBuf> = Vec::new();
    if let Some(d) = models_dir {
        dirs.push(d.to_path_buf());
    } else if let Some(root) = std::env::var_os("BICO_REAL_DATA") {
        let root = PathBuf::from(root);
        dirs.push(root.join("lmo/models"));
        dirs.push(root.join("ycbv/models"));
    }
    let mut files = Vec::new();
    for d in &dirs {
        let Ok(rd) = std::fs::read_dir(d) else {
            continue;
        };
        let mut v: Vec<PathBuf> = rd
            .flatten()
            .map(|e| e.path())
            .filter(|p| {
                p.extension().is_some_and(|e| e == "ply")
                    && p.file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(|n| n.starts_with("obj_"))
            })
            .collect();
        v.sort();
        files.extend(v);
    }
    files.truncate(10);
    if !files.is_empty() {
        let mut meshes = Vec::new();
        for f in &files {
            let mut m = Mesh::load(f, 1e-3).map_err(|e| JobError::Frame {
                k: 0,
                problem: e.to_string(),
            })?;
            m.ensure_normals();
            meshes.push(m);
        }
        let from = dirs
            .iter()
            .map(|d| d.display().to_string())
            .collect::<Vec<_>>()
            .join(" + ");
        return Ok((meshes, format!("{} models from {from}", files.len())));
    }
    let names = crate::library::builtin_names();
    let meshes = names
        .iter()
        .take(10)
        .filter_map(|n| crate::library::builtin(n).map(|o| o.mesh))
        .collect();
    Ok((
        meshes,
        "built-in objects (no --models and BICO_REAL_DATA unset or without models)".into(),
    ))
}

/// The benchmark scene of frame `i`: up to ten objects on a 5×2 grid 0.9 m away, each turned
/// by a frame-dependent angle, two lights.
pub fn bench_scene(meshes: &[Mesh], camera: Intrinsics, i: usize) -> RenderScene {
    let mut s = RenderScene::new(camera);
    s.lights.push(Light::Directional {
        direction: glam::Vec3::new(0.3, 0.5, 1.0),
        colour: [1.0; 3],
        intensity: 0.5,
    });
    s.background = [30, 30, 40];
    let n = meshes.len().min(10);
    for j in 0..n {
        let (gx, gy) = ((j % 5) as f64 - 2.0, (j / 5) as f64 - 0.5);
        let a = 0.1 * i as f64 + 0.7 * j as f64;
        let r = DMat3::from_rotation_y(a) * DMat3::from_rotation_x(0.5 + 0.3 * j as f64);
        let pose = Pose::new(r, DVec3::new(gx * 0.15, gy * 0.2, 0.9 + 0.02 * j as f64));
        s.objects.push(RenderObject {
            mesh_index: j,
            pose: pose.to_f32(),
            instance_id: j as u32 + 1,
        });
    }
    s
}

/// The benchmark camera: the LineMOD K at 640×480.
pub fn bench_camera() -> Intrinsics {
    Intrinsics {
        fx: 572.4114,
        fy: 573.57043,
        cx: 325.2611,
        cy: 242.04899,
        width: 640,
        height: 480,
    }
}

/// Runs the benchmark through `camera` ([`bench_camera`] for the published figures):
/// `frames` frames per mode and backend, writing under `out` (one folder per backend), with
/// `jobs` threads for the to-disk mode.
pub fn bench_render(
    models_dir: Option<&Path>,
    camera: Intrinsics,
    frames: usize,
    jobs: usize,
    out: &Path,
    backends: &[Backend],
) -> Result<BenchReport, JobError> {
    let (meshes, models) = bench_models(models_dir)?;
    let triangles = meshes.iter().map(|m| m.indices.len()).sum();
    let mut rows = Vec::new();
    let mut skipped = Vec::new();
    let frames = frames.max(1);
    for (bi, &b) in backends.iter().enumerate() {
        let mut r = match render::create_renderer(b) {
            Ok(r) => r,
            Err(e) => {
                skipped.push(format!("{b:?}: {e}"));
                continue;
            }
        };
        r.set_meshes(&meshes)?;
        // Warm-up (pipeline creation, first upload).
        let s0 = bench_scene(&meshes, camera, 0);
        r.render(&s0)?;
        r.render_silhouettes(&s0, 3)?;
        let t = std::time::Instant::now();
        for i in 0..frames {
            let s = bench_scene(&meshes, camera, i);
            r.render(&s)?;
            r.render_silhouettes(&s, 3)?;
        }
        let render_fps = frames as f64 / t.elapsed().as_secs_f64();

        let dir = out.join(format!("backend{bi}"));
        let ctx = FrameCtx {
            camera,
            images: ImageSpec::default(),
            rule: VisibilityRule::Bop,
            delta_m: 0.015,
            chains: vec![Default::default()],
            seed: 0,
            meshes: meshes.clone(),
        };
        let mut w = DatasetWriter::create(&dir, "train_pbr")?;
        w.set_flush_every(usize::MAX);
        let writers = vec![Mutex::new(w)];
        let book = Mutex::new(Book {
            manifest: Manifest::open(&dir, "bench", "bench")?,
            pending: Vec::new(),
            remaining: [(0u32, frames as u32)].into_iter().collect(),
            written: 0,
            clamped: 0,
            total: frames as u64,
        });
        let mut render_one = |k: u64| -> Result<Rendered, JobError> {
            let s = bench_scene(&meshes, camera, k as usize);
            let frame = r.render(&s)?;
            let silhouettes = r.render_silhouettes(&s, 3)?;
            let gt = s
                .objects
                .iter()
                .map(|o| GtInstance {
                    obj_id: o.instance_id,
                    pose: o.pose.to_f64(),
                })
                .collect();
            Ok(Rendered {
                k,
                scene_id: 0,
                im_id: k as u32,
                annot_scene: s,
                gt,
                cam_w2c: None,
                target: None,
                frame,
                silhouettes,
            })
        };
        let process = |item: Rendered| -> Result<(), JobError> {
            let c = frame::write_frame(&ctx, &item, &writers)?;
            book.lock()
                .map_err(|_| JobError::Poisoned)?
                .finished(item.k, 0, c, &writers)?;
            Ok(())
        };
        let todo: Vec<u64> = (0..frames as u64).collect();
        let t = std::time::Instant::now();
        if let Some(e) = pipeline(&todo, jobs.max(1), &mut render_one, &process) {
            return Err(e);
        }
        for w in writers {
            w.into_inner().map_err(|_| JobError::Poisoned)?.finish()?;
        }
        let disk_fps = frames as f64 / t.elapsed().as_secs_f64();
        rows.push(BenchRow {
            backend: r.backend_name(),
            frames,
            render_fps,
            disk_fps,
        });
    }
    Ok(BenchReport {
        models,
        objects: meshes.len().min(10),
        triangles,
        width: camera.width,
        height: camera.height,
        rows,
        skipped,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bench_runs_on_builtins_and_writes_every_frame() {
        let d = tempfile::tempdir().unwrap();
        let (meshes, _) = bench_models(Some(&d.path().join("none"))).unwrap();
        assert_eq!(meshes.len(), 10);
        let small = Intrinsics::new(100.0, 100.0, 40.0, 30.0, 80, 60).unwrap();
        let s = bench_scene(&meshes, small, 3);
        assert_eq!(s.objects.len(), 10);
        let rep = bench_render(
            Some(&d.path().join("none")),
            small,
            2,
            2,
            d.path(),
            &[Backend::Cpu],
        )
        .unwrap();
        assert_eq!(rep.rows.len(), 1);
        assert!(rep.rows[0].render_fps > 0.0 && rep.rows[0].disk_fps > 0.0);
        let sc = d.path().join("backend0/train_pbr/000000");
        assert!(sc.join("rgb/000001.png").is_file());
        assert!(sc.join("mask_visib/000001_000009.png").is_file());
        let problems = bico_dataset::bop::validate(&d.path().join("backend0"));
        assert!(
            !bico_dataset::bop::validate::has_errors(&problems),
            "{problems:?}"
        );
    }
}
