use super::*;
use crate::metrics::{mspd_f64, mssd_f64};
use crate::model::{ContinuousSymmetry, Symmetries};
use glam::{DMat3, DVec3};

fn gt(im: u32, gt_id: u32, obj: u32, visib: f64) -> Bop19Gt {
    Bop19Gt {
        scene_id: 1,
        im_id: im,
        gt_id,
        obj_id: obj,
        pose: Pose::from_translation(DVec3::new(0.0, 0.0, 1000.0)),
        visib_fract: visib,
    }
}

fn est(im: u32, obj: u32, score: f64) -> Bop19Est {
    Bop19Est {
        scene_id: 1,
        im_id: im,
        obj_id: obj,
        score,
        pose: Pose::from_translation(DVec3::new(0.0, 0.0, 1000.0)),
    }
}

#[test]
fn grid_is_numpy_arange() {
    let g = bop19_grid(0.05, 0.05, 10);
    // np.arange(0.05, 0.51, 0.05), printed with repr by Python.
    let want = [
        0.05,
        0.1,
        0.15000000000000002,
        0.2,
        0.25,
        0.3,
        0.35000000000000003,
        0.4,
        0.45,
        0.5,
    ];
    assert_eq!(g, want);
    assert_eq!(bop19_grid(5.0, 5.0, 10)[9], 50.0);
}

#[test]
fn np_mean_is_pairwise() {
    // np.mean([0.1] * 10) is 0.1; a left-to-right sum gives 0.09999999999999999.
    assert_eq!(np_mean(&[0.1; 10]), 0.1);
    assert_ne!([0.1f64; 10].iter().sum::<f64>() / 10.0, 0.1);
    assert!(np_mean(&[]).is_nan());
    assert_eq!(np_mean(&[1.0, 2.0]), 1.5);
}

#[test]
fn targets_and_visibility_filter() {
    // Image 0: obj 1 three times (visib 0.05, 0.5, 0.1), obj 2 once at 0.09; image 1: only
    // obj 2 at 0.02 (no target at all).
    let gts = vec![
        gt(0, 0, 1, 0.05),
        gt(0, 1, 1, 0.5),
        gt(0, 2, 1, 0.1),
        gt(0, 3, 2, 0.09),
        gt(1, 0, 2, 0.02),
    ];
    let t = enumerate_targets(&gts, 0.1);
    assert_eq!(
        t,
        vec![Target {
            scene_id: 1,
            im_id: 0,
            obj_id: 1,
            inst_count: 2
        }]
    );
    let works = plan(&gts, &[], &t);
    assert_eq!(works.len(), 1, "an image without targets is not scored");
    // visib_fract = 0.1 passes (>=), 0.05 and the non-target obj 2 do not.
    assert_eq!(works[0].valid, vec![false, true, true, false]);
    // With the filter at 0 every instance is a target.
    let all = enumerate_targets(&gts, 0.0);
    assert_eq!(all.len(), 3);
}

#[test]
fn valid_mask_takes_the_most_visible() {
    // A targets file may ask for fewer instances than pass the filter: the most visible win,
    // ties in gt_id order.
    let gts = [gt(0, 0, 1, 0.3), gt(0, 1, 1, 0.8), gt(0, 2, 1, 0.3)];
    let refs: Vec<&Bop19Gt> = gts.iter().collect();
    let mut t = BTreeMap::new();
    t.insert(1, 2);
    assert_eq!(valid_gt_mask(&refs, &t), vec![true, true, false]);
}

/// Two valid GT of obj 1; est A (score 0.9) has errors [0.04, 0.01], est B (0.5) [0.02, 0.03];
/// a third est C (0.1) is dropped by the per-target limit (2 instances).
fn two_by_two() -> (Vec<Bop19Gt>, Vec<Bop19Est>) {
    let gts = vec![gt(0, 0, 1, 0.9), gt(0, 1, 1, 0.9)];
    // File order: C, B, A (est_id 0, 1, 2).
    let ests = vec![est(0, 1, 0.1), est(0, 1, 0.5), est(0, 1, 0.9)];
    (gts, ests)
}

fn errors_of(score: f64) -> Vec<f64> {
    if score == 0.9 {
        vec![0.04, 0.01]
    } else if score == 0.5 {
        vec![0.02, 0.03]
    } else {
        vec![0.0, 0.0]
    }
}

#[test]
fn limit_matching_thresholds_recall() {
    let (gts, ests) = two_by_two();
    let targets = enumerate_targets(&gts, 0.1);
    let works = plan(&gts, &ests, &targets);
    let chosen: Vec<usize> = works[0].chosen[0].1.iter().map(|c| c.est_id).collect();
    assert_eq!(
        chosen,
        vec![2, 1],
        "decreasing score, C (perfect but lowest) dropped"
    );
    let errs: Vec<Vec<EstErrors>> = works
        .iter()
        .map(|w| image_errors(w, |e, g| vec![errors_of(e.score)[g.gt_id as usize]]))
        .collect();
    // θ = 0.05: A takes GT 1 (0.01), B then GT 0 (0.02).
    assert_eq!(
        match_image(&works[0], &errs[0], 0, 0.05),
        vec![Some(1), Some(2)]
    );
    // θ = 0.02: A takes GT 1; B's 0.02 is not strictly below 0.02, and GT 1 is taken.
    assert_eq!(
        match_image(&works[0], &errs[0], 0, 0.02),
        vec![None, Some(2)]
    );
    // θ = 0.01: nothing is strictly below.
    assert_eq!(match_image(&works[0], &errs[0], 0, 0.01), vec![None, None]);
    let ar = average_recall(&works, &errs, &single_grid(&[0.05, 0.02, 0.01]));
    assert_eq!(ar.recalls, vec![1.0, 0.5, 0.0]);
    assert_eq!(ar.ar, 0.5);
    assert_eq!(ar.targets, 2);
    assert_eq!(ar.per_object[&1], 0.5);
}

#[test]
fn greedy_not_optimal_and_duplicates_and_wrong_object() {
    // A high-scored estimate takes the GT a lower one needed: greedy, not an assignment. A
    // duplicate of a matched estimate cannot match twice; an estimate of an object absent from
    // the image is never evaluated.
    let gts = vec![gt(0, 0, 1, 1.0), gt(0, 1, 1, 1.0)];
    let ests = vec![est(0, 1, 0.9), est(0, 1, 0.5), est(0, 7, 1.0)];
    let targets = enumerate_targets(&gts, 0.1);
    let works = plan(&gts, &ests, &targets);
    assert_eq!(works[0].chosen.len(), 1, "obj 7 is no target");
    let errs: Vec<Vec<EstErrors>> = works
        .iter()
        .map(|w| {
            image_errors(w, |e, g| {
                // A: 0.01 to GT 0, 0.02 to GT 1; B: 0.015 to GT 0, 0.9 to GT 1.
                let v = match (e.score == 0.9, g.gt_id) {
                    (true, 0) => 0.01,
                    (true, _) => 0.02,
                    (false, 0) => 0.015,
                    (false, _) => 0.9,
                };
                vec![v]
            })
        })
        .collect();
    let c = recall_counts(&works, &errs, 0, 0.05);
    assert_eq!((c.tp, c.targets), (1, 2));
}

#[test]
fn missing_estimates_count_as_misses() {
    let gts = vec![gt(0, 0, 1, 1.0), gt(1, 0, 1, 1.0), gt(1, 1, 2, 0.5)];
    let ests = vec![est(1, 2, 1.0)];
    let works = plan(&gts, &ests, &enumerate_targets(&gts, 0.1));
    let errs: Vec<Vec<EstErrors>> = works
        .iter()
        .map(|w| image_errors(w, |_, _| vec![0.0]))
        .collect();
    let c = recall_counts(&works, &errs, 0, 0.05);
    assert_eq!((c.tp, c.targets), (1, 3));
    assert_eq!(c.per_object[&1], (0, 2));
    assert_eq!(c.per_object[&2], (1, 1));
    assert_eq!(recall(0, 0), 0.0);
}

#[test]
fn vsd_grid_order_is_tau_major() {
    let p = Bop19Params::default();
    let g = vsd_grid(&p);
    assert_eq!(g.len(), 100);
    assert_eq!(g[0], (0, 0.05));
    assert_eq!(g[10], (1, 0.05));
}

#[test]
fn vsd_on_a_tiny_depth_pair() {
    // A 6 × 1 image, distances given directly (mm), diameter 100, δ = 15.
    // px0: GT and est agree (1000 vs 1002), test 1000         → both visible, |Δ| = 2
    // px1: GT 1000, est 1040, test 1000 → est occluded? 1040 − 1000 = 40 > δ but est is
    //      visible because the GT is visible there and est > 0 (eq. 14) → |Δ| = 40
    // px2: GT only (est 0), test 1000                          → union only
    // px3: est only at 990, GT 0, test 1000                    → union only
    // px4: GT occluded (GT 1100, test 1000), est 0             → in neither mask
    // px5: no test reading (0): GT 1000, est 1010 visible      → |Δ| = 10
    let test = [1000.0, 1000.0, 1000.0, 1000.0, 1000.0, 0.0];
    let gtd = [1000.0, 1000.0, 1000.0, 0.0, 1100.0, 1000.0];
    let estd = [1002.0, 1040.0, 0.0, 990.0, 0.0, 1010.0];
    let taus = [0.05, 0.15, 0.5];
    let e = vsd_from_dist(&test, &estd, &gtd, 15.0, &taus, 100.0, true);
    // union 5 (px 0, 1, 2, 3, 5), intersection 3 (px 0, 1, 5): |Δ|/d = 0.02, 0.4, 0.1.
    // τ = 0.05: cost 2 → (2 + 2) / 5; τ = 0.15: cost 1 → 3 / 5; τ = 0.5: cost 0 → 2 / 5.
    assert_eq!(e, vec![4.0 / 5.0, 3.0 / 5.0, 2.0 / 5.0]);
    // Identical renders on a matching test image: 0 for every τ.
    let same = vsd_from_dist(&test, &gtd, &gtd, 15.0, &taus, 100.0, true);
    // px 3 (no GT) and px 4 (occluded) are in neither mask, so the union is px 0, 1, 2, 5.
    assert_eq!(same, vec![0.0; 3]);
    let z = [0.0; 6];
    assert_eq!(
        vsd_from_dist(&test, &z, &z, 15.0, &taus, 100.0, true),
        vec![1.0; 3]
    );
}

#[test]
fn vsd_identity_is_zero_and_occlusion_ignored() {
    // An object half hidden behind an occluder: the hidden half is in neither visibility
    // mask, so the correct pose scores 0 and a pose shifted in depth by 30 mm only over the
    // visible half scores 1 at τ ≤ 0.3.
    let gtd = [500.0; 8];
    let mut test = [500.0; 8];
    for t in test.iter_mut().skip(4) {
        *t = 300.0; // occluder in front
    }
    let taus = [0.05, 0.3, 0.35];
    assert_eq!(
        vsd_from_dist(&test, &gtd, &gtd, 15.0, &taus, 100.0, true),
        vec![0.0; 3]
    );
    let far = [530.0; 8];
    // est at 530: 530 − 500 = 30 > δ on the visible half, but the GT is visible there → in.
    let e = vsd_from_dist(&test, &far, &gtd, 15.0, &taus, 100.0, true);
    assert_eq!(e, vec![1.0, 1.0, 0.0]);
}

#[test]
fn depth_to_dist_and_sphere_overlap() {
    let k = Intrinsics::new(100.0, 200.0, 1.0, 0.0, 3, 1).unwrap();
    let d = depth_to_dist(&[10.0, 0.0, 10.0], &k);
    // u = 0: x̄ = −0.01 → √(0.01 + 100); u = 2: x̄ = 0.01.
    assert_eq!(d[1], 0.0);
    assert!((d[0] - (0.01f64 + 100.0).sqrt()).abs() < 1e-12);
    assert_eq!(d[0], d[2]);
    let a = DVec3::new(0.0, 0.0, 1000.0);
    assert!(sphere_projections_overlap(
        50.0,
        a,
        DVec3::new(99.0, 0.0, 1000.0)
    ));
    assert!(!sphere_projections_overlap(
        50.0,
        a,
        DVec3::new(100.0, 0.0, 1000.0)
    ));
    assert!(!sphere_projections_overlap(50.0, a, DVec3::ZERO));
}

#[test]
fn mssd_mspd_hand_cases() {
    // A ring of radius 50 mm in the z = 0 plane, continuous symmetry about z: a rotation of
    // the estimate about z by any angle costs at most the chord to the nearest discretised
    // step; a pure translation by (3, 4, 0) costs exactly 5 mm; the identity 0.
    let ring: Vec<DVec3> = (0..72)
        .map(|i| {
            let a = i as f64 * std::f64::consts::TAU / 72.0;
            DVec3::new(50.0 * a.cos(), 50.0 * a.sin(), 0.0)
        })
        .collect();
    let s = Symmetries {
        discrete: vec![],
        continuous: vec![ContinuousSymmetry {
            axis: DVec3::Z,
            offset: DVec3::ZERO,
        }],
    };
    let syms = s.transformations_bop(0.01);
    let gtp = Pose::new(DMat3::from_rotation_x(0.4), DVec3::new(10.0, -20.0, 800.0));
    assert_eq!(mssd_f64(&ring, &syms, &gtp, &gtp), 0.0);
    let angle = 0.3f64;
    let spun = gtp.compose(&Pose::from_axis_angle(DVec3::Z, angle));
    let step = std::f64::consts::TAU / 315.0;
    let nearest = (0..315)
        .map(|i| (angle - i as f64 * step).abs())
        .fold(f64::INFINITY, f64::min);
    let want = 2.0 * 50.0 * (nearest / 2.0).sin();
    assert!((mssd_f64(&ring, &syms, &spun, &gtp) - want).abs() < 1e-9);
    let shifted = Pose::new(gtp.r, gtp.t + DVec3::new(3.0, 4.0, 0.0));
    assert!((mssd_f64(&ring, &syms, &shifted, &gtp) - 5.0).abs() < 1e-9);
    // Without the symmetry the spin costs the full chord 2 r sin(0.15).
    let none = [Pose::IDENTITY];
    let chord = 2.0 * 50.0 * (angle / 2.0).sin();
    assert!((mssd_f64(&ring, &none, &spun, &gtp) - chord).abs() < 1e-9);
    // MSPD of a pure translation by 1 mm along x at z = 1000 with fx = 500: 0.5 px for every
    // point of a flat object facing the camera.
    let k = Intrinsics::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap();
    let face = Pose::from_translation(DVec3::new(0.0, 0.0, 1000.0));
    let moved = Pose::from_translation(DVec3::new(1.0, 0.0, 1000.0));
    assert!((mspd_f64(&ring, &none, &k, &moved, &face) - 0.5).abs() < 1e-12);
}

/// The pixels of a `w × h` image inside `window`, as a full image with 0 outside.
fn crop_window(full: &[f64], w: u32, window: [u32; 4]) -> DistWindow {
    let [x0, y0, ww, hh] = window;
    let mut dist = Vec::new();
    for v in y0..y0 + hh {
        for u in x0..x0 + ww {
            dist.push(full[(v * w + u) as usize]);
        }
    }
    DistWindow { window, dist }
}

proptest::proptest! {
    /// Renders that are 0 outside their windows give the same VSD windowed as on the full
    /// images, and a window's distances are the full image's bit for bit.
    #[test]
    fn windowed_vsd_equals_full_image_vsd(
        seed in 0u64..1000,
        ew in proptest::array::uniform4(0u32..12),
        gw in proptest::array::uniform4(0u32..12),
    ) {
        use rand::{RngExt, SeedableRng};
        let (w, h) = (12u32, 10u32);
        let k = Intrinsics::new(500.0, 510.0, 5.7, 4.2, w, h).unwrap();
        let fit = |r: [u32; 4]| {
            let x0 = r[0] % w;
            let y0 = r[1] % h;
            [x0, y0, r[2].min(w - x0), r[3].min(h - y0)]
        };
        let (ew, gw) = (fit(ew), fit(gw));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let n = (w * h) as usize;
        let test_depth: Vec<f64> = (0..n)
            .map(|_| if rng.random_bool(0.1) { 0.0 } else { rng.random_range(900.0..1100.0) })
            .collect();
        // A render: depth inside its window (some holes), 0 outside.
        let mut render = |win: [u32; 4]| {
            let mut d = vec![0.0; n];
            for v in win[1]..win[1] + win[3] {
                for u in win[0]..win[0] + win[2] {
                    if !rng.random_bool(0.2) {
                        d[(v * w + u) as usize] = rng.random_range(950.0..1050.0);
                    }
                }
            }
            d
        };
        let (est_depth, gt_depth) = (render(ew), render(gw));
        let dt = depth_to_dist(&test_depth, &k);
        let de = depth_to_dist(&est_depth, &k);
        let dg = depth_to_dist(&gt_depth, &k);
        let taus = [0.05, 0.2, 0.5];
        let full = vsd_from_dist(&dt, &de, &dg, 15.0, &taus, 100.0, true);
        let ewin = crop_window(&de, w, ew);
        let depth_in_window = crop_window(&est_depth, w, ew);
        proptest::prop_assert_eq!(
            &DistWindow::from_depth(&depth_in_window.dist, &k, ew),
            &ewin
        );
        let gwin = crop_window(&dg, w, gw);
        let windowed = vsd_windowed(&dt, w, &ewin, &gwin, 15.0, &taus, 100.0, true);
        proptest::prop_assert_eq!(full, windowed);
    }
}
