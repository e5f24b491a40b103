"""``python -m benchmarks detect``: the detect stage's speed, memory and hit rate on real 1088x1920 video.

Each view of Pose2Sim's multi-person demo (``../shared/data/real``; without
it, the one view shipped in ``tests/data/real``) is detected twice in a
process of its own, so that its peak resident memory is its own: with
``--person auto`` (MediaPipe's own choice) and with ``--person X,Y`` on the
man on the treadmill (the person of interest of the real benchmark). The
speed is frames per second of the detection loop (decoding included, the
model's loading not), wall clock on this machine, with the load average
beside it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from .output import Output
from .registry import Settings

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared" / "data" / "real" / "pose2sim_demo_multiperson" / "videos"
SHIPPED = ROOT / "tests" / "data" / "real" / "pose2sim_cam02.mp4"
#: a pixel on the man on the treadmill in frame 0 of each view (read off the frames)
MAN = {"cam01": "440,600", "cam02": "572,660", "cam03": "624,760", "cam04": "336,840"}

_CHILD = """
import json, resource, sys, time, logging
from pathlib import Path
logging.disable(logging.WARNING)
from artraj.pipeline.detect import detect
t = time.perf_counter()
kp, record = detect(Path(sys.argv[1]), person=sys.argv[2])
record["wall_s"] = time.perf_counter() - t
record["peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps(record))
"""


def views() -> dict[str, Path]:
    if SHARED.is_dir():
        return {p.stem: p for p in sorted(SHARED.glob("cam*.mp4"))}
    return {"cam02": SHIPPED}


def measure(video: Path, person: str, work: Path) -> dict:
    run = work / f"{video.stem}_{person.replace(',', '_')}"
    run.mkdir(parents=True, exist_ok=True)
    link = run / "video.mp4"
    if not link.exists():
        link.symlink_to(video.resolve())
    env = {**os.environ, "GLOG_minloglevel": "2", "TF_CPP_MIN_LOG_LEVEL": "2"}
    out = subprocess.run([sys.executable, "-c", _CHILD, str(run), person], capture_output=True, text=True,
                         cwd=ROOT, env=env, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def compute(settings: Settings, out: Output) -> dict:
    """One record per view and ``--person`` choice (``settings.seed`` is unused: nothing is random)."""
    import tempfile

    chosen = views()
    if settings.quick:
        chosen = dict(list(chosen.items())[:1])
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, video in chosen.items():
            for person in ("auto", MAN.get(name, "auto")):
                r = measure(video, person, Path(tmp))
                rows.append({"view": name, "person": person, "load": os.getloadavg()[0]} | r)
                if person == "auto" and MAN.get(name, "auto") == "auto":
                    break
    return {"quick": settings.quick, "source": str(SHARED) if SHARED.is_dir() else str(SHIPPED), "rows": rows}


def render(data: dict, command: str, out: Output | None = None) -> str:
    lines = [f"Detect stage (`artraj detect`, MediaPipe Pose full, CPU; `{command}`) on {data['source']}: frames/s "
             "of the detection loop (decoding included, the model's loading not), wall clock; the stage's seconds "
             "with the model's loading; peak resident memory of its process.", "",
             "| view | --person | frames with the person | frames/s | stage s | load avg | swaps repaired | jump frames "
             "| peak MB |", "|---|---|---|---|---|---|---|---|---|"]
    for r in data["rows"]:
        lines.append(f"| {r['view']} | {r['person']} | {r['frames_with_person']}/{r['frames']} | "
                     f"{r['frames'] / r['seconds']:.1f} | {r['wall_s']:.1f} | {r['load']:.1f} | {r['swaps_repaired']} | "
                     f"{r['jump_frames'] or '-'} | {r['peak_mb']:.0f} |")
    return "\n".join(lines)
