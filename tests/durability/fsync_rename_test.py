#!/usr/bin/env python3
"""A file written to a temporary name and renamed is durable only if the data was fsync'ed before the
rename and the folder after it (else a power cut can leave the new name on an empty or partial file).
Traced with strace on real writes: MapFile.RoundTripIsIdentical (save_map, a .dnm) and
SharedModel.RoundTripAndMismatch (save_shared_model). For every rename of X.tmp to X: an fsync of the
descriptor X.tmp was opened on, before the rename, and after it an fsync of a descriptor opened on X's
folder. Exits 77 (skipped) without strace. Env: BUILD_DIR."""
import os
import re
import shutil
import subprocess
import sys
import tempfile

build = os.environ["BUILD_DIR"]
tests = os.path.join(build, "tests", "dnmap_core_tests")
strace = shutil.which("strace")
if not strace:
    print("skipped: strace is not installed (deploy/install-deps.sh installs it)")
    sys.exit(77)

with tempfile.TemporaryDirectory() as tmp:
    log = os.path.join(tmp, "trace")
    # LeakSanitizer cannot run under ptrace (the sanitizer build of CI): leaks are its own run's business.
    env = dict(os.environ, ASAN_OPTIONS=(os.environ.get("ASAN_OPTIONS", "") + ":detect_leaks=0").lstrip(":"))
    run = subprocess.run([strace, "-f", "-qq", "-e", "trace=openat,open,fsync,fdatasync,rename,renameat,renameat2",
                          "-o", log, tests, "--gtest_filter=MapFile.RoundTripIsIdentical:SharedModel.RoundTripAndMismatch"],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    if run.returncode != 0:
        print(run.stdout)
        print("FAILED: the traced tests failed")
        sys.exit(1)
    lines = open(log).read().splitlines()

opened = {}  # fd -> path, as of this point of the trace
events = []  # ("fsync", path) / ("rename", src, dst)
for line in lines:
    body = re.sub(r"^\d+\s+", "", line)  # strace -f prefixes the pid
    m = re.match(r'(?:openat\(AT_FDCWD, |open\()"([^"]*)".*\)\s+=\s+(\d+)', body)
    if m:
        opened[int(m.group(2))] = m.group(1)
        continue
    m = re.match(r"f(?:data)?sync\((\d+)\)\s+=\s+0", body)
    if m:
        events.append(("fsync", opened.get(int(m.group(1)), "?")))
        continue
    m = re.match(r'rename(?:at2?)?\((?:AT_FDCWD, )?"([^"]*)", (?:AT_FDCWD, )?"([^"]*)".*\)\s+=\s+0', body)
    if m:
        events.append(("rename", m.group(1), m.group(2)))

renames = [(i, e) for i, e in enumerate(events) if e[0] == "rename" and e[1].endswith(".tmp")]
failures = []
if len(renames) < 2:
    failures.append("expected the .dnm and the shared model renames, saw %d: %s" % (len(renames), events))
for i, (_, src, dst) in renames:
    if ("fsync", src) not in events[:i]:
        failures.append("%s renamed to %s without an fsync of its data first" % (src, dst))
    folder = os.path.dirname(dst) or "."
    if not any(e == ("fsync", folder) or e == ("fsync", folder + "/") for e in events[i + 1:]):
        failures.append("the folder %s was not fsync'ed after the rename to %s" % (folder, dst))
    print("checked: %s -> %s" % (src, dst))
for f in failures:
    print("FAILED: " + f)
sys.exit(1 if failures else 0)
