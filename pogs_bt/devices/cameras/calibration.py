"""A stereo pair's calibration, from the files real cameras come with, and the
rectification every stereo driver applies.

* ZED factory calibration (``SN<serial>.conf``, the INI file the ZED tools download per
  camera): per resolution ``[LEFT_CAM_<RES>]`` / ``[RIGHT_CAM_<RES>]`` with ``fx fy cx
  cy`` (px) and ``k1 k2 p1 p2 k3``; ``[STEREO]`` with ``Baseline`` (mm), ``TY``, ``TZ``
  (mm) and the rotation ``RX_<RES>``, ``CV_<RES>``, ``RZ_<RES>`` (a Rodrigues vector,
  rad). They are OpenCV's stereo extrinsics: ``R`` and ``T = (-Baseline, TY, TZ)`` map a
  point from the left camera's frame into the right one's.
* An OpenCV stereo calibration YAML (``cv::FileStorage``, as ``stereoCalibrate`` users
  save it): ``K1 D1 K2 D2 R T`` and ``image_width``/``image_height`` (``T`` in metres, or
  in millimetres with ``T_unit: mm``).

:meth:`StereoCalibration.rectification` gives the remap tables and the rectified
pinhole (``cv2.stereoRectify`` with ``alpha=0``: only valid pixels) that the tracker's
frames use; the rectified left camera is turned by ``R1`` from the physical one.
"""

from __future__ import annotations

import configparser
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pogs_bt.errors import PogsError
from pogs_bt.perception.cameras import Intrinsics

# the ZED's per-eye image sizes by the resolution names of its calibration file
ZED_RESOLUTIONS: dict[str, tuple[int, int]] = {
    "2K": (2208, 1242),
    "FHD": (1920, 1080),
    "HD": (1280, 720),
    "VGA": (672, 376),
}


class CalibrationError(PogsError):
    """A calibration file that cannot be read or does not fit the camera."""


@dataclass(frozen=True)
class StereoCalibration:
    """Both cameras' pinholes (``K1``, ``K2``, px) and distortion (``D1``, ``D2``,
    OpenCV's k1 k2 p1 p2 k3), the extrinsics ``R``, ``T`` (left frame to right frame,
    ``T`` in m) and the image size (width, height, px) of one eye."""

    K1: np.ndarray
    D1: np.ndarray
    K2: np.ndarray
    D2: np.ndarray
    R: np.ndarray
    T: np.ndarray
    size: tuple[int, int]

    @property
    def baseline(self) -> float:
        """Distance between the two optical centres, m."""
        return float(np.linalg.norm(self.T))

    def scaled(self, size: tuple[int, int]) -> StereoCalibration:
        """The same calibration for images of ``size`` (a camera run at another
        resolution than the file gives, with the same aspect ratio)."""
        sx, sy = size[0] / self.size[0], size[1] / self.size[1]
        if abs(sx - sy) > 1e-3 * max(sx, sy):
            raise CalibrationError(
                f"the calibration is for {self.size[0]}x{self.size[1]} images; "
                f"{size[0]}x{size[1]} has another aspect ratio"
            )
        S = np.diag([sx, sy, 1.0])
        return StereoCalibration(
            S @ self.K1, self.D1, S @ self.K2, self.D2, self.R, self.T, (int(size[0]), int(size[1]))
        )

    def rectification(self) -> Rectification:
        """Remap tables for both images and the rectified pinhole and baseline."""
        R1, R2, P1, P2, _, _, _ = cv2.stereoRectify(
            self.K1, self.D1, self.K2, self.D2, self.size, self.R, self.T.reshape(3, 1),
            flags=cv2.CALIB_ZERO_DISPARITY, alpha=0.0,
        )  # fmt: skip
        maps = [
            cv2.initUndistortRectifyMap(K, D, Rr, P, self.size, cv2.CV_32FC1)
            for K, D, Rr, P in ((self.K1, self.D1, R1, P1), (self.K2, self.D2, R2, P2))
        ]
        w, h = self.size
        intrinsics = Intrinsics(
            w, h, float(P1[0, 0]), float(P1[1, 1]), float(P1[0, 2]), float(P1[1, 2])
        )
        baseline = float(-P2[0, 3] / P2[0, 0])
        return Rectification(maps[0], maps[1], intrinsics, baseline, R1)


@dataclass(frozen=True)
class Rectification:
    """What :meth:`StereoCalibration.rectification` gives: the (x, y) remap tables of
    each eye, the rectified pinhole and baseline (m), and ``R1``, the rotation from the
    physical left camera's frame to the rectified one's."""

    left_maps: tuple[np.ndarray, np.ndarray]
    right_maps: tuple[np.ndarray, np.ndarray]
    intrinsics: Intrinsics
    baseline: float
    R1: np.ndarray

    def apply(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Both images rectified (row-aligned, undistorted)."""
        return (
            cv2.remap(left, *self.left_maps, cv2.INTER_LINEAR),
            cv2.remap(right, *self.right_maps, cv2.INTER_LINEAR),
        )

    def T_left_rectified(self) -> np.ndarray:
        """The rectified left camera's pose in the physical left camera's frame (a
        rotation: the optical centre stays)."""
        T = np.eye(4)
        T[:3, :3] = self.R1.T
        return T


def _number(
    section: configparser.SectionProxy, key: str, path: Path, default: float | None
) -> float:
    raw = section.get(key)
    if raw is None:
        if default is None:
            raise CalibrationError(f"{path}: [{section.name}] has no '{key}'")
        return default
    try:
        value = float(raw)
    except ValueError:
        raise CalibrationError(
            f"{path}: [{section.name}] {key} = {raw!r} is not a number"
        ) from None
    if not np.isfinite(value):
        raise CalibrationError(f"{path}: [{section.name}] {key} is not finite")
    return value


def from_zed_conf(path: Path, resolution: str = "HD") -> StereoCalibration:
    """The calibration of a ZED factory file ``SN<serial>.conf`` at ``resolution``
    (2K, FHD, HD or VGA: the per-eye sizes in :data:`ZED_RESOLUTIONS`)."""
    path = Path(path)
    res = resolution.upper()
    if res not in ZED_RESOLUTIONS:
        raise CalibrationError(f"ZED resolution '{resolution}': use {', '.join(ZED_RESOLUTIONS)}")
    conf = configparser.ConfigParser()
    try:
        read = conf.read(path, encoding="utf-8")
    except (configparser.Error, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{path}: not a ZED calibration file ({exc})") from None
    if not read:
        raise CalibrationError(f"{path}: cannot be read")
    eyes = []
    for eye in ("LEFT", "RIGHT"):
        name = f"{eye}_CAM_{res}"
        if name not in conf:
            raise CalibrationError(f"{path}: no [{name}] section (is it a ZED calibration file?)")
        s = conf[name]
        fx, fy = _number(s, "fx", path, None), _number(s, "fy", path, None)
        cx, cy = _number(s, "cx", path, None), _number(s, "cy", path, None)
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        D = np.array([_number(s, k, path, 0.0) for k in ("k1", "k2", "p1", "p2", "k3")])
        eyes.append((K, D))
    if "STEREO" not in conf:
        raise CalibrationError(f"{path}: no [STEREO] section")
    st = conf["STEREO"]
    rvec = np.array([_number(st, f"{k}_{res}", path, 0.0) for k in ("RX", "CV", "RZ")])
    R, _ = cv2.Rodrigues(rvec)
    T = (
        np.array(
            [
                -_number(st, "Baseline", path, None),
                _number(st, "TY", path, 0.0),
                _number(st, "TZ", path, 0.0),
            ]
        )
        / 1000.0
    )
    if not 0.01 <= np.linalg.norm(T) <= 1.0:
        raise CalibrationError(
            f"{path}: a baseline of {1000 * np.linalg.norm(T):.1f} mm is not a stereo camera's"
        )
    (K1, D1), (K2, D2) = eyes
    return StereoCalibration(K1, D1, K2, D2, R, T, ZED_RESOLUTIONS[res])


def from_opencv_yaml(path: Path) -> StereoCalibration:
    """The calibration in an OpenCV FileStorage YAML (see the module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"{path}: no such file")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_FORMAT_YAML)
    if not fs.isOpened():
        raise CalibrationError(f"{path}: not an OpenCV calibration file")
    try:

        def mat(key: str, shape: tuple[int, ...] | None) -> np.ndarray:
            node = fs.getNode(key)
            m = node.mat() if not node.empty() else None
            if m is None:
                raise CalibrationError(f"{path}: no matrix '{key}'")
            m = np.asarray(m, float)
            if shape is not None and m.size != int(np.prod(shape)):
                raise CalibrationError(
                    f"{path}: '{key}' has {m.size} values, not {int(np.prod(shape))}"
                )
            if not np.isfinite(m).all():
                raise CalibrationError(f"{path}: '{key}' is not finite")
            return m.reshape(shape) if shape is not None else m.ravel()

        K1, K2, R = mat("K1", (3, 3)), mat("K2", (3, 3)), mat("R", (3, 3))
        D1, D2, T = mat("D1", None), mat("D2", None), mat("T", (3,))
        width, height = fs.getNode("image_width").real(), fs.getNode("image_height").real()
        unit = fs.getNode("T_unit").string() or "m"
    finally:
        fs.release()
    if width <= 0 or height <= 0:
        raise CalibrationError(f"{path}: needs image_width and image_height (px)")
    if unit not in ("m", "mm"):
        raise CalibrationError(f"{path}: T_unit is m or mm, not {unit!r}")
    T = T / 1000.0 if unit == "mm" else T
    if not 0.01 <= np.linalg.norm(T) <= 1.0:
        raise CalibrationError(
            f"{path}: a baseline of {np.linalg.norm(T):.3f} m is not a stereo camera's"
        )
    return StereoCalibration(K1, D1, K2, D2, R, T, (int(width), int(height)))


def load_calibration(path: Path, resolution: str = "HD") -> StereoCalibration:
    """A ZED ``.conf`` or an OpenCV ``.yaml``/``.yml``, by its suffix."""
    suffix = Path(path).suffix.lower()
    if suffix == ".conf":
        return from_zed_conf(path, resolution)
    if suffix in (".yaml", ".yml"):
        return from_opencv_yaml(path)
    raise CalibrationError(f"{path}: a stereo calibration is a ZED .conf or an OpenCV .yaml")
