//! The guarantees every model shares, tested through the pipeline ([`NoiseChain`],
//! [`RgbNoiseChain`]): AVX2 and baseline paths give the same bits, level 0 is the identity,
//! the clean depth is never modified, results are deterministic on any thread count, output
//! depths are finite and non-negative, recipes round-trip through serde; and the moments of
//! the normal sampler the models draw from.

use super::test_util::*;
use super::*;
use glam::Vec3;
use image::RgbImage;
use proptest::prelude::*;

/// A scene with everything the models react to: a wall at 2.03 m, a box at 1.01 m (steps), a
/// tilted patch (grazing normals), a hole, dark pixels.
fn rich_scene(w: u32, h: u32) -> (DepthMap, Vec<Vec3>, RgbImage) {
    // Off the 1/8-px disparity lattice of the test camera (f·b = 4.5 m·px).
    let mut d = plane(w, h, 2.03);
    let mut n = facing(w, h);
    let mut rgb = RgbImage::from_pixel(w, h, image::Rgb([128, 128, 128]));
    for v in 0..h {
        for u in 0..w {
            let i = (v * w + u) as usize;
            if (w / 4..w / 2).contains(&u) && (h / 4..3 * h / 4).contains(&v) {
                d.data[i] = 1.01;
            }
            if u >= 3 * w / 4 {
                // About 84° from the pixel's viewing ray.
                let ray = Vec3::new((u as f32 - 31.5) / 60.0, (v as f32 - 23.5) / 60.0, 1.0);
                n[i] = (-ray + 10.0 * ray.cross(Vec3::Y)).normalize();
            }
            if u < 3 && v < 3 {
                d.data[i] = 0.0;
                n[i] = Vec3::ZERO;
            }
            if v >= h - 2 {
                rgb.put_pixel(u, v, image::Rgb([5, 5, 5]));
            }
        }
    }
    (d, n, rgb)
}

/// The AVX2 build of the row loops (`simd`) computes the same bits as the baseline build:
/// every depth model, the full chain at two levels, and every RGB model, on a frame whose
/// width is not a multiple of 8 or 16 (remainders), with holes, NaN, negative and huge
/// values among the readings, and random normals.
#[test]
fn avx2_and_baseline_paths_give_identical_bits() {
    if !bico_dataset::simd::cpu_has_avx2() {
        bico_dataset::test_skip::skip(
            bico_dataset::test_skip::Need::Platform,
            "this CPU has no AVX2, so there is only the baseline path",
        );
        return;
    }
    let (w, h) = (203, 61);
    let k = camera(w, h);
    let (mut d, mut n, mut rgb) = rich_scene(w, h);
    let mut r = Normals::from_seed(77);
    for (i, z) in d.data.iter_mut().enumerate() {
        match i % 97 {
            0 => *z = f32::NAN,
            1 => *z = -1.0,
            2 => *z = 1e30,
            3 => *z = 0.0,
            _ => *z += 0.3 * r.uniform() as f32,
        }
    }
    for x in n.iter_mut().skip(5).step_by(3) {
        let (a, b) = r.normal_pair();
        *x = Vec3::new(a, b, -1.0 - r.uniform() as f32);
    }
    for p in rgb.pixels_mut() {
        *p = image::Rgb([r.next_u64() as u8, r.next_u64() as u8, r.next_u64() as u8]);
    }
    let input = SensorInput::new(&d, &k)
        .unwrap()
        .with_normals(&n)
        .unwrap()
        .with_rgb(&rgb)
        .unwrap();
    let bits = |m: &DepthMap| m.data.iter().map(|z| z.to_bits()).collect::<Vec<_>>();
    let mut chains: Vec<(String, NoiseChain)> = DepthNoiseModel::all_defaults()
        .into_iter()
        .map(|m| (m.name().to_string(), NoiseChain::new(vec![m])))
        .collect();
    for level in [1.0, 2.5] {
        let all = DepthNoiseModel::all_defaults()
            .into_iter()
            .map(|m| m.with_level(level))
            .collect();
        chains.push((format!("all at level {level}"), NoiseChain::new(all)));
    }
    for (name, chain) in &chains {
        let wide = chain.apply(&input, 5);
        let base = bico_dataset::simd::on_baseline(|| chain.apply(&input, 5));
        assert!(bits(&wide) == bits(&base), "{name}: the two paths differ");
        // The comparison means something: the model changed the frame.
        assert!(bits(&wide) != bits(&input.clean_depth().clone()), "{name}");
    }
    for m in RgbNoiseModel::all_defaults() {
        let chain = RgbNoiseChain::new(vec![m.clone()]);
        let wide = chain.apply(&rgb, 9);
        let base = bico_dataset::simd::on_baseline(|| chain.apply(&rgb, 9));
        assert!(wide == base, "{}: the two paths differ", m.name());
        assert!(wide != rgb, "{}", m.name());
    }
}

#[test]
fn level_zero_is_identity_for_every_model() {
    let k = camera(64, 48);
    let (d, n, rgb) = rich_scene(64, 48);
    let input = SensorInput::new(&d, &k)
        .unwrap()
        .with_normals(&n)
        .unwrap()
        .with_rgb(&rgb)
        .unwrap();
    for m in DepthNoiseModel::all_defaults() {
        let name = m.name();
        let chain = NoiseChain::new(vec![m.with_level(0.0)]);
        assert!(
            chain.apply(&input, 7).data == d.data,
            "{name} changed depth at level 0"
        );
    }
    // And every model at level 4 does change something on this scene (at level 1 the
    // 64×48 frame expects only 1.5 random holes).
    for m in DepthNoiseModel::all_defaults() {
        let name = m.name();
        let chain = NoiseChain::new(vec![m.with_level(4.0)]);
        assert!(
            chain.apply(&input, 7).data != d.data,
            "{name} had no effect"
        );
    }
}

#[test]
fn full_chain_keeps_clean_depth_and_is_deterministic() {
    let k = camera(64, 48);
    let (d, n, rgb) = rich_scene(64, 48);
    let before = d.clone();
    let input = SensorInput::new(&d, &k)
        .unwrap()
        .with_normals(&n)
        .unwrap()
        .with_rgb(&rgb)
        .unwrap();
    let chain = NoiseChain::new(DepthNoiseModel::all_defaults());
    let a = chain.apply(&input, 42);
    let b = chain.apply(&input, 42);
    let c = chain.apply(&input, 43);
    assert_eq!(d, before, "clean depth modified");
    let bytes = |m: &DepthMap| m.data.iter().map(|z| z.to_bits()).collect::<Vec<_>>();
    assert_eq!(bytes(&a), bytes(&b));
    assert_ne!(bytes(&a), bytes(&c));
    // Same bytes with a single-threaded pool.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let single = pool.install(|| chain.apply(&input, 42));
    assert_eq!(bytes(&a), bytes(&single));
}

#[test]
fn serde_round_trip_with_defaults_filled_in() {
    let chain = NoiseChain::new(DepthNoiseModel::all_defaults());
    let s = serde_json::to_string(&chain).unwrap();
    let back: NoiseChain = serde_json::from_str(&s).unwrap();
    assert_eq!(back, chain);
    let partial: DepthNoiseModel =
        serde_json::from_str(r#"{"model": "kinect_v1", "level": 2.0}"#).unwrap();
    assert_eq!(
        partial,
        DepthNoiseModel::KinectV1(KinectV1::default().with_level(2.0))
    );
    assert!(serde_json::from_str::<DepthNoiseModel>(r#"{"model": "nope"}"#).is_err());
}

/// 10^6 Box–Muller samples (a quarter from `normal`, a quarter from `normal_pair`, half
/// from the bulk row streams of 250 rows): mean 0, variance 1, kurtosis 3, and the two-sided tail
/// probabilities at 1, 2 and 3.5 σ.
#[test]
fn normal_sampler_moments_and_tails() {
    let mut n = Normals::for_row(123, 4);
    let mut xs: Vec<f64> = (0..250_000).map(|_| n.normal() as f64).collect();
    for _ in 0..125_000 {
        let (a, b) = n.normal_pair();
        xs.extend([a as f64, b as f64]);
    }
    let (mut a, mut b) = (vec![0.0f32; 500], vec![0.0f32; 500]);
    let mut row = vec![0.0f32; 1000];
    for r in 0..250 {
        let mut bulk = RowNormals::for_row(124, r);
        bulk.fill_pairs(&mut a, &mut b);
        bulk.fill(&mut row);
        xs.extend(a.iter().chain(&b).chain(&row).map(|x| *x as f64));
    }
    let len = xs.len() as f64;
    let m = xs.iter().sum::<f64>() / len;
    let var = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / len;
    let kurt = xs.iter().map(|x| (x - m).powi(4)).sum::<f64>() / len / (var * var);
    assert!(m.abs() < 0.005, "mean {m}");
    assert!((var - 1.0).abs() < 0.006, "var {var}");
    assert!((kurt - 3.0).abs() < 0.05, "kurtosis {kurt}");
    for (t, p) in [(1.0, 0.317_310_5), (2.0, 0.045_500_26), (3.5, 4.652_6e-4)] {
        let got = xs.iter().filter(|x| x.abs() > t).count() as f64 / len;
        let se = (p * (1.0 - p) / len).sqrt();
        assert!((got - p).abs() < 5.0 * se, "P(|x| > {t}) = {got}, want {p}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// Any depth map (holes, NaN, negatives, huge and tiny values): every model and the
    /// full chain give finite, non-negative depth; additive/multiplicative models never
    /// create a reading where there was none.
    #[test]
    fn never_nan_negative_or_invented(
        vals in proptest::collection::vec(
            prop_oneof![
                3 => 0.05f32..6.0,
                1 => Just(0.0f32),
                1 => Just(f32::NAN),
                1 => -5.0f32..0.0,
                1 => 1e-4f32..1e-2,
            ],
            16 * 12,
        ),
        level in 0.0f32..4.0,
        seed in any::<u64>(),
    ) {
        let k = camera(16, 12);
        let d = DepthMap { width: 16, height: 12, data: vals };
        let n = facing(16, 12);
        let input = SensorInput::new(&d, &k).unwrap().with_normals(&n).unwrap();
        let mut models = DepthNoiseModel::all_defaults();
        let all = NoiseChain::new(models.clone()).with_level(level);
        let out = all.apply(&input, seed);
        prop_assert!(out.data.iter().all(|z| z.is_finite() && *z >= 0.0));
        for m in models.drain(..) {
            let resamples = matches!(m, DepthNoiseModel::KinectV1(_) | DepthNoiseModel::AzureKinect(_));
            let name = m.name();
            let out = NoiseChain::new(vec![m.with_level(level)]).apply(&input, seed);
            for (c, o) in d.data.iter().zip(&out.data) {
                prop_assert!(o.is_finite() && *o >= 0.0, "{}: {}", name, o);
                if !resamples && !valid(*c) {
                    prop_assert_eq!(*o, 0.0, "{} invented a reading", name);
                }
            }
        }
    }
}
