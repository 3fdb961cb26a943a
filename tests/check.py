"""The tally the Python tests of the suite keep: report() counts one check and prints a FAIL
line for a check that does not hold; summary() prints the counts and returns the failures."""

passed = 0
failed = 0


def report(ok, name, detail=""):
    global passed, failed
    if ok:
        passed += 1
    else:
        failed += 1
        print("FAIL: %s%s" % (name, (": " + detail) if detail else ""))
    return ok


def summary():
    print("%d passed, %d failed" % (passed, failed))
    return failed
