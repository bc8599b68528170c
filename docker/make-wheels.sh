#!/usr/bin/env bash
# Fills a wheel folder for an offline image build: the runtime dependencies of pyproject.toml
# at the versions installed in this Python's environment (so the image computes what this
# checkout computes), plus setuptools and wheel for the editable install.
#   docker/make-wheels.sh [DIR]       (default docker/wheels; PYTHON picks the interpreter)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-docker/wheels}
py=${PYTHON:-python3}
mkdir -p "$out"
rm -f "$out"/*.whl "$out"/constraints.txt
mapfile -t reqs < <("$py" -c "import tomllib; print('\n'.join(tomllib.load(open(\
'pyproject.toml', 'rb'))['project']['dependencies']))")
"$py" -m pip freeze --exclude-editable | grep -v '^#' > "$out/constraints.txt"
# Binary wheels only: the image build has no compiler for sdists' native parts or network.
"$py" -m pip download --quiet --only-binary=:all: -d "$out" -c "$out/constraints.txt" \
  "${reqs[@]}" "setuptools>=68" wheel
echo "$(ls "$out"/*.whl | wc -l) wheels in $out" >&2
