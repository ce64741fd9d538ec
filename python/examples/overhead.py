"""Per-step overhead of the Python call over the Rust step, on one 450-step sequence.

    python python/examples/overhead.py

Times every `Tracker.step` call from Python (perf_counter) and subtracts the update time the
Rust step reports (`StepResult.update_seconds`: the incremental update and estimate); the
difference is the binding's cost: argument conversion, the GIL release, building the result,
plus the few microseconds of the Rust step outside the timed update.
"""

import statistics
import tempfile
import time

import touchtrack as tt

with tempfile.TemporaryDirectory() as tmp:
    tt.simulate(f"{tmp}/d", shapes=["rect"], sequences=1, steps=450, image_size=(16, 16), seed=1)
    rec = tt.read_dataset(f"{tmp}/d")[0]
for run in range(3):
    tr = tt.Tracker(rec["shape"], tuple(rec["object"][0]))
    overhead, rust = [], []
    for t in range(len(rec["times"])):
        sensor = tuple(rec["sensor_measured"][t])
        start = time.perf_counter()
        r = tr.step(sensor, float(rec["times"][t]), bool(rec["contact"][t]))
        total = time.perf_counter() - start
        overhead.append(total - r.update_seconds)
        rust.append(r.update_seconds)
    print(f"run {run}: {len(rust)} steps, Rust update median {1e6 * statistics.median(rust):.1f} µs, "
          f"Python overhead median {1e6 * statistics.median(overhead):.1f} µs "
          f"(p90 {1e6 * statistics.quantiles(overhead, n=10)[-1]:.1f} µs)")
