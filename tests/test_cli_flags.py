#!/usr/bin/env python3
"""The flag contract of nerfc: one meaning per flag across the subcommands.
- the new spellings work (train --field, --mlp-width, --mlp-depth; export points --limit) and
  the old ones are refused with one line that names the new one, writing nothing;
- train refuses to replace OUT/model.nrf without --force, and replaces it with --force;
- train --resume refuses options that contradict the checkpoint, naming each with both values,
  and accepts options that agree with it;
- --split is checked the same way by eval and render (train|val|test|all), and all works;
- eval --out and render --out name their files the same way;
- eval and render accept the scene options of train where they agree with the model and refuse
  a contradiction with one line naming both values;
- demo refuses the options of demo --removal (--steps --side --views --test-views --depth-loss
  --variants) at once, writing nothing, instead of ignoring them;
- train and demo --help show every registered --field name, each with a line of its own;
- without --steps or --time each field gets a budget that ends (300 s ngp, 1800 s vanilla).
Usage: python3 test_cli_flags.py PATH_TO_NERFC (standard library only)."""
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from check import report, summary  # noqa: E402
import test_cli_errors as T  # noqa: E402  (tiny dataset writer)

NERFC = os.path.abspath(sys.argv[1]) if len(sys.argv) > 1 else "build/nerfc"
T.NERFC = NERFC
VANILLA = ["--field", "vanilla", "--steps", "1", "--mlp-width", "16", "--mlp-depth", "2",
           "--samples", "4,4", "--rays", "16", "--quiet", "--threads", "1"]
NGP = ["--field", "ngp", "--steps", "2", "--levels", "4", "--log2-table", "10",
       "--finest-res", "256", "--batch-samples", "4096", "--grid-res", "16", "--quiet",
       "--threads", "2"]


def run(args, timeout=120):
    """(rc, stdout, stderr); rc is None when the command ran past the timeout."""
    env = dict(os.environ, OMP_NUM_THREADS="2")
    try:
        p = subprocess.run([NERFC] + args, capture_output=True, text=True, errors="replace",
                           timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return None, "", ""
    return p.returncode, p.stdout, p.stderr


def refused(name, args, needles, absent=None):
    """args must fail with exit status 1-125, nothing on stdout, one stderr line holding every
    needle; absent (a path) must not exist afterwards."""
    rc, out, err = run(args, timeout=30)  # a refusal is immediate
    problems = []
    if rc is None:
        problems.append("ran for 30 s instead of refusing")
    elif rc <= 0 or rc > 125:
        problems.append("rc %d" % rc)
    if out:
        problems.append("stdout %r" % out[:200])
    if len(err.splitlines()) != 1:
        problems.append("%d stderr lines: %r" % (len(err.splitlines()), err[:500]))
    for n in needles:
        if n not in err:
            problems.append("stderr does not name %r: %r" % (n, err[:500]))
    if absent and os.path.exists(absent):
        problems.append("%s was written" % absent)
    report(not problems, name, "; ".join(problems))
    return err


def accepted(name, args):
    rc, out, err = run(args)
    report(rc == 0, name, "rc %r, stderr %r" % (rc, err[-500:]))
    return out


def read(path):
    with open(path, "rb") as f:
        return f.read()


def config(model):
    """The training configuration stored in a model (from `nerfc info`)."""
    rc, out, err = run(["info", model])
    cfg = {}
    for key, val in re.findall(r'^\s+"(\w+)": ("[^"]*"|[-0-9.e+]+),?$', out, re.M):
        cfg[key] = json.loads(val)
    return cfg


def default_budget(data, tmp, field, extra, want):
    """train without --steps/--time, stopped by SIGINT after its first step: the model it saves
    records the default time budget of the field."""
    run_dir = os.path.join(tmp, "budget_" + field)
    p = subprocess.Popen([NERFC, "train", "--data", data, "--out", run_dir, "--field", field] +
                         extra, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                         env=dict(os.environ, OMP_NUM_THREADS="2"))
    t0 = time.time()
    line = ""
    while time.time() - t0 < 60:
        line = p.stderr.readline()
        if not line or line.startswith("step "):
            break
    p.send_signal(signal.SIGINT)
    try:
        rc = p.wait(timeout=60)
    except subprocess.TimeoutExpired:
        p.kill()
        rc = None
    p.stderr.close()
    cfg = config(os.path.join(run_dir, "model.nrf"))
    eta = re.search(r"eta (\d+)s", line)
    report(rc == 130 and cfg.get("time") == want and cfg.get("steps") == 0 and eta and
           want - 60 <= int(eta.group(1)) <= want,
           "train --field %s without --steps/--time has a %d s budget" % (field, want),
           "rc %r, config time %r steps %r, progress %r" % (rc, cfg.get("time"), cfg.get("steps"),
                                                            line))


def main():
    if not os.access(NERFC, os.X_OK):
        print("nerfc not found at %s" % NERFC)
        return 1
    tmp = tempfile.mkdtemp(prefix="nrf_cli_flags_")
    try:
        body(tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 1 if summary() else 0


def body(tmp):
    data = os.path.join(tmp, "data")
    T.make_dataset(data, splits=("train", "val", "test"))
    van = os.path.join(tmp, "van")
    model = os.path.join(van, "model.nrf")

    # ---- the new spellings work, and are what the model records
    accepted("train --field vanilla --mlp-width --mlp-depth",
             ["train", "--data", data, "--out", van] + VANILLA)
    if not os.path.isfile(model):
        report(False, "no model to go on with")
        return
    cfg = config(model)
    report(cfg.get("arch") == "vanilla" and cfg.get("width") == 16 and cfg.get("depth") == 2,
           "the model records --field, --mlp-width and --mlp-depth", str(cfg)[:300])
    report(cfg.get("format") == "blender", "the model records the format it was trained on",
           str(cfg.get("format")))
    ngp = os.path.join(tmp, "ngp")
    accepted("train --field ngp", ["train", "--data", data, "--out", ngp] + NGP)
    ngp_model = os.path.join(ngp, "model.nrf")
    cfg = config(ngp_model)
    report(cfg.get("arch") == "ngp" and cfg.get("levels") == 4 and cfg.get("finest_res") == 256,
           "the ngp model records its field",
           str(cfg)[:300])
    pts = os.path.join(tmp, "points.ply")
    # a one-step model has no opaque pixel to export: the option is taken (the refusal is about
    # the model, not the command line) and a point cloud, where there is one, holds <= 7 points
    rc, out, err = run(["export", "points", "--model", model, "--out", pts, "--limit", "7",
                        "--views", "2"])
    report(rc == 0 or (rc == 1 and "opacity" in err and "--limit" not in err),
           "export points takes --limit", "rc %r %r" % (rc, err[-300:]))
    if os.path.exists(pts):
        head = read(pts)[:400].decode("latin-1")
        m = re.search(r"element vertex (\d+)", head)
        report(m and int(m.group(1)) <= 7, "export points --limit 7 keeps at most 7 points", head)

    # ---- the old spellings are refused, pointing to the new ones
    old = os.path.join(tmp, "old")
    for args, new in [(["train", "--data", data, "--out", old, "--model", "vanilla"], "--field"),
                      (["train", "--data", data, "--out", old, "--model", "ngp"], "--field"),
                      (["train", "--data", data, "--out", old, "--width", "16"], "--mlp-width"),
                      (["train", "--data", data, "--out", old, "--depth", "2"], "--mlp-depth"),
                      (["demo", "--out", old, "--model", "vanilla"], "--field"),
                      (["export", "points", "--model", model, "--out",
                        os.path.join(old, "p.ply"), "--n", "5"], "--limit")]:
        refused("%s %s is refused for %s" % (args[0], args[-2], new), args, [args[-2], new],
                absent=old)
    # ---- demo refuses the options of demo --removal rather than ignore them, before any work
    dout = os.path.join(tmp, "demo_refused")
    for opt, val in [("--steps", "5"), ("--side", "32"), ("--views", "4"), ("--test-views", "2"),
                     ("--depth-loss", "0.5"), ("--variants", "3")]:
        refused("demo %s without --removal is refused" % opt,
                ["demo", "--out", dout, "--time", "5", opt, val], [opt, "--removal"],
                absent=dout)
    # ---- --field's help names every architecture the option takes (the registry's)
    rc, out, err = run(["train", "--data", data, "--out", old, "--field", "zipnerf"])
    m = re.search(r"'zipnerf' is not (.*)$", err.strip())
    names = re.split(r", | or ", m.group(1)) if m else []
    report(len(names) >= 3, "--field lists the registered architectures", err.strip()[:300])
    for cmd in (["train"], ["demo"]):
        rc, out, err = run(cmd + ["--help"])
        entry = re.search(r"^  --field (\S+)(.*?)(?=^  --|\Z)", out, re.M | re.S)
        meta, text = (entry.group(1), entry.group(2)) if entry else ("", "")
        bad = [n for n in names if n not in meta.split("|") or not re.search(
            r"\b%s\b" % re.escape(n), text)]
        report(entry and not bad, "%s --help: --field shows and describes %s" %
               (cmd[0], "|".join(names)), "missing %r in %r" % (bad, (meta, text[:300])))
    # --help shows the new spellings only
    for cmd, shown, hidden in [(["train"], ["--field", "--mlp-width", "--mlp-depth", "--force"],
                                ["--model", "--width", "--depth "]),
                               (["demo"], ["--field"], ["--model"]),
                               (["export", "points"], ["--limit"], ["--n "]),
                               (["eval"], ["--split", "--limit", "--out", "--center"], []),
                               (["render"], ["--split", "--limit", "--width", "--depth",
                                             "--holdout-every"], [])]:
        rc, out, err = run(cmd + ["--help"])
        opts = set(re.findall(r"^  (--[a-z0-9-]+ ?)", out, re.M))
        names = {o.strip() for o in opts}
        bad = [s for s in shown if s not in names] + [h for h in hidden if h.strip() in names]
        report(rc == 0 and not err and not bad, "%s --help" % " ".join(cmd),
               "rc %r, wrong: %r" % (rc, bad))

    # ---- --force
    before = read(model)
    refused("train over an existing model.nrf without --force",
            ["train", "--data", data, "--out", van] + VANILLA, [model, "--force", "--resume"])
    report(read(model) == before, "the existing model is untouched")
    accepted("train --force replaces it",
             ["train", "--data", data, "--out", van, "--force", "--seed", "3"] + VANILLA)
    report(read(model) != before, "train --force wrote a new model")
    report(config(model).get("seed") == 3, "the new model is the --force run's")
    # a folder without model.nrf needs no --force
    fresh = os.path.join(tmp, "fresh")
    os.makedirs(fresh)
    accepted("train into an existing folder without a model",
             ["train", "--data", data, "--out", fresh] + VANILLA)

    # ---- --resume contradictions
    before = read(model)
    refused("--resume with another --field", ["train", "--resume", van, "--field", "ngp"],
            [model, "--field ngp", "--field vanilla", "checkpoint"])
    refused("--resume with another --mlp-width", ["train", "--resume", van, "--mlp-width", "32"],
            ["--mlp-width 32", "--mlp-width 16"])
    refused("--resume with another --levels (ngp)",
            ["train", "--resume", ngp, "--levels", "8"], ["--levels 8", "--levels 4"])
    refused("--resume with another --finest-res (ngp)",
            ["train", "--resume", ngp, "--finest-res", "512"],
            ["--finest-res 512", "--finest-res 256"])
    err = refused("--resume names every contradiction in one line",
                  ["train", "--resume", ngp, "--log2-table", "12", "--samples", "8,8", "--seed",
                   "5", "--center", "points"],
                  ["--log2-table 12", "--log2-table 10", "--samples 8,8", "--seed 5",
                   "--seed 0", "--center points"])
    refused("--resume with a vanilla field on an ngp checkpoint",
            ["train", "--resume", ngp, "--field", "vanilla"], ["--field vanilla", "--field ngp"])
    report(read(model) == before, "a refused resume leaves the checkpoint as it was")
    accepted("--resume with options that agree with the checkpoint",
             ["train", "--resume", van, "--field", "vanilla", "--mlp-width", "16", "--seed", "3",
              "--steps", "2", "--threads", "1", "--quiet"])
    report(config(model).get("steps") == 2, "the agreeing resume ran", str(config(model))[:200])

    # ---- --split: the same check in eval and render; all is a split
    msgs = []
    for cmd in (["eval", "--model", model, "--data", data],
                ["render", "--model", model, "--data", data, "--out", os.path.join(tmp, "rs")]):
        msgs.append(refused("%s --split bogus" % cmd[0], cmd + ["--split", "bogus"],
                            ["--split", "'bogus'", "train, val, test or all"]))
    report(msgs[0] and msgs[0].split(": ", 1)[-1] == msgs[1].split(": ", 1)[-1],
           "eval and render refuse --split with the same message", repr(msgs))
    out = accepted("eval --split all", ["eval", "--model", model, "--data", data, "--split", "all",
                                        "--json"])
    try:
        n_all = json.loads(out)["n_images"]
    except (ValueError, KeyError):
        n_all = -1
    report(n_all == 6, "eval --split all scores the 6 views of train, val and test", str(n_all))
    for split in ("train", "val", "test"):
        accepted("eval --split " + split,
                 ["eval", "--model", model, "--data", data, "--split", split, "--json"])

    # ---- eval --out and render --out name their files the same way
    e_out, r_out = os.path.join(tmp, "eval_out"), os.path.join(tmp, "render_out")
    accepted("eval --out", ["eval", "--model", model, "--data", data, "--split", "test", "--out",
                            e_out, "--json"])
    accepted("render --out", ["render", "--model", model, "--data", data, "--split", "test",
                              "--out", r_out])
    e_names = sorted(os.listdir(e_out)) if os.path.isdir(e_out) else []
    r_names = sorted(os.listdir(r_out)) if os.path.isdir(r_out) else []
    report(e_names == r_names == ["0000.png", "0001.png"],
           "eval --out and render --out write the same names", "%r %r" % (e_names, r_names))
    report(e_names and read(os.path.join(e_out, "0000.png")) ==
           read(os.path.join(r_out, "0000.png")), "and the same images")

    # ---- scene options: accepted where they agree with the model, refused where not
    for cmd in (["eval", "--model", model, "--data", data, "--json"],
                ["render", "--model", model, "--data", data, "--out", os.path.join(tmp, "ra")]):
        accepted("%s with scene options that agree" % cmd[0],
                 cmd + ["--format", "blender", "--holdout-every", "8", "--center", "auto",
                        "--no-ndc", "--bounded"])
        accepted("%s --format auto" % cmd[0], cmd + ["--format", "auto"])
    for opt, given, stored in [(["--holdout-every", "4"], "--holdout-every 4",
                                "--holdout-every 8"),
                               (["--format", "colmap"], "--format colmap", "--format blender"),
                               (["--center", "points"], "--center points", "--center auto"),
                               (["--scale", "2"], "--scale 2", "automatic scale"),
                               (["--ndc"], "--ndc", "--no-ndc")]:
        for cmd in (["eval", "--model", model, "--data", data],
                    ["render", "--model", model, "--data", data]):
            rout = os.path.join(tmp, "rc")
            refused("%s %s contradicts the model" % (cmd[0], " ".join(opt)),
                    cmd + opt + (["--out", rout] if cmd[0] == "render" else []),
                    [model, given, stored], absent=rout)

    # ---- default budgets
    default_budget(data, tmp, "vanilla", ["--mlp-width", "16", "--samples", "4,4", "--rays",
                                          "16", "--threads", "1"], 1800)
    default_budget(data, tmp, "ngp", ["--levels", "4", "--log2-table", "10", "--batch-samples",
                                      "4096", "--grid-res", "16", "--threads", "2"], 300)


if __name__ == "__main__":
    sys.exit(main())
