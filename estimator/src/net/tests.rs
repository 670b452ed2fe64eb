//! Tests of the network, losses, training step and checkpoints at tiny sizes.

use burn::module::{Module, ModuleMapper, Param};
use burn::tensor::{Device, Tensor, TensorData};

use super::*;
use crate::sample::Batch;
use crate::train::loss::{bico_loss, pose_loss, quat_to_matrix, LossTargets};
use crate::train::step::{adam, forward_loss, train_step, train_step_accumulated};
use crate::train::SymRule;

/// The small topology at toy widths, for debug-mode tests.
fn tiny() -> BicoNetConfig {
    BicoNetConfig::toy(1)
}

fn tiny_batch(c: &BicoNetConfig, b: usize, seed: u64) -> Batch {
    Batch::synthetic(b, c.crop, c.crop, c.n_points, c.m_points, c.k_points, seed)
}

fn run(model: &BicoNet, batch: &Batch, device: &Device) -> BicoOutput {
    model.forward_inputs(batch.to_inputs(device).unwrap())
}

fn host(t: Tensor<3>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().unwrap()
}

fn assert_unit_rows(t: Tensor<3>, c: usize) {
    for row in host(t).chunks(c) {
        let n: f32 = row.iter().map(|v| v * v).sum::<f32>().sqrt();
        assert!((n - 1.0).abs() < 1e-4, "row norm {n}");
    }
}

#[test]
fn small_forward_shapes_and_unit_outputs() {
    let device = Device::flex();
    let mut c = tiny();
    c.n_classes = 3;
    let model = BicoNet::new(&c, &device);
    let mut batch = tiny_batch(&c, 2, 1);
    batch.classes = vec![2, 0];
    let out = run(&model, &batch, &device);
    let (n, m) = (c.n_points, c.m_points);
    assert_eq!(out.bcm_s_coords.dims(), [2, n, 3]);
    assert_eq!(out.bcm_s_normals.dims(), [2, n, 3]);
    assert_eq!(out.bcm_m_coords.dims(), [2, m, 3]);
    assert_eq!(out.bcm_m_normals.dims(), [2, m, 3]);
    assert_eq!(out.pose_quat.dims(), [2, n, 4]);
    assert_eq!(out.pose_trans.dims(), [2, n, 3]);
    assert_unit_rows(out.pose_quat.clone(), 4);
    assert_unit_rows(out.bcm_s_normals.clone(), 3);
    assert_unit_rows(out.bcm_m_normals.clone(), 3);
    // Class selection: instance 0 with class 2 equals the single-instance run with class 2.
    let mut one = batch.clone();
    one.batch = 1;
    one.image.truncate(3 * c.crop * c.crop);
    one.choose.truncate(n);
    one.scene_geo.truncate(n * 6);
    one.model_geo.truncate(m * 6);
    one.model_rgb.truncate(m * 3);
    one.loss_points.truncate(c.k_points * 3);
    one.gt_rot.truncate(9);
    one.gt_trans.truncate(3);
    one.classes = vec![2];
    one.adds = vec![false];
    one.symmetries.truncate(1);
    let single = run(&model, &one, &device);
    let a = host(out.pose_trans.narrow(0, 0, 1));
    let b = host(single.pose_trans);
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() < 1e-5, "{x} vs {y}");
    }
    // And another class gives different outputs.
    one.classes = vec![1];
    let other = host(run(&model, &one, &device).pose_trans);
    assert!(other.iter().zip(&b).any(|(x, y)| (x - y).abs() > 1e-6));
}

#[test]
fn paper_parameter_counts_match_spec() {
    // Parameters are lazy: counting allocates nothing.
    let device = Device::flex();
    let model = BicoNet::new(&BicoNetConfig::paper(21), &device);
    assert_eq!(model.cnn.trunk.num_params(), 11_166_912);
    assert_eq!(model.cnn.psp.num_params(), 3_671_040);
    assert_eq!(model.cnn.decoder_params(), 2_546_083);
    assert_eq!(model.cnn.num_params(), 17_384_035);
    assert_eq!(model.feat.num_params(), 1_397_504);
    assert_eq!(model.modelfeat.num_params(), 1_395_648);
    assert_eq!(
        model.global_s.num_params() + model.pose_s.num_params() + model.global_m.num_params(),
        2_101_248
    );
    assert_eq!(model.head_params(), 14_086_159);
    assert_eq!(model.num_params(), 36_364_594);
}

#[test]
fn paper_forward_shapes_at_tiny_crop() {
    let device = Device::flex();
    let mut c = BicoNetConfig::paper(1);
    c.n_points = 8;
    c.m_points = 8;
    c.k_points = 8;
    c.crop = 16;
    let model = BicoNet::new(&c, &device);
    let out = run(&model, &tiny_batch(&c, 1, 2), &device);
    assert_eq!(out.bcm_s_coords.dims(), [1, 8, 3]);
    assert_eq!(out.bcm_m_normals.dims(), [1, 8, 3]);
    assert_eq!(out.pose_quat.dims(), [1, 8, 4]);
    assert_unit_rows(out.pose_quat, 4);
}

/// Outputs that are exactly the targets of the GT pose.
fn perfect_output(t: &LossTargets) -> BicoOutput {
    let [b, n, _] = t.scene_points.dims();
    let r = t.gt_rot.clone();
    let tt = t.gt_trans.clone().unsqueeze_dim::<3>(1);
    // Quaternion of each GT rotation (host side; these rotations have w > 0.1 or are fine via
    // Shepperd's method).
    let rot = t.gt_rot.clone().into_data().try_into_vec::<f32>().unwrap();
    let mut q = Vec::new();
    for k in 0..b {
        let m = &rot[9 * k..9 * k + 9];
        let tr = m[0] + m[4] + m[8];
        let quat = if tr > 0.0 {
            let s = (tr + 1.0).sqrt() * 2.0;
            [
                0.25 * s,
                (m[7] - m[5]) / s,
                (m[2] - m[6]) / s,
                (m[3] - m[1]) / s,
            ]
        } else if m[0] > m[4] && m[0] > m[8] {
            let s = (1.0 + m[0] - m[4] - m[8]).sqrt() * 2.0;
            [
                (m[7] - m[5]) / s,
                0.25 * s,
                (m[1] + m[3]) / s,
                (m[2] + m[6]) / s,
            ]
        } else if m[4] > m[8] {
            let s = (1.0 + m[4] - m[0] - m[8]).sqrt() * 2.0;
            [
                (m[2] - m[6]) / s,
                (m[1] + m[3]) / s,
                0.25 * s,
                (m[5] + m[7]) / s,
            ]
        } else {
            let s = (1.0 + m[8] - m[0] - m[4]).sqrt() * 2.0;
            [
                (m[3] - m[1]) / s,
                (m[2] + m[6]) / s,
                (m[5] + m[7]) / s,
                0.25 * s,
            ]
        };
        for _ in 0..n {
            q.extend_from_slice(&quat);
        }
    }
    let device = t.gt_rot.device();
    BicoOutput {
        bcm_s_coords: (t.scene_points.clone() - tt.clone()).matmul(r.clone()),
        bcm_s_normals: t.scene_normals.clone().matmul(r.clone()),
        bcm_m_coords: t.model_points.clone().matmul(r.clone().swap_dims(1, 2)) + tt.clone(),
        bcm_m_normals: t.model_normals.clone().matmul(r.swap_dims(1, 2)),
        pose_quat: Tensor::<3>::from_data(TensorData::new(q, [b, n, 4]), &device),
        pose_trans: tt.expand([b, n, 3]) - t.scene_points.clone(),
    }
}

#[test]
fn loss_is_minimal_for_perfect_predictions() {
    let device = Device::flex();
    let c = tiny();
    let t = tiny_batch(&c, 3, 4).to_tensors(&device).unwrap();
    let out = perfect_output(&t.targets);
    // The synthetic scene is the posed model, so the BCM-S coordinate target is the model point.
    let terms = bico_loss(&out, &t.targets).terms();
    assert!(terms.bcm_s < 1e-5, "{terms:?}");
    assert!(terms.bcm_m < 1e-5, "{terms:?}");
    assert!(terms.normal_s < 1e-5, "{terms:?}");
    assert!(terms.normal_m < 1e-5, "{terms:?}");
    assert!(terms.pose < 1e-5, "{terms:?}");
    assert!(terms.total < 1e-4, "{terms:?}");
    // The mean-predicted-pose reference of perfect predictions is the GT pose.
    let mut targets = t.targets.clone();
    targets.adds = vec![true, false, true];
    let with_mean = bico_loss(&out, &targets.with_mean_pose_reference(&out)).terms();
    assert!(with_mean.total < 1e-4, "{with_mean:?}");
    // A perturbed prediction costs exactly its offset in the BCM-S term.
    let mut shifted = out.clone();
    shifted.bcm_s_coords = shifted.bcm_s_coords.add_scalar(0.01);
    let s = bico_loss(&shifted, &t.targets).terms();
    assert!((s.bcm_s - 0.01 * 3f32.sqrt()).abs() < 1e-5, "{s:?}");
    assert!((s.total - s.bcm_s - terms.total).abs() < 1e-4, "{s:?}");
}

/// Host ADD / ADD-S of per-point poses, for comparison.
#[allow(clippy::too_many_arguments)]
fn host_pose_loss(
    q: &[f32],
    tr: &[f32],
    p: &[f32],
    x: &[f32],
    rg: &[f32],
    tg: &[f32],
    n: usize,
    k: usize,
    adds: bool,
) -> f32 {
    let mut total = 0.0f64;
    for i in 0..n {
        let qi = &q[4 * i..4 * i + 4];
        let l = qi.iter().map(|v| v * v).sum::<f32>().sqrt();
        let (w, a, b, c) = (qi[0] / l, qi[1] / l, qi[2] / l, qi[3] / l);
        let r = [
            1.0 - 2.0 * (b * b + c * c),
            2.0 * (a * b - w * c),
            2.0 * (a * c + w * b),
            2.0 * (a * b + w * c),
            1.0 - 2.0 * (a * a + c * c),
            2.0 * (b * c - w * a),
            2.0 * (a * c - w * b),
            2.0 * (b * c + w * a),
            1.0 - 2.0 * (a * a + b * b),
        ];
        let ti: [f32; 3] = std::array::from_fn(|d| p[3 * i + d] + tr[3 * i + d]);
        let xf = |m: &[f32], v: &[f32], t: &[f32]| -> [f32; 3] {
            std::array::from_fn(|d| {
                m[3 * d] * v[0] + m[3 * d + 1] * v[1] + m[3 * d + 2] * v[2] + t[d]
            })
        };
        let gts: Vec<[f32; 3]> = (0..k).map(|j| xf(rg, &x[3 * j..3 * j + 3], tg)).collect();
        for j in 0..k {
            let pr = xf(&r, &x[3 * j..3 * j + 3], &ti);
            let dist = |g: &[f32; 3]| {
                ((pr[0] - g[0]).powi(2) + (pr[1] - g[1]).powi(2) + (pr[2] - g[2]).powi(2)).sqrt()
            };
            let d = if adds {
                gts.iter().map(dist).fold(f32::INFINITY, f32::min)
            } else {
                dist(&gts[j])
            };
            total += d as f64;
        }
    }
    (total / (n * k) as f64) as f32
}

#[test]
fn add_s_is_at_most_add_and_both_match_host() {
    let device = Device::flex();
    let (b, n, k) = (2usize, 6usize, 10usize);
    let batch = Batch::synthetic(b, 8, 8, n, k, k, 9);
    let t = batch.to_tensors(&device).unwrap();
    let q = Tensor::<3>::random(
        [b, n, 4],
        burn::tensor::Distribution::Uniform(-1.0, 1.0),
        &device,
    );
    let q = crate::net::heads::l2_normalise(q);
    let tr = Tensor::<3>::random(
        [b, n, 3],
        burn::tensor::Distribution::Uniform(-0.05, 0.05),
        &device,
    );
    let tg = &t.targets;
    let loss = |adds: &[bool]| {
        pose_loss(
            q.clone(),
            tr.clone(),
            tg.scene_points.clone(),
            tg.loss_points.clone(),
            tg.gt_rot.clone(),
            tg.gt_trans.clone(),
            adds,
        )
        .into_scalar::<f32>()
    };
    let add = loss(&[false, false]);
    let adds = loss(&[true, true]);
    let mixed = loss(&[true, false]);
    assert!(adds <= add + 1e-7, "ADD-S {adds} > ADD {add}");
    assert!(
        adds < add,
        "ADD-S should be strictly smaller on random poses"
    );
    let (hq, htr) = (host(q), host(tr));
    let hp = host(tg.scene_points.clone());
    let hx = host(tg.loss_points.clone());
    let hr = host(tg.gt_rot.clone());
    let ht = tg
        .gt_trans
        .clone()
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    let per = |i: usize, s: bool| {
        host_pose_loss(
            &hq[i * n * 4..],
            &htr[i * n * 3..],
            &hp[i * n * 3..],
            &hx[i * k * 3..],
            &hr[i * 9..],
            &ht[i * 3..],
            n,
            k,
            s,
        )
    };
    let h_add = (per(0, false) + per(1, false)) / 2.0;
    let h_adds = (per(0, true) + per(1, true)) / 2.0;
    let h_mixed = (per(0, true) + per(1, false)) / 2.0;
    assert!((add - h_add).abs() < 1e-5, "{add} vs host {h_add}");
    assert!((adds - h_adds).abs() < 1e-5, "{adds} vs host {h_adds}");
    assert!((mixed - h_mixed).abs() < 1e-5, "{mixed} vs host {h_mixed}");
}

#[test]
fn quaternion_matrix_is_a_rotation() {
    let device = Device::flex();
    let q = crate::net::heads::l2_normalise(Tensor::<3>::random(
        [1, 5, 4],
        burn::tensor::Distribution::Uniform(-1.0, 1.0),
        &device,
    ));
    let r = quat_to_matrix(q);
    let rtr = r.clone().swap_dims(2, 3).matmul(r);
    for (i, v) in rtr
        .into_data()
        .try_into_vec::<f32>()
        .unwrap()
        .iter()
        .enumerate()
    {
        let want = if (i % 9) % 4 == 0 { 1.0 } else { 0.0 };
        assert!((v - want).abs() < 1e-5, "RᵀR[{i}] = {v}");
    }
}

#[test]
fn pose_loss_gradient_matches_finite_differences() {
    let base = Device::flex();
    let ad = base.clone().autodiff();
    let (b, n, k) = (1usize, 3usize, 5usize);
    let batch = Batch::synthetic(b, 8, 8, n, k, k, 11);
    let t = batch.to_tensors(&base).unwrap().targets;
    let q0: Vec<f32> = vec![0.9, 0.1, -0.3, 0.2, 0.5, 0.5, 0.5, -0.5, 0.1, 0.7, 0.7, 0.1];
    let tr0: Vec<f32> = vec![0.01, -0.02, 0.03, 0.0, 0.01, -0.01, 0.02, 0.02, 0.0];
    let eval = |q: Vec<f32>, dev: &Device| {
        let qt = Tensor::<3>::from_data(TensorData::new(q, [b, n, 4]), dev);
        let qt = if dev.is_autodiff() {
            qt.require_grad()
        } else {
            qt
        };
        let loss = pose_loss(
            crate::net::heads::l2_normalise(qt.clone()),
            Tensor::<3>::from_data(TensorData::new(tr0.clone(), [b, n, 3]), dev),
            t.scene_points.clone().to_device(dev),
            t.loss_points.clone().to_device(dev),
            t.gt_rot.clone().to_device(dev),
            t.gt_trans.clone().to_device(dev),
            &[false],
        );
        (qt, loss)
    };
    let (qt, loss) = eval(q0.clone(), &ad);
    let grads = loss.backward();
    let g = qt
        .grad(&grads)
        .unwrap()
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    let h = 1e-3f32;
    for i in 0..q0.len() {
        let mut qp = q0.clone();
        qp[i] += h;
        let mut qm = q0.clone();
        qm[i] -= h;
        let lp = eval(qp, &base).1.into_scalar::<f32>();
        let lm = eval(qm, &base).1.into_scalar::<f32>();
        let fd = (lp - lm) / (2.0 * h);
        assert!(
            (fd - g[i]).abs() < 2e-3 + 0.02 * fd.abs(),
            "d/dq[{i}]: autodiff {} vs finite differences {fd}",
            g[i]
        );
    }
}

#[test]
fn overfits_one_batch() {
    let device = Device::flex().autodiff();
    let c = tiny();
    let mut model = BicoNet::new(&c, &device);
    let mut optim = adam();
    let batch = tiny_batch(&c, 2, 5);
    let mut first = None;
    let mut last = 0.0;
    for _ in 0..30 {
        let (m, r) = train_step(model, &mut optim, &batch, 2e-3, &device);
        model = m;
        let terms = r.unwrap();
        first.get_or_insert(terms.total);
        last = terms.total;
    }
    let first = first.unwrap();
    assert!(last < 0.5 * first, "loss {first} -> {last}");
}

#[test]
fn a_batch_split_over_threads_steps_like_the_whole_batch() {
    // Two one-instance parts weighted 1/2 each, run on two threads, must move the parameters
    // as the stacked batch of two does (up to float rounding); with seeded dropout the threads
    // must not change a bit against running the same parts one after the other.
    use crate::train::step::{train_step_planned, StepPlan};
    let device = Device::flex().autodiff();
    let eval = Device::flex();
    let step = |model: &BicoNet, micro: &[Batch], plan: StepPlan| {
        let (m, r) = train_step_planned(
            model.clone(),
            &mut adam(),
            micro,
            1e-3,
            SymRule::Nearest,
            &device,
            &plan,
        );
        assert_eq!(r.unwrap().len(), micro.len());
        m
    };
    let plan = |weights: Vec<f32>, dropout_seed: Option<u64>, parallel: bool| StepPlan {
        weights,
        dropout_seed,
        parallel,
    };
    let mut c = tiny();
    c.image.dropout = false;
    let (b1, b2) = (tiny_batch(&c, 1, 6), tiny_batch(&c, 1, 7));
    let whole = crate::train::data::stack(&[&b1, &b2]).unwrap();
    let parts = [b1, b2];
    let out = |m: &BicoNet| host(run(&m.valid().to_device(&eval), &whole, &eval).pose_trans);

    let model = BicoNet::new(&c, &device);
    let o0 = out(&model);
    let ow = out(&step(
        &model,
        std::slice::from_ref(&whole),
        plan(vec![], None, false),
    ));
    let os = out(&step(&model, &parts, plan(vec![0.5, 0.5], None, true)));
    let moved: f32 = o0.iter().zip(&ow).map(|(a, b)| (a - b).abs()).sum();
    let diff: f32 = ow.iter().zip(&os).map(|(a, b)| (a - b).abs()).sum();
    assert!(moved > 1e-4, "the step did not change the outputs");
    assert!(
        diff < 1e-3 * moved,
        "split step differs: {diff} vs moved {moved}"
    );

    c.image.dropout = true;
    let model = BicoNet::new(&c, &device);
    let par = out(&step(&model, &parts, plan(vec![0.5, 0.5], Some(3), true)));
    let seq = out(&step(&model, &parts, plan(vec![0.5, 0.5], Some(3), false)));
    let other = out(&step(&model, &parts, plan(vec![0.5, 0.5], Some(4), false)));
    assert_eq!(par, seq, "threads changed the result");
    assert_ne!(seq, other, "the dropout seed had no effect");
}

#[test]
fn accumulated_duplicate_batches_step_like_one() {
    // Adam's first step is invariant to the gradient's scale, so summing the gradients of the
    // same batch twice must move the parameters as one batch does.
    let device = Device::flex().autodiff();
    let c = tiny();
    let model = BicoNet::new(&c, &device);
    let batch = tiny_batch(&c, 1, 6);
    let (m1, r1) = train_step(model.clone(), &mut adam(), &batch, 1e-3, &device);
    let (m2, r2) = train_step_accumulated(
        model.clone(),
        &mut adam(),
        &[batch.clone(), batch.clone()],
        1e-3,
        SymRule::Nearest,
        &device,
    );
    assert_eq!(r2.unwrap().len(), 2);
    r1.unwrap();
    let eval = Device::flex();
    let o0 = host(run(&model.valid().to_device(&eval), &batch, &eval).pose_trans);
    let o1 = host(run(&m1.valid().to_device(&eval), &batch, &eval).pose_trans);
    let o2 = host(run(&m2.valid().to_device(&eval), &batch, &eval).pose_trans);
    let moved: f32 = o0.iter().zip(&o1).map(|(a, b)| (a - b).abs()).sum();
    let diff: f32 = o1.iter().zip(&o2).map(|(a, b)| (a - b).abs()).sum();
    assert!(moved > 1e-4, "the step did not change the outputs");
    assert!(
        diff < 1e-3 * moved,
        "accumulated step differs: {diff} vs moved {moved}"
    );
}

#[test]
fn malformed_batch_is_rejected() {
    let device = Device::flex().autodiff();
    let c = tiny();
    let model = BicoNet::new(&c, &device);
    let mut batch = tiny_batch(&c, 1, 7);
    batch.scene_geo.pop();
    let (_, r) = train_step(model, &mut adam(), &batch, 1e-3, &device);
    let msg = r.unwrap_err().to_string();
    assert!(msg.contains("scene_geo"), "{msg}");
}

#[test]
fn checkpoint_round_trip_gives_identical_outputs() {
    let device = Device::flex();
    let c = tiny();
    let model = BicoNet::new(&c, &device);
    let batch = tiny_batch(&c, 1, 8);
    let before = host(run(&model, &batch, &device).bcm_m_coords);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ck.bico");
    let ad = Device::flex().autodiff();
    let mut optim = adam();
    let (trained, r) = train_step(model.to_device(&ad).train(), &mut optim, &batch, 1e-3, &ad);
    r.unwrap();
    let (trained, r) = train_step(trained, &mut optim, &batch, 1e-3, &ad);
    r.unwrap();
    let trained = trained.valid().to_device(&device);
    save_checkpoint(&path, &trained, Some(&optim)).unwrap();
    let want = host(run(&trained, &batch, &device).bcm_m_coords);
    assert!(want.iter().zip(&before).any(|(a, b)| a != b));
    let ck = load_checkpoint(&path, Some(&c), &device).unwrap();
    assert_eq!(ck.config, c);
    assert!(ck.optimizer.is_some());
    let got = host(run(&ck.model, &batch, &device).bcm_m_coords);
    assert_eq!(got, want);
    // Loaded onto an autodiff device, training resumes with the stored Adam state.
    let ck = load_checkpoint(&path, Some(&c), &ad).unwrap();
    let mut resumed = ck.optimizer.unwrap();
    let (_, r) = train_step(ck.model, &mut resumed, &batch, 1e-3, &ad);
    assert!(r.unwrap().total.is_finite());
    // No optimiser: none comes back.
    save_checkpoint(&path, &trained, None).unwrap();
    assert!(load_checkpoint(&path, None, &device)
        .unwrap()
        .optimizer
        .is_none());
    // A different expected config is refused, naming the file.
    let mut other = c.clone();
    other.head[0] += 1;
    let err = load_checkpoint(&path, Some(&other), &device).unwrap_err();
    assert!(matches!(err, CheckpointError::ConfigMismatch { .. }));
    assert!(err.to_string().contains("ck.bico"), "{err}");
    // Truncated file: a format error naming the file.
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let err = load_checkpoint(&path, None, &device).unwrap_err();
    assert!(matches!(err, CheckpointError::Format { .. }), "{err}");
}

struct PoisonFirst {
    done: bool,
}

impl ModuleMapper for PoisonFirst {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        if self.done {
            return param;
        }
        self.done = true;
        param.map(|t| t.add_scalar(f32::NAN))
    }
}

#[test]
fn nan_checkpoint_is_rejected_naming_file_and_parameter() {
    let device = Device::flex();
    let c = tiny();
    let model = BicoNet::new(&c, &device).map(&mut PoisonFirst { done: false });
    assert!(checkpoint::first_non_finite_param(&model).is_some());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nan.bico");
    save_checkpoint(&path, &model, None).unwrap();
    let err = load_checkpoint(&path, Some(&c), &device).unwrap_err();
    match &err {
        CheckpointError::NonFinite { path: p, param } => {
            assert_eq!(p, &path);
            assert!(param.contains("cnn"), "parameter named {param}");
        }
        other => panic!("expected NonFinite, got {other}"),
    }
    assert!(err.to_string().contains("nan.bico"), "{err}");
    // A clean model passes the check.
    assert!(checkpoint::first_non_finite_param(&BicoNet::new(&c, &device)).is_none());
}

#[test]
fn config_round_trips_through_json_and_validates() {
    for c in [BicoNetConfig::paper(21), BicoNetConfig::small(1), tiny()] {
        let s = serde_json::to_string(&c).unwrap();
        let back: BicoNetConfig = serde_json::from_str(&s).unwrap();
        assert_eq!(back, c);
        c.validate().unwrap();
    }
    let mut bad = tiny();
    bad.crop = 20;
    assert!(bad.validate().is_err());
}

#[test]
fn forward_loss_is_finite_on_small_config() {
    let device = Device::flex();
    let c = tiny();
    let model = BicoNet::new(&c, &device);
    let mut batch = tiny_batch(&c, 2, 3);
    batch.adds = vec![true, false];
    let t = batch.to_tensors(&device).unwrap();
    let (_, loss) = forward_loss(&model, &t, &batch, SymRule::Mean);
    let terms = loss.terms();
    assert!(terms.total.is_finite() && terms.total > 0.0, "{terms:?}");
    let sum = terms.pose + terms.bcm_s + terms.bcm_m + 0.05 * (terms.normal_s + terms.normal_m);
    assert!((terms.total - sum).abs() < 1e-5 * sum.max(1.0), "{terms:?}");
}

/// The literal reference forward: every pooled feature broadcast and concatenated before the
/// first layer of conv5 and of each head (the formulation the factored code must equal).
fn forward_concat(net: &BicoNet, batch: &Batch, device: &Device) -> BicoOutput {
    use super::points::spread;
    let t = batch.to_inputs(device).unwrap();
    let col = gather_pixels(net.cnn.forward(t.image), t.choose);
    let f_s = net.feat.forward_concat(t.scene_geo, col);
    let f_m = net.modelfeat.forward_concat(t.model_geo, t.model_rgb);
    let (n, m) = (f_s.dims()[1], f_m.dims()[1]);
    let g_s = net.global_s.forward(f_s.clone());
    let p_s = net.pose_s.forward(f_s.clone());
    let g_m = net.global_m.forward(f_m.clone());
    let x_s = Tensor::cat(vec![f_s.clone(), spread(g_s, n)], 2);
    let x_r = Tensor::cat(vec![f_s, spread(g_m, n), spread(p_s.clone(), n)], 2);
    let x_m = Tensor::cat(vec![f_m, spread(p_s, m)], 2);
    let c = &t.classes;
    BicoOutput {
        bcm_s_coords: net.head_m.forward(x_s.clone(), c),
        bcm_s_normals: l2_normalise(net.head_n.forward(x_s, c)),
        pose_quat: l2_normalise(net.head_r.forward(x_r.clone(), c)),
        pose_trans: net.head_t.forward(x_r, c),
        bcm_m_coords: net.head_a.forward(x_m.clone(), c),
        bcm_m_normals: l2_normalise(net.head_b.forward(x_m, c)),
    }
}

fn max_rel_diff(a: Tensor<3>, b: Tensor<3>) -> f32 {
    host(a)
        .iter()
        .zip(host(b))
        .map(|(x, y)| (x - y).abs() / y.abs().max(1.0))
        .fold(0.0, f32::max)
}

#[test]
fn factored_global_layers_equal_the_concatenation() {
    let device = Device::flex();
    for (scale, classes) in [(InputScale::Unit, 1), (InputScale::Reference, 3)] {
        device.seed(11);
        let mut c = tiny();
        c.n_classes = classes;
        c.image.input_scale = scale;
        // The layer-normalised variant takes the same factored path.
        c.norm = classes == 3;
        let model = BicoNet::new(&c, &device);
        let mut batch = tiny_batch(&c, 2, 5);
        batch.classes = vec![classes as i64 - 1, 0];
        let fast = run(&model, &batch, &device);
        let slow = forward_concat(&model, &batch, &device);
        let pairs = [
            (fast.bcm_s_coords, slow.bcm_s_coords),
            (fast.bcm_s_normals, slow.bcm_s_normals),
            (fast.bcm_m_coords, slow.bcm_m_coords),
            (fast.bcm_m_normals, slow.bcm_m_normals),
            (fast.pose_quat, slow.pose_quat),
            (fast.pose_trans, slow.pose_trans),
        ];
        for (i, (a, b)) in pairs.into_iter().enumerate() {
            let d = max_rel_diff(a, b);
            assert!(d < 1e-4, "{scale:?}: output {i} differs by {d}");
        }
    }
}

#[test]
fn reference_input_scale_is_the_spec_normalisation_of_0_255_values() {
    let device = Device::flex();
    let mut c = tiny();
    c.image.input_scale = InputScale::Reference;
    let model = BicoNet::new(&c, &device);
    let (h, w) = (2, 4);
    let rgb: Vec<f32> = (0..h * w * 3).map(|i| (i * 37 % 256) as f32).collect();
    let unit = crate::sample::normalise(&rgb, h, w);
    let x = Tensor::<4>::from_data(TensorData::new(unit.clone(), [1, 3, h, w]), &device);
    let got = model
        .cnn
        .scale_input(x)
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    let hw = h * w;
    for i in 0..hw {
        for ch in 0..3 {
            let want = (rgb[3 * i + ch] - crate::sample::IMAGENET_MEAN[ch])
                / crate::sample::IMAGENET_STD[ch];
            let g = got[ch * hw + i];
            assert!(
                (g - want).abs() < 1e-3 * want.abs().max(1.0),
                "{g} vs {want}"
            );
        }
    }
    // The unit scale passes the sample through.
    c.image.input_scale = InputScale::Unit;
    let unit_net = BicoNet::new(&c, &device);
    let x = Tensor::<4>::from_data(TensorData::new(unit.clone(), [1, 3, h, w]), &device);
    assert_eq!(
        unit_net
            .cnn
            .scale_input(x)
            .into_data()
            .try_into_vec::<f32>()
            .unwrap(),
        unit
    );
}

#[test]
fn configs_without_input_scale_read_as_unit_and_paper_uses_the_reference() {
    assert_eq!(
        BicoNetConfig::paper(21).image.input_scale,
        InputScale::Reference
    );
    assert_eq!(BicoNetConfig::small(1).image.input_scale, InputScale::Unit);
    let mut v = serde_json::to_value(BicoNetConfig::paper(1)).unwrap();
    v["image"].as_object_mut().unwrap().remove("input_scale");
    let old: BicoNetConfig = serde_json::from_value(v).unwrap();
    assert_eq!(old.image.input_scale, InputScale::Unit);
    let s = serde_json::to_string(&BicoNetConfig::paper(1)).unwrap();
    assert!(s.contains("\"input_scale\":\"reference\""), "{s}");
}

#[test]
fn class_agnostic_heads_share_one_set_of_rows_for_every_class() {
    let device = Device::flex();
    let mut c = tiny();
    c.n_classes = 4;
    let specific = BicoNet::new(&c, &device).head_params();
    c.class_agnostic = true;
    device.seed(5);
    let model = BicoNet::new(&c, &device);
    let mut c1 = c.clone();
    c1.n_classes = 1;
    c1.class_agnostic = false;
    assert_eq!(
        model.head_params(),
        BicoNet::new(&c1, &device).head_params()
    );
    assert!(model.head_params() < specific);
    // Every class index reads the same rows: the output does not depend on it.
    let mut batch = tiny_batch(&c, 2, 3);
    batch.classes = vec![3, 1];
    let a = run(&model, &batch, &device);
    batch.classes = vec![0, 2];
    let b = run(&model, &batch, &device);
    assert_eq!(host(a.pose_trans), host(b.pose_trans));
    assert_eq!(host(a.bcm_s_coords), host(b.bcm_s_coords));
}

#[test]
fn standardised_embedding_has_zero_mean_and_unit_spread_per_channel() {
    let device = Device::flex();
    device.seed(9);
    let x = Tensor::<4>::random(
        [2, 3, 4, 5],
        burn::tensor::Distribution::Uniform(-3.0, 7.0),
        &device,
    )
    .mul_scalar(0.01);
    let y = crate::net::image::standardise_channels(x);
    let v: Vec<f32> = y.into_data().try_into_vec().unwrap();
    for ch in v.chunks(20) {
        let m = ch.iter().sum::<f32>() / 20.0;
        let var = ch.iter().map(|a| (a - m).powi(2)).sum::<f32>() / 20.0;
        assert!(m.abs() < 1e-4, "mean {m}");
        // ε = 1e-5 against a variance of about 1e-3 here.
        assert!((var - 1.0).abs() < 0.02, "variance {var}");
    }
}

/// `geo_scale` is a change of length unit and nothing else: the same weights at scale g₂ fed
/// xyz multiplied by g₁/g₂ give the scale-g₁ network's coordinates and offsets times g₁/g₂ and
/// the same normals and rotations.
#[test]
fn geo_scale_is_a_change_of_length_unit() {
    let device = Device::flex();
    let (g1, g2) = (1.0f32, 30.0f32);
    let mut c1 = tiny();
    c1.geo_scale = g1;
    device.seed(4);
    let n1 = BicoNet::new(&c1, &device);
    // The same weights (a clone), another length unit.
    let mut n2 = n1.clone();
    n2.config.geo_scale = g2;
    let batch = tiny_batch(&c1, 2, 9);
    let mut scaled = batch.clone();
    let k = g1 / g2;
    for geo in [&mut scaled.scene_geo, &mut scaled.model_geo] {
        for row in geo.chunks_mut(6) {
            for v in &mut row[..3] {
                *v *= k;
            }
        }
    }
    let a = run(&n1, &batch, &device);
    let b = run(&n2, &scaled, &device);
    let times = |t: Tensor<3>, f: f32| host(t).into_iter().map(|v| v * f).collect::<Vec<_>>();
    let pairs = [
        (times(a.bcm_s_coords, k), host(b.bcm_s_coords)),
        (times(a.bcm_m_coords, k), host(b.bcm_m_coords)),
        (times(a.pose_trans, k), host(b.pose_trans)),
        (host(a.bcm_s_normals), host(b.bcm_s_normals)),
        (host(a.bcm_m_normals), host(b.bcm_m_normals)),
        (host(a.pose_quat), host(b.pose_quat)),
    ];
    for (i, (x, y)) in pairs.into_iter().enumerate() {
        let scale = x.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-6);
        let d = x
            .iter()
            .zip(&y)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0f32, f32::max);
        assert!(
            d < 1e-4 * scale.max(1.0),
            "output {i}: differs by {d} (scale {scale})"
        );
        assert!(x.iter().any(|v| *v != 0.0), "output {i} is all zero");
    }
}
