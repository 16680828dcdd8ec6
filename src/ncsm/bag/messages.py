"""The bag's message types: the standard ROS 2 (Jazzy) ones it uses plus ncsm's own, registered from ``.msg`` text.

``TYPESTORE`` serialises and deserialises every type the bag uses (CDR, as ROS 2 does); the definitions
travel inside the bag (MCAP schemas), so any ROS 2 tool can decode them without ncsm. The standard types'
text is that of ROS 2 Jazzy (a test checks that their hashes equal rosbags' Jazzy store): registering
these 14 instead of loading rosbags' whole Jazzy store (162 types) saves half a second per ``ncsm run --bag``.
Times: a ROS ``Time`` is (sec, nanosec); ``stamp``/``seconds`` convert from and to seconds.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

FEATURES = "ncsm_msgs/msg/CameraFeatures"
ESTIMATE = "ncsm_msgs/msg/CameraModelEstimate"
TRACE_ERROR = "ncsm_msgs/msg/TraceError"

# The standard types the bag uses, as ROS 2 Jazzy defines them (comments dropped).
STANDARD_TEXT = {
    "builtin_interfaces/msg/Time": "int32 sec\nuint32 nanosec\n",
    "std_msgs/msg/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "std_msgs/msg/String": "string data\n",
    "geometry_msgs/msg/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/msg/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/msg/Transform": "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
    "geometry_msgs/msg/TransformStamped": "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n",
    "geometry_msgs/msg/Twist": "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n",
    "geometry_msgs/msg/TwistStamped": "std_msgs/Header header\ngeometry_msgs/Twist twist\n",
    "tf2_msgs/msg/TFMessage": "geometry_msgs/TransformStamped[] transforms\n",
    "sensor_msgs/msg/JointState": "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
                                  "float64[] effort\n",
    "sensor_msgs/msg/RegionOfInterest": "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
    "sensor_msgs/msg/CameraInfo": "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n"
                                  "float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\n"
                                  "uint32 binning_y\nsensor_msgs/RegionOfInterest roi\n",
    "sensor_msgs/msg/CompressedImage": "std_msgs/Header header\nstring format\nuint8[] data\n",
}

# The .msg text of each custom type, as documented in docs/bag.md.
MSG_TEXT = {
    FEATURES: """\
# The image points detected in one camera frame (ncsm; docs/bag.md).
# header.stamp: when the frame was taken; the message's log time in the bag: when its processing
# finished (delivery to the controller), so the latency shows. header.frame_id: the camera's optical frame.
std_msgs/Header header
# (u, v) = (column, row) in px, origin at the top-left pixel corner; NaN where not detected.
float64[] cues_uv    # the arm's visual cues in order: u0, v0, u1, v1, ...
float64[2] target_uv # the target B
# The encoders read at the instant the frame was taken (the joint state paired with the image):
# wheel_left_joint, wheel_right_joint, arm_joint positions in rad.
sensor_msgs/JointState joint_state
""",
    ESTIMATE: """\
# One camera's camera-space kinematics model C after a fit (ncsm; docs/csm.md, docs/bag.md).
# header.stamp: the controller call that fitted it; header.frame_id: the camera's optical frame.
std_msgs/Header header
float64[6] c         # C1..C6 of h*(P, C): cart-frame points (m) to px relative to the nominal principal point
float64 rms_px       # RMS over all samples so far of |cue image - h*(nominal cue position, C)|, px (unweighted)
uint32 samples       # visual samples delivered before the fit
""",
    TRACE_ERROR: """\
# The base strategy's camera-space error at one look (ncsm; docs/maneuver.md, docs/bag.md).
std_msgs/Header header
float64 error_px     # the strategy's error (what it drives to zero), px
string[] cameras     # camera names, in the order of delta_px
float64[] delta_px   # per camera: the signed distance of B's image from the tip's trace (Fig. 2), px
""",
}


def _typestore():
    store = get_typestore(Stores.EMPTY)
    types = {}
    for name, text in (STANDARD_TEXT | MSG_TEXT).items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


TYPESTORE = _typestore()
T = TYPESTORE.types  # message classes by type name


def stamp(ns: int):
    """A ``builtin_interfaces/msg/Time`` of ``ns`` nanoseconds."""
    return T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def header(ns: int, frame_id: str):
    """A ``std_msgs/msg/Header`` stamped ``ns`` nanoseconds in ``frame_id``."""
    return T["std_msgs/msg/Header"](stamp=stamp(ns), frame_id=frame_id)


def stamp_ns(time) -> int:
    """Nanoseconds of a ``builtin_interfaces/msg/Time``."""
    return int(time.sec) * 1_000_000_000 + int(time.nanosec)


def to_ns(t_s: float) -> int:
    """Simulated time (s) as bag time (ns): the run starts at 0."""
    return round(t_s * 1e9)


def _sentinel(k: int) -> float:
    """A finite float64 whose 8 bytes are unlikely anywhere else in a message (a large number, k in its mantissa)."""
    return struct.unpack("<d", struct.pack("<Q", 0x7E5A5A5A5A5A0000 + k))[0]


_SENTINEL_NS = 0x5A5A5A01 * 1_000_000_000 + 0x1A5A5A5A  # sec and nanosec with unlikely bytes


class Layout:
    """A message's CDR bytes with its numbers at fixed places, for the topics written at every tick or call.

    ``build(ns, values)`` makes the message (a ``T`` instance) for a stamp and a sequence of floats; when its
    strings and array lengths never change (frame ids, joint names), the serialised form differs only in those
    numbers. The template is serialised once by rosbags with marker values, the markers' offsets are found,
    and ``pack`` writes new numbers into a copy: the same bytes as ``serialize_cdr`` (a test checks), ~10×
    faster.
    """

    def __init__(self, build: Callable[[int, Sequence[float]], object], n_values: int) -> None:
        marks = [_sentinel(k) for k in range(n_values)]
        msg = build(_SENTINEL_NS, marks)
        self.msgtype: str = msg.__msgtype__
        self._template = bytes(TYPESTORE.serialize_cdr(msg, self.msgtype))
        stamp_bytes = struct.pack("<iI", *divmod(_SENTINEL_NS, 1_000_000_000))
        self._stamps = _all_offsets(self._template, stamp_bytes)
        self._values = []
        for k, m in enumerate(marks):
            found = _all_offsets(self._template, struct.pack("<d", m))
            if len(found) != 1:
                raise ValueError(f"{self.msgtype}: value {k} found {len(found)} times in the template")
            self._values.append(found[0])
        self._pack_value = struct.Struct("<d").pack_into
        self._pack_stamp = struct.Struct("<iI").pack_into

    def pack(self, ns: int, values: Sequence[float]) -> bytes:
        """The serialised message stamped ``ns`` with ``values`` (as many as the layout has)."""
        buf = bytearray(self._template)
        sec, nsec = divmod(ns, 1_000_000_000)
        for at in self._stamps:
            self._pack_stamp(buf, at, sec, nsec)
        pack = self._pack_value
        for at, v in zip(self._values, values, strict=True):
            pack(buf, at, v)
        return bytes(buf)


def _all_offsets(data: bytes, part: bytes) -> list[int]:
    out, at = [], data.find(part)
    while at >= 0:
        out.append(at)
        at = data.find(part, at + 1)
    return out
