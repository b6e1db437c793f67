"""The side-by-side stereo driver on video files rendered by the simulator (known depth),
with ZED factory and OpenCV calibration files; and its error paths. No device here:
the device path differs only in how ``VideoCapture`` is opened."""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from pogs_bt.clock import SimClock, WallClock
from pogs_bt.devices.cameras.calibration import (
    CalibrationError,
    from_opencv_yaml,
    from_zed_conf,
    load_calibration,
)
from pogs_bt.devices.cameras.uvc_stereo import UvcStereoCamera, split_side_by_side
from pogs_bt.motion.config import RobotSettings
from pogs_bt.perception.cameras import CameraFault, Intrinsics
from pogs_bt.perception.stereo import SGBMStereo
from pogs_bt.sim.world import SimSettings, SimWorld

W, H, FX, BASELINE = 672, 376, 340.0, 0.12  # a ZED 2 at VGA


def _pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


@pytest.fixture(scope="module")
def scene():
    """The static camera's view of the iron scene as a ZED 2 at VGA would see it: the
    left eye, and the right eye turned by ``rvec`` (OpenCV's stereo extrinsics), with
    the left eye's true depth."""
    world = SimWorld(RobotSettings(), SimClock(), SimSettings(scene="iron_shelf"))
    K = Intrinsics(W, H, FX, FX, (W - 1) / 2, (H - 1) / 2)
    T_world_left = world.cameras["static"].T_world_camera()
    g = world.geometry()
    left = world.renderer.render(g, K, T_world_left)
    rvec = np.array([0.004, -0.012, 0.003])  # rad: a real pair is a little off parallel
    R, _ = cv2.Rodrigues(rvec)
    T = np.array([-BASELINE, 0.0, 0.0])
    T_right_left = _pose(R, T)  # left-frame points into the right frame
    right_turned = world.renderer.render(g, K, T_world_left @ np.linalg.inv(T_right_left))
    right_parallel = world.renderer.render(g, K, T_world_left @ _pose(np.eye(3), -T))
    world.close()
    sensor = world.sensor.apply  # to 8-bit images with the simulated sensor's noise
    return {
        "K": K,
        "T_world_left": T_world_left,
        "left": sensor(left.rgb),
        "depth": left.depth,
        "rvec": rvec,
        "right_turned": sensor(right_turned.rgb),
        "right_parallel": sensor(right_parallel.rgb),
    }


def _video(
    path: Path, left: np.ndarray, right: np.ndarray, frames: int = 4, fps: float = 15
) -> Path:
    sbs = cv2.cvtColor(np.hstack([left, right]), cv2.COLOR_RGB2BGR)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), fps, (2 * W, H))
    assert writer.isOpened()
    for _ in range(frames):
        writer.write(sbs)
    writer.release()
    return path


def _zed_conf(path: Path, rvec: np.ndarray, baseline_mm: float = 1000 * BASELINE) -> Path:
    eye = f"fx={FX}\nfy={FX}\ncx={(W - 1) / 2}\ncy={(H - 1) / 2}\nk1=0\nk2=0\np1=0\np2=0\nk3=0\n"
    path.write_text(
        "[LEFT_CAM_HD]\nfx=700\nfy=700\ncx=640\ncy=360\n\n"
        f"[LEFT_CAM_VGA]\n{eye}\n[RIGHT_CAM_VGA]\n{eye}\n"
        f"[STEREO]\nBaseline={baseline_mm}\nTY=0\nTZ=0\n"
        f"CV_VGA={rvec[1]}\nRX_VGA={rvec[0]}\nRZ_VGA={rvec[2]}\n",
        encoding="utf-8",
    )
    return path


def _depth_error(frame, truth: np.ndarray) -> tuple[float, float]:
    """Median relative depth error of SGBM on the frame, and the valid fraction."""
    depth = SGBMStereo().depth(frame.left, frame.right, frame.intrinsics.fx, frame.baseline)
    ok = (depth > 0) & (truth > 0)
    return float(np.median(np.abs(depth[ok] - truth[ok]) / truth[ok])), float(ok.mean())


def test_a_zed_pair_turned_off_parallel_is_rectified_to_depth_within_3_percent(scene, tmp_path):
    conf = _zed_conf(tmp_path / "SN1234.conf", scene["rvec"])
    video = _video(tmp_path / "zed.avi", scene["left"], scene["right_turned"])
    cam = UvcStereoCamera(
        "static", video, from_zed_conf(conf, "VGA"), WallClock(), lambda: scene["T_world_left"]
    )
    try:
        frame = cam.read(2.0)
    finally:
        cam.close()
    assert frame.left.shape == (H, W, 3) and frame.camera == "static"
    assert abs(frame.baseline - BASELINE) < 1e-9
    err, valid = _depth_error(frame, scene["depth"])
    assert err < 0.03 and valid > 0.3, (err, valid)
    # unrectified, the same pair is off by rows and SGBM finds far less
    raw_l, raw_r = split_side_by_side(
        cv2.cvtColor(np.hstack([scene["left"], scene["right_turned"]]), cv2.COLOR_RGB2BGR)
    )
    raw = SGBMStereo().depth(raw_l, raw_r, FX, BASELINE)
    ok = (raw > 0) & (scene["depth"] > 0)
    raw_err = np.median(np.abs(raw[ok] - scene["depth"][ok]) / scene["depth"][ok])
    assert raw_err > 2 * err, (raw_err, err)
    # the frames' camera is the rectified left one: turned, not moved, from the physical
    assert np.allclose(frame.T_world_camera[:3, 3], scene["T_world_left"][:3, 3])


def test_an_opencv_calibration_yaml_gives_the_same_rectification(scene, tmp_path):
    R, _ = cv2.Rodrigues(scene["rvec"])
    K = scene["K"].K
    fs = cv2.FileStorage(str(tmp_path / "stereo.yaml"), cv2.FILE_STORAGE_WRITE)
    for key, value in (("K1", K), ("D1", np.zeros(5)), ("K2", K), ("D2", np.zeros(5))):
        fs.write(key, value)
    fs.write("R", R)
    fs.write("T", np.array([-120.0, 0, 0]))
    fs.write("T_unit", "mm")
    fs.write("image_width", W)
    fs.write("image_height", H)
    fs.release()
    from_yaml = load_calibration(tmp_path / "stereo.yaml").rectification()
    from_conf = load_calibration(_zed_conf(tmp_path / "SN1.conf", scene["rvec"]), "VGA")
    ref = from_conf.rectification()
    assert abs(from_yaml.baseline - ref.baseline) < 1e-9
    assert np.allclose(from_yaml.left_maps[0], ref.left_maps[0], atol=1e-3)
    assert np.allclose(from_yaml.R1, ref.R1)


def test_frames_are_latest_only_and_the_end_of_a_video_is_a_fault(scene, tmp_path):
    video = _video(tmp_path / "p.avi", scene["left"], scene["right_parallel"], frames=3, fps=30)
    calib = from_zed_conf(_zed_conf(tmp_path / "SN2.conf", np.zeros(3)), "VGA")
    cam = UvcStereoCamera("wrist", video, calib, WallClock(), lambda: np.eye(4), timeout_s=0.5)
    try:
        first = cam.read()
        assert cam.read() is first or cam.read().t > first.t  # never an older frame
        deadline = time.monotonic() + 5
        while cam.newest_t() is not None and cam._thread.is_alive() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.6)  # the last frame ages past the timeout
        with pytest.raises(CameraFault, match="end of the video file"):
            cam.read()
        assert cam.grabbed == 3
    finally:
        cam.close()


def test_a_video_that_does_not_fit_the_calibration_is_refused(scene, tmp_path):
    video = _video(tmp_path / "p.avi", scene["left"], scene["right_parallel"], frames=1)
    hd = from_zed_conf(_zed_conf(tmp_path / "SN3.conf", np.zeros(3)), "VGA").scaled((1344, 752))
    with pytest.raises(CalibrationError, match="gives 1344x376 images"):
        UvcStereoCamera("static", video, hd, WallClock(), lambda: np.eye(4))
    with pytest.raises(CameraFault, match="no video file"):
        UvcStereoCamera("static", tmp_path / "none.avi", hd, WallClock(), lambda: np.eye(4))


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("[STEREO]\nBaseline=120\n", "no \\[LEFT_CAM_VGA\\]"),
        ("not an ini file", "not a ZED calibration file"),
        ("[LEFT_CAM_VGA]\nfx=nan\nfy=1\ncx=1\ncy=1\n[RIGHT_CAM_VGA]\nfx=1\nfy=1\ncx=1\ncy=1\n"
         "[STEREO]\nBaseline=120\n", "not finite"),
        ("[LEFT_CAM_VGA]\nfx=1\nfy=1\ncx=1\ncy=1\n[RIGHT_CAM_VGA]\nfx=1\nfy=1\ncx=1\ncy=1\n"
         "[STEREO]\nBaseline=5000\n", "is not a stereo camera's"),
    ],
)  # fmt: skip
def test_a_broken_zed_calibration_file_is_a_clear_error(tmp_path, text, fragment):
    path = tmp_path / "SN9.conf"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(CalibrationError, match=fragment):
        from_zed_conf(path, "VGA")
    with pytest.raises(CalibrationError, match="ZED resolution"):
        from_zed_conf(path, "8K")
    with pytest.raises(CalibrationError, match=r"ZED \.conf or an OpenCV \.yaml"):
        load_calibration(tmp_path / "calib.json")
    with pytest.raises(CalibrationError, match="no such file"):
        from_opencv_yaml(tmp_path / "none.yaml")


def _real_mission(folder: Path, cameras: str) -> Path:
    path = folder / "cell.yaml"
    path.write_text(
        "mission: cell\n"
        "robot: {driver: ur_rtde, host: 127.0.0.1}\n"
        f"world:\n  backend: real\n  cameras:\n{cameras}"
        "tree: succeed\n",
        encoding="utf-8",
    )
    return path


POSE = "[[1, 0, 0, 0.5], [0, 1, 0, 0], [0, 0, 1, 1.0], [0, 0, 0, 1]]"


def test_camera_check_on_a_zed_video_reports_depth_within_3_percent(scene, tmp_path, capsys):
    """``pogs-bt camera check`` on a side-by-side video with a ZED calibration file: the
    depth it saves is within 3% (median) of the rendered scene's true depth."""
    import json

    from pogs_bt.cli import main

    _zed_conf(tmp_path / "SN1234.conf", scene["rvec"])
    _video(tmp_path / "static.avi", scene["left"], scene["right_turned"], frames=20, fps=15)
    mission = _real_mission(
        tmp_path,
        "    static: {source: static.avi, calibration: SN1234.conf, resolution: VGA,\n"
        f"             T_world_camera: {POSE}}}\n",
    )
    out = tmp_path / "check"
    assert main(["camera", "check", str(mission), "--seconds", "1", "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "camera static (uvc_stereo, static.avi): 672x376 rectified" in printed
    (report,) = json.loads((out / "camera_check.json").read_text())
    assert report["frames"] >= 8 and 10 <= report["fps"] <= 20, report  # played at 15 fps
    assert report["valid_depth"] > 0.3 and (out / "camera_check_static.png").is_file()
    depth, truth = np.load(out / "camera_check_static_depth.npy"), scene["depth"]
    ok = (depth > 0) & (truth > 0)
    assert np.median(np.abs(depth[ok] - truth[ok]) / truth[ok]) < 0.03


@pytest.mark.parametrize(
    "camera, fragment",
    [
        ("    static: {source: 0, calibration: SN.conf}\n", "either T_world_camera"),
        (f"    static: {{source: 0, calibration: SN.conf, T_world_camera: {POSE},\n"
         "             carried: true}\n", "either T_world_camera"),
        ("    static: {source: 0, calibration: SN.conf,\n"
         "             T_world_camera: [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}\n",
         "must be a rotation"),
        (f"    static: {{source: 99, calibration: SN.conf, T_world_camera: {POSE}}}\n",
         "device index is 0 to 63"),
        (f"    static: {{source: 0, calibration: SN.conf, T_world_camera: {POSE}, fps: .nan}}\n",
         "cameras.static.fps"),
        (f"    static: {{driver: zed9, source: 0, calibration: SN.conf, T_world_camera: {POSE}}}\n",
         "cameras.static.driver"),
    ],
)  # fmt: skip
def test_a_wrong_camera_configuration_is_a_located_mission_error(tmp_path, camera, fragment):
    from pogs_bt.errors import MissionError
    from pogs_bt.mission import load

    with pytest.raises(MissionError) as info:
        load(_real_mission(tmp_path, camera))
    text = str(info.value)
    assert fragment in text and "cell.yaml:" in text, text


def test_a_carried_camera_moves_with_the_arms_mount_and_a_static_one_stays(scene, tmp_path):
    from pogs_bt.devices.cameras.config import CameraConfig, open_camera
    from pogs_bt.paths import PathPolicy

    _zed_conf(tmp_path / "SN5.conf", scene["rvec"])
    _video(tmp_path / "wrist.avi", scene["left"], scene["right_turned"], frames=2)
    config = CameraConfig(
        source="wrist.avi", calibration="SN5.conf", resolution="VGA", carried=True
    )
    mount = {"T": np.eye(4)}
    paths = PathPolicy(tmp_path / "cell.yaml")
    cam = open_camera("wrist", config, WallClock(), paths, lambda: mount["T"], realtime=False)
    try:
        mount["T"] = _pose(np.eye(3), np.array([0.4, 0.1, 0.3]))
        # the frames' camera: the mount's pose turned by the rectification, not moved
        assert np.allclose(cam.T_world_camera(), mount["T"] @ cam.T_physical_frame)
        assert not np.allclose(cam.T_physical_frame[:3, :3], np.eye(3))
        assert np.allclose(cam.T_physical_frame[:3, 3], 0)
    finally:
        cam.close()
    with pytest.raises(ValueError, match="needs the arm's camera mount pose"):
        open_camera("wrist", config, WallClock(), paths, None)
    outside = CameraConfig(
        source="/etc/hostname", calibration="SN5.conf", resolution="VGA", carried=True
    )
    with pytest.raises(Exception, match="outside the mission's folders"):
        open_camera("wrist", outside, WallClock(), paths, lambda: np.eye(4))


def test_the_cameras_page_example_is_a_valid_world():
    """docs/cameras.md's configuration validates as it stands."""
    import re

    import yaml

    from pogs_bt.real_world import RealSettings

    page = (Path(__file__).resolve().parent.parent / "docs" / "cameras.md").read_text()
    example = yaml.safe_load(re.search(r"```yaml\n(.*?)```", page, re.S).group(1))
    settings = RealSettings.model_validate({"cameras": example["world"]["cameras"]})
    assert settings.cameras["static"].T_world_camera is not None
    assert settings.cameras["wrist"].carried


def test_a_real_mission_that_tracks_without_cameras_fails_validation_at_the_node(tmp_path):
    from pogs_bt.errors import MissionError
    from pogs_bt.mission import load

    path = tmp_path / "cell.yaml"
    path.write_text(
        "mission: cell\nrobot: {driver: ur_rtde, host: 127.0.0.1}\nworld: {backend: real}\n"
        "tree:\n  sequence:\n    children:\n      - gripper: {action: open}\n"
        "      - track: {camera: static}\n",
        encoding="utf-8",
    )
    with pytest.raises(MissionError) as info:
        load(path)
    (problem,) = info.value.problems
    assert "'track' needs the world's cameras" in str(problem) and problem.loc.line == 8
    assert "configure world.cameras" in problem.hint
    _zed_conf(tmp_path / "SN1.conf", np.zeros(3))
    text = path.read_text().replace(
        "world: {backend: real}",
        "world:\n  backend: real\n  cameras:\n    static: {source: 0, calibration: SN1.conf,"
        f" T_world_camera: {POSE}}}",
    )
    path.write_text(text, encoding="utf-8")
    assert load(path).name == "cell"  # with a camera configured it validates


def test_a_learned_stereo_network_from_a_local_checkpoint_gives_the_frames_depth(scene, tmp_path):
    """The learned-stereo slot with a random-init exported network (no weights here):
    loaded from the mission's folder, run on each rectified pair, its disparity turned
    into depth; a missing checkpoint is a clear error."""
    import torch

    from pogs_bt.devices.cameras.config import CameraConfig, open_camera
    from pogs_bt.errors import PogsError
    from pogs_bt.paths import PathPolicy

    class TinyStereo(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.conv = torch.nn.Conv2d(6, 1, 3, padding=1)

        def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
            x = torch.cat([left, right], 1) / 255.0
            return 8.0 + 32.0 * torch.sigmoid(self.conv(x))  # disparity, px

    torch.manual_seed(0)
    example = (torch.zeros(1, 3, H, W), torch.zeros(1, 3, H, W))
    torch.export.save(torch.export.export(TinyStereo(), example), str(tmp_path / "stereo_net.pt2"))
    _zed_conf(tmp_path / "SN7.conf", np.zeros(3))
    _video(tmp_path / "v.avi", scene["left"], scene["right_parallel"], frames=2)
    paths = PathPolicy(tmp_path / "cell.yaml")
    config = CameraConfig(
        source="v.avi", calibration="SN7.conf", resolution="VGA", T_world_camera=np.eye(4).tolist(),
        depth="learned", depth_checkpoint="stereo_net.pt2",
    )  # fmt: skip
    cam = open_camera("static", config, WallClock(), paths, realtime=False)
    try:
        frame = cam.read(2.0)
    finally:
        cam.close()
    assert frame.depth is not None and frame.depth.shape == (H, W)
    assert frame.depth.dtype == np.float32 and np.isfinite(frame.depth).all()
    near, far = FX * BASELINE / 40.0, FX * BASELINE / 8.0  # the network's disparity range
    assert near - 1e-4 <= frame.depth.min() and frame.depth.max() <= far + 1e-4
    missing = config.model_copy(update={"depth_checkpoint": "none.pt2"})
    with pytest.raises(PogsError, match="checkpoint not found"):
        open_camera("static", missing, WallClock(), paths)
    with pytest.raises(ValueError, match="takes a depth_checkpoint"):
        CameraConfig(
            source=0, calibration="x.conf", T_world_camera=np.eye(4).tolist(), depth="learned"
        )
