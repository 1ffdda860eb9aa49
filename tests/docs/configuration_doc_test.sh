#!/usr/bin/env bash
# docs/configuration.md must be what deploy/gen-configuration.sh prints now. Usage: SOURCE_DIR BUILD_DIR
set -euo pipefail
src=$1
build=$2
fresh=$(mktemp)
trap 'rm -f "$fresh"' EXIT
bash "$src/deploy/gen-configuration.sh" "$build" > "$fresh"
if ! diff -u "$src/docs/configuration.md" "$fresh"; then
  echo
  echo "docs/configuration.md is out of date: regenerate it with"
  echo "  deploy/gen-configuration.sh $build > docs/configuration.md"
  exit 1
fi
echo "docs/configuration.md matches the programs ($(wc -l < "$fresh") lines)"
