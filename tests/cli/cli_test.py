#!/usr/bin/env python3
"""The programs' command lines (CLI11), from real processes, against expectations written here:
- -h and --help at every subcommand level exit 0 and list the options scripts and docs use;
- --version prints the version of CMakeLists.txt's project() (read here, not from the build);
- an unknown option, an out-of-range value and a malformed value exit 2, stdout empty, and the message on
  stderr names the option;
- repeated --set keeps working, in the order given (also against the server's --store);
- with progress on, `dnmap map --json`, `dnmap sim` and `dnmap bench quality` keep stdout clean (results
  alone; progress on stderr).
No DDS participant is created. Env: BUILD_DIR, SOURCE_DIR."""
import json
import os
import re
import subprocess
import sys
import tempfile

build = os.environ["BUILD_DIR"]
source = os.environ["SOURCE_DIR"]
programs = {
    "dnmap": os.path.join(build, "core", "dnmap"),
    "dnmap-server": os.path.join(build, "server", "dnmap-server"),
    "dnmap-client": os.path.join(build, "client", "dnmap-client"),
    "dnmap-viewer": os.path.join(build, "client", "dnmap-viewer"),
}
failures = []


def check(ok, what):
    print(("ok: " if ok else "FAILED: ") + what)
    if not ok:
        failures.append(what)


def run(prog, *args, **kw):
    return subprocess.run([programs[prog], *args], capture_output=True, text=True, timeout=120, **kw)


with open(os.path.join(source, "CMakeLists.txt")) as f:
    version = re.search(r"project\(dnmap VERSION ([0-9.]+)", f.read()).group(1)

# Every subcommand path and options its help must list (the spellings deploy/, tests/ and docs/ use).
helps = {
    ("dnmap",): ["map", "eval", "mesh", "info", "sim", "bench", "--version"],
    ("dnmap", "map"): ["--data", "--out", "--holdout", "--shared-in", "--shared-out", "--quiet", "--json", "--config",
                       "--set", "--print-config", "--format"],
    ("dnmap", "eval"): ["--gt", "--gt-scans", "--holdout", "--poses", "--json", "--min-fscore", "--set"],
    ("dnmap", "mesh"): ["--out", "--resolution", "--box", "--min-triangles", "--set"],
    ("dnmap", "info"): ["--json"],
    ("dnmap", "sim"): ["--out", "--seed", "--blocks", "--mesh", "--mesh-scale", "--y-up", "--robots", "--scans",
                       "--spacing", "--speed", "--beams", "--columns", "--rate", "--max-range", "--noise", "--dropout",
                       "--motion-distortion", "--observed-range", "--bench", "--quiet"],
    ("dnmap", "bench"): ["train", "query", "deltas", "quality"],
    ("dnmap", "bench", "train"): ["--method", "--bits", "--batch", "--threads", "--iterations", "--hits"],
    ("dnmap", "bench", "query"): ["--method", "--bits", "--train-iterations", "--repeats", "--trainable"],
    ("dnmap", "bench", "deltas"): ["--method", "--bits", "--batch"],
    ("dnmap", "bench", "quality"): ["--data", "--gt", "--out", "--iterations", "--ablation-iterations",
                                    "--ablation-every", "--speed-iterations", "--methods", "--ablation-methods",
                                    "--set", "--scans", "--seed"],
    ("dnmap-server",): ["--config", "--set", "--store", "--vendor", "--domain", "--dds-profile", "--print-config",
                        "--version", "server.store", "ros.cloud_topic"],
    ("dnmap-client",): ["robot", "follow", "query", "mesh", "rviz", "--version"],
    ("dnmap-client", "rviz"): ["--topic", "--frame", "--ns", "--resolution", "--period", "--duration", "--domain"],
    ("dnmap-client", "robot"): ["--data", "--robot-id", "--rate", "--first", "--last", "--step", "--resend-after",
                                "--timeout", "--vendor", "--domain", "--dds-profile", "--profile-dir", "--security",
                                "--identity"],
    ("dnmap-client", "follow"): ["--duration", "--x", "--y", "--radius", "--region-size", "--margin", "--vendor",
                                 "--config", "--set", "--print-config"],
    ("dnmap-client", "query"): ["--points", "--settle", "--timeout", "--normals", "--region-size", "--domain"],
    ("dnmap-client", "mesh"): ["--out", "--resolution", "--box", "--settle", "--timeout", "--min-tiles",
                               "--query-bench", "--wait-idle", "--quiet", "--region-size", "--margin", "--security"],
    ("dnmap-viewer",): ["--bind", "--port", "--resolution", "--min-component", "--x", "--radius", "--max-connections",
                        "--stall-seconds", "--web-dir", "--three-dir", "--duration", "--region-size", "--vendor",
                        "--domain", "--dds-profile", "--version", "--config", "--set", "--print-config"],
}
for path, options in helps.items():
    for flag in ("-h", "--help"):
        p = run(path[0], *path[1:], flag)
        what = " ".join(path) + " " + flag
        check(p.returncode == 0, f"{what}: exit 0 (got {p.returncode}; {p.stderr[-200:]!r})")
        check("Usage:" in p.stdout, f"{what}: usage on stdout")
        missing = [o for o in options if not re.search(r"(^|[\s,])" + re.escape(o) + r"\b", p.stdout)]
        check(not missing, f"{what}: lists {', '.join(options)} (missing: {missing})")

for prog in programs:
    p = run(prog, "--version")
    check(p.returncode == 0 and p.stdout.strip() == f"{prog} {version}",
          f"{prog} --version prints '{prog} {version}' (got {p.stdout.strip()!r}, exit {p.returncode})")
p = run("dnmap", "version")
check(p.stdout.strip() == f"dnmap {version}", f"dnmap version prints the same (got {p.stdout.strip()!r})")

# Bad command lines: exit 2, nothing on stdout, the message names what is wrong.
bad = [
    (("dnmap", "map", "--bogus-option"), "--bogus-option"),
    (("dnmap", "sim", "--out", "x", "--robots", "0"), "--robots"),
    (("dnmap", "sim", "--out", "x", "--dropout", "1.5"), "--dropout"),
    (("dnmap", "sim", "--out", "x", "--beams", "many"), "--beams"),
    (("dnmap", "eval", "m.ply", "--gt", "g.ply", "--min-fscore", "2"), "--min-fscore"),
    (("dnmap", "bench", "train", "--bits", "0"), "--bits"),
    (("dnmap", "bench", "nosuch"), "nosuch"),
    (("dnmap", "nosuch"), "nosuch"),
    (("dnmap", "map", "--print-config", "--set", "train.batch"), "train.batch"),
    (("dnmap", "map", "--print-config", "--set", "model.bits=17"), "model.bits"),
    (("dnmap-server", "--domain", "233"), "--domain"),
    (("dnmap-server", "--vendor", "opensplice"), "--vendor"),
    (("dnmap-server", "--unknown"), "--unknown"),
    (("dnmap-server", "--print-config", "--set", "regions.size=-1"), "regions.size"),
    (("dnmap-client", "robot", "--data", "d", "--robot-id", "r", "--rate", "-1"), "--rate"),
    (("dnmap-client", "mesh", "--out", "m.ply", "--resolution", "0"), "--resolution"),
    (("dnmap-client", "mesh", "--out", "m.ply", "--frobnicate"), "--frobnicate"),
    (("dnmap-client", "query", "--domain", "-3"), "--domain"),
    (("dnmap-client",), "subcommand"),
    (("dnmap-viewer", "--port", "70000"), "--port"),
    # The client's and the viewer's keys: the one engine's refusals, naming the key.
    (("dnmap-client", "follow", "--print-config", "--set", "regions.margin=30"), "regions.margin"),
    (("dnmap-client", "query", "--print-config", "--set", "model.bits=4"), "model.bits"),
    (("dnmap-client", "mesh", "--out", "m.ply", "--print-config", "--set", "dds.domain=300"), "dds.domain"),
    (("dnmap-viewer", "--print-config", "--set", "viewer.port=70000"), "viewer.port"),
    (("dnmap-viewer", "--print-config", "--set", "viewer.bind="), "viewer.bind"),
]
for args, name in bad:
    p = run(*args)
    what = " ".join(args)
    check(p.returncode == 2, f"{what}: exit 2 (got {p.returncode})")
    check(p.stdout == "", f"{what}: nothing on stdout (got {p.stdout[:100]!r})")
    check(name in p.stderr and "error" in p.stderr, f"{what}: stderr names {name} ({p.stderr.strip()[:160]!r})")


def yaml_value(text, section, key):
    """The value of section.key in --print-config's YAML (a line '  key: value  # ...' under 'section:')."""
    at = None
    for line in text.splitlines():
        if not line.startswith(" "):
            at = line.rstrip(":")
        elif at == section and line.strip().startswith(key + ":"):
            return line.split(":", 1)[1].split("#")[0].strip()
    return None


p = run("dnmap", "map", "--print-config", "--set", "train.iterations=7", "--set=train.batch=512",
        "--set", "train.iterations=9")
check(p.returncode == 0 and yaml_value(p.stdout, "train", "iterations") == "9"
      and yaml_value(p.stdout, "train", "batch") == "512",
      f"dnmap map: repeated --set, the last one wins (iterations {yaml_value(p.stdout, 'train', 'iterations')}, "
      f"batch {yaml_value(p.stdout, 'train', 'batch')})")
p = run("dnmap", "map", "--print-config", "--holdout", "4", "--set", "data.holdout=3")
check(yaml_value(p.stdout, "data", "holdout") == "4", "dnmap map: --holdout overrides --set data.holdout")
p = run("dnmap-server", "--print-config", "--set", "server.store=a.db", "--store", "b.db")
check(yaml_value(p.stdout, "server", "store") == "b.db", "dnmap-server: --store after --set server.store wins")
p = run("dnmap-server", "--print-config", "--store", "b.db", "--set", "server.store=a.db", "--set",
        "regions.size=40", "--set", "train.batch=1024")
check(yaml_value(p.stdout, "server", "store") == "a.db" and yaml_value(p.stdout, "regions", "size") == "40"
      and yaml_value(p.stdout, "train", "batch") == "1024",
      "dnmap-server: --set after --store wins; server and mapping keys both set")
# The client's and the viewer's keys: the file first, then the options and --set in the order typed.
with tempfile.TemporaryDirectory(prefix="dnmap_cli_keys_") as tmp:
    with open(f"{tmp}/client.yaml", "w") as f:
        f.write("regions:\n  size: 40\n  margin: 5\ndds:\n  domain: 7\n  vendor: cyclonedds\n")
    p = run("dnmap-client", "follow", "--config", f"{tmp}/client.yaml", "--print-config", "--domain", "9",
            "--set", "regions.margin=2", "--margin", "1.5")
    check(p.returncode == 0 and yaml_value(p.stdout, "dds", "domain") == "9"
          and yaml_value(p.stdout, "dds", "vendor") == "cyclonedds" and yaml_value(p.stdout, "regions", "size") == "40"
          and yaml_value(p.stdout, "regions", "margin") == "1.5",
          f"dnmap-client follow: file, then --domain/--set/--margin in order ({p.stdout!r} {p.stderr[-200:]!r})")
    with open(f"{tmp}/viewer.yaml", "w") as f:
        f.write("viewer:\n  port: 9000\n  resolution: 0.25\nregions:\n  size: 40\n")
    p = run("dnmap-viewer", "--config", f"{tmp}/viewer.yaml", "--print-config", "--port", "9100")
    check(p.returncode == 0 and yaml_value(p.stdout, "viewer", "port") == "9100"
          and yaml_value(p.stdout, "viewer", "resolution") == "0.25" and yaml_value(p.stdout, "regions", "size") == "40",
          f"dnmap-viewer: file, then --port ({p.stdout!r} {p.stderr[-200:]!r})")
    with open(f"{tmp}/server.yaml", "w") as f:
        f.write("server:\n  store: s.db\n")
    p = run("dnmap-client", "query", "--config", f"{tmp}/server.yaml", "--print-config")
    check(p.returncode == 2 and f"{tmp}/server.yaml:2" in p.stderr and "unknown config section" in p.stderr,
          f"dnmap-client: a key it has not is refused with the file and line ({p.stderr.strip()[:200]!r})")

# Progress on stderr, stdout clean.
with tempfile.TemporaryDirectory(prefix="dnmap_cli_test_") as tmp:
    p = run("dnmap", "sim", "--out", f"{tmp}/city", "--robots", "2", "--scans", "3", "--beams", "16",
            "--columns", "256", "--blocks", "1", "--seed", "3")
    check(p.returncode == 0, f"dnmap sim exit {p.returncode}: {p.stderr[-300:]}")
    check(re.search(r"^sim .*6/6", p.stderr, re.M) is not None, f"dnmap sim: progress up to 6/6 scans on stderr ({p.stderr[-300:]!r})")
    check("sim " not in p.stdout.replace("simulated", ""), "dnmap sim: no progress line on stdout")
    p = run("dnmap", "map", "--data", f"{tmp}/city/robot_0", "--out", f"{tmp}/map", "--json",
            "--set", "train.iterations=20", "--set", "train.batch=512", "--set", "mesh.resolution=0.2")
    check(p.returncode == 0, f"dnmap map exit {p.returncode}: {p.stderr[-300:]}")
    check("train" in p.stderr and "20/20" in p.stderr, "dnmap map --json: training progress on stderr")
    try:
        j = json.loads(p.stdout)
        check(j.get("iterations") == 20, "dnmap map --json: stdout is one JSON object with progress on")
    except ValueError as e:
        check(False, f"dnmap map --json: stdout does not parse ({e}): {p.stdout[:300]!r}")

    # dnmap bench quality: a bar per training run on stderr; stdout is the tables and the JSON only.
    p = run("dnmap", "bench", "quality", "--out", f"{tmp}/quality", "--scans", "2", "--iterations", "30",
            "--ablation-iterations", "0", "--methods", "dnmap-8", "--speed-iterations", "5",
            "--set", "eval.sample_count=20000")
    check(p.returncode == 0, f"dnmap bench quality exit {p.returncode}: {p.stderr[-300:]}")
    check(re.search(r"^bench quality: table1 dnmap-8 .*30/30", p.stderr, re.M) is not None,
          f"dnmap bench quality: training progress up to 30/30 on stderr ({p.stderr[-300:]!r})")
    check("bench quality:" not in p.stdout, "dnmap bench quality: no progress on stdout")
    try:
        j = json.loads(p.stdout[p.stdout.index("{\"bench\""):])
        check(j.get("iterations") == 30, "dnmap bench quality: stdout ends with its JSON report")
    except ValueError as e:
        check(False, f"dnmap bench quality: the JSON on stdout does not parse ({e})")

print(f"{len(failures)} failure(s)")
sys.exit(1 if failures else 0)
