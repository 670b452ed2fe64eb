#!/usr/bin/env python3
"""BOP19 reference figures from the BOP toolkit itself (thodan/bop_toolkit), for comparing
`bico score --protocol bop19` against. Not part of CI: it needs the toolkit and numpy/scipy.

The pose errors, the symmetry sets, the matching and the recall come from the toolkit's own
functions (pose_error.vsd/mssd/mspd, misc.get_symmetry_transformations,
misc.overlapping_sphere_projections, pose_matching.match_poses_scene,
score.calc_localization_scores, inout.load_ply/load_bop_results/load_depth). Only the
driver loop is re-stated here, line for line after scripts/eval_calc_errors.py,
eval_calc_scores.py and eval_bop19_pose.py: those scripts need the toolkit's hard-coded
dataset table (scene ids, image sizes, models_eval/ paths), which a cut-down or generated
dataset does not fit.

VSD: the toolkit renders with vispy/OpenGL, which this machine lacks; the renderer handed to
pose_error.vsd here returns bico's own renders, dumped by
`bico score --protocol bop19 --dump-renders DIR`. The VSD comparison therefore checks the
visibility masks, the distance images, the τ/θ grids, the matching and the averaging, not the
rasterizer.

Usage:
  BOP_TOOLKIT=/path/to/bop_toolkit python3 scripts/bop_oracle/bop19_oracle.py \
      --dataset DIR --results est.csv [--split test] [--renders DIR] [--json out.json]
Without BOP_TOOLKIT (or an importable bop_toolkit_lib) it prints a message and exits 0.
"""

import argparse
import json
import os
import sys


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--results", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--renders", default=None)
    ap.add_argument("--visib-gt-min", type=float, default=0.1)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    tk = os.environ.get("BOP_TOOLKIT")
    if tk:
        sys.path.insert(0, tk)
    try:
        import numpy as np
        from bop_toolkit_lib import inout, misc, pose_error, pose_matching, score
    except ImportError as e:
        print(f"SKIP: BOP toolkit not importable ({e}); set BOP_TOOLKIT to a checkout of thodan/bop_toolkit")
        return 0

    root = args.dataset
    split_dir = os.path.join(root, args.split)
    models_info = inout.load_json(os.path.join(root, "models", "models_info.json"), keys_to_int=True)
    scene_ids = sorted(int(d) for d in os.listdir(split_dir) if d.isdigit())

    # Scene files.
    scene_gt, scene_gt_info, scene_camera = {}, {}, {}
    n_no_info = 0
    for sid in scene_ids:
        sd = os.path.join(split_dir, f"{sid:06d}")
        scene_gt[sid] = inout.load_scene_gt(os.path.join(sd, "scene_gt.json"))
        scene_camera[sid] = inout.load_scene_camera(os.path.join(sd, "scene_camera.json"))
        p = os.path.join(sd, "scene_gt_info.json")
        if os.path.isfile(p):
            scene_gt_info[sid] = inout.load_json(p, keys_to_int=True)
        else:  # bico's convention for a split without scene_gt_info: visib_fract 1.
            scene_gt_info[sid] = {im: [{"visib_fract": 1.0} for _ in g] for im, g in scene_gt[sid].items()}
            n_no_info += sum(len(g) for g in scene_gt[sid].values())

    obj_ids = sorted({g["obj_id"] for s in scene_gt.values() for im in s.values() for g in im})
    models = {o: inout.load_ply(os.path.join(root, "models", f"obj_{o:06d}.ply")) for o in obj_ids}
    models_sym = {o: misc.get_symmetry_transformations(models_info[o], 0.01) for o in obj_ids}

    # Targets: the dataset's file, else enumerate_test_targets.py's rule.
    tpath = os.path.join(root, f"{args.split}_targets_bop19.json")
    if os.path.isfile(tpath):
        targets = inout.load_json(tpath)
    else:
        targets = []
        for sid in scene_ids:
            for im_id in sorted(scene_gt[sid].keys()):
                counts = {}
                for gt_id, gt in enumerate(scene_gt[sid][im_id]):
                    if scene_gt_info[sid][im_id][gt_id]["visib_fract"] >= args.visib_gt_min:
                        counts[gt["obj_id"]] = counts.get(gt["obj_id"], 0) + 1
                for o, c in sorted(counts.items()):
                    targets.append({"scene_id": sid, "im_id": im_id, "obj_id": o, "inst_count": c})
    targets_org = {}
    for t in targets:
        targets_org.setdefault(t["scene_id"], {}).setdefault(t["im_id"], {})[t["obj_id"]] = t

    ests = inout.load_bop_results(args.results)
    ests_org = {}
    for e in ests:
        ests_org.setdefault(e["scene_id"], {}).setdefault(e["im_id"], {}).setdefault(e["obj_id"], []).append(e)

    class DumpRenderer:
        """pose_error.vsd's renderer: looks bico's dumped render up by (obj_id, R, t)."""

        def __init__(self, d):
            self.d = d
            self.idx = {}
            with open(os.path.join(d, "index.jsonl")) as f:
                for line in f:
                    r = json.loads(line)
                    self.idx.setdefault(r["obj_id"], []).append(r)

        def render_object(self, obj_id, R, t, fx, fy, cx, cy):
            R = np.asarray(R).reshape(9)
            t = np.asarray(t).reshape(3)
            best, bd = None, 1e300
            for r in self.idx.get(obj_id, []):
                dd = max(np.abs(np.array(r["R"]) - R).max(), np.abs(np.array(r["t"]) - t).max() * 1e-3)
                if dd < bd:
                    best, bd = r, dd
            if best is None or bd > 1e-9:
                raise RuntimeError(f"no dumped render for obj {obj_id} t {t} (closest {bd})")
            a = np.fromfile(os.path.join(self.d, best["file"]), dtype="<f4")
            return {"depth": a.reshape(best["height"], best["width"])}

    have_depth = all(
        os.path.isfile(os.path.join(split_dir, f"{sid:06d}", "depth", f"{im:06d}.png"))
        for sid in targets_org
        for im in targets_org[sid]
    )
    error_types = ["mssd", "mspd"]
    if have_depth and args.renders:
        error_types = ["vsd"] + error_types
    ren = DumpRenderer(args.renders) if "vsd" in error_types else None
    taus = list(np.arange(0.05, 0.51, 0.05))
    ths = {
        "vsd": [[th] for th in np.arange(0.05, 0.51, 0.05)],
        "mssd": [[th] for th in np.arange(0.05, 0.51, 0.05)],
        "mspd": [[th] for th in np.arange(5, 51, 5)],
    }
    # The scripts pass the grids through the command line as str() and parse them back.
    taus = [float(str(x)) for x in taus]
    ths = {k: [[float(str(x[0]))] for x in v] for k, v in ths.items()}

    out = {}
    for et in error_types:
        # eval_calc_errors.py (n_top = -1, skip_missing).
        errs_by_scene = {}
        for sid, st in targets_org.items():
            scene_errs = []
            for im_id, im_targets in st.items():
                K = scene_camera[sid][im_id]["cam_K"]
                depth_im = None
                if et == "vsd":
                    depth_im = inout.load_depth(os.path.join(split_dir, f"{sid:06d}", "depth", f"{im_id:06d}.png"))
                    depth_im *= scene_camera[sid][im_id]["depth_scale"]
                for obj_id, target in im_targets.items():
                    obj_ests = ests_org.get(sid, {}).get(im_id, {}).get(obj_id, [])
                    srt = sorted(enumerate(obj_ests), key=lambda x: x[1]["score"], reverse=True)
                    srt = srt[slice(0, target["inst_count"])]
                    for est_id, est in srt:
                        R_e, t_e = est["R"], est["t"]
                        errs, vis = {}, {}
                        for gt_id, gt in enumerate(scene_gt[sid][im_id]):
                            if gt["obj_id"] != obj_id:
                                continue
                            R_g, t_g = gt["cam_R_m2c"], gt["cam_t_m2c"]
                            diam = models_info[obj_id]["diameter"]
                            if et == "vsd":
                                if not misc.overlapping_sphere_projections(0.5 * diam, t_e.squeeze(), t_g.squeeze()):
                                    e = [1.0] * len(taus)
                                else:
                                    e = pose_error.vsd(R_e, t_e, R_g, t_g, depth_im, K, 15, taus, True, diam, ren, obj_id, "step")
                            elif et == "mssd":
                                if not np.linalg.norm(t_e - t_g) < diam:
                                    e = [float("inf")]
                                else:
                                    e = [pose_error.mssd(R_e, t_e, R_g, t_g, models[obj_id]["pts"], models_sym[obj_id])]
                            else:
                                e = [pose_error.mspd(R_e, t_e, R_g, t_g, K, models[obj_id]["pts"], models_sym[obj_id])]
                            errs[gt_id] = e
                            vis[gt_id] = scene_gt_info[sid][im_id][gt_id]["visib_fract"]
                        scene_errs.append({"im_id": im_id, "obj_id": obj_id, "est_id": est_id, "score": est["score"],
                                           "errors": errs, "scene_id": sid, "gt_visib_fracts": vis})
            errs_by_scene[sid] = scene_errs

        n_vals = len(taus) if et == "vsd" else 1
        recalls = []
        obj_recalls = {}
        for vi in range(n_vals):
            for th in ths[et]:
                matches = []
                for sid, st in targets_org.items():
                    # eval_calc_scores.py: valid GT (visib_gt_min = -1: the inst_count most visible).
                    sgt, sinfo, svalid = {}, {}, {}
                    for im_id, im_targets in st.items():
                        im_gt, im_info = scene_gt[sid][im_id], scene_gt_info[sid][im_id]
                        sgt[im_id], sinfo[im_id] = im_gt, im_info
                        svalid[im_id] = [False] * len(im_gt)
                        order = sorted(range(len(im_gt)), key=lambda g: im_info[g]["visib_fract"], reverse=True)
                        to_add = {o: t["inst_count"] for o, t in im_targets.items()}
                        for g in order:
                            o = im_gt[g]["obj_id"]
                            if o in to_add and to_add[o] > 0:
                                svalid[im_id][g] = True
                                to_add[o] -= 1
                    errs = json.loads(json.dumps(errs_by_scene[sid]))  # as saved/loaded: JSON round trip
                    for e in errs:
                        e["errors"] = {int(k): [v[vi]] for k, v in e["errors"].items()}
                        e["gt_visib_fracts"] = {int(k): v for k, v in e["gt_visib_fracts"].items()}
                        if et == "mssd":
                            d = float(models_info[e["obj_id"]]["diameter"])
                            e["errors"] = {k: [x / d for x in v] for k, v in e["errors"].items()}
                        if et == "mspd":
                            w = 640.0 / scene_camera_width(split_dir, sid, e["im_id"])
                            e["errors"] = {k: [w * x for x in v] for k, v in e["errors"].items()}
                    matches += pose_matching.match_poses_scene(sid, sgt, sinfo, svalid, errs, th, -1)
                sc = score.calc_localization_scores(list(targets_org.keys()), obj_ids, matches, -1, do_print=False)
                recalls.append(sc["recall"])
                for o, r in sc["obj_recalls"].items():
                    obj_recalls.setdefault(o, []).append(r)
        out[et] = {"ar": float(np.mean(recalls)), "recalls": [float(r) for r in recalls],
                   "per_object": {str(o): float(np.mean(v)) for o, v in obj_recalls.items()}}
        print(f"AR_{et.upper()} = {out[et]['ar']!r}")
    if "vsd" in out:
        out["ar"] = float(np.mean([out["vsd"]["ar"], out["mssd"]["ar"], out["mspd"]["ar"]]))
        print(f"AR = {out['ar']!r}")
    out["n_gt_without_visib"] = n_no_info
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


_widths = {}


def scene_camera_width(split_dir, sid, im_id):
    """Image width: the toolkit takes it from its dataset table; here from the RGB or depth file."""
    key = (sid, im_id)
    if key not in _widths:
        import png
        for sub in ("rgb", "depth", "gray"):
            p = os.path.join(split_dir, f"{sid:06d}", sub, f"{im_id:06d}.png")
            if os.path.isfile(p):
                _widths[key] = png.Reader(filename=p).read()[0]
                break
        else:
            raise RuntimeError(f"no image for scene {sid} im {im_id}")
    return _widths[key]


if __name__ == "__main__":
    sys.exit(main())
