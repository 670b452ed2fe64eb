//! Tests of the inference pipeline on synthetic instances and the tiny written dataset.

use super::*;
use crate::dataset::pose::geodesic_angle;
use crate::net::BicoNetConfig;
use crate::solver::AveragingMode;
use glam::DVec3;

fn truth() -> Pose {
    let r = Pose::from_axis_angle(DVec3::new(0.3, -0.5, 0.8).normalize(), 0.25).r;
    Pose::new(r, DVec3::new(0.02, -0.01, 0.6))
}

fn all_variants() -> Vec<Variant> {
    let mut v: Vec<Variant> = Method::ALL.iter().map(|&m| Variant::new(m)).collect();
    for mode in [
        AveragingMode::Parity,
        AveragingMode::Proper,
        AveragingMode::ProperQuaternion,
    ] {
        v.push(Variant {
            method: Method::Full,
            mode,
        });
    }
    v
}

#[test]
fn every_variant_gives_a_finite_pose_from_a_random_small_net() {
    let device = Device::flex();
    device.seed(5);
    let mut cfg = BicoNetConfig::small(1);
    cfg.n_points = 128;
    cfg.m_points = 128;
    let net = BicoNet::new(&cfg, &device);
    let s = InstanceSample::synthetic(&truth(), (32, 32), (128, 128, 64), 3);
    let out = forward_sample(&net, &s, &device).unwrap();
    assert_eq!(out.pose_quat.len(), 128 * 4);
    // A random network's BCM outputs span a tiny volume: let RANSAC accept small triangles.
    let base = InferOptions::default();
    let opts = InferOptions {
        z: 20,
        ransac: RansacConfig {
            min_triangle_area_m2: 1e-16,
            ..base.ransac
        },
        ..base
    };
    let variants = all_variants();
    let res = infer_instance(&s, Some(&out), &variants, &opts, 0.0);
    assert_eq!(res.len(), variants.len());
    for (v, r) in variants.iter().zip(&res) {
        let InstancePose {
            pose,
            seconds,
            score,
        } = r.as_ref().unwrap_or_else(|e| panic!("{v}: {e}"));
        assert!(pose.is_finite() && *seconds >= 0.0, "{v}");
        assert!((0.0..=1.0).contains(score), "{v}: score {score}");
        if v.mode != AveragingMode::Parity {
            assert!(
                pose.orthonormality_error() < 1e-5,
                "{v}: {}",
                pose.orthonormality_error()
            );
            assert!((pose.r.determinant() - 1.0).abs() < 1e-5, "{v}");
        }
    }
    // Same inputs, same poses (seeded FPS and RANSAC).
    let again = infer_instance(&s, Some(&out), &variants, &opts, 0.0);
    for (a, b) in res.iter().zip(&again) {
        let (a, b) = (a.as_ref().unwrap(), b.as_ref().unwrap());
        assert_eq!((a.pose, a.score), (b.pose, b.score));
    }
    // Without the network outputs, only ICP works.
    let no_net = infer_instance(&s, None, &variants, &opts, 0.0);
    for (v, r) in variants.iter().zip(&no_net) {
        assert_eq!(r.is_ok(), v.method == Method::Icp, "{v}");
    }
}

#[test]
fn perfect_outputs_recover_the_pose_in_every_network_variant() {
    // Outputs a perfect network would give: exact correspondences and per-point poses.
    let gt = truth();
    let s = InstanceSample::synthetic(&gt, (16, 16), (200, 200, 50), 8);
    let rc = gt.r.as_mat3();
    let t_c = (gt.t - s.centroid).as_vec3();
    let inv = |p: Vec3| rc.transpose() * (p - t_c);
    let (n, m) = (s.n_points(), s.m_points());
    let mut o = NetOutputs {
        bcm_s_coords: vec![],
        bcm_s_normals: vec![],
        bcm_m_coords: vec![],
        bcm_m_normals: vec![],
        pose_quat: vec![],
        pose_trans: vec![],
    };
    let q = Quat::from_mat3(&rc);
    for i in 0..n {
        let p = v3(&s.scene_geo, i, 6);
        let nn = Vec3::new(
            s.scene_geo[6 * i + 3],
            s.scene_geo[6 * i + 4],
            s.scene_geo[6 * i + 5],
        );
        o.bcm_s_coords.extend_from_slice(&inv(p).to_array());
        o.bcm_s_normals
            .extend_from_slice(&(rc.transpose() * nn).to_array());
        o.pose_quat.extend_from_slice(&[q.w, q.x, q.y, q.z]);
        o.pose_trans.extend_from_slice(&(t_c - p).to_array());
    }
    for j in 0..m {
        let c = v3(&s.model_geo, j, 6);
        let nn = Vec3::new(
            s.model_geo[6 * j + 3],
            s.model_geo[6 * j + 4],
            s.model_geo[6 * j + 5],
        );
        o.bcm_m_coords.extend_from_slice(&(rc * c + t_c).to_array());
        o.bcm_m_normals.extend_from_slice(&(rc * nn).to_array());
    }
    let opts = InferOptions {
        z: 16,
        ..InferOptions::default()
    };
    let variants: Vec<Variant> = Method::ALL
        .iter()
        .filter(|m| m.needs_net())
        .map(|&m| Variant::new(m))
        .collect();
    for (v, r) in variants
        .iter()
        .zip(infer_instance(&s, Some(&o), &variants, &opts, 0.0))
    {
        let r = r.unwrap_or_else(|e| panic!("{v}: {e}"));
        let p = r.pose;
        let re = geodesic_angle(&p.r, &gt.r).to_degrees();
        let te = (p.t - gt.t).length();
        assert!(re < 0.05 && te < 1e-4, "{v}: {re}° {te} m");
        // Every exact correspondence agrees with the recovered pose.
        assert!(r.score > 0.999, "{v}: score {}", r.score);
    }
}

#[test]
fn icp_recovers_a_known_pose_on_a_synthetic_instance() {
    let gt = truth();
    let s = InstanceSample::synthetic(&gt, (8, 8), (400, 400, 10), 21);
    let opts = InferOptions::default();
    let r = infer_instance(&s, None, &[Variant::new(Method::Icp)], &opts, 0.0);
    let p = &r[0].as_ref().unwrap().pose;
    let re = geodesic_angle(&p.r, &gt.r).to_degrees();
    let te = (p.t - gt.t).length();
    assert!(re < 0.5 && te < 1e-3, "{re}° {te} m");
}

#[test]
fn estimate_split_icp_without_a_model_and_counts_failures() {
    let dir = tempfile::tempdir().unwrap();
    crate::sample::tests::tiny_dataset(dir.path(), true);
    let ds = Dataset::open(dir.path()).unwrap();
    let opts = InferOptions {
        icp_sample: SampleConfig {
            n_points: 200,
            m_points: 200,
            ..InferOptions::default().icp_sample
        },
        ..InferOptions::default()
    };
    let mut calls = 0;
    let v = [Variant::new(Method::Icp)];
    let r = estimate_split(&ds, "test", None, &v, &opts, &mut |d, t| {
        calls += 1;
        assert!(d <= t);
    })
    .unwrap();
    assert_eq!((r.instances, r.no_valid_depth, calls), (1, 0, 1));
    let e = &r.variants[0].estimates[0];
    assert_eq!((e.scene_id, e.im_id, e.obj_id), (1, 0, 1));
    assert!(e.time > 0.0 && e.pose.is_finite());
    // The BOP score is ICP's fitness, not a constant.
    assert!(e.score > 0.0 && e.score <= 1.0, "score {}", e.score);
    // ICP puts a face of the cube (front or back: it cannot tell) on the observed plane
    // z = 0.48 m, centred on it.
    let t = e.pose.t;
    assert!(t.x.abs() < 5e-3 && t.y.abs() < 5e-3, "{t}");
    assert!(((t.z - 0.48).abs() - 0.02).abs() < 3e-3, "{t}");
    // A network variant without a model is refused.
    let e = estimate_split(
        &ds,
        "test",
        None,
        &[Variant::default()],
        &opts,
        &mut |_, _| {},
    );
    assert!(matches!(e, Err(InferError::NeedsModel(_))));

    let dir2 = tempfile::tempdir().unwrap();
    crate::sample::tests::tiny_dataset(dir2.path(), false);
    let ds2 = Dataset::open(dir2.path()).unwrap();
    let r = estimate_split(&ds2, "test", None, &v, &opts, &mut |_, _| {}).unwrap();
    assert_eq!((r.no_valid_depth, r.variants[0].failures), (1, 1));
    assert!(r.variants[0].estimates.is_empty());
}

#[test]
fn icp_samples_its_own_points_whatever_the_networks_n() {
    let dir = tempfile::tempdir().unwrap();
    crate::sample::tests::tiny_dataset(dir.path(), true);
    let ds = Dataset::open(dir.path()).unwrap();
    let device = Device::flex();
    device.seed(9);
    let opts = InferOptions {
        icp_sample: SampleConfig {
            n_points: 200,
            m_points: 200,
            ..InferOptions::default().icp_sample
        },
        ..InferOptions::default()
    };
    let v = [Variant::new(Method::Icp), Variant::new(Method::FullIcp)];
    let alone = estimate_split(&ds, "test", None, &v[..1], &opts, &mut |_, _| {}).unwrap();
    let alone = alone.variants[0].estimates[0].pose;
    for n in [32, 64] {
        let mut cfg = BicoNetConfig::small(1);
        cfg.n_points = n;
        cfg.m_points = n;
        let net = BicoNet::new(&cfg, &device);
        let manifest = RunManifest {
            sample: SampleConfig {
                n_points: n,
                m_points: n,
                ..opts.icp_sample.clone()
            },
            net: cfg,
            objects: vec![1],
            dataset: dir.path().to_path_buf(),
            split_train: "test".into(),
            split_val: "test".into(),
            seed: 0,
            epoch: 0,
            best_epoch: None,
            best_val_adds: None,
        };
        let r = estimate_split(
            &ds,
            "test",
            Some((&manifest, &net)),
            &v,
            &opts,
            &mut |_, _| {},
        )
        .unwrap();
        // `icp` is the same pose as without a network, bit for bit: it never saw the N points.
        assert_eq!(r.variants[0].estimates[0].pose, alone, "N = {n}");
        // `full+icp` refines in the same camera frame: a finite pose near the observed
        // surface (the cube's front face is at z = 0.48 m, its centre 2 cm behind).
        let p = r.variants[1].estimates[0].pose;
        assert!(
            p.is_finite() && (p.t.z - 0.49).abs() < 0.05,
            "N = {n}: {}",
            p.t
        );
    }
}
