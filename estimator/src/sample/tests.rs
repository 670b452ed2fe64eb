//! Tests of instance sampling on a tiny written dataset and on the real LM frame.

use super::*;
use crate::dataset::bop::{DatasetWriter, FrameData, GtInstance, RgbFormat};
use crate::dataset::camera::{DepthMap, Intrinsics};
use crate::dataset::mesh::Mesh;
use std::path::{Path, PathBuf};

/// A cube of side `s` metres centred at the origin with red vertex colours.
pub(crate) fn cube(s: f32) -> Mesh {
    let h = s / 2.0;
    let positions: Vec<Vec3> = (0..8)
        .map(|i| {
            Vec3::new(
                if i & 1 == 0 { -h } else { h },
                if i & 2 == 0 { -h } else { h },
                if i & 4 == 0 { -h } else { h },
            )
        })
        .collect();
    let quads = [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    let mut indices = Vec::new();
    for q in quads {
        indices.push([q[0], q[1], q[2]]);
        indices.push([q[0], q[2], q[3]]);
    }
    let mut m = Mesh {
        positions,
        indices,
        colors: Some(vec![[200, 30, 30]; 8]),
        ..Mesh::default()
    };
    m.compute_vertex_normals();
    m
}

/// Writes a one-frame dataset (64×48 px, f = 500 px) holding a 4 cm cube (obj 1) 0.5 m in
/// front of the camera, identity rotation. The depth is the cube's front face (z = 0.48 m)
/// over its mask, or all zero when `with_depth` is false.
pub(crate) fn tiny_dataset(root: &Path, with_depth: bool) -> PathBuf {
    let (w, h) = (64u32, 48u32);
    let k = Intrinsics::new(500.0, 500.0, 31.5, 23.5, w, h).unwrap();
    let mesh = cube(0.04);
    std::fs::create_dir_all(root.join("models")).unwrap();
    mesh.write_ply(&root.join("models/obj_000001.ply"), 1e-3)
        .unwrap();
    let pose = Pose::from_translation(DVec3::new(0.0, 0.0, 0.5));
    let mut depth = DepthMap::zeros(w, h);
    let mut mask = image::GrayImage::new(w, h);
    let mut rgb = image::RgbImage::new(w, h);
    for v in 0..h {
        for u in 0..w {
            let p = k.back_project(u as f64, v as f64, 0.48);
            let inside = p.x.abs() <= 0.02 && p.y.abs() <= 0.02;
            rgb.put_pixel(u, v, image::Rgb([(u * 4) as u8, (v * 5) as u8, 90]));
            if inside {
                mask.put_pixel(u, v, image::Luma([255]));
                rgb.put_pixel(u, v, image::Rgb([200, 30, 30]));
                if with_depth {
                    depth.set(u, v, 0.48);
                }
            }
        }
    }
    let mut wr = DatasetWriter::create(root, "test").unwrap();
    wr.write_frame(
        1,
        0,
        FrameData {
            camera: k,
            depth_scale: 0.1,
            cam_w2c: None,
            gt: vec![GtInstance { obj_id: 1, pose }],
            gt_info: vec![],
            rgb: &rgb,
            rgb_format: RgbFormat::Png,
            depth: Some(&depth),
            masks: vec![mask.clone()],
            masks_visib: vec![mask],
            bico: None,
        },
    )
    .unwrap();
    wr.finish().unwrap();
    root.to_path_buf()
}

fn cfg(crop: CropMode, augment: Option<Augment>) -> SampleConfig {
    SampleConfig {
        n_points: 100,
        m_points: 64,
        crop,
        augment,
        min_valid_points: 10,
        normals: crate::sample::SceneNormals::TowardsCamera,
    }
}

fn open_tiny(with_depth: bool) -> (tempfile::TempDir, Dataset, ModelCache, InstanceRef) {
    let dir = tempfile::tempdir().unwrap();
    tiny_dataset(dir.path(), with_depth);
    let ds = Dataset::open(dir.path()).unwrap();
    let models = ModelCache::load(&ds, &[1], 64, 7).unwrap();
    let insts = list_instances(&ds, "test", None).unwrap();
    assert_eq!(insts.len(), 1);
    let inst = insts[0].clone();
    (dir, ds, models, inst)
}

#[test]
fn fixed_crop_sample_has_the_stated_shapes_and_geometry() {
    let (_d, ds, models, inst) = open_tiny(true);
    let s = sample_instance(&ds, &inst, 0, &models, &cfg(CropMode::Fixed(32), None), 1).unwrap();
    assert_eq!((s.height, s.width), (32, 32));
    assert_eq!(s.image.len(), 3 * 32 * 32);
    assert_eq!(s.choose.len(), 100);
    assert!(s.choose.iter().all(|&c| (0..32 * 32).contains(&c)));
    assert_eq!(s.scene_geo.len(), 600);
    assert_eq!(s.model_geo.len(), 64 * 6);
    assert_eq!(s.model_rgb.len(), 64 * 3);
    assert_eq!(s.k_points(), 32);
    // The front face: 40 mm at 0.48 m with f = 500 is ≈ 41.7 px wide; depth valid everywhere.
    assert!(s.valid_points > 1000, "{}", s.valid_points);
    // Centroid on the front face; centred points have zero mean and lie in the face plane.
    assert!(
        (s.centroid - DVec3::new(0.0, 0.0, 0.48)).length() < 6e-3,
        "{}",
        s.centroid
    );
    let mean: Vec3 = s
        .scene_geo
        .chunks_exact(6)
        .map(|g| Vec3::new(g[0], g[1], g[2]))
        .sum::<Vec3>()
        / 100.0;
    assert!(mean.length() < 1e-5);
    for g in s.scene_geo.chunks_exact(6) {
        let (x, y) = (g[0] as f64 + s.centroid.x, g[1] as f64 + s.centroid.y);
        assert!(
            g[2].abs() < 1e-5 && x.abs() <= 0.0201 && y.abs() <= 0.0201,
            "{g:?}"
        );
        // A plane's normal is ±z.
        assert!(g[5].abs() > 0.999, "{g:?}");
    }
    // Vertex colours reach the model points.
    assert!(s
        .model_rgb
        .chunks_exact(3)
        .all(|c| (c[0] - 200.0 / 255.0).abs() < 1e-6));
    // The red object colour dominates the chosen pixels of the normalised crop.
    let red: f32 = s
        .choose
        .iter()
        .map(|&c| s.image[c as usize] * IMAGENET_STD[0] + IMAGENET_MEAN[0])
        .sum::<f32>()
        / s.choose.len() as f32;
    assert!(red > 0.65, "{red}");
    // Model points lie on the cube surface.
    for g in s.model_geo.chunks_exact(6) {
        let m = g[0].abs().max(g[1].abs()).max(g[2].abs());
        assert!((m - 0.02).abs() < 1e-4);
    }
    assert!(s.gt.is_some() && !s.symmetric);
}

#[test]
fn paper_crop_is_native_multiple_of_40() {
    let (_d, ds, models, inst) = open_tiny(true);
    let s = sample_instance(&ds, &inst, 0, &models, &cfg(CropMode::Paper, None), 1).unwrap();
    // The mask box is ≈ 42 px: rounded up to 80, then cut to the 64×48 image.
    assert_eq!((s.height, s.width), (48, 64));
    assert!(s.choose.iter().all(|&c| (0..48 * 64).contains(&c)));
    assert_eq!(s.choose.len(), 100);
}

#[test]
fn same_seed_same_sample_different_seed_different_points() {
    let (_d, ds, models, inst) = open_tiny(true);
    let c = cfg(CropMode::Fixed(32), Some(Augment::default()));
    let a = sample_instance(&ds, &inst, 0, &models, &c, 11).unwrap();
    let b = sample_instance(&ds, &inst, 0, &models, &c, 11).unwrap();
    let d = sample_instance(&ds, &inst, 0, &models, &c, 12).unwrap();
    assert_eq!(a, b);
    assert_ne!(a.choose, d.choose);
    assert_ne!(a.image, d.image);
}

#[test]
fn wrap_padding_repeats_from_the_start() {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    assert_eq!(choose_indices(3, 7, &mut rng), vec![0, 1, 2, 0, 1, 2, 0]);
    let many = choose_indices(50, 10, &mut rng);
    assert_eq!(many.len(), 10);
    assert!(many.windows(2).all(|w| w[0] < w[1]));
    assert!(choose_indices(0, 5, &mut rng).is_empty());
}

#[test]
fn no_valid_depth_is_its_own_error() {
    let (_d, ds, models, inst) = open_tiny(false);
    let e =
        sample_instance(&ds, &inst, 0, &models, &cfg(CropMode::Fixed(32), None), 1).unwrap_err();
    assert!(matches!(e, SampleError::NoValidDepth { .. }), "{e}");
}

#[test]
fn collate_stacks_and_centres_the_target() {
    let (_d, ds, models, inst) = open_tiny(true);
    let c = cfg(CropMode::Fixed(32), None);
    let s: Vec<InstanceSample> = (0..3)
        .map(|i| sample_instance(&ds, &inst, 0, &models, &c, i).unwrap())
        .collect();
    let b = collate(&s).unwrap();
    assert_eq!(b.batch, 3);
    b.validate().unwrap();
    for (i, si) in s.iter().enumerate() {
        let t = DVec3::new(0.0, 0.0, 0.5) - si.centroid;
        assert!((b.gt_trans[3 * i + 2] as f64 - t.z).abs() < 1e-6);
        assert_eq!(
            &b.gt_rot[9 * i..9 * i + 9],
            &[1., 0., 0., 0., 1., 0., 0., 0., 1.]
        );
    }
    // Different crop sizes cannot be stacked.
    let p = sample_instance(&ds, &inst, 0, &models, &cfg(CropMode::Fixed(40), None), 1).unwrap();
    assert!(matches!(
        collate(&[s[0].clone(), p]),
        Err(SampleError::Collate(_))
    ));
    assert!(collate(&[]).is_err());
}

#[test]
fn unknown_split_and_object_are_named() {
    let (_d, ds, models, inst) = open_tiny(true);
    let e = list_instances(&ds, "train", None).unwrap_err();
    assert!(e.to_string().contains("train"), "{e}");
    let mut other = inst.clone();
    other.obj_id = 9;
    let e = sample_instance(&ds, &other, 0, &models, &cfg(CropMode::Paper, None), 0).unwrap_err();
    assert!(matches!(e, SampleError::UnknownObject { obj_id: 9 }));
}

#[test]
fn real_lm_cat_frame() {
    let Some(root) = bico_dataset::real_data_dir() else {
        return;
    };
    let ds = Dataset::open(&root.join("lm")).unwrap();
    let insts = list_instances(&ds, "test", Some(&[6])).unwrap();
    assert_eq!(insts.len(), 1);
    let models = ModelCache::load(&ds, &[6], 1000, 0).unwrap();
    let m = models.get(6).unwrap();
    assert!((m.diameter - 0.154545518).abs() < 1e-6);
    // The LM PLY has vertex colours: not all grey.
    assert!(m.colours.iter().any(|c| c != &models::GREY));
    let c = SampleConfig {
        n_points: 1000,
        m_points: 1000,
        crop: CropMode::Paper,
        augment: None,
        min_valid_points: 50,
        normals: crate::sample::SceneNormals::TowardsCamera,
    };
    let s = sample_instance(&ds, &insts[0], 0, &models, &c, 0).unwrap();
    // bbox 64×62 px → an 80×80 native crop.
    assert_eq!((s.height, s.width), (80, 80));
    assert_eq!(s.choose.len(), 1000);
    assert!(
        s.valid_points > 2000 && s.valid_points <= 2243,
        "{}",
        s.valid_points
    );
    // The observed surface is within a few centimetres of the GT translation.
    let gt = s.gt.unwrap();
    assert!(
        (s.centroid - gt.t).length() < m.diameter / 2.0,
        "{} vs {}",
        s.centroid,
        gt.t
    );
    // Observed points map into the model's bounding sphere under the GT pose.
    let inv = gt.projected().unwrap().inverse();
    let r = m.diameter / 2.0 + 0.02;
    let mut inside = 0;
    for g in s.scene_geo.chunks_exact(6) {
        let p = DVec3::new(g[0] as f64, g[1] as f64, g[2] as f64) + s.centroid;
        if inv.apply(p).length() < r {
            inside += 1;
        }
    }
    assert!(inside > 950, "{inside}");
    let f = SampleConfig {
        crop: CropMode::Fixed(96),
        ..c
    };
    let s2 = sample_instance(&ds, &insts[0], 0, &models, &f, 0).unwrap();
    assert_eq!((s2.height, s2.width), (96, 96));
}

#[test]
fn towards_camera_normals_face_the_camera_and_as_computed_keeps_the_raw_sign() {
    // The tiny scene's front face is a plane facing the camera: its outward normal is −z.
    let (_d, ds, models, inst) = open_tiny(true);
    let mut c = cfg(CropMode::Fixed(32), None);
    let s = sample_instance(&ds, &inst, 0, &models, &c, 1).unwrap();
    let to_camera = |g: &[f32]| {
        let p = Vec3::new(g[0], g[1], g[2]) + s.centroid.as_vec3();
        Vec3::new(g[3], g[4], g[5]).dot(-p)
    };
    assert!(s.scene_geo.chunks_exact(6).all(|g| to_camera(g) >= 0.0));
    let facing = s.scene_geo.chunks_exact(6).filter(|g| g[5] < -0.99).count();
    assert!(
        facing * 10 >= 9 * s.n_points(),
        "{facing} of {}",
        s.n_points()
    );

    // The reference convention differs from the oriented one only by per-point signs.
    c.normals = crate::sample::SceneNormals::AsComputed;
    let raw = sample_instance(&ds, &inst, 0, &models, &c, 1).unwrap();
    for (a, b) in s
        .scene_geo
        .chunks_exact(6)
        .zip(raw.scene_geo.chunks_exact(6))
    {
        assert_eq!(&a[..3], &b[..3]);
        let (na, nb) = (Vec3::new(a[3], a[4], a[5]), Vec3::new(b[3], b[4], b[5]));
        assert!((na - nb).length() < 1e-6 || (na + nb).length() < 1e-6);
    }
}

#[test]
fn scene_normals_parse_and_old_configs_read_as_the_reference_convention() {
    use crate::sample::SceneNormals;
    assert_eq!("towards_camera".parse(), Ok(SceneNormals::TowardsCamera));
    assert_eq!("as-computed".parse(), Ok(SceneNormals::AsComputed));
    assert!("outward".parse::<SceneNormals>().is_err());
    let old =
        r#"{"n_points":10,"m_points":10,"crop":{"Fixed":32},"augment":null,"min_valid_points":5}"#;
    let c: SampleConfig = serde_json::from_str(old).unwrap();
    assert_eq!(c.normals, SceneNormals::AsComputed);
}
