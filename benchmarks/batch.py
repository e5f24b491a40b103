"""``python -m benchmarks batch``: the figures of ``artraj batch`` (issue 25) on this machine.

1. N copies of a shipped sample run one after the other with ``artraj run``
   and the options a batch task gets (``--set cameras.threads=1``, the one
   CPU a task declares): the single-run times, and each stage's cost per frame;
   1b. the same runs, ``cores`` at a time, as plain child processes (no Ray): the floor this
   machine sets to any parallel run of them;
2. the same N inputs with ``artraj batch`` on local Ray, into fresh RUNS:
   its wall time against (sum of single-run times / cores), goal <= 1.15, and against 1b;
3. ``artraj batch`` again with everything up to date, goal <= 15 s;
4. N inputs of which one fails in its camera stage (intrinsics of another
   aspect ratio), into fresh RUNS: the others done, exit 1, the failure named.

Every command is a child process, timed by wall clock, as a user runs it.
The machine is shared: the load average is printed with each figure.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SAMPLES = Path(__file__).resolve().parent.parent / "data_samples"


def _cli(*argv: str) -> tuple[int, float, float, str]:
    """(exit code, wall s, CPU s of the process and what it waited for, stdout) of ``python -m artraj``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "artraj", *argv], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return proc.returncode, wall, cpu, proc.stdout + proc.stderr


def _load() -> str:
    return f"load {os.getloadavg()[0]:.1f}"


_SPIN = "import time; t = time.process_time()\nwhile time.process_time() - t < 1.0: pass"


def _cores_free(cores: int) -> float:
    """How many cores this machine gives us now: ``cores`` one-CPU-second spins at once against one alone.

    The machine is shared; a figure well below ``cores`` means others' jobs
    took the cores and a parallel time cannot reach its goal.
    """
    def spins(k: int) -> float:
        t0 = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-c", _SPIN]) for _ in range(k)]
        for p in procs:
            p.wait()
        return time.perf_counter() - t0

    return cores * spins(1) / spins(cores)


def _wait_free(cores: int, wanted: float, minutes: float = 20) -> None:
    """Print the cores free now; with ``wanted`` > 0, first wait (polling) until that many are free."""
    deadline = time.monotonic() + 60 * minutes
    while True:
        free = _cores_free(cores)
        if free >= wanted or time.monotonic() > deadline:
            print(f"cores free now: {free:.2f} of {cores} ({_load()})", flush=True)
            return
        time.sleep(15)


def _inputs(folder: Path, sample: Path, n: int, broken: int | None = None) -> Path:
    """N copies of the sample in ``folder``; copy ``broken`` gets intrinsics of another aspect ratio."""
    for i in range(n):
        dst = folder / f"clip{i}"
        shutil.copytree(sample, dst, ignore=shutil.ignore_patterns("truth", "README.md"))
        if i == broken:
            doc = json.loads((dst / "intrinsics.json").read_text())
            doc["intrinsics"]["width"] += 40  # the cameras stage refuses it (exit 2), after prepare and frames
            (dst / "intrinsics.json").write_text(json.dumps(doc))
    return folder


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sample", default="walk_tripod", help="shipped sample in data_samples/ (default walk_tripod)")
    ap.add_argument("--inputs", type=int, default=4, help="number of inputs (default 4)")
    ap.add_argument("--keep", type=Path, help="work in this folder and keep it (default: a temporary one)")
    ap.add_argument("--wait-free", type=float, default=0.0, metavar="CORES",
                    help="before the timed runs, wait (up to 20 min) until this many cores are free")
    args = ap.parse_args(argv)
    sample = SAMPLES / args.sample
    work = args.keep or Path(tempfile.mkdtemp(prefix="bench_batch_"))
    work.mkdir(parents=True, exist_ok=True)
    cores = os.cpu_count() or 1
    n = args.inputs
    print(f"bench_batch: {n} x {args.sample}, {cores} cores, work in {work}", flush=True)
    try:
        return _bench(sample, work, n, cores, args.wait_free)
    finally:
        if args.keep is None:
            shutil.rmtree(work, ignore_errors=True)


def _bench(sample: Path, work: Path, n: int, cores: int, wait_free: float) -> int:
    inputs = _inputs(work / "inputs", sample, n)
    ok = True

    _wait_free(cores, wait_free)
    # 1. single runs, one after the other, with the options a batch task gets (the camera stage on the one
    # CPU a task declares): the ideal batch time is then their sum over the cores
    singles, singles_cpu = [], []
    for i in range(n):
        code, wall, cpu, out = _cli("run", str(inputs / f"clip{i}"), "--out", str(work / "single" / f"clip{i}"),
                                    "--set", "cameras.threads=1")
        singles.append(wall)
        singles_cpu.append(cpu)
        print(f"single run clip{i}: exit {code}, {wall:.1f} s wall, {cpu:.1f} s CPU ({_load()})", flush=True)
        ok &= code == 0
    share = sum(singles) / min(cores, n)
    _stage_costs(work / "single", n)

    # 1b. the machine's own floor, without Ray: the same runs, `cores` at a time, as plain processes. Two
    # processes on two cores of a shared virtual machine do not each run as fast as one alone; no
    # scheduler can beat this, so the batch's own overhead is its time against this one
    _wait_free(cores, wait_free)
    floor = _plain_parallel(inputs, work / "plain", n, cores)
    print(f"the same {n} runs, {min(cores, n)} at a time as plain processes (no Ray): {floor:.1f} s wall, "
          f"ratio {floor / share:.3f} to sum of singles / {min(cores, n)} ({_load()})", flush=True)

    # 2. the batch on local Ray, fresh RUNS
    _wait_free(cores, wait_free)
    code, wall, _, out = _cli("batch", str(inputs), "--out", str(work / "runs"))
    meta = json.loads((work / "runs" / "batch.json").read_text())
    ray_s = meta.get("ray_start_s")
    ratio = wall / share
    print(f"batch of {n}: exit {code}, {wall:.1f} s wall (Ray start {ray_s} s, stop {meta.get('ray_stop_s')} s) against sum of singles / "
          f"{min(cores, n)} = {sum(singles):.1f} / {min(cores, n)} = {share:.1f} s: ratio {ratio:.3f} "
          f"(goal <= 1.15) ({_load()})", flush=True)
    cpu = sum(r["cpu_s"] or 0 for r in meta["runs"])
    print(f"  against the plain processes' {floor:.1f} s: {wall / floor:.3f}; the batch's fixed cost (its own "
          f"start, Ray start and stop) {wall - floor:.1f} s", flush=True)
    print(f"  the batch's runs: {cpu:.1f} s CPU (the single runs: {sum(singles_cpu):.1f} s), on average "
          f"{cpu / wall:.2f} cores busy over the batch's wall time", flush=True)
    ok &= code == 0 and ratio <= 1.15

    # 3. again, everything up to date
    code, wall, _, out = _cli("batch", str(inputs), "--out", str(work / "runs"))
    statuses = [r["status"] for r in json.loads((work / "runs" / "batch.json").read_text())["runs"]]
    print(f"second batch call: exit {code}, {wall:.1f} s (goal <= 15 s), statuses {statuses} ({_load()})",
          flush=True)
    ok &= code == 0 and wall <= 15 and statuses == ["up to date"] * n

    # 4. one input failing, fresh RUNS
    failing = _inputs(work / "inputs_failing", sample, n, broken=n - 1)
    code, wall, _, out = _cli("batch", str(failing), "--out", str(work / "runs_failing"))
    runs = json.loads((work / "runs_failing" / "batch.json").read_text())["runs"]
    done = sum(r["status"] == "done" for r in runs)
    bad = [r for r in runs if r["status"] not in ("done", "up to date")]
    print(f"one input failing: exit {code} (goal 1), {done} of {n - 1} others done, {wall:.1f} s ({_load()}); "
          f"the failure: " + "; ".join(f"{r['name']}: {r['status']}: {r['error']}" for r in bad), flush=True)
    ok &= code == 1 and done == n - 1 and [r["name"] for r in bad] == [f"clip{n - 1}"]
    print("bench_batch: " + ("all goals met" if ok else "a goal was MISSED"), flush=True)
    return 0 if ok else 1


def _plain_parallel(inputs: Path, out: Path, n: int, cores: int) -> float:
    """Wall seconds to run the n inputs ``cores`` at a time as child processes (a queue, no Ray)."""
    argv = [[sys.executable, "-m", "artraj", "run", str(inputs / f"clip{i}"), "--out", str(out / f"clip{i}"),
             "--set", "cameras.threads=1"] for i in range(n)]
    t0 = time.perf_counter()
    running: list[subprocess.Popen] = []
    while argv or running:
        while argv and len(running) < cores:
            running.append(subprocess.Popen(argv.pop(0), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        time.sleep(0.05)
        running = [p for p in running if p.poll() is None]
    return time.perf_counter() - t0


def _stage_costs(single_dir: Path, n: int) -> None:
    """Each stage's wall ms per frame over the single runs (median), from their timings.json."""
    import statistics

    per_stage: dict[str, list[float]] = {}
    for i in range(n):
        run = single_dir / f"clip{i}"
        frames = len(json.loads((run / "keypoints2d.json").read_text())["frames"])
        for stage, t in json.loads((run / "timings.json").read_text())["stages"].items():
            per_stage.setdefault(stage, []).append(1000 * t["seconds"] / frames)
    total = sum(statistics.median(v) for v in per_stage.values())
    print("stage cost per frame (median of the single runs, wall ms): "
          + ", ".join(f"{s} {statistics.median(v):.1f}" for s, v in per_stage.items())
          + f"; total {total:.0f} ms per frame", flush=True)


if __name__ == "__main__":
    sys.exit(main())
