"""Pinhole camera with OpenCV distortion, extrinsics, projection keeping metric depth.

Conventions
- Camera frame: OpenCV / ROS optical frame, x right, y down, z forward (metres).
- Pixels: OpenCV convention, (0, 0) is the centre of the top-left pixel.
- Distortion: OpenCV order ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])``; ROS ``plumb_bob`` is the
  first five, ``rational_polynomial`` all eight.
- Transforms: ``T_a_b`` is a 4x4 float64 matrix that maps points expressed in frame ``b`` into
  frame ``a`` (``p_a = T_a_b @ p_b``), i.e. the pose of ``b`` in ``a``. ``T_base_camera`` is the
  camera's pose in the robot base frame; points go base -> camera with ``inv(T_base_camera)``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .errors import BadInput

DISTORTION_MODELS = {"plumb_bob": 5, "rational_polynomial": 8, "none": 0, "equidistant": None}


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of the stored frames.

    fx, fy, cx, cy: pixels. width, height: pixels. dist: OpenCV coefficients (0, 4, 5 or 8).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    dist: tuple[float, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        if len(self.dist) not in (0, 4, 5, 8):
            raise ValueError(f"distortion must have 0, 4, 5 or 8 coefficients, got {len(self.dist)}")
        if not (self.fx > 0 and self.fy > 0 and self.width > 0 and self.height > 0):
            raise ValueError("focal lengths and image size must be positive")

    # ---- construction -------------------------------------------------------------------
    @property
    def K(self) -> np.ndarray:
        """(3, 3) float64 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_array(self) -> np.ndarray:
        """(8,) float64 distortion padded with zeros (k1, k2, p1, p2, k3, k4, k5, k6)."""
        d = np.zeros(8)
        d[: len(self.dist)] = self.dist
        return d

    @staticmethod
    def from_K(K: Sequence[float] | np.ndarray, width: int, height: int,
               dist: Sequence[float] = ()) -> Intrinsics:
        K = np.asarray(K, dtype=np.float64).reshape(3, 3)
        dist = tuple(float(x) for x in dist)
        if len(dist) in (1, 2, 3):
            dist = dist + (0.0,) * (4 - len(dist))
        elif len(dist) in (6, 7):
            dist = dist + (0.0,) * (8 - len(dist))
        elif len(dist) > 8:
            if any(abs(x) > 0 for x in dist[8:]):
                raise ValueError("thin-prism / tilt distortion coefficients are not supported")
            dist = dist[:8]
        if dist and not any(dist):
            dist = ()
        return Intrinsics(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]),
                          int(width), int(height), dist)

    @staticmethod
    def from_fov(width: int, height: int, fov_deg: float) -> Intrinsics:
        """Ideal pinhole with the given *horizontal* field of view, principal point centred."""
        f = (width / 2.0) / math.tan(math.radians(fov_deg) / 2.0)
        return Intrinsics(f, f, (width - 1) / 2.0, (height - 1) / 2.0, int(width), int(height))

    # ---- frame transforms ----------------------------------------------------------------
    def resized(self, width: int, height: int) -> Intrinsics:
        """Intrinsics after resizing the image to (width, height) (half-pixel-centre convention)."""
        sx, sy = width / self.width, height / self.height
        return replace(self, fx=self.fx * sx, fy=self.fy * sy,
                       cx=(self.cx + 0.5) * sx - 0.5, cy=(self.cy + 0.5) * sy - 0.5,
                       width=int(width), height=int(height))

    def cropped(self, x0: int, y0: int, width: int, height: int) -> Intrinsics:
        """Intrinsics after cropping the window starting at pixel (x0, y0) of size (width, height)."""
        return replace(self, cx=self.cx - x0, cy=self.cy - y0, width=int(width), height=int(height))

    # ---- serialisation -------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
                "width": self.width, "height": self.height, "dist": list(self.dist),
                "distortion_model": {0: "none", 4: "plumb_bob", 5: "plumb_bob",
                                     8: "rational_polynomial"}[len(self.dist)]}

    @staticmethod
    def from_json(obj: Mapping[str, Any]) -> Intrinsics:
        return Intrinsics(float(obj["fx"]), float(obj["fy"]), float(obj["cx"]), float(obj["cy"]),
                          int(obj["width"]), int(obj["height"]), tuple(obj.get("dist", ())))

    # ---- projection ----------------------------------------------------------------------
    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Project camera-frame points with distortion, keeping metric depth.

        points_cam: (N, 3) metres -> (N, 3) float64 ``(x_px, y_px, d)`` where ``d = z`` in metres.
        Points with ``z <= 0`` yield NaN pixel coordinates (and their d).
        """
        return project_points(points_cam, self)

    def project_uvd(self, points_cam: np.ndarray) -> np.ndarray:
        """Like :meth:`project` but with normalised ``u = x / W``, ``v = y / H``: (N, 3)."""
        out = self.project(points_cam)
        out[:, 0] /= self.width
        out[:, 1] /= self.height
        return out

    def unproject(self, pixels: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`project`: (N, 2) pixels and (N,) depths in metres -> (N, 3) metres."""
        import cv2

        pixels = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
        if self.dist:
            norm = cv2.undistortPoints(pixels, self.K, self.dist_array, None, None,
                                           criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12))
            norm = norm.reshape(-1, 2)
        else:
            norm = np.stack([(pixels[:, 0, 0] - self.cx) / self.fx,
                             (pixels[:, 0, 1] - self.cy) / self.fy], axis=-1)
        depth = np.asarray(depth, dtype=np.float64).reshape(-1)
        return np.concatenate([norm * depth[:, None], depth[:, None]], axis=-1)


def project_points(points_cam: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """Vectorised OpenCV projection: (N, 3) metres -> (N, 3) ``(x_px, y_px, z_m)`` float64."""
    p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        xn = np.where(z > 0, p[:, 0] / z, np.nan)
        yn = np.where(z > 0, p[:, 1] / z, np.nan)
    if intr.dist:
        k1, k2, p1, p2, k3, k4, k5, k6 = intr.dist_array
        r2 = xn * xn + yn * yn
        r4 = r2 * r2
        r6 = r4 * r2
        radial = (1 + k1 * r2 + k2 * r4 + k3 * r6) / (1 + k4 * r2 + k5 * r4 + k6 * r6)
        xd = xn * radial + 2 * p1 * xn * yn + p2 * (r2 + 2 * xn * xn)
        yd = yn * radial + p1 * (r2 + 2 * yn * yn) + 2 * p2 * xn * yn
    else:
        xd, yd = xn, yn
    out = np.empty_like(p)
    out[:, 0] = intr.fx * xd + intr.cx
    out[:, 1] = intr.fy * yd + intr.cy
    out[:, 2] = z
    return out


# ---- transforms ---------------------------------------------------------------------------

def make_transform(rotation: np.ndarray | None = None, translation: Sequence[float] = (0, 0, 0)) -> np.ndarray:
    """4x4 float64 from a (3, 3) rotation and a (3,) translation in metres."""
    T = np.eye(4)
    if rotation is not None:
        T[:3, :3] = rotation
    T[:3, 3] = translation
    return T


def rpy_to_matrix(rpy: Sequence[float]) -> np.ndarray:
    """URDF roll-pitch-yaw (radians, fixed axes X then Y then Z) -> (3, 3): R = Rz(y) Ry(p) Rx(r)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def quat_to_matrix(xyzw: Sequence[float]) -> np.ndarray:
    """Unit quaternion (x, y, z, w) -> (3, 3) rotation (normalised first)."""
    x, y, z, w = np.asarray(xyzw, dtype=np.float64) / np.linalg.norm(xyzw)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid (..., 4, 4) transforms."""
    T = np.asarray(T, dtype=np.float64)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply (4, 4) or (N, 4, 4) transforms to (N, 3) points -> (N, 3)."""
    T = np.asarray(T, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    return np.einsum("...ij,...j->...i", T[..., :3, :3], p) + T[..., :3, 3]


# ---- loaders ------------------------------------------------------------------------------

def intrinsics_from_camera_info(msg: Any) -> Intrinsics:
    """From a ROS 1 (``K``, ``D``) or ROS 2 (``k``, ``d``) sensor_msgs/CameraInfo (object or dict)."""
    def get(*names: str) -> Any:
        for n in names:
            if isinstance(msg, Mapping) and n in msg:
                return msg[n]
            if hasattr(msg, n):
                return getattr(msg, n)
        raise KeyError(names[0])

    K = np.asarray(get("k", "K"), dtype=np.float64)
    D = [float(x) for x in np.asarray(get("d", "D"), dtype=np.float64).reshape(-1)]
    model = str(get("distortion_model") or "plumb_bob")
    if model == "equidistant":
        raise ValueError("fisheye (equidistant) distortion is not supported")
    if not K.any():
        raise ValueError("CameraInfo has an all-zero K (uncalibrated camera)")
    return Intrinsics.from_K(K, int(get("width")), int(get("height")), D)


def load_intrinsics(path: str | Path) -> Intrinsics:
    """Load an OpenCV-style calibration: ROS camera_calibration YAML, OpenCV FileStorage YAML/XML,
    or JSON with ``fx, fy, cx, cy, width, height[, dist]`` or ``K``/``camera_matrix`` + ``D``."""
    path = Path(path)
    if not path.is_file():
        raise BadInput(path, "calibration file not found")
    text = path.read_text(errors="replace")
    try:
        if text.lstrip().startswith("%YAML") or path.suffix.lower() == ".xml":
            return _load_opencv_filestorage(path)
        if path.suffix.lower() == ".json":
            obj = json.loads(text)
        else:
            import yaml

            obj = yaml.safe_load(text)
        if not isinstance(obj, Mapping):
            raise ValueError("expected a mapping at the top level")
        return _intrinsics_from_mapping(obj)
    except BadInput:
        raise
    except Exception as exc:  # turned into one user-facing line
        raise BadInput(path, f"not a usable camera calibration ({exc})") from None


def _matrix(value: Any) -> np.ndarray:
    if isinstance(value, Mapping) and "data" in value:
        return np.asarray(value["data"], dtype=np.float64)
    return np.asarray(value, dtype=np.float64)


def _intrinsics_from_mapping(obj: Mapping[str, Any]) -> Intrinsics:
    width = obj.get("image_width", obj.get("width"))
    height = obj.get("image_height", obj.get("height"))
    if width is None or height is None:
        raise ValueError("missing image_width/image_height")
    if all(k in obj for k in ("fx", "fy", "cx", "cy")):
        K = np.array([[obj["fx"], 0, obj["cx"]], [0, obj["fy"], obj["cy"]], [0, 0, 1]], dtype=np.float64)
    else:
        key = next((k for k in ("camera_matrix", "K", "k", "intrinsics") if k in obj), None)
        if key is None:
            raise ValueError("missing camera_matrix (or K, or fx/fy/cx/cy)")
        K = _matrix(obj[key])
    dkey = next((k for k in ("distortion_coefficients", "dist", "D", "d") if k in obj), None)
    D = _matrix(obj[dkey]).reshape(-1) if dkey else np.zeros(0)
    model = obj.get("distortion_model", "plumb_bob")
    if model == "equidistant":
        raise ValueError("fisheye (equidistant) distortion is not supported")
    return Intrinsics.from_K(K, int(width), int(height), D.tolist())


def _load_opencv_filestorage(path: Path) -> Intrinsics:
    import cv2

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        K = fs.getNode("camera_matrix").mat()
        D = fs.getNode("distortion_coefficients").mat()
        width = fs.getNode("image_width").real()
        height = fs.getNode("image_height").real()
    finally:
        fs.release()
    if K is None:
        raise ValueError("no camera_matrix node")
    return Intrinsics.from_K(K, int(width), int(height), [] if D is None else D.reshape(-1).tolist())


def load_transform(path: str | Path) -> np.ndarray:
    """Load a 4x4 transform from YAML/JSON: ``matrix`` (4x4 rows) or ``xyz`` + ``rpy``/``quat_xyzw``."""
    path = Path(path)
    if not path.is_file():
        raise BadInput(path, "transform file not found")
    try:
        import yaml

        obj = yaml.safe_load(path.read_text())
        return transform_from_mapping(obj)
    except Exception as exc:  # any YAML or shape failure is one user-facing line
        raise BadInput(path, f"not a usable transform ({exc})") from None


def transform_from_mapping(obj: Mapping[str, Any]) -> np.ndarray:
    """4x4 from ``{matrix: 4x4}`` or ``{xyz: [..], rpy: [..]}`` or ``{xyz, quat_xyzw}`` (metres, radians)."""
    if "matrix" in obj:
        T = np.asarray(obj["matrix"], dtype=np.float64).reshape(4, 4)
        if not np.allclose(T[3], [0, 0, 0, 1]):
            raise ValueError("last row of the matrix must be 0 0 0 1")
        return T
    xyz = obj.get("xyz", (0.0, 0.0, 0.0))
    if "quat_xyzw" in obj:
        R = quat_to_matrix(obj["quat_xyzw"])
    else:
        R = rpy_to_matrix(obj.get("rpy", (0.0, 0.0, 0.0)))
    return make_transform(R, xyz)


def look_at(eye: Sequence[float], target: Sequence[float], up: Sequence[float] = (0, 0, 1)) -> np.ndarray:
    """``T_world_camera`` of an optical-frame camera at ``eye`` looking at ``target`` (metres)."""
    eye, target, up = (np.asarray(a, dtype=np.float64) for a in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [0, 1, 0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_transform(np.stack([x, y, z], axis=1), eye)
