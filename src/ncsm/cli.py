"""Command line: ``ncsm demo``, ``ncsm run`` and ``ncsm replay`` (DESIGN.md §3). Parse, load, call, print.

Exit status: 0 for a completed run whatever its outcome, 2 for bad input (one
line naming the field and the problem), 1 for an internal error (the traceback,
then a line saying so), 128 + N when stopped by signal N (SIGINT, SIGTERM).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import tempfile
import threading
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from types import FrameType
from typing import Any

from ncsm import __version__, jit
from ncsm.errors import NcsmError, OutputError, ScenarioError, echo, echo_name, one_line
from ncsm.experiments.commands import register as register_experiments
from ncsm.record import result_record, write_record
from ncsm.scenario import SEED_MAX, Scenario, load_scenario
from ncsm.sim import SimResult, simulate


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line and exit 2, like every other bad input
        print(f"ncsm: error: {one_line(message)}", file=sys.stderr)
        raise SystemExit(2)


class Stopped(KeyboardInterrupt):
    """SIGTERM, raised where SIGINT raises KeyboardInterrupt, so that both stop a command the same way."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _shown(x: float | None, fmt: str) -> str:
    """A record's number as the summary prints it; null (a non-finite value in the record) as is."""
    return "null" if x is None else format(x, fmt)


def _summary(rec: dict, result: SimResult) -> str:
    e, pose, th = rec["error_mm"], rec["final_state"]["pose"], rec["final_state"]["theta3"]
    lines = [
        f"status: {rec['status']}   time: {rec['time_s']:.2f} s   samples: {rec['samples_used']}   seed: {rec['seed']}",
        f"final pose (true): x={_shown(pose[0], '.3f')} m  y={_shown(pose[1], '.3f')} m  "
        f"phi={_shown(pose[2], '.3f')} rad   theta3={_shown(th, '.4f')} rad",
        f"tip - target (true, mm): normal {_shown(e['normal'], '+.3f')}  tangent_h {_shown(e['tangent_h'], '+.3f')}  "
        f"tangent_v {_shown(e['tangent_v'], '+.3f')}  |e| {_shown(e['norm'], '.3f')}",
    ]
    if rec.get("non_finite"):
        lines.append(f"non-finite values, recorded as null: {', '.join(rec['non_finite'])}")
    if result.scenario.control.base == "open-loop":
        lines.insert(0, "NOTE: base strategy 'open-loop' drives a scripted path and does not aim at the target.")
    return "\n".join(lines)


def check_writable_directory(path: Path) -> None:
    """Make ``path`` (an ``--out``) a directory this process can write files into, or raise OutputError."""
    shown = echo_name(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except FileExistsError:
        raise OutputError(f"--out {shown}: exists and is not a directory") from None
    except OSError as e:
        raise OutputError(f"--out {shown}: cannot write there ({e.strerror})") from None


def _note_compile() -> None:
    """Tell a person at a terminal why the first run of a version of ncsm is slow (its kernels compile;
    ``ncsm.jit``). Not when stderr is a file or a pipe: there the contract is one line for an error."""
    if sys.stderr.isatty() and not jit.cache_dir().exists():
        print("ncsm: the first run of this version compiles its kernels (cached on disk; a few minutes once)",
              file=sys.stderr, flush=True)


def _write_outputs(result: SimResult, rec: dict, out: Path, figures: bool) -> None:
    try:
        write_record(rec, out / "result.json")
        if figures:
            from ncsm import plots  # matplotlib only when figures are asked for

            plots.top_view(result, out / "top_view.png")
            plots.camera_space(result, out / "camera_space.png")
            plots.history(result, out / "history.png")
    except OSError as e:  # checked writable before the run; something changed there since
        name = echo_name(e.filename2 or e.filename or "there")
        raise OutputError(f"--out {echo_name(out)}: cannot write {name} ({e.strerror})") from None


def _save_frames(saved: dict[str, tuple], names: list[str], folder: Path) -> None:
    """Each kept frame with its detections drawn, whole and as a 3× zoom on the detected features."""
    import cv2
    import numpy as np

    from ncsm.vision import draw_detections

    folder.mkdir(parents=True, exist_ok=True)
    zoom = 3
    for label, frames in saved.items():
        for name, frame in zip(names, frames, strict=True):
            cv2.imwrite(str(folder / f"{name}_{label}.png"), draw_detections(frame.image, frame.detection))
            pts = np.vstack([frame.detection.cues_uv, frame.detection.target_uv[None]])
            pts = pts[np.all(np.isfinite(pts), axis=1)]
            if len(pts):
                H, W = frame.image.shape[:2]
                u0, v0 = np.maximum(pts.min(0) - 40, 0).astype(int)
                u1, v1 = np.minimum(pts.max(0) + 40, [W, H]).astype(int)
                big = draw_detections(frame.image, frame.detection, scale=zoom)
                cv2.imwrite(str(folder / f"{name}_{label}_zoom.png"), big[v0 * zoom : v1 * zoom, u0 * zoom : u1 * zoom])


FRAME_TIMES_S = (0.0, 4.0, 10.0)  # demo pictures: the start, the end of the sweep, the approach (and the last frame)


def _cmd_demo(args: argparse.Namespace) -> int:
    sc = Scenario()
    out = Path(args.out)
    check_writable_directory(out)
    if args.plant == "mujoco":
        sc = replace(sc, plant=replace(sc.plant, engine="mujoco"), vision=replace(sc.vision, mode="rendered"))
        print("ncsm demo: default scenario on the MuJoCo plant, its rendered frames through the OpenCV detector "
              "(about 2-3 minutes on 2 CPU cores)", flush=True)
    else:
        print("ncsm demo: default scenario", flush=True)
    if args.bag:
        from ncsm.bag.writer import check_bag_path

        check_bag_path(Path(args.bag))
    _note_compile()
    saved: dict[str, tuple] = {}

    def keep_frames(t: float, imager) -> None:
        frames = getattr(imager, "last_frames", ())
        if not frames:
            return
        for t_want in FRAME_TIMES_S:
            if t_want <= t < t_want + 0.034 and f"t{t_want:04.1f}" not in saved:
                saved[f"t{t_want:04.1f}"] = frames
        saved["last"] = frames

    result, rec = _simulate(sc, args, on_frame=keep_frames)
    _write_outputs(result, rec, out, figures=True)
    if saved:
        _save_frames(saved, [c.name for c in sc.cameras], out / "frames")
    print(_summary(rec, result))
    print(f"wrote {out}/result.json, top_view.png, camera_space.png, history.png" + (", frames/*.png" if saved else "")
          + (f" and the bag {args.bag}" if args.bag else ""))
    return 0


def _simulate(sc: Scenario, args: argparse.Namespace,
              on_frame: Callable[[float, Any], None] | None = None) -> tuple[SimResult, dict]:
    """The run and its record; also written as a bag when ``--bag`` asks (checked writable before)."""
    if not args.bag:
        result = simulate(sc) if on_frame is None else simulate(sc, on_frame=on_frame)
        return result, result_record(result)
    from ncsm.bag.writer import run_with_bag  # rosbags only when a bag is asked for

    return run_with_bag(sc, Path(args.bag), args.bag_image_every, on_frame=on_frame)


def _cmd_run(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario)
    if args.seed is not None:
        if not 0 <= args.seed <= SEED_MAX:
            raise ScenarioError(f"--seed: must be in [0, {SEED_MAX}], got {echo(args.seed)}")
        sc = replace(sc, run=replace(sc.run, seed=args.seed))
    if args.out:
        check_writable_directory(Path(args.out))
    if args.bag:
        from ncsm.bag.writer import check_bag_path

        check_bag_path(Path(args.bag))
    _note_compile()
    result, rec = _simulate(sc, args)
    if args.out:
        _write_outputs(result, rec, Path(args.out), figures=True)
    if args.json:
        sys.stdout.write(json.dumps(rec, indent=2, allow_nan=False) + "\n")
    else:
        print(_summary(rec, result))
        if args.out:
            print(f"wrote {args.out}/result.json and figures")
        if args.bag:
            print(f"wrote the bag {args.bag}")
    return 0


def _cmd_replay(args: argparse.Namespace) -> int:
    from ncsm.bag.replay import replay  # rosbags only when asked for

    sc = load_scenario(args.scenario) if args.scenario else None
    bag = Path(args.bag)
    out = Path(args.out) if args.out else bag.with_name(bag.name + "-replay")
    _note_compile()
    replay(bag, out, sc)
    return 0


IMAGE_EVERY = 10  # rendered frames kept in a bag by default: 3 Hz of the default 30 (all of them: ~0.9 GB a run)


def _add_bag_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bag", default=None, metavar="DIR",
                   help="also write the run as a ROS 2 bag (rosbag2, MCAP) into this new directory (docs/bag.md)")
    p.add_argument("--bag-image-every", type=_non_negative, default=IMAGE_EVERY, metavar="K",
                   help=f"rendered mode: put every K-th camera frame into the bag as PNG (1: all, ~0.55 MB a frame; "
                        f"0: none; default {IMAGE_EVERY})")


def _non_negative(text: str) -> int:
    try:
        k = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {echo(text)}") from None
    if k < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {k}")
    return k


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="ncsm", description="Nonholonomic camera-space manipulation")
    p.add_argument("--version", action="version", version=f"ncsm {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    d = sub.add_parser("demo", help="run the default scenario and draw its figures")
    d.add_argument("--out", default="ncsm-demo", help="output directory (default: ./ncsm-demo)")
    d.add_argument("--plant", choices=("builtin", "mujoco"), default="builtin",
                   help="mujoco: run on the MuJoCo plant with its rendered frames through the detector")
    _add_bag_options(d)
    d.set_defaults(func=_cmd_demo)
    r = sub.add_parser("run", help="run one maneuver from a scenario file")
    r.add_argument("scenario", help="scenario TOML file (the empty file is the default scenario)")
    r.add_argument("--seed", type=int, default=None, help="override [run] seed")
    r.add_argument("--json", action="store_true", help="print only the result record as JSON")
    r.add_argument("--out", default=None, help="directory for result.json and figures")
    _add_bag_options(r)
    r.set_defaults(func=_cmd_run)
    b = sub.add_parser("replay", help="run the estimator and controller on a logged bag (ours or a robot's)")
    b.add_argument("bag", help="rosbag2 directory (docs/bag.md lists the topics replay needs)")
    b.add_argument("--out", default=None, metavar="DIR", help="new directory for the replay's bag (default: BAG-replay)")
    b.add_argument("--scenario", default=None,
                   help="the nominal model (scenario TOML) to replay with; default: the one in the bag (/ncsm/run_info)")
    b.set_defaults(func=_cmd_replay)
    register_experiments(sub)
    return p


def _raise_stopped(signum: int, frame: FrameType | None) -> None:
    raise Stopped(signum)


@contextmanager
def _sigterm_stops() -> Iterator[None]:
    """SIGTERM raises ``Stopped`` in the main thread while the command runs (as SIGINT raises KeyboardInterrupt),
    so a sweep stopped either way shuts its workers down and keeps what it stored."""
    if threading.current_thread() is not threading.main_thread():  # only the main thread may set handlers
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_stopped)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        with _sigterm_stops():
            return args.func(args)
    except NcsmError as e:
        print(f"ncsm: error: {one_line(str(e))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        signum = e.signum if isinstance(e, Stopped) else signal.SIGINT
        print(f"ncsm: {'terminated' if signum == signal.SIGTERM else 'interrupted'}", file=sys.stderr)
        return 128 + signum
    except Exception as e:  # a bug: say so, after the traceback a bug report needs
        traceback.print_exc()
        print(f"ncsm: internal error (a bug in ncsm, not in your input; please report it with the traceback above): "
              f"{one_line(f'{type(e).__name__}: {e}', 300)}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
