#!/usr/bin/env python3
"""Writes a BOP19 results CSV of perturbed ground-truth poses for a BOP dataset split, for the
bico-vs-toolkit comparison: per GT instance a pose a few mm to a few cm and degrees off
(spread across the BOP thresholds), about 10 % missing, 15 % duplicated with a lower score,
5 % with a wrong obj_id, and a few far off. Deterministic in --seed. numpy only.

Usage: python3 scripts/bop_oracle/make_results.py --dataset DIR --out est.csv [--split test]
"""

import argparse
import json
import os

import numpy as np


def rot(axis, angle):
    a = axis / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    sd = os.path.join(args.dataset, args.split)
    obj_ids = sorted(int(k) for k in json.load(open(os.path.join(args.dataset, "models", "models_info.json"))))
    lines = ["scene_id,im_id,obj_id,score,R,t,time"]
    for scene in sorted(d for d in os.listdir(sd) if d.isdigit()):
        gt = json.load(open(os.path.join(sd, scene, "scene_gt.json")))
        for im in sorted(gt, key=int):
            for g in gt[im]:
                if rng.random() < 0.1:
                    continue  # missing
                R = np.array(g["cam_R_m2c"], dtype=np.float64).reshape(3, 3)
                t = np.array(g["cam_t_m2c"], dtype=np.float64)
                n = 2 if rng.random() < 0.15 else 1
                for k in range(n):
                    scale = rng.choice([0.2, 1.0, 3.0, 10.0])
                    dR = rot(rng.normal(size=3), np.deg2rad(rng.uniform(0, 4) * scale))
                    dt = rng.normal(size=3) * rng.uniform(0, 4) * scale
                    if rng.random() < 0.03:
                        dt += np.array([0, 0, 400.0])
                    obj = g["obj_id"]
                    if rng.random() < 0.05:
                        obj = int(rng.choice(obj_ids))
                    score = float(rng.uniform(0.5, 1.0)) / (k + 1)
                    Re, te = R @ dR, t + dt
                    lines.append("{},{},{},{!r},{},{},{}".format(
                        int(scene), int(im), obj, score,
                        " ".join(repr(float(x)) for x in Re.reshape(9)),
                        " ".join(repr(float(x)) for x in te), 1.0))
    with open(args.out, "w") as f:
        f.write("\n".join(lines) + "\n")
    print(f"wrote {len(lines) - 1} estimates to {args.out}")


if __name__ == "__main__":
    main()
