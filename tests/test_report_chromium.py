#!/usr/bin/env python3
"""The HTML evaluation report in a real browser: test_report writes the report from synthetic
data, headless Chromium screenshots it, and the screenshot must exist and not be blank (many
distinct colours, a fair share of non-white pixels). Skipped (exit 77) without chromium.
Usage: test_report_chromium.py PATH_TO_TEST_REPORT (standard library only)."""
import os
import shutil
import subprocess
import sys
import tempfile

SKIP = 77


def main():
    helper = os.path.abspath(sys.argv[1]) if len(sys.argv) > 1 else "build/test_report"
    browser = None
    for name in ("chromium", "chromium-browser"):
        browser = shutil.which(name)
        if browser:
            break
    if not browser:
        print("chromium not installed: skipped")
        return SKIP
    with tempfile.TemporaryDirectory(prefix="nrf_chromium_") as tmp:
        report = os.path.join(tmp, "report.html")
        shot = os.path.join(tmp, "shot.png")
        subprocess.run([helper, "--write-report", report], check=True, timeout=60)
        with open(report, encoding="utf-8") as f:
            html = f.read()
        assert "http://" not in html and "https://" not in html, "external reference"
        env = dict(os.environ, HOME=tmp)  # chromium wants a writable home for its profile
        cmd = [browser, "--headless", "--no-sandbox", "--disable-gpu",
               "--disable-dev-shm-usage", "--no-first-run", "--no-default-browser-check",
               "--hide-scrollbars", "--user-data-dir=" + os.path.join(tmp, "profile"),
               "--screenshot=" + shot, "--window-size=1200,2000", "file://" + report]
        try:
            p = subprocess.run(cmd, capture_output=True, text=True, errors="replace",
                               timeout=120, env=env)
        except subprocess.TimeoutExpired:
            print("FAIL: chromium timed out")
            return 1
        if not os.path.exists(shot):
            print("FAIL: no screenshot (chromium rc %d): %s" % (p.returncode, p.stderr[-2000:]))
            return 1
        st = subprocess.run([helper, "--png-stats", shot], capture_output=True, text=True,
                            check=True, timeout=60)
        w, h, distinct, nonwhite_permille = (int(v) for v in st.stdout.split())
        print("screenshot %dx%d: %d distinct colours, %.1f%% non-white"
              % (w, h, distinct, nonwhite_permille / 10))
        problems = []
        if (w, h) != (1200, 2000):
            problems.append("size %dx%d, wanted 1200x2000" % (w, h))
        # Debian 12's chromium today: 61238 distinct colours, 43.4% non-white (a blank or
        # broken page: a few hundred colours, under 5%); the margins allow for font rendering
        if distinct < 30000:
            problems.append("only %d distinct colours" % distinct)
        if nonwhite_permille < 350:
            problems.append("only %.1f%% non-white pixels" % (nonwhite_permille / 10))
        if problems:
            print("FAIL: blank-looking screenshot: " + "; ".join(problems))
            return 1
    print("test_report_chromium: passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
