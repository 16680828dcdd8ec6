"""Command line: ``ncsm demo`` and ``ncsm run`` (DESIGN.md §3). Parse, load, call, print.

Exit status: 0 for a completed run whatever its outcome, 2 for bad input (one
line naming the field and the problem), 1 for an internal error.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

from ncsm.errors import NcsmError, ScenarioError
from ncsm.experiments.commands import register as register_experiments
from ncsm.record import result_record, write_record
from ncsm.scenario import Scenario, load_scenario
from ncsm.sim import SimResult, simulate


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line and exit 2, like every other bad input
        print(f"ncsm: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _summary(rec: dict, result: SimResult) -> str:
    e = rec["error_mm"]
    lines = [
        f"status: {rec['status']}   time: {rec['time_s']:.2f} s   samples: {rec['samples_used']}   seed: {rec['seed']}",
        f"final pose (true): x={rec['final_state']['pose'][0]:.3f} m  y={rec['final_state']['pose'][1]:.3f} m  "
        f"phi={rec['final_state']['pose'][2]:.3f} rad   theta3={rec['final_state']['theta3']:.4f} rad",
        f"tip - target (true, mm): normal {e['normal']:+.3f}  tangent_h {e['tangent_h']:+.3f}  "
        f"tangent_v {e['tangent_v']:+.3f}  |e| {e['norm']:.3f}",
    ]
    if result.scenario.control.base == "open-loop":
        lines.insert(0, "NOTE: base strategy 'open-loop' drives a scripted path and does not aim at the target.")
    return "\n".join(lines)


def _write_outputs(result: SimResult, rec: dict, out: Path, figures: bool) -> None:
    out.mkdir(parents=True, exist_ok=True)
    write_record(rec, out / "result.json")
    if figures:
        from ncsm import plots  # matplotlib only when figures are asked for

        plots.top_view(result, out / "top_view.png")
        plots.camera_space(result, out / "camera_space.png")
        plots.history(result, out / "history.png")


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
    if args.plant == "mujoco":
        sc = replace(sc, plant=replace(sc.plant, engine="mujoco"), vision=replace(sc.vision, mode="rendered"))
        print("ncsm demo: default scenario on the MuJoCo plant, its rendered frames through the OpenCV detector "
              "(about 2-3 minutes on 2 CPU cores)", flush=True)
    else:
        print("ncsm demo: default scenario", flush=True)
    saved: dict[str, tuple] = {}

    def keep_frames(t: float, imager) -> None:
        frames = getattr(imager, "last_frames", ())
        if not frames:
            return
        for t_want in FRAME_TIMES_S:
            if t_want <= t < t_want + 0.034 and f"t{t_want:04.1f}" not in saved:
                saved[f"t{t_want:04.1f}"] = frames
        saved["last"] = frames

    result = simulate(sc, on_frame=keep_frames)
    rec = result_record(result)
    _write_outputs(result, rec, out, figures=True)
    if saved:
        _save_frames(saved, [c.name for c in sc.cameras], out / "frames")
    print(_summary(rec, result))
    print(f"wrote {out}/result.json, top_view.png, camera_space.png, history.png" + (", frames/*.png" if saved else ""))
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario)
    if args.seed is not None:
        if args.seed < 0:
            raise ScenarioError(f"--seed: must be >= 0, got {args.seed}")
        sc = replace(sc, run=replace(sc.run, seed=args.seed))
    result = simulate(sc)
    rec = result_record(result)
    if args.out:
        _write_outputs(result, rec, Path(args.out), figures=True)
    if args.json:
        json.dump(rec, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(_summary(rec, result))
        if args.out:
            print(f"wrote {args.out}/result.json and figures")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="ncsm", description="Nonholonomic camera-space manipulation")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    d = sub.add_parser("demo", help="run the default scenario and draw its figures")
    d.add_argument("--out", default="ncsm-demo", help="output directory (default: ./ncsm-demo)")
    d.add_argument("--plant", choices=("builtin", "mujoco"), default="builtin",
                   help="mujoco: run on the MuJoCo plant with its rendered frames through the detector")
    d.set_defaults(func=_cmd_demo)
    r = sub.add_parser("run", help="run one maneuver from a scenario file")
    r.add_argument("scenario", help="scenario TOML file (the empty file is the default scenario)")
    r.add_argument("--seed", type=int, default=None, help="override [run] seed")
    r.add_argument("--json", action="store_true", help="print only the result record as JSON")
    r.add_argument("--out", default=None, help="directory for result.json and figures")
    r.set_defaults(func=_cmd_run)
    register_experiments(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except NcsmError as e:
        print(f"ncsm: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ncsm: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
