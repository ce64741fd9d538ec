"""GTSAM ISAM2 replay of a g2o file, set up exactly as `touchtrack solve --method isam2`:
pose k arrives with every edge whose larger index is k, initialised from the previous estimate
composed with the odometry edge (k-1, k); a prior (sigma 1e-6) on the first pose; the full
estimate is computed after every update and its time counts; at the end, up to REFINE extra
empty updates (convergence iterations). Prints one JSON object."""
import json
import statistics
import sys
import time

import gtsam
import numpy as np

from gtsam_lm import load_raw


def main():
    path = sys.argv[1]
    thresh = float(sys.argv[2]) if len(sys.argv) > 2 else 0.01
    skip = int(sys.argv[3]) if len(sys.argv) > 3 else 1
    refine = int(sys.argv[4]) if len(sys.argv) > 4 else 10
    vertices, edges = load_raw(path)
    ids = sorted(vertices)
    at = {}
    for e in edges:
        at.setdefault(max(e[0], e[1]), []).append(e)
    params = gtsam.ISAM2Params()
    params.setRelinearizeThreshold(thresh)
    params.relinearizeSkip = skip
    isam = gtsam.ISAM2(params)
    step_ms = []
    prev = None
    failed = None
    start = time.perf_counter()
    estimate = None
    for k in ids:
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        if prev is None:
            init = vertices[k]
            graph.add(gtsam.PriorFactorPose2(k, init, gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)))
        else:
            pk, pp = prev
            odo = next((m for (i, j, m, _) in at.get(k, []) if i == pk and j == k), None)
            if odo is None:
                odo = vertices[pk].between(vertices[k])
            init = pp.compose(odo)
        values.insert(k, init)
        for i, j, m, info in at.get(k, []):
            graph.add(gtsam.BetweenFactorPose2(i, j, m, gtsam.noiseModel.Gaussian.Information(info)))
        t = time.perf_counter()
        try:
            isam.update(graph, values)
            estimate = isam.calculateEstimate()
        except RuntimeError as exc:  # e.g. indeterminant linear system
            failed = f"step {k}: {exc}"
            break
        step_ms.append((time.perf_counter() - t) * 1e3)
        prev = (k, estimate.atPose2(k))
    for _ in range(refine if failed is None else 0):
        isam.update()
    if failed is None:
        estimate = isam.calculateEstimate()
    total = time.perf_counter() - start
    graph = isam.getFactorsUnsafe()
    s = sorted(step_ms)
    q = lambda f: s[round((len(s) - 1) * f)] if s else float("nan")
    print(json.dumps({
        "file": path, "method": "gtsam-isam2", "relin_threshold": thresh, "relin_skip": skip,
        "final_error": graph.error(estimate) if failed is None else None, "failed": failed,
        "steps": len(step_ms), "step_ms_median": q(0.5), "step_ms_p99": q(0.99),
        "step_ms_max": s[-1] if s else None, "total_seconds": total,
    }))


if __name__ == "__main__":
    main()
