#!/usr/bin/env python3
"""JSON on stdout alone, parsed by Python's json (an independent parser), from real processes:
- `dnmap-client robot` with robot ids holding quotes, backslashes, control characters and non-ASCII text:
  its summary parses and names the id exactly (or, if ids like these are refused, stdout stays empty);
- the same with FASTRTPS_DEFAULT_PROFILES_FILE naming a profile that defines our transport id again (as in
  ROS 2 set-ups): Fast DDS's XML errors must not reach stdout;
- `dnmap map --json` and `dnmap info --json`: stdout is one JSON object (the human summary on stderr);
- `dnmap-client mesh` with progress on and no server: progress and error on stderr, stdout empty.
Env: BUILD_DIR, SOURCE_DIR, DOMAIN."""
import json
import os
import subprocess
import sys
import tempfile

build = os.environ["BUILD_DIR"]
source = os.environ["SOURCE_DIR"]
domain = os.environ.get("DOMAIN", "213")
dnmap = os.path.join(build, "core", "dnmap")
client = os.path.join(build, "client", "dnmap-client")
failures = []


def check(ok, what):
    print(("ok: " if ok else "FAILED: ") + what)
    if not ok:
        failures.append(what)


def one_json(stdout, what):
    """stdout must be exactly one JSON value on one line."""
    lines = [l for l in stdout.splitlines() if l.strip()]
    try:
        if len(lines) != 1:
            raise ValueError(f"{len(lines)} lines")
        return json.loads(lines[0])
    except ValueError as e:
        check(False, f"{what}: stdout is not one JSON line ({e}): {stdout[:400]!r}")
        return None


with tempfile.TemporaryDirectory(prefix="dnmap_json_test_") as tmp:
    subprocess.run([dnmap, "sim", "--out", f"{tmp}/city", "--robots", "1", "--scans", "3", "--beams", "16",
                    "--columns", "256", "--blocks", "1", "--seed", "5"], check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    data = f"{tmp}/city/robot_0"

    # A profile file of the kind ROS 2 set-ups export: it defines "udp_lo" and "lo_only" again, which
    # Fast DDS's parser reports as errors when our own profile is loaded beside it (--dds-profile loopback).
    conflict = f"{tmp}/ros2-profiles.xml"
    with open(os.path.join(source, "deploy", "dds", "fastdds-loopback.xml")) as f:
        text = f.read()
    with open(conflict, "w") as f:
        f.write(text)

    ids = ['plain', 'quote"inside', 'back\\slash', 'tab\tnew\nline', 'bell\x07', 'caf\u00e9 \u6f22\u5b57', '"}, {"x": 1']
    env = dict(os.environ)
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = conflict
    # Every robot at once (no server: each waits its second for answers that do not come, then reports).
    runs = []
    for vendor in ("fastdds", "cyclonedds"):
        for rid in ids:
            runs.append((f"{vendor} robot {rid!r}", rid, subprocess.Popen(
                [client, "robot", "--data", data, "--robot-id", rid, "--vendor", vendor, "--domain", domain,
                 "--dds-profile", "loopback", "--rate", "0", "--timeout", "1"], env=env,
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, errors="surrogateescape")))
    for what, rid, proc in runs:
        stdout, stderr = proc.communicate(timeout=120)
        if proc.returncode == 2 and not stdout.strip():
            check("error" in stderr, f"{what}: refused with an error on stderr")
            continue
        j = one_json(stdout, what)
        if j is not None:
            check(j.get("robot") == rid, f"{what}: summary names the id exactly (got {j.get('robot')!r})")
            check(j.get("published") == 3, f"{what}: 3 submaps published")

    # dnmap map --json: only JSON on stdout; the human summary goes to stderr.
    p = subprocess.run([dnmap, "map", "--data", data, "--out", f"{tmp}/map", "--json", "--quiet", "--holdout", "3",
                        "--set", "train.iterations=30", "--set", "train.batch=1024",
                        "--set", "eval.sample_count=20000"], capture_output=True, text=True)
    check(p.returncode == 0, f"dnmap map exit {p.returncode}: {p.stderr[-300:]}")
    j = one_json(p.stdout, "dnmap map --json")
    if j is not None:
        check(j.get("iterations") == 30 and isinstance(j.get("storage"), dict) and "f_score" in (j.get("holdout") or {}),
              "dnmap map --json has iterations, storage and the holdout metrics")
    check("frames" in p.stderr, "dnmap map's human summary is on stderr")

    p = subprocess.run([dnmap, "info", f"{tmp}/map/map.dnm", "--json"], capture_output=True, text=True)
    j = one_json(p.stdout, "dnmap info --json")
    if j is not None:
        check(isinstance(j.get("levels"), list) and len(j["levels"]) > 0 and "rep_kb" in j and "mode" in j,
              "dnmap info --json: one flat object with the storage and model fields")

    # dnmap-client mesh with its progress on and no server: the wait is reported on stderr, stdout stays
    # empty (its JSON summary is printed only for a mesh; deploy/demo.sh parses that one whole).
    p = subprocess.run([client, "mesh", "--out", f"{tmp}/none.ply", "--domain", domain, "--timeout", "2",
                        "--settle", "0.5"], capture_output=True, text=True)
    check(p.returncode == 2 and p.stdout == "", f"client mesh without a server: exit 2, stdout empty (exit {p.returncode}, {p.stdout[:200]!r})")
    check("waiting for the map: 0 tiles" in p.stderr and "no tile arrived" in p.stderr,
          f"client mesh: its progress and its error on stderr ({p.stderr[-300:]!r})")

print(f"{len(failures)} failed" if failures else "stdout_json_test: PASS")
sys.exit(1 if failures else 0)
