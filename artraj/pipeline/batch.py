"""``artraj batch INPUTS --out RUNS``: ``artraj run`` on every input of a folder, as Ray tasks.

Every subfolder and every video file of INPUTS is one input; it gets the run
folder ``RUNS/<name>/``, the same as ``artraj run INPUT --out RUNS/<name>``
would make. Each input that is not up to date is one Ray task, which runs
``python -m artraj run ...`` as a child process (a crash or a leak in a
stage then ends with that process, not with the Ray worker) and writes its
output to ``RUNS/.batch/<name>.log``. Without ``--address`` Ray starts on this
machine and uses its cores; with one, the tasks go to that cluster, which
must see INPUTS and RUNS at the same paths (a shared file system).

Resumable: an input whose run folder is up to date by its own stamps
(:func:`artraj.pipeline.runner.pending_stages`) is skipped before Ray is started.
Honest: a failing input is recorded and the others go on; ``RUNS/batch.json``
and ``RUNS/index.html`` record every input's status, time, key numbers and
error after each one finishes; the exit status is 1 when any input failed.
See docs/batch.md.
"""

from __future__ import annotations

import argparse
import html
import json
import logging
import os
import re
import resource
import signal
import socket
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from .errors import InputError
from .options import add_configuration_arguments

HELP = "run the whole pipeline on every input of a folder, as Ray tasks (local, or a cluster by --address)"
log = logging.getLogger(__name__)

BATCH_FORMAT = "artraj.batch/1"
LOGS = ".batch"  # RUNS/.batch/<name>.log: each input's `artraj run` output
#: the largest peak RSS measured for one run (walk_orbit90, 150 frames 960x540: 473 MB, BENCHMARKS.md
#: section 4) with a margin: what a task declares to Ray unless --memory-per-task-gb says otherwise
DEFAULT_MEMORY_GB = 1.0
CONNECT_TIMEOUT_S = 10.0  # the TCP check of --address, well inside the 30 s a user waits


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("inputs", type=Path, metavar="INPUTS",
                   help="a folder whose every subfolder or video file is one `artraj run` INPUT (never modified)")
    p.add_argument("--out", type=Path, required=True, metavar="RUNS", help="folder of run folders, RUNS/<name>/")
    add_configuration_arguments(p, " of every run")
    p.add_argument("--address", metavar="ray://HOST:PORT|auto",
                   help="the Ray cluster to run on (default: start Ray on this machine, on all its cores)")
    p.add_argument("--cpus-per-task", type=int, default=1, metavar="N",
                   help="CPUs each input declares to Ray; also the camera stage's threads (default 1)")
    p.add_argument("--memory-per-task-gb", type=float, default=DEFAULT_MEMORY_GB, metavar="GB",
                   help=f"memory each input declares to Ray (default {DEFAULT_MEMORY_GB:g})")


# --- inputs -----------------------------------------------------------------


def find_batch_inputs(inputs_dir: Path, runs_dir: Path) -> list[tuple[str, Path]]:
    """(name, input path) of every subfolder and video file of INPUTS, sorted by name; InputError if none."""
    from .runner import VIDEO_SUFFIXES

    inputs_dir = Path(inputs_dir)
    if not inputs_dir.exists():
        raise InputError(f"{inputs_dir}: INPUTS not found (expected a folder of input folders or video files)")
    if not inputs_dir.is_dir():
        raise InputError(f"{inputs_dir}: INPUTS is a file, expected a folder of inputs (`artraj run` takes one input)")
    if (inputs_dir / "keypoints2d.json").exists() or (inputs_dir / "frames").is_dir():
        raise InputError(f"{inputs_dir}: INPUTS looks like one input (it has keypoints2d.json or frames/); "
                         f"give `artraj run` this folder, or `artraj batch` the folder that holds it")
    if Path(runs_dir).resolve() == inputs_dir.resolve():
        raise InputError(f"--out {runs_dir}: must differ from INPUTS, which is never modified")
    found: dict[str, Path] = {}
    for p in sorted(inputs_dir.iterdir()):
        if p.name.startswith(".") or p.resolve() == Path(runs_dir).resolve():
            continue  # hidden entries, and RUNS when it is inside INPUTS
        if p.is_dir():
            name = p.name
        elif p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES:
            name = p.stem
        else:
            continue
        if name in found:
            raise InputError(f"{inputs_dir}: {found[name].name} and {p.name} would share the run folder "
                             f"{Path(runs_dir) / name}; rename one")
        found[name] = p
    if not found:
        raise InputError(f"{inputs_dir}: no inputs: expected subfolders or video files "
                         f"({', '.join(VIDEO_SUFFIXES)})")
    return list(found.items())


def _size_bytes(path: Path) -> int:
    """An input's size on disk: the order to start inputs in (largest first, so no long clip starts last)."""
    if path.is_file():
        return path.stat().st_size
    return sum(q.stat().st_size for q in path.rglob("*") if q.is_file())


# --- one input: the Ray task ------------------------------------------------


def _death_signal() -> Any:
    """A function for the child, after fork: be sent SIGTERM when the Ray worker dies (no orphan run).

    Made before the fork: the child of a threaded process (a Ray worker) must
    not import anything, only make the one system call.
    """
    if sys.platform != "linux":
        return None
    import ctypes

    prctl = ctypes.CDLL(None, use_errno=True).prctl
    PR_SET_PDEATHSIG = 1
    return lambda: prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def run_one(argv: list[str], log_path: str, threads: int) -> dict[str, Any]:
    """``python -m artraj *argv`` in a child process (the body of a Ray task).

    Returns {code, seconds, cpu_s, error, host}; ``error`` is the run's own message
    (:func:`error_line`) when ``code`` is not 0.
    """
    # what Ray gave the task, for the libraries that read it (OpenMP); the camera stage's
    # COLMAP threads come by --set cameras.threads, OpenBLAS stays at the CLI's 1
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    Path(log_path).parent.mkdir(parents=True, exist_ok=True)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    with open(log_path, "w") as out:
        proc = subprocess.run([sys.executable, "-m", "artraj", *argv], stdin=subprocess.DEVNULL, stdout=out,
                              stderr=subprocess.STDOUT, env=env, preexec_fn=_death_signal())
    seconds = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)  # the run and the stage processes it waited for
    cpu_s = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    error = ""
    if proc.returncode < 0:
        sig = signal.Signals(-proc.returncode).name
        error = f"killed by {sig}" + (" (out of memory? raise --memory-per-task-gb)" if sig == "SIGKILL" else "")
    elif proc.returncode:
        error = error_line(Path(log_path).read_text(errors="replace"))
    return {"code": proc.returncode, "seconds": seconds, "cpu_s": cpu_s, "error": error, "host": socket.gethostname()}


_STAGE_FAILED = re.compile(r"^artraj run: stage (\w+) failed")


def error_line(output: str) -> str:
    """The one line that says why a run failed: the failing stage and its own error message."""
    lines = [ln.strip() for ln in output.splitlines() if ln.strip()]
    if not lines:
        return "no output"
    errors = [ln for ln in lines if re.match(r"^artraj \S+: error: ", ln)]
    stage = next((m.group(1) for ln in reversed(lines) if (m := _STAGE_FAILED.match(ln))), None)
    message = errors[-1] if errors else lines[-1]
    return (f"stage {stage}: {message}" if stage else message)[:500]


# --- what a run folder says -------------------------------------------------


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def run_numbers(run_dir: Path) -> dict[str, Any]:
    """A run's key numbers (those its files hold): frames, video seconds, cameras placed, reprojection errors, seconds."""
    from .formats import RunFolder

    run = RunFolder(run_dir)
    out: dict[str, Any] = {}
    kp = _read_json(run_dir / "keypoints2d.json")
    try:
        out["frames"] = len(kp["frames"])
        out["video_s"] = round(out["frames"] / float(kp["fps"]), 2)
    except (TypeError, KeyError, ValueError, ZeroDivisionError):
        pass
    cams = _read_json(run.latest_cameras())
    try:
        out["cameras_placed"] = sum(f["T_cam_world"] is not None for f in cams["frames"])
    except (TypeError, KeyError):
        pass
    try:
        out["torso_reprojection_px"] = round(
            float(_read_json(run_dir / "root.json")["diagnostics"]["reprojection_inlier_rms_px"]), 2)
    except (TypeError, KeyError, ValueError):
        pass
    try:
        limbs = _read_json(run.latest_motion())["diagnostics"]["limbs"]
        rms = [v["reprojection_rms_px"] for v in (limbs.values() if isinstance(limbs, dict) else limbs)
               if v.get("reprojection_rms_px") is not None]
        out["limbs_reprojection_px"] = round(sum(rms) / len(rms), 2)
    except (TypeError, KeyError, ValueError, AttributeError, ZeroDivisionError):
        pass
    timings = _read_json(run_dir / "timings.json")
    try:
        out["stage_seconds"] = {k: v["seconds"] for k, v in timings["stages"].items()}
        out["run_seconds"] = round(sum(out["stage_seconds"].values()), 1)
    except (TypeError, KeyError, AttributeError):
        pass
    return out


def numbers_line(n: dict[str, Any]) -> str:
    """The key numbers as one short line for the table and the index."""
    parts = []
    if "frames" in n:
        parts.append(f"{n['frames']} frames" + (f" ({n['video_s']:g} s)" if "video_s" in n else ""))
    if "cameras_placed" in n:
        parts.append(f"cameras {n['cameras_placed']}/{n.get('frames', '?')}")
    if "torso_reprojection_px" in n:
        parts.append(f"torso {n['torso_reprojection_px']:.2f} px")
    if "limbs_reprojection_px" in n:
        parts.append(f"limbs {n['limbs_reprojection_px']:.2f} px")
    if "run_seconds" in n:
        parts.append(f"stages {n['run_seconds']:.0f} s")
    return ", ".join(parts)


# --- the records: batch.json, index.html, the table -------------------------


@dataclass
class Row:
    """One input's outcome in this call."""

    name: str
    input: str
    run: str
    status: str = "queued"  # done | up to date | failed | bad input | interrupted | not run
    seconds: float | None = None  # this call's wall time for the input (None: it did not run)
    cpu_s: float | None = None  # CPU seconds (user + system) of its run
    stages_run: list[str] = field(default_factory=list)
    numbers: dict[str, Any] = field(default_factory=dict)
    error: str = ""
    exit_code: int | None = None
    host: str = ""
    log: str = ""

    @property
    def failed(self) -> bool:
        return self.status in ("failed", "bad input", "interrupted", "not run")


def write_records(runs_dir: Path, rows: list[Row], meta: dict[str, Any]) -> None:
    """RUNS/batch.json and RUNS/index.html, as they stand now (rewritten after each input)."""
    from .atomic import write_text_atomic

    counts: dict[str, int] = {}
    for r in rows:
        counts[r.status] = counts.get(r.status, 0) + 1
    doc = {"format": BATCH_FORMAT, **meta, "counts": counts, "runs": [asdict(r) for r in rows]}
    write_text_atomic(runs_dir / "batch.json", json.dumps(doc, indent=1) + "\n")
    write_text_atomic(runs_dir / "index.html", index_html(rows, meta, counts))


def index_html(rows: list[Row], meta: dict[str, Any], counts: dict[str, int]) -> str:
    """A page linking each run's report, with a line of key numbers per run."""
    from urllib.parse import quote

    e = html.escape
    body = []
    for r in rows:
        report = Path(r.run) / "export" / "report.html"
        name = (f'<a href="{e(quote(r.name))}/export/report.html">{e(r.name)}</a>'
                if report.is_file() and not r.failed else e(r.name))
        seconds = "" if r.seconds is None else f"{r.seconds:.1f}"
        body.append(f'<tr class="{e(r.status.replace(" ", "-"))}"><td>{name}</td><td>{e(r.status)}</td>'
                    f'<td class="n">{seconds}</td><td>{e(numbers_line(r.numbers))}</td><td>{e(r.error)}</td></tr>')
    summary = ", ".join(f"{n} {s}" for s, n in counts.items())
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>artraj batch: {e(str(meta.get("inputs_dir", "")))}</title>
<style>body{{font:14px sans-serif;margin:2em}} table{{border-collapse:collapse}}
td,th{{border-bottom:1px solid #ddd;padding:4px 10px;text-align:left;vertical-align:top}} td.n{{text-align:right}}
tr.failed td,tr.bad-input td,tr.interrupted td,tr.not-run td{{color:#a00}}</style></head><body>
<h1>artraj batch</h1>
<p>{e(str(meta.get("inputs_dir", "")))} &rarr; {e(str(meta.get("runs_dir", "")))}; {e(summary)};
updated {e(str(meta.get('updated_utc', '')))} on {e(str(meta.get('address', '')))}.
Each name links to its run's report; seconds are this call's (empty: up to date, nothing ran).</p>
<table><tr><th>input</th><th>status</th><th>seconds</th><th>key numbers</th><th>error</th></tr>
{chr(10).join(body)}
</table></body></html>
"""


def print_table(rows: list[Row]) -> None:
    width = max(len("input"), *(len(r.name) for r in rows))
    print(f"\n{'input':<{width}}  {'status':<11} {'seconds':>8}  key numbers / error")
    for r in rows:
        seconds = "" if r.seconds is None else f"{r.seconds:.1f}"
        print(f"{r.name:<{width}}  {r.status:<11} {seconds:>8}  {r.error or numbers_line(r.numbers)}")


# --- Ray --------------------------------------------------------------------


def parse_address(address: str) -> tuple[str, int]:
    """(host, port) of ``ray://HOST:PORT`` or ``HOST:PORT``; InputError otherwise."""
    m = re.fullmatch(r"(?:ray://)?\[?([^\]\s/]+?)\]?:(\d{1,5})", address)
    if not m:
        raise InputError(f"--address {address}: expected ray://HOST:PORT, HOST:PORT or auto")
    return m.group(1), int(m.group(2))


def connect(address: str | None) -> bool:
    """Ray for this batch: started here (True; the caller shuts it down) or already there / a cluster (False).

    An --address that cannot be reached is an InputError naming it, within
    CONNECT_TIMEOUT_S (a TCP check first: Ray's own client retries for longer).
    """
    try:
        import ray
    except ImportError:
        raise InputError("Ray is not installed; install the batch extra: pip install -e '.[batch]'") from None
    quiet = dict(log_to_driver=False, logging_level=logging.WARNING)  # each run's output goes to its log file
    if address is None:
        if ray.is_initialized():
            return False  # a session the caller made (the tests share one)
        # Ray runs its workers at nice 15 and the runs inherit it: next to others' nice-0 jobs a batch would
        # get a fraction of the CPU `artraj run` gets. Here the runs get `artraj run`'s priority;
        # RAY_worker_niceness=15 keeps a batch in the background
        os.environ.setdefault("RAY_worker_niceness", "0")
        # "local": a new instance, never a cluster that RAY_ADDRESS or a stale /tmp/ray/ray_current_cluster names
        ray.init(address="local", include_dashboard=False, **quiet)
        return True
    if address != "auto":
        host, port = parse_address(address)
        try:
            socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S).close()
        except OSError as e:
            raise InputError(f"--address {address}: cannot connect ({e.strerror or e}); is a Ray cluster "
                             f"running there (`ray start --head`; the client port is 10001)?") from None
    try:
        ray.init(address=address, **quiet)
    except (ConnectionError, RuntimeError, ValueError, TimeoutError, ray.exceptions.RayError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise InputError(f"--address {address}: Ray could not connect: {first}") from None
    return False


def check_fits(cpus: int, memory_bytes: int) -> None:
    """InputError when no node of the cluster has the CPUs and memory one task declares (it would wait forever)."""
    import ray

    nodes = [n["Resources"] for n in ray.nodes() if n.get("Alive")]
    if not any(n.get("CPU", 0) >= cpus and n.get("memory", 0) >= memory_bytes for n in nodes):
        largest = ", ".join(f"{n.get('CPU', 0):g} CPUs and {n.get('memory', 0) / 2**30:.1f} GB" for n in nodes)
        raise InputError(f"--cpus-per-task {cpus} with {memory_bytes / 2**30:.1f} GB: no node has that much "
                         f"(nodes: {largest or 'none'})")


# --- the command ------------------------------------------------------------


def run(args: argparse.Namespace) -> int:
    from .runner import resolve_config

    t0 = time.perf_counter()
    if args.cpus_per_task < 1:
        raise InputError(f"--cpus-per-task {args.cpus_per_task}: expected 1 or more")
    if not args.memory_per_task_gb > 0:
        raise InputError(f"--memory-per-task-gb {args.memory_per_task_gb}: expected more than 0")
    if args.address not in (None, "auto"):
        parse_address(args.address)  # a typo stops the batch before any input is looked at
    runs_dir = Path(args.out).resolve()
    if runs_dir.exists() and not runs_dir.is_dir():
        raise InputError(f"--out {args.out}: a file, expected a folder of run folders (new or existing)")
    inputs = find_batch_inputs(args.inputs, runs_dir)
    sets = list(args.set)
    cfg = resolve_config(args.config, sets)  # a bad --config or --set stops the batch before any run
    if cfg["cameras"].threads == -1:  # COLMAP's default, all cores: one task's share instead
        sets.append(f"cameras.threads={args.cpus_per_task}")
        cfg = resolve_config(args.config, sets)
    run_args = (["--config", str(Path(args.config).resolve())] if args.config else []) + [
        a for s in sets for a in ("--set", s)]
    runs_dir.mkdir(parents=True, exist_ok=True)
    meta = {"inputs_dir": str(Path(args.inputs).resolve()), "runs_dir": str(runs_dir),
            "address": args.address or "local", "cpus_per_task": args.cpus_per_task,
            "memory_per_task_gb": args.memory_per_task_gb, "run_args": run_args,
            "started_utc": _utc(), "updated_utc": _utc(), "seconds": None}
    rows = [Row(name, str(path.resolve()), str(runs_dir / name), log=str(runs_dir / LOGS / f"{name}.log"))
            for name, path in inputs]
    todo = _triage(rows, cfg)
    print(f"artraj batch: {len(rows)} inputs, {len(todo)} to run, {len(rows) - len(todo)} not "
          f"({sum(r.status == 'up to date' for r in rows)} up to date)", flush=True)
    write_records(runs_dir, rows, meta)
    try:
        if todo:
            _run_on_ray(todo, rows, run_args, args, runs_dir, meta)
    finally:
        for r in rows:
            if r.status in ("queued", "running"):  # Ray could not start, or the batch was stopped
                r.status = "not run"
        meta.update(updated_utc=_utc(), seconds=round(time.perf_counter() - t0, 2))
        write_records(runs_dir, rows, meta)
    print_table(rows)
    failed = [r.name for r in rows if r.failed]
    print(f"{len(rows) - len(failed)} of {len(rows)} inputs done or up to date in {meta['seconds']:.1f} s"
          + (f"; failed: {', '.join(failed)}" if failed else "")
          + f"; records in {runs_dir / 'batch.json'} and {runs_dir / 'index.html'}")
    return 1 if failed else 0


def _utc() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def _triage(rows: list[Row], cfg: dict[str, dict[str, Any]]) -> list[Row]:
    """Mark inputs up to date or unusable from their run folders' stamps; returns those left to run."""
    from .runner import pending_stages

    todo = []
    for r in rows:
        try:
            r.stages_run = pending_stages(Path(r.input), Path(r.run), cfg)
        except InputError as e:  # nothing usable in this input: reported, the others go on
            r.status, r.error = "bad input", str(e)
            print(f"  {r.name}: bad input: {e}", flush=True)
            continue
        except OSError as e:
            r.status, r.error = "failed", f"{e.filename or r.input}: {e.strerror or e}"
            continue
        if r.stages_run:
            todo.append(r)
        else:
            r.status, r.numbers = "up to date", run_numbers(Path(r.run))
    return todo


def _run_on_ray(todo: list[Row], rows: list[Row], run_args: list[str], args: argparse.Namespace,
                runs_dir: Path, meta: dict[str, Any]) -> None:
    """One Ray task per input of ``todo``, largest first; each row is filled in as its task finishes."""
    import ray

    t0 = time.perf_counter()
    started = connect(args.address)
    meta["ray_start_s"] = round(time.perf_counter() - t0, 2)  # the fixed cost of a batch that runs anything
    try:
        memory = int(args.memory_per_task_gb * 2**30)
        check_fits(args.cpus_per_task, memory)
        task = ray.remote(num_cpus=args.cpus_per_task, memory=memory)(run_one)
        where = args.address or f"this machine ({ray.cluster_resources().get('CPU', 0):g} CPUs)"
        print(f"artraj batch: {len(todo)} tasks on {where}, {args.cpus_per_task} CPU and "
              f"{args.memory_per_task_gb:g} GB each; logs in {runs_dir / LOGS}", flush=True)
        refs = {}
        for r in sorted(todo, key=lambda r: -_size_bytes(Path(r.input))):
            argv = ["run", r.input, "--out", r.run, *run_args]
            refs[task.remote(argv, r.log, args.cpus_per_task)] = r
            r.status = "running"
        finished = len(rows) - len(todo)
        try:
            while refs:
                [ref], _ = ray.wait(list(refs), num_returns=1)
                r = refs.pop(ref)
                _fill(r, ref)
                finished += 1
                print(f"[{finished}/{len(rows)}] {r.name}: {r.status}"
                      f"{'' if r.seconds is None else f' in {r.seconds:.1f} s'}: {r.error or numbers_line(r.numbers)}",
                      flush=True)
                meta["updated_utc"] = _utc()
                write_records(runs_dir, rows, meta)
        except KeyboardInterrupt:
            for ref, r in refs.items():
                ray.cancel(ref, force=True)  # kills the worker; its child run gets SIGTERM (_death_signal)
                r.status, r.error = "interrupted", "the batch was interrupted before this input finished"
            raise
    finally:
        if started:
            t0 = time.perf_counter()
            ray.shutdown()
            meta["ray_stop_s"] = round(time.perf_counter() - t0, 2)


def _fill(r: Row, ref: Any) -> None:
    """A finished task's outcome into its row."""
    import ray

    try:
        out = ray.get(ref)
    except ray.exceptions.RayError as e:  # the worker or its node died, or the task was cancelled
        r.status, r.error = "failed", (str(e).strip().splitlines() or [type(e).__name__])[0][:500]
        return
    r.seconds, r.cpu_s, r.exit_code, r.host = round(out["seconds"], 2), round(out["cpu_s"], 2), out["code"], out["host"]
    if out["code"] == 0:
        r.status, r.numbers = "done", run_numbers(Path(r.run))
    else:
        r.status = "bad input" if out["code"] == 2 else "failed"
        r.error = out["error"]
