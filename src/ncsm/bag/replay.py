"""``ncsm replay``: the estimator and controller on a logged run, offline (docs/bag.md).

Inputs read from the bag: ``/joint_states`` (one controller call per message, with those encoder readings),
``/camera_{name}/features`` (the visual samples; a sample is delivered at the first call at or after its
log time) and each camera's nominal ``/camera_{name}/camera_info``, plus the belief's other parts from the
scenario: the one in the bag's ``/ncsm/run_info`` (bags of ``ncsm run``) or ``--scenario`` (a real robot's
nominal model). The controller is built from that belief (``make_belief``, the scenario's seed), never
from the bag's truth topics, and called exactly as the logged calls were, so a bag of ``ncsm run``
reproduces the run's commands bit for bit.

Times: a bag of ``ncsm run`` puts every event on the simulation's grid (step·dt); replay maps its stamps
back onto that grid so that the controller sees the same floats. Other bags' stamps are taken as they are.
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.errors import ReaderError

from ncsm.bag.messages import FEATURES, TYPESTORE, stamp_ns
from ncsm.bag.scan import ScannedMessage, scan
from ncsm.bag.writer import (
    JOINTS,
    RUN_INFO,
    BagFile,
    ControllerLog,
    camera_topic,
    check_bag_path,
    run_info,
    write_camera_infos,
)
from ncsm.belief import Belief, make_belief
from ncsm.control import make_controller
from ncsm.control.interface import Command
from ncsm.errors import EstimationError, NcsmError, echo_name
from ncsm.scenario import Scenario, scenario_from_dict
from ncsm.sensors.vision import Encoders, VisualSample, sees
from ncsm.sim import seed_streams

JOINT_STATE = "sensor_msgs/msg/JointState"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
STRING = "std_msgs/msg/String"


class BagError(NcsmError, ValueError):
    """A bag cannot be replayed: not a rosbag2, a topic missing, a message of the wrong type or unreadable."""


@dataclass(frozen=True)
class Replay:
    """What a replay did: the calls made, their commands, and whether the bag was read to its end."""

    calls: int
    samples: int
    commands: tuple[Command, ...]
    complete: bool  # False: the bag was cut short and was replayed up to where it ends
    t_end: float  # s, the last call's time
    status: str | None  # the controller's verdict, if it gave one
    logged_equal: int | None  # commands equal to the bag's /joint_commands, of those it has (None: it has none)


def read_bag(path: Path, topics: set[str]) -> tuple[list[ScannedMessage], bool]:
    """The messages on ``topics`` of the rosbag2 directory ``path`` in log-time order, and whether the bag was
    intact. A complete bag is read with rosbags (MCAP or SQLite storage); an MCAP bag without its index or
    metadata.yaml (its writer stopped) is scanned as far as it is intact. Raises BagError."""
    shown = echo_name(path)
    if not path.is_dir():
        raise BagError(f"{shown}: not a rosbag2 directory ({'no such directory' if not path.exists() else 'a file'})")
    mcaps = sorted(path.glob("*.mcap"))
    if (path / "metadata.yaml").is_file():
        try:
            with Reader(path) as reader:
                conns = [c for c in reader.connections if c.topic in topics]
                if not conns:  # (rosbags reads every connection when given none)
                    return [], True
                msgs = [ScannedMessage(c.topic, c.msgtype, ns, bytes(raw)) for c, ns, raw in reader.messages(conns)]
            return msgs, True
        except ReaderError as e:
            if len(mcaps) != 1:
                raise BagError(f"{shown}: not a readable rosbag2 ({e})") from None
    elif len(mcaps) != 1:
        raise BagError(f"{shown}: not a rosbag2 directory (no metadata.yaml and no single .mcap file)")
    try:
        found = scan(mcaps[0], topics)
    except (ValueError, OSError) as e:
        raise BagError(f"{shown}: not a rosbag2 ({echo_name(mcaps[0].name)}: {e})") from None
    msgs = sorted(found.messages, key=lambda m: m.log_ns)  # stable: file order within a time
    return msgs, found.complete


def _decode(m: ScannedMessage, expected: str, bag: str):
    if m.msgtype != expected:
        raise BagError(f"{bag}: topic {m.topic} has type {m.msgtype}, replay needs {expected}")
    try:
        return TYPESTORE.deserialize_cdr(m.data, m.msgtype)
    except (ValueError, IndexError, KeyError, struct.error, UnicodeDecodeError) as e:
        raise BagError(f"{bag}: a {m.topic} message at {m.log_ns} ns cannot be decoded as {expected} ({e})") from None


def _positions(js, topic: str, bag: str) -> np.ndarray | None:
    """The JOINTS' positions (3,) of a JointState, None if it has no positions; BagError if one is missing."""
    if len(js.position) == 0:
        return None
    index = {name: i for i, name in enumerate(js.name)}
    missing = [j for j in JOINTS if j not in index]
    if missing or len(js.position) != len(js.name):
        raise BagError(f"{bag}: {topic} lacks the position of {', '.join(missing) or 'some joint'}")
    return np.array([js.position[index[j]] for j in JOINTS], dtype=float)


class _Clock:
    """Bag nanoseconds to the controller's seconds: onto the simulation grid (step·dt) for a bag of ncsm run."""

    def __init__(self, dt: float | None) -> None:
        self._dt = dt
        self._dt_ns = None if dt is None else round(dt * 1e9)

    def t(self, ns: int) -> float:
        if self._dt is None:
            return ns * 1e-9
        return round(ns / self._dt_ns) * self._dt

    def later(self, t: float, ns_from: int, ns_to: int) -> float:
        """t plus the time from ns_from to ns_to, as the simulation adds a latency (t + steps·dt)."""
        if self._dt is None:
            return t + (ns_to - ns_from) * 1e-9
        return t + round((ns_to - ns_from) / self._dt_ns) * self._dt


def _belief(scenario: Scenario, infos: dict[str, object]) -> Belief:
    """The scenario's belief with each camera's intrinsics as its nominal camera_info says (what the robot
    believed; for a bag of ncsm run, the same numbers)."""
    rng_model, _ = seed_streams(scenario.run.seed)
    belief = make_belief(scenario, rng_model)
    cams = []
    for name, cam in zip(belief.camera_names, belief.cameras, strict=True):
        info = infos[name]
        k = np.asarray(info.k, dtype=float)
        if k[0] != k[4]:
            raise BagError(f"{camera_topic(name, 'camera_info')}: fx = {k[0]} and fy = {k[4]} differ; ncsm's pinhole has "
                           f"one focal length")
        cams.append(replace(cam, focal_px=float(k[0]), principal_px=np.array([k[2], k[5]]),
                            resolution=(int(info.width), int(info.height))))
    return replace(belief, cameras=tuple(cams))


def replay(path: Path, out: Path, scenario: Scenario | None = None,
           say: Callable[[str], None] = print) -> Replay:
    """Replay the bag at ``path``, write the controller's outputs as a bag at ``out`` and ``say`` what it does.

    ``scenario``: the nominal model to build the belief from; by default the bag's own (/ncsm/run_info).
    Raises BagError (or ScenarioError) on input that cannot be replayed, before the controller runs."""
    bag = echo_name(path)
    check_bag_path(out, "--out")
    info_msgs, _ = read_bag(path, {RUN_INFO})
    info = None
    if info_msgs:
        try:
            info = json.loads(_decode(info_msgs[0], STRING, bag).data)
            logged = scenario_from_dict(info["scenario"])
        except (ValueError, KeyError, TypeError) as e:
            raise BagError(f"{bag}: {RUN_INFO} is not an ncsm run description ({e})") from None
        scenario = scenario or logged
    if scenario is None:
        raise BagError(f"{bag}: no {RUN_INFO} (not written by ncsm run): give the robot's nominal model with --scenario")
    names = tuple(c.name for c in scenario.cameras)
    feature_topics = {camera_topic(n, "features"): n for n in names}
    info_topics = {camera_topic(n, "camera_info"): n for n in names}
    needed = {"/joint_states", *feature_topics, *info_topics}
    msgs, complete = read_bag(path, needed | {"/joint_commands"})
    present = {m.topic for m in msgs}
    for topic in sorted(needed - present, key=lambda s: (s != "/joint_states", s)):
        raise BagError(f"{bag}: no messages on {topic} (replay needs /joint_states, and /camera_{{name}}/features and "
                       f"/camera_{{name}}/camera_info for the cameras {', '.join(names)})")

    clock = _Clock(scenario.run.dt if info is not None else None)
    infos: dict[str, object] = {}
    calls: list[tuple[int, float, Encoders]] = []  # (log ns, t, encoders)
    js_times: list[float] = []
    js_positions: list[np.ndarray] = []
    frames: dict[int, dict[str, tuple[int, object]]] = {}  # taken ns → camera → (log ns, features)
    logged_cmds: list[tuple[float, ...]] = []
    for m in msgs:
        if m.topic == "/joint_states":
            js = _decode(m, JOINT_STATE, bag)
            q = _positions(js, m.topic, bag)
            if q is None:
                raise BagError(f"{bag}: a /joint_states message at {m.log_ns} ns has no positions")
            t = clock.t(stamp_ns(js.header.stamp))
            calls.append((m.log_ns, t, Encoders(t=t, wheel_angles=q[:2], theta3=float(q[2]))))
            js_times.append(t)
            js_positions.append(q)
        elif m.topic in feature_topics:
            f = _decode(m, FEATURES, bag)
            frames.setdefault(stamp_ns(f.header.stamp), {})[feature_topics[m.topic]] = (m.log_ns, f)
        elif m.topic in info_topics:
            infos.setdefault(info_topics[m.topic], _decode(m, CAMERA_INFO, bag))
        elif m.topic == "/joint_commands":
            jc = _decode(m, JOINT_STATE, bag)
            logged_cmds.append((*jc.velocity[:2], jc.position[2], jc.velocity[2]) if len(jc.velocity) == 3 else ())
    belief = _belief(scenario, infos)
    samples = _samples(frames, names, len(scenario.arm.cues), clock, np.array(js_times), js_positions, bag)

    controller = make_controller(belief)
    out_bag = BagFile(out, {"replay_of": str(path), "scenario": json.dumps(run_info(scenario)["scenario"])}, "--out")
    write_camera_infos(out_bag, names, belief.cameras, truth=False)
    log = ControllerLog(out_bag, belief, controller)
    commands: list[Command] = []
    status = None
    i = 0
    say(f"replaying {bag}: {len(calls)} controller calls, {len(samples)} visual samples")
    try:
        for ns, t, enc in calls:
            delivered = []
            while i < len(samples) and samples[i][0] <= ns:
                delivered.append(samples[i][1])
                i += 1
            try:
                cmd = controller.update(t, enc, delivered)
            except EstimationError as e:
                status = "aborted"
                say(f"t = {t:9.3f} s  estimation failed: {e}")
                break
            estimates, errors = log.record((t, enc, delivered), cmd)
            if not commands or commands[-1].phase != cmd.phase:
                say(f"t = {t:9.3f} s  phase {cmd.phase}")
            for name, C, rms in estimates:
                say(f"t = {t:9.3f} s  C[{name}] = [{', '.join(f'{c:+.6g}' for c in C)}]  rms {rms:.3f} px")
            for te, err, delta in errors:
                say(f"t = {te:9.3f} s  error {err:.3f} px  delta [{', '.join(f'{d:+.3f}' for d in delta)}] px")
            commands.append(cmd)
            if cmd.status is not None:
                status = cmd.status
                say(f"t = {t:9.3f} s  controller says: {cmd.status}")
                break
    finally:
        out_bag.close()
    equal = _count_equal(commands, logged_cmds) if logged_cmds else None
    t_end = commands[-1].t if commands else math.nan
    if not complete:
        say(f"{bag}: cut short (no index: its writer was stopped); replayed up to t = {t_end:.3f} s, where it ends")
    say(f"{len(commands)} commands" + ("" if equal is None else f", {equal} equal to the bag's /joint_commands")
        + f"; wrote {echo_name(out)}")
    return Replay(calls=len(commands), samples=i, commands=tuple(commands), complete=complete, t_end=t_end,
                  status=status, logged_equal=equal)


def _samples(frames: dict[int, dict[str, tuple[int, object]]], names: tuple[str, ...], n_cues: int, clock: _Clock,
             js_t: np.ndarray, js_q: list[np.ndarray], bag: str) -> list[tuple[int, VisualSample]]:
    """The visual samples (delivery log ns, sample) in delivery order: the features of all cameras with one
    capture stamp form a sample (NaN for a camera without features then)."""
    out = []
    for taken_ns, per_cam in frames.items():
        delivered_ns = max(ns for ns, _ in per_cam.values())
        # The images as the simulation's imagers lay them out: views of one (J, M + 1, 2) array, cues then B (the
        # compiled kernels then see the array types they were compiled for).
        uv = np.full((len(names), n_cues + 1, 2), np.nan)
        cues, target = uv[:, :n_cues], uv[:, n_cues]
        q = None
        for j, name in enumerate(names):
            if name not in per_cam:
                continue
            f = per_cam[name][1]
            if len(f.cues_uv) != 2 * n_cues:
                raise BagError(f"{bag}: {camera_topic(name, 'features')} has {len(f.cues_uv) // 2} cues, the scenario's "
                               f"arm has {n_cues}")
            cues[j] = np.reshape(f.cues_uv, (n_cues, 2))
            target[j] = f.target_uv
            q = _positions(f.joint_state, camera_topic(name, "features"), bag) if q is None else q
        t_taken = clock.t(taken_ns)
        if q is None:  # the features carry no encoder readings: the joint states interpolated at the capture
            if not len(js_t):
                raise BagError(f"{bag}: features without joint_state and no /joint_states to pair them with")
            q = np.array([np.interp(t_taken, js_t, [p[k] for p in js_q]) for k in range(3)])
        enc = Encoders(t=t_taken, wheel_angles=q[:2], theta3=float(q[2]))
        sample = VisualSample(t_taken=t_taken, t_delivered=clock.later(t_taken, taken_ns, delivered_ns), cues_uv=cues,
                              target_uv=target, encoders=enc, sees_target=sees(target))
        out.append((delivered_ns, sample))
    out.sort(key=lambda s: (s[0], s[1].t_taken))
    return out


def _count_equal(commands: list[Command], logged: list[tuple[float, ...]]) -> int:
    """How many replayed commands equal (exactly) the logged one of the same call."""
    return sum(1 for cmd, lg in zip(commands, logged, strict=False)
               if lg == (*cmd.wheel_rates, cmd.theta3_ref, cmd.theta3_rate_ref))


