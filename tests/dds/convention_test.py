#!/usr/bin/env python3
"""DDS set-up by convention with real processes (loopback profiles only):
- dnmap-server with no DDS options, only ROS_DOMAIN_ID=215 and CYCLONEDDS_URI (the loopback file): it serves
  on domain 215 from CYCLONEDDS_URI;
- dnmap-client robot over Fast DDS from FASTRTPS_DEFAULT_PROFILES_FILE (the loopback file), ROS_DOMAIN_ID=216
  but --domain 215: the option wins and every submap is accepted;
- the same robot without --domain follows ROS_DOMAIN_ID=216, where no server answers.
Env: BUILD_DIR, SOURCE_DIR."""
import json
import os
import signal
import subprocess
import sys
import tempfile
import time

build, source = os.environ["BUILD_DIR"], os.environ["SOURCE_DIR"]
dds = os.path.join(source, "deploy", "dds")
failures = []


def check(ok, what):
    print(("ok: " if ok else "FAILED: ") + what)
    if not ok:
        failures.append(what)


base = {k: v for k, v in os.environ.items() if k not in ("ROS_DOMAIN_ID", "FASTRTPS_DEFAULT_PROFILES_FILE", "CYCLONEDDS_URI")}
with tempfile.TemporaryDirectory(prefix="dnmap_convention_") as tmp:
    subprocess.run([f"{build}/core/dnmap", "sim", "--out", f"{tmp}/city", "--robots", "1", "--scans", "2", "--beams", "16",
                    "--columns", "256", "--blocks", "1", "--seed", "9"], check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    server_env = dict(base, ROS_DOMAIN_ID="215", CYCLONEDDS_URI=f"file://{dds}/cyclonedds-loopback.xml")
    log = open(f"{tmp}/server.log", "w")
    server = subprocess.Popen([f"{build}/server/dnmap-server", "--store", f"{tmp}/s.db", "--vendor", "cyclonedds",
                               "--set", "update.iterations=20", "--set", "update.refine_iterations=0"],
                              env=server_env, stderr=log, stdout=subprocess.DEVNULL)
    try:
        robot_env = dict(base, ROS_DOMAIN_ID="216", FASTRTPS_DEFAULT_PROFILES_FILE=f"{dds}/fastdds-loopback.xml")

        def robot(extra, timeout):
            p = subprocess.run([f"{build}/client/dnmap-client", "robot", "--data", f"{tmp}/city/robot_0", "--robot-id", "r",
                                "--rate", "0", "--timeout", str(timeout)] + extra, env=robot_env,
                               capture_output=True, text=True)
            return p, json.loads(p.stdout)

        p, j = robot(["--domain", "215"], 30)
        check(j["accepted"] == 2 and p.returncode == 0, f"--domain 215 beats ROS_DOMAIN_ID=216: {j}")
        check("domain 215 (option)" in p.stderr and "FASTRTPS_DEFAULT_PROFILES_FILE" in p.stderr,
              "the robot reports its domain from the option and its profile from FASTRTPS_DEFAULT_PROFILES_FILE")
        p, j = robot([], 3)
        check(j["accepted"] == 0 and j["unanswered"] == 2 and "domain 216 (ROS_DOMAIN_ID)" in p.stderr,
              f"without --domain the robot is on ROS_DOMAIN_ID's domain 216, where no server answers: {j}")
    finally:
        server.send_signal(signal.SIGTERM)
        server.wait(timeout=30)
        log.close()
    text = open(f"{tmp}/server.log").read()
    check("cyclonedds domain 215 (ROS_DOMAIN_ID), configuration file://" in text and "(CYCLONEDDS_URI)" in text,
          "the server took its domain from ROS_DOMAIN_ID and its configuration from CYCLONEDDS_URI")
    if failures:
        print(text[-2000:])
print(f"{len(failures)} failed" if failures else "convention_test: PASS")
sys.exit(1 if failures else 0)
