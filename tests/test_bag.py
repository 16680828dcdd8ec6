"""Runs as ROS 2 bags and ``ncsm replay`` (docs/bag.md): read back with an independent reader (mcap +
mcap-ros2-support), the run unchanged by writing it, the replay reproducing the run's commands exactly,
bags cut short, and bad input."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from ncsm.bag.messages import TYPESTORE, T, header
from ncsm.bag.replay import replay
from ncsm.bag.writer import BagFile, RunBag, run_info
from ncsm.cli import main
from ncsm.control import make_controller
from ncsm.record import result_record
from ncsm.scenario import Scenario, scenario_from_dict
from ncsm.sim import simulate

CMD_FIELDS = ("t", "wheel_rates", "theta3_ref", "theta3_rate_ref", "status", "phase", "hold_until")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """The default scenario written as a bag, with the commands of every controller call."""
    sc = Scenario()
    path = tmp_path_factory.mktemp("bag") / "run"
    bag = RunBag(path, sc, image_every=1)
    commands = []

    def observe(call, cmd, ticks):
        commands.append(cmd)
        bag.observe(call, cmd, ticks)

    result = simulate(sc, controller_factory=bag.controller_factory(make_controller), on_frame=bag.on_frame,
                      observer=observe)
    record = result_record(result)
    bag.finish(result, record)
    return {"scenario": sc, "path": path, "result": result, "record": record, "commands": commands}


def _mcap(path: Path) -> Path:
    (f,) = path.glob("*.mcap")
    return f


def _decoded(path: Path) -> dict[str, list]:
    """Every message of the bag decoded by mcap-ros2-support (not rosbags): topic → [(log ns, message)]."""
    out: dict[str, list] = {}
    with _mcap(path).open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


def test_the_bag_does_not_change_the_run(run):
    assert result_record(simulate(run["scenario"])) == run["record"]


def test_an_independent_reader_decodes_every_message_and_counts_match_the_run(run):
    msgs = _decoded(run["path"])
    result, commands = run["result"], run["commands"]
    cams = [c.name for c in run["scenario"].cameras]
    per_camera = [f"/camera_{c}/{leaf}" for c in cams for leaf in ("camera_info", "features", "csm_estimate")]
    assert set(msgs) == {"/ncsm/run_info", "/ncsm/result", "/tf_static", "/tf", "/joint_states", "/joint_commands",
                         "/cmd_vel", "/phase", "/csm/trace_error", *per_camera,
                         *(f"/ground_truth/camera_{c}/camera_info" for c in cams)}
    assert len(msgs["/tf"]) == len(result.t)  # every control tick
    assert len(msgs["/joint_states"]) == len(msgs["/joint_commands"]) == len(msgs["/cmd_vel"]) == len(commands)
    for c in cams:
        assert len(msgs[f"/camera_{c}/features"]) == len(result.samples)
        assert len(msgs[f"/camera_{c}/camera_info"]) == len(msgs[f"/ground_truth/camera_{c}/camera_info"]) == 1
    assert [m.data for _, m in msgs["/phase"]] == [p for _, p in result.phases]
    # The last ground-truth pose is the record's final state.
    _, last = msgs["/tf"][-1]
    base = next(tr for tr in last.transforms if tr.child_frame_id == "base_footprint")
    q = base.transform.rotation
    pose = run["record"]["final_state"]["pose"]
    assert (base.transform.translation.x, base.transform.translation.y) == (pose[0], pose[1])
    assert math.atan2(q.z, q.w) * 2 == pytest.approx(pose[2], abs=1e-12)
    # ... and the tip through the chain world → base_footprint → arm_link → tip is the record's true tip.
    from scipy.spatial.transform import Rotation

    p_W = np.zeros(3)
    for tr in reversed(last.transforms):  # tip in arm_link, then in base_footprint, then in world
        t, r = tr.transform.translation, tr.transform.rotation
        p_W = Rotation.from_quat([r.x, r.y, r.z, r.w]).apply(p_W) + np.array([t.x, t.y, t.z])
    np.testing.assert_allclose(p_W, run["record"]["final_state"]["tip"], atol=1e-12)
    # Features: stamped at capture, logged at delivery (the latency shows), exactly the samples' numbers.
    latency_ns = round(run["scenario"].vision.latency_s * 1e9)
    for (log_ns, f), s in zip(msgs["/camera_left/features"], result.samples, strict=True):
        assert log_ns - (f.header.stamp.sec * 10**9 + f.header.stamp.nanosec) == latency_ns
        np.testing.assert_array_equal(np.reshape(f.cues_uv, (-1, 2)), s.cues_uv[0])
        assert list(f.joint_state.position) == [*s.encoders.wheel_angles, s.encoders.theta3]
    # Nominal intrinsics on camera_info, the true ones under /ground_truth (the belief's focal is 5 % off).
    nominal = msgs["/camera_left/camera_info"][0][1].k[0]
    true = msgs["/ground_truth/camera_left/camera_info"][0][1].k[0]
    assert true == run["scenario"].cameras[0].focal_px
    assert nominal == run["result"].belief.cameras[0].focal_px != true
    # /tf_static: the true mounts (the optical axis is the camera's z) and the target's axes (x = n).
    statics = {tr.child_frame_id: tr.transform for tr in msgs["/tf_static"][0][1].transforms}
    for cam in run["scenario"].cameras:
        tr = statics[f"camera_{cam.name}_optical_frame"]
        q = tr.rotation
        R = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
        np.testing.assert_allclose(R, cam.R_KC, atol=1e-12)
        assert (tr.translation.x, tr.translation.y, tr.translation.z) == tuple(cam.position)
    q = statics["target"].rotation
    np.testing.assert_allclose(Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()[:, 0],
                               run["scenario"].target.frame[0], atol=1e-12)
    info = json.loads(msgs["/ncsm/run_info"][0][1].data)
    assert scenario_from_dict(info["scenario"]) == run["scenario"]
    assert json.loads(msgs["/ncsm/result"][0][1].data)["final_state"] == run["record"]["final_state"]


def test_the_metadata_names_the_scenario_seed_and_version(run):
    from ruamel.yaml import YAML

    custom = YAML(typ="safe").load(run["path"] / "metadata.yaml")["rosbag2_bagfile_information"]["custom_data"]
    assert custom["seed"] == "0" and custom["ncsm_version"] == run["record"]["ncsm_version"]
    assert scenario_from_dict(json.loads(custom["scenario"])) == run["scenario"]


def _fields(cmd) -> tuple:
    return tuple(getattr(cmd, f) for f in CMD_FIELDS)


def test_replay_reproduces_the_runs_commands_exactly(run, tmp_path):
    lines: list[str] = []
    rep = replay(run["path"], tmp_path / "out", say=lines.append)
    assert rep.complete and rep.status == run["result"].status == "engaged"
    assert [_fields(c) for c in rep.commands] == [_fields(c) for c in run["commands"]]
    assert rep.logged_equal == len(run["commands"])
    assert rep.samples == len(run["result"].samples)
    assert any("C[left]" in line for line in lines) and any("delta" in line for line in lines)
    replayed = _decoded(tmp_path / "out")  # the replay's own bag: the same commands
    original = _decoded(run["path"])
    assert [list(m.velocity) for _, m in replayed["/joint_commands"]] == \
        [list(m.velocity) for _, m in original["/joint_commands"]]


def test_a_bag_cut_short_replays_up_to_where_it_ends(run, tmp_path):
    cut = tmp_path / "cut"
    shutil.copytree(run["path"], cut)
    (cut / "metadata.yaml").unlink()  # as a killed writer leaves it: no metadata, no index, a record cut
    mcap = _mcap(cut)
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    lines: list[str] = []
    rep = replay(cut, tmp_path / "out", say=lines.append)
    n = len(rep.commands)
    assert not rep.complete and 0 < n < len(run["commands"])
    assert [_fields(c) for c in rep.commands] == [_fields(c) for c in run["commands"][:n]]
    assert any("cut short" in line for line in lines)


def _one_error_line(capsys, argv: list[str], *parts: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ncsm: error:"), err
    for p in parts:
        assert p in err[0], err[0]


def test_bad_bag_directories_are_refused_before_the_run(tmp_path, capsys):
    scenario = tmp_path / "s.toml"
    scenario.write_text("")
    full = tmp_path / "full"
    full.mkdir()
    (full / "x").write_text("")
    _one_error_line(capsys, ["run", str(scenario), "--bag", str(full)], "--bag", "not empty")
    a_file = tmp_path / "file"
    a_file.write_text("")
    _one_error_line(capsys, ["run", str(scenario), "--bag", str(a_file)], "--bag", "not a directory")
    _one_error_line(capsys, ["run", str(scenario), "--bag", str(a_file / "bag")], "--bag", "parent")
    _one_error_line(capsys, ["demo", "--out", str(tmp_path / "d"), "--bag", str(full)], "--bag", "not empty")


def _bag(path: Path, messages: list[tuple[str, object]]) -> Path:
    bag = BagFile(path, {})
    for topic, msg in messages:
        bag.write(topic, 0, msg)
    bag.close()
    return path


def test_replay_refuses_what_it_cannot_replay(run, tmp_path, capsys):
    _one_error_line(capsys, ["replay", str(tmp_path / "nothing")], "not a rosbag2", "no such directory")
    (tmp_path / "empty").mkdir()
    _one_error_line(capsys, ["replay", str(tmp_path / "empty")], "not a rosbag2")
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "junk.mcap").write_bytes(b"not an mcap file")
    _one_error_line(capsys, ["replay", str(tmp_path / "junk")], "not a rosbag2")
    info = T["std_msgs/msg/String"](data=json.dumps(run_info(run["scenario"])))
    js = T["sensor_msgs/msg/JointState"](header=header(0, "base_footprint"), name=["a"], position=np.zeros(1),
                                         velocity=np.zeros(0), effort=np.zeros(0))
    lacking = _bag(tmp_path / "lacking", [("/ncsm/run_info", info), ("/joint_states", js)])
    _one_error_line(capsys, ["replay", str(lacking)], "/camera_left/camera_info")
    wrong = _bag(tmp_path / "wrong", [("/ncsm/run_info", info), ("/joint_states", info),
                                      *((t, info) for c in ("left", "right")
                                        for t in (f"/camera_{c}/features", f"/camera_{c}/camera_info"))])
    _one_error_line(capsys, ["replay", str(wrong)], "/joint_states", "std_msgs/msg/String")
    foreign = _bag(tmp_path / "foreign", [("/joint_states", js)])
    _one_error_line(capsys, ["replay", str(foreign)], "--scenario")
    _one_error_line(capsys, ["replay", str(run["path"]), "--out", str(run["path"])], "--out", "not empty")


class _Frame:
    def __init__(self, image: np.ndarray) -> None:
        self.image = image


class _Imager:
    def __init__(self) -> None:
        self.last_frames = ()


def test_rendered_frames_go_in_as_png_every_kth(tmp_path):
    import cv2

    sc = Scenario()
    bag = RunBag(tmp_path / "b", sc, image_every=2)
    imager = _Imager()
    rng = np.random.default_rng(0)
    images = []
    for k in range(5):
        imager.last_frames = tuple(_Frame(rng.integers(0, 255, (48, 64), dtype=np.uint8)) for _ in sc.cameras)
        images.append(imager.last_frames)
        bag.on_frame(k / 30, imager)
    bag.close()
    msgs = _decoded(tmp_path / "b")["/camera_right/image_raw/compressed"]
    assert len(msgs) == 3  # frames 0, 2, 4
    for (_, m), frames in zip(msgs, images[::2], strict=True):
        assert m.format == "png" and m.header.frame_id == "camera_right_optical_frame"
        np.testing.assert_array_equal(cv2.imdecode(np.frombuffer(bytes(m.data), np.uint8), cv2.IMREAD_UNCHANGED),
                                      frames[1].image)


def test_fast_layouts_write_the_bytes_rosbags_would():
    from rosbags.typesys import Stores, get_typestore

    from ncsm.bag.messages import STANDARD_TEXT, Layout

    jazzy = get_typestore(Stores.ROS2_JAZZY)
    for name in STANDARD_TEXT:  # our 14 standard definitions are Jazzy's
        assert TYPESTORE.hash_rihs01(name) == jazzy.hash_rihs01(name)

    def build(ns, v):
        return T["sensor_msgs/msg/JointState"](header=header(ns, "base_footprint"), name=["a", "bc"],
                                               position=np.array(v[:2]), velocity=np.array([math.nan, v[2]]),
                                               effort=np.zeros(0))

    layout = Layout(build, 3)
    rng = np.random.default_rng(1)
    for _ in range(20):
        ns = int(rng.integers(0, 10**12))
        v = rng.normal(size=3).tolist()
        msg = build(ns, v)
        assert layout.pack(ns, v) == bytes(TYPESTORE.serialize_cdr(msg, msg.__msgtype__))


def test_a_robots_bag_replays_with_its_nominal_model(run, tmp_path):
    """A bag as a robot would log it: no /ncsm/run_info (so stamps are taken as they are, off the simulation
    grid), features without the encoder readings (interpolated from /joint_states at the capture stamp)."""
    from ncsm.bag.replay import read_bag

    topics = {"/joint_states", *(f"/camera_{c}/{leaf}" for c in ("left", "right") for leaf in ("features", "camera_info"))}
    msgs, _ = read_bag(run["path"], topics)
    robot = BagFile(tmp_path / "robot", {})
    for m in msgs:
        if m.topic.endswith("/features"):
            f = TYPESTORE.deserialize_cdr(m.data, m.msgtype)
            empty = T["sensor_msgs/msg/JointState"](header=f.joint_state.header, name=[], position=np.zeros(0),
                                                    velocity=np.zeros(0), effort=np.zeros(0))
            f = T[m.msgtype](header=f.header, cues_uv=f.cues_uv, target_uv=f.target_uv, joint_state=empty)
            robot.write(m.topic, m.log_ns, f)
        else:
            robot.write_raw(m.topic, m.msgtype, m.log_ns, m.data)
    robot.close()
    rep = replay(tmp_path / "robot", tmp_path / "out", scenario=run["scenario"], say=lambda line: None)
    assert rep.complete and rep.logged_equal is None  # the robot logged no commands
    assert rep.status == "engaged"
    assert rep.t_end == pytest.approx(run["commands"][-1].t, abs=2.0)


def test_a_run_refused_by_the_simulation_leaves_no_bag(tmp_path, monkeypatch):
    import ncsm.control
    from ncsm.bag.writer import run_with_bag
    from ncsm.errors import ScenarioError

    def refuse(belief):
        raise ScenarioError("control.base: not available")

    monkeypatch.setattr(ncsm.control, "make_controller", refuse)
    with pytest.raises(ScenarioError):
        run_with_bag(Scenario(), tmp_path / "bag", 10)
    assert not (tmp_path / "bag").exists()
