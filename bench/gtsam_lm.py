"""GTSAM Levenberg-Marquardt on a g2o file, set up exactly as `touchtrack solve`:
prior on the first pose at its initial value (sigma 1e-6), odometry chaining when the file has
no vertices. Prints one JSON object."""
import json
import sys
import time

import gtsam
import numpy as np


def load_raw(path):
    """Vertices (chained from odometry when the file has none) and edges of a g2o file."""
    vertices, edges = {}, []
    with open(path) as f:
        for line in f:
            t = line.split()
            if not t:
                continue
            if t[0] == "VERTEX_SE2":
                vertices[int(t[1])] = gtsam.Pose2(float(t[2]), float(t[3]), float(t[4]))
            elif t[0] == "EDGE_SE2":
                i, j = int(t[1]), int(t[2])
                dx, dy, dth = map(float, t[3:6])
                a, b, c, d, e, g = map(float, t[6:12])
                info = np.array([[a, b, c], [b, d, e], [c, e, g]])
                edges.append((i, j, gtsam.Pose2(dx, dy, dth), info))
    if not vertices:
        odo = {}
        for i, j, m, _ in edges:
            if j == i + 1 and i not in odo:
                odo[i] = m
        ids = sorted({i for i, _, _, _ in edges} | {j for _, j, _, _ in edges})
        p = gtsam.Pose2()
        vertices[ids[0]] = p
        for k in range(ids[0], ids[-1]):
            p = p.compose(odo[k])
            vertices[k + 1] = p
    return vertices, edges


def load(path):
    with open(path) as f:
        chained = not any(line.startswith("VERTEX_SE2") for line in f)
    vertices, edges = load_raw(path)
    graph = gtsam.NonlinearFactorGraph()
    for i, j, m, info in edges:
        graph.add(gtsam.BetweenFactorPose2(i, j, m, gtsam.noiseModel.Gaussian.Information(info)))
    first = min(vertices)
    graph.add(gtsam.PriorFactorPose2(first, vertices[first], gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)))
    initial = gtsam.Values()
    for k, v in vertices.items():
        initial.insert(k, v)
    return graph, initial, len(vertices), len(edges), chained


def main():
    path = sys.argv[1]
    graph, initial, nposes, nedges, chained = load(path)
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(100)
    t = time.perf_counter()
    opt = gtsam.LevenbergMarquardtOptimizer(graph, initial, params)
    result = opt.optimize()
    seconds = time.perf_counter() - t
    print(json.dumps({
        "file": path, "poses": nposes, "edges": nedges, "chained_initialisation": chained,
        "initial_error": graph.error(initial), "final_error": graph.error(result),
        "iterations": opt.iterations(), "solve_seconds": seconds,
    }))


if __name__ == "__main__":
    main()
