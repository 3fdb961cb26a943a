#!/usr/bin/env python3
"""Training, rendering and evaluation over the ranks of an MPI job (core/dist.h).

- `mpirun -np 2 nerfc train --threads 1` against `nerfc train --threads 2` with the same global
  batch: the same rays and samples at every step, the loss within 1e-3 relative at every logged
  step and the parameters within 1e-2 relative L2 (sums in another order); two runs with 2 ranks
  are bit-identical.
- --resume with another number of ranks (2 -> 1, 1 -> 3) continues the curve of a run that stays
  on one process.
- a rank killed (kill -9) or stopped (SIGSTOP, a hung node) ends the job within 30 s, naming the
  rank and its host; the last checkpoint loads and --resume finishes the run.
- render and eval with 2 ranks: the same PNG bytes (and video) and the same eval JSON (timings
  aside) as one process.
- refusals rather than wrong runs:
  - a build without MPI (NERFC_NOMPI: the same commands with core/dist.c compiled without MPI)
    refuses a launcher's job of several processes in one line, writing nothing: Open MPI's
    OMPI_COMM_WORLD_SIZE, PMI_SIZE and MPI_LOCALNRANKS above 1, and under a real `mpirun -np 2`
    one line in all; a rank above 0 (PMIX_RANK=1) prints nothing; a job of one runs;
  - ranks that train on different data (an MPMD launch: view 1's pose moved, or images of
    another size) or with different options (--lr) stop before step 1 with one line naming the
    first difference (the view and what differs, or the option with both values) and ranks 0
    and 1 with their host, and write nothing;
  - joining and leaving the job have the deadline of every collective: rank 0 beside a rank
    that never calls MPI_Init (`sleep`), and rank 0 leaving (`--version`) while rank 1 is
    stopped (SIGSTOP), each end the job within 30 s (NRF_DIST_TIMEOUT=5) with one line from
    rank 0 naming what it waited for;
  - info, export, demo, process and view refuse a job of 2 ranks with one line, doing nothing.
The MPI parts are skipped (77) when nerfc is built without MPI or mpirun is missing.
Usage: python3 test_mpi.py PATH_TO_NERFC PATH_TO_MODEL_DIFF [PATH_TO_NERFC_NOMPI]"""
import json
import os
import re
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import test_cli_errors as T  # noqa: E402  (tiny dataset writer)

NERFC = os.path.abspath(sys.argv[1]) if len(sys.argv) > 1 else "build/nerfc"
DIFF = os.path.abspath(sys.argv[2]) if len(sys.argv) > 2 else "build/model_diff"
NOMPI = os.path.abspath(sys.argv[3]) if len(sys.argv) > 3 else None
MPIRUN = shutil.which("mpirun")
LAUNCH = [MPIRUN, "--allow-run-as-root", "--oversubscribe"]
STEPS = 40
COMMON = ["--quiet", "--batch-samples", "16384", "--log2-table", "14", "--levels", "8"]
LOSS_TOL = 1e-3   # relative, per logged step (today: at most 2e-6 over 40 steps)
PARAM_TOL = 1e-2  # relative L2 of all parameters (today: about 4e-4)


def mpi(n, args, env_extra=None, binary=None):
    cmd = LAUNCH + ["-np", str(n)]
    for k in (env_extra or {}):
        cmd += ["-x", k]
    return cmd + [binary or NERFC] + args


def mpmd(parts, env_extra=None):
    """One job of several programs: parts is a list of argument lists, one rank each."""
    cmd = list(LAUNCH)
    for k in (env_extra or {}):
        cmd += ["-x", k]
    for i, argv in enumerate(parts):
        cmd += ([":"] if i else []) + ["-np", "1"] + argv
    return cmd


def ours(err):
    """nerfc's own lines on stderr (mpirun adds banners of its own)."""
    return [ln for ln in err.splitlines() if ln.startswith("nerfc")]


def run(cmd, env_extra=None, timeout=300):
    env = dict(os.environ, **(env_extra or {}))
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)


def metrics(out):
    d = {}
    with open(os.path.join(out, "metrics.jsonl")) as f:
        for line in f:
            o = json.loads(line)
            if "event" not in o:
                d[o["step"]] = o
    return d


def model_diff(a, b):
    r = subprocess.run([DIFF, a, b], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError("model_diff: " + r.stderr.strip())
    return json.loads(r.stdout)


def compare(name, ref, got, failures, exact=False):
    a, b = metrics(ref), metrics(got)
    if sorted(a) != sorted(b):
        failures.append("%s: logged steps differ: %s vs %s" % (name, sorted(a), sorted(b)))
        return
    worst = 0.0
    for s in a:
        if (a[s]["rays"], a[s]["samples"]) != (b[s]["rays"], b[s]["samples"]):
            failures.append("%s: step %d: rays/samples %d/%d vs %d/%d" %
                            (name, s, a[s]["rays"], a[s]["samples"], b[s]["rays"], b[s]["samples"]))
            return
        worst = max(worst, abs(a[s]["loss"] - b[s]["loss"]) / abs(a[s]["loss"]))
    d = model_diff(os.path.join(ref, "model.nrf"), os.path.join(got, "model.nrf"))
    print("%s: loss max relative difference %.3g, parameters relative L2 %.3g (max abs %.3g)" %
          (name, worst, d["rel_l2"], d["max_abs"]))
    if exact and (worst != 0 or d["max_abs"] != 0):
        failures.append("%s: not bit-identical (loss %g, params %g)" % (name, worst, d["max_abs"]))
    if worst > LOSS_TOL:
        failures.append("%s: loss differs by %.3g relative (tolerance %g)" % (name, worst, LOSS_TOL))
    if d["rel_l2"] > PARAM_TOL or d["step_a"] != d["step_b"]:
        failures.append("%s: parameters differ by %.3g relative L2 (tolerance %g), steps %d/%d" %
                        (name, d["rel_l2"], PARAM_TOL, d["step_a"], d["step_b"]))


def rank_pid(pattern, rank, wait=60):
    """pid of the process of the given rank whose command line contains pattern."""
    t0 = time.time()
    while time.time() - t0 < wait:
        for p in os.listdir("/proc"):
            if not p.isdigit():
                continue
            try:
                with open("/proc/%s/cmdline" % p, "rb") as f:
                    cl = f.read().replace(b"\0", b" ").decode(errors="replace")
                if "mpirun" in cl or pattern not in cl or NERFC not in cl:
                    continue
                with open("/proc/%s/environ" % p, "rb") as f:
                    env = f.read().split(b"\0")
                if ("OMPI_COMM_WORLD_RANK=%d" % rank).encode() in env:
                    return int(p)
            except OSError:
                continue
        time.sleep(0.1)
    return None


def fault(tmp, data, failures, sig, env_extra):
    out = os.path.join(tmp, "fault_%d" % sig)
    args = ["train", "--data", data, "--out", out, "--steps", "100000", "--threads", "1",
            "--checkpoint-every", "10steps"] + COMMON
    p = subprocess.Popen(mpi(2, args, env_extra), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env=dict(os.environ, **env_extra))
    t0 = time.time()
    while time.time() - t0 < 120 and p.poll() is None:
        try:
            if max(metrics(out)) >= 30:
                break
        except (OSError, ValueError):
            pass
        time.sleep(0.1)
    pid = rank_pid(out, 1)
    if pid is None or p.poll() is not None:
        p.kill()
        failures.append("signal %d: no rank 1 to stop (job rc %s)" % (sig, p.poll()))
        return
    t1 = time.time()
    os.kill(pid, sig)
    try:
        _, err = p.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        p.kill()
        failures.append("signal %d: the job did not end within 60 s" % sig)
        return
    took = time.time() - t1
    host = os.uname().nodename.split(".")[0]
    line = [ln for ln in err.splitlines() if re.search(r"rank 1\b", ln) and host in ln]
    print("signal %d to rank 1: job ended in %.1f s, rc %d: %s" %
          (sig, took, p.returncode, line[0] if line else err.strip()[-300:]))
    if p.returncode == 0 or took > 30 or not line:
        failures.append("signal %d: rc %d after %.1f s, lines naming rank 1 on %s: %r" %
                        (sig, p.returncode, took, host, line))
    # the last checkpoint is whole, and training goes on from it
    d = model_diff(os.path.join(out, "model.nrf"), os.path.join(out, "model.nrf"))
    r = run([NERFC, "train", "--resume", out, "--steps", str(d["step_a"] + 10), "--threads", "2",
             "--quiet"])
    if r.returncode != 0 or max(metrics(out)) != d["step_a"] + 10:
        failures.append("signal %d: resume from the checkpoint at step %d: %s" %
                        (sig, d["step_a"], r.stderr.strip()))


def nompi_refusal(tmp, data, failures):
    """A build without MPI refuses a launcher's job of several processes in one line."""
    out = os.path.join(tmp, "nompi")
    args = ["train", "--data", data, "--out", out, "--steps", "5", "--threads", "1"] + COMMON
    for env, needle in (({"OMPI_COMM_WORLD_SIZE": "4", "OMPI_COMM_WORLD_RANK": "0"},
                         "OMPI_COMM_WORLD_SIZE=4"),
                        ({"PMI_SIZE": "3", "PMI_RANK": "0"}, "PMI_SIZE=3"),
                        ({"MPI_LOCALNRANKS": "2"}, "MPI_LOCALNRANKS=2")):
        r = run([NOMPI] + args, env, timeout=60)
        lines = r.stderr.splitlines()
        print("no MPI, %s: rc %d: %s" % (needle, r.returncode, r.stderr.strip()))
        if (r.returncode != 2 or len(lines) != 1 or not lines[0].startswith("nerfc") or
                "without MPI" not in lines[0] or needle not in lines[0] or r.stdout or
                os.path.exists(out)):
            failures.append("no MPI, %s: rc %d, stdout %r, stderr %r, %s written: %s" %
                            (needle, r.returncode, r.stdout[:200], r.stderr[:400], out,
                             os.path.exists(out)))
    r = run([NOMPI] + args, {"PMIX_RANK": "1"}, timeout=60)
    if r.returncode != 2 or r.stderr or r.stdout or os.path.exists(out):
        failures.append("no MPI, PMIX_RANK=1: rc %d, stderr %r (rank 0 speaks), %s written: %s" %
                        (r.returncode, r.stderr[:400], out, os.path.exists(out)))
    r = run([NOMPI, "--version"], {"OMPI_COMM_WORLD_SIZE": "1", "OMPI_COMM_WORLD_RANK": "0"})
    if r.returncode != 0 or "nerfc" not in r.stdout:
        failures.append("no MPI, a job of one: rc %d, %r" % (r.returncode, r.stderr[:300]))
    if not MPIRUN:
        return
    r = run(mpi(2, args, binary=NOMPI), timeout=120)
    mine = ours(r.stderr)
    print("no MPI under mpirun -np 2: rc %d: %s" % (r.returncode, mine))
    if (r.returncode == 0 or len(mine) != 1 or "without MPI" not in mine[0] or
            "2 processes" not in mine[0] or os.path.exists(out)):
        failures.append("no MPI under mpirun -np 2: rc %d, lines %r, %s written: %s" %
                        (r.returncode, mine, out, os.path.exists(out)))


def mismatch(tmp, data, failures):
    """Ranks that would train on different data or options stop before step 1, in one line."""
    moved = os.path.join(tmp, "data_moved")
    shutil.copytree(data, moved)
    path = os.path.join(moved, "transforms_train.json")
    with open(path) as f:
        d = json.load(f)
    d["frames"][1]["transform_matrix"][0][3] += 0.05  # view 1's camera, 5 cm to the side
    with open(path, "w") as f:
        json.dump(d, f)
    small = os.path.join(tmp, "data_small")
    T.make_dataset(small, w=24, h=24)
    host = os.uname().nodename.split(".")[0]
    for name, a, b, needles in (
            ("view 1 moved", ["--data", data], ["--data", moved], ["view 1 (r_1.png)", "pose"]),
            ("other image sizes", ["--data", data], ["--data", small],
             ["view 0 (r_0.png)", "size", "32x32 on rank 0", "24x24 on rank 1"]),
            ("another --lr", ["--data", data, "--lr", "0.01"], ["--data", data, "--lr", "0.02"],
             ['"lr"', "0.01 on rank 0", "0.02 on rank 1"])):
        out = os.path.join(tmp, "mismatch")
        base = ["train", "--out", out, "--steps", "5", "--threads", "1"] + COMMON
        t0 = time.time()
        r = run(mpmd([[NERFC] + base + a, [NERFC] + base + b]), timeout=120)
        took = time.time() - t0
        mine = ours(r.stderr)
        print("%s: rc %d in %.1f s: %s" % (name, r.returncode, took, mine))
        ok = (r.returncode != 0 and len(mine) == 1 and "ranks 0 (%s) and 1 (%s) differ" %
              (host, host) in mine[0] and all(n in mine[0] for n in needles) and
              not os.path.exists(os.path.join(out, "model.nrf")))
        if not ok:
            failures.append("%s: rc %d, lines %r (want one naming ranks 0 and 1 and %r), "
                            "model written: %s" % (name, r.returncode, mine or r.stderr[-600:],
                                                   needles,
                                                   os.path.exists(os.path.join(out, "model.nrf"))))
        shutil.rmtree(out, ignore_errors=True)


def deadlines(tmp, data, failures):
    """Joining and leaving the job have the deadline of every collective."""
    env = {"NRF_DIST_TIMEOUT": "5"}
    host = os.uname().nodename.split(".")[0]
    # a rank that never joins: rank 0 waits in MPI_Init
    t0 = time.time()
    r = run(mpmd([[NERFC, "--version"], ["sleep", "120"]], env), env, timeout=150)
    took = time.time() - t0
    mine = [ln for ln in ours(r.stderr) if "rank 0 (%s)" % host in ln and "MPI_Init" in ln]
    print("a rank that never joins: job ended in %.1f s, rc %d: %s" %
          (took, r.returncode, mine or r.stderr.strip()[-300:]))
    if r.returncode == 0 or took > 30 or len(mine) != 1 or "nerfc 0.1.0" in r.stdout:
        failures.append("joining: rc %d after %.1f s, lines %r" % (r.returncode, took,
                                                                   ours(r.stderr)))
    # rank 0 leaves the job (--version) while rank 1, stopped, never comes to leave
    out = os.path.join(tmp, "leaving")
    targs = ["train", "--data", data, "--out", out, "--steps", "100000", "--threads", "1"] + COMMON
    p = subprocess.Popen(mpmd([[NERFC, "--version"], [NERFC] + targs], env),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=dict(os.environ, **env))
    ready, _, _ = select.select([p.stdout], [], [], 60)
    line = p.stdout.readline() if ready else ""  # rank 0 has joined, and so has rank 1
    pid = rank_pid(out, 1)
    if "nerfc" not in line or pid is None or p.poll() is not None:
        p.kill()
        p.communicate()
        failures.append("leaving: no version line (%r) or no rank 1 (%s)" % (line, pid))
        return
    os.kill(pid, signal.SIGSTOP)
    t1 = time.time()
    try:
        _, err = p.communicate(timeout=90)
    except subprocess.TimeoutExpired:
        p.kill()
        os.kill(pid, signal.SIGKILL)
        p.communicate()
        failures.append("leaving: the job did not end within 90 s of rank 1 stopping")
        return
    took = time.time() - t1
    mine = [ln for ln in ours(err) if "rank 0 (%s)" % host in ln and
            "rank 1 (%s)" % host in ln and "leaving the job" in ln]
    print("rank 1 stopped while rank 0 leaves: job ended in %.1f s, rc %d: %s" %
          (took, p.returncode, mine or err.strip()[-300:]))
    if p.returncode == 0 or took > 30 or len(mine) != 1:
        failures.append("leaving: rc %d after %.1f s, lines %r" % (p.returncode, took, ours(err)))


def one_process(tmp, data, model, failures):
    """The commands that are not parallel refuse a job of several ranks, doing nothing."""
    p = lambda name: os.path.join(tmp, name)  # noqa: E731
    for args, made in ((["info", model], None),
                       (["export", "mesh", "--model", model, "--out", p("m.ply"),
                         "--resolution", "16"], p("m.ply")),
                       (["demo", "--out", p("demo"), "--time", "5"], p("demo")),
                       (["process", os.path.join(data, "train"), "--out", p("proc")], p("proc")),
                       (["view", "--model", model, "--port", "7391"], None)):
        try:
            r = run(mpi(2, args), timeout=60)
        except subprocess.TimeoutExpired:
            failures.append("%s with 2 ranks ran for 60 s instead of refusing" % args[0])
            continue
        mine = ours(r.stderr)
        print("%s with 2 ranks: rc %d: %s" % (args[0], r.returncode, mine))
        if (r.returncode == 0 or len(mine) != 1 or not mine[0].startswith("nerfc " + args[0]) or
                "2 ranks" not in mine[0] or r.stdout or (made and os.path.exists(made))):
            failures.append("%s with 2 ranks: rc %d, stdout %r, lines %r, %s written: %s" %
                            (args[0], r.returncode, r.stdout[:200], mine, made,
                             bool(made and os.path.exists(made))))


def main():
    v = subprocess.run([NERFC, "--version"], capture_output=True, text=True).stdout
    global NOMPI
    if NOMPI is None and "MPI" not in v:
        NOMPI = NERFC  # this nerfc is a build without MPI
    early = []
    if NOMPI:
        tmp = tempfile.mkdtemp(prefix="nrf_nompi_")
        try:
            data = os.path.join(tmp, "data")
            T.make_dataset(data, w=32, h=32)
            nompi_refusal(tmp, data, early)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    if "MPI" not in v or not MPIRUN:
        for f in early:
            print("FAIL: " + f)
        print("skipped: nerfc built without MPI, or no mpirun (%r)" % v.strip())
        return 1 if early else 77
    tmp = tempfile.mkdtemp(prefix="nrf_mpi_")
    failures = early
    try:
        data = os.path.join(tmp, "data")
        T.make_dataset(data, w=32, h=32)

        def train(out, n, threads, steps=STEPS, resume=False):
            args = (["train", "--resume", out] if resume else
                    ["train", "--data", data, "--out", out]) + \
                ["--steps", str(steps), "--threads", str(threads)] + COMMON
            r = run(mpi(n, args) if n > 1 else [NERFC] + args)
            if r.returncode != 0:
                raise RuntimeError("%s (%d ranks): %s" % (out, n, r.stderr.strip()[-800:]))

        p = lambda name: os.path.join(tmp, name)  # noqa: E731
        train(p("one"), 1, 2)
        train(p("two"), 2, 1)
        train(p("two_again"), 2, 1)
        one_process(tmp, data, os.path.join(p("one"), "model.nrf"), failures)
        mismatch(tmp, data, failures)
        deadlines(tmp, data, failures)
        compare("2 ranks x 1 thread vs 1 x 2", p("one"), p("two"), failures)
        compare("2 ranks, twice", p("two"), p("two_again"), failures, exact=True)

        # --resume with another number of ranks: 20 steps, then 20 more
        train(p("r11"), 1, 2, 20)
        train(p("r11"), 1, 2, STEPS, resume=True)
        train(p("r21"), 2, 1, 20)
        train(p("r21"), 1, 2, STEPS, resume=True)
        train(p("r13"), 1, 2, 20)
        train(p("r13"), 3, 1, STEPS, resume=True)
        compare("resume 2 ranks -> 1", p("r11"), p("r21"), failures)
        compare("resume 1 rank -> 3", p("r11"), p("r13"), failures)

        fault(tmp, data, failures, signal.SIGKILL, {})
        fault(tmp, data, failures, signal.SIGSTOP, {"NRF_DIST_TIMEOUT": "5"})

        # render and eval: views split over 2 ranks, the same outputs
        model = os.path.join(p("one"), "model.nrf")
        rargs = ["render", "--model", model, "--orbit", "5", "--width", "24", "--height", "20",
                 "--depth"]
        video = shutil.which("ffmpeg") is not None
        for name, n, t in (("ra", 1, 2), ("rb", 2, 1)):
            extra = ["--video", p(name + ".mp4")] if video else []
            cmd = rargs + ["--out", p(name), "--threads", str(t)] + extra
            r = run(mpi(n, cmd) if n > 1 else [NERFC] + cmd)
            if r.returncode != 0:
                raise RuntimeError("render (%d ranks): %s" % (n, r.stderr.strip()))
        fa, fb = sorted(os.listdir(p("ra"))), sorted(os.listdir(p("rb")))
        same = fa == fb and all(open(os.path.join(p("ra"), f), "rb").read() ==
                                open(os.path.join(p("rb"), f), "rb").read() for f in fa)
        if video:
            same &= open(p("ra.mp4"), "rb").read() == open(p("rb.mp4"), "rb").read()
        print("render: %d files%s, identical: %s" % (len(fa), " and a video" if video else "",
                                                     same))
        if not same or len(fa) < 10:
            failures.append("render with 2 ranks differs from one process (%s vs %s)" % (fa, fb))
        ev = []
        for n, t in ((1, 2), (2, 1)):
            cmd = ["eval", "--model", model, "--data", data, "--split", "all", "--json",
                   "--threads", str(t)]
            r = run(mpi(n, cmd) if n > 1 else [NERFC] + cmd)
            if r.returncode != 0:
                raise RuntimeError("eval (%d ranks): %s" % (n, r.stderr.strip()))
            o = json.loads(r.stdout)
            for k in ("seconds", "render_seconds_median"):
                o.pop(k)
            for e in o["per_image"]:
                e.pop("render_seconds")
            ev.append(o)
        print("eval: PSNR %.4f dB over %d views, identical: %s" %
              (ev[0]["psnr"], ev[0]["n_images"], ev[0] == ev[1]))
        if ev[0] != ev[1]:
            failures.append("eval with 2 ranks differs: %r vs %r" % (ev[0], ev[1]))
    except (RuntimeError, subprocess.TimeoutExpired, OSError, ValueError) as e:
        failures.append(str(e))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    for f in failures:
        print("FAIL: " + f)
    print("%s" % ("ok" if not failures else "%d failures" % len(failures)))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
