#!/usr/bin/env python3
"""Interrupt and resume: `nerfc train` stopped by SIGINT exits 130 (SIGTERM: 143) after saving,
and `nerfc train --resume RUN` continues so that the loss curve equals the uninterrupted run's
step for step (same thread count). Usage: python3 test_resume.py PATH_TO_NERFC."""
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import test_cli_errors as T  # noqa: E402  (tiny dataset writer)

NERFC = os.path.abspath(sys.argv[1]) if len(sys.argv) > 1 else "build/nerfc"
STEPS = 60
COMMON = ["--steps", str(STEPS), "--threads", "2", "--quiet", "--batch-samples", "16384",
          "--log2-table", "14", "--levels", "8"]


def losses(run):
    out = {}
    with open(os.path.join(run, "metrics.jsonl")) as f:
        for line in f:
            o = json.loads(line)
            if "loss" in o and "event" not in o:
                out[o["step"]] = o["loss"]
    return out


def last_step(run):
    try:
        return max(losses(run))
    except (OSError, ValueError):
        return -1


def interrupted_run(data, run, sig, stop_at):
    p = subprocess.Popen([NERFC, "train", "--data", data, "--out", run] + COMMON,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    t0 = time.time()
    while last_step(run) < stop_at and p.poll() is None and time.time() - t0 < 120:
        time.sleep(0.05)
    p.send_signal(sig)
    t1 = time.time()
    rc = p.wait(timeout=60)
    return rc, time.time() - t1


def main():
    tmp = tempfile.mkdtemp(prefix="nrf_resume_")
    failures = []
    try:
        data = os.path.join(tmp, "data")
        T.make_dataset(data, w=16, h=16)
        full = os.path.join(tmp, "full")
        r = subprocess.run([NERFC, "train", "--data", data, "--out", full] + COMMON,
                           capture_output=True, text=True)
        if r.returncode != 0:
            print("FAIL: uninterrupted run: %s" % r.stderr)
            return 1
        ref = losses(full)
        for sig, want in ((signal.SIGINT, 130), (signal.SIGTERM, 143)):
            run = os.path.join(tmp, "run_%d" % sig)
            rc, secs = interrupted_run(data, run, sig, 20)
            if rc != want:
                failures.append("signal %d: exit %d, expected %d" % (sig, rc, want))
                continue
            if secs > 10:
                failures.append("signal %d: took %.1fs to exit" % (sig, secs))
            stopped = last_step(run)
            if not os.path.exists(os.path.join(run, "model.nrf")) or stopped >= STEPS:
                failures.append("signal %d: no checkpoint before the end (last step %d)" %
                                (sig, stopped))
                continue
            r = subprocess.run([NERFC, "train", "--resume", run, "--threads", "2", "--quiet"],
                               capture_output=True, text=True)
            if r.returncode != 0:
                failures.append("resume after signal %d: %s" % (sig, r.stderr.strip()))
                continue
            got = losses(run)
            common = sorted(set(got) & set(ref))
            if max(got) != max(ref) or len(common) < 5:
                failures.append("signal %d: resumed run ends at step %d, reference at %d" %
                                (sig, max(got), max(ref)))
            bad = [(s, got[s], ref[s]) for s in common if got[s] != ref[s]]
            if bad:
                failures.append("signal %d: %d of %d steps differ, first %r" %
                                (sig, len(bad), len(common), bad[0]))
        # a resume of a folder without a model is one clear error
        r = subprocess.run([NERFC, "train", "--resume", os.path.join(tmp, "nothing")],
                           capture_output=True, text=True)
        if r.returncode == 0 or len(r.stderr.splitlines()) != 1 or "nothing" not in r.stderr:
            failures.append("resume of a missing run: rc %d, %r" % (r.returncode, r.stderr))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    for f in failures:
        print("FAIL: " + f)
    print("%s" % ("ok" if not failures else "%d failures" % len(failures)))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
