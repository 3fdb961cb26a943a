#!/usr/bin/env python3
"""End-to-end benchmarks: the quality, speed and memory figures of BENCHMARKS.md, rerun.

    sh bench/e2e.sh [options] [CASE ...]        (no CASE: every case, in the order below)

Cases (the BENCHMARKS.md rows name them):
  lego60, lego300, lego1800   nerfc train --time T on lego_400 (default field), then eval on all
                              200 test views at 400x400: test PSNR, SSIM, steps, training rays/s,
                              peak RSS of train, render seconds per view (median and mean)
  fox, fox120                 nerfc train --downscale 2 --time 600 (120) on fox, eval on its
                              held-out frames; also samples per ray
  fox_nerfacto, fox120_nerfacto   the same with --field nerfacto
  cup                         nerfc train --downscale 4 --time 300 on cup (COLMAP), eval on its
                              held-out photos (every 8th by name)
  horns                       nerfc train --downscale 8 --time 300 on horns (LLFF, NDC)
  real                        fox120, cup and horns, then the table of the real captures
                              (held-out PSNR, worst view, train/held-out gap, rays/s, samples
                              per ray) written into BENCHMARKS.md between its "real-table"
                              markers, with the commit
  lego_pert                   lego_400 with every training pose rotated 2 degrees and moved
                              0.06 (bench/perturb_poses.py, test poses exact), nerfc train
                              --optimize-cameras --time 300, eval on all 200 test views, and the
                              pose error left (bench/pose_error.py on export cameras)
  baked                       issue 26's bake bar: fox120, cup, horns (NDC) and lego300 (their
                              models from this work folder's runs of those cases, trained first
                              where missing), each baked with `nerfc export baked` (defaults) and
                              scored with `eval --baked` against its neural model: held-out PSNR
                              of both, the difference, the asset's size, the baked render time
  vanilla                     the 2020 field at --downscale 4 for 1000 steps, eval at --downscale 4
  demo                        nerfc demo (120 s of training on the built-in scene): held-out PSNR
  mesh                        mesh silhouette IoU of a lego model (build/test_mesh with
                              NRF_LEGO_MODEL): --model FILE, else this work folder's lego1800 model
  video                       nerfc render --orbit 120 --video of the same model; frames counted
                              by ffprobe, seconds per view

Options:
  --build DIR     the build folder (default: build)
  --data DIR      the folder holding lego_400 and fox (default: $NRF_SHARED_DATA, else
                  ../shared/data next to the project)
  --work DIR      where runs are kept (default /tmp/nerfc-e2e); each case uses WORK/CASE and
                  refuses to start over an earlier run there unless --fresh
  --fresh         remove WORK/CASE first
  --threads N     OpenMP threads (default: every core)
  --limit N       score only the first N test views (quick checks; the line records it)
  --model FILE    the model for mesh and video
  --train-opts S  more options for `nerfc train` in every case that trains (one string,
                  split as a shell would: --train-opts "--distortion 0.005"); the lines'
                  commands show them
  --list          print the cases and exit

Each figure goes to stdout as one JSON line:
  {"case": "lego60", "figure": "test_psnr", "value": 24.3, "unit": "dB", "commit": "6694c39",
   "dirty": false, "command": "nerfc eval ...", "machine": {"cpu": ..., "cores": 2, "mem_gib": ..},
   "threads": 2, "date": "2026-12-14T10:00:00Z", "limit": null}
Progress goes to stderr. A case that fails prints one line naming it and the script goes on
with the next; the exit status is 1 if any case failed."""
import datetime
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LEGO_TIMES = {"lego60": 60, "lego300": 300, "lego1800": 1800}
CASES = ["lego60", "lego300", "lego1800", "fox", "fox120", "fox_nerfacto", "fox120_nerfacto",
         "cup", "horns", "real", "lego_pert", "baked", "vanilla", "demo", "mesh", "video"]
# the captures of the `real` table: (case, data folder, --downscale, seconds)
REAL = [("fox120", "fox", "2", "120"), ("cup", "cup", "4", "300"), ("horns", "horns", "8", "300")]


class CaseError(Exception):
    pass


def log(msg):
    print("e2e: " + msg, file=sys.stderr, flush=True)


def git(*args):
    try:
        return subprocess.run(["git", "-C", ROOT] + list(args), capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def machine():
    cpu = "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    mem = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemTotal:"):
                    mem = round(int(line.split()[1]) / 1048576, 1)
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "mem_gib": mem}


class Bench:
    def __init__(self, opt):
        self.opt = opt
        self.nerfc = os.path.join(opt["build"], "nerfc")
        self.commit = git("rev-parse", "--short", "HEAD")
        self.dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
        self.machine = machine()
        self.case = None

    def emit(self, figure, value, unit, command):
        o = {"case": self.case, "figure": figure, "value": value, "unit": unit,
             "commit": self.commit, "dirty": self.dirty, "command": command,
             "machine": self.machine, "threads": self.opt["threads"],
             "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
             "limit": self.opt["limit"]}
        print(json.dumps(o), flush=True)

    def run(self, argv, log_path):
        """Runs argv with OMP_NUM_THREADS set; returns (stdout, seconds, peak RSS in bytes)."""
        env = dict(os.environ)
        if self.opt["threads"]:
            env["OMP_NUM_THREADS"] = str(self.opt["threads"])
        log("%s: %s" % (self.case, " ".join(shlex.quote(a) for a in argv)))
        t0 = time.time()
        with open(log_path, "w") as err:
            p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=err, env=env, text=True)
            out = p.stdout.read()
            p.stdout.close()
            _, status, ru = os.wait4(p.pid, 0)
        secs = time.time() - t0
        rc = os.waitstatus_to_exitcode(status) if hasattr(os, "waitstatus_to_exitcode") else status
        if rc != 0:
            with open(log_path) as f:
                tail = f.read().strip().splitlines()[-1:] or [""]
            raise CaseError("%s exited %d: %s (log %s)" % (argv[1], rc, tail[0], log_path))
        return out, secs, ru.ru_maxrss * 1024

    def show(self, argv):
        """The command as a user types it: nerfc from the build folder, paths as given."""
        return " ".join(shlex.quote(a) for a in ["nerfc"] + argv[1:])

    def work(self):
        d = os.path.join(self.opt["work"], self.case)
        if os.path.exists(d):
            if not self.opt["fresh"]:
                raise CaseError("%s exists (an earlier run): pass --fresh to remove it" % d)
            shutil.rmtree(d)
        os.makedirs(d)
        return d

    def train(self, run, args, work):
        argv = [self.nerfc, "train"] + args + shlex.split(self.opt["train-opts"] or "")
        argv += ["--out", run, "--quiet"]
        if self.opt["threads"]:
            argv += ["--threads", str(self.opt["threads"])]
        _, secs, rss = self.run(argv, os.path.join(work, "train.log"))
        end = None
        with open(os.path.join(run, "metrics.jsonl")) as f:
            for line in f:
                o = json.loads(line)
                if o.get("event") == "end":
                    end = o
        if end is None:
            raise CaseError("%s/metrics.jsonl has no end record" % run)
        cmd = self.show(argv)
        self.emit("steps", end["step"], "steps", cmd)
        self.emit("train_rays_per_sec", round(end["rays_per_sec"], 1), "rays/s", cmd)
        self.emit("train_seconds", round(secs, 1), "s", cmd)
        self.emit("train_peak_rss", round(rss / 1e9, 3), "GB", cmd)
        return os.path.join(run, "model.nrf")

    def eval(self, model, data, args, work):
        argv = [self.nerfc, "eval", "--model", model, "--data", data, "--split", "test",
                "--json"] + args
        if self.opt["limit"]:
            argv += ["--limit", str(self.opt["limit"])]
        out, _, rss = self.run(argv, os.path.join(work, "eval.log"))
        o = json.loads(out)
        cmd = self.show(argv)
        self.emit("test_psnr", round(o["psnr"], 3), "dB", cmd)
        self.emit("test_ssim", round(o["ssim"], 4), "", cmd)
        self.emit("test_views", o["n_images"], "views", cmd)
        if "render_seconds_median" in o:
            self.emit("render_s_per_view_median", round(o["render_seconds_median"], 3), "s", cmd)
        self.emit("render_s_per_view_mean", round(o["seconds"] / max(1, o["n_images"]), 3), "s",
                  cmd)
        self.emit("eval_peak_rss", round(rss / 1e9, 3), "GB", cmd)
        if o.get("worst"):
            w = o["worst"][0]
            self.emit("worst_view_psnr", round(w["psnr"], 3), "dB", cmd)
            self.emit("worst_view", w["name"], "", cmd)
        return o

    def data(self, name):
        d = os.path.join(self.opt["data"], name)
        if not os.path.isdir(d):
            raise CaseError("%s not found (--data DIR or NRF_SHARED_DATA)" % d)
        return d

    def field_flag(self):
        """`train --field` where this nerfc has it, else the older `--model ngp|vanilla`."""
        h = subprocess.run([self.nerfc, "train", "--help"], capture_output=True, text=True)
        return "--field" if "--field" in h.stdout + h.stderr else "--model"

    def model_of_lego1800(self):
        if self.opt["model"]:
            return self.opt["model"]
        m = os.path.join(self.opt["work"], "lego1800", "run", "model.nrf")
        if not os.path.isfile(m):
            raise CaseError("no model: pass --model FILE or run the lego1800 case first (%s)" % m)
        return m

    # ---- cases

    def lego(self):
        work = self.work()
        lego = self.data("lego_400")
        model = self.train(os.path.join(work, "run"),
                           ["--data", lego, "--time", str(LEGO_TIMES[self.case])], work)
        self.eval(model, lego, [], work)

    def capture(self, name, down, secs, extra=()):
        """Trains on a real capture and scores its held-out views; returns the table's row."""
        work = self.work()
        data = self.data(name)
        run = os.path.join(work, "run")
        model = self.train(run, ["--data", data, "--downscale", down, "--time", secs] + list(extra),
                           work)
        spr, psnr, end = [], [], {}
        with open(os.path.join(run, "metrics.jsonl")) as f:
            for line in f:
                r = json.loads(line)
                if "samples" in r and r.get("rays"):
                    spr.append(r["samples"] / r["rays"])
                if "psnr" in r and "event" not in r:
                    psnr.append(r["psnr"])
                if r.get("event") == "end":
                    end = r
        src = "metrics.jsonl of the run above"
        if spr:
            self.emit("samples_per_ray_mean", round(sum(spr) / len(spr), 1), "samples", src)
        # train PSNR: the batches of the last tenth of the run
        tail = psnr[-max(1, len(psnr) // 10):]
        train_psnr = sum(tail) / len(tail) if tail else float("nan")
        self.emit("train_psnr_last_tenth", round(train_psnr, 3), "dB", src)
        o = self.eval(model, data, ["--downscale", down], work)
        self.emit("train_minus_test_psnr", round(train_psnr - o["psnr"], 3), "dB", src)
        w = (o.get("worst") or [{}])[0]
        return {"case": self.case, "data": name, "down": down, "secs": secs, "psnr": o["psnr"],
                "ssim": o["ssim"], "worst": w.get("name", "?"), "worst_psnr": w.get("psnr", 0),
                "train": train_psnr, "rays": end.get("rays_per_sec", 0),
                "spr": sum(spr) / len(spr) if spr else 0, "views": o["n_images"]}

    def fox(self):
        secs = "120" if self.case.startswith("fox120") else "600"
        extra = [self.field_flag(), "nerfacto"] if self.case.endswith("_nerfacto") else []
        return self.capture("fox", "2", secs, extra)

    def cup(self):
        return self.capture("cup", "4", "300")

    def horns(self):
        return self.capture("horns", "8", "300")

    def baked(self):
        for case, name, down, secs in (("fox120", "fox", "2", "120"), ("cup", "cup", "4", "300"),
                                       ("horns", "horns", "8", "300"),
                                       ("lego300", "lego_400", None, "300")):
            data = self.data(name)
            model = os.path.join(self.opt["work"], case, "run", "model.nrf")
            self.case = case
            if not os.path.isfile(model):
                if down:
                    self.capture(name, down, secs)
                else:
                    self.lego()
            self.case = "baked_" + case
            work = self.work()
            d = ["--downscale", down] if down else []
            o = self.eval(model, data, d, work)
            out = os.path.join(work, "baked")
            argv = [self.nerfc, "export", "baked", "--model", model, "--out", out]
            _, secs_b, _ = self.run(argv, os.path.join(work, "export.log"))
            self.emit("bake_seconds", round(secs_b, 1), "s", self.show(argv))
            size = os.path.getsize(os.path.join(out, "baked.nrf"))
            self.emit("asset_mb", round(size / 1e6, 1), "MB", self.show(argv))
            argv = [self.nerfc, "eval", "--baked", out, "--data", data, "--split", "test",
                    "--json"] + d
            ob, _, _ = self.run(argv, os.path.join(work, "eval_baked.log"))
            ob = json.loads(ob)
            cmd = self.show(argv)
            self.emit("baked_test_psnr", round(ob["psnr"], 3), "dB", cmd)
            self.emit("baked_minus_neural_psnr", round(ob["psnr"] - o["psnr"], 3), "dB", cmd)
            self.emit("baked_render_ms_median", round(1e3 * ob["render_seconds_median"], 2), "ms",
                      cmd)
            if ob.get("worst"):
                self.emit("baked_worst_view_psnr", round(ob["worst"][0]["psnr"], 3), "dB", cmd)
        self.case = "baked"

    def real(self):
        rows = []
        for case, name, down, secs in REAL:
            self.case = case
            rows.append(self.capture(name, down, secs))
        self.case = "real"
        table = ["| capture | held-out PSNR | SSIM | worst held-out view | train PSNR | gap | "
                 "rays/s | samples/ray |", "|---|---|---|---|---|---|---|---|"]
        for r in rows:
            table.append("| %s (`--downscale %s --time %s`, %d views) | **%.2f** | %.3f | %s %.2f | "
                         "%.2f | %.2f | %.0f | %.1f |" %
                         (r["data"], r["down"], r["secs"], r["views"], r["psnr"], r["ssim"],
                          r["worst"], r["worst_psnr"], r["train"], r["train"] - r["psnr"],
                          r["rays"], r["spr"]))
        stamp = "`sh bench/e2e.sh real` at %s%s, %s, %s" % (
            self.commit, " (dirty tree)" if self.dirty else "", self.machine["cpu"],
            datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d"))
        path = os.path.join(ROOT, "BENCHMARKS.md")
        with open(path) as f:
            text = f.read()
        a, b = "<!-- real-table -->", "<!-- /real-table -->"
        block = a + "\n" + stamp + ":\n\n" + "\n".join(table) + "\n" + b
        if a in text and b in text:
            text = text[:text.index(a)] + block + text[text.index(b) + len(b):]
        else:
            text = text.rstrip("\n") + "\n\n## Real captures: the table (issue 24)\n\n" + block + "\n"
        tmp = path + ".tmp"
        with open(tmp, "w") as f:
            f.write(text)
        os.replace(tmp, path)
        log("real: table written to %s" % path)

    def lego_pert(self):
        work = self.work()
        data = os.path.join(work, "lego_pert")
        subprocess.run([sys.executable, os.path.join(ROOT, "bench", "perturb_poses.py"),
                        self.data("lego_400"), data], check=True)
        run = os.path.join(work, "run")
        model = self.train(run, ["--data", data, "--optimize-cameras", "--time", "300"], work)
        self.eval(model, data, [], work)
        cams = os.path.join(work, "cameras.json")
        self.run([self.nerfc, "export", "cameras", "--model", model, "--out", cams],
                 os.path.join(work, "export.log"))
        true = os.path.join(data, "transforms_train_true.json")
        for label, path in (("before", os.path.join(data, "transforms_train.json")),
                            ("after", cams)):
            p = subprocess.run([sys.executable, os.path.join(ROOT, "bench", "pose_error.py"), true,
                                path, "--json"], capture_output=True, text=True, check=True)
            e = json.loads(p.stdout)
            cmd = "python3 bench/pose_error.py %s %s" % (true, path)
            self.emit("rotation_error_%s" % label, round(e["rotation_deg"], 4), "deg", cmd)
            self.emit("translation_error_%s" % label, round(e["translation"], 5), "units", cmd)

    def vanilla(self):
        work = self.work()
        lego = self.data("lego_400")
        model = self.train(os.path.join(work, "run"),
                           ["--data", lego, self.field_flag(), "vanilla", "--downscale", "4",
                            "--steps", "1000"], work)
        self.eval(model, lego, ["--downscale", "4"], work)

    def demo(self):
        work = self.work()
        argv = [self.nerfc, "demo", "--out", os.path.join(work, "demo")]
        if self.opt["threads"]:
            argv += ["--threads", str(self.opt["threads"])]
        out, secs, rss = self.run(argv, os.path.join(work, "demo.log"))
        m = re.search(r"PSNR ([0-9.]+) dB, SSIM ([0-9.]+)", out)
        if not m:
            raise CaseError("demo printed no PSNR line: %r" % out[-300:])
        cmd = self.show(argv)
        self.emit("test_psnr", float(m.group(1)), "dB", cmd)
        self.emit("test_ssim", float(m.group(2)), "", cmd)
        self.emit("seconds", round(secs, 1), "s", cmd)
        self.emit("peak_rss", round(rss / 1e9, 3), "GB", cmd)

    def mesh(self):
        model = self.model_of_lego1800()
        work = self.work()
        exe = os.path.join(self.opt["build"], "test_mesh")
        os.environ["NRF_LEGO_MODEL"] = os.path.abspath(model)
        os.environ["NRF_SHARED_DATA"] = os.path.abspath(self.opt["data"])
        os.environ["NRF_NERFC"] = os.path.abspath(self.nerfc)
        self.run([exe], os.path.join(work, "test_mesh.log"))
        with open(os.path.join(work, "test_mesh.log")) as f:
            m = re.search(r"lego \(.*\): .* IoU mean ([0-9.]+) \(([0-9. ]+)\)", f.read())
        if not m:
            raise CaseError("test_mesh printed no lego IoU line (log %s)" % work)
        cmd = "NRF_LEGO_MODEL=%s build/test_mesh" % model
        self.emit("silhouette_iou_mean", float(m.group(1)), "", cmd)
        self.emit("silhouette_iou_min", min(float(v) for v in m.group(2).split()), "", cmd)

    def video(self):
        model = self.model_of_lego1800()
        work = self.work()
        video = os.path.join(work, "orbit.mp4")
        argv = [self.nerfc, "render", "--model", model, "--orbit", "120", "--video", video]
        _, secs, _ = self.run(argv, os.path.join(work, "render.log"))
        p = subprocess.run(["ffprobe", "-v", "error", "-count_frames", "-select_streams", "v:0",
                            "-show_entries", "stream=nb_read_frames", "-of", "csv=p=0", video],
                           capture_output=True, text=True)
        if p.returncode != 0:
            raise CaseError("ffprobe failed on %s: %s" % (video, p.stderr.strip()))
        frames = int(p.stdout.strip())
        cmd = self.show(argv)
        self.emit("video_frames", frames, "frames", cmd)
        self.emit("render_s_per_view_with_encoding", round(secs / max(1, frames), 3), "s", cmd)


def main(argv):
    opt = {"build": os.path.join(ROOT, "build"), "work": "/tmp/nerfc-e2e", "threads": None,
           "limit": None, "model": None, "fresh": False, "train-opts": None,
           "data": os.path.normpath(os.environ.get("NRF_SHARED_DATA") or
                                     os.path.join(ROOT, "..", "shared", "data"))}
    cases = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a in ("-h", "--help"):
            print(__doc__.strip())
            return 0
        if a == "--list":
            print("\n".join(CASES))
            return 0
        if a == "--fresh":
            opt["fresh"] = True
        elif a in ("--build", "--data", "--work", "--model", "--threads", "--limit",
                   "--train-opts"):
            if i + 1 >= len(argv):
                print("bench/e2e.sh: %s needs a value" % a, file=sys.stderr)
                return 2
            v = argv[i + 1]
            i += 1
            if a in ("--threads", "--limit"):
                if not v.isdigit() or int(v) < 1:
                    print("bench/e2e.sh: %s %r: not a positive integer" % (a, v), file=sys.stderr)
                    return 2
                v = int(v)
            opt[a[2:]] = v
        elif a in CASES:
            cases.append(a)
        else:
            print("bench/e2e.sh: unknown case or option %r (cases: %s)" % (a, " ".join(CASES)),
                  file=sys.stderr)
            return 2
        i += 1
    b = Bench(opt)
    if not os.access(b.nerfc, os.X_OK):
        print("bench/e2e.sh: %s not found: build first (cmake --build %s)" % (b.nerfc, opt["build"]),
              file=sys.stderr)
        return 2
    failed = 0
    for c in cases or CASES:
        b.case = c
        fn = b.lego if c in LEGO_TIMES else b.fox if c.startswith("fox") else getattr(b, c)
        if c == "real" and not cases:
            continue  # the plain run already runs its captures one by one
        try:
            fn()
        except (CaseError, OSError, ValueError, KeyError) as e:
            print("bench/e2e.sh: case %s failed: %s" % (c, e), file=sys.stderr)
            failed += 1
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
