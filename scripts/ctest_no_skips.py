#!/usr/bin/env python3
"""Runs ctest and fails when any test did not run: .ci/run's check of the README's promise that
with the packages and ../shared present nothing is skipped.

    python3 scripts/ctest_no_skips.py [CTEST ARGS...]     e.g. --test-dir build --output-on-failure

ctest is run with the arguments given, plus --no-tests=error (a filter that matches nothing is a
failure, not an empty pass) and --output-junit into a temporary file. Every test the JUnit report
does not mark as run (a test that exited 77, CTest's SKIP_RETURN_CODE, is "notrun" with a
<skipped> element; a DISABLED one is "disabled") is printed with the lines of its output that say
why ("SKIPPED: ..."), and the exit status is then 1. A C test that skips any one of its cases
(NRF_SKIP, or cmocka's skip()) exits 77 as a whole (tests/nrf_test.h), so a partial skip is caught
too. When ctest itself fails its status is kept (the skips are still listed).

The skips fail the run only with NRF_REQUIRE_ALL_TESTS=1 (.ci/run sets it: CI has every package
and ../shared); elsewhere they are listed as a warning and the status is ctest's.
"""
import os
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET

CTEST = os.environ.get("CTEST", "ctest")


def not_run(junit):
    """[(name, status, reason lines)] of the tests in a ctest JUnit file that did not run."""
    out = []
    for tc in ET.parse(junit).getroot().iter("testcase"):
        status = tc.get("status", "run")
        skipped = tc.find("skipped") is not None
        if status in ("run", "fail") and not skipped:
            continue
        text = tc.findtext("system-out") or ""
        why = [ln.strip() for ln in text.splitlines() if "skip" in ln.lower()]
        if not why and text.strip():
            why = [text.strip().splitlines()[-1].strip()]
        sk = tc.find("skipped")
        if sk is not None and sk.get("message"):
            why.append("(%s)" % sk.get("message"))
        out.append((tc.get("name"), "skipped" if skipped else status, why))
    return out


def main(argv):
    with tempfile.TemporaryDirectory(prefix="ctest_no_skips_") as tmp:
        junit = os.path.join(tmp, "ctest.xml")
        cmd = [CTEST] + argv + ["--no-tests=error", "--output-junit", junit]
        rc = subprocess.call(cmd)
        if not os.path.exists(junit):
            print("ctest_no_skips: ctest wrote no JUnit report (%s exited %d)" % (cmd[0], rc),
                  file=sys.stderr)
            return rc or 1
        missed = not_run(junit)
    strict = os.environ.get("NRF_REQUIRE_ALL_TESTS") == "1"
    if missed:
        print("ctest_no_skips: %d test%s did not run%s:"
              % (len(missed), "" if len(missed) == 1 else "s",
                 " (NRF_REQUIRE_ALL_TESTS=1: with every package and ../shared present nothing "
                 "may be skipped)" if strict else " (a warning: NRF_REQUIRE_ALL_TESTS=1 makes it "
                 "a failure)"), file=sys.stderr)
        for name, status, why in missed:
            print("  %s (%s)" % (name, status), file=sys.stderr)
            for ln in why[:8]:
                print("      " + ln, file=sys.stderr)
            if len(why) > 8:
                print("      ... %d more" % (len(why) - 8), file=sys.stderr)
        return (rc or 1) if strict else rc
    if rc == 0:
        print("ctest_no_skips: every test ran", file=sys.stderr)
    return rc


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
