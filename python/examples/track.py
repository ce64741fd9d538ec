"""Simulate pushes, train a tactile model (or load the demo's), track a held-out sequence from
its tactile images and plot the trajectory with matplotlib.

    pip install ./python matplotlib && python python/examples/track.py [--out DIR]

Training is the command line's (`touchtrack train transform`, from `cargo build --release`);
with `touchtrack-demo/models/learnt` present (after `cargo run --release -- demo`) that model is
used instead.
"""

import argparse
import pathlib
import shutil
import subprocess

import numpy as np

import touchtrack as tt

REPO = pathlib.Path(__file__).resolve().parents[2]


def model_for(data: pathlib.Path, out: pathlib.Path) -> pathlib.Path:
    demo = REPO / "touchtrack-demo" / "models" / "learnt"
    if (demo / "config.json").is_file():
        return demo
    binary = shutil.which("touchtrack") or str(REPO / "target" / "release" / "touchtrack")
    model = out / "model"
    subprocess.run([binary, "train", "transform", "--data", str(data), "--features", "ellipse",
                    "--out", str(model), "--epochs", "20", "--force"], check=True)
    return model


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("touchtrack-python-example"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    data = args.out / "data"
    tt.simulate(data, shapes=["disc"], sequences=8, steps=450, seed=7, force=True)
    model = model_for(data, args.out)
    rec = next(r for r in tt.read_dataset(data) if r["split"] == "test")
    tracker = tt.TouchTracker(rec["shape"], model, tuple(rec["object"][0]))
    for t, path in enumerate(rec["images"]):
        tracker.step(tt.read_image(path), tuple(rec["sensor_measured"][t]), float(rec["times"][t]))
    est, truth = tracker.trajectory(), rec["object"]
    err = np.linalg.norm(est[:, :2] - truth[:, :2], axis=1)
    print(f"{rec['id']}: {len(est)} steps, final translation error {1e3 * err[-1]:.2f} mm")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(truth[:, 0], truth[:, 1], color="0.5", lw=3, label="object (truth)")
    ax.plot(est[:, 0], est[:, 1], color="tab:blue", label="object (estimate)")
    ax.plot(rec["sensor_measured"][:, 0], rec["sensor_measured"][:, 1], "k:", label="sensor")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend()
    fig.savefig(args.out / "trajectory.png", dpi=120)
    print(f"wrote {args.out / 'trajectory.png'}")


if __name__ == "__main__":
    main()
