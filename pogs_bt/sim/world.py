"""The ``sim`` world backend: tabletop scene, kinematic UR with gripper, stereo cameras, human.

Everything advances on the simulated clock. Perception gets camera frames only;
ground truth (object poses, what is held, instance maps) is exposed for metrics
and for the simulated detector, kept apart under ``truth``/``extras``.
"""

from __future__ import annotations

import dataclasses
import math
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from pogs_bt.clock import Clock, SimClock
from pogs_bt.geometry import yaw_pose
from pogs_bt.mission.sections import register_check
from pogs_bt.motion.config import RobotSettings
from pogs_bt.motion.gripper import SimGripper
from pogs_bt.motion.robot import SimRobot
from pogs_bt.motion.robot_shape import robot_parts
from pogs_bt.paths import PathPolicy, PathRefused
from pogs_bt.perception.cameras import Camera, CameraFault, Intrinsics, StereoFrame, look_at
from pogs_bt.perception.stereo import SGBMStereo, disparities_for
from pogs_bt.sim import physics
from pogs_bt.sim.faults import CameraFaults, Fault
from pogs_bt.sim.human import HumanScript
from pogs_bt.sim.render import ROBOT_ID, Geometry, Renderer, SensorModel
from pogs_bt.sim.scene import (
    CameraSpec,
    SimObject,
    build_objects,
    load_scene,
)
from pogs_bt.world import WorldBackend, register_backend


class SimSettings(BaseModel):
    """The ``world:`` section of a simulated mission. Injected camera faults live here,
    not in the scene: they belong to one run, the scene to many (see
    :mod:`pogs_bt.sim.faults`)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    scene: str = Field("jigsaw_shelf", description="Built-in scene name or a scene YAML file.")
    depth: Literal["stereo", "sensor", "none"] = Field(
        "stereo", description="Depth from SGBM on the rendered pair, a noisy sensor model, or none."
    )
    image_noise: float = Field(2.0, ge=0, description="Gaussian image noise, 8-bit levels.")
    exposure: float = Field(1.0, gt=0, description="Exposure gain.")
    depth_noise: float = Field(0.003, ge=0, description="Sensor model: sigma = k z^2 (k, 1/m).")
    resolution_scale: float = Field(1.0, gt=0, le=2, description="Scale every camera's resolution.")
    friction: float = Field(0.5, gt=0, description="Finger-object friction coefficient.")
    show_robot: bool = Field(True, description="Render the arm and gripper (they occlude).")
    faults: list[Fault] = Field(
        default_factory=list,
        description="Camera faults to inject (drop, freeze, black, saturated, hide_marker), "
        "each naming its camera and a window: see pogs_bt.sim.faults.",
    )


class SimCamera(Camera):
    """A simulated stereo camera: static on a stand, or on the wrist (moves with the arm).

    Frame ``i`` is captured at ``i / fps`` s of simulated time, unless an injected fault
    (:mod:`pogs_bt.sim.faults`) drops it or freezes the camera. A frame is rendered
    when first read, from the world as it is then, and kept: reads until the next
    frame arrives return that same frame (latest-only, see :class:`Camera`).
    """

    def __init__(self, name: str, spec: CameraSpec, world: SimWorld, scale: float) -> None:
        self.name = name
        self.spec = spec
        self.world = world
        self.intrinsics = Intrinsics.from_fov(
            round(spec.width * scale), round(spec.height * scale), spec.hfov_deg
        )
        self.baseline = spec.baseline
        self.fps = spec.fps
        self.timeout_s = spec.timeout_s
        self._cache: tuple[int, StereoFrame] | None = None
        min_depth = 0.15 if spec.mount == "wrist" else 0.35
        self._stereo = SGBMStereo(
            num_disparities=disparities_for(self.intrinsics.fx, spec.baseline, min_depth)
        )
        if spec.mount == "static":
            if spec.xyz is None or spec.look_at is None:
                raise ValueError(f"static camera '{name}' needs xyz and look_at")
            self._T = look_at(np.asarray(spec.xyz, float), np.asarray(spec.look_at, float))

    def T_world_camera(self) -> np.ndarray:
        if self.spec.mount == "wrist":
            return self.world.robot.kin.fk_camera(self.world.robot.q)
        return self._T

    def sees(self, p: np.ndarray, radius: float, margin: float = 0.05) -> bool:
        """Whether a point (with a radius, m) projects inside the image, with a margin."""
        T = self.T_world_camera()
        pc = (np.asarray(p, float) - T[:3, 3]) @ T[:3, :3]
        if pc[2] <= 0.1:
            return False
        K = self.intrinsics
        r_px = radius / pc[2] * K.fx
        u = K.fx * pc[0] / pc[2] + K.cx
        v = K.fy * pc[1] / pc[2] + K.cy
        m = margin * K.width
        return (m + r_px <= u <= K.width - m - r_px) and (m + r_px <= v <= K.height - m - r_px)

    def _newest_index(self) -> int | None:
        index = math.floor(self.world.clock.now() * self.fps + 1e-9)
        return self.world.faults.newest_delivered(self.name, index, self.fps)

    def newest_t(self) -> float | None:
        index = self._newest_index()
        return None if index is None else index / self.fps

    def read(self, timeout_s: float | None = None) -> StereoFrame:
        """The newest frame that arrived, at most ``timeout_s`` old (default
        :attr:`timeout_s`), else :class:`CameraFault`; rendering costs no simulated time."""
        timeout = self.timeout_s if timeout_s is None else timeout_s
        index = self._newest_index()
        if index is None:
            raise CameraFault(self.name, "no frame yet; is the camera streaming?")
        age = self.world.clock.now() - index / self.fps
        if age > timeout:
            raise CameraFault(
                self.name,
                f"no new frame for {age:.2f} s (timeout {timeout:.2f} s); "
                "check that it is connected and streaming",
            )
        if self._cache is not None and self._cache[0] == index:
            return self._cache[1]
        frame = self.world.render_frame(self, index / self.fps)
        self._cache = (index, frame)
        return frame


class GroundTruth:
    """What only metrics may read."""

    def __init__(self, world: SimWorld) -> None:
        self._world = world

    def object_poses(self) -> dict[str, np.ndarray]:
        return {o.label: o.T_world_obj.copy() for o in self._world.objects}

    def held(self) -> str | None:
        held = self._world.held
        return held.label if held is not None else None


SIM_SERVICES = frozenset({"robot", "gripper", "cameras", "human", "robot_settings", "truth"})


class SimWorld:
    """Services: ``robot``, ``gripper``, ``cameras``, ``human``, ``robot_settings``, ``truth``."""

    def __init__(
        self,
        robot_settings: RobotSettings,
        clock: Clock,
        settings: SimSettings | None = None,
        seed: int = 0,
        paths: PathPolicy | None = None,
    ) -> None:
        if not isinstance(clock, SimClock):
            raise ValueError("the sim world needs the simulated clock (world.clock: auto or sim)")
        self.settings = settings or SimSettings()
        self.clock = clock
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.robot_settings = robot_settings
        kin = robot_settings.kinematics()
        self.robot = SimRobot(
            kin,
            robot_settings.planner(kin),
            clock,
            robot_settings.pose(robot_settings.initial_pose),
        )
        self.gripper = SimGripper(
            clock, robot_settings.gripper.stroke, robot_settings.gripper.speed
        )
        self.spec, path = load_scene(self.settings.scene, paths)
        self.scene_name = self.spec.scene
        self.objects: list[SimObject] = build_objects(self.spec, path.parent, paths)
        t = self.spec.table
        self.table_z = t.height
        self.table_bounds = (
            t.centre[0] - t.size[0] / 2,
            t.centre[1] - t.size[1] / 2,
            t.centre[0] + t.size[0] / 2,
            t.centre[1] + t.size[1] / 2,
        )
        self.renderer = Renderer(seed, self.spec.light.ambient, self.spec.light.direction, t.colour)
        self.cameras: dict[str, SimCamera] = {
            name: SimCamera(name, spec, self, self.settings.resolution_scale)
            for name, spec in self.spec.cameras.items()
        }
        self.faults = CameraFaults(self.settings.faults, seed)
        self.faults.check_cameras(list(self.cameras), self.scene_name)
        self.human = HumanScript(np.random.default_rng(seed + 1000))
        self.truth = GroundTruth(self)
        self.held: SimObject | None = None
        self.T_tcp_held = np.eye(4)
        self._pending: physics.GraspContact | None = None
        # the simulator does not stop a held object at the table (no rigid-body contact
        # while held); each time one goes into it is recorded, so a run that would have
        # hit the table on a real robot says so (see collision_report)
        self.held_in_table: list[dict] = []
        self._place_objects()
        self.gripper.contact_width = self._contact_width
        self.robot.force_sensor = self._tcp_force
        self._support: tuple[int, str, float] | None = None  # (motion, object, height)
        self.gripper.on_close = self._on_close
        self.gripper.on_open = self._on_open
        clock.add_stepper(self.human.step)
        clock.add_stepper(self._carry)
        self.sensor = SensorModel(
            np.random.default_rng(seed + 7), self.settings.image_noise, self.settings.exposure
        )
        self._pool: ThreadPoolExecutor | None = None  # made on first render, ended by close()

    # --- scene set-up ------------------------------------------------------------------
    def _place_objects(self) -> None:
        placed: list[SimObject] = []
        static_cam = self.cameras.get("static")
        for obj in self.objects:
            if obj.spec.pose == "random":
                in_view = static_cam.sees if static_cam is not None else (lambda p, r: True)
                obj.T_world_obj = self.human.sample_pose(
                    obj, placed, 2, in_view, self.table_bounds, self.table_z
                )
                obj.T_world_obj = yaw_pose(
                    obj.T_world_obj[0, 3],
                    obj.T_world_obj[1, 3],
                    self.table_z + 0.3,
                    float(self.rng.uniform(-math.pi, math.pi)),
                )
            else:
                xyz = obj.spec.pose.xyz
                z = xyz[2] if len(xyz) == 3 else self.table_z + 0.5
                obj.T_world_obj = yaw_pose(xyz[0], xyz[1], z, obj.spec.pose.yaw)
            if obj.spec.pose == "random" or len(obj.spec.pose.xyz) == 2:
                obj.T_world_obj = physics.settle(obj, placed, self.table_z)
            placed.append(obj)

    def object(self, label: str) -> SimObject:
        for obj in self.objects:
            if obj.label == label:
                return obj
        raise KeyError(
            f"no object '{label}' in scene {self.scene_name}; "
            f"objects: {[o.label for o in self.objects]}"
        )

    # --- grasping ------------------------------------------------------------------------
    def tcp_pose(self) -> np.ndarray:
        return self.robot.kin.fk(self.robot.q)

    def _contact_width(self) -> float | None:
        contact = physics.grasp_contact(
            [o for o in self.objects if o.movable],
            self.tcp_pose(),
            self.gripper.width(),
            self.settings.friction,
        )
        self._pending = contact
        return contact.width if contact is not None else None

    # a held object pressed onto a surface: linear springs, this stiff (N/m); a guarded
    # move at 10 N stops it 2.5 mm in, under the 5 mm the table record counts
    contact_stiffness = 4000.0

    def _tcp_force(self) -> float:
        """What a wrist force sensor reads (N): a held object's bottom pressed below the
        highest surface under it. The surface is found once per motion (it does not move
        while the arm lowers onto it)."""
        if self.held is None:
            return 0.0
        T = self.tcp_pose() @ self.T_tcp_held
        z_bottom = float(self.held.mesh.transformed(T)[:, 2].min())
        key = (self.robot._active_token, self.held.label)
        if self._support is None or self._support[:2] != key:
            others = [o for o in self.objects if o is not self.held]
            support = physics.support_below(self.held, T, others, self.table_z)
            self._support = (*key, support)
        return self.contact_stiffness * max(0.0, self._support[2] - z_bottom)

    def _on_close(self, width: float) -> None:
        contact = self._pending
        if contact is None:
            return
        self.held = contact.obj
        self.held.held = True
        self.T_tcp_held = np.linalg.inv(self.tcp_pose()) @ self.held.T_world_obj

    def _on_open(self) -> None:
        if self.held is None:
            return
        obj, self.held = self.held, None
        obj.held = False
        obj.T_world_obj = physics.settle(obj, self.objects, self.table_z)

    def _carry(self, t_from: float, t_to: float) -> None:
        if self.held is None:
            return
        self.held.T_world_obj = self.tcp_pose() @ self.T_tcp_held
        depth = self.table_z - float(self.held.world_vertices()[:, 2].min())
        last = self.held_in_table[-1] if self.held_in_table else None
        if depth > 0.005:  # 5 mm: more than a mesh's rounding
            if last is not None and last["until"] >= t_from - 1e-9:
                last["until"], last["depth_m"] = t_to, max(last["depth_m"], depth)
            else:
                self.held_in_table.append(
                    {"t": t_from, "until": t_to, "object": self.held.label, "depth_m": depth}
                )

    def collision_report(self) -> dict:
        """Times a held object was inside the table (a real robot would have hit it)."""
        eps = self.held_in_table
        return {
            "held_object_in_table": len(eps),
            "max_depth_cm": round(100 * max((e["depth_m"] for e in eps), default=0.0), 2),
            "seconds": round(sum(e["until"] - e["t"] for e in eps), 2),
            "episodes": [  # when, to line up with the run's events
                {
                    "t": round(e["t"], 2),
                    "until": round(e["until"], 2),
                    "object": e["object"],
                    "depth_cm": round(100 * e["depth_m"], 2),
                }
                for e in eps[:50]
            ],
        }

    def set_held_offset(self, T_tcp_obj: np.ndarray) -> None:
        """Used by the human turning a tool in the hand."""
        self.T_tcp_held = T_tcp_obj

    # --- the human -------------------------------------------------------------------------
    def perturb(self, tier: int, labels: list[str] | None = None) -> float:
        """Move movable objects (or the named ones) to new poses; returns when the hand is done."""
        chosen = (
            [self.object(lbl) for lbl in labels]
            if labels
            else [o for o in self.objects if o.movable and not o.held]
        )
        cam = self.cameras.get("static")
        end = self.clock.now()
        planned = [o for o in self.objects if o not in chosen]
        for obj in chosen:
            goal = self.human.sample_pose(
                obj,
                planned,
                tier,
                cam.sees if cam else (lambda p, r: True),
                self.table_bounds,
                self.table_z,
            )
            # a stand-in at the goal: settled there, and kept so later goals keep clear of it
            proxy = SimObject(obj.index, obj.spec, obj.mesh)
            proxy.T_world_obj = goal
            proxy.T_world_obj = physics.settle(
                proxy, [o for o in self.objects if o is not obj], self.table_z
            )
            end = self.human.move(obj, proxy.T_world_obj, self.clock.now())
            planned.append(proxy)
        return end

    def perturb_target(self, label: str, tier: int, max_shift: float = 0.15) -> float:
        """Move a servoing target (the marker platform): tier 1 slides it in the table plane
        (yaw within ±30 degrees); tier 2 also lifts it up to 15 cm and tilts it up to 20
        degrees, held in the air by the hand. Returns when the motion ends."""
        obj = self.object(label)
        cam = self.cameras.get("static")
        others = [o for o in self.objects if o is not obj]
        start = obj.T_world_obj
        for _ in range(400):
            shift = self.human.rng.uniform(-max_shift, max_shift, 2)
            yaw = math.atan2(start[1, 0], start[0, 0]) + self.human.rng.uniform(-0.52, 0.52)
            goal = yaw_pose(start[0, 3] + shift[0], start[1, 3] + shift[1], self.table_z, yaw)
            clear = all(
                np.hypot(*(goal[:2, 3] - o.T_world_obj[:2, 3]))
                > obj.footprint_radius + o.footprint_radius
                for o in others
            )
            x0, y0, x1, y1 = self.table_bounds
            on_table = x0 < goal[0, 3] < x1 and y0 < goal[1, 3] < y1
            if clear and on_table and (cam is None or cam.sees(goal[:3, 3], obj.footprint_radius)):
                break
        else:
            raise RuntimeError(f"no free place to move the target '{label}'")
        if tier >= 2:
            lift = self.human.rng.uniform(0.03, 0.15)
            tilt_axis = self.human.rng.normal(size=2)
            tilt_axis /= np.linalg.norm(tilt_axis)
            tilt = self.human.rng.uniform(-0.35, 0.35)
            c, s_ = math.cos(tilt), math.sin(tilt)
            kx, ky = tilt_axis
            K = np.array([[0, 0, ky], [0, 0, -kx], [-ky, kx, 0]])
            R_tilt = np.eye(3) + s_ * K + (1 - c) * K @ K
            goal[:3, :3] = R_tilt @ goal[:3, :3]
            goal[2, 3] += lift
        return self.human.move(obj, goal, self.clock.now(), lift=0.0 if tier >= 2 else 0.02)

    # --- rendering -----------------------------------------------------------------------
    def geometry(self, hide_markers: bool = False) -> Geometry:
        """The world's triangles now; ``hide_markers``: ArUco markers drawn covered
        (the platform's plain top), for a camera a fault hides them from."""
        g = Geometry()
        g.set_table(self.table_z, self.table_bounds)
        for obj in self.objects:
            mesh = obj.mesh
            if hide_markers and mesh.top_image is not None:
                mesh = dataclasses.replace(mesh, top_image=None)
            g.add(obj.world_vertices(), mesh.faces, obj.instance_id, mesh, obj.T_world_obj)
        if self.settings.show_robot:
            for v, f in robot_parts(self.robot.kin, self.robot.q, self.gripper.width()):
                g.add(v, f, ROBOT_ID)
        return g

    def render_frame(self, camera: SimCamera, t: float) -> StereoFrame:
        """The frame ``camera`` captures at ``t`` (s), with the faults injected then."""
        exposure = self.faults.exposure(camera.name, t)
        if exposure is not None:
            return self._bad_exposure_frame(camera, t, exposure)
        g = self.geometry(hide_markers=self.faults.hides_marker(camera.name, t))
        T_left = camera.T_world_camera()
        T_right = T_left.copy()
        T_right[:3, 3] += T_left[:3, 0] * camera.baseline
        K = camera.intrinsics
        # the two images in parallel: ray casting and numpy both release the GIL
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="render")
        right_job = self._pool.submit(self.renderer.render, g, K, T_right)
        left = self.renderer.render(g, K, T_left)
        right = right_job.result()
        s = self.settings
        rgb_l = self.sensor.apply(left.rgb)
        rgb_r = self.sensor.apply(right.rgb)
        depth = None
        if s.depth == "stereo":
            depth = camera._stereo.depth(rgb_l, rgb_r, K.fx, camera.baseline)
        elif s.depth == "sensor":
            z = left.depth
            noisy = (
                z
                + self.sensor.rng.standard_normal(z.shape, dtype=np.float32) * s.depth_noise * z * z
            )
            depth = np.where(z > 0, noisy, 0).astype(np.float32)
        labels = {o.instance_id: o.label for o in self.objects}
        extras = {
            "true_depth": left.depth,
            "instance": left.instance,
            "labels": labels,
            "T_world_obj": self.truth.object_poses(),
        }
        robot = left.instance == -2  # the robot's own pixels: what a real camera's mask says
        if robot.any():
            import cv2

            kernel = np.ones((5, 5), np.uint8)
            extras["self_mask"] = cv2.dilate(robot.astype(np.uint8), kernel).astype(bool)
        return StereoFrame(
            t=t,
            left=rgb_l,
            right=rgb_r,
            intrinsics=K,
            baseline=camera.baseline,
            T_world_camera=T_left,
            depth=depth,
            camera=camera.name,
            extras=extras,
        )

    def _bad_exposure_frame(self, camera: SimCamera, t: float, kind: str) -> StereoFrame:
        """A black (no light) or saturated (far past full scale) frame through the sensor
        model: nothing is seen, so there is no depth, no instance and no true depth."""
        K = camera.intrinsics
        level = 0.0 if kind == "black" else 1000.0
        rgb = np.full((K.height, K.width, 3), level, np.float32)
        zeros = np.zeros((K.height, K.width), np.float32)
        return StereoFrame(
            t=t,
            left=self.sensor.apply(rgb),
            right=self.sensor.apply(rgb),
            intrinsics=K,
            baseline=camera.baseline,
            T_world_camera=camera.T_world_camera(),
            depth=None if self.settings.depth == "none" else zeros.copy(),
            camera=camera.name,
            extras={
                "true_depth": zeros,
                "instance": np.full((K.height, K.width), -1, np.int32),
                "labels": {o.instance_id: o.label for o in self.objects},
                "T_world_obj": self.truth.object_poses(),
                "fault": kind,
            },
        )

    def sim_detector(self, miss_rate: float, edge_px: int, merge_rate: float) -> Any:
        """The simulator's mask source for a scan (its instance map with these detector
        errors, seeded by the world's seed)."""
        from pogs_bt.sim.masks import SimDetector, SimDetectorErrors

        return SimDetector(SimDetectorErrors(miss_rate, edge_px, merge_rate), seed=self.seed)

    def attach(self, runtime: Any) -> None:
        """The run's ground-truth observer: true errors added to its domain events
        (:mod:`pogs_bt.sim.observer`); behaviours never read the truth themselves."""
        from pogs_bt.sim.observer import attach_truth

        attach_truth(self, runtime)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


def _make(settings: SimSettings, mission: Any, clock: Clock) -> SimWorld:
    robot = mission.section("robot") if mission is not None else None
    world_settings = mission.section("world") if mission is not None else None
    seed = world_settings.seed if world_settings is not None else 0
    paths = None
    if mission is not None:
        paths = PathPolicy(mission.file, trusted=getattr(mission, "trust_paths", False))
    return SimWorld(robot or RobotSettings(), clock, settings, seed, paths)


def scene_check(settings: dict[str, BaseModel], paths: PathPolicy) -> list[tuple[str, str]]:
    """At validation: a simulated mission's scene exists, parses and lies inside the
    mission's folders (its meshes are read when the world is made)."""
    world = settings["world"]
    if getattr(world, "backend", None) != "sim":
        return []
    scene = world.settings.scene  # type: ignore[attr-defined]
    try:
        load_scene(scene, paths)
    except (FileNotFoundError, PathRefused) as exc:
        return [("world.scene", str(exc).strip("'\""))]
    return []


register_check(scene_check)


register_backend(
    WorldBackend(
        "sim",
        SimSettings,
        _make,
        "The built-in simulator (CPU).",
        clocks=("auto", "sim"),
        provides=lambda settings: SIM_SERVICES,
    )
)
