#!/usr/bin/env bash
# Build the documentation site (Sphinx + MyST Markdown) with warnings as errors, then run the
# doctests of its pages and of the API reference.
#   bash scripts/docs.sh            HTML into docs/_build/html, then the doctests
#   bash scripts/docs.sh --no-doctest
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
py=.venv/bin/python
[[ -x "$py" ]] || { echo "docs: no .venv (run bash scripts/setup.sh first)" >&2; exit 2; }
"$py" -c "import sphinx, myst_parser, numpydoc, furo" 2>/dev/null \
    || { echo "docs: the docs extra is missing: .venv/bin/pip install -e '.[docs]'" >&2; exit 2; }
export HIL_JIT="${HIL_JIT:-0}"   # importing the API does not need the compiled kernels
rm -rf docs/api/generated docs/_build/doctrees
# One doctree cache for both builders: the doctest builder reuses the environment the HTML
# build pickled (same sources, same conf.py) instead of reading every page and importing the
# whole API a second time. -j 2: the two cores read the pages in parallel.
doctrees=docs/_build/doctrees
t0=$(date +%s)
"$py" -m sphinx -W --keep-going -q -j 2 -d "$doctrees" -b html docs docs/_build/html
t1=$(date +%s)
echo "docs: HTML in docs/_build/html/index.html ($(( t1 - t0 )) s)"
if [[ "${1:-}" != "--no-doctest" ]]; then
    "$py" -m sphinx -W --keep-going -q -d "$doctrees" -b doctest docs docs/_build/doctest
    t2=$(date +%s)
    # the docstrings' examples (the API reference shows them) run with their module's names
    "$py" -m pytest --doctest-modules hil firmware_model -q -p no:cacheprovider -o testpaths=
    t3=$(date +%s)
    echo "docs: doctests passed (pages $(( t2 - t1 )) s, docstrings $(( t3 - t2 )) s)"
fi
