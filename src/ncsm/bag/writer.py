"""Writing a run as a rosbag2 directory with MCAP storage (``ncsm run --bag``; docs/bag.md).

Three writers, one responsibility each:
- ``BagFile``: the rosbag2 directory (``rosbags``): one connection per topic, messages serialised as CDR;
- ``ControllerLog``: what crosses the controller's boundary at each call (the encoders, the delivered
  features, the command) and what it estimated (C per camera, δ): written by ``ncsm run`` and by
  ``ncsm replay`` alike;
- ``RunBag``: a simulated run's truth (``/tf_static``, ``/tf`` at every control tick, the true
  intrinsics, rendered frames, the result) around a ``ControllerLog``; it plugs into ``ncsm.sim.simulate``
  as its ``observer``, ``on_frame`` and controller factory, so the run itself is unchanged.

Frames (REP 103/105): ``world`` (W), ``base_footprint`` (K), ``arm_pivot``, ``arm_link`` (L), ``tip``,
``camera_{name}_optical_frame`` (z forward, x right, y down), ``target`` (axes n, t1, t2).
"""

from __future__ import annotations

import json
import math
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from scipy.spatial.transform import Rotation

from ncsm import __version__
from ncsm.bag.messages import ESTIMATE, FEATURES, TRACE_ERROR, TYPESTORE, Layout, T, header, to_ns
from ncsm.belief import Belief
from ncsm.control.interface import Command, Controller
from ncsm.csm import project
from ncsm.errors import OutputError, echo_name
from ncsm.kinematics import body_rates
from ncsm.scenario import Scenario
from ncsm.sensors.camera import CameraModel
from ncsm.sensors.vision import Imager, VisualSample
from ncsm.sim import ControllerInput, SimResult

JOINTS = ("wheel_left_joint", "wheel_right_joint", "arm_joint")
WORLD, BASE, PIVOT, ARM, TIP, TARGET = "world", "base_footprint", "arm_pivot", "arm_link", "tip", "target"
RUN_INFO = "/ncsm/run_info"  # std_msgs/String, JSON: ncsm_version, seed, scenario (what replay rebuilds the belief from)
RESULT = "/ncsm/result"  # std_msgs/String, JSON: the result record


def optical_frame(camera: str) -> str:
    return f"camera_{camera}_optical_frame"


def camera_topic(camera: str, leaf: str) -> str:
    return f"/camera_{camera}/{leaf}"


def ground_truth(topic: str) -> str:
    return f"/ground_truth{topic}"


_LATCHED = Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, QosTime(0, 0),
               QosTime(0, 0), QosLiveliness.AUTOMATIC, QosTime(0, 0), False)
LATCHED_SUFFIXES = ("/tf_static", "/camera_info", RUN_INFO, RESULT)  # topics a late subscriber must still get


class BagFile:
    """A rosbag2 directory being written (MCAP storage, zstd-compressed chunks). Connections are added on a
    topic's first message; ``close`` writes the index and metadata.yaml (a killed writer leaves neither:
    ``ncsm replay`` reads such a bag up to its last complete chunk)."""

    def __init__(self, path: Path, custom_data: dict[str, str], option: str = "--bag") -> None:
        check_bag_path(path, option)
        if path.is_dir():  # checked empty: rosbags creates the directory itself
            path.rmdir()
        self._writer = Writer(path, version=Writer.VERSION_LATEST, storage_plugin=StoragePlugin.MCAP)
        self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        for key, value in custom_data.items():
            self._writer.set_custom_data(key, value)
        try:
            self._writer.open()
        except (WriterError, OSError) as e:
            raise OutputError(f"{option} {echo_name(path)}: cannot write there ({e})") from None
        self._connections: dict[str, object] = {}
        self.path = path

    def write(self, topic: str, ns: int, msg: object) -> None:
        """Serialise ``msg`` (a ``messages.T`` instance) onto ``topic`` with log time ``ns``."""
        self.write_raw(topic, msg.__msgtype__, ns, TYPESTORE.serialize_cdr(msg, msg.__msgtype__))

    def write_raw(self, topic: str, msgtype: str, ns: int, data: bytes | memoryview) -> None:
        """A serialised ``msgtype`` message onto ``topic`` with log time ``ns``."""
        conn = self._connections.get(topic)
        if conn is None:
            qos = [_LATCHED] if topic.endswith(LATCHED_SUFFIXES) else []
            conn = self._connections[topic] = self._writer.add_connection(topic, msgtype, typestore=TYPESTORE,
                                                                          offered_qos_profiles=qos)
        self._writer.write(conn, ns, data)

    def close(self) -> None:
        self._writer.close()


def check_bag_path(path: Path, option: str = "--bag") -> None:
    """Refuse a bag directory (``option``) that exists and is not empty, or whose parent cannot be written
    (OutputError naming ``option``)."""
    shown = f"{option} {echo_name(path)}"
    if path.is_dir():
        if any(path.iterdir()):
            raise OutputError(f"{shown}: exists and is not empty (a bag is written into a new directory)")
    elif path.exists() or path.is_symlink():
        raise OutputError(f"{shown}: exists and is not a directory")
    parent = path.absolute().parent
    if not parent.is_dir():
        raise OutputError(f"{shown}: its parent directory does not exist")
    probe = parent / f".{path.name}.ncsm-probe"
    try:
        probe.mkdir()
        probe.rmdir()
    except OSError as e:
        raise OutputError(f"{shown}: cannot write there ({e.strerror})") from None


def _joint_state(ns: int, position: list[float] | np.ndarray, velocity: list[float] | None = None):
    return T["sensor_msgs/msg/JointState"](
        header=header(ns, BASE), name=list(JOINTS), position=np.asarray(position, dtype=float),
        velocity=np.asarray(velocity if velocity is not None else [], dtype=float), effort=np.empty(0))


def _twist(ns: int, v: float, omega: float):
    vec = T["geometry_msgs/msg/Vector3"]
    return T["geometry_msgs/msg/TwistStamped"](header=header(ns, BASE), twist=T["geometry_msgs/msg/Twist"](
        linear=vec(x=v, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=omega)))


def _quaternion(R: np.ndarray) -> np.ndarray:
    """(w, x, y, z) of a rotation matrix. scipy's, already imported by ncsm: the first call of
    ``ncsm.csm.quaternion_from_rotation`` loads its kernel, 0.7 s of every ``ncsm run --bag``."""
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def _transform(ns: int, parent: str, child: str, p: np.ndarray, q_wxyz: np.ndarray):
    tr = T["geometry_msgs/msg/Transform"](
        translation=T["geometry_msgs/msg/Vector3"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
        rotation=T["geometry_msgs/msg/Quaternion"](x=float(q_wxyz[1]), y=float(q_wxyz[2]), z=float(q_wxyz[3]),
                                                   w=float(q_wxyz[0])))
    return T["geometry_msgs/msg/TransformStamped"](header=header(ns, parent), child_frame_id=child, transform=tr)


def _camera_info(ns: int, name: str, cam: CameraModel):
    f, (cx, cy) = float(cam.focal_px), (float(x) for x in cam.principal_px)
    k1, k2 = (float(x) for x in cam.distortion)
    return T["sensor_msgs/msg/CameraInfo"](
        header=header(ns, optical_frame(name)), height=int(cam.resolution[1]), width=int(cam.resolution[0]),
        distortion_model="plumb_bob", d=np.array([k1, k2, 0.0, 0.0, 0.0]),
        k=np.array([f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0]), r=np.eye(3).ravel(),
        p=np.array([f, 0.0, cx, 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0]), binning_x=0, binning_y=0,
        roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))


def write_camera_infos(bag: BagFile, names: tuple[str, ...], cameras: tuple[CameraModel, ...], truth: bool) -> None:
    """Each camera's intrinsics at t = 0: the nominal ones on /camera_{name}/camera_info, the true ones under
    /ground_truth/."""
    for name, cam in zip(names, cameras, strict=True):
        topic = camera_topic(name, "camera_info")
        bag.write(ground_truth(topic) if truth else topic, 0, _camera_info(0, name, cam))


class ControllerLog:
    """Writes each controller call: /joint_states (the encoders it was given), /camera_{name}/features (the
    samples delivered to it), /joint_commands and /cmd_vel (its Command), /phase on a change, and, for a
    controller with ``estimates()`` or ``diagnostics()``, each new C per camera (/camera_{name}/csm_estimate) and each new
    camera-space error (/csm/trace_error). ``record`` returns the new estimates and errors (for printing)."""

    def __init__(self, bag: BagFile, belief: Belief, controller: Controller) -> None:
        self._bag = bag
        self._belief = belief
        self._controller = controller
        self._names = names = belief.camera_names
        self._principal = np.stack([c.principal_px for c in belief.cameras])  # (J, 2): camera space is relative to it
        M = len(belief.arm.cues_L)
        self._phase: str | None = None
        self._C: np.ndarray | None = None
        self._n_log = 0
        self._n = 0  # samples held below
        self._P = np.empty((256, M, 3))  # per sample: nominal cue positions in K, m
        self._x = np.empty((256, len(names), M, 2))  # per sample: cue images relative to the principal point, px
        self._js = Layout(lambda ns, q: _joint_state(ns, q), 3)
        self._jc = Layout(lambda ns, c: _joint_state(ns, [math.nan, math.nan, c[0]], c[1:]), 4)
        self._twist = Layout(lambda ns, v: _twist(ns, *v), 2)
        self._features = [Layout(lambda ns, v, name=name: T[FEATURES](
            header=header(ns, optical_frame(name)), cues_uv=np.array(v[:2 * M]), target_uv=np.array(v[2 * M:2 * M + 2]),
            joint_state=_joint_state(ns, v[2 * M + 2:])), 2 * M + 5) for name in names]
        self.calls = 0

    def record(self, call: ControllerInput, cmd: Command) -> tuple[list[tuple[str, np.ndarray, float]],
                                                                      list[tuple[float, float, np.ndarray]]]:
        """Write one call; returns its new estimates [(camera, C (6,), rms_px)] and errors [(t, error_px, δ (J,))]."""
        t, enc, samples = call
        ns = to_ns(t)
        bag = self._bag
        self.calls += 1
        for s in samples:
            self._write_sample(ns, s)
        bag.write_raw("/joint_states", self._js.msgtype, ns, self._js.pack(ns, [*enc.wheel_angles.tolist(), enc.theta3]))
        wl, wr = cmd.wheel_rates
        bag.write_raw("/joint_commands", self._jc.msgtype, ns,
                      self._jc.pack(ns, (cmd.theta3_ref, wl, wr, cmd.theta3_rate_ref)))
        v, omega = body_rates(np.array(cmd.wheel_rates), self._belief.wheel_radius, self._belief.track)
        bag.write_raw("/cmd_vel", self._twist.msgtype, ns, self._twist.pack(ns, (float(v), float(omega))))
        if cmd.phase != self._phase:
            self._phase = cmd.phase
            bag.write("/phase", ns, T["std_msgs/msg/String"](data=cmd.phase))
        if not samples:  # the controller learns, so estimates and errors change, only from samples
            return [], []
        # ``estimates`` (O(1)) where the controller has it, else the full ``diagnostics`` (rebuilt each call).
        source = getattr(self._controller, "estimates", None) or getattr(self._controller, "diagnostics", None)
        d = source() if source is not None else {}
        return self._estimates(ns, d.get("C")), self._errors(d.get("log"))

    def _write_sample(self, ns: int, s: VisualSample) -> None:
        taken = to_ns(s.t_taken)
        enc = s.encoders
        q = [*enc.wheel_angles.tolist(), enc.theta3]
        for j, name in enumerate(self._names):
            layout = self._features[j]
            self._bag.write_raw(camera_topic(name, "features"), layout.msgtype, ns,
                                layout.pack(taken, [*s.cues_uv[j].ravel().tolist(), *s.target_uv[j].tolist(), *q]))
        n = self._n
        if n == len(self._P):  # grow by doubling
            self._P = np.concatenate([self._P, np.empty_like(self._P)])
            self._x = np.concatenate([self._x, np.empty_like(self._x)])
        self._P[n] = self._belief.arm.cues(enc.theta3)
        self._x[n] = s.cues_uv - self._principal[:, None, :]
        self._n = n + 1

    def _estimates(self, ns: int, C: np.ndarray | None) -> list[tuple[str, np.ndarray, float]]:
        if C is None or (self._C is not None and np.array_equal(C, self._C)):
            return []
        self._C = C
        n = self._n
        P = self._P[:n].reshape(-1, 3)
        out = []
        for j, name in enumerate(self._names):
            r = self._x[:n, j].reshape(-1, 2) - project(C[j], P)
            r = r[np.isfinite(r[:, 0]) & np.isfinite(r[:, 1])]
            rms = float(np.sqrt(np.mean(np.sum(r * r, axis=1)))) if len(r) else math.nan
            self._bag.write(camera_topic(name, "csm_estimate"), ns, T[ESTIMATE](
                header=header(ns, optical_frame(name)), c=np.array(C[j], dtype=float), rms_px=rms, samples=n))
            out.append((name, C[j], rms))
        return out

    def _errors(self, log: dict | None) -> list[tuple[float, float, np.ndarray]]:
        if not log or len(log["t"]) == self._n_log:
            return []
        out = []
        for i in range(self._n_log, len(log["t"])):
            t, err, delta = float(log["t"][i]), float(log["error_px"][i]), np.asarray(log["delta"][i], dtype=float)
            ns = to_ns(t)
            self._bag.write("/csm/trace_error", ns, T[TRACE_ERROR](header=header(ns, BASE), error_px=err,
                                                                   cameras=list(self._names), delta_px=delta))
            out.append((t, err, delta))
        self._n_log = len(log["t"])
        return out


def run_info(scenario: Scenario) -> dict:
    """What a bag says about the run that made it (its metadata and /ncsm/run_info)."""
    return {"ncsm_version": __version__, "seed": int(scenario.run.seed), "scenario": scenario.to_dict()}


class RunBag:
    """A simulated run written as it goes (see the module docstring). Use ``controller_factory``, ``observe``
    and ``on_frame`` as ``simulate``'s arguments, then ``finish`` with the result (or ``close`` on failure).

    ``image_every``: in rendered mode, write every k-th frame of each camera as PNG (0: none)."""

    def __init__(self, path: Path, scenario: Scenario, image_every: int) -> None:
        info = run_info(scenario)
        self._bag = BagFile(path, {"ncsm_version": __version__, "seed": str(scenario.run.seed),
                                   "scenario": json.dumps(info["scenario"])})
        self._scenario = scenario
        self._image_every = image_every
        self._frames = 0
        self._ticks = 0
        self._log: ControllerLog | None = None
        bag = self._bag
        bag.write(RUN_INFO, 0, T["std_msgs/msg/String"](data=json.dumps(info)))
        arm = scenario.arm
        statics = [_transform(0, BASE, PIVOT, np.array(arm.pivot), np.array([1.0, 0.0, 0.0, 0.0])),
                   _transform(0, WORLD, TARGET, scenario.target.B, _quaternion(scenario.target.frame.T))]
        true_cams = tuple(CameraModel.from_config(c) for c in scenario.cameras)
        names = tuple(c.name for c in scenario.cameras)
        for name, cam in zip(names, true_cams, strict=True):
            statics.append(_transform(0, BASE, optical_frame(name), cam.p_KO, _quaternion(cam.R_KC)))
        bag.write("/tf_static", 0, T["tf2_msgs/msg/TFMessage"](transforms=statics))
        write_camera_infos(bag, names, true_cams, truth=True)
        self._tip = np.array([arm.length, 0.0, 0.0])
        self._pivot = np.array(arm.pivot, dtype=float)
        self._tf = Layout(self._tf_message, 6)

    def controller_factory(self, make: Callable[[Belief], Controller]) -> Callable[[Belief], Controller]:
        """``make`` wrapped so that the belief's nominal intrinsics are written and its calls can be logged."""

        def factory(belief: Belief) -> Controller:
            controller = make(belief)
            self._log = ControllerLog(self._bag, belief, controller)
            write_camera_infos(self._bag, belief.camera_names, belief.cameras, truth=False)
            return controller

        return factory

    def observe(self, call: ControllerInput, cmd: Command, ticks: dict[str, np.ndarray]) -> None:
        """``simulate``'s observer: the ticks recorded since the last call, then this call."""
        self._write_ticks(ticks)
        assert self._log is not None
        self._log.record(call, cmd)

    def _write_ticks(self, ticks: dict[str, np.ndarray]) -> None:
        tf, write = self._tf, self._bag.write_raw
        for t, pose, theta3 in zip(ticks["t"].tolist(), ticks["pose"].tolist(), ticks["theta3"].tolist(), strict=True):
            ns = to_ns(t)
            half_phi, half_th = 0.5 * pose[2], 0.5 * theta3
            write("/tf", tf.msgtype, ns, tf.pack(ns, (pose[0], pose[1], math.sin(half_phi), math.cos(half_phi),
                                                     -math.sin(half_th), math.cos(half_th))))
        self._ticks += len(ticks["t"])

    def _tf_message(self, ns: int, v: Sequence[float]):
        """/tf at a tick from (x, y, q_z, q_w) of the cart in W and (q_y, q_w) of the arm link in K."""
        return T["tf2_msgs/msg/TFMessage"](transforms=[
            _transform(ns, WORLD, BASE, np.array([v[0], v[1], 0.0]), np.array([v[3], 0.0, 0.0, v[2]])),
            # R_KL is the rotation about y_K by −θ3 (ncsm.kinematics.link_rotation): q = (cos θ3/2, 0, −sin θ3/2, 0)
            _transform(ns, BASE, ARM, self._pivot, np.array([v[5], 0.0, v[4], 0.0])),
            _transform(ns, ARM, TIP, self._tip, np.array([1.0, 0.0, 0.0, 0.0])),
        ])

    def on_frame(self, t: float, imager: Imager) -> None:
        """``simulate``'s on_frame: every ``image_every``-th rendered frame as /camera_{name}/image_raw/compressed."""
        frames = getattr(imager, "last_frames", ())
        if not frames or not self._image_every:
            return
        self._frames += 1
        if (self._frames - 1) % self._image_every:
            return
        import cv2  # rendered mode has OpenCV

        ns = to_ns(t)
        for cam, frame in zip(self._scenario.cameras, frames, strict=True):
            ok, png = cv2.imencode(".png", frame.image)
            assert ok
            self._bag.write(camera_topic(cam.name, "image_raw/compressed"), ns, T["sensor_msgs/msg/CompressedImage"](
                header=header(ns, optical_frame(cam.name)), format="png", data=png.ravel()))

    def finish(self, result: SimResult, record: dict) -> None:
        """The ticks after the last call, the result record on /ncsm/result; then close."""
        cols = {"t": result.t[self._ticks:], "pose": result.pose[self._ticks:], "theta3": result.theta3[self._ticks:]}
        if not self._ticks and not len(cols["t"]):  # a run that never ticked (infeasible): the robot where it stood
            final = result.final
            cols = {"t": np.array([result.time_s]), "pose": final.pose[None], "theta3": np.array([final.theta3])}
        self._write_ticks(cols)
        self._bag.write(RESULT, to_ns(result.time_s), T["std_msgs/msg/String"](data=json.dumps(record)))
        self.close()

    def close(self) -> None:
        self._bag.close()

    @property
    def calls(self) -> int:
        """Controller calls logged."""
        return self._log.calls if self._log is not None else 0


def run_with_bag(scenario: Scenario, path: Path, image_every: int,
                 on_frame: Callable[[float, Imager], None] | None = None) -> tuple[SimResult, dict]:
    """``simulate(scenario)`` (with ``make_controller``) written to a bag at ``path``; returns the result and its
    record. ``on_frame`` is called too (after the bag's)."""
    from ncsm.control import make_controller
    from ncsm.record import result_record
    from ncsm.sim import simulate

    bag = RunBag(path, scenario, image_every)

    def frame(t: float, imager: Imager) -> None:
        bag.on_frame(t, imager)
        if on_frame is not None:
            on_frame(t, imager)

    try:
        result = simulate(scenario, controller_factory=bag.controller_factory(make_controller), on_frame=frame,
                          observer=bag.observe)
    except BaseException:
        bag.close()  # a run stopped midway keeps a valid bag of what it did
        if not bag.calls:  # refused before it ran (a scenario the simulation rejects): leave nothing behind
            shutil.rmtree(path)
        raise
    record = result_record(result)
    bag.finish(result, record)
    return result, record


