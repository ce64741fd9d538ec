"""Type stubs of the native module (`touchtrack._touchtrack`)."""

from os import PathLike
from typing import Any, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

Pose = Tuple[float, float, float]
Shape = Union[str, Mapping[str, Any]]
"""A paper shape name ("disc", "rect", "ellip") or an object dict: {"shape": "rect", "size_m": [w, h]},
{"shape": "disc", "radius_m": r}, {"shape": "ellip", "axes_m": [a, b]}, {"shape": "polygon",
"vertices_m": [[x, y], ...]}, each with an optional "corner_radius_m"."""
Path = Union[str, PathLike]

class TouchtrackError(Exception):
    """An error of touchtrack: bad input, a file that cannot be read or written, a solver failure."""

class StepResult:
    """What one tracking step did."""
    pose: Pose
    contact: bool
    tactile_factors: int
    rejected_sensor: bool
    rejected_tactile: int
    tactile_flagged: bool
    covariance: Optional[List[List[float]]]
    update_seconds: float
    relinearized: int
    reeliminated: int

class Tracker:
    """The online estimator of a pushed object's pose; contact flags and relative poses from the caller.

    config: sensor_noise=(xy, theta), tactile_sigma=(sx, sy, stheta), quasi_static_sigma,
    quasi_static_per_second, sdf_sigma, first_pose_sigma, at_rest_sigma, tactile_k=(kmin, kmax),
    full_tactile, relinearize_threshold, relinearize_skip, gate, fixed_lag_steps, probe_radius,
    contact_model ("frictionless" | "sticking" | "measured" | "sliding"), force_direction_sigma,
    force_friction (the force direction's Coulomb μ, leaning towards the probe's slip),
    force_friction_log_sigma (estimate that μ with the poses: σ of ln μ's prior; 0: fixed),
    friction, gel_friction, robust ("none" | "huber" | "cauchy"), tactile_check_deg,
    limit_surface ("ellipsoid" | "exact": a probe's exact limit surface of a uniform pressure), c,
    params (path of a tracker.json from `touchtrack fit`).
    """
    def __init__(self, shape: Shape, initial_pose: Pose, sdf: Optional[Path] = None, **config: Any) -> None: ...
    def step(
        self,
        sensor_pose: Pose,
        time: float,
        contact: bool,
        relative_poses: Optional[Sequence[Tuple[Any, ...]]] = None,
        new_episode: bool = False,
        force: Optional[Tuple[float, float]] = None,
    ) -> StepResult:
        """Adds one frame. relative_poses: [(i, theta) | (i, (x, y, theta)) | (i, (x, y, theta), (sx, sy, stheta))]."""
    def trajectory(self) -> npt.NDArray[np.float64]:
        """The smoothed trajectory so far, (N, 3)."""
    def batch_trajectory(self) -> npt.NDArray[np.float64]:
        """Levenberg-Marquardt on every factor so far, (N, 3)."""
    @property
    def steps(self) -> int: ...

class TouchTracker:
    """Tracking from tactile images with a model trained by `touchtrack train transform`."""
    def __init__(self, shape: Shape, model_dir: Path, initial_pose: Pose, **config: Any) -> None: ...
    def step(self, image: npt.NDArray[np.uint8], sensor_pose: Pose, time: float, cls: Optional[str] = None) -> StepResult:
        """Adds one frame: an (H, W, 3) uint8 image; cls one of "disc", "rect-edges", "rect-corners", "ellip"."""
    def trajectory(self) -> npt.NDArray[np.float64]: ...
    @property
    def steps(self) -> int: ...

def solve_g2o(
    path: Path,
    method: str = "lm",
    max_iters: int = 100,
    rel_tol: float = 1e-5,
    abs_tol: float = 1e-5,
    relin_threshold: float = 0.01,
    relin_skip: int = 1,
    wildfire: float = 0.001,
    refine: int = 10,
) -> dict:
    """Optimises a 2D g2o graph as `touchtrack solve` does; "poses" is an (N, 4) array of id, x, y, theta."""

def symbol(letter: str, index: int) -> int:
    """GTSAM's symbol key, e.g. symbol("x", 3)."""

class NonlinearFactorGraph:
    def __init__(self) -> None: ...
    def add_prior(self, key: int, pose: Pose, sigmas: Pose) -> None: ...
    def add_between(self, key1: int, key2: int, pose: Pose, sigmas: Pose) -> None: ...
    def __len__(self) -> int: ...

class Values:
    def __init__(self) -> None: ...
    def insert(self, key: int, pose: Pose) -> None: ...
    def at(self, key: int) -> Pose: ...
    def keys(self) -> list[int]: ...
    def to_array(self) -> npt.NDArray[np.float64]: ...
    def __len__(self) -> int: ...
    def __contains__(self, key: int) -> bool: ...

class ISAM2:
    def __init__(self, relinearize_threshold: float = 0.1, relinearize_skip: int = 10, wildfire_threshold: float = 0.001) -> None: ...
    def update(self, new_factors: NonlinearFactorGraph, new_values: Values) -> dict: ...
    def calculate_estimate(self) -> Values: ...
    def estimate(self) -> dict[int, Pose]: ...
    def error(self) -> float: ...

def read_dataset(path: Path, layout: Optional[str] = None, split_rule: str = "2:1:1") -> list[dict]:
    """One dict per recording: times (N,), object/sensor/sensor_measured (N, 3), contact (N,), images, ..."""

def simulate(
    out: Path,
    shapes: Sequence[str] = ("disc", "rect", "ellip"),
    sequences: int = 10,
    steps: int = 450,
    image_size: Tuple[int, int] = (64, 64),
    seed: int = 0,
    world: str = "realistic",
    split_rule: str = "2:1:1",
    substeps: int = 10,
    force: bool = False,
) -> None: ...

def read_push_log(path: Path, topics: Optional[str] = None) -> dict:
    """A pushing log's streams as arrays: MIT Push JSON, push log, MCAP or ROS 1 bag (``topics``
    as ``track-log --topics`` takes them; default: the topics ``simulate-push`` writes)."""

def read_image(path: Path) -> npt.NDArray[np.uint8]:
    """A PNG as an (H, W, 3) uint8 array."""

def train_features(
    data: Path,
    out: Path,
    *,
    epochs: Optional[int] = None,
    preset: Optional[str] = None,
    keypoints: Optional[int] = None,
    seed: int = 1,
    force: bool = False,
) -> dict:
    """The keypoint auto-encoder on ``data`` into ``out`` (``touchtrack train features``); its report."""

def train_transform(
    data: Path,
    out: Path,
    *,
    features: str = "keypoint",
    feature_model: Optional[Path] = None,
    model: Optional[str] = None,
    epochs: Optional[int] = None,
    seed: int = 1,
    class_free: bool = False,
    force: bool = False,
) -> dict:
    """A transform network on ``data`` into ``out`` (``touchtrack train transform``); its report."""

def fit(
    out: Path,
    *,
    data: Optional[Path] = None,
    model: Optional[Path] = None,
    logs: Optional[Sequence[Path]] = None,
    validation: Optional[Sequence[Path]] = None,
    calib: Optional[Path] = None,
    shape: Optional[str] = None,
    size: Optional[str] = None,
    probe_radius: Optional[float] = None,
    topics: Optional[str] = None,
    mapping: Optional[Path] = None,
    max_rounds: Optional[int] = None,
    max_sequences: int = 0,
    force: bool = False,
) -> dict:
    """The tracker's weights θ fitted on a gel dataset's splits (``data``, with ``model`` for the tactile temperature) or on push logs with motion capture (``logs``, the last ⌈n/4⌉ validating unless ``validation`` names them; ``calib`` applied first); writes ``out`` (``touchtrack fit``) and returns its contents. ``Tracker(params=...)``, ``TouchTracker(params=...)`` and ``evaluate(params=...)`` take the file."""

def track_log(
    logs: Sequence[Path],
    out: Path,
    *,
    params: Optional[Path] = None,
    allow_overlap: bool = False,
    calib: Optional[Path] = None,
    contact: Optional[str] = None,
    physics: Optional[str] = None,
    shape: Optional[str] = None,
    size: Optional[str] = None,
    probe_radius: Optional[float] = None,
    topics: Optional[str] = None,
    mapping: Optional[Path] = None,
    mcap: bool = False,
    force: bool = False,
) -> dict:
    """Recorded pushes (JSON, MCAP, bags; files or folders) tracked against their motion capture beside the baselines; writes ``out`` (``touchtrack track-log``) and returns ``summary.json``'s contents (``n_scored``, ``n_failed``, per log ``metrics`` or ``error``). Raises only when no log could be tracked."""

def evaluate(
    data: Path,
    out: Path,
    *,
    model: Optional[Path] = None,
    modes: Optional[Sequence[str]] = None,
    split: str = "test",
    params: Optional[Path] = None,
    max_sequences: int = 0,
    seed: int = 0,
    force: bool = False,
) -> dict:
    """Tracking modes on ``data``'s ``split``; writes the HTML report, plots and metrics.json into ``out`` (``touchtrack eval``); the metrics."""

def import_gel(
    recordings: Sequence[Path],
    out: Path,
    *,
    topics: str,
    shape: str,
    size: str,
    contact_class: Optional[str] = None,
    force: bool = False,
) -> list:
    """Gel recordings (ROS 1 bags, MCAP) as a seq-layout dataset at ``out`` (``touchtrack import-gel``): ``topics`` ``"image=/a,sensor=/b,object=/c[,contact=/d]"``; one dict per recording."""
