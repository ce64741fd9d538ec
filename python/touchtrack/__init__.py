"""touchtrack from Python: the tracker, the solvers and the datasets, numpy in and out, and the
pipelines the command line runs (train, evaluate, report).

>>> import touchtrack as tt
>>> tr = tt.Tracker("disc", initial_pose=(0.0, 0.0, 0.0))
>>> r = tr.step(sensor_pose=(-0.1, 0.0, 0.0), time=0.0, contact=False)
>>> tr.trajectory().shape
(1, 3)

Every error is a ``touchtrack.TouchtrackError`` carrying the Rust library's message.
"""

from ._touchtrack import (
    ISAM2,
    NonlinearFactorGraph,
    StepResult,
    TouchTracker,
    TouchtrackError,
    Tracker,
    Values,
    __version__,
    evaluate,
    fit,
    import_gel,
    read_dataset,
    read_image,
    read_push_log,
    simulate,
    solve_g2o,
    symbol,
    track_log,
    train_features,
    train_transform,
)

__all__ = [
    "ISAM2",
    "NonlinearFactorGraph",
    "StepResult",
    "TouchTracker",
    "TouchtrackError",
    "Tracker",
    "Values",
    "__version__",
    "evaluate",
    "fit",
    "import_gel",
    "read_dataset",
    "read_image",
    "read_push_log",
    "simulate",
    "solve_g2o",
    "symbol",
    "track_log",
    "train_features",
    "train_transform",
]
