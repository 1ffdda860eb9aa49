#!/usr/bin/env python3
"""Every plot in docs/results is shown as an image in some docs/*.md page, and every image a page shows
exists and, for SVG, is a well-formed SVG document. Arg: the source folder."""
import glob
import os
import re
import sys
import xml.etree.ElementTree as ET

docs = os.path.join(sys.argv[1], "docs")
shown, failures = set(), []
for page in glob.glob(os.path.join(docs, "*.md")):
    for target in re.findall(r"!\[[^\]]*\]\(([^)\s]+)\)", open(page, encoding="utf-8").read()):
        path = os.path.normpath(os.path.join(os.path.dirname(page), target))
        shown.add(path)
        if not os.path.isfile(path):
            failures.append(f"{os.path.basename(page)} shows {target}, which does not exist")
        elif path.endswith(".svg") and not ET.parse(path).getroot().tag.endswith("svg"):
            failures.append(f"{target} is not an SVG document")
for svg in glob.glob(os.path.join(docs, "results", "**", "*.svg"), recursive=True):
    if os.path.normpath(svg) not in shown:
        failures.append(f"{os.path.relpath(svg, docs)} is not shown as an image in any docs/*.md")
for f in failures:
    print("FAILED:", f)
print(f"{len(shown)} images shown, {len(failures)} problems")
sys.exit(1 if failures else 0)
